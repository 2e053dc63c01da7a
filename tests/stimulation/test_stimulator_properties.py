"""Property tests: whatever the controller sends, the stimulator's output stays safe."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from posturemap.export import AccelFeedbackExport, PostureFollowerExport
from posturemap.muscles.hill import SEED002_MUSCLES
from posturemap.posture.polymap import fit_polynomial_map
from posturemap.stimulation import (ActivationAdapter, Flag, Frame, FrameFormatError, Stimulator, decode_udp,
                                   encode_udp, table_for_subject)

from tests.stimulation.time_oracle import REFUSED, expected_watchdog, rate_time, time_rule

TABLE = table_for_subject("nataraj2012")
N = len(TABLE)
LO, HI = TABLE.pw_min, TABLE.pw_max
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
wild = st.one_of(any_float, st.sampled_from([1e308, -1e308, 1e-320, 0.0, -0.0, 125.0, 250.0, 251.0, -1.0]))
not_real = st.sampled_from(["x", [0.1], (0.1,), object(), True, 10**400, {"t": 0.0}])
command = st.one_of(
    st.none(),                                                        # missing update
    st.lists(st.floats(-50, 300), min_size=N, max_size=N),            # plausible, sometimes out of bounds
    st.lists(wild, min_size=N, max_size=N),                           # NaN, inf, huge
    st.lists(st.floats(0, 250), min_size=0, max_size=N + 3),          # wrong length
    st.just("not a command"),
    st.lists(st.booleans(), min_size=N, max_size=N),                  # bools are not pulse widths
    st.lists(st.sampled_from(["200", "nan", b"1"]), min_size=N, max_size=N),   # nor strings
)
lag = st.one_of(st.none(), st.floats(-1.0, 0.3), any_float, not_real)   # command_t = t - lag (or not a number)
# the stimulator's clock: normal steps (0 = a repeated time), gaps (some beyond the largest trusted gap),
# persistent jumps of the real clock (re-sync), one-frame glitches, and times that are not finite or not real
time_event = st.one_of(
    st.tuples(st.just("dt"), st.floats(0.0, 0.2)),
    st.tuples(st.just("gap"), st.floats(0.2, 3.0)),
    st.tuples(st.just("jump"), st.floats(-1e4, 1e4)),
    st.tuples(st.just("glitch"), st.sampled_from([1e9, -1e9, 1e300, -0.01])),
    st.tuples(st.just("bad"), st.sampled_from([math.nan, math.inf, -math.inf, "x", None, 10**400])),
)
step = st.tuples(time_event, command, lag)


def _frame_time(clock, event):
    """The frame's time and the clock after it (a glitch or a bad time does not move the real clock)."""
    kind, v = event
    if kind in ("dt", "gap", "jump"):
        return clock + v, clock + v
    return (clock + v if kind == "glitch" else v), clock


def _command_t(t, lag_):
    if lag_ is None or not isinstance(lag_, float):
        return lag_
    return t - lag_ if isinstance(t, float) else 0.0


def _run(stim, steps, t0=0.0):
    """Step ``stim`` through ``steps``; check every frame against the contract; the frames, times, verdicts."""
    clock, times, frames = t0, [], []
    for event, cmd, lag_ in steps:
        t, clock = _frame_time(clock, event)
        frames.append(stim.step(t, cmd, command_t=_command_t(t, lag_)))
        times.append(t)
    verdicts = time_rule(times, stim.frame_period_s, stim.max_frame_gap_s)
    pw = np.array([f.pulse_widths_us for f in frames])
    flags = np.array([int(f.flags) for f in frames])
    h = np.array(rate_time(verdicts, stim.frame_period_s, stim.watchdog_timeout_s))   # each frame's rate-limit time
    # always inside the channel limits
    assert np.all(np.isfinite(pw)) and np.all(pw >= LO) and np.all(pw <= HI)
    # never faster than the rate limit per second of stimulator time: per frame, and over every window
    path = np.vstack([stim.baseline, pw])
    H = np.concatenate([[0.0], np.cumsum(h)])
    for i in range(len(path)):
        assert np.all(np.abs(path[i:] - path[i]) <= np.outer(H[i:] - H[i], stim.rate_limit_us_per_s) + 1e-9)
    # a bad-time frame moves only toward the baseline (the bounded exception: no time is known to have passed)
    dist = np.abs(path - stim.baseline)
    bad_t = np.array([v[0] for v in verdicts])
    assert np.all(np.diff(dist, axis=0)[bad_t] <= 1e-12)
    # BAD_TIME exactly on the bad frame times; the watchdog exactly when its timeout of stimulator time passed
    assert np.array_equal((flags & Flag.BAD_TIME) != 0, [v[0] for v in verdicts])
    refused = sum(int(Flag[name]) for name in REFUSED)
    wd = expected_watchdog(verdicts, (flags & refused) == 0, stim.watchdog_timeout_s)
    assert np.array_equal((flags & Flag.WATCHDOG) != 0, [fires for _, fires in wd])
    for (bad, _, _), f, (_, cmd, lag_) in zip(verdicts, frames, steps):
        shaped = cmd is not None and not isinstance(cmd, str) and len(cmd) == N
        typed = shaped and not any(isinstance(x, (bool, str, bytes)) for x in cmd)
        if not bad and shaped and not typed:
            assert f.flags & ~(Flag.WATCHDOG | Flag.RATE_LIMITED) == Flag.BAD_INPUT, f.flags
        shaped = typed
        if not bad and shaped and not all(map(math.isfinite, cmd)):
            assert Flag.NAN_INPUT in f.flags
        if not bad and shaped and all(map(math.isfinite, cmd)) and lag_ is not None and not isinstance(lag_, float):
            assert Flag.BAD_INPUT in f.flags                           # a command time that is not a number
    return frames, times, verdicts, wd


