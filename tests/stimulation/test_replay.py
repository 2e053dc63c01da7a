"""posturemap.stimulation.replay: --check catches non-finite and backwards logs; bad options exit 2 with a message."""

import json

import numpy as np
import pytest

from posturemap.stimulation import CsvSink, JsonlSink, Stimulator, table_for_subject
from posturemap.stimulation.replay import main, read_log, sequence_steps, summarise


@pytest.fixture(scope="module")
def nat():
    return table_for_subject("nataraj2012")


@pytest.fixture
def csv_log(tmp_path, nat):
    path = tmp_path / "stim.csv"
    with Stimulator(nat, sinks=[CsvSink(path)]) as stim:
        for k in range(6):
            stim.step(0.05 * k, nat.pw_min)
    return path


def _edit(path, row, column, value):
    lines = path.read_text().split("\n")
    cells = lines[row].split(",")
    cells[column] = value
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines))


@pytest.mark.parametrize("row, column, value, words", [
    (3, 5, "nan", "pulse width nan is not a finite number"),
    (3, 0, "nan", "time nan is not a finite number"),
    (4, 0, "0.01", "time runs backwards, 0.01 s after 0.1"),
])
def test_check_refuses_nan_and_backwards_times(csv_log, capsys, row, column, value, words):
    assert main([str(csv_log), "--check", "nataraj2012"]) == 0
    capsys.readouterr()
    _edit(csv_log, row, column, value)
    assert main([str(csv_log), "--check", "nataraj2012", "--json"]) == 1
    out = capsys.readouterr()
    assert words in out.err
    json.loads(out.out)                           # still valid JSON (no NaN literal)


def test_duplicate_sequence_numbers_are_not_four_billion_gaps(csv_log):
    _edit(csv_log, 3, 1, "1")                     # frame seq 2 logged as 1 again
    summary = summarise(read_log(csv_log))
    assert summary["seq_duplicates"] == 1 and summary["seq_gaps"] == 1 and summary["seq_backwards"] == 0
    assert sequence_steps([5, 4, 5]) == {"gaps": 0, "duplicates": 0, "backwards": 1}
    assert sequence_steps([2**32 - 1, 0, 2]) == {"gaps": 1, "duplicates": 0, "backwards": 0}


@pytest.mark.parametrize("args, words", [(["--udp", "70000"], "port 70000 is outside 1..65535"),
                                         (["--udp", "x"], "not a port number"),
                                         (["--speed", "nan"], "speed must be a finite number")])
