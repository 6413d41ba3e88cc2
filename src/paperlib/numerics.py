"""Numerical pins of the pipeline's Jupyter kernel: one set of floating-point code paths.

Float sums depend on the code path each library picks for the CPU at hand (OpenBLAS's
kernel and thread split, MKL's and ATen's SIMD width, NumPy's AVX-512 loops). A flown
trajectory amplifies a last-bit difference, so DAgger relabels other states and trains
another net (README: Reproducibility). On x86-64 with AVX2 and FMA, :data:`PINS` tells
every library to take its AVX2 path and OpenBLAS one thread, so that such CPUs compute
the same numbers: AMD ones do (Zen 1 and Zen 3, README); on Intel ones torch's MKL runs
other GEMM code whatever the environment says (``benchmarks/mkl_branches.py``). The pins
are environment variables read when each library loads, so they live in the kernel spec
that papermill starts (``make env`` runs ``python -m paperlib.numerics``), not in the code.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: Environment of the pipeline's kernel on x86-64 CPUs with AVX2 and FMA.
PINS = {
    "OPENBLAS_CORETYPE": "Haswell",  # OpenBLAS's AVX2 kernels (NumPy's and SciPy's)
    "OPENBLAS_NUM_THREADS": "1",  # its results depend on the thread split
    "MKL_CBWR": "AVX2",  # torch's MKL: conditional numerical reproducibility, AVX2 path
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's own vectorised kernels
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # NumPy's AVX-512 loops
}


def pins_apply(cpuinfo: str | Path = "/proc/cpuinfo") -> bool:
    """Whether this CPU runs the pinned paths: x86-64 with the AVX2 and FMA flags."""
    try:
        flags = set(Path(cpuinfo).read_text().split())
    except OSError:  # not Linux: no way to check, so no pins
        return False
    return {"avx2", "fma"} <= flags


def install_kernel(name: str = "python3", display_name: str = "Python 3 (paperlib)") -> str:
    """Register this interpreter's Jupyter kernel (in ``sys.prefix``) with :data:`PINS`
    in its environment where :func:`pins_apply`; returns the kernel spec's directory."""
    from ipykernel.kernelspec import install

    env = dict(PINS) if pins_apply() else None
    return install(kernel_name=name, display_name=display_name, prefix=sys.prefix, env=env)


if __name__ == "__main__":
    where = install_kernel()
    print(
        f"kernel in {where}: " + ("numerical pins set" if pins_apply() else "no pins (no AVX2+FMA)")
    )
