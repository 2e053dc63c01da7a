"""Ctrl-C during a solve: never lost, never cached as a result.

IPOPT (through CasADi) catches the interrupt itself: CasADi turns the pending ``KeyboardInterrupt`` into an
exception inside the solver, IPOPT stops with ``NonIpopt_Exception_Thrown`` and the solve *returns* -- so the
interrupted start looked like a failed start, the point was cached as complete and the run went on (exit 0).
:func:`watching` installs a SIGINT handler that records the interrupt (and still raises
``KeyboardInterrupt``); the solving loops call :func:`raise_if_interrupted` after every solve, so the
interrupt surfaces as ``KeyboardInterrupt`` there and the interrupted point is never written.  Worker
processes forked inside :func:`watching` inherit the handler (a terminal's Ctrl-C reaches them too).
After the first interrupt further ones are ignored until :func:`watching` ends, so a second Ctrl-C
during the shutdown does not kill the process half-way.
"""
from __future__ import annotations

import contextlib
import signal
import threading

_RECEIVED = threading.Event()


def interrupted() -> bool:
    """Whether SIGINT arrived while :func:`watching` (in this process)."""
    return _RECEIVED.is_set()


def raise_if_interrupted() -> None:
    """``KeyboardInterrupt`` if SIGINT arrived (even when a solver swallowed it)."""
    if _RECEIVED.is_set():
        raise KeyboardInterrupt("interrupted during a solve")


def _on_sigint(signum, frame):
    _RECEIVED.set()
    signal.signal(signal.SIGINT, signal.SIG_IGN)        # the shutdown runs once, whatever else is pressed
    raise KeyboardInterrupt


@contextlib.contextmanager
def watching():
    """Record SIGINT while the block runs (main thread only; a process that ignores SIGINT -- a background
    job -- keeps ignoring it); the previous handler comes back afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN:
        yield
        return
    _RECEIVED.clear()
    signal.signal(signal.SIGINT, _on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
