"""Stimulator output: safety layer, adapters, file and UDP sinks, replay."""

import json
import threading
import time

import numpy as np
import pytest

from posturemap.stimulation.channels import channel_table
from posturemap.muscles.hill import SEED002_MUSCLES
from posturemap.stimulation.replay import LogError, check_log, main as replay_main, read_log, summarise
from posturemap.stimulation import (ActivationAdapter, CsvSink, Flag, Frame, FrameFormatError, JsonlSink, Mailbox,
                                   Stimulator, UdpReceiver, UdpSink, decode_udp, encode_udp,
                                   pulse_widths_from_normalised, run_loop, table_for_subject)


@pytest.fixture(scope="module")
def nat():
    return table_for_subject("nataraj2012")


@pytest.fixture(scope="module")
def audu():
    return table_for_subject("audu2014")


def test_shipped_tables(nat, audu):
    assert len(nat) == 22 and nat["RQU"].pw_min_us == 140.0 and nat["RGS"].pw_max_us == 50.0
    # seed 002's 16 muscles, two of them co-activating others (Gartman et al. 2008), plus soleus: 18 channels
    assert len(audu) == 18
    assert set(SEED002_MUSCLES) <= set(audu.muscle_names())
    assert {"latgas_r", "perlong_r", "pertert_r", "soleus_r"} <= set(audu.muscle_names())
    assert set(dict(audu["RMG"].muscles)) == {"medgas_r", "latgas_r", "perlong_r"}
    assert all(c.kind == "implanted" for c in audu.channels)


def test_construction_is_validated(nat):
    with pytest.raises(ValueError, match="baseline"):
        Stimulator(nat, baseline_pw_us=np.zeros(22))            # RQU's standing minimum is 140 us
    with pytest.raises(ValueError, match="baseline"):
        Stimulator(nat, baseline_pw_us=np.zeros(3))
    with pytest.raises(ValueError, match="rate_limit"):
        Stimulator(nat, rate_limit_us_per_frame=0.0)
    with pytest.raises(ValueError, match="watchdog"):
        Stimulator(nat, watchdog_timeout_s=float("nan"))
    with pytest.raises(ValueError, match="on_missing"):
        Stimulator(nat, on_missing="ignore")
    with pytest.raises(ValueError, match="rate_limit_us_per_s"):
        Stimulator(nat, rate_limit_us_per_s=[1.0] * 21 + [-1.0])
    with pytest.raises(ValueError, match="not both"):
        Stimulator(nat, rate_limit_us_per_s=1000.0, rate_limit_us_per_frame=50.0)
    for kw in ({"frame_period_s": 0.0}, {"frame_period_s": True}, {"max_frame_gap_s": float("inf")},
               {"max_frame_gap_s": 0.01}, {"frame_period_s": 5.0}, {"max_frame_gap_s": 1e300}):
        with pytest.raises(ValueError, match="frame"):
            Stimulator(nat, **kw)


@pytest.mark.parametrize("kw, match", [
    ({"watchdog_timeout_s": 1e308}, "watchdog"),             # finite, but a watchdog that never fires
    ({"watchdog_timeout_s": "0.15"}, "watchdog"),
    ({"rate_limit_us_per_s": "1000"}, "rate_limit_us_per_s"),
    ({"rate_limit_us_per_s": ["1000"] * 22}, "rate_limit_us_per_s"),
    ({"rate_limit_us_per_s": [True] * 22}, "rate_limit_us_per_s"),
    ({"rate_limit_us_per_s": [1000.0] * 3}, "rate_limit_us_per_s"),
    ({"rate_limit_us_per_frame": "50"}, "rate_limit_us_per_frame"),
    ({"baseline_pw_us": ["150"] * 22}, "baseline"),
], ids=["watchdog-1e308", "watchdog-str", "rate-str", "rate-strs", "rate-bools", "rate-len", "per-frame-str",
        "baseline-strs"])
def test_constructor_refuses_unusable_numbers(nat, kw, match):
    with pytest.raises(ValueError, match=match):
        Stimulator(nat, **kw)


