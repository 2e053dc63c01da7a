"""The ScienceMode2 sink against the emulated RehaStim2 (a pseudo-terminal): packets, device limits, arming,
what the device receives, and the stop command on every fault."""
from __future__ import annotations

import io
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from posturemap.stimulation import Stimulator, channel_table
from posturemap.stimulation.device_limits import (REHASTIM2, DeviceLimitError, DeviceMap, DeviceModel,
                                                  load_device_map, plan_stimulation)
from posturemap.stimulation.device_session import device_session, drive
from posturemap.stimulation.emulator import RehaStim2Emulator
from posturemap.stimulation.sciencemode import (Command, DeviceDisconnected, DeviceRefused, DeviceTimeout,
                                                NotArmedError, PacketReader, ScienceModeSink, crc8, decode_packet,
                                                encode_packet, wire_pulses)

ROOT = Path(__file__).resolve().parents[2]


def _chan(name, muscle, pw_min=0.0, pw_max=250.0, amp=20.0, freq=20.0, kind="surface"):
    return {"name": name, "muscles": {muscle: 1.0}, "kind": kind, "amplitude_mA": amp, "pw_min_us": pw_min,
            "pw_max_us": pw_max, "frequency_hz": freq}


TABLE = channel_table([_chan("RSO", "soleus_r", pw_min=30.0), _chan("LSO", "soleus_l"),
                       _chan("RTA", "tibant_r", pw_max=200.0, amp=35.0), _chan("LTA", "tibant_l")])


def _map(*rows):
    return DeviceMap(DeviceModel.REHASTIM2, tuple(rows))


PLAN_MAP = _map({"channel": "RSO", "device_channel": 2}, {"channel": "LSO", "device_channel": 5, "current_mA": 12},
                {"channel": "RTA", "device_channel": 1})     # LTA is not connected


def _expected(plan, frame):
    """What the device must receive for a frame: per device channel (mode, pw, mA) -- floor to whole µs,
    off below the firmware's 20-µs floor."""
    out = {}
    for m in plan.mapped:
        w = math.floor(frame.pulse_widths_us[m.index] + 1e-9)
        out[m.device_channel] = (0, 0, 0) if w < 20 else (0, w, int(m.current_mA))
    return out


# --- packets -------------------------------------------------------------------------------------

def test_packets_are_the_bytes_pysciencemode_sends():
    # the same commands built by pysciencemode 1.1.5's packet_construction (s2mLab), which drives real RehaStim2s
    assert crc8(b"123456789") == 0xF4
    assert encode_packet(1, Command.WATCHDOG).hex() == "f0815c815701040f"
    assert encode_packet(1, Command.INIT_CHANNEL_LIST, [0, 5, 0, 1, 0, 98, 0]).hex() == \
        "f081ad815c011e000500010062000f"
    # pulse width 240 us (LSB 0xF0) and currents 10, 85 mA (0x0A, 0x55) must be stuffed
    assert encode_packet(1, Command.START_CHANNEL_LIST, [0, 0, 240, 10, 0, 1, 44, 85]).hex() == \
        "f081b281580120000081a5815f00012c81000f"
    assert encode_packet(7, Command.STOP_CHANNEL_LIST).hex() == "f081d0815707220f"


def test_every_byte_value_round_trips_and_bad_packets_are_dropped():
    data = bytes(range(256))[:120]
    good = encode_packet(0x0F, Command.START_CHANNEL_LIST, data)
    assert good.count(0xF0) == 1 and good.count(0x0F) == 1          # start and stop never inside
    p = decode_packet(good)
    assert (p.number, p.command, p.data) == (0x0F, Command.START_CHANNEL_LIST, data)
    corrupt = bytearray(encode_packet(3, Command.WATCHDOG))
    corrupt[-2] ^= 0x01
    reader = PacketReader()
    got = reader.feed(b"\x00\x12" + bytes(corrupt) + good[:10]) + reader.feed(good[10:])
    assert [q.number for q in got] == [0x0F] and reader.bad == 1
    # a checksum that stuffs to the stop (or start) byte: packets are split by their length, not by 0x0F
    odd = [encode_packet(n, Command.START_CHANNEL_LIST, b"\x00\x00\x64\x14") for n in (119, 226)]
    assert odd[0][2] == 0xF0 and odd[1][2] == 0x0F
    assert [q.number for q in PacketReader().feed(b"".join(odd * 2))] == [119, 226] * 2


