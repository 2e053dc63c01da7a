"""The stimulator's safety layer in generated C, compiled and checked frame for frame against the Stimulator."""

import re

import numpy as np
import pytest

from posturemap.export import (REC_COMMAND, REC_MISSING, REC_STAMPED, SAFETY_SCHEMA_VERSION, build_safety_harness,
                               run_safety_harness, safety_c_sources, safety_payload, safety_records,
                               stimulator_reference)
from posturemap.infra.artifacts import canonical_checksum
from posturemap.stimulation import Flag, Stimulator

from tests.export.helpers import needs_gcc
from tests.stimulation.time_oracle import REFUSED, expected_watchdog, rate_time, time_rule

N_FRAMES = 100_000
FAST_MATH_FLAGS = [("-O2", "-std=c99", "-ffast-math"), ("-Ofast", "-std=c99"), ("-O2", "-std=c99", "-ffinite-math-only")]
SPECIAL_PW = [np.nan, np.inf, -np.inf, 1e300, -1e308, 5e-324, -0.0, 250.0 + 1e-9, -1e-300]
GLITCH_S = 1e9                                # a clock glitch: a frame stamped far in the future


def _frame_times(stim, n, rng, t0):
    """20-Hz frame times with jitter, repeats, gaps longer than the watchdog timeout, gaps at and just beyond
    the largest trusted gap, persistent jumps forward and back (the clock really moved: re-sync), and frames
    whose time is bad on its own: NaN/inf, backwards, one-frame and few-frame glitches to t + 1e9."""
    wd, gap = stim.watchdog_timeout_s, stim.max_frame_gap_s
    dt = np.choose(rng.choice(9, n, p=[0.78, 0.08, 0.03, 0.05, 0.02, 0.01, 0.01, 0.01, 0.01]),
                   [np.full(n, 0.05), rng.uniform(0, 0.05, n), np.zeros(n), rng.uniform(1.01 * wd, 6 * wd, n),
                    np.full(n, wd), np.full(n, gap), np.full(n, gap * (1 + 1e-12)), rng.uniform(1.5, 1e4, n),
                    -rng.uniform(0.5, 1e3, n)])
    t = t0 + np.cumsum(dt)
    back = rng.random(n) < 0.01
    t[back] -= rng.uniform(1e-6, 0.3, back.sum())                   # backwards when the last frame was later
    t[rng.random(n) < 0.005] += GLITCH_S                            # one-frame glitches
    for k in np.nonzero(rng.random(n) < 0.002)[0]:                  # glitches lasting 2-4 frames
        t[k:k + rng.integers(2, 5)] += GLITCH_S
    bad_t = rng.random(n) < 0.01
    t[bad_t] = rng.choice([np.nan, np.inf, -np.inf, -1.0], bad_t.sum())
    return t


def _hostile_sequence(stim, n, seed, t0=0.0):
    """Safety-harness records from ``t0`` s, starting before the controller does (missing updates): the frame
    times of :func:`_frame_times`, outages of missing or all-NaN updates, commands beyond the limits,
    NaN/inf/huge entries, smooth stretches (frames that are not rate limited) and timestamps fresh, exactly at
    the timeout, stale, in the future (beyond and within the slack) or not finite."""
    rng = np.random.default_rng(seed)
    nch, lo, hi, wd = len(stim.table), stim.pw_min, stim.pw_max, stim.watchdog_timeout_s
    t = _frame_times(stim, n, rng, t0)
    phase = rng.uniform(0, 2 * np.pi, nch)
    smooth = lo + (hi - lo) * (0.5 + 0.5 * np.sin(np.outer(np.nan_to_num(t), rng.uniform(0.05, 0.6, nch)) + phase))
    cmds = np.where((rng.random(n) < 0.5)[:, None], smooth, rng.uniform(lo - 40, hi + 40, (n, nch)))
    special = np.nonzero(rng.random(n) < 0.1)[0]
    for k in special:
        cmds[k, rng.choice(nch, rng.integers(1, 4), replace=False)] = rng.choice(SPECIAL_PW, 1)
    kind = rng.choice([REC_MISSING, REC_COMMAND, REC_STAMPED], n, p=[0.1, 0.6, 0.3])
    for k in np.nonzero(rng.random(n) < 0.01)[0]:                   # outages: the controller stops or sends NaN
        m = rng.integers(3, 16)
        if rng.random() < 0.5:
            kind[k:k + m] = REC_MISSING
        else:
            cmds[k:k + m] = np.nan
    kind[:4] = REC_MISSING                                          # the watchdog counts from the first frame
    lag = np.choose(rng.choice(6, n, p=[0.70, 0.05, 0.10, 0.07, 0.03, 0.05]),
                    [rng.uniform(0, 0.8 * wd, n), np.full(n, wd), rng.uniform(wd, 3 * wd, n),
                     -rng.uniform(1e-6, 0.05, n), np.full(n, -5e-10), rng.choice([np.nan, np.inf, -np.inf], n)])
    with np.errstate(invalid="ignore"):                             # inf - inf: a NaN stamp, refused too
        return safety_records(t, kind, t - lag, cmds)


