"""Benchmark: real-time factor of fast-time evaluation (issue 2), not part of pass/fail.

- one team: the paper's experiment 1 (3 drones, 1 kHz physics, 400/200 Hz loops, sensors and
  estimator), whole mission, wall time of the simulation loop alone;
- batched: B copies of the team in one vectorised world, drone-seconds simulated per wall second.

On a shared machine the wall time depends on the other processes' load; the process CPU time
(of the whole run_mission call, set-up included) is printed next to it as the load-independent
figure.

``--reference`` times the modular reference loop (``RunConfig(fast=False)``) instead of the
fast loop (one compiled flight-computer call per tick), for before/after comparisons at the same
load. The batched run steps its teams on numba's threads (``RunConfig.parallel``, automatic for
>= 128 drones); ``--serial`` also times it on one thread, right after, for comparison.

Usage: python bench/bench_evaluate.py [--teams 100] [--batched-seconds 20] [--controller paper]
       [--reference] [--serial] [--skip-single]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numba
from _probe import speed_probe

from groundstation.evaluate.runner import RunConfig, run_mission
from groundstation.mission import load_mission

EXP1 = Path(__file__).resolve().parents[1] / "mission_files" / "paper_exp1_dynamic_formation.yaml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--teams", type=int, default=100)
    ap.add_argument("--batched-seconds", type=float, default=20.0)
    ap.add_argument("--controller", default="paper")
    ap.add_argument("--skip-single", action="store_true")
    ap.add_argument("--reference", action="store_true", help="time the modular reference loop")
    ap.add_argument("--serial", action="store_true", help="also time the batched run on 1 thread")
    args = ap.parse_args()
    fast = not args.reference
    mission = load_mission(EXP1)
    probe = speed_probe()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, load {os.getloadavg()[0]:.2f}, "
        f"{'reference' if args.reference else 'fast'} loop, speed probe {probe:.2f} ms"
    )
    # warm-up: numba kernels compile (or load from cache) outside the timed loop, for one team
    # and for a batched world (whose parallel kernels are others)
    run_mission(mission, RunConfig(controller=args.controller, stop_after_s=12.0, fast=fast))
    run_mission(
        mission,
        RunConfig(controller=args.controller, teams=args.teams, stop_after_s=10.0, fast=fast),
    )
    if not args.skip_single:
        c0 = time.process_time()
        r = run_mission(mission, RunConfig(controller=args.controller, fast=fast))
        cpu = time.process_time() - c0
        m = r.metrics
        print(
            f"one team ({args.controller}, 3 drones): {m.sim_seconds:.1f} s simulated in "
            f"{m.wall_seconds:.2f} s -> {m.sim_seconds / m.wall_seconds:.1f}x real time, "
            f"{3 * m.sim_seconds / m.wall_seconds:.0f} drone-s/s; "
            f"CPU {cpu:.2f} s -> {m.sim_seconds / cpu:.1f}x"
        )
    for parallel in (None, False) if args.serial else (None,):
        c0 = time.process_time()
        r = run_mission(
            mission,
            RunConfig(
                controller=args.controller,
                teams=args.teams,
                stop_after_s=args.batched_seconds,
                fast=fast,
                parallel=parallel,
            ),
        )
        cpu = time.process_time() - c0
        m = r.metrics
        drones = r.extra["drones"]
        how = f"{numba.get_num_threads()} threads" if r.extra["parallel"] else "1 thread"
        print(
            f"batched ({args.teams} teams, {drones} drones, {how}): {m.sim_seconds:.1f} s "
            f"simulated in {m.wall_seconds:.2f} s -> "
            f"{drones * m.sim_seconds / m.wall_seconds:.0f} drone-s/s "
            f"({m.sim_seconds / m.wall_seconds:.2f}x real time); "
            f"CPU {cpu:.2f} s -> {drones * m.sim_seconds / cpu:.0f} drone-s/s"
        )
    print(f"load after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
