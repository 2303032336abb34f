"""Which threading layer runs the parallel kernels: Intel TBB when it is installed, else OpenMP.

Measured on the 2-vCPU reference machine (BENCHMARKS.md): a batched fast-time run (1000 teams)
is ~40% faster on TBB than on OpenMP with sleeping threads, because OpenMP's sleeping worker
takes ~50 µs to wake at every parallel region (one per 400 Hz tick), while TBB's workers spin
briefly before they sleep. OpenMP with spinning threads (``OMP_WAIT_POLICY=ACTIVE``) was as fast
but 10x slower on a machine with another busy process; TBB was not (tests in the benchmark
notes). An idle TBB pool costs no CPU.

The ``tbb`` wheel puts ``libtbb.so.12`` in the environment's ``lib/``, which the dynamic loader
does not search, so numba's TBB layer would not load: the library is loaded here first, by path.
A user's own choice (``NUMBA_THREADING_LAYER``) wins; any failure leaves numba's default (OpenMP).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib
import os
import sys
from pathlib import Path

import numba


def _load_tbb() -> bool:
    """Load libtbb.so.12 globally (from this environment's lib/ or the loader's path)."""
    names = [Path(p) / "lib" / "libtbb.so.12" for p in dict.fromkeys((sys.prefix, sys.base_prefix))]
    for path in names:
        if path.exists():
            try:
                ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
                return True
            except OSError:
                pass
    found = ctypes.util.find_library("tbb")
    if found:
        try:
            ctypes.CDLL(found, mode=ctypes.RTLD_GLOBAL)
            return True
        except OSError:
            return False
    return False


def select() -> str:
    """Choose the layer (before the first parallel kernel runs); returns numba's setting."""
    if os.environ.get("NUMBA_THREADING_LAYER"):
        return str(numba.config.THREADING_LAYER)
    if sys.platform.startswith("linux") and _load_tbb():
        try:
            importlib.import_module("numba.np.ufunc.tbbpool")  # the layer's module loads
            numba.config.THREADING_LAYER = "tbb"
        except ImportError:
            pass
    return str(numba.config.THREADING_LAYER)


LAYER = select()
"""numba's threading-layer setting as chosen at import ("tbb", or numba's default)."""

__all__ = ["LAYER", "select"]