def _safety_configs(nat):
    rng = np.random.default_rng(8)
    return {"default": Stimulator(nat),
            "hold": Stimulator(nat, baseline_pw_us=nat.pw_min + 0.3 * (nat.pw_max - nat.pw_min),
                               rate_limit_us_per_s=rng.uniform(125.0, 2000.0, len(nat)), watchdog_timeout_s=0.1,
                               on_missing="hold", frame_period_s=0.04, max_frame_gap_s=0.5)}


def check_frames_keep_the_contract(stim, t, flags, pw):
    """The contract on the frames themselves (C or Python): limits; per frame at most rate * h (min(dt, P) on a
    good frame, P min(1, P / timeout) toward the baseline on a bad-time frame);
    BAD_TIME exactly on the bad frame times; WATCHDOG exactly when the stimulator time since the last valid
    command exceeds the timeout (:mod:`tests.stimulation.time_oracle`)."""
    verdicts = time_rule(t, stim.frame_period_s, stim.max_frame_gap_s)
    bad = np.array([v[0] for v in verdicts])
    h = np.array(rate_time(verdicts, stim.frame_period_s, stim.watchdog_timeout_s))
    assert np.array_equal((flags & Flag.BAD_TIME) != 0, bad)
    assert np.all((pw >= stim.pw_min) & (pw <= stim.pw_max))
    step = np.abs(np.diff(np.vstack([stim.baseline, pw]), axis=0))
    assert np.all(step <= stim.rate_limit_us_per_s * h[:, None] + 1e-9)
    refused = sum(int(Flag[name]) for name in REFUSED)
    wd = expected_watchdog(verdicts, (flags & refused) == 0, stim.watchdog_timeout_s)
    assert np.array_equal((flags & Flag.WATCHDOG) != 0, [fires for _, fires in wd])
    return verdicts


@needs_gcc
@pytest.mark.parametrize("config, flags", [("default", ("-O2", "-std=c99")), ("hold", ("-O2", "-std=c99")),
                                           ("default", ("-O3", "-march=native", "-std=c99"))],
                         ids=["default", "hold", "default-O3-native"])
