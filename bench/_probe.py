"""The benchmarks' CPU speed probe: this shared VM's speed drifts by up to 2x within minutes, so
a figure is comparable only beside the probe taken with it."""

from __future__ import annotations

import math
import time


def speed_probe() -> float:
    """Best of 20 timings (ms) of a fixed compiled loop: this shared VM's speed drifts by up to
    2x within minutes, so figures are comparable only beside this number (2.1 ms when quiet)."""
    from numba import njit

    @njit(cache=False)
    def work(n: int) -> float:
        s = 0.0
        for i in range(n):
            s += math.sin(i * 1e-3)
        return s

    work(10)
    best = math.inf
    for _ in range(20):
        t0 = time.perf_counter()
        work(200_000)
        best = min(best, time.perf_counter() - t0)
    return best * 1e3
