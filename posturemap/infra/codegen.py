"""CasADi functions compiled to C by the system compiler, cached by the hash of their generated source.

:func:`compile_function` generates C for a :class:`casadi.Function`, compiles it with
``$CC`` (default ``gcc``, else ``cc``) to a shared library under ``$POSTUREMAP_CACHE/casadi``
(default ``~/.cache/posturemap/casadi``) and loads it with :func:`casadi.external`.  The file name
carries a hash of the source and of CasADi's version, so a changed function or CasADi gets a
new library and an unchanged one is compiled once per machine; the library is written to a
temporary name and renamed, so concurrent processes never load a half-written file.

Without a compiler, with ``POSTUREMAP_NO_COMPILE`` set, or when compiling fails, the function is
returned as it is (CasADi's interpreter: same results, slower) -- unless compiling was demanded
(``enable=True``), which raises :class:`CodegenError` instead.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import os
import platform
import shutil
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

from .locks import file_lock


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


def compile_functions(funs, enable: bool | None = None, native: bool = False,
                      optimisation: str = "-O2") -> tuple[list, bool]:
    """:func:`compile_function` for several functions in one library (shared dependencies compiled once).

    ``native``: compile for this machine's CPU (``-march=native``; measured 25 % faster on the simulator's
    step); the CPU's identity then enters the hash, so a cache shared with another machine never loads it
    there.  ``optimisation``: gcc's level (``-O1`` for very large functions, whose ``-O2`` compile takes
    minutes).  The library is named after the first function and the hash of the generated source, CasADi's
    version and the flags.  Processes asking for the same library at once compile it once: the first holds a
    lock file beside it, the others wait and load its result.  The compile time, flags and CasADi version are
    kept beside the library (``<library>.so.json``)."""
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
        with tempfile.TemporaryDirectory() as tmp:
            name = names[0]
            cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
            for f in funs:
                cg.add(f)
            cg.generate(tmp + os.sep)
            src = Path(tmp, f"{name}.c").read_text()
            salt = ca.__version__ + " ".join(flags) + (_cpu_identity() if native else "")
            digest = hashlib.sha256((src + salt).encode()).hexdigest()[:20]
            cache = cache_dir()
            cache.mkdir(parents=True, exist_ok=True)
            so = cache / f"{name}_{digest}.so"
            if not so.exists():
                with file_lock(cache / f".{so.name}.lock"):
                    if not so.exists():          # another process may have compiled it while this one waited
                        _compile(compiler, flags, Path(tmp, f"{name}.c"), so)
        return [ca.external(n, str(so)) for n in names], True
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        if enable:
            raise CodegenError(f"compiling {label} failed: {exc}") from exc
        warnings.warn(f"posturemap: compiling {label} failed ({exc}); using CasADi's interpreter (slower)")
        return funs, False


def _compile(compiler: str, flags, source: Path, so: Path) -> None:
    t0 = time.perf_counter()
    out = source.with_name("out.so")
    subprocess.run([compiler, *flags, "-shared", "-fPIC", str(source), "-o", str(out)],
                   check=True, capture_output=True, timeout=1800)
    seconds = time.perf_counter() - t0
    tmp_so = so.with_name(f".{so.name}.{os.getpid()}.tmp")
    shutil.copyfile(out, tmp_so)
    os.replace(tmp_so, so)
    side = so.with_name(so.name + ".json")
    tmp_side = side.with_name(f".{side.name}.{os.getpid()}.tmp")
    tmp_side.write_text(json.dumps({"compile_s": seconds, "flags": list(flags), "casadi": ca.__version__}))
    os.replace(tmp_side, side)


def compile_concurrently(groups, enable: bool | None = None, optimisation: str = "-O2") -> list[tuple[list, bool]]:
    """:func:`compile_functions` for several libraries at once (one thread each: the compilers run in parallel,
    one core each).  ``groups``: lists of functions, one library per list."""
    groups = [list(g) for g in groups]
    with concurrent.futures.ThreadPoolExecutor(max(1, len(groups))) as pool:
        futures = [pool.submit(compile_functions, g, enable, False, optimisation) for g in groups]
        return [f.result() for f in futures]


__all__ = ["CodegenError", "cache_dir", "compile_concurrently", "compile_function", "compile_functions"]