# --- the plan: device limits before the port -----------------------------------------------------

@pytest.mark.parametrize("dmap, message", [
    (_map({"channel": "RSO", "device_channel": 9}), r"device_channel 9 outside 1\.\.8"),
    (_map({"channel": "XX", "device_channel": 1}), r"channel 'XX' is not in the subject's table"),
    (_map({"channel": "RSO", "device_channel": 1, "current_mA": 25}),
     r"RSO: current 25 mA outside \(0, 20\] mA .*amplitude_mA 20"),
    (_map({"channel": "RTA", "device_channel": 1, "current_mA": 12.5}), r"RTA: current 12\.5 mA is not a multiple"),
    (_map({"channel": "RSO", "device_channel": 1}, {"channel": "LSO", "device_channel": 1}),
     r"device channel 1 mapped twice"),
    (_map({"channel": "RSO", "device_channel": 1, "frequency_hz": 20}, {"channel": "LSO", "device_channel": 2,
                                                                         "frequency_hz": 15}),
     r"frequencies \[15\.0, 20\.0\] Hz cannot be given at once"),
    (_map({"channel": "RSO", "device_channel": 1, "frequency_hz": 200}), r"200 Hz needs a stimulation interval of 5 ms"),
    (_map({"channel": "RSO", "device_channel": 1, "frequency_hz": 30}), r"30 Hz needs a stimulation interval of 33\.3"),
])
def test_limit_conflicts_are_refused_naming_the_conflict(dmap, message):
    with pytest.raises(DeviceLimitError, match=message):
        plan_stimulation(TABLE, dmap)


def test_more_channels_than_the_device_are_refused_unless_mapped():
    many = channel_table([_chan(f"C{k}", m) for k, m in enumerate(
        ("soleus_r", "soleus_l", "tibant_r", "tibant_l", "vaslat_r", "vaslat_l", "glmax_r", "glmax_l", "medgas_r"))])
    with pytest.raises(DeviceLimitError, match=r"9 channels .* rehastim2 has 8: choose"):
        plan_stimulation(many)
    plan = plan_stimulation(many, _map({"channel": "C8", "device_channel": 3}))
    assert [m.channel for m in plan.mapped] == ["C8"] and len(plan.unmapped) == 8
    small = plan_stimulation(TABLE)            # 4 channels: the default map is channel k -> device channel k + 1
    assert [(m.channel, m.device_channel, m.current_mA) for m in small.mapped] == \
        [("RSO", 1, 20.0), ("LSO", 2, 20.0), ("RTA", 3, 35.0), ("LTA", 4, 20.0)]


def test_low_frequency_channels_and_the_init_packet():
    plan = plan_stimulation(TABLE, _map({"channel": "RSO", "device_channel": 1},
                                        {"channel": "LSO", "device_channel": 4, "frequency_hz": 5.0}))
    assert (plan.main_interval_ms, plan.low_frequency_factor) == (50.0, 3)
    with RehaStim2Emulator() as emu, Stimulator(TABLE, sinks=[ScienceModeSink(emu.port, plan, armed=True, **SLACK)]):
        pass
    s = emu.setups[0]
    assert (s.active, s.low_frequency, s.low_frequency_factor, s.main_interval_ms) == ((1, 4), (4,), 3, 50.0)


def test_limit_conflict_is_refused_before_the_port_is_opened(tmp_path):
    bad = _map({"channel": "RSO", "device_channel": 1, "current_mA": 60})
    # a port that cannot be opened: the plan's error comes first, so the port was never tried
    with pytest.raises(DeviceLimitError, match="current 60 mA"):
        with device_session(TABLE, "/nonexistent/ttyUSB9", bad, armed=True, out=io.StringIO()):
            pass
    with RehaStim2Emulator() as emu:
        with pytest.raises(DeviceLimitError):
            with device_session(TABLE, emu.port, bad, armed=True, out=io.StringIO()):
                pass
        time.sleep(0.1)
    assert emu.received == [] and not emu.connected


# --- arming ---------------------------------------------------------------------------------------

