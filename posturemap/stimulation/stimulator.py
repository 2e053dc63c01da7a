"""The stimulator's safety layer: every frame of pulse widths within the channel limits, whatever the controller sends.

Units: time in s; pulse widths in µs and amplitudes in mA (the field's units,
as in the channel table); rate limits in µs per s; everything else SI.

Time.  The contract runs on the stimulator's own clock: the frame times ``t``
passed to :meth:`Stimulator.step` (in :func:`run_loop`, ``time.monotonic``), not
the controller's ``command_t`` (which only decides whether a command is stale).
Every frame gets an *elapsed time* ``dt``:

* A frame time is *good* when it is a finite real number and comes after the
  last good frame time ``T`` by more than 0 and at most ``max_frame_gap_s``
  (default 1 s): ``dt = t - T``, and ``T`` becomes ``t``.  Until a good time
  has been seen, any finite time is good (``dt = frame_period_s``: unknown).
* Otherwise it is *bad* (not a real number, NaN, inf, repeated, backwards, or a
  jump forward beyond ``max_frame_gap_s``: a clock glitch such as t = 1e9):
  the frame is flagged BAD_TIME, its command is not looked at, its target is
  the baseline, ``dt = frame_period_s`` (one nominal frame) and ``T`` stays
  -- a glitch never moves the clock, so later frames after ``T`` run normally.
* *Re-sync.*  If a bad but finite frame time ``C`` is followed at once by a frame
  with ``0 < t - C <= max_frame_gap_s`` (two frames agree on a new time base,
  e.g. the clock really jumped, or a glitch lasted two frames) and ``t`` is not
  good against ``T``, then ``t`` is good with ``dt = t - C``, ``T`` becomes
  ``t``, and the time since the last valid command becomes unknown: the
  watchdog fires until a valid command arrives.  So no time stream latches.

*Stimulator time* is the sum of the frames' ``dt``; the watchdog counts it
(bad-time frames count one nominal frame each, so a stream of bad times trips
the watchdog too).

*Rate-limit time* ``h`` is what the rate limit may use: on a good frame
``h = min(dt, frame_period_s)`` (a long gap never allows more than one nominal
frame's step: no jump after a pause); a channel moves at most
``rate_limit_us_per_s * h`` per frame.  On a bad-time frame no time is known to
have passed, so it would get ``h = 0``; the one bounded exception keeps a stuck
clock from holding stimulation forever: a bad-time frame (whose target is the
baseline) moves toward the baseline by ``h = bad_time_step_s =
frame_period_s * min(1, frame_period_s / watchdog_timeout_s)`` -- one nominal
frame's step per watchdog timeout's worth of frames (defaults: 1/3 of a nominal
frame, 16.7 µs at 1000 µs/s), never more than one nominal frame per frame.
The first frame (no earlier time) moves at most one nominal frame from the
baseline the stimulator starts at.

Safety layer (:class:`Stimulator`), applied to every frame, in this order:

0. *Time* (above): a bad frame time -> BAD_TIME, baseline targeted.
1. *Validity.*  A command that is missing (``None``), not an array of real
   numbers (strings, bools -- ``True`` is not 1 µs --, objects, ints too large
   for a double: BAD_INPUT), of the wrong shape, holds NaN/inf, has a
   ``command_t`` that is not a real number (a string, a list, an object, a
   bool), or is stale (its ``command_t`` older than the watchdog
   timeout, in the future -- the clocks disagree -- or not finite) is not used:
   the target becomes the safe baseline pattern (default: each channel's
   standing minimum, seed 000's M_base) and the frame is flagged
   (MISSING_UPDATE, BAD_INPUT, NAN_INPUT, STALE_INPUT).  With
   ``on_missing="hold"`` a *missing* update instead holds the last valid target
   (zero-order hold) until the watchdog expires; invalid commands always fall
   back to baseline.
2. *Watchdog.*  When the stimulator time since the last valid command (counted
   from the first frame) exceeds ``watchdog_timeout_s``, the target is the
   baseline and the frame is flagged WATCHDOG.  :class:`Mailbox` and
   :func:`run_loop` show the real-time arrangement: the stimulator ticks at
   20 Hz whether or not the controller delivers.
3. *Bounds.*  The target is clipped to [pw_min, pw_max] per channel
   (CLIPPED_LOW, CLIPPED_HIGH).
4. *Rate limit.*  Each channel moves at most ``rate_limit_us_per_s * h``
   (the rate-limit time above) toward the target (RATE_LIMITED), falls back to
   baseline included (a jump is itself a perturbation; baseline is reached at
   the rate limit).
5. *Bounds again* (safety bounds always win).  Since the previous output and
   the target both lie within the bounds, the rate-limited output does too;
   the final clip only removes rounding.  The stimulator starts at the
   baseline, so the first frame is rate limited from it.

The same frame step in dependency-free C (limits, baseline, rate limit, time
rule and watchdog embedded; identical flags, tested frame by frame on
1e5-frame sequences): :func:`posturemap.export.safety_c_sources`.  The contract
as one table: ``docs/safety.md``.

Controller outputs become commands through :mod:`posturemap.stimulation.adapters`; frames go to the
sinks of :mod:`posturemap.stimulation.sinks` (CSV, JSON lines, UDP).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
import threading
import time

import numpy as np

from .channels import ChannelTable


DEFAULT_FRAME_PERIOD_S = 0.05             # the 20-Hz stimulator update (seed 000's loop; run_loop's period_s)
DEFAULT_RATE_LIMIT_US = 50.0              # per 50-ms frame: full 0-250 us range in 5 frames (our choice)
DEFAULT_RATE_LIMIT_US_PER_S = DEFAULT_RATE_LIMIT_US / DEFAULT_FRAME_PERIOD_S     # = 1000 us/s, the same rate
DEFAULT_WATCHDOG_S = 0.15                 # three missed 20-Hz updates
DEFAULT_MAX_FRAME_GAP_S = 1.0             # longest trusted step of the frame clock: 20 frames (our choice)
# Upper bounds of the constructor's times (our choice): beyond them the watchdog or the time rule no longer guards
# (a watchdog of 1e308 s never fires).  2 s = 40 missed 20-Hz updates; a 1-s frame is a 1-Hz stimulator.
MAX_WATCHDOG_S = 2.0
MAX_FRAME_PERIOD_S = 1.0
MAX_FRAME_GAP_S = 60.0
_TIME_SLACK_S = 1e-9                      # so that 3 * 0.05 s counts as "not more than 0.15 s"


class Flag(enum.IntFlag):
    """Per-frame flags (bitmask; the UDP and log formats carry the integer)."""
    NONE = 0
    NAN_INPUT = 1        # command held NaN or inf: baseline targeted
    MISSING_UPDATE = 2   # no command this frame
    WATCHDOG = 4         # no valid command for longer than the watchdog timeout: baseline targeted
    RATE_LIMITED = 8     # at least one channel was held back by the rate limit
    CLIPPED_LOW = 16     # target below a channel's standing minimum, raised to it
    CLIPPED_HIGH = 32    # target above a channel's maximum, lowered to it
    BAD_INPUT = 64       # command of the wrong shape or not numeric, or command_t not a real number: baseline
    STALE_INPUT = 128    # command's timestamp older than the watchdog timeout: baseline targeted
    BAD_TIME = 256       # frame time not finite, not after the last good one, or a jump: baseline, one frame


_NAN, _MISSING, _WATCHDOG, _RATE_LIMITED, _CLIPPED_LOW, _CLIPPED_HIGH, _BAD, _STALE, _BAD_TIME = (
    int(f) for f in (Flag.NAN_INPUT, Flag.MISSING_UPDATE, Flag.WATCHDOG, Flag.RATE_LIMITED, Flag.CLIPPED_LOW,
                     Flag.CLIPPED_HIGH, Flag.BAD_INPUT, Flag.STALE_INPUT, Flag.BAD_TIME))


def flag_names(flags) -> list[str]:
    return [f.name for f in Flag if f.value and (int(flags) & f.value)]


def _real(x):
    """``x`` as a float if it is a real number (not a bool), else None."""
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        return None
    try:
        return float(x)
    except (OverflowError, TypeError, ValueError):
        return None


def _seconds(value, name, most) -> float:
    v = _real(value)
    if v is None or not 0 < v <= most:
        raise ValueError(f"{name} must be a number of seconds in (0, {most:g}], got {value!r}")
    return v


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def _real_array(value):
    """``value`` as a float array if it is a real number or an array / sequence of real numbers, else None.

    Strings (``"200"``), bools (``True`` is not 1 µs), objects and ints too large for a double are not real
    numbers here: numpy would convert the first three silently."""
    if isinstance(value, (list, tuple)):
        if not all(map(_is_real, value)):
            return None
        items = value
    else:
        if isinstance(value, (str, bytes)):
            return None
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError, OverflowError):
            return None
        kind = arr.dtype.kind
        if kind in "fiu":
            return arr.astype(float)
        if kind != "O" or not all(map(_is_real, arr.ravel().tolist())):
            return None
        items = arr
    try:
        return np.array(items, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None


class FrameClock:
    """The time rule (module docstring) on a stream of frame times: :meth:`tick` gives each frame's elapsed
    time ``dt`` (s), whether its time is bad, and whether it re-synced.  The :class:`Stimulator` and
    ``posturemap replay --check`` (:mod:`.replay`) both run it, so a log is checked by the same rule."""

    def __init__(self, frame_period_s: float, max_frame_gap_s: float):
        self.frame_period_s, self.max_frame_gap_s = frame_period_s, max_frame_gap_s
        self.reset()

    def reset(self) -> None:
        self.last_t = None              # the last good frame time
        self.cand_t = None              # the previous frame's time, if it was finite and refused

    def tick(self, t) -> tuple[float, bool, bool]:
        """``(dt, bad, resync)`` for the frame time ``t`` (a float, or None when not a real number)."""
        period, cand = self.frame_period_s, self.cand_t
        self.cand_t = None
        if t is None or not math.isfinite(t):
            return period, True, False
        if self.last_t is None:
            self.last_t = t
            return period, False, False
        dt = t - self.last_t
        resync = False
        if not (0.0 < dt <= self.max_frame_gap_s):
            dt = math.nan if cand is None else t - cand
            if not (0.0 < dt <= self.max_frame_gap_s):
                self.cand_t = t
                return period, True, False
            resync = True
        self.last_t = t
        return dt, False, resync


@dataclasses.dataclass(frozen=True)
class Frame:
    """One stimulator update: time (s), sequence number, pulse width per channel (µs), flags."""
    t: float
    seq: int
    pulse_widths_us: tuple
    flags: Flag = Flag.NONE

    def to_record(self) -> dict:
        return {"t": self.t, "seq": self.seq, "pw_us": list(self.pulse_widths_us), "flags": int(self.flags),
                "flag_names": flag_names(self.flags)}


class Stimulator:
    """The safety layer between a controller and the stimulator hardware (see the module docstring).

    ``rate_limit_us_per_s`` (scalar or per channel; default 1000 µs/s) is the rate limit; the older
    ``rate_limit_us_per_frame`` (µs per nominal frame) is still accepted and means
    ``rate_limit_us_per_frame / frame_period_s`` µs/s (give one of the two).
    """
    def __repr__(self) -> str:
        return (f"Stimulator({len(self.table)} channels {', '.join(self.table.names)}; rate limit "
                f"{float(np.max(self.rate_limit_us_per_s)):g} us/s, watchdog {self.watchdog_timeout_s:g} s, "
                f"{len(self.sinks)} sink(s))")

    def __init__(self, table: ChannelTable, baseline_pw_us=None, rate_limit_us_per_frame=None,
                 watchdog_timeout_s=DEFAULT_WATCHDOG_S, sinks=(), on_missing="baseline", *,
                 rate_limit_us_per_s=None, frame_period_s=DEFAULT_FRAME_PERIOD_S,
                 max_frame_gap_s=DEFAULT_MAX_FRAME_GAP_S):
        self.table = table
        n = len(table)
        self.pw_min, self.pw_max = table.pw_min, table.pw_max
        base = self.pw_min.copy() if baseline_pw_us is None else _real_array(baseline_pw_us)
        if base is None or base.shape != (n,) or not np.all(np.isfinite(base)):
            raise ValueError(f"baseline_pw_us must be {n} finite pulse widths (µs), got {baseline_pw_us!r}")
        bad = [c.name for c, b in zip(table.channels, base) if not (c.pw_min_us <= b <= c.pw_max_us)]
        if bad:
            raise ValueError(f"baseline pulse width outside [pw_min, pw_max] on channel(s) {bad}")
        self.frame_period_s = _seconds(frame_period_s, "frame_period_s", MAX_FRAME_PERIOD_S)
        self.max_frame_gap_s = _seconds(max_frame_gap_s, "max_frame_gap_s", MAX_FRAME_GAP_S)
        if self.max_frame_gap_s < self.frame_period_s:
            raise ValueError(f"max_frame_gap_s ({max_frame_gap_s}) must be at least frame_period_s "
                             f"({frame_period_s}): nominal frames would all be refused")
        if rate_limit_us_per_frame is not None and rate_limit_us_per_s is not None:
            raise ValueError("give rate_limit_us_per_s or rate_limit_us_per_frame, not both")
        if rate_limit_us_per_frame is not None:
            given, name, per = rate_limit_us_per_frame, "rate_limit_us_per_frame", self.frame_period_s
        else:
            given = DEFAULT_RATE_LIMIT_US_PER_S if rate_limit_us_per_s is None else rate_limit_us_per_s
            name, per = "rate_limit_us_per_s", 1.0
        rate = _real_array(given)
        if rate is None or rate.ndim > 1 or rate.size not in (1, n):
            raise ValueError(f"{name} must be one positive number or {n} (one per channel), got {given!r}")
        rate = np.broadcast_to(rate / per, (n,)).copy()
        if not np.all(np.isfinite(rate)) or np.any(rate <= 0):
            raise ValueError(f"{name} must be positive and finite, got {given!r}")
        self.watchdog_timeout_s = _seconds(watchdog_timeout_s, "watchdog_timeout_s", MAX_WATCHDOG_S)
        # the bounded exception of the rate limit on a bad-time frame (module docstring)
        self.bad_time_step_s = self.frame_period_s * min(1.0, self.frame_period_s / self.watchdog_timeout_s)
        if on_missing not in ("baseline", "hold"):
            raise ValueError(f"on_missing must be 'baseline' or 'hold', got {on_missing!r}")
        self.baseline, self.rate_limit_us_per_s, self.on_missing = base, rate, on_missing
        self.sinks = list(sinks)
        for s in self.sinks:
            s.start(table.names)
        self.reset()

    @property
    def max_step_us(self) -> np.ndarray:
        """The most a channel can move in one frame (µs): the rate limit over one nominal frame period."""
        return self.rate_limit_us_per_s * self.frame_period_s

    def reset(self) -> None:
        self._pw = self.baseline.copy()
        self._seq = 0
        self._started = False
        self._clock = FrameClock(self.frame_period_s, self.max_frame_gap_s)
        self._since_valid = 0.0          # stimulator time since the last valid command (or the first frame)
        self._last_valid = None

    @property
    def pulse_widths_us(self) -> np.ndarray:
        return self._pw.copy()

    def _tick(self, t):
        """The frame's elapsed time (s) and flags (0 or BAD_TIME) under the time rule; updates the clock."""
        dt, bad, resync = self._clock.tick(t)
        if resync:
            self._since_valid = math.inf          # re-synced: the time since the last valid command is unknown
        return dt, (_BAD_TIME if bad else 0)

    def _validate(self, t, command, command_t):
        """The usable command (clipped later) or None, and the flags (an int) explaining a refusal."""
        if command is None:
            return None, _MISSING
        cmd = _real_array(command)
        if cmd is None or cmd.shape != self._pw.shape:
            return None, _BAD
        if not np.isfinite(cmd).all():
            return None, _NAN
        if command_t is not None:
            ct = _real(command_t)
            if ct is None:
                return None, _BAD
            slack = _TIME_SLACK_S
            if not math.isfinite(ct) or t - ct > self.watchdog_timeout_s + slack or ct > t + slack:
                return None, _STALE
        return cmd, 0

    def step(self, t, command_pw_us=None, *, command_t=None) -> Frame:
        """Advance one frame at time ``t`` (s) with the controller's pulse widths (µs) or None.

        Never raises on its inputs: a bad frame time is a BAD_TIME frame (module docstring)."""
        t = _real(t)
        dt, flags = self._tick(t)
        if self._started:
            self._since_valid += dt
        self._started = True                       # the watchdog counts from the first frame
        cmd = None
        if not flags:
            cmd, flags = self._validate(t, command_pw_us, command_t)
        if cmd is not None:
            self._since_valid, self._last_valid = 0.0, cmd
            target = cmd
        elif flags == _MISSING and self.on_missing == "hold" and self._last_valid is not None:
            target = self._last_valid
        else:
            target = self.baseline
        if self._since_valid > self.watchdog_timeout_s + _TIME_SLACK_S:
            flags |= _WATCHDOG
            target = self.baseline
        # (ufuncs and int flags, one Flag at the end: this is the hot path)
        lo, hi = self.pw_min, self.pw_max
        h = self.bad_time_step_s if flags & _BAD_TIME else (dt if dt < self.frame_period_s else self.frame_period_s)
        step = self.rate_limit_us_per_s * h
        if (target < lo).any():
            flags |= _CLIPPED_LOW
        if (target > hi).any():
            flags |= _CLIPPED_HIGH
        delta = np.minimum(np.maximum(target, lo), hi) - self._pw
        if (np.abs(delta) > step).any():
            flags |= _RATE_LIMITED
        self._pw = np.minimum(np.maximum(self._pw + np.minimum(np.maximum(delta, -step), step), lo), hi)
        frame = Frame(math.nan if t is None else t, self._seq, tuple(self._pw.tolist()), Flag(flags))
        self._seq = (self._seq + 1) % 2**32
        for s in self.sinks:
            s.write(frame)
        return frame

    def close(self) -> None:
        for s in self.sinks:
            s.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- the real-time arrangement ------------------------------------------------------------------

class Mailbox:
    """Latest-value hand-over from a controller thread to the stimulator loop."""
    def __init__(self):
        self._lock, self._item, self._fresh = threading.Lock(), None, False

    def put(self, command_pw_us, command_t: float) -> None:
        with self._lock:
            self._item, self._fresh = (command_pw_us, command_t), True

    def take(self):
        """(command, command_t) if a new one arrived since the last take, else None."""
        with self._lock:
            item, self._fresh = (self._item if self._fresh else None), False
            return item


def run_loop(stim: Stimulator, mailbox: Mailbox, n_frames: int, period_s: float = 0.05,
             clock=time.monotonic, sleep=time.sleep) -> list:
    """Tick the stimulator ``n_frames`` times every ``period_s`` whether or not commands arrive.

    The controller's ``Mailbox.put`` timestamps must come from the same ``clock``.
    """
    frames, t0 = [], clock()
    for k in range(n_frames):
        item = mailbox.take()
        now = clock() - t0
        frames.append(stim.step(now, None) if item is None else stim.step(now, item[0], command_t=item[1] - t0))
        sleep(max(0.0, t0 + (k + 1) * period_s - clock()))
    return frames
