"""Controller speed: µs per force_step and per attitude_step for n = 3 and n = 300 drones.

For each controller ("paper", "no-observer", "cascade") a team hovers with small random state
perturbations; force_step runs at 400 Hz (dt = 2.5 ms), attitude_step at 200 Hz (dt = 5 ms).
Also prints the per-tick budget figure force_step + attitude_step / 2 (the attitude loop runs
every other force tick), and a few frames helpers on (3, ...) inputs for reference.

Run: .venv/bin/python bench/bench_controllers.py [--reference]
(``--reference`` times the readable numpy reference implementations instead of the kernels.)
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import numpy as np

from groundstation.core import frames
from groundstation.core.control import make_controller
from groundstation.core.control.types import AttitudeCommand, NavState, Reference
from groundstation.core.vehicle import paper_team

REPEATS = 25
"""Best of REPEATS short batches: the machine is shared (a batch fits between preemptions)."""


def _best_us(fn: Callable[[], object], calls: int) -> float:
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6


def _states(n: int, rng: np.random.Generator, k: int) -> list[NavState]:
    out = []
    for _ in range(k):
        out.append(
            NavState(
                pos=np.array([0.0, 0.0, 1.5]) + rng.normal(0.0, 0.02, (n, 3)),
                vel=rng.normal(0.0, 0.05, (n, 3)),
                acc=rng.normal(0.0, 0.1, (n, 3)),
                euler=rng.normal(0.0, 0.03, (n, 3)),
                omega=rng.normal(0.0, 0.1, (n, 3)),
            )
        )
    return out


def bench_controller(name: str, n: int, reference: bool) -> tuple[float, float]:
    team = paper_team(n)
    ctrl = make_controller(name, team)
    if reference:
        ctrl._fast = False  # type: ignore[attr-defined]
        if hasattr(ctrl, "attitude"):
            ctrl.attitude.fast = False  # type: ignore[attr-defined]
    rng = np.random.default_rng(0)
    navs = _states(n, rng, 16)
    ref = Reference.hold(np.tile([0.0, 0.0, 1.5], (n, 1)), np.full(n, 0.1))
    ctrl.reset(navs[0])
    cmd = AttitudeCommand(thrust=team.mass * frames.GRAVITY, euler=np.zeros((n, 3)))
    calls = 200 if n <= 10 else 20
    if reference:
        calls //= 4
    it = [0]

    def force() -> None:
        it[0] = (it[0] + 1) & 15
        ctrl.force_step(2.5e-3, navs[it[0]], ref)

    def att() -> None:
        it[0] = (it[0] + 1) & 15
        ctrl.attitude_step(5e-3, navs[it[0]], cmd)

    force()
    att()  # compile / warm up
    return _best_us(force, calls), _best_us(att, calls)


def bench_frames() -> None:
    rng = np.random.default_rng(1)
    eta = rng.normal(0.0, 0.3, (3, 3))
    w = rng.normal(0.0, 0.3, (3, 3))
    q = frames.euler_to_quat(eta)
    R = frames.euler_to_rot(eta)
    cases: list[tuple[str, Callable[[], object]]] = [
        ("euler_to_rot", lambda: frames.euler_to_rot(eta)),
        ("rot_to_euler", lambda: frames.rot_to_euler(R)),
        ("quat_to_rot", lambda: frames.quat_to_rot(q)),
        ("quat_to_euler", lambda: frames.quat_to_euler(q)),
        ("body_rates_to_euler_rates", lambda: frames.body_rates_to_euler_rates(eta, w)),
        ("wrap_angle", lambda: frames.wrap_angle(eta)),
    ]
    if hasattr(frames, "quat_to_euler_fast"):
        cases.append(("quat_to_euler_fast", lambda: frames.quat_to_euler_fast(q)))
        frames.quat_to_euler_fast(q)
    print("\nframes helpers, n = 3 (µs per call)")
    for label, fn in cases:
        print(f"  {label:28s} {_best_us(fn, 200):8.2f}")


def main() -> None:
    reference = "--reference" in sys.argv
    kind = "numpy reference" if reference else "default (fast) path"
    print(f"controllers, {kind}: µs per call (best of {REPEATS})")
    print(f"  {'controller':12s} {'n':>4s} {'force_step':>11s} {'attitude':>9s} {'f+a/2':>8s}")
    for name in ("paper", "no-observer", "cascade"):
        for n in (3, 300):
            f, a = bench_controller(name, n, reference)
            print(f"  {name:12s} {n:4d} {f:11.2f} {a:9.2f} {f + a / 2:8.2f}")
    bench_frames()


if __name__ == "__main__":
    main()