@pytest.mark.parametrize("cmd", [["200"] * 22, np.array(["200"] * 22, dtype=object), np.array(["200"] * 22),
                                 [True] * 22, np.ones(22, dtype=bool), [200.0] * 21 + [True],
                                 np.full(22, 200 + 0j), [10**400] * 22, [[200.0]] * 22, {"RGS": 200.0}],
                         ids=["strs", "object-strs", "str-array", "bools", "bool-array", "one-bool", "complex",
                              "huge-int", "nested", "dict"])
def test_commands_that_are_not_real_numbers_are_bad_input(nat, cmd):
    """``step(0.5, ["200"] * 22)`` must not drive 200 us, nor ``[True] * 22`` 1 us: BAD_INPUT, baseline."""
    stim = Stimulator(nat, rate_limit_us_per_s=1e6)
    stim.step(0.0, nat.pw_min)
    f = stim.step(0.05, cmd)
    assert f.flags == Flag.BAD_INPUT, f.flags
    np.testing.assert_array_equal(f.pulse_widths_us, nat.pw_min)


@pytest.mark.parametrize("cmd", [[200] * 22, np.full(22, 200, dtype=np.int16), np.full(22, 200.0, dtype=object),
                                 tuple([np.float32(200.0)] * 22), np.full(22, 200, dtype=np.uint8)],
                         ids=["ints", "int16", "object-floats", "float32s", "uint8"])
def test_commands_of_real_numbers_of_any_type_are_used(nat, cmd):
    stim = Stimulator(nat, rate_limit_us_per_s=1e6)
    stim.step(0.0, nat.pw_min)
    f = stim.step(0.05, cmd)
    assert f.flags & ~(Flag.CLIPPED_LOW | Flag.CLIPPED_HIGH | Flag.RATE_LIMITED) == Flag.NONE
    np.testing.assert_array_equal(f.pulse_widths_us, np.clip(200.0, nat.pw_min, nat.pw_max))


def test_rate_limit_and_bounds(nat):
    stim = Stimulator(nat, rate_limit_us_per_frame=20.0)           # the older per-frame spelling: 400 us/s
    np.testing.assert_allclose(stim.rate_limit_us_per_s, 400.0)
    target = nat.pw_max
    frames = [stim.step(0.05 * k, target) for k in range(20)]
    pw = np.array([f.pulse_widths_us for f in frames])
    assert np.all(np.abs(np.diff(np.vstack([nat.pw_min, pw]), axis=0)) <= 20.0 + 1e-12)
    assert Flag.RATE_LIMITED in frames[0].flags and frames[-1].flags == Flag.NONE
    np.testing.assert_array_equal(pw[-1], nat.pw_max)
    assert [f.seq for f in frames] == list(range(20))
    # below the standing minimum and above the maximum: clipped, flagged, never crossed
    f = stim.step(1.0, np.full(22, -1000.0))
    assert Flag.CLIPPED_LOW in f.flags and Flag.RATE_LIMITED in f.flags
    for k in range(20):
        f = stim.step(1.05 + 0.05 * k, np.zeros(22))
    np.testing.assert_array_equal(f.pulse_widths_us, nat.pw_min)     # RQU stays at 140 us, RHS at 119 us, ...
    f = stim.step(2.05, np.full(22, 1e9))
    assert Flag.CLIPPED_HIGH in f.flags and max(f.pulse_widths_us) <= 250.0


def test_nan_missing_bad_and_stale_fall_back_to_baseline(nat):
    stim = Stimulator(nat, rate_limit_us_per_s=1e6)             # fast enough to jump in 10 ms
    high = nat.pw_max
    assert stim.step(0.0, high).pulse_widths_us == tuple(high)
    cmd = high.copy()
    cmd[3] = np.nan
    for t, c, kw, flag in [(0.05, cmd, {}, Flag.NAN_INPUT), (0.10, None, {}, Flag.MISSING_UPDATE),
                           (0.15, np.ones(5), {}, Flag.BAD_INPUT), (0.20, ["a"] * 22, {}, Flag.BAD_INPUT),
                           (0.25, high, {"command_t": 0.0}, Flag.STALE_INPUT),
                           (0.30, high, {"command_t": 0.5}, Flag.STALE_INPUT)]:
        stim.step(t - 0.01, high)                  # a valid frame in between, so the watchdog stays quiet
        f = stim.step(t, c, **kw)
        assert flag in f.flags and Flag.WATCHDOG not in f.flags, (t, f.flags)
        np.testing.assert_array_equal(f.pulse_widths_us, nat.pw_min)   # baseline = standing minimum
    f = stim.step(0.4, high, command_t=0.39)
    assert f.pulse_widths_us == tuple(high)
    # a command time that is not a real number: a flagged baseline frame, never an exception
    for k, ct in enumerate(["x", [0.41], object(), True, 10**400, None]):
        stim.step(0.405 + 0.01 * k, high)
        f = stim.step(0.41 + 0.01 * k, high, command_t=ct)
        if ct is None:
            assert f.flags == Flag.NONE and f.pulse_widths_us == tuple(high)
        else:
            assert f.flags & ~Flag.RATE_LIMITED == Flag.BAD_INPUT, (ct, f.flags)
            np.testing.assert_array_equal(f.pulse_widths_us, nat.pw_min)
    # (a bad frame time is a frame too: tests below)
    f = stim.step(0.3, high)
    assert f.flags == Flag.BAD_TIME and f.pulse_widths_us == tuple(nat.pw_min)


