"""What a second core is worth on this machine: a compute-bound numba loop timed alone, then as
two processes at once (not part of pass/fail).

On a virtual machine two vCPUs need not give twice one's throughput (they may share a physical
core or be throttled together); the batched evaluation's parallel speed-up cannot exceed the
ratio printed here.

Usage: python bench/bench_cores.py
"""

from __future__ import annotations

import subprocess
import sys
import time

CHILD = r"""
import time
import numpy as np
from numba import njit

@njit
def work(n):
    s = 0.0
    for i in range(n):
        s += np.sin(i * 1e-3) * np.sqrt(i + 1.0)
    return s

work(10)
t0 = time.perf_counter()
for _ in range(40):
    work(2_000_000)
print(time.perf_counter() - t0)
"""


def _run(k: int) -> list[float]:
    procs = [
        subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True)
        for _ in range(k)
    ]
    return [float(p.communicate()[0]) for p in procs]


def main() -> None:
    _run(1)  # compile / cache
    best_one = min(_run(1)[0] for _ in range(3))
    pairs = [_run(2) for _ in range(3)]
    best_two = min(max(p) for p in pairs)
    ratio = 2 * best_one / best_two
    print(f"one process alone: {best_one:.2f} s; two at once: {best_two:.2f} s each (slowest)")
    print(f"throughput of 2 cores = {ratio:.2f}x one core")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"({time.perf_counter() - t0:.0f} s)")
