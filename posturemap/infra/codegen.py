"""CasADi functions compiled to C by the system compiler, cached by the hash of their generated source.

:func:`compile_function` generates C for a :class:`casadi.Function`, compiles it with
``$CC`` (default ``gcc``, else ``cc``) to a shared library under ``$POSTUREMAP_CACHE/casadi``
(default ``~/.cache/posturemap/casadi``) and loads it with :func:`casadi.external`.  The file name
carries a hash of the source and of CasADi's version, so a changed function or CasADi gets a
new library and an unchanged one is compiled once per machine; the library is written to a
temporary name and renamed, so concurrent processes never load a half-written file.

Every library is verified before it is loaded: its size and SHA-256, recorded at build in the
sidecar ``<library>.so.json``, must match the file (:func:`library_ok`).  A truncated or garbled
library (loading one kills the process: SIGBUS, SIGSEGV) or one without that record is rebuilt,
with a warning naming it.

Without a compiler, with ``POSTUREMAP_NO_COMPILE`` set, or when compiling fails, the function is
returned as it is (CasADi's interpreter: same results, slower) -- unless compiling was demanded
(``enable=True``), which raises :class:`CodegenError` instead.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import logging
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import time
import warnings
from pathlib import Path

import casadi as ca

from .locks import file_lock, try_file_lock

log = logging.getLogger("posturemap")


class CodegenError(RuntimeError):
    """Compiling a CasADi function was demanded (``enable=True``) and is not possible."""


def cache_dir() -> Path:
    """Where the compiled libraries live: ``$POSTUREMAP_CACHE/casadi`` (default ``~/.cache/posturemap/casadi``)."""
    return Path(os.environ.get("POSTUREMAP_CACHE", Path.home() / ".cache" / "posturemap")) / "casadi"


def compile_function(fun: ca.Function, enable: bool | None = None) -> tuple[ca.Function, bool]:
    """``(fun compiled to C, True)`` (cached by the hash of its source) or, failing that, ``(fun, False)``.

    ``enable``: None compiles when a C compiler is available and falls back to ``fun`` (with a
    warning if compiling fails); True demands compilation (:class:`CodegenError` otherwise);
    False never compiles.  The environment variable ``POSTUREMAP_NO_COMPILE`` disables compilation.
    """
    funs, ok = compile_functions([fun], enable)
    return funs[0], ok


def _cpu_identity() -> str:
    """The CPU's model name and feature flags (what ``-march=native`` compiles for)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.machine() + platform.processor()
    keep = [ln for ln in lines if ln.startswith(("model name", "flags", "Features", "CPU part"))]
    return "\n".join(dict.fromkeys(keep)) or platform.machine()


def _sidecar(so: Path) -> Path:
    return so.with_name(so.name + ".json")


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_VERIFIED: dict = {}          # library path -> (size, mtime_ns) when it last verified (hashed once per process)