BAD_TIME_TARGETS = Flag.BAD_TIME | Flag.RATE_LIMITED


def _at(stim, t, cmd=None, **kw):
    f = stim.step(t, cmd, **kw)
    return f, np.array(f.pulse_widths_us)


def test_a_clock_glitch_does_not_latch_the_output(nat):
    """t = 1e9 once: that frame moves toward baseline (flagged); later frames after the last good time run as
    before; the watchdog still fires when the commands stop."""
    cmd = (nat.pw_min + nat.pw_max) / 2
    stim = Stimulator(nat)
    for k in range(40):
        stim.step(0.05 * k, cmd)
    assert stim.pulse_widths_us.tolist() == cmd.tolist()
    f, pw = _at(stim, 1e9, cmd)
    assert f.flags == BAD_TIME_TARGETS and f.t == 1e9
    # toward the baseline by the bounded exception: 1/3 of a nominal frame (P / watchdog = 0.05 / 0.15)
    np.testing.assert_allclose(np.abs(cmd - pw), np.minimum(cmd - nat.pw_min, 50.0 / 3))
    frames = [stim.step(0.05 * k, cmd) for k in range(40, 50)]     # the clock continues from 1.95 s
    assert all(Flag.BAD_TIME not in f.flags and Flag.WATCHDOG not in f.flags for f in frames)
    assert frames[0].flags == Flag.NONE and frames[0].pulse_widths_us == tuple(cmd)   # 16.7 us back in one frame
    assert frames[-1].flags == Flag.NONE
    flags = [stim.step(0.05 * k, None).flags for k in range(50, 56)]       # the controller stops: watchdog
    assert [Flag.WATCHDOG in f for f in flags] == [False, False, False, True, True, True]
    # in C: tests/export/test_c_safety.py (the same streams, frame by frame)


@pytest.mark.parametrize("bad_t", [float("nan"), float("inf"), -float("inf"), 0.5, 1.0, "x", None, 10**400],
                         ids=["nan", "inf", "-inf", "backwards", "repeated", "str", "None", "huge-int"])
def test_bad_frame_times_are_flagged_frames(nat, bad_t):
    cmd = nat.pw_max
    stim = Stimulator(nat, rate_limit_us_per_s=200.0)              # 10 us per 50-ms frame
    for k in range(21):
        stim.step(0.05 * k, cmd)                                   # up to t = 1.0 s
    before = stim.pulse_widths_us
    f, pw = _at(stim, bad_t, cmd)
    assert f.flags == BAD_TIME_TARGETS and f.seq == 21
    assert np.isnan(f.t) == (not isinstance(bad_t, float) or np.isnan(bad_t))
    np.testing.assert_allclose(before - pw, np.minimum(before - nat.pw_min, 10.0 / 3))   # a third of a frame down
    f, pw2 = _at(stim, 1.05, cmd)                                  # 1.05 s is after the last good time (1.0 s)
    assert f.flags & ~Flag.RATE_LIMITED == Flag.NONE
    np.testing.assert_allclose(pw2 - pw, np.minimum(cmd - pw, 10.0))


