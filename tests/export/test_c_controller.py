"""The controllers in generated C, compiled and checked against the Python reference on 1e5 inputs."""

import re

import numpy as np
import pytest

from posturemap.export import build_harness, c_sources, load_export, run_harness, save_export

from tests.export.helpers import make_ann, needs_gcc

N_RANDOM = 100_000
SPECIALS = [[np.nan, 0.0], [0.0, np.nan], [np.inf, 0.0], [0.0, -np.inf], [1e300, -1e300], [-1e308, 1e308],
            [5e-324, -5e-324], [-0.0, 0.0], [0.0, 0.0], [1e-12, -1e-12]]


def _random_inputs(rng, lo, hi, specials):
    inp = rng.uniform(lo, hi, (N_RANDOM, 2))
    inp[: len(specials)] = specials
    return inp


def test_sources_refuse_bad_prefixes(follower):
    with pytest.raises(ValueError, match="identifier"):
        c_sources(follower, "pm-follower")
    src = c_sources(follower, "pm_follower")
    assert sorted(src) == ["pm_follower.c", "pm_follower.h"]
    assert "#define PM_FOLLOWER_N_CHANNELS 22" in src["pm_follower.h"]


@needs_gcc
@pytest.mark.parametrize("which", ["follower", "ann", "ann_no_polygon"])
def test_compiled_c_agrees_with_python(which, follower, ann, nat, act_map, tmp_path):
    rng = np.random.default_rng(11)
    if which == "follower":
        e, prefix = follower, "pm_follower"
        d = act_map.domain
        edges = [[d["x_min"], d["y_min"]], [d["x_max"], d["y_max"]], [d["x_min"] - 1e-9, d["y_max"] + 1e-9]]
        inp = _random_inputs(rng, -0.15, 0.35, SPECIALS + edges)
    else:
        e = ann if which == "ann" else make_ann(nat, outputs=["RGS", "LGS", "RTA", "LTA", "RME", "LME"], seed=5)
        assert (e.polygon is None) == (which == "ann_no_polygon")
        prefix = "pm_accfb"
        th = [[0.15 * e.dmax["front"], 0.15 * e.dmax["left"]], [-0.15 * e.dmax["back"], -0.15 * e.dmax["right"]],
              [np.nextafter(0.15 * e.dmax["front"], 0), 0.0]]
        inp = _random_inputs(rng, -4.0, 4.0, SPECIALS + th)
    path = tmp_path / "e.json"
    save_export(e, path)
    e = load_export(path, expected_model_hash=None)                                # compile what the file holds
    exe = build_harness(e, tmp_path, prefix)
    assert build_harness.last_warnings == ""                # -Wall -Wextra -pedantic: clean
    src = (tmp_path / f"{prefix}.c").read_text()
    assert re.findall(r"#include\s*(\S+)", src) == ["<math.h>", f'"{prefix}.h"']
    c_pw, c_flags = run_harness(exe, inp, e.n_channels, tmp_path)
    py = [e.step(a, b) for a, b in inp]
    py_pw, py_flags = np.array([p for p, _ in py]), np.array([f for _, f in py])
    assert len(inp) >= 100_000
    assert np.array_equal(c_flags, py_flags) and c_flags[:4].tolist() == [1, 1, 1, 1]
    assert np.max(np.abs(c_pw - py_pw)) <= 1e-9
    assert np.all((c_pw >= nat.pw_min) & (c_pw <= nat.pw_max))
    if which == "follower":
        # r = 0 gives the standing minimum, never a pulse width between it and the recruitment threshold
        idle = ~e.gain.any(axis=1)                          # RRF, LRF, RAD, LAD: muscles outside the map
        assert idle.sum() == 4 and np.all(c_pw[:, idle] == e.pw_min[idle])
        low = e.pw_min < e.threshold
        at_min = c_pw[:, low] == e.pw_min[low]
        assert np.all(at_min | (c_pw[:, low] >= e.threshold[low])) and at_min[:, ~idle[low]].any()


@needs_gcc
@pytest.mark.parametrize("flags", [("-O2", "-std=c99", "-ffast-math"), ("-Ofast", "-std=c99")], ids=["ffast-math", "Ofast"])
def test_compiled_controllers_refuse_fast_math(flags, follower, ann, tmp_path):
    """Fast math would let the compiler drop the controllers' isfinite checks (NaN inputs counted as valid)."""
    for e, prefix in [(follower, "pm_follower"), (ann, "pm_accfb")]:
        with pytest.raises(RuntimeError, match="refuses -ffast-math"):
            build_harness(e, tmp_path, prefix, flags=flags)
