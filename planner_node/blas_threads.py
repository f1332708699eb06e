"""One BLAS thread for the solver: the OpenBLAS that CasADi bundles (under IPOPT's MUMPS) starts
as many threads as there are cores, and on KKT systems of the size the planner solves they wait
for work instead of doing it. Such a thread spins on the core the 4 kHz control loop or a second
benchmark worker needs, for no gain in solve time (``docs/performance.md``, "One BLAS thread").

:func:`single_blas_thread` sets the bundled library to one thread through its own API, which
works at any time (the environment variable ``OPENBLAS_NUM_THREADS`` is read once, when the
library is loaded, and CasADi loads it with the first IPOPT solver of a process).
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Optional

import casadi as ca

#: the OpenBLAS that CasADi's wheels bundle for IPOPT and MUMPS
OPENBLAS_SONAME = "libcasadi-tp-openblas.so.0"


def openblas() -> Optional[ctypes.CDLL]:
    """CasADi's bundled OpenBLAS (the instance IPOPT uses: the same shared object), or None when
    this CasADi has none."""
    path = Path(ca.__file__).resolve().parent / OPENBLAS_SONAME
    if not path.is_file():
        return None   # a CasADi built against another BLAS: nothing of ours to set
    try:
        return ctypes.CDLL(str(path))
    except OSError:
        return None


def single_blas_thread() -> int:
    """Set CasADi's OpenBLAS to one thread (unless ``OPENBLAS_NUM_THREADS`` asks otherwise) and
    return its thread count afterwards (0 when the library is not there)."""
    lib = openblas()
    if lib is None:
        return 0
    wanted = os.environ.get("OPENBLAS_NUM_THREADS", "1")
    try:
        n = max(int(wanted), 1)
    except ValueError:
        n = 1
    lib.openblas_set_num_threads(ctypes.c_int(n))
    return int(lib.openblas_get_num_threads())