def test_rate_limit_is_per_second_of_stimulator_time(nat):
    top = nat.pw_max
    stim = Stimulator(nat)                                          # 1000 us/s
    assert np.all(stim.rate_limit_us_per_s == 1000.0) and np.all(stim.max_step_us == 50.0)
    # five frames at one instant: the first moves one nominal frame (50 us); the repeats are BAD_TIME and
    # only go back toward the baseline, by a third of a nominal frame each (the bounded exception)
    frames = [stim.step(0.0, top) for _ in range(5)]
    lgs = nat.names.index("LGS")                                    # 0-250 us
    np.testing.assert_allclose([f.pulse_widths_us[lgs] for f in frames], [50.0, 100 / 3, 50 / 3, 0.0, 0.0],
                               atol=1e-12)
    assert all(f.flags & Flag.BAD_TIME for f in frames[1:])
    # frames 10 ms apart: 10 us each; a gap of 0.5 s (within the trusted gap): still one nominal frame, 50 us
    stim.reset()
    pw = [np.array(stim.step(0.01 * k, top).pulse_widths_us) for k in range(6)]
    np.testing.assert_allclose(np.diff(pw, axis=0)[:, lgs], 10.0)
    f, after = _at(stim, 0.55, top)
    assert f.flags == Flag.RATE_LIMITED and np.isclose(after[lgs] - pw[-1][lgs], 50.0)


@pytest.mark.parametrize("repeat", ["same-t", "nan", "backwards"])
def test_frames_whose_time_does_not_advance_move_at_most_the_bounded_exception(nat, repeat):
    """With baseline 125 us and the output at 0, three frames at one t must not raise stimulation 0 -> 125 us
    in 0 s: a bad-time frame moves only toward the baseline, one nominal frame per watchdog timeout's worth
    of frames (here 3 frames: 50 us in all), and a command sent with it is never followed."""
    lgs = nat.names.index("LGS")                                    # 0-250 us
    base = nat.pw_min.copy()
    base[lgs] = 125.0
    stim = Stimulator(nat, baseline_pw_us=base, rate_limit_us_per_s=1e6)
    for k in range(3):
        stim.step(0.05 * k, nat.pw_min)                             # drive LGS to 0
    assert stim.pulse_widths_us[lgs] == 0.0
    stim = Stimulator(nat, baseline_pw_us=base)                     # the default 1000 us/s, watchdog 0.15 s
    stim._pw[lgs] = 0.0
    stim.step(1.0, nat.pw_min)                                      # one good frame at t = 1 s: holds 0 us
    bad_t = {"same-t": 1.0, "nan": float("nan"), "backwards": 0.5}[repeat]
    frames = [stim.step(bad_t, nat.pw_max) for _ in range(3)]
    assert all(Flag.BAD_TIME in f.flags for f in frames)
    np.testing.assert_allclose([f.pulse_widths_us[lgs] for f in frames], [50 / 3, 100 / 3, 50.0], atol=1e-12)
    # 50 repeats never pass the baseline and never follow the command (pw_max)
    frames = [stim.step(bad_t, nat.pw_max) for _ in range(50)]
    assert max(f.pulse_widths_us[lgs] for f in frames) == 125.0
    assert stim.bad_time_step_s == pytest.approx(0.05 / 3)
    assert Stimulator(nat, watchdog_timeout_s=0.02).bad_time_step_s == 0.05   # never more than one frame


def test_a_real_clock_jump_re_syncs_with_the_watchdog_on(nat):
    """The clock really moved (a pause of 100 s): one BAD_TIME frame, then the new time base is accepted; the
    time since the last valid command is unknown, so the watchdog fires until a fresh command arrives."""
    cmd = (nat.pw_min + nat.pw_max) / 2
    stim = Stimulator(nat, on_missing="hold")
    for k in range(20):
        stim.step(0.05 * k, cmd)
    assert stim.step(100.0, None).flags & Flag.BAD_TIME
    f = stim.step(100.05, None)
    assert Flag.BAD_TIME not in f.flags and Flag.WATCHDOG in f.flags     # the held command is not resumed
    assert Flag.WATCHDOG in stim.step(100.10, None).flags
    f = stim.step(100.15, cmd, command_t=100.14)
    assert f.flags & ~Flag.RATE_LIMITED == Flag.NONE
    # going back to the old base costs two frames again; a huge jump back works the same way
    assert stim.step(1.0, cmd).flags & Flag.BAD_TIME and not stim.step(1.05, cmd).flags & Flag.BAD_TIME


