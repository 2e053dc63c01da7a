"""Read a stimulation log back, check it, and replay it: ``posturemap replay LOG``.

Logs are written by :class:`posturemap.stimulator.CsvSink` (header
``t_s,seq,flags,flag_names,<channel>_us...``) and
:class:`posturemap.stimulator.JsonlSink` (a header object with the schema and
channel names, then one object per frame); both hold exact float values, so a
log reads back into the very frames that were sent.  A final line without its
newline (an interrupted run) is dropped and reported as ``truncated``; any
other malformed line is an error naming the line.

The command prints a summary (frames, duration, sequence gaps, flag counts,
per-channel pulse-width range) and checks every frame (exit status 1 on a
violation): finite times and pulse widths, times that never run backwards,
no repeated or backward sequence numbers (a duplicated frame), and -- by
default -- the stimulator's time-based rate limit (:func:`check_log`: the
Stimulator's own time rule, :class:`~.stimulator.FrameClock`, and its defaults,
1000 µs/s over min(dt, 0.05 s), a bad-time frame by the bounded exception;
``--rate-limit`` µs/s, ``--frame-period``, ``--watchdog`` give the stimulator's
settings).  ``--check SUBJECT`` adds the channel limits of the subject's table.
It can stream the frames again to a loopback UDP port in the stimulator's
frame format (``--udp PORT``, at ``--speed`` times real time), or replay it to a
RehaStim2 (``--rehastim PORT --check SUBJECT [--device-map FILE] --arm``; ``--rehastim emulator`` for the
emulated device).  A replay to a device sends the logged pulse widths *through a fresh safety layer*
(the subject's channel table, the default rate limit and watchdog, on the log's clock), never the
file's numbers as they are; a log with a violation is not sent at all.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from .adapters import table_for_subject
from .sinks import CSV_FIXED_COLUMNS, LOG_SCHEMA, LOG_SCHEMA_VERSION, UdpSink
from .stimulator import (DEFAULT_FRAME_PERIOD_S, DEFAULT_MAX_FRAME_GAP_S, DEFAULT_RATE_LIMIT_US_PER_S,
                         DEFAULT_WATCHDOG_S, Flag, Frame, FrameClock, flag_names)
from ..infra.errors import PosturemapError


class LogError(PosturemapError, ValueError):
    """A log file that cannot be read as stimulator frames."""


@dataclasses.dataclass
class StimLog:
    channel_names: tuple
    frames: list
    format: str
    truncated: bool = False

    def __iter__(self):
        return iter(self.frames)

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]

    def pulse_widths(self) -> np.ndarray:
        return np.array([f.pulse_widths_us for f in self.frames]).reshape(-1, len(self.channel_names))


def _flags(value, names, where):
    flags = Flag(int(value))
    if sorted(flag_names(flags)) != sorted(n for n in names if n):
        raise LogError(f"{where}: flags {int(value)} do not match flag names {names}")
    return flags


def _parse_csv(lines, path):
    header = lines[0].split(",")
    k = len(CSV_FIXED_COLUMNS)
    if tuple(header[:k]) != CSV_FIXED_COLUMNS or not all(h.endswith("_us") for h in header[k:]) or len(header) == k:
        raise LogError(f"{path}: not a stimulator CSV log (header {lines[0][:80]!r})")
    names = tuple(h[:-3] for h in header[k:])
    frames = []
    for i, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(header):
            raise LogError(f"{path}:{i}: {len(cells)} fields, expected {len(header)}")
        try:
            frames.append(Frame(float(cells[0]), int(cells[1]), tuple(float(c) for c in cells[k:]),
                                _flags(cells[2], cells[3].split("|"), f"{path}:{i}")))
        except ValueError as exc:
            raise LogError(f"{path}:{i}: {exc}") from None
    return names, frames


def _parse_jsonl(lines, path):
    try:
        head = json.loads(lines[0])
    except json.JSONDecodeError as exc:
        raise LogError(f"{path}:1: not JSON: {exc}") from None
    if not isinstance(head, dict) or head.get("schema") != LOG_SCHEMA:
        schema = head.get("schema") if isinstance(head, dict) else None
        raise LogError(f"{path}: not a stimulator log (schema {schema!r})")
    if head.get("schema_version") != LOG_SCHEMA_VERSION:
        raise LogError(f"{path}: unsupported log schema_version {head.get('schema_version')!r}")
    names = head.get("channels")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) and n for n in names):
        raise LogError(f"{path}:1: the header's 'channels' must list the channel names, got {names!r}")
    names = tuple(names)
    frames = []
    for i, line in enumerate(lines[1:], start=2):
        try:
            r = json.loads(line)
            pw = tuple(float(p) for p in r["pw_us"])
            if len(pw) != len(names):
                raise LogError(f"{path}:{i}: {len(pw)} pulse widths for {len(names)} channels")
            frames.append(Frame(float(r["t"]), int(r["seq"]), pw, _flags(r["flags"], r["flag_names"], f"{path}:{i}")))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, LogError):
                raise
            raise LogError(f"{path}:{i}: bad frame record: {exc!r}") from None
    return names, frames


def read_log(path) -> StimLog:
    """Frames of a CSV or JSON-lines stimulator log (format recognised from the content)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"cannot read log {path}: {exc}") from exc
    lines = text.split("\n")
    truncated = lines[-1] != ""        # a last line without newline was cut off mid-write
    lines = [ln for ln in lines[:-1] if ln.strip()]
    if not lines:
        raise LogError(f"{path}: empty log (no header)")
    fmt = "jsonl" if lines[0].lstrip().startswith("{") else "csv"
    names, frames = (_parse_jsonl if fmt == "jsonl" else _parse_csv)(lines, path)
    return StimLog(names, frames, fmt, truncated)