def test_compiled_safety_layer_agrees_with_stimulator(config, flags, nat, tmp_path):
    stim = _safety_configs(nat)[config]
    exe = build_safety_harness(stim, tmp_path, "pm_safety", flags=flags)
    assert build_safety_harness.last_warnings == ""            # -std=c99 -Wall -Wextra -pedantic: clean
    src = (tmp_path / "pm_safety.c").read_text()
    assert re.findall(r"#include\s*(\S+)", src) == ["<math.h>", "<stddef.h>", "<stdint.h>", "<string.h>",
                                                     '"pm_safety.h"']
    rec = _hostile_sequence(stim, N_FRAMES, *((17, 0.0) if config == "default" else (18, 1234.5)))
    c_seq, c_rc, c_flags, c_pw = run_safety_harness(exe, rec, len(nat), tmp_path)
    p_seq, p_rc, p_flags, p_pw = stimulator_reference(stim, rec)
    assert len(c_pw) == len(rec) >= 100_000
    # every frame time makes a frame, in both layers, frame by frame identical
    assert np.all(c_rc == 0) and np.all(p_rc == 0)
    assert np.array_equal(c_seq, np.arange(len(rec))) and np.array_equal(p_seq, c_seq)
    assert np.array_equal(c_flags, p_flags)
    assert np.max(np.abs(c_pw - p_pw)) == 0.0
    # the sequence reached every case: every flag the C layer can raise, clean frames, each kind of bad time
    for f in Flag:
        if f.value and f != Flag.BAD_INPUT:                   # (a C command always has N entries)
            assert np.count_nonzero(c_flags & f) > 100, f.name
    assert np.count_nonzero(c_flags == 0) > 1000
    t = rec[:, 0]
    verdicts = check_frames_keep_the_contract(stim, t, c_flags, c_pw)
    bad = np.array([v[0] for v in verdicts])
    resync = np.array([v[2] for v in verdicts])
    prev = np.concatenate([[np.nan], t[:-1]])
    with np.errstate(invalid="ignore"):
        cases = {"not finite": ~np.isfinite(t), "repeated": t == prev, "backwards": t < prev,
                 "glitch": t > GLITCH_S, "huge gap": (t - prev > stim.max_frame_gap_s) & (t < GLITCH_S)}
        at_gap = ~bad & (t - prev == stim.max_frame_gap_s)
    for name, where in cases.items():
        assert np.count_nonzero(bad & where) > 50, name
    assert np.count_nonzero(resync) > 100 and np.count_nonzero(at_gap) > 10
    # after a glitch the clock runs on: most frames right after a one-frame glitch are good again
    after = np.nonzero(bad[:-1] & (t[:-1] > GLITCH_S) & (t[1:] < GLITCH_S))[0] + 1
    assert np.mean(~bad[after]) > 0.8
    # watchdog frames move toward the baseline: the first one after a long gap, and onward
    wd = (c_flags & Flag.WATCHDOG) != 0
    dist = np.max(np.abs(c_pw - stim.baseline), axis=1)
    before = np.concatenate([[0.0], dist[:-1]])
    assert np.all(dist[wd] <= before[wd] + 1e-12)
    # a bad frame time moves toward the baseline too
    assert np.all(dist[bad & ~wd] <= before[bad & ~wd] + 1e-12)


@needs_gcc
@pytest.mark.parametrize("flags", FAST_MATH_FLAGS, ids=["ffast-math", "Ofast", "ffinite-math-only"])
def test_compiled_safety_layer_refuses_fast_math(flags, nat, tmp_path):
    """Under -ffast-math the compiler may assume no NaN: the NaN checks vanish (on v2: 8,326 flag disagreements
    in 1e5 frames, 250 us apart).  The generated C refuses to compile."""
    with pytest.raises(RuntimeError, match="refuses -ffast-math"):
        build_safety_harness(Stimulator(nat), tmp_path, "pm_safety", flags=flags)


@needs_gcc
def test_compiled_safety_nan_checks_survive_fast_math_by_their_bit_pattern(nat, tmp_path):
    """Defence in depth, if the refusal is defeated (the macros undefined): the NaN / inf tests read the bit
    pattern, so NaN commands, NaN frame times and NaN stamps are still refused and the watchdog still fires
    -- every refusal flag as in Python, and the output within the limits."""
    stim = _safety_configs(nat)["default"]
    flags = ("-O2", "-std=c99", "-ffast-math", "-U__FAST_MATH__", "-U__FINITE_MATH_ONLY__", "-Wno-builtin-macro-redefined")
    exe = build_safety_harness(stim, tmp_path, "pm_safety", flags=flags)
    rec = _hostile_sequence(stim, 20_000, 19)
    _, _, c_flags, c_pw = run_safety_harness(exe, rec, len(nat), tmp_path)
    _, _, p_flags, p_pw = stimulator_reference(stim, rec)
    safety = int(Flag.NAN_INPUT | Flag.MISSING_UPDATE | Flag.WATCHDOG | Flag.STALE_INPUT | Flag.BAD_TIME)
    assert np.array_equal(c_flags & safety, p_flags & safety)
    assert np.count_nonzero(c_flags & Flag.NAN_INPUT) > 100
    assert np.all((c_pw >= stim.pw_min) & (c_pw <= stim.pw_max))
    assert np.max(np.abs(c_pw - p_pw)) < 1e-6


