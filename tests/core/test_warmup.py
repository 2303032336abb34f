"""The warm-up touches every compiled path without error (it runs in real-time shells' start-up)."""

import time

from groundstation.core.warmup import warm_up


def test_warm_up_runs_and_is_cheap_once_cached() -> None:
    warm_up()
    t0 = time.perf_counter()
    warm_up()
    assert time.perf_counter() - t0 < 5.0