def sequence_steps(seqs) -> dict:
    """Counts of the steps between successive 32-bit sequence numbers (which wrap at 2^32): ``gaps`` (frames
    missing between forward steps), ``duplicates`` (a number repeated) and ``backwards`` (a step back, modulo
    2^32 more than half the range forward: reordered or restarted, never counted as ~4e9 lost frames)."""
    out = {"gaps": 0, "duplicates": 0, "backwards": 0}
    for a, b in zip(seqs, seqs[1:]):
        step = (int(b) - int(a)) % 2**32
        if step == 0:
            out["duplicates"] += 1
        elif step > 2**31:
            out["backwards"] += 1
        else:
            out["gaps"] += step - 1
    return out


def _finite(x):
    return float(x) if np.isfinite(x) else None     # JSON has no NaN: a non-finite time is reported as a violation


def _finite_range(col) -> dict:
    good = col[np.isfinite(col)]
    out = {"min_us": float(good.min()) if good.size else None, "max_us": float(good.max()) if good.size else None}
    if good.size < col.size:
        out["non_finite"] = int(col.size - good.size)
    return out


def summarise(log: StimLog) -> dict:
    pw = log.pulse_widths()
    steps = sequence_steps([f.seq for f in log.frames])
    counts = {f.name: sum(1 for fr in log.frames if fr.flags & f) for f in Flag if f.value}
    return {"format": log.format, "frames": len(log), "truncated": log.truncated,
            "t_start_s": _finite(log.frames[0].t) if log.frames else None,
            "t_end_s": _finite(log.frames[-1].t) if log.frames else None, "seq_gaps": steps["gaps"], "seq_duplicates": steps["duplicates"], "seq_backwards": steps["backwards"],
            "flag_counts": {k: v for k, v in counts.items() if v},
            "channels": {n: _finite_range(pw[:, j]) if len(log) else {} for j, n in enumerate(log.channel_names)}}


