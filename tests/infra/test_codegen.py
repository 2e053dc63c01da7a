import casadi as ca
import numpy as np
import pytest

from posturemap.infra.codegen import CodegenError, cache_dir, compile_function


def _fun(name="posturemap_test_fn", k=3.0):
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2)
    return ca.Function(name, [x, y], [ca.sin(x) * k + ca.sum1(y), ca.dot(x, x) * y], ["x", "y"], ["a", "b"])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("POSTUREMAP_CACHE", str(tmp_path))
    monkeypatch.delenv("POSTUREMAP_NO_COMPILE", raising=False)
    monkeypatch.delenv("CC", raising=False)
    return tmp_path / "casadi"


def test_the_cache_follows_the_environment(cache):
    assert cache_dir() == cache


def test_compiled_equals_interpreted_and_is_cached_by_source(cache):
    import shutil
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    fun = _fun()
    fast, compiled = compile_function(fun)
    assert compiled and fast is not fun
    x, y = np.array([0.1, -0.4, 2.0]), np.array([1.5, -0.5])
    for a, b in zip(fast(x, y), fun(x, y)):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-14)
    libs = sorted(cache.glob("posturemap_test_fn_*.so"))
    assert len(libs) == 1 and not list(cache.glob(".*.tmp"))
    mtime = libs[0].stat().st_mtime_ns
    again, compiled = compile_function(_fun())                  # same source: the library is reused
    assert compiled and sorted(cache.glob("posturemap_test_fn_*.so")) == libs
    assert libs[0].stat().st_mtime_ns == mtime
    compile_function(_fun(k=4.0))                               # other source: another library
    assert len(list(cache.glob("posturemap_test_fn_*.so"))) == 2


def test_compilation_can_be_switched_off(cache, monkeypatch):
    fun = _fun()
    assert compile_function(fun, enable=False) == (fun, False)
    monkeypatch.setenv("POSTUREMAP_NO_COMPILE", "1")
    assert compile_function(fun) == (fun, False)
    assert compile_function(fun, enable=True) == (fun, False)    # the environment wins
    assert not cache.exists()


def test_without_a_compiler_falls_back_or_raises_when_demanded(cache, monkeypatch):
    monkeypatch.setenv("PATH", "")
    monkeypatch.setenv("CC", "no-such-compiler")
    fun = _fun()
    assert compile_function(fun) == (fun, False)
    with pytest.raises(CodegenError, match="no C compiler"):
        compile_function(fun, enable=True)


def test_a_failing_compiler_warns_or_raises_when_demanded(cache, monkeypatch):
    import shutil
    if shutil.which("false") is None:
        pytest.skip("no 'false' command")
    monkeypatch.setenv("CC", "false")                           # a "compiler" that always fails
    fun = _fun(name="posturemap_test_fails")
    with pytest.warns(UserWarning, match="compiling posturemap_test_fails failed"):
        assert compile_function(fun) == (fun, False)
    with pytest.raises(CodegenError, match="failed"):
        compile_function(fun, enable=True)
    assert not list(cache.glob("posturemap_test_fails_*.so"))
    assert issubclass(CodegenError, RuntimeError)


def test_concurrent_compiles_of_one_library_compile_it_once_and_record_its_time(cache):
    """Two processes asking for the same library at once: one compiles (holding the lock), the other waits and
    loads it; the side file says how long the compile took and with which flags; bad levels are refused."""
    import json
    import multiprocessing
    import shutil
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    from posturemap.infra.codegen import compile_concurrently, compile_functions
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=compile_functions, args=([_fun("posturemap_lock_fn")],), kwargs={"optimisation": "-O1"})
             for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    libs = sorted(cache.glob("posturemap_lock_fn_*.so"))
    assert len(libs) == 1 and not list(cache.glob(".*.tmp"))
    side = json.loads(libs[0].with_name(libs[0].name + ".json").read_text())
    assert side["flags"] == ["-O1"] and side["compile_s"] > 0
    (a, ok_a), (b, ok_b) = compile_concurrently([[_fun("posturemap_par_a")], [_fun("posturemap_par_b", k=2.0)]],
                                                optimisation="-O1")
    assert ok_a and ok_b
    x, y = np.array([0.1, -0.4, 2.0]), np.array([1.5, -0.5])
    np.testing.assert_allclose(np.array(b[0](x, y)[0]), np.array(_fun(k=2.0)(x, y)[0]), rtol=1e-14)
    with pytest.raises(ValueError, match="optimisation"):
        compile_functions([_fun()], optimisation="-O9")