def test_a_stream_of_bad_times_still_trips_the_watchdog(nat):
    """Every frame at the same time (a stuck clock): each counts one nominal frame, so the watchdog fires
    after its timeout's worth of frames and the output reaches the baseline at the rate limit."""
    stim = Stimulator(nat, on_missing="hold")
    stim.step(0.0, nat.pw_max)
    frames = [stim.step(0.0, nat.pw_max) for _ in range(10)]
    assert all(Flag.BAD_TIME in f.flags for f in frames)
    assert [Flag.WATCHDOG in f.flags for f in frames] == [False] * 3 + [True] * 7       # 4 x 0.05 s > 0.15 s
    np.testing.assert_array_equal(frames[-1].pulse_widths_us, nat.pw_min)


def test_watchdog_and_hold_mode(nat):
    cmd = (nat.pw_min + nat.pw_max) / 2
    stim = Stimulator(nat, rate_limit_us_per_frame=1000.0, watchdog_timeout_s=0.15, on_missing="hold")
    stim.step(0.0, cmd)
    held = [stim.step(0.05 * k, None) for k in range(1, 6)]
    for f in held[:3]:                                  # 0.05, 0.10, 0.15 s: zero-order hold
        assert f.flags == Flag.MISSING_UPDATE and f.pulse_widths_us == tuple(cmd)
    for f in held[3:]:                                  # 0.20, 0.25 s: the watchdog takes over
        assert Flag.WATCHDOG in f.flags and f.pulse_widths_us == tuple(nat.pw_min)
    f = stim.step(0.30, cmd)
    assert f.flags == Flag.NONE and f.pulse_widths_us == tuple(cmd)
    # baseline mode: a controller that only ever sends NaN trips the watchdog too
    stim = Stimulator(nat, watchdog_timeout_s=0.1)
    flags = [stim.step(0.05 * k, np.full(22, np.nan)).flags for k in range(5)]
    assert all(Flag.NAN_INPUT in f for f in flags)
    assert [Flag.WATCHDOG in f for f in flags] == [False, False, False, True, True]


def test_activation_adapter(nat, audu):
    rng = np.random.default_rng(3)
    names = SEED002_MUSCLES + ("recfem_r", "recfem_l", "addlong_r", "addlong_l")
    ad = ActivationAdapter(nat, names)
    assert ad.unstimulated == ()
    # the shared erector spinae: implanted 0.6 + surface 0.4, each recruited a/1.0
    j_imp, j_surf = nat.names.index("RES"), nat.names.index("RESs")
    m = names.index("ercspn_r")
    assert ad.gain[j_imp, m] == ad.gain[j_surf, m] == 1.0
    for _ in range(50):
        a = rng.uniform(0, 1, len(names))
        pw = ad(a)
        assert np.all((pw >= nat.pw_min) & (pw <= nat.pw_max))
        got = nat.activations(pw, names)
        free = [i for i, n in enumerate(names) if all(
            nat.pw_min[j] < pw[j] < nat.pw_max[j] for j, c in enumerate(nat.channels) if n in dict(c.muscles))]
        np.testing.assert_allclose(got[free], a[free], atol=1e-12)   # where no limit interferes, exactly a
    # a muscle on a lone 0.6-share channel: recruitment a/0.6, capped at 1
    t2 = channel_table([{"name": "ES", "muscles": {"ercspn_r": 0.6}, "kind": "implanted", "amplitude_mA": 2.0,
                         "pw_min_us": 0.0, "pw_max_us": 250.0}])
    ad2 = ActivationAdapter(t2, ["ercspn_r", "medgas_r"])
    assert ad2.unstimulated == ("medgas_r",)
    np.testing.assert_allclose(ad2.recruitment([0.3, 1.0]), [0.5])
    np.testing.assert_allclose(ad2.recruitment([0.9, 0.0]), [1.0])
    assert np.isnan(ad2([np.nan, 0.0])).all()          # NaN passes to the stimulator, which flags it
    with pytest.raises(ValueError, match="activations"):
        ad2([0.1])
    # the vectorised adapter is Channel.pulse_width_for of the recruitment, channel by channel
    for a in [rng.uniform(-0.2, 1.2, len(names)), np.where(rng.random(len(names)) < 0.5, 0.0, 0.3)]:
        r = ad.recruitment(a)
        np.testing.assert_array_equal(ad(a), [c.pulse_width_for(x) for c, x in zip(nat.channels, r)])
    # no activation wanted: every channel at its standing minimum (not at its recruitment threshold)
    np.testing.assert_array_equal(ad(np.zeros(len(names))), nat.pw_min)
    np.testing.assert_array_equal(ad(np.full(len(names), -0.5)), nat.pw_min)
    assert ActivationAdapter(nat, ["medgas_r"])([0.0])[nat.names.index("RRF")] == 0.0     # unmapped: pw_min
    # audu: every channel follows its muscles (RMG drives medgas + latgas + perlong, RTA tibant + pertert)
    names = audu.muscle_names()
    pw = ActivationAdapter(audu, names)(np.full(len(names), 0.5))
    np.testing.assert_allclose(pw, 20.0 + 0.5 * 180.0)