def test_nothing_is_sent_without_arming():
    plan = plan_stimulation(TABLE, PLAN_MAP)
    opened = []
    with RehaStim2Emulator() as emu:
        sink = ScienceModeSink(emu.port, plan, open_port=lambda p: opened.append(p))
        with pytest.raises(NotArmedError, match="not armed"):
            Stimulator(TABLE, sinks=[sink])
        lines = []

        class Out:
            def write(self, s):
                lines.append(s)

            def flush(self):
                pass
        with pytest.raises(NotArmedError):
            with device_session(TABLE, emu.port, PLAN_MAP, armed=False, out=Out()):
                pass
        time.sleep(0.1)
    assert opened == [] and emu.received == [] and not emu.connected
    text = "".join(lines)
    assert "NOT ARMED" in text and "device channel 5: LSO (surface) 12 mA" in text and "not connected" in text


# --- what the device receives --------------------------------------------------------------------

def test_recorded_pulses_equal_the_safety_layers_frames():
    rng = np.random.default_rng(35)
    plan = plan_stimulation(TABLE, PLAN_MAP)
    commands = []
    for k in range(80):                          # a hostile stream: jumps, out-of-range, NaN, missing
        kind = k % 8
        commands.append(None if kind == 5 else [math.nan] * 4 if kind == 6 else
                        list(rng.uniform(-100, 400, 4)) if kind in (0, 3) else list(rng.uniform(0, 250, 4)))
    with RehaStim2Emulator() as emu:
        with Stimulator(TABLE, sinks=[ScienceModeSink(emu.port, plan, armed=True, **SLACK)]) as stim:
            frames = [stim.step(0.05 * k, c, command_t=0.05 * k) for k, c in enumerate(commands)]
        assert emu.wait_for(lambda e: "STOP_CHANNEL_LIST" in e.commands())
    got = emu.updates()
    assert len(got) == len(frames) == 80
    assert got == [_expected(plan, f) for f in frames]
    # never above the safety layer, less than 1 us below it when on, off only below the 20-us floor
    for f, g in zip(frames, got):
        for m in plan.mapped:
            pw = f.pulse_widths_us[m.index]
            _, sent, mA = g[m.device_channel]
            assert sent <= pw + 1e-9 and (pw - sent < 1.0 if mA else pw < 20.0)
    assert {g[2][1] for g in got if g[2][2]} >= {30}            # RSO's standing minimum 30 us is sent
    assert emu.commands()[:2] == ["INIT_ACK", "INIT_CHANNEL_LIST"] and emu.commands()[-1] == "STOP_CHANNEL_LIST"


def test_a_frame_outside_the_table_is_not_sent():
    from posturemap.stimulation import Frame
    plan = plan_stimulation(TABLE, PLAN_MAP)
    with pytest.raises(Exception, match="not a safety-layer frame"):
        wire_pulses(plan, Frame(0.0, 0, (300.0, 0.0, 0.0, 0.0)))


def test_the_watchdog_takes_the_device_to_the_baseline_when_commands_stop():
    clock = {"t": 0.0}
    with RehaStim2Emulator() as emu:
        with device_session(TABLE, emu.port, PLAN_MAP, armed=True, out=io.StringIO(), **SLACK) as (stim, rep):
            drive(stim, lambda t: list(TABLE.pw_max) if t < 0.5 else None, 40, clock=lambda: clock["t"],
                  sleep=lambda s: clock.__setitem__("t", clock["t"] + 0.05))
    got = emu.updates()
    assert got[9][1] == (0, 200, 35)                       # RTA ramped to its maximum
    assert got[-1] == {1: (0, 0, 0), 2: (0, 30, 20), 5: (0, 0, 0)}  # baseline: RSO's minimum, the others off
    assert rep.stopped and emu.commands()[-1] == "STOP_CHANNEL_LIST"


# --- the stop command on every fault -------------------------------------------------------------

SLACK = {"ack_timeout_s": 1.0}      # the emulator is a thread in this process: give a loaded machine time


def _session(emu, **kw):
    return device_session(TABLE, emu.port, PLAN_MAP, armed=True, out=io.StringIO(), **{**SLACK, **kw})


def _run_until(stim, fault, at=5, n=20):
    for k in range(n):
        if k == at:
            fault()
        stim.step(0.05 * k, list(TABLE.pw_max), command_t=0.05 * k)
        time.sleep(0.005)


def _stop_after_last_update(emu):
    assert emu.wait_for(lambda e: "STOP_CHANNEL_LIST" in e.commands())
    c = emu.commands()
    return c[-1] == "STOP_CHANNEL_LIST" and "START_CHANNEL_LIST" in c and not emu.stimulating


