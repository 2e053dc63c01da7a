"""One executor interface for every expensive stage: inline (one worker), local processes, or a Dask cluster.

``make_executor(scheduler, workers, label)`` yields a ``concurrent.futures.Executor``: tasks run in this
process when ``workers == 1``, on a process pool otherwise, and on a Dask cluster when given its
scheduler address. With console progress on (:mod:`posturemap.infra.progress`) it reports tasks as they finish.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os

from . import progress
from .errors import PosturemapError

SCHEDULER_CONNECT_TIMEOUT_S = 5.0


class SchedulerError(PosturemapError, ConnectionError):
    """The Dask scheduler given by address cannot be reached."""


def _probe(scheduler: str, timeout: float) -> None:
    """Open and close one distributed comm to the scheduler, handshake included, within ``timeout`` s
    (``distributed.Client`` waits for the handshake without a limit: a port that accepts the connection
    and never answers would hang it)."""
    import asyncio
    from distributed.comm import connect as comm_connect

    async def probe():
        comm = await asyncio.wait_for(comm_connect(scheduler, timeout=timeout), timeout)
        await comm.close()
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        asyncio.run(probe())       # no event loop running here (the command line): probe
    # inside a running loop (a notebook) leave it to the Client


def connect(scheduler: str, timeout: float = SCHEDULER_CONNECT_TIMEOUT_S):
    """A ``distributed.Client`` of the scheduler at ``scheduler``, or :class:`SchedulerError` within
    about ``timeout`` s (refused, unreachable, not answering, or not a scheduler)."""
    from distributed import Client
    try:
        _probe(scheduler, timeout)
        return Client(scheduler, set_as_default=False, timeout=timeout)
    except Exception as exc:     # refused, timed out, a bad address, a port that speaks another protocol
        detail = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler!r} within {timeout:g} s ({detail}); "
                             "is it running, and is the address tcp://host:port?") from exc


class _InlineExecutor(cf.Executor):
    """Runs tasks in this process (workers=1): same interface, no pickling, easy to debug."""

    def submit(self, fn, /, *args, **kwargs):
        future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # delivered through the future, as a pool would
            future.set_exception(exc)
        return future


def runs_tasks_here(executor) -> bool:
    """True for no executor and for the inline one (wrapped in progress or not): its tasks run in this process,
    so callers must not drive it from several threads (the tasks share this process's compiled functions and
    their buffers)."""
    return executor is None or isinstance(getattr(executor, "inner", executor), _InlineExecutor)


def _mp_context():
    # fork: workers inherit the imported modules (fast start, works from any __main__); the parent's
    # only threads at this point wait on a compiler subprocess (codegen.BackgroundCompile: they hold no
    # CasADi or Python state the workers use).  Elsewhere (macOS, Windows) spawn is the safe default.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


@contextlib.contextmanager
def make_executor(scheduler: str | None = None, workers: int | None = None, label: str = "posturemap"):
    """Local processes by default; a Dask cluster when given its scheduler address.

    With console progress on (:mod:`posturemap.infra.progress`) the executor reports its tasks as they finish.
    A scheduler that does not answer within :data:`SCHEDULER_CONNECT_TIMEOUT_S` raises :class:`SchedulerError`.
    """
    @contextlib.contextmanager
    def wrap(ex):
        if not progress.enabled():
            yield ex
            return
        counted = progress.ProgressExecutor(ex, label)
        try:
            yield counted
        finally:
            counted.close()
    if scheduler:
        with connect(scheduler) as client, wrap(client.get_executor()) as ex:
            yield ex
        return
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        with wrap(_InlineExecutor()) as ex:
            yield ex
        return
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=_mp_context())
    try:
        with wrap(pool) as ex:
            yield ex
    except BaseException:
        # interrupted (Ctrl-C) or failed: drop the queued tasks and stop the running ones instead of draining
        # them (a worker the terminal's Ctrl-C did not reach would finish its point first); what finished is
        # already written by its stage, and a task stopped here is never written
        running = list((getattr(pool, "_processes", None) or {}).values())     # (shutdown forgets them)
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in running:
            with contextlib.suppress(Exception):
                proc.terminate()
        with contextlib.suppress(Exception):
            pool.shutdown(wait=True)
        raise
    pool.shutdown(wait=True)
