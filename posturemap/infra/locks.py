"""One run at a time per results folder: an advisory ``fcntl.flock`` on ``<folder>/.lock``.

Two runs writing into one subject folder would mix their artifacts, so every pipeline stage holds the
folder's lock while it runs (:mod:`posturemap.pipeline.folders`). A second run finds the lock taken,
says so once (``waiting for ... held by pid N``, on the ``posturemap`` logger) and waits; after
``timeout`` seconds (default :data:`DEFAULT_TIMEOUT_S`, ``posturemap --lock-timeout``) it gives up with
:class:`LockError` naming the folder and the holder. The lock is re-entrant within a process (a stage
inside ``reproduce`` takes the lock ``reproduce`` already holds) and is released by the kernel when the
holder exits, however it exits: a stale ``.lock`` file never blocks a later run. A run that ends, normally or
by an exception, removes its ``.lock`` file.
"""
from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import threading
import time
from pathlib import Path

from .artifacts import remove_write_leftovers
from .errors import PosturemapError

log = logging.getLogger("posturemap")

DEFAULT_TIMEOUT_S = 60.0
_POLL_S = 0.2
_held: dict = {}          # resolved lock path -> [fd, depth]
_guard = threading.Lock()


class LockError(PosturemapError, RuntimeError):
    """Another run holds the results folder."""


def set_default_timeout(seconds: float) -> None:
    """How long a run waits for a folder another run holds (s; 0: refuse at once)."""
    global DEFAULT_TIMEOUT_S
    if not seconds >= 0:
        raise ValueError(f"lock timeout must be >= 0 s, got {seconds}")
    DEFAULT_TIMEOUT_S = float(seconds)


def _holder(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    return text or "another process"


@contextlib.contextmanager
def file_lock(path: str | Path):
    """Hold an exclusive ``flock`` on the file ``path`` (created) for the ``with`` block, waiting as long as it
    takes: for short critical sections between processes (one compile of a shared library, :mod:`.codegen`),
    where :func:`folder_lock`'s timeout and one-lock-per-folder do not fit."""
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield Path(path)
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def try_file_lock(path: str | Path):
    """An exclusive ``flock`` on the file ``path`` (created) if no other holder has it now: the open file (close it
    to release) or None.  For work another process may already be doing (:mod:`.codegen`'s background compile)."""
    fh = open(path, "a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        return None
    return fh


@contextlib.contextmanager
def folder_lock(folder: str | Path, timeout: float | None = None):
    """Hold ``<folder>/.lock`` (the folder is created) for the ``with`` block; see the module docstring."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = (folder / ".lock").resolve()
    with _guard:
        entry = _held.get(path)
        if entry is not None:
            entry[1] += 1
    if entry is not None:
        try:
            yield path
        finally:
            with _guard:
                entry[1] -= 1
        return
    timeout = DEFAULT_TIMEOUT_S if timeout is None else timeout
    deadline = time.monotonic() + timeout
    said = False
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            holder = _holder(path)
            if time.monotonic() >= deadline:
                raise LockError(f"results folder {folder} is in use by {holder} (lock {path}); waited "
                                f"{timeout:g} s: let that run finish, or give --lock-timeout") from None
            if not said:
                log.warning("waiting up to %g s for results folder %s, in use by %s", timeout, folder, holder)
                said = True
            time.sleep(_POLL_S)
            continue
        # the holder before us unlinks the file on release: a lock on an unlinked inode guards nothing, so
        # take it only if the path still names the file we locked
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}\n".encode())
        # a run killed mid-write (we hold the lock now: none of ours is writing here) left temporaries behind
        for f in remove_write_leftovers(folder):
            log.info("removed %s, left by a run killed while writing", f)
    except BaseException:
        os.close(fd)
        raise
    entry = [fd, 1]
    with _guard:
        _held[path] = entry
    try:
        yield path
    finally:
        with _guard:
            entry[1] -= 1
            release = entry[1] == 0
            if release:
                del _held[path]
        if release:
            # unlink while still holding the flock (a waiter re-checks the inode), then close to release it:
            # a finished or failed run leaves no .lock behind; one killed by SIGKILL leaves a file no one holds
            with contextlib.suppress(OSError):
                os.unlink(path)
            os.close(fd)
