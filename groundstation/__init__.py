"""groundstation: a team of quadcopters carrying one cable-suspended payload (Han et al., 2022)."""

import os

# Every matrix here is tiny: OpenBLAS's worker threads only spin (on a 2-core machine, on the core
# the parallel kernels need). One thread unless the user set it; read when numpy loads OpenBLAS,
# so it holds when groundstation is imported before numpy (the CLI, the benchmarks).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
