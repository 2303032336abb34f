"""Physics speed: µs per physics step for one 3-drone team, drone-steps/s for 100 teams.

Run: .venv/bin/python bench/bench_physics.py
"""

from __future__ import annotations

import time

import numpy as np

from groundstation.core.estimation import NavEstimator
from groundstation.core.frames import GRAVITY
from groundstation.core.physics.wind import BlowerZone, WindConfig
from groundstation.core.physics.world import World
from groundstation.core.vehicle import paper_team

WIND = WindConfig(
    gust_intensity=0.5, blowers=(BlowerZone((-1.0, -3.0, 0.0), (1.0, 3.0, 3.0), (1.0, 0.0, 0.0)),)
)


REPEATS = 5
"""Best of REPEATS: the machine is shared."""


def hover_world(teams: int, parallel: bool | None = None) -> World:
    team = paper_team(3).tiled(teams)
    w = World(team, wind=WIND, seed=0, parallel=parallel)
    rng = np.random.default_rng(0)
    base = np.array([[0.0, 0.0, 1.8], [1.0, 0.6, 1.8], [1.0, -0.6, 1.8]])
    pos = np.concatenate([base + rng.normal(0, 0.01, (3, 3)) for _ in range(teams)])
    pay = np.tile([[0.67, 0.0, 0.85]], (teams, 1))
    w.reset(pos, payload_pos=pay)
    return w


def main() -> None:
    w = hover_world(1)
    f = np.full(3, (0.8 + 0.1) * GRAVITY)
    tau = np.zeros((3, 3))
    w.step(f, tau, 10)  # compile / load cache
    for steps in (1, 2, 5, 10, 1000):
        calls = max(1, 10000 // steps)
        best = np.inf
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            for _ in range(calls):
                w.step(f, tau, steps)
            best = min(best, time.perf_counter() - t0)
        dt = best
        print(
            f"n=3    steps/call={steps:5d}: {dt / (calls * steps) * 1e6:7.2f} µs per physics step"
        )
    for parallel in (False, True):
        w = hover_world(100, parallel)
        f = np.full(300, (0.8 + 0.1) * GRAVITY)
        tau = np.zeros((300, 3))
        w.step(f, tau, 10)
        steps = 2000
        dt = np.inf
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            for _ in range(steps // 2):
                w.step(f, tau, 2)
            dt = min(dt, time.perf_counter() - t0)
        print(f"n=300  {'parallel' if parallel else 'serial  '} (2 steps per call) "
              f"{300 * steps / dt:,.0f} drone-steps/s = {300 * steps * 1e-3 / dt:,.0f} "
              f"drone-seconds per wall second at 1 kHz")  # fmt: skip
    est = NavEstimator(3)
    a = np.tile([0.0, 0.0, GRAVITY], (3, 1))
    z = np.zeros((3, 3))
    for _ in range(200):
        est.predict(0.001, a, z, z)
    est.update_mocap(est.t - 0.01, z, np.zeros(3))
    t0 = time.perf_counter()
    for _ in range(5000):
        est.predict(0.001, a, z, z)
    t1 = time.perf_counter()
    for _ in range(1000):
        est.update_mocap(est.t - 0.01, z, np.zeros(3))
    t2 = time.perf_counter()
    print(f"NavEstimator n=3: predict {(t1 - t0) / 5000 * 1e6:.1f} µs, "
          f"mocap update {(t2 - t1) / 1000 * 1e6:.1f} µs")  # fmt: skip


if __name__ == "__main__":
    main()
