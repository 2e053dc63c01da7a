import os as _os


def _pin_blas_kernels() -> None:
    # OpenBLAS picks its kernels by CPU (DYNAMIC_ARCH) and they round matrix products differently in the last
    # bit (the same map maximum: 1.691520912674239 m/s^2 with Haswell's kernels, ...2425 with SkylakeX's), which
    # the stages downstream carry into their results. Every x86-64 CPU with AVX2 and FMA runs Haswell's set;
    # it must be chosen before numpy loads OpenBLAS, and a choice of the user's is kept (docs/reproducibility.md).
    if "OPENBLAS_CORETYPE" in _os.environ:
        return
    try:
        with open("/proc/cpuinfo") as fh:
            flags = next((line.split(":", 1)[1].split() for line in fh if line.startswith("flags")), [])
    except OSError:
        return
    if "avx2" in flags and "fma" in flags:
        _os.environ["OPENBLAS_CORETYPE"] = "Haswell"


_pin_blas_kernels()
