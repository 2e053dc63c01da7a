"""The stimulator's contract on time, restated for the tests (from the Stimulator's docstring, not its code).

:func:`time_rule` gives every frame's verdict on its time; :func:`rate_time` the time the rate limit may
use on each frame; :func:`expected_watchdog` the stimulator time since the last valid command and whether
the watchdog fires.  Both the property tests (Python) and the
C-versus-Python comparison check the frames against them.
"""

import math
import numbers

REFUSED = ("NAN_INPUT", "MISSING_UPDATE", "BAD_INPUT", "STALE_INPUT", "BAD_TIME")


def _finite_real(t):
    if isinstance(t, bool) or not isinstance(t, numbers.Real):
        return None
    try:
        x = float(t)
    except (OverflowError, ValueError):
        return None
    return x if math.isfinite(x) else None


def time_rule(times, period, gap):
    """Per frame ``(bad, dt, resync)``: a bad frame time counts one nominal ``period``; a good one the time
    since the last good frame time (the first: ``period``); a re-sync (a refused finite time followed at once
    by one at most ``gap`` after it) the time since the refused one."""
    verdicts, last_good, refused_just_before = [], None, None
    for t in times:
        x = _finite_real(t)
        refused = None
        if x is None:
            verdict = (True, period, False)
        elif last_good is None:
            verdict, last_good = (False, period, False), x
        elif 0 < x - last_good <= gap:
            verdict, last_good = (False, x - last_good, False), x
        elif refused_just_before is not None and 0 < x - refused_just_before <= gap:
            verdict, last_good = (False, x - refused_just_before, True), x
        else:
            verdict, refused = (True, period, False), x
        refused_just_before = refused
        verdicts.append(verdict)
    return verdicts


def expected_watchdog(verdicts, valid, timeout, slack=1e-9):
    """Per frame ``(since_valid, fires)``: stimulator time (sum of the frames' dt, from the first frame) since
    the last valid command; unknown (inf) after a re-sync until a valid command arrives."""
    out, since = [], None
    for (bad, dt, resync), ok in zip(verdicts, valid):
        since = 0.0 if since is None else (math.inf if resync else since + dt)
        if ok:
            since = 0.0
        out.append((since, since > timeout + slack))
    return out


def rate_time(verdicts, period, timeout):
    """Per frame the rate limit's time ``h`` (s): ``min(dt, period)`` on a good frame; on a bad-time frame (no
    time known to have passed) the bounded exception toward the baseline, one nominal frame per watchdog
    timeout's worth of frames: ``period * min(1, period / timeout)``."""
    bad_step = period * min(1.0, period / timeout)
    return [bad_step if bad else min(dt, period) for bad, dt, _ in verdicts]