@dataclasses.dataclass(frozen=True)
class RateContract:
    """The stimulator settings a log is checked against (defaults: the Stimulator's): rate limit (µs/s),
    nominal frame period, largest trusted frame gap and watchdog timeout (s)."""
    rate_limit_us_per_s: float = DEFAULT_RATE_LIMIT_US_PER_S
    frame_period_s: float = DEFAULT_FRAME_PERIOD_S
    max_frame_gap_s: float = DEFAULT_MAX_FRAME_GAP_S
    watchdog_timeout_s: float = DEFAULT_WATCHDOG_S

    def __post_init__(self):
        for name in ("rate_limit_us_per_s", "frame_period_s", "max_frame_gap_s", "watchdog_timeout_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")

    @property
    def bad_time_step_s(self) -> float:
        """The bounded exception of a bad-time frame (as :attr:`Stimulator.bad_time_step_s`)."""
        return self.frame_period_s * min(1.0, self.frame_period_s / self.watchdog_timeout_s)


def rate_violations(log: StimLog, contract: RateContract) -> list:
    """Frames whose step exceeds the stimulator's time-based rate limit: at most rate x min(dt, P) on a good
    frame time, rate x the bounded exception on a bad one (the Stimulator's own :class:`FrameClock`).  The
    first frame is not checked (the output before it is not in the log)."""
    out, pw = [], log.pulse_widths()
    clock = FrameClock(contract.frame_period_s, contract.max_frame_gap_s)
    for k, f in enumerate(log.frames):
        dt, bad, _ = clock.tick(f.t if np.isfinite(f.t) else None)
        if k == 0:
            continue
        h = contract.bad_time_step_s if bad else min(dt, contract.frame_period_s)
        allowed = contract.rate_limit_us_per_s * h
        step = np.abs(pw[k] - pw[k - 1])
        for j in np.nonzero(np.isfinite(step) & (step > allowed * (1 + 1e-12) + 1e-9))[0]:
            out.append(f"frame {f.seq} t={f.t}: {log.channel_names[j]} changed by {step[j]:.6g} us in "
                       + (f"a bad-time frame (allowed {allowed:.6g} us)" if bad else
                          f"{dt:.6g} s (allowed {allowed:.6g} us at {contract.rate_limit_us_per_s:g} us/s)"))
    return out


def check_log(log: StimLog, table=None, contract: RateContract | None = RateContract()) -> list:
    """Violations (empty when the log is safe): a non-finite time or pulse width, a time that runs backwards,
    a repeated or backward sequence number (a duplicated frame), a step above the stimulator's time-based
    rate limit (``contract``; None: not checked) and (given a table) a pulse width outside its channel's
    limits."""
    out, pw = [], log.pulse_widths()
    t = np.array([f.t for f in log.frames], dtype=float)
    for a, b in zip(log.frames, log.frames[1:]):
        step = (int(b.seq) - int(a.seq)) % 2**32
        if step == 0:
            out.append(f"frame {b.seq} t={b.t}: sequence number repeated"
                       + (" (a duplicated frame)" if b.t == a.t or not (np.isfinite(a.t) or np.isfinite(b.t))
                          else ""))
        elif step > 2**31:
            out.append(f"frame {b.seq} t={b.t}: sequence number runs backwards after {a.seq}")
    for i in np.nonzero(~np.isfinite(t))[0]:
        out.append(f"frame {log[i].seq}: time {t[i]} is not a finite number")
    for i in np.nonzero(np.diff(t) < 0)[0]:
        out.append(f"frame {log[i + 1].seq}: time runs backwards, {t[i + 1]} s after {t[i]} s")
    for i, j in zip(*np.nonzero(~np.isfinite(pw))):
        out.append(f"frame {log[i].seq} t={log[i].t}: {log.channel_names[j]} pulse width {pw[i, j]} is not a finite "
                   "number")
    if table is not None:
        if tuple(table.names) != tuple(log.channel_names):
            return [f"log channels {log.channel_names} differ from the table's {table.names}"]
        for i, j in zip(*np.nonzero((pw < table.pw_min) | (pw > table.pw_max))):
            out.append(f"frame {log[i].seq} t={log[i].t}: {log.channel_names[j]} = {pw[i, j]} us outside "
                       f"[{table.pw_min[j]}, {table.pw_max[j]}]")
    if contract is not None:
        out += rate_violations(log, contract)
    return out