def test_a_background_compile_makes_others_evaluate_meanwhile(cache, monkeypatch):
    """BackgroundCompile holds the library's lock from the start: compile_functions(wait=False) says
    CompilePending (compile_concurrently hands the functions back uncompiled) until it is done; then every
    caller loads the library.  A library already there is not compiled again."""
    import shutil
    import threading
    from posturemap.infra import codegen
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    gate, real = threading.Event(), codegen._compile

    def slow(*args):               # holds the compile until the test has asked while it runs
        gate.wait(30)
        real(*args)
    monkeypatch.setattr(codegen, "_compile", slow)
    fun = _fun("posturemap_bg_fn")
    job = codegen.BackgroundCompile([[fun]], optimisation="-O1")
    assert len(job.threads) == 1
    with pytest.raises(codegen.CompilePending):
        codegen.compile_functions([fun], optimisation="-O1", wait=False)
    (same, ok), = codegen.compile_concurrently([[fun]], optimisation="-O1", wait=False)
    assert ok is None and same[0] is fun
    gate.set()
    record = job.join()
    assert record["n_compiled"] == 1 and record["errors"] == [] and record["wall_s"] > 0
    (lib, ok), = codegen.compile_concurrently([[fun]], optimisation="-O1", wait=False)
    assert ok is True and lib[0].is_a("External")
    x, y = np.array([0.1, -0.4, 2.0]), np.array([1.5, -0.5])
    for a, b in zip(lib[0](x, y), fun(x, y)):
        assert np.array_equal(np.array(a), np.array(b))         # the interpreter's bits
    assert codegen.BackgroundCompile([[fun]], optimisation="-O1").threads == []


_LOAD = """
import sys, numpy as np, casadi as ca
from posturemap.infra.codegen import compile_function
x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
f = ca.Function("posturemap_damage_fn", [x, y], [ca.sin(x) * 3.0 + ca.sum1(y)], ["x", "y"], ["a"])
g, ok = compile_function(f, enable=True)
print(ok, np.array(g([0.1, -0.4, 2.0], [1.5, -0.5])).ravel().tolist())
"""


@pytest.mark.parametrize("damage", ["truncated", "garbled", "no-record", "empty"])
def test_a_damaged_compiled_library_is_rebuilt_not_loaded(cache, damage):
    """A truncated library killed the process with SIGBUS (rc -7), a garbled one with SIGSEGV (rc -11), on every
    rerun: the library is checked against the size and SHA-256 recorded at build, and rebuilt."""
    import json
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path
    if shutil.which("gcc") is None and shutil.which("cc") is None:
        pytest.skip("no C compiler")
    env = {**os.environ, "POSTUREMAP_CACHE": str(cache.parent),
           "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    run = lambda: subprocess.run([sys.executable, "-c", _LOAD], capture_output=True, text=True, env=env, timeout=300)
    first = run()
    assert first.returncode == 0, first.stderr
    (lib,) = cache.glob("posturemap_damage_fn_*.so")
    record = json.loads(lib.with_name(lib.name + ".json").read_text())
    assert record["size"] == lib.stat().st_size and len(record["sha256"]) == 64
    data = lib.read_bytes()
    if damage == "truncated":
        lib.write_bytes(data[: len(data) // 2])
    elif damage == "garbled":
        lib.write_bytes(data[:4096] + bytes(b ^ 0x5A for b in data[4096:]))
    elif damage == "no-record":
        lib.with_name(lib.name + ".json").write_text(json.dumps({"compile_s": 1.0}))
        lib.write_bytes(data[:-100] + b"\0" * 100)
    else:
        lib.write_bytes(b"")
    again = run()
    assert again.returncode == 0, (again.returncode, again.stderr)
    assert again.stdout == first.stdout
    assert "rebuilding compiled library" in again.stderr and lib.name in again.stderr
    assert lib.read_bytes() == data                              # rebuilt: the same bytes as the first build
