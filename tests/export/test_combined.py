"""The combined controller's export: JSON round trip, the reference step's law, and the generated C against it."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from posturemap.export import (CombinedExport, ExportFileError, FLAG_NAN_INPUT, build_combined_harness,
                               combined_c_sources, load_export, run_combined_harness, save_export, write_combined_c)
from posturemap.infra.artifacts import write_checksummed_json
from posturemap.stimulation import Stimulator, table_for_subject
from posturemap.stimulation.channels import ChannelTable

from tests.export.helpers import POLYGON, make_ann, needs_gcc


@pytest.fixture(scope="module")
def fb_table(nat):
    """The subject's channels with the standing minimum raised (as the posture-shift stage raises it to the baseline)."""
    return ChannelTable(tuple(dataclasses.replace(c, pw_min_us=c.pw_min_us + 0.3 * (c.pw_max_us - c.pw_min_us))
                              for c in nat.channels))


@pytest.fixture(scope="module")
def combined(follower, fb_table):
    return CombinedExport(follower, make_ann(fb_table, seed=3, polygon=POLYGON), metadata={"test": True})


def _inputs(rng, e, n=100_000):
    inp = np.column_stack([rng.uniform(-0.15, 0.35, n), rng.uniform(-0.2, 0.2, n), rng.uniform(-4, 4, (n, 2)),
                           rng.uniform(-2, 2, (n, 2))])
    th = 0.15 * e.feedback.dmax["front"]
    specials = [[np.nan, 0, 0, 0, 0, 0], [0, 0, np.inf, 0, 0, 0], [0, 0, 0, 0, 0, -np.inf], [0, 0, 0, np.nan, 0, 0],
                [0.05, 0.0, 1.0, -1.0, 1.0, -1.0],                       # sensed == commanded
                [0.05, 0.0, th, 0.0, 0.0, 0.0], [0.05, 0.0, np.nextafter(th, 0), 0.0, 0.0, 0.0],
                [0.05, 0.0, 1e300, -1e300, 0.0, 0.0], [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]]
    inp[: len(specials)] = specials
    inp[len(specials): len(specials) + 1000, 2:4] = inp[len(specials): len(specials) + 1000, 4:6]   # no deviation
    return inp


def test_reference_law(combined, follower):
    e = combined
    assert e.pw_min.tolist() == follower.pw_min.tolist() and e.baseline.tolist() == follower.baseline.tolist()
    pw, flag = e.step(np.nan, 0, 0, 0, 0, 0)
    assert flag == FLAG_NAN_INPUT and np.array_equal(pw, e.baseline)
    ff, _ = follower.step(0.05, 0.01)
    for acc, cmd in (((1.0, -0.5), (1.0, -0.5)), ((0.0, 0.0), (0.0, 0.0)),
                     ((0.1 * e.feedback.dmax["front"], 0.0), (0.0, 0.0))):       # no deviation, or in the deadband
        pw, flag = e.step(0.05, 0.01, *acc, *cmd)
        assert flag == 0 and np.array_equal(pw, ff)
    pw, _ = e.step(0.05, 0.01, 2.0, -1.0, 0.0, 0.0)
    fb_pw, _ = e.feedback.step(2.0, -1.0)
    added = fb_pw > e.feedback.pw_min
    assert added.any() and np.all(pw >= ff) and np.any(pw[added] > ff[added])    # stimulation on top of the follower
    assert np.array_equal(pw[~added & (fb_pw == e.feedback.pw_min)], ff[~added & (fb_pw == e.feedback.pw_min)])
    assert np.all((pw >= e.pw_min) & (pw <= e.pw_max))
    # the deviation, not the sensed acceleration, drives it
    assert np.array_equal(e.step(0.05, 0.01, 2.5, -0.5, 0.5, 0.5)[0], pw)


def test_json_round_trip_and_errors(combined, follower, nat, tmp_path):
    save_export(combined, tmp_path / "c.json")
    back = load_export(tmp_path / "c.json", expected_model_hash="synthetic", expected_kind="combined", expected_table=nat)
    assert isinstance(back, CombinedExport) and back.to_payload() == combined.to_payload()
    rng = np.random.default_rng(1)
    for row in _inputs(rng, combined, 200):
        assert np.array_equal(back.step(*row)[0], combined.step(*row)[0])
    with pytest.raises(TypeError):
        CombinedExport(follower, follower)
    p = json.loads((tmp_path / "c.json").read_text())
    p["controller"]["inputs"] = ["x", "y"]
    p.pop("checksum")
    write_checksummed_json(tmp_path / "bad.json", p)
    with pytest.raises(ExportFileError, match="inputs"):
        load_export(tmp_path / "bad.json", expected_model_hash=None)


def test_channels_must_match(follower):
    t = table_for_subject("audu2014")
    if t.names == follower.channel_names:
        pytest.skip("same channel names")
    with pytest.raises(ValueError, match="same channels"):
        CombinedExport(follower, make_ann(t, outputs=list(t.names[:2]), seed=2))


@needs_gcc
def test_compiled_c_agrees_with_python(combined, nat, tmp_path):
    save_export(combined, tmp_path / "c.json")
    e = load_export(tmp_path / "c.json", expected_model_hash=None)
    exe = build_combined_harness(e, tmp_path)
    assert build_combined_harness.last_warnings == ""
    inp = _inputs(np.random.default_rng(11), e)
    c_pw, c_flags = run_combined_harness(exe, inp, e.n_channels, tmp_path)
    py = [e.step(*row) for row in inp]
    py_pw, py_flags = np.array([p for p, _ in py]), np.array([f for _, f in py])
    assert np.array_equal(c_flags, py_flags) and c_flags[:4].tolist() == [1] * 4
    assert np.max(np.abs(c_pw - py_pw)) <= 1e-9
    assert np.all((c_pw >= nat.pw_min) & (c_pw <= nat.pw_max))
    ff = np.array([e.feedforward.step(r[0], r[1])[0] for r in inp[:3000]])
    acting = np.any(np.abs(c_pw[:3000] - ff) > 1e-9, axis=1)      # the C follower sums term by term: last bits
    # no deviation, just inside the deadband, zero: the feed-forward; at the deadband's edge and beyond: more
    assert not acting[[4, 6, 8]].any() and not acting[9:1009].any() and acting[[5, 7]].all()
    assert acting[1009:].mean() > 0.5                 # random deviations: the feedback adds stimulation
    written = write_combined_c(e, tmp_path / "out", stimulator=Stimulator(nat))
    names = {Path(p).name for p in written}
    assert {"pm_combined.c", "pm_combined.h", "pm_combined_ff.c", "pm_combined_fb.c", "pm_combined_safety.c",
            "pm_combined_harness.c"} <= names
    assert "pm_combined_step" in combined_c_sources(e, "pm_combined")["pm_combined.h"]