def test_normalised_adapter(nat):
    w = np.linspace(0, 1, 22)
    np.testing.assert_array_equal(pulse_widths_from_normalised(nat, w), nat.pulse_widths_from_normalised(w))
    pw = pulse_widths_from_normalised(nat, [1.0, 0.5], output_channels=["LTA", "RQU"])
    assert pw[nat.names.index("LTA")] == 125.0 and pw[nat.names.index("RQU")] == 195.0
    others = [i for i, n in enumerate(nat.names) if n not in ("LTA", "RQU")]
    np.testing.assert_array_equal(pw[others], nat.pw_min[others])
    with pytest.raises(KeyError):
        pulse_widths_from_normalised(nat, [1.0], output_channels=["XX"])


def _run_with_sinks(table, sinks, n=30):
    rng = np.random.default_rng(7)
    with Stimulator(table, sinks=sinks) as stim:
        frames = []
        for k in range(n):
            c = rng.choice(4)
            cmd = None if c == 0 else (np.full(len(table), np.nan) if c == 1 else rng.uniform(0, 300, len(table)))
            frames.append(stim.step(0.05 * k, cmd))
    return frames


@pytest.mark.parametrize("sink_cls, ext", [(CsvSink, "csv"), (JsonlSink, "jsonl")])
def test_file_logs_round_trip_exactly(nat, tmp_path, sink_cls, ext):
    path = tmp_path / f"log.{ext}"
    frames = _run_with_sinks(nat, [sink_cls(path)])
    log = read_log(path)
    assert log.format == ext and log.channel_names == nat.names and not log.truncated
    assert log.frames == frames                       # exact floats, same flags and seq
    s = summarise(log)
    assert s["frames"] == 30 and s["seq_gaps"] == 0 and s["flag_counts"]["RATE_LIMITED"] > 0
    assert check_log(log, nat) == []
    # an interrupted write: the partial last line is dropped and reported
    text = path.read_text()
    path.write_text(text[:-7])
    log = read_log(path)
    assert log.truncated and log.frames == frames[:-1]
    # a damaged line in the middle is an error naming the line
    lines = text.split("\n")
    lines[5] = lines[5][: len(lines[5]) // 2]
    path.write_text("\n".join(lines))
    with pytest.raises(LogError, match=":6"):
        read_log(path)


def test_log_readers_refuse_foreign_files(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(LogError, match="not a stimulator CSV"):
        read_log(p)
    p.write_text(json.dumps({"schema": "other"}) + "\n")
    with pytest.raises(LogError, match="not a stimulator log"):
        read_log(p)
    p.write_text("t_s,seq,flags,flag_names,A_us\n0.0,0,1,WATCHDOG,10.0\n")   # flags 1 is NAN_INPUT
    with pytest.raises(LogError, match="do not match"):
        read_log(p)
    with pytest.raises(LogError, match="cannot read"):
        read_log(tmp_path / "missing.csv")


def test_udp_codec():
    f = Frame(1.25, 7, (0.0, 140.0, 250.0, 33.3), Flag.NAN_INPUT | Flag.RATE_LIMITED)
    data = encode_udp(f)
    assert len(data) == 24 + 4 * 4 + 4 and data[:4] == b"PMSF"
    g = decode_udp(data)
    assert (g.t, g.seq, g.flags) == (f.t, f.seq, f.flags)
    np.testing.assert_allclose(g.pulse_widths_us, f.pulse_widths_us, rtol=1e-7)   # float32 on the wire
    for bad, msg in [(data[:-1], "does not hold"), (b"XXXX" + data[4:], "magic"), (data[:10], "shorter"),
                     (data[:4] + b"\x02" + data[5:], "version"),
                     (data[:30] + bytes([data[30] ^ 1]) + data[31:], "CRC")]:
        with pytest.raises(FrameFormatError, match=msg):
            decode_udp(bad)


def test_udp_stream_to_loopback_receiver(nat):
    with pytest.raises(ValueError, match="loopback"):
        UdpSink(9, host="8.8.8.8")
    with UdpReceiver() as rx:
        sink = UdpSink(rx.port)
        frames = _run_with_sinks(nat, [sink], n=25)
        got = rx.receive_n(25, timeout=5.0)
        assert sink.sent == 25 and sink.errors == 0
        assert [g.seq for g in got] == [f.seq for f in frames] and rx.lost == 0
        for g, f in zip(got, frames):
            assert g.t == f.t and g.flags == f.flags
            np.testing.assert_allclose(g.pulse_widths_us, f.pulse_widths_us, rtol=1e-7, atol=1e-5)
        # garbage and a skipped frame: rejected and counted
        tx = UdpSink(rx.port)
        tx._sock.sendto(b"garbage", ("127.0.0.1", rx.port))
        tx.write(Frame(9.0, frames[-1].seq + 3, tuple(nat.pw_min), Flag.NONE))
        g = rx.receive(timeout=2.0)
        assert g.seq == frames[-1].seq + 3 and rx.rejected == 1 and rx.lost == 2
        assert rx.receive(timeout=0.05) is None
        tx.close()


def test_real_time_loop_watchdog_when_the_controller_stops(nat):
    """The stimulator ticks at its own rate; after the controller thread dies it falls back to baseline."""
    stim = Stimulator(nat, rate_limit_us_per_frame=1000.0, watchdog_timeout_s=0.06, on_missing="hold")
    box, cmd = Mailbox(), (nat.pw_min + nat.pw_max) / 2
    t0 = time.monotonic()

    def controller():                   # sends 5 updates at ~50 Hz, then "hangs"
        for _ in range(5):
            box.put(cmd, time.monotonic())
            time.sleep(0.02)
    th = threading.Thread(target=controller)
    th.start()
    frames = run_loop(stim, box, n_frames=16, period_s=0.02)
    th.join(timeout=2.0)
    assert time.monotonic() - t0 < 3.0
    assert any(f.pulse_widths_us == tuple(cmd) for f in frames[:6])
    assert all(Flag.WATCHDOG in f.flags for f in frames[-5:])
    assert frames[-1].pulse_widths_us == tuple(nat.pw_min)


def test_replay_command(nat, tmp_path, capsys):
    path = tmp_path / "run.jsonl"
    frames = _run_with_sinks(nat, [JsonlSink(path)])
    assert replay_main([str(path), "--check", "nataraj2012", "--rate-limit", "1000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 30 and out["violations"] == 0
    with UdpReceiver() as rx:
        assert replay_main([str(path), "--udp", str(rx.port), "--speed", "0", "--head", "2"]) == 0
        got = rx.receive_n(30, timeout=5.0)
    assert [g.seq for g in got] == [f.seq for f in frames]
    assert "30 frames" in capsys.readouterr().out
    # a log that breaks the limits: a pulse width above LTA's 125 us and a jump beyond the rate limit
    bad = tmp_path / "bad.csv"
    with Stimulator(nat, rate_limit_us_per_frame=1000.0, sinks=[CsvSink(bad)]) as stim:
        stim.step(0.0, nat.pw_max)
    lines = bad.read_text().split("\n")
    cells = lines[1].split(",")
    cells[4 + nat.names.index("LTA")] = "200.0"
    lines[1] = ",".join(cells)
    bad.write_text("\n".join(lines))
    assert replay_main([str(bad), "--check", "nataraj2012", "--rate-limit", "1000"]) == 1
    err = capsys.readouterr().err
    assert "LTA = 200.0 us outside" in err and "changed by" not in err     # one frame: no rate to check
    assert replay_main([str(tmp_path / "nothing.csv")]) == 2