@settings(SETTINGS, max_examples=400)
@given(st.lists(step, min_size=1, max_size=40), st.sampled_from(["baseline", "hold"]),
       st.floats(10.0, 1600.0), st.floats(0.01, 0.5), st.floats(0.01, 0.1), st.floats(1.0, 20.0),
       st.sampled_from([0.0, 1e6]))
def test_any_command_and_time_stream_gives_safe_frames(steps, mode, rate, timeout, period, gap_frames, t0):
    stim = Stimulator(TABLE, rate_limit_us_per_s=rate, watchdog_timeout_s=timeout, on_missing=mode,
                      frame_period_s=period, max_frame_gap_s=period * gap_frames)
    frames = _run(stim, steps, t0)[0]
    assert [f.seq for f in frames] == list(range(len(frames)))


stopped = st.tuples(time_event, st.one_of(st.none(), st.just([math.nan] * N), st.just([1.0, 2.0]),
                                          st.just("not a command")), st.one_of(st.none(), not_real, st.just(5.0)))


@SETTINGS
@given(st.integers(1, 30), st.lists(stopped, min_size=1, max_size=80), st.floats(100.0, 2000.0),
       st.sampled_from(["baseline", "hold"]))
def test_stopped_commands_reach_baseline_within_watchdog_and_ramp(n_on, after, rate, mode):
    """Valid commands, then none (missing, NaN, malformed, stale or unreadable, under any time stream): once the
    watchdog has fired, every frame moves toward the baseline, which is reached when the frames' rate-limit
    time sum(min(dt, P)) since then covers the distance / rate -- for frames at most P apart, by
    watchdog timeout + ramp seconds of stimulator time after the last valid command."""
    stim = Stimulator(TABLE, rate_limit_us_per_s=rate, watchdog_timeout_s=0.15, on_missing=mode)
    on = [(("dt", 0.05), list(HI), None)] * n_on
    frames, _, verdicts, wd = _run(stim, on + after)
    pw = np.array([f.pulse_widths_us for f in frames])
    dist = np.abs(pw - stim.baseline)
    fired = [k for k in range(n_on, len(frames)) if wd[k][1]]
    if not fired:                                      # too few frames: the watchdog's timeout has not passed
        assert wd[-1][0] <= 0.15 + 1e-9
        return
    k0 = fired[0]
    assert fired == list(range(k0, len(frames)))       # no valid command: it stays on
    assert np.all(np.diff(dist[k0 - 1:], axis=0) <= 1e-12)
    ramp = np.max(dist[k0 - 1] / stim.rate_limit_us_per_s)
    h = np.array(rate_time(verdicts[k0:], stim.frame_period_s, stim.watchdog_timeout_s))
    done = np.cumsum(h) >= ramp * (1 + 1e-12)
    assert np.all(dist[k0:][done] <= 1e-9)


rng = np.random.default_rng(0)
_x, _y = rng.uniform(-0.02, 0.2, 200), rng.uniform(-0.1, 0.1, 200)
FOLLOWER = PostureFollowerExport.from_map(fit_polynomial_map(
    _x, _y, rng.uniform(-0.5, 1.5, (200, 16)), 3, SEED002_MUSCLES, "1", kind="activation_map"), TABLE)
ANN = AccelFeedbackExport.from_arrays(
    TABLE, W1=rng.normal(size=(18, 2)) * 3, b1=rng.normal(size=18), W2=rng.normal(size=(22, 18)),
    b2=rng.normal(size=22),
    x_min=[-2.0, -1.5], x_max=[1.5, 1.5], y_min=np.zeros(22), y_max=np.ones(22),
    dmax={"front": 1.5, "back": 2.0, "left": 1.5, "right": 1.5},
    polygon=[[1.5, 0.0], [0.0, 1.5], [-2.0, 0.0], [0.0, -1.5]])


@SETTINGS
@given(wild, wild)
@pytest.mark.parametrize("ctrl", [FOLLOWER, ANN], ids=["follower", "ann"])
def test_exported_controllers_stay_in_bounds(ctrl, a, b):
    pw, flags = ctrl.step(a, b)
    assert np.all(pw >= LO) and np.all(pw <= HI)
    assert flags == (0 if math.isfinite(a) and math.isfinite(b) else 1)


@SETTINGS
@given(st.lists(st.floats(-1e6, 1e6), min_size=20, max_size=20))
def test_activation_adapter_stays_in_bounds(acts):
    names = SEED002_MUSCLES + ("recfem_r", "recfem_l", "addlong_r", "addlong_l")
    pw = ActivationAdapter(TABLE, names)(np.array(acts))
    assert np.all(pw >= LO) and np.all(pw <= HI)


@SETTINGS
@given(st.floats(-1e9, 1e9), st.integers(0, 2**32 - 1), st.lists(st.floats(0, 250), min_size=1, max_size=32),
       st.integers(0, 255), st.data())
def test_udp_frames_round_trip_and_any_flipped_bit_is_caught(t, seq, pw, flags, data):
    raw = encode_udp(Frame(t, seq, tuple(pw), Flag(flags)))
    back = decode_udp(raw)
    assert (back.t, back.seq, int(back.flags)) == (t, seq, flags)
    np.testing.assert_allclose(back.pulse_widths_us, pw, rtol=1e-7, atol=1e-30)
    i, bit = data.draw(st.integers(0, len(raw) - 1)), data.draw(st.integers(0, 7))
    bad = bytearray(raw)
    bad[i] ^= 1 << bit
    with pytest.raises(FrameFormatError):
        decode_udp(bytes(bad))
