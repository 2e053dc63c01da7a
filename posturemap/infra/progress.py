"""Progress of the long loops on the console (stderr), off unless the command line turns it on (``-q`` keeps it off).

On a terminal a `tqdm <https://tqdm.github.io>`_ bar with the rate and the time left; otherwise (CI logs, files)
a plain line at every tenth of the work and at the end, in tqdm's format
(``gain search:  30% 42/140 [00:12<00:28,  3.41it/s]``).  A thin wrapper: it only counts, so results never
depend on it.  Used by

* :class:`ProgressExecutor` -- every stage whose tasks run on :func:`posturemap.infra.executors.make_executor`
  (the posture grid, the gain search, the posture-shift runs, the trajectory-optimisation ramps; local or Dask);
* :func:`track` -- seed 000's trial loops (induced accelerations, regression, tuning, evaluation, the
  posture-shift runs) and the ANN's training epochs (:class:`Bar`, which can stop early).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import sys
import threading
import time

from tqdm import tqdm

_enabled = False


def enable(on: bool = True) -> None:
    global _enabled
    _enabled = bool(on)


def enabled() -> bool:
    return _enabled


class Bar:
    """A counter of ``total`` steps labelled ``label``; a tqdm bar on a terminal, a line per tenth otherwise.

    ``total`` may grow while it runs (``add_total``); ``close`` prints the final state.  When progress is off
    every method does nothing.
    """

    def __init__(self, label: str, total: int | None = None, unit: str = "it", *, stream=None):
        self.label, self.total, self.unit, self.n = label, total, unit, 0
        self.stream = stream or sys.stderr
        self.on = _enabled
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._last_tenth, self._last_n = -1, -1
        self._closed = False
        self._tqdm = None
        if self.on and self._is_tty():
            # a terminal that reports a 0 x 0 size (a pseudo-terminal without a window size: `script`, some CI
            # runners) makes tqdm treat every bar as below the screen's last row and draw nothing: give it a size
            width = {"dynamic_ncols": True} if self._columns() > 0 else {"ncols": 100, "nrows": 24}
            self._tqdm = tqdm(total=total, desc=label, unit=unit, file=self.stream, leave=True, **width)

    def _columns(self) -> int:
        try:
            return os.get_terminal_size(self.stream.fileno()).columns
        except (AttributeError, ValueError, OSError):
            return 0

    def _is_tty(self) -> bool:
        try:
            return bool(self.stream.isatty())
        except (AttributeError, ValueError):
            return False

    def __repr__(self) -> str:
        return f"Bar({self.label!r}, {self.n}/{self.total} {self.unit}, {'on' if self.on else 'off'})"

    def add_total(self, k: int = 1) -> None:
        with self._lock:
            self.total = (self.total or 0) + k
            if self._tqdm is not None:
                self._tqdm.total = self.total          # drawn at the next update

    def update(self, k: int = 1) -> None:
        with self._lock:
            self.n += k
            if not self.on:
                return
            if self._tqdm is not None:
                self._tqdm.update(k)
                return
            tenth = int(10 * self.n / self.total) if self.total else self.n
            if tenth != self._last_tenth:
                self._last_tenth = tenth
                self._line()

    def _line(self) -> None:
        self._last_n = self.n
        text = tqdm.format_meter(self.n, self.total, time.monotonic() - self._t0, prefix=self.label, ncols=0,
                                 unit=self.unit)
        self.stream.write(text + "\n")             # one write: a log line from another thread cannot split it
        self.stream.flush()

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._tqdm is not None:
                self._tqdm.close()
            elif self.on and self._last_n != self.n:
                self._line()

    def __enter__(self) -> "Bar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def track(iterable, label: str, total: int | None = None, unit: str = "it"):
    """``iterable`` unchanged, counted on a :class:`Bar` when progress is on (``total`` defaults to ``len``)."""
    if not _enabled:
        yield from iterable
        return
    if total is None:
        try:
            total = len(iterable)
        except TypeError:
            total = None
    with Bar(label, total, unit) as bar:
        for item in iterable:
            yield item
            bar.update()


class ProgressExecutor(cf.Executor):
    """Wraps an executor (a process pool, the inline one or Dask's); counts its tasks on a :class:`Bar`."""

    def __init__(self, inner: cf.Executor, label: str):
        self.inner, self.label = inner, label
        self.bar = Bar(label, 0, "task")

    def __repr__(self) -> str:
        return f"ProgressExecutor({self.inner!r}, {self.label!r}: {self.bar.n}/{self.bar.total} tasks)"

    @property
    def submitted(self) -> int:
        return self.bar.total or 0

    @property
    def done(self) -> int:
        return self.bar.n

    def submit(self, fn, /, *args, **kwargs):
        self.bar.add_total(1)
        fut = self.inner.submit(fn, *args, **kwargs)
        fut.add_done_callback(lambda _f: self.bar.update(1))
        return fut

    def close(self) -> None:
        self.bar.close()

    def shutdown(self, wait=True, **kwargs):
        self.inner.shutdown(wait=wait, **kwargs)
        self.close()