def replay_udp(log: StimLog, port: int, speed: float = 1.0, host: str = "127.0.0.1", *,
               allow_remote: bool = False) -> int:
    """Send the frames to ``host:port`` (loopback unless ``allow_remote``), paced at ``speed`` x real time
    (0: as fast as possible)."""
    sink = UdpSink(port, host, allow_remote=allow_remote)
    sink.start(log.channel_names)
    t0, w0 = (log.frames[0].t if log.frames else 0.0), time.monotonic()
    try:
        for f in log.frames:
            if speed > 0:
                time.sleep(max(0.0, w0 + (f.t - t0) / speed - time.monotonic()))
            sink.write(f)
    finally:
        sink.close()
    return sink.sent


def replay_device(log: StimLog, table, port: str, device_map=None, *, armed: bool, speed: float = 1.0,
                  out=None, ack_timeout_s=None):
    """Replay the logged pulse widths to a stimulator through the safety layer (module docstring); the
    :class:`~posturemap.stimulation.device_session.SessionReport`.  The stimulator's frame times are the
    log's (so the rate limit and watchdog act as they did); ``speed`` paces the wall clock (0: no pacing)."""
    from .device_session import device_session
    if tuple(table.names) != tuple(log.channel_names):
        raise LogError(f"log channels {log.channel_names} differ from the table's {table.names}")
    t0 = next((f.t for f in log.frames if np.isfinite(f.t)), 0.0)
    with device_session(table, port, device_map, armed=armed, out=out, ack_timeout_s=ack_timeout_s) as (stim,
                                                                                                         report):
        w0 = time.monotonic()
        for f in log.frames:
            t = f.t - t0
            if speed > 0 and np.isfinite(t):
                time.sleep(max(0.0, w0 + t / speed - time.monotonic()))
            stim.step(t, f.pulse_widths_us, command_t=t)
            report.frames += 1
    return report


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port {port} is outside 1..65535")
    return port


def _speed(text: str) -> float:
    try:
        speed = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (np.isfinite(speed) and speed >= 0):
        raise argparse.ArgumentTypeError(f"speed must be a finite number >= 0, got {text}")
    return speed


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="posturemap replay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, help="a stimulator log (.csv or .jsonl)")
    p.add_argument("--check", metavar="SUBJECT", default=None,
                   help="check every frame against this subject's channel table (shipped name or TOML)")
    p.add_argument("--rate-limit", type=_positive, default=DEFAULT_RATE_LIMIT_US_PER_S, metavar="US_PER_S",
                   help="the stimulator's rate limit, us per s of frame time: no channel may move more than "
                        f"US_PER_S x min(dt, frame period) per frame (default {DEFAULT_RATE_LIMIT_US_PER_S:g})")
    p.add_argument("--frame-period", type=_positive, default=DEFAULT_FRAME_PERIOD_S, metavar="S",
                   help=f"the stimulator's nominal frame period (default {DEFAULT_FRAME_PERIOD_S:g} s)")
    p.add_argument("--max-frame-gap", type=_positive, default=DEFAULT_MAX_FRAME_GAP_S, metavar="S",
                   help=f"the stimulator's largest trusted frame gap (default {DEFAULT_MAX_FRAME_GAP_S:g} s)")
    p.add_argument("--watchdog", type=_positive, default=DEFAULT_WATCHDOG_S, metavar="S",
                   help=f"the stimulator's watchdog timeout (default {DEFAULT_WATCHDOG_S:g} s)")
    p.add_argument("--udp", type=_port, default=None, metavar="PORT", help="stream the frames to 127.0.0.1:PORT")
    p.add_argument("--host", default=None, metavar="ADDRESS",
                   help="send the --udp stream to ADDRESS instead of loopback 127.0.0.1 (an explicit choice to "
                        "leave the machine: the stream is not authenticated)")
    p.add_argument("--speed", type=_speed, default=1.0,
                   help="replay speed for --udp and --rehastim (0: no pacing; default 1)")
    p.add_argument("--rehastim", default=None, metavar="PORT",
                   help="replay to a RehaStim2 on serial PORT (e.g. /dev/ttyUSB0; 'emulator': the emulated device) "
                        "through the safety layer; needs --check SUBJECT and --arm")
    p.add_argument("--device-map", default=None, metavar="TOML",
                   help="the [stimulator] channel map (default: the --check subject's TOML file)")
    p.add_argument("--arm", action="store_true",
                   help="really stimulate with --rehastim (without it the plan is printed and nothing is sent)")
    p.add_argument("--head", type=int, default=0, metavar="N", help="also print the first N frames")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    return p