def test_safety_sources_embed_the_stimulator(nat):
    stim = _safety_configs(nat)["hold"]
    src = safety_c_sources(stim, "pm_safety")
    h, c = src["pm_safety.h"], src["pm_safety.c"]
    defines = dict(re.findall(r"#define PM_SAFETY_FLAG_(\w+) (\d+)u", h))
    assert {k: int(v) for k, v in defines.items()} == {f.name: f.value for f in Flag if f.value}
    assert f"Parameters checksum (sha256): {canonical_checksum(safety_payload(stim))}" in h
    assert "#define PM_SAFETY_N_CHANNELS 22" in h and "int pm_safety_step(pm_safety_state *s, double t" in h
    for name, values in [("rate_limit_us_per_s", stim.rate_limit_us_per_s), ("baseline_us", stim.baseline),
                         ("pw_min_us", nat.pw_min), ("pw_max_us", nat.pw_max)]:
        m = re.search(rf"const double pm_safety_{name}\[N\] = \{{([^}}]*)\}}", c)
        assert [float(v) for v in m.group(1).split(",")] == list(values), name      # round-trip exact
    payload = safety_payload(stim)
    assert payload["schema_version"] == SAFETY_SCHEMA_VERSION == 3       # v3: bad-time frames' bounded step
    assert payload["bad_time_step_s"] == stim.bad_time_step_s == 0.04 * 0.04 / 0.1
    assert f"const double pm_safety_bad_time_step_s = {stim.bad_time_step_s!r};" in c
    assert (payload["frame_period_s"], payload["max_frame_gap_s"]) == (0.04, 0.5)
    assert "const double pm_safety_frame_period_s = 0.04;" in c and "const double pm_safety_max_frame_gap_s = 0.5;" in c
    assert "ERR_TIME" not in h + c and "rate_limit_us_per_frame" not in payload
    assert "/* hold */" in c and "/* hold */" not in safety_c_sources(Stimulator(nat))["pm_safety.c"]
    assert safety_c_sources(Stimulator(nat)) != safety_c_sources(Stimulator(nat, watchdog_timeout_s=0.2))
    assert safety_c_sources(Stimulator(nat)) != safety_c_sources(Stimulator(nat, max_frame_gap_s=2.0))
    with pytest.raises(TypeError, match="Stimulator"):
        safety_c_sources(nat)
    with pytest.raises(ValueError, match="identifier"):
        safety_c_sources(stim, "pm-safety")


@needs_gcc
@pytest.mark.slow
@pytest.mark.parametrize("config", ["default", "hold"])
def test_compiled_safety_layer_agrees_on_a_million_frames(config, nat, tmp_path):
    """The 1e6-frame version of the comparison (about a minute each): every frame identical, within the contract."""
    stim = _safety_configs(nat)[config]
    exe = build_safety_harness(stim, tmp_path, "pm_safety")
    rec = _hostile_sequence(stim, 1_000_000, *((17, 0.0) if config == "default" else (18, 1234.5)))
    c_seq, c_rc, c_flags, c_pw = run_safety_harness(exe, rec, len(nat), tmp_path)
    p_seq, p_rc, p_flags, p_pw = stimulator_reference(stim, rec)
    assert np.all(c_rc == 0) and np.array_equal(c_seq, p_seq) and np.array_equal(c_flags, p_flags)
    assert np.max(np.abs(c_pw - p_pw)) == 0.0
    check_frames_keep_the_contract(stim, rec[:, 0], c_flags, c_pw)
