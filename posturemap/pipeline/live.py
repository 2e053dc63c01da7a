"""Run an exported controller live against a stimulator: ``posturemap live EXPORT --rehastim PORT``.

The exported controller (``posture_follower.json``, ``combined.json`` or an acceleration-feedback
export, :func:`posturemap.export.load_export`) is stepped every 50 ms on an input that needs no
person:

* ``sway`` (our choice of a test signal): the CoM moves sinusoidally in the anterior-posterior
  direction about the middle of the posture follower's domain, ``sway_fraction`` (0.4) of the
  domain's half-width, period ``sway_period_s`` (4 s); the acceleration inputs are that motion's own
  acceleration, -(2 pi / T)^2 times the displacement; the commanded acceleration is 0.  An
  acceleration-feedback export gets the acceleration alone, 0.4 of its network's input half-range.
* a CSV log ``t_s,<input>...`` with one column per controller input (``com_x_m, com_y_m`` for the
  follower, ``acc_ap, acc_ml`` for the feedback, the six :data:`posturemap.export.combined.INPUTS`
  for the combined controller); the last row holds until the next, and after the last row the
  controller gets no input -- the safety layer's watchdog then takes the output to the baseline.

Frames go through the safety layer (:class:`~posturemap.stimulation.Stimulator`, the subject's table)
to the device (:func:`~posturemap.stimulation.device_session.device_session`: plan check, arming,
stop on every exit) and, with ``log``, to a JSON-lines log that ``posturemap replay`` reads.
"""

from __future__ import annotations

import bisect
import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from ..model.standing import human_model_hash
from ..export import load_export
from ..export.combined import INPUTS as COMBINED_INPUTS
from ..infra.errors import PosturemapError
from ..stimulation.adapters import table_for_subject
from ..stimulation.device_limits import load_device_map
from ..stimulation.device_session import SessionReport, device_session, drive
from ..stimulation.sinks import JsonlSink
from ..stimulation.stimulator import DEFAULT_FRAME_PERIOD_S

SWAY = "sway"
INPUT_NAMES = {"posture_follower": ("com_x_m", "com_y_m"), "acceleration_feedback": ("acc_ap", "acc_ml"),
               "combined": tuple(COMBINED_INPUTS)}


class LiveInputError(PosturemapError, ValueError):
    """A controller input log that cannot drive the controller."""


@dataclasses.dataclass(frozen=True)
class SwaySettings:
    period_s: float = 4.0          # our choice: a slow AP sway
    fraction: float = 0.4          # of the domain's (or the network input range's) half-width


def sway_inputs(export, settings: SwaySettings = SwaySettings()):
    """``t -> controller inputs`` of the sway test signal (module docstring)."""
    w = 2 * math.pi / settings.period_s
    if export.kind == "acceleration_feedback":
        lo, hi = np.asarray(export.x_min, float), np.asarray(export.x_max, float)
        amp = settings.fraction * float(hi[0] - lo[0]) / 2
        return lambda t: (amp * math.sin(w * t), 0.0)
    d = (export.feedforward if export.kind == "combined" else export).domain
    cx, cy = (d["x_min"] + d["x_max"]) / 2, (d["y_min"] + d["y_max"]) / 2
    amp = settings.fraction * (d["x_max"] - d["x_min"]) / 2
    if export.kind == "combined":
        return lambda t: (cx + amp * math.sin(w * t), cy, -w * w * amp * math.sin(w * t), 0.0, 0.0, 0.0)
    return lambda t: (cx + amp * math.sin(w * t), cy)


def logged_inputs(path, names):
    """``t -> inputs`` from a CSV log ``t_s,<names...>`` (zero-order hold; None after the last row)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise LiveInputError(f"cannot read input log {path}: {exc}") from exc
    if not rows or tuple(rows[0]) != ("t_s", *names):
        raise LiveInputError(f"{path}: header must be t_s,{','.join(names)} (got {','.join(rows[0]) if rows else ''})")
    try:
        data = np.array([[float(c) for c in r] for r in rows[1:] if r], dtype=float)
    except ValueError as exc:
        raise LiveInputError(f"{path}: {exc}") from None
    if data.ndim != 2 or len(data) == 0 or data.shape[1] != len(names) + 1 or np.any(np.diff(data[:, 0]) <= 0):
        raise LiveInputError(f"{path}: need rows of {len(names) + 1} numbers with increasing t_s")
    times = list(data[:, 0] - data[0, 0])
    period = float(np.median(np.diff(data[:, 0]))) if len(data) > 1 else 0.0

    def source(t):
        i = bisect.bisect_right(times, t) - 1
        if i < 0 or t > times[-1] + max(period, DEFAULT_FRAME_PERIOD_S):
            return None
        return tuple(data[i, 1:])
    return source


def run_live(export_path, subject, port: str, *, armed: bool, inputs: str = SWAY, duration_s: float = 10.0,
             device_map=None, log_path=None, period_s: float = DEFAULT_FRAME_PERIOD_S, out=None,
             clock=None, sleep=None, ack_timeout_s=None) -> SessionReport:
    """Run the export at ``port`` for ``duration_s`` s (module docstring); the session report.  ``subject``
    (a shipped name or TOML path) gives the channel table and, without ``device_map`` (a TOML path), the
    ``[stimulator]`` channel map."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise LiveInputError(f"duration must be a positive number of seconds, got {duration_s!r}")
    table = table_for_subject(subject)
    # the export must have been made for this subject's body (its model hash), not only for its channels
    export = load_export(export_path, expected_model_hash=human_model_hash(subject), expected_table=table)
    if export.kind not in INPUT_NAMES:
        raise LiveInputError(f"{export_path}: cannot run a {export.kind!r} export live")
    names = INPUT_NAMES[export.kind]
    source_in = sway_inputs(export) if inputs == SWAY else logged_inputs(inputs, names)
    dmap = load_device_map(device_map if device_map is not None else subject)   # default: the subject's TOML

    def command(t):
        x = source_in(t)
        return None if x is None else export.step(*x)[0]
    sinks = [JsonlSink(Path(log_path))] if log_path else []
    n = max(1, round(duration_s / period_s))
    kw = {k: v for k, v in (("clock", clock), ("sleep", sleep)) if v is not None}
    with device_session(table, port, dmap, armed=armed, baseline_pw_us=export.baseline, sinks=sinks,
                        out=out, ack_timeout_s=ack_timeout_s) as (stim, report):
        drive(stim, command, n, period_s, report=report, **kw)
    return report