def test_bad_options_exit_2_with_a_message(csv_log, capsys, args, words):
    with pytest.raises(SystemExit) as exc:
        main([str(csv_log)] + args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err


def test_udp_replay_defaults_to_loopback_and_host_is_explicit(tmp_path, nat, capsys):
    from posturemap.stimulation.sinks import UdpReceiver
    path = tmp_path / "stim.jsonl"
    with Stimulator(nat, sinks=[JsonlSink(path)]) as stim:
        for k in range(4):
            stim.step(0.05 * k, nat.pw_min)
    with UdpReceiver() as rx:
        assert main([str(path), "--udp", str(rx.port), "--speed", "0", "--json"]) == 0
        assert len(rx.receive_n(4, timeout=3.0)) == 4
    assert json.loads(capsys.readouterr().out)["udp_sent"] == 4
    with UdpReceiver() as rx:                     # --host: the explicit choice of another address
        assert main([str(path), "--udp", str(rx.port), "--speed", "0", "--host", "127.0.0.2"]) == 0
    assert main([str(path), "--udp", "9", "--host", "not-an-address"]) == 2
    assert "not an IP address" in capsys.readouterr().err


def _log_of(tmp_path, nat, frames, name="made.csv"):
    """A CSV log holding ``frames`` ((t, seq, pulse widths) as given, flags none)."""
    from posturemap.stimulation import Frame
    path = tmp_path / name
    sink = CsvSink(path)
    sink.start(nat.names)
    for t, seq, pw in frames:
        sink.write(Frame(t, seq, tuple(float(x) for x in pw)))
    sink.close()
    return path


def test_a_duplicated_frame_is_a_violation(csv_log, capsys):
    lines = csv_log.read_text().split("\n")
    csv_log.write_text("\n".join(lines[:4] + [lines[3]] + lines[4:]))      # frame 2 logged twice
    assert main([str(csv_log), "--check", "nataraj2012"]) == 1
    assert "sequence number repeated (a duplicated frame)" in capsys.readouterr().err


def test_the_rate_is_checked_by_default_and_per_second_of_frame_time(tmp_path, nat, capsys):
    """Without --rate-limit there was no rate check; with it the check was per frame, so 50-us steps 1 ms apart
    (50,000 us/s) passed.  The default is the stimulator's contract: 1000 us/s over min(dt, 0.05 s)."""
    lo = nat.pw_min
    lgs = nat.names.index("LGS")
    up = lambda k, d: lo + np.eye(len(lo))[lgs] * d * k
    fast = _log_of(tmp_path, nat, [(0.001 * k, k, up(k, 50.0)) for k in range(5)], "fast.csv")
    assert main([str(fast)]) == 1
    err = capsys.readouterr().err
    assert "LGS changed by 50 us in 0.001 s (allowed 1 us at 1000 us/s)" in err
    assert main([str(fast), "--rate-limit", "60000"]) == 0                  # the stimulator it came from, maybe
    capsys.readouterr()
    jump = _log_of(tmp_path, nat, [(0.0, 0, lo), (0.05, 1, up(1, 250.0))], "jump.csv")
    assert main([str(jump), "--check", "nataraj2012"]) == 1
    assert "allowed 50 us" in capsys.readouterr().err
    slow = _log_of(tmp_path, nat, [(0.05 * k, k, up(k, 50.0)) for k in range(5)], "slow.csv")
    assert main([str(slow), "--check", "nataraj2012"]) == 0


def test_a_stimulator_log_with_stuck_and_jumping_times_passes(tmp_path, nat):
    """The check is the stimulator's own contract: frames of a real Stimulator under repeated times, gaps,
    jumps and re-syncs (the bounded exception toward the baseline included) pass it."""
    rng = np.random.default_rng(4)
    path = tmp_path / "real.jsonl"
    t = 0.0
    with Stimulator(nat, sinks=[JsonlSink(path)]) as stim:
        for k in range(3000):
            t += rng.choice([0.05, 0.0, 0.01, 0.3, 2.0, 50.0], p=[0.6, 0.15, 0.1, 0.08, 0.05, 0.02])
            stim.step(t, rng.uniform(nat.pw_min - 20, nat.pw_max + 20) if rng.random() < 0.8 else None)
    flags = [f.flags for f in read_log(path)]
    assert sum(1 for f in flags if f & 256) > 100                          # BAD_TIME frames are in the log
    assert main([str(path), "--check", "nataraj2012"]) == 0


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0", "x"])
def test_a_rate_limit_that_disables_the_check_is_refused(csv_log, capsys, value):
    with pytest.raises(SystemExit) as exc:
        main([str(csv_log), "--rate-limit", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--rate-limit" in err and "Traceback" not in err


@pytest.mark.parametrize("header", ['"channels": 5', '"channels": []', '"channels": [1, 2]', '"x": 1'],
                         ids=["int", "empty", "ints", "missing"])
def test_a_jsonl_header_without_channel_names_is_one_line(tmp_path, capsys, header):
    from posturemap.stimulation.sinks import LOG_SCHEMA, LOG_SCHEMA_VERSION
    path = tmp_path / "bad.jsonl"
    path.write_text(f'{{"schema": "{LOG_SCHEMA}", "schema_version": {LOG_SCHEMA_VERSION}, {header}}}\n')
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert "'channels' must list the channel names" in err and "Traceback" not in err and len(err.splitlines()) == 1
