import casadi  # noqa: F401  (its OpenBLAS is one of the copies the limiter must find)
import numpy  # noqa: F401
import pytest

from posturemap.infra.blas import limit_blas_threads, openblas_handles


def test_finds_casadi_and_numpy_openblas():
    assert len(openblas_handles()) >= 2


def test_limit_sets_and_restores_every_copy():
    handles = openblas_handles()
    before = [int(get()) for _, get in handles]
    with limit_blas_threads(1) as lim:
        assert len(lim._saved) == len(handles)
        assert all(int(get()) == 1 for _, get in handles)
    assert [int(get()) for _, get in handles] == before


def test_bad_thread_count_refused():
    with pytest.raises(ValueError, match="thread count"):
        limit_blas_threads(0)


def test_import_pins_one_blas_kernel_set_unless_the_user_chose_one():
    import os
    import subprocess
    import sys
    code = "import posturemap, os; print(os.environ.get('OPENBLAS_CORETYPE'))"
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True).stdout.strip()
    flags = next((ln for ln in open("/proc/cpuinfo") if ln.startswith("flags")), "").split()
    assert got == ("Haswell" if "avx2" in flags and "fma" in flags else "None")
    env["OPENBLAS_CORETYPE"] = "Sandybridge"
    got = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True).stdout.strip()
    assert got == "Sandybridge"