def test_stop_on_a_device_error():
    with RehaStim2Emulator() as emu:
        with pytest.raises(DeviceRefused, match="electrode error"):
            with _session(emu) as (stim, _):
                _run_until(stim, lambda: emu.stimulation_error(-2))
        assert _stop_after_last_update(emu)
        assert len(emu.updates()) == 6 and emu.output == {}        # the 6th crossed the error packet


class ScriptedPort:
    """A port whose device answers each write from a script: (Init first) then one reply per packet."""
    def __init__(self, replies):
        self.written, self.replies, self.inbox = [], list(replies), encode_packet(0, Command.INIT, b"\x01")

    def write(self, data):
        self.written.append(decode_packet(data).command)
        if self.replies and self.written[-1] != Command.INIT_ACK:
            self.inbox += self.replies.pop(0)

    def read(self, timeout_s):
        data, self.inbox = self.inbox, b""
        return data

    def close(self):
        pass


def test_an_error_read_together_with_an_acknowledgement_is_not_lost():
    def ack(c):
        return encode_packet(1, c + 1, b"\x00")
    err = encode_packet(2, Command.STIMULATION_ERROR, bytes((0xFF,)))                  # -1: emergency switch
    port = ScriptedPort([ack(Command.INIT_CHANNEL_LIST), ack(Command.START_CHANNEL_LIST) + err])
    stim = Stimulator(TABLE, sinks=[ScienceModeSink("scripted", plan_stimulation(TABLE, PLAN_MAP), armed=True,
                                                    open_port=lambda p: port)])
    stim.step(0.0, None)
    with pytest.raises(DeviceRefused, match="emergency switch"):
        stim.step(0.05, None)
    # the second update was never sent: the error was found first, and the stop went out
    assert port.written == [Command.INIT_ACK, Command.INIT_CHANNEL_LIST, Command.START_CHANNEL_LIST,
                            Command.STOP_CHANNEL_LIST]


def test_a_device_restart_while_stimulating_stops_and_a_crossed_init_does_not():
    def ack(c):
        return encode_packet(1, c + 1, b"\x00")
    init = encode_packet(9, Command.INIT, b"\x01")
    # an Init repeated before the setup's acknowledgement is the announcement our InitAck crossed: ignored
    port = ScriptedPort([init + ack(Command.INIT_CHANNEL_LIST), init])
    stim = Stimulator(TABLE, sinks=[ScienceModeSink("scripted", plan_stimulation(TABLE, PLAN_MAP), armed=True,
                                                    open_port=lambda p: port)])
    with pytest.raises(DeviceRefused, match="the device restarted"):
        stim.step(0.0, None)
    assert port.written == [Command.INIT_ACK, Command.INIT_CHANNEL_LIST, Command.START_CHANNEL_LIST,
                            Command.STOP_CHANNEL_LIST]


def test_stop_on_an_acknowledgement_timeout():
    with RehaStim2Emulator() as emu:
        t0 = time.monotonic()
        with pytest.raises(DeviceTimeout, match="no acknowledgement of START_CHANNEL_LIST within 0.3 s"):
            with _session(emu, ack_timeout_s=0.3) as (stim, _):
                _run_until(stim, emu.stop_acking)
        assert time.monotonic() - t0 < 2.0
        assert _stop_after_last_update(emu)
        assert len(emu.updates()) == 6                             # the 6th was never acknowledged


@pytest.mark.parametrize("exc", [KeyboardInterrupt, ValueError])
def test_stop_on_ctrl_c_and_on_an_error_in_the_controller(exc):
    def boom():
        raise exc("from the controller")
    with RehaStim2Emulator() as emu:
        with pytest.raises(exc):
            with _session(emu) as (stim, rep):
                _run_until(stim, boom)
        assert _stop_after_last_update(emu) and rep.stopped
        assert len(emu.updates()) == 5


def test_unplugged_port_fails_at_once_and_the_device_watchdog_stops():
    with RehaStim2Emulator(watchdog_s=0.2) as emu:
        sink = ScienceModeSink(emu.port, plan_stimulation(TABLE, PLAN_MAP), armed=True, **SLACK)
        t0 = time.monotonic()
        with pytest.raises(DeviceDisconnected):
            with Stimulator(TABLE, sinks=[sink]) as stim:
                _run_until(stim, emu.unplug)
        assert time.monotonic() - t0 < 2.0 and not sink.connected
        # the stop could not reach an unplugged device: its own watchdog switched the outputs off
        assert emu.wait_for(lambda e: not e.stimulating, 1.0)
        assert [w for _, w in emu.events] == ["connected", "stimulating", "device_watchdog"]
        assert len(emu.updates()) == 5


_CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r})
    from tests.stimulation.test_sciencemode import TABLE, PLAN_MAP
    from posturemap.stimulation import Stimulator
    from posturemap.stimulation.device_limits import plan_stimulation
    from posturemap.stimulation.device_session import device_session
    from posturemap.stimulation.sciencemode import ScienceModeSink
    port, mode = sys.argv[1], sys.argv[2]
    if mode == "sigterm":
        with device_session(TABLE, port, PLAN_MAP, armed=True, ack_timeout_s=1.0) as (stim, _):
            for k in range(100000):
                stim.step(0.05 * k, list(TABLE.pw_max), command_t=0.05 * k)
                time.sleep(0.01)
    else:   # exit with the stimulator still open: only the atexit hook can stop the device
        stim = Stimulator(TABLE, sinks=[ScienceModeSink(port, plan_stimulation(TABLE, PLAN_MAP), armed=True,
                                                 ack_timeout_s=1.0)])
        for k in range(5):
            stim.step(0.05 * k, list(TABLE.pw_max), command_t=0.05 * k)
        print("exiting", flush=True)
""")


@pytest.mark.parametrize("mode", ["sigterm", "exit"])
def test_stop_on_sigterm_and_on_process_exit(mode):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with RehaStim2Emulator() as emu:
        child = subprocess.Popen([sys.executable, "-c", _CHILD.format(root=str(ROOT)), emu.port, mode], env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            if mode == "sigterm":
                if not emu.wait_for(lambda e: len(e.updates()) >= 5, 8.0):
                    child.kill()
                    pytest.fail(f"the child never stimulated: {child.communicate()[1][-2000:]} {emu.commands()}")
                child.send_signal(signal.SIGTERM)
            _, err = child.communicate(timeout=8)
        finally:
            child.kill()
        assert child.returncode == (143 if mode == "sigterm" else 0), err
        assert _stop_after_last_update(emu)
        assert len(emu.updates()) >= 5 if mode == "sigterm" else len(emu.updates()) == 5
        assert [w for _, w in emu.events] == ["connected", "stimulating", "stopped"]


# --- the map in TOML and the commands --------------------------------------------------------------

SUBJECT_TOML = """
[subject]
name = "bench"
height = 1.75
mass = 70.0
{channels}
[stimulator]
device = "rehastim2"
[[stimulator.channels]]
channel = "RTA"
device_channel = 1
current_mA = 30
[[stimulator.channels]]
channel = "RSO"
device_channel = 2
"""


def _subject_file(tmp_path):
    import tomllib  # noqa: F401  (the file must parse)
    chans = ""
    for c in TABLE.channels:
        m = c.muscles[0][0]
        chans += (f'[[subject.channels]]\nname = "{c.name}"\nmuscles = {{ {m} = 1.0 }}\nkind = "{c.kind}"\n'
                  f"amplitude_mA = {c.amplitude_mA}\npw_min_us = {c.pw_min_us}\npw_max_us = {c.pw_max_us}\n")
    path = tmp_path / "bench.toml"
    path.write_text(SUBJECT_TOML.format(channels=chans))
    return path


def test_the_map_in_the_subject_toml(tmp_path):
    from posturemap.config.subject import load_subject
    path = _subject_file(tmp_path)
    assert load_subject(path).name == "bench"          # the [stimulator] table does not upset the subject
    plan = plan_stimulation(TABLE, load_device_map(path))
    assert [(m.channel, m.device_channel, m.current_mA) for m in plan.mapped] == [("RTA", 1, 30.0), ("RSO", 2, 20.0)]
    assert plan.unmapped == ("LSO", "LTA") and plan.limits is REHASTIM2


def _cli(capsys, *args):
    """``posturemap ARGS`` in this process: (exit status, stdout)."""
    from posturemap.cli import main
    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().out


def test_replay_to_the_device_goes_through_the_safety_layer(tmp_path, capsys):
    from posturemap.stimulation import JsonlSink
    subject = _subject_file(tmp_path)
    log = tmp_path / "jump.jsonl"
    sink = JsonlSink(log)                      # a log whose pulse widths jump 0 -> 200 us in one frame
    sink.start(TABLE.names)
    from posturemap.stimulation import Frame
    for k in range(12):
        sink.write(Frame(0.05 * k, k, (30.0, 0.0, 0.0 if k < 2 else 200.0, 0.0)))
    sink.close()
    with RehaStim2Emulator() as emu:
        from posturemap.stimulation.replay import read_log, replay_device
        from posturemap.stimulation.adapters import table_for_subject
        out = io.StringIO()
        replay_device(read_log(log), table_for_subject(str(subject)), emu.port, load_device_map(subject), armed=True,
                      speed=0, out=out, **SLACK)
        out = out.getvalue()
        assert emu.wait_for(lambda e: "STOP_CHANNEL_LIST" in e.commands())
    rta = [u[1][1] for u in emu.updates()]    # device channel 1 = RTA at 30 mA
    assert rta == [0, 0, 50, 100, 150, 200, 200, 200, 200, 200, 200, 200]   # rate limited, not the jump
    assert "ARMED: will stimulate" in out and emu.commands()[-1] == "STOP_CHANNEL_LIST"
    with RehaStim2Emulator() as emu:           # the jump breaks the time-based rate limit: refused, nothing sent
        code, _ = _cli(capsys, "replay", str(log), "--rehastim", emu.port, "--check", str(subject), "--arm")
        time.sleep(0.1)
    assert code == 1 and emu.received == []
    ramp = tmp_path / "ramp.jsonl"             # within the rate limit (50 us per 50-ms frame = 1000 us/s)
    sink = JsonlSink(ramp)
    sink.start(TABLE.names)
    for k in range(12):
        sink.write(Frame(0.05 * k, k, (30.0, 0.0, min(200.0, 50.0 * max(0, k - 1)), 0.0)))
    sink.close()
    with RehaStim2Emulator() as emu:           # not armed: the plan, nothing sent
        code, out = _cli(capsys, "replay", str(ramp), "--rehastim", emu.port, "--check", str(subject))
        time.sleep(0.1)
    assert code == 0 and "NOT ARMED" in out and emu.received == []


def _follower(tmp_path):
    from posturemap.export import PostureFollowerExport, save_export
    from posturemap.stimulation import ActivationAdapter
    muscles = ("soleus_r", "soleus_l", "tibant_r", "tibant_l")
    coef = np.zeros((4, 3))
    coef[:, 0], coef[0, 1] = 0.3, 4.0            # soleus_r activation rises with the AP CoM (1/m)
    from posturemap.model.standing import human_model_hash
    e = PostureFollowerExport(1, coef, muscles, {"x_min": 0.0, "x_max": 0.1, "y_min": -0.05, "y_max": 0.05},
                              ActivationAdapter(TABLE, muscles).gain,
                              PostureFollowerExport._table_channels(TABLE, None),
                              {"model_hash": human_model_hash(_subject_file(tmp_path))})   # made for the bench body
    path = tmp_path / "follower.json"
    save_export(e, path)
    return e, path


def test_live_runs_an_exported_controller_on_a_simulated_and_a_logged_input(tmp_path):
    from posturemap.pipeline.live import run_live
    _, path = _follower(tmp_path)
    subject = _subject_file(tmp_path)
    clock = {"t": 0.0}
    fake = {"clock": lambda: clock["t"], "sleep": lambda s: clock.__setitem__("t", clock["t"] + 0.05)}
    with RehaStim2Emulator() as emu:
        rep = run_live(path, str(subject), emu.port, armed=True, duration_s=2.0, out=io.StringIO(),
                       log_path=tmp_path / "live.jsonl", **fake, **SLACK)
        assert emu.wait_for(lambda e: "STOP_CHANNEL_LIST" in e.commands())
    assert rep.frames == rep.device_updates == 40 and rep.stopped
    from posturemap.stimulation.replay import read_log
    frames = read_log(tmp_path / "live.jsonl").frames
    plan = plan_stimulation(TABLE, load_device_map(subject))
    assert emu.updates() == [_expected(plan, f) for f in frames]
    rso = [u[2][1] for u in emu.updates()]
    assert max(rso) > min(rso) + 20                          # the sway moves RSO's pulse width
    # a logged input that ends after 0.5 s: the watchdog then brings the device to the baseline
    csv = tmp_path / "com.csv"
    csv.write_text("t_s,com_x_m,com_y_m\n" + "".join(f"{0.05 * k},0.1,0.0\n" for k in range(11)))
    clock["t"] = 0.0
    with RehaStim2Emulator() as emu:
        run_live(path, str(subject), emu.port, armed=True, inputs=str(csv), duration_s=2.0,
                 out=io.StringIO(), **fake, **SLACK)
    assert emu.updates()[-1] == {1: (0, 0, 0), 2: (0, 30, 20)}


def test_live_cli_dry_run_and_the_emulator(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)                # the command's log goes to ./results/
    _, path = _follower(tmp_path)
    subject = _subject_file(tmp_path)
    code, out = _cli(capsys, "live", str(path), "--subject", str(subject), "--rehastim", "emulator",
                     "--duration", "0.3")
    assert code == 0 and "NOT ARMED" in out and "not armed" in out
    code, out = _cli(capsys, "live", str(path), "--subject", str(subject), "--rehastim", "emulator",
                     "--duration", "0.3", "--arm")
    assert code == 0
    assert '"STOP_CHANNEL_LIST": 1' in out and '"START_CHANNEL_LIST": 6' in out
    bad = tmp_path / "bad.toml"
    bad.write_text('[stimulator]\n[[stimulator.channels]]\nchannel = "RTA"\ndevice_channel = 1\ncurrent_mA = 40\n')
    code, out = _cli(capsys, "live", str(path), "--subject", str(subject), "--rehastim", "emulator",
                     "--device-map", str(bad), "--arm")
    assert code == 2 and "ARMED" not in out


def test_the_shipped_example_map_plans_for_audu2014():
    from posturemap.stimulation import table_for_subject
    plan = plan_stimulation(table_for_subject("audu2014"), load_device_map(ROOT / "examples" / "rehastim2_audu2014.toml"))
    assert [m.channel for m in plan.mapped] == ["RSO", "LSO", "RTA", "LTA", "RVL", "LVL", "RGM", "LGM"]
    assert len(plan.unmapped) == 10 and plan.main_interval_ms == 50.0


def test_live_help_says_what_it_reads_and_writes():
    from posturemap.cli import build_parser
    sub = next(a for a in build_parser()._subparsers._group_actions)
    text = " ".join(sub.choices["live"].format_help().split())
    assert "reads EXPORT" in text and "writes only --log" in text and "--arm" in text


_PYSCIENCEMODE_CLIENT = textwrap.dedent("""
    import sys, time
    from pysciencemode import Channel, Device, Modes, Rehastim2
    st = Rehastim2(sys.argv[1], show_log=False)
    chs = [Channel(no_channel=1, amplitude=20, pulse_width=120, mode=Modes.SINGLE, device_type=Device.Rehastim2),
           Channel(no_channel=3, amplitude=10, pulse_width=240, mode=Modes.SINGLE, device_type=Device.Rehastim2)]
    st.init_channel(stimulation_interval=50, list_channels=chs)
    st.start_stimulation(upd_list_channels=chs)
    time.sleep(0.1)
    st.end_stimulation()
    st.disconnect()
    st.close_port()
""")


@pytest.mark.skipif(not os.environ.get("PYSCIENCEMODE_PYTHON"),
                    reason="set PYSCIENCEMODE_PYTHON to a Python with pysciencemode installed (optional cross-check)")
def test_the_pysciencemode_client_drives_the_emulator():
    # the third-party client (pysciencemode, which has driven real RehaStim2s) against our emulated device: its
    # packets decode with our CRC and stuffing, and it accepts our Init and acknowledgements
    with RehaStim2Emulator() as emu:
        r = subprocess.run([os.environ["PYSCIENCEMODE_PYTHON"], "-c", _PYSCIENCEMODE_CLIENT, emu.port],
                           capture_output=True, text=True, timeout=20, check=False)
        assert r.returncode == 0, r.stderr
        assert emu.wait_for(lambda e: "STOP_CHANNEL_LIST" in e.commands())
    assert emu.setups[0].active == (1, 3) and emu.setups[0].main_interval_ms == 50.0
    assert emu.updates() == [{1: (0, 120, 20), 3: (0, 240, 10)}]
    assert [w for _, w in emu.events] == ["connected", "stimulating", "stopped"]