def main(argv=None) -> int:
    """``posturemap replay``: 0 = read (and checks passed), 1 = a check failed, 2 = unreadable log or bad args."""
    args = build_parser().parse_args(argv)
    try:
        log = read_log(args.log)
        contract = RateContract(args.rate_limit, args.frame_period, args.max_frame_gap, args.watchdog)
        problems = check_log(log, table_for_subject(args.check) if args.check else None, contract)
    except (ValueError, OSError) as exc:
        print(f"posturemap replay: error: {exc}", file=sys.stderr)
        return 2
    summary = summarise(log)
    summary["violations"] = len(problems)
    if args.udp is not None:
        try:
            summary["udp_sent"] = replay_udp(log, args.udp, args.speed, args.host or "127.0.0.1",
                                             allow_remote=args.host is not None)
        except (ValueError, OSError) as exc:
            print(f"posturemap replay: error: {exc}", file=sys.stderr)
            return 2
    if args.rehastim is not None:
        code = _replay_to_device(args, log, problems, summary)
        if code is not None:
            return code
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{args.log}: {summary['frames']} frames ({log.format}), t {summary['t_start_s']} .. "
              f"{summary['t_end_s']} s, {len(log.channel_names)} channels, seq gaps {summary['seq_gaps']}, "
              f"duplicates {summary['seq_duplicates']}, backwards {summary['seq_backwards']}"
              + (", TRUNCATED last line dropped" if log.truncated else ""))
        print("flags: " + (", ".join(f"{k} x{v}" for k, v in summary["flag_counts"].items()) or "none"))
    for f in log.frames[:args.head]:
        print(f"{f.t:.4f} {f.seq} {'|'.join(flag_names(f.flags)) or '-'} "
              + " ".join(f"{p:.1f}" for p in f.pulse_widths_us))
    for line in problems[:20]:
        print("VIOLATION " + line, file=sys.stderr)
    return 1 if problems else 0


def _replay_to_device(args, log, problems, summary):
    """``--rehastim``: an exit status when the replay did not happen, else None (the report is in ``summary``)."""
    from .device_limits import load_device_map
    from .sciencemode import NotArmedError, Terminated
    if not args.check:
        print("posturemap replay: error: --rehastim needs --check SUBJECT (the channel table the frames are "
              "re-limited against)", file=sys.stderr)
        return 2
    if problems:
        for line in problems[:20]:
            print("VIOLATION " + line, file=sys.stderr)
        print(f"posturemap replay: error: {len(problems)} violation(s) in {args.log}: not sent to a stimulator",
              file=sys.stderr)
        return 1
    try:
        table = table_for_subject(args.check)
        dmap = load_device_map(args.device_map or args.check)
        report = replay_device(log, table, args.rehastim, dmap, armed=args.arm, speed=args.speed,
                               out=sys.stderr if args.json else sys.stdout)
    except NotArmedError as exc:
        print(f"posturemap replay: {exc}", file=sys.stderr)
        return 0
    except (KeyboardInterrupt, Terminated) as exc:     # the session's exit already sent the stop command
        print("posturemap replay: interrupted; stimulation stopped", file=sys.stderr)
        return exc.code if isinstance(exc, Terminated) else 130
    except (PosturemapError, ValueError, OSError) as exc:
        print(f"posturemap replay: error: {exc}", file=sys.stderr)
        return 2
    summary["rehastim"] = report.to_dict()
    if not args.json:
        print(f"rehastim: {json.dumps(report.to_dict())}")
    return None


if __name__ == "__main__":
    sys.exit(main())