def library_ok(so: Path) -> bool:
    """Whether the library ``so`` exists and matches the size and SHA-256 its sidecar recorded at build.

    A damaged one (or one without the record: built before it was kept) is reported on the ``posturemap``
    logger; the caller rebuilds it.  Loading an unverified library can kill the process (SIGBUS, SIGSEGV)."""
    so = Path(so)
    try:
        st = so.stat()
    except OSError:
        return False
    if _VERIFIED.get(so) == (st.st_size, st.st_mtime_ns):
        return True
    try:
        record = json.loads(_sidecar(so).read_text())
        size, digest = record["size"], record["sha256"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        log.warning("rebuilding compiled library %s: no readable size and checksum record (%s)", so,
                    type(exc).__name__)
        return False
    if size != st.st_size or digest != _digest(so):
        log.warning("rebuilding compiled library %s: it does not match the size and SHA-256 recorded at build "
                    "(truncated or damaged)", so)
        return False
    _VERIFIED[so] = (st.st_size, st.st_mtime_ns)
    return True


class CompilePending(RuntimeError):
    """The library is being compiled by another process or thread (``compile_functions(..., wait=False)``)."""


_LIBRARIES: dict = {}        # (ids of the functions, flags) -> (library path, functions, C source or None)


def _generate(funs, flags, native: bool) -> tuple[str, Path]:
    """The C of ``funs`` (one file, named after the first) and the library path its hash names."""
    name = funs[0].name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in funs:
            cg.add(f)
        cg.generate(tmp + os.sep)
        src = Path(tmp, f"{name}.c").read_text()
    salt = ca.__version__ + " ".join(flags) + (_cpu_identity() if native else "")
    digest = hashlib.sha256((src + salt).encode()).hexdigest()[:20]
    return src, cache_dir() / f"{name}_{digest}.so"


def _library_path(funs, flags, native: bool) -> Path:
    """The library of ``funs``: its source generated once per process (kept until it is compiled)."""
    key = (tuple(id(f) for f in funs), flags)
    if key not in _LIBRARIES:
        src, so = _generate(funs, flags, native)
        _LIBRARIES[key] = (so, funs, None if library_ok(so) else src)   # (funs: keeps the ids alive)
    return _LIBRARIES[key][0]


def _source(funs, flags, native: bool) -> str:
    """The C of ``funs`` (:func:`_library_path` keeps it; generated again if it was not kept)."""
    so, kept, src = _LIBRARIES[(tuple(id(f) for f in funs), flags)]
    return src if src is not None else _generate(funs, flags, native)[0]


def compile_functions(funs, enable: bool | None = None, native: bool = False,
                      optimisation: str = "-O2", wait: bool = True) -> tuple[list, bool]:
    """:func:`compile_function` for several functions in one library (shared dependencies compiled once).

    ``native``: compile for this machine's CPU (``-march=native``; measured 25 % faster on the simulator's
    step); the CPU's identity then enters the hash, so a cache shared with another machine never loads it
    there.  ``optimisation``: gcc's level (``-O1`` for very large functions, whose ``-O2`` compile takes
    minutes).  The library is named after the first function and the hash of the generated source, CasADi's
    version and the flags.  Processes asking for the same library at once compile it once: the first holds a
    lock file beside it, the others wait and load its result -- or, with ``wait=False``, get
    :class:`CompilePending` at once (they may evaluate ``funs`` meanwhile: CasADi's interpreter gives the same
    bits, measured on the trajectory optimisation's node derivatives).  The compile time, flags and CasADi
    version are kept beside the library (``<library>.so.json``)."""
    funs = list(funs)
    if optimisation not in ("-O0", "-O1", "-O2", "-O3", "-Os"):
        raise ValueError(f"optimisation must be one of -O0, -O1, -O2, -O3, -Os; got {optimisation!r}")
    flags = (optimisation, "-march=native") if native else (optimisation,)
    if enable is False or os.environ.get("POSTUREMAP_NO_COMPILE"):
        return funs, False
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    names = [f.name() for f in funs]
    label = ", ".join(names)
    if compiler is None:
        if enable:
            raise CodegenError(f"no C compiler found to compile {label}")
        return funs, False
    try:
        so = _library_path(funs, flags, native)
        if not library_ok(so):
            so.parent.mkdir(parents=True, exist_ok=True)
            lock = so.with_name(f".{so.name}.lock")
            if wait:
                with file_lock(lock):
                    if not library_ok(so):      # another process may have compiled it while this one waited
                        _compile_into(compiler, flags, funs, native, so)
            else:
                fh = try_file_lock(lock)
                if fh is None:
                    raise CompilePending(f"{label}: being compiled by another process")
                try:
                    if not library_ok(so):
                        _compile_into(compiler, flags, funs, native, so)
                finally:
                    fh.close()
            if not library_ok(so):
                raise CodegenError(f"compiled library {so} does not verify after building it")
        return [ca.external(n, str(so)) for n in names], True
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        if isinstance(exc, CompilePending):
            raise
        if enable:
            raise CodegenError(f"compiling {label} failed: {exc}") from exc
        warnings.warn(f"posturemap: compiling {label} failed ({exc}); using CasADi's interpreter (slower)")
        return funs, False


def _compile_into(compiler: str, flags, funs, native: bool, so: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp, f"{funs[0].name()}.c")
        source.write_text(_source(funs, flags, native))
        _compile(compiler, flags, source, so)
    key = (tuple(id(f) for f in funs), flags)
    _LIBRARIES[key] = _LIBRARIES[key][:2] + (None,)                       # compiled: the source is not needed


class BackgroundCompile:
    """Libraries compiled in threads of this process (one per list of ``groups``, as :func:`compile_concurrently`),
    each lock taken before this returns: a process asking meanwhile with ``wait=False`` gets
    :class:`CompilePending` and evaluates with the interpreter until :meth:`join` (or the library) is done.
    A library already compiled, or being compiled elsewhere, is left alone.  The C is generated here, in the
    calling thread; the threads only run the compiler (a process forked meanwhile -- an executor's worker --
    inherits no CasADi state held by another thread)."""

    def __init__(self, groups, optimisation: str = "-O2"):
        self.compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
        self.t0, self.threads, self.errors = time.perf_counter(), [], []
        self._tmp = tempfile.TemporaryDirectory()
        if self.compiler is None or os.environ.get("POSTUREMAP_NO_COMPILE"):
            return
        flags = (optimisation,)
        for k, group in enumerate(groups):
            funs = list(group)
            so = _library_path(funs, flags, False)
            if library_ok(so):
                continue
            so.parent.mkdir(parents=True, exist_ok=True)
            fh = try_file_lock(so.with_name(f".{so.name}.lock"))
            if fh is None:
                continue
            source = Path(self._tmp.name, str(k), f"{funs[0].name()}.c")
            source.parent.mkdir()
            source.write_text(_source(funs, flags, False))
            t = threading.Thread(target=self._run, args=(source, flags, so, fh), daemon=True,
                                 name=f"compile {funs[0].name()}")
            t.start()
            self.threads.append(t)

    def _run(self, source: Path, flags, so: Path, fh) -> None:
        try:
            if not library_ok(so):
                _compile(self.compiler, flags, source, so)
        except (OSError, subprocess.SubprocessError) as exc:
            self.errors.append(f"{source.stem}: {exc}")
        finally:
            fh.close()

    def running(self) -> int:
        """How many compilers are still running (each keeps one core busy)."""
        return sum(t.is_alive() for t in self.threads)

    def join(self) -> dict:
        """Wait for the compiles; what they took (wall s since the start) and any failure."""
        for t in self.threads:
            t.join()
        self._tmp.cleanup()
        return {"n_compiled": len(self.threads), "wall_s": time.perf_counter() - self.t0, "errors": list(self.errors)}


def _compile(compiler: str, flags, source: Path, so: Path) -> None:
    t0 = time.perf_counter()
    out = source.with_name("out.so")
    subprocess.run([compiler, *flags, "-shared", "-fPIC", str(source), "-o", str(out)],
                   check=True, capture_output=True, timeout=1800)
    seconds = time.perf_counter() - t0
    record = {"compile_s": seconds, "flags": list(flags), "casadi": ca.__version__, "size": out.stat().st_size,
              "sha256": _digest(out)}
    # the library first, then its record: a library without a matching record is never loaded
    tmp_so = so.with_name(f".{so.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    shutil.copyfile(out, tmp_so)
    os.replace(tmp_so, so)
    side = _sidecar(so)
    tmp_side = side.with_name(f".{side.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp_side.write_text(json.dumps(record))
    os.replace(tmp_side, side)


def compile_concurrently(groups, enable: bool | None = None, optimisation: str = "-O2",
                         wait: bool = True) -> list[tuple[list, bool | None]]:
    """:func:`compile_functions` for several libraries at once (one thread each: the compilers run in parallel,
    one core each).  ``groups``: lists of functions, one library per list.  ``wait=False``: a library another
    process or thread is compiling comes back as ``(its functions as given, None)`` instead of being waited for."""
    groups = [list(g) for g in groups]

    def one(g):
        try:
            return compile_functions(g, enable, False, optimisation, wait)
        except CompilePending:
            return g, None
    with concurrent.futures.ThreadPoolExecutor(max(1, len(groups))) as pool:
        return list(pool.map(one, groups))


__all__ = ["BackgroundCompile", "CodegenError", "CompilePending", "cache_dir", "compile_concurrently", "compile_function",
           "compile_functions", "library_ok"]
