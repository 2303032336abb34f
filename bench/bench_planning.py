"""Planning benchmarks: payload equilibrium, mission validation, live formation requests.

Run: ``.venv/bin/python bench/bench_planning.py``. Prints median and p99 of each; targets are
< 0.5 ms per equilibrium (n = 3), < 1 s to validate a 10-minute mission, < 5 ms per live request.
"""

from __future__ import annotations

import copy
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.core.geometry import Box, Environment  # noqa: E402
from groundstation.core.planning.equilibrium import hanging_equilibrium  # noqa: E402
from groundstation.core.planning.feasibility import SafetyLimits  # noqa: E402
from groundstation.core.planning.live import FormationPlanner  # noqa: E402
from groundstation.core.vehicle import paper_team  # noqa: E402
from groundstation.mission.validate import validate_file  # noqa: E402


def stats(fn, reps: int, warm: int = 3, clock=time.perf_counter) -> tuple[float, float]:
    """(median, p99) seconds of fn() by ``clock`` (wall by default; thread_time = CPU only)."""
    for _ in range(warm):
        fn()
    ts = np.empty(reps)
    for k in range(reps):
        t0 = clock()
        fn()
        ts[k] = clock() - t0
    return float(np.median(ts)), float(np.percentile(ts, 99))


def long_mission(minutes: float) -> dict:
    doc = yaml.safe_load((ROOT / "mission_files" / "paper_exp3a_vertical_slit.yaml").read_text())
    doc = copy.deepcopy(doc)
    doc["environment"]["boxes"] = [
        {"name": "pillar", "lo": [-2.0, 2.0, 0.0], "hi": [-1.6, 2.4, 0.5]},  # off the path
    ]
    f1 = [[1.0, 0.6, 0.0], [1.0, -0.6, 0.0]]
    f2 = [[1.65, 0.95, 0.0], [1.65, -0.95, 0.0]]
    plan = doc["plan"][:2]
    t, k = 0.0, 0
    while t < minutes * 60:
        y = 1.5 if k % 2 == 0 else -1.5
        plan.append({"type": "goto", "target": [0.0, y, 1.8], "max_speed": 0.5})
        g = f2 if k % 2 == 0 else f1
        plan.append({"type": "formation", "gammas": {2: g[0], 3: g[1]}, "blend": 5})
        plan.append({"type": "hold", "duration": 3})
        t += 20.0
        k += 1
    plan.append(doc["plan"][-1])
    doc["plan"] = plan
    return doc


def validate_timing(doc: dict) -> None:
    """Validation split into parsing (YAML) and checking (compile + feasibility)."""
    from groundstation.mission.loader import parse_mission
    from groundstation.mission.validate import validate_mission

    text = yaml.safe_dump(doc, sort_keys=False)
    mission = parse_mission(text, "long.yaml")
    med_p, _ = stats(lambda: parse_mission(text, "long.yaml"), 5, warm=1)
    med_c, p99_c = stats(lambda: validate_mission(mission, "long.yaml", text), 7, warm=1)
    print(
        f"  of which: loader parse_mission median {med_p * 1e3:.0f} ms; compile + checks + "
        f"line lookup median {med_c * 1e3:.0f} ms   p99 {p99_c * 1e3:.0f} ms"
    )


def main() -> None:
    x1 = np.array([0.0, 0.0, 1.8])
    f1 = x1 + np.array([[0, 0, 0], [1, 0.6, 0], [1, -0.6, 0]])
    f2 = x1 + np.array([[0, 0, 0], [1.65, 0.95, 0], [1.65, -0.95, 0]])
    e1 = hanging_equilibrium(f1, [1.2] * 3, 0.3)
    e2 = hanging_equilibrium(f2, [1.2] * 3, 0.3)
    print(
        f"worked example: formation 1 payload {1.8 - e1.pos[2]:.3f} m below the drones, "
        f"tensions {np.round(e1.tensions, 3)} N"
    )
    print(
        f"                formation 2 payload {1.8 - e2.pos[2]:.3f} m below the drones, "
        f"tensions {np.round(e2.tensions, 3)} N (lift {e2.pos[2] - e1.pos[2]:+.3f} m)"
    )
    med, p99 = stats(lambda: hanging_equilibrium(f1, [1.2] * 3, 0.3), 2000)
    print(f"hanging_equilibrium (n=3):        median {med * 1e3:.3f} ms   p99 {p99 * 1e3:.3f} ms")

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "long.yaml"
        p.write_text(yaml.safe_dump(long_mission(10.0), sort_keys=False))
        rep = validate_file(p)
        med, p99 = stats(lambda: validate_file(p), 7, warm=1)
        print(
            f"validate 10-min mission ({rep.summary['duration_s']:.0f} s, "
            f"{rep.summary['samples']} samples, {len(rep.errors)} errors): "
            f"median {med * 1e3:.0f} ms   p99 {p99 * 1e3:.0f} ms"
        )
        validate_timing(long_mission(10.0))

    env = Environment(0.0, 2.0, (Box("wall", (2.0, -3.0, 0.0), (2.4, 3.0, 0.8)),))
    fp = FormationPlanner(
        paper_team(), env, f1 - x1, SafetyLimits(drone_clearance=0.1), leader_pos=[-1.0, 0.0, 1.8]
    )
    req = {2: [1.65, 0.95, 0.0], 3: [1.65, -0.95, 0.0]}
    dec = fp.request(10.0, req, 4.0)
    print(
        f"live request (formation 1 -> 2): accepted={dec.accepted}, payload lift "
        f"{dec.payload_lift:+.3f} m"
    )
    med, p99 = stats(lambda: fp.request(10.0, req, 4.0), 500)
    print(f"FormationPlanner.request:         median {med * 1e3:.2f} ms   p99 {p99 * 1e3:.2f} ms")
    med, p99 = stats(lambda: fp.request(10.0, req, 4.0), 500, clock=time.thread_time)
    print(f"  (CPU time of this thread:       median {med * 1e3:.2f} ms   p99 {p99 * 1e3:.2f} ms)")
    swap = {2: [1.0, -0.6, 0.0], 3: [1.0, 0.6, 0.0]}
    med, p99 = stats(lambda: fp.request(10.0, swap, 4.0), 500)
    print(f"FormationPlanner.request (reject): median {med * 1e3:.2f} ms   p99 {p99 * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
