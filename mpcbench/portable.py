"""Results that reproduce across CPUs: ``mpcbench --portable COMMAND ...``.

What reproduces where, as measured (``docs/reproducibility.md``): a study's non-timing numbers
are identical bit for bit when it is run again on the same machine with the same libraries.
Across CPUs they need not be: the compiled code that computes them is chosen per CPU at run time,

- numba compiles its kernels for the host CPU (``NUMBA_CPU_NAME``: AVX2, AVX-512, FMA where
  present, so other instructions and, with ``fastmath``, other summation orders),
- OpenBLAS (numpy's and scipy's, which numba's ``np.dot`` calls) picks a kernel per CPU
  (``OPENBLAS_CORETYPE``) and may split a product across threads,
- numpy dispatches its loops to the CPU's SIMD extensions (``NPY_DISABLE_CPU_FEATURES``),
- glibc's libm picks FMA and AVX2 variants of ``exp``, ``sin``, ... (``GLIBC_TUNABLES``),

and each may round the last bit differently. An exact QP solver's closed loop absorbs that
(measured on another CPU: every exact backend's runs matched to 1e-12), but a metaheuristic's
random search branches on it, and a chaotic closed loop amplifies it (SSA's per-seed RMSE moved
by up to 50 %).

``--portable`` runs the command again in a fresh process whose environment fixes all four to
what every x86-64 CPU that numpy 2 runs on has (x86-64-v2: SSE4.2): numba kernels for the
``generic`` target, OpenBLAS's ``Nehalem`` kernels on one thread (its ``Prescott`` ones, SSE3,
cost SSA's loop a fifth to two thirds more, measured), numpy's baseline loops (every dispatched
extension disabled), and libm's baseline variants. The same command and library set then runs
the same instructions on any such CPU. Worker processes inherit the environment; Dask workers
started elsewhere do not (start them with the environment :func:`portable_environment` gives).
Its cost is measured by ``mpcbench bench portable``.
"""

from __future__ import annotations

import os
import sys
from typing import NoReturn

__all__ = ["MARKER", "is_portable", "portable_environment", "reexec_portable"]

#: set in the environment of a portable process (and its workers)
MARKER = "MPCBENCH_PORTABLE"
#: the CPU features glibc's ifunc resolvers must not use (glibc >= 2.33 names)
_GLIBC_OFF = ("AVX", "AVX2", "FMA", "FMA4", "AVX512F", "AVX512DQ", "AVX512CD", "AVX512BW",
              "AVX512VL", "AVX512ER", "AVX512PF", "AVX_VNNI", "AVX512_VNNI", "ERMS", "FSRM")


def _numpy_dispatched() -> list[str]:
    """numpy's run-time dispatched CPU extensions (all of them are switched off)."""
    import importlib

    for name in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):  # 2.x, 1.x
        try:
            return list(getattr(importlib.import_module(name), "__cpu_dispatch__", []))
        except ImportError:
            continue
    return []


def portable_environment() -> dict[str, str]:
    """The environment variables of a portable process (see the module doc)."""
    return {
        MARKER: "1",
        "NUMBA_CPU_NAME": "generic",
        "OPENBLAS_CORETYPE": "Nehalem",
        "OPENBLAS_NUM_THREADS": "1",
        "NPY_DISABLE_CPU_FEATURES": " ".join(_numpy_dispatched()),
        "GLIBC_TUNABLES": "glibc.cpu.hwcaps=" + ",".join(f"-{f}" for f in _GLIBC_OFF),
    }


def is_portable() -> bool:
    """Whether this process runs in the portable environment."""
    return os.environ.get(MARKER) == "1"


def reexec_portable(argv: list[str]) -> NoReturn:
    """Replace this process by ``python -m mpcbench.cli ARGV`` in the portable environment
    (the variables must be set before numba, numpy and libm are loaded)."""
    env = {**os.environ, **portable_environment()}
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, "-m", "mpcbench.cli", *argv], env)
