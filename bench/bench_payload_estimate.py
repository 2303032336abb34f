"""Benchmark: the payload's position and cable tensions from the force observers alone.

Flies the paper's experiments 1 and 2 (``mission_files/paper_exp1_dynamic_formation.yaml``,
``paper_exp2_wind.yaml``) in fast time with the paper controller, then applies
:func:`groundstation.core.payload_estimate.estimate_payload_many` to every logged sample (200 Hz)
in the flight window: drone positions = the controller's navigation estimate (mocap-fused, what
the telemetry carries), pulls = the observers' D̂ (eq. 25) minus the drones' weights. Truth: the
world's payload position and cable tensions (the log's ``tension``, the spring–damper cable's
T = k (d − l) + c ḋ). Reports position error RMS / max and the relative tension error while taut
(true T > 0.05 N) as RMS, 95th percentile and max, then the diagnosis rows: the naive
pull-weighted mean of the candidates x_i + L_i f̂_i, the plain projection (wind_sigma = 0), true
drone positions, the world's true disturbance (eq. 11) in place of D̂ (the estimator's own floor),
D̂ minus m a (an inertial term removed twice), and D̂ 50 ms older than the positions (the
companion publishes it at 20 Hz). Last, timeit of one call for 3 and 30 drones.

Targets (the issue): position error < 5 cm RMS in experiment 1, < 10 cm in experiment 2 (wind),
tension error < 15 % while taut.

Usage: python bench/bench_payload_estimate.py [--seed 0] [--controller paper]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.core.frames import GRAVITY  # noqa: E402
from groundstation.core.payload_estimate import (  # noqa: E402
    cable_pulls,
    estimate_payload,
    estimate_payload_many,
)
from groundstation.core.planning.equilibrium import cable_directions  # noqa: E402
from groundstation.evaluate.runner import RunConfig, run_mission  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402

MISSIONS = {
    "exp1": ROOT / "mission_files" / "paper_exp1_dynamic_formation.yaml",
    "exp2": ROOT / "mission_files" / "paper_exp2_wind.yaml",
}
TAUT_TRUE = 0.05
"""N: a true tension above this counts as taut for the tension error."""


def fly(path: Path, controller: str, seed: int) -> dict[str, np.ndarray]:
    """The flight window's samples of one fast-time run, and the team's parameters."""
    mission = load_mission(path)
    res = run_mission(mission, RunConfig(controller=controller, seed=seed))
    log, (t0, t1) = res.log, res.window
    k = (log.t >= t0) & (log.t <= t1)
    team = mission.team_params()
    dt = float(log.t[1] - log.t[0])
    acc = np.gradient(np.gradient(log.pos, dt, axis=0), dt, axis=0)  # true drone accelerations
    return {
        "t": log.t[k],
        "x": log.est_pos[k],
        "x_true": log.pos[k],
        "d_hat": log.force_dist_est[k],
        "d_true": log.force_dist_true[k],
        "acc": acc[k],
        "payload": log.payload_pos[k][:, 0],
        "tension": log.tension[k],
        "wind": log.wind_speed[k],
        "mass": team.mass,
        "L": team.cable_length,
        "m0": team.payload_mass[:1],
        "W3": np.array([mission.paper_gains().W3]),
        "dt": np.array([dt]),
    }


def score(run: dict[str, np.ndarray], pos: np.ndarray, tensions: np.ndarray | None) -> dict:
    """Position error (m) and relative tension error while taut against the truth."""
    e = np.linalg.norm(pos - run["payload"], axis=-1)
    out = {"pos_rms": float(np.sqrt(np.mean(e**2))), "pos_max": float(e.max())}
    if tensions is not None:
        T = run["tension"]
        taut = T > TAUT_TRUE
        rel = np.abs(tensions[taut] - T[taut]) / T[taut]
        out |= {
            "t_rms": float(np.sqrt(np.mean(rel**2))),
            "t_p95": float(np.percentile(rel, 95)),
            "t_max": float(rel.max()),
        }
    return out


def row(label: str, s: dict, extra: str = "") -> str:
    cells = [label, f"{100 * s['pos_rms']:.2f}", f"{100 * s['pos_max']:.2f}"]
    if "t_rms" in s:
        cells += [f"{100 * s['t_rms']:.1f}", f"{100 * s['t_p95']:.1f}", f"{100 * s['t_max']:.0f}"]
    else:
        cells += ["–", "–", "–"]
    return "| " + " | ".join([*cells, extra]) + " |"


def evaluate(name: str, run: dict[str, np.ndarray]) -> None:
    mass, L = run["mass"], run["L"]
    N = len(run["t"])
    t0 = time.perf_counter()
    est = estimate_payload_many(run["x"], run["d_hat"], mass, L)
    wall = time.perf_counter() - t0
    m0 = est.payload_mass
    print(
        f"\n### {name}: {N} samples at 200 Hz over the flight window "
        f"{run['t'][0]:.1f}–{run['t'][-1]:.1f} s (W3 = {run['W3'][0]:g} rad/s); "
        f"true tension {run['tension'].min():.2f}–{run['tension'].max():.2f} N, "
        f"wind at the drones up to {run['wind'].max():.1f} m/s\n"
    )
    print("| estimator / input | pos RMS cm | pos max cm | T RMS % | T p95 % | T max % | note |")
    print("|---|---|---|---|---|---|---|")
    print(
        row(
            "**default** (est. positions, D̂)",
            score(run, est.pos, est.tensions),
            f"m̂0 {np.mean(m0):.3f} ± {np.std(m0):.3f} kg (true {run['m0'][0]:g}); balance "
            f"residual median {np.median(est.balance_residual):.2f} N; all ok: {est.ok.all()}; "
            f"{1e6 * wall / N:.0f} µs/sample batched",
        )
    )
    f = cable_pulls(run["d_hat"], mass)
    fn = np.linalg.norm(f, axis=-1)
    cand = run["x"] + L[:, None] * f / fn[..., None]
    naive = np.sum(fn[..., None] * cand, axis=1) / fn.sum(axis=1)[:, None]
    print(row("naive: pull-weighted mean of x_i + L_i f̂_i", score(run, naive, None)))
    proj = estimate_payload_many(run["x"], run["d_hat"], mass, L, wind_sigma=0.0)
    print(row("wind_sigma = 0 (T = f · û)", score(run, proj.pos, proj.tensions)))
    tru = estimate_payload_many(run["x_true"], run["d_hat"], mass, L)
    print(row("true drone positions", score(run, tru.pos, tru.tensions)))
    dtr = estimate_payload_many(run["x"], run["d_true"], mass, L)
    print(
        row(
            "world's true disturbance for D̂",
            score(run, dtr.pos, dtr.tensions),
            "the estimator's floor",
        )
    )
    ma = estimate_payload_many(run["x"], run["d_hat"] - mass[:, None] * run["acc"], mass, L)
    print(row("D̂ − m a (inertia removed twice)", score(run, ma.pos, ma.tensions), "do not do this"))
    lag = round(float(0.05 / run["dt"][0]))
    old = estimate_payload_many(run["x"][lag:], run["d_hat"][:-lag], mass, L)
    cut = {k: v[lag:] for k, v in run.items() if v.shape[:1] == (N,)}
    print(
        row(
            "D̂ 50 ms older than the positions",
            score(cut, old.pos, old.tensions),
            "20 Hz observer messages, unmatched",
        )
    )
    err_f = f - run["tension"][..., None] * cable_directions(run["x_true"], run["payload"])
    print(
        f"\nObserver pull error |f̂ − T q|: RMS {np.sqrt(np.mean(np.sum(err_f**2, -1))):.3f} N, "
        f"per axis {np.round(np.sqrt(np.mean(err_f**2, axis=(0, 1))), 3)} N; "
        f"Gauss–Newton iterations (max over the batch) {est.iterations}"
    )


def timing() -> None:
    """One call for n drones on a cone of taut cables around the payload (1 N a cable), exact
    and with σ = 0.1 N of pull noise."""
    rng = np.random.default_rng(0)
    print("\n### cost of one call (timeit, best of 5 × 200; every cable taut)\n")
    print("| drones | exact pulls | noisy pulls (σ 0.1 N) | iterations (noisy) |")
    print("|---|---|---|---|")
    for n in (3, 30):
        ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + rng.uniform(0.0, 0.1, n)
        tilt = np.deg2rad(rng.uniform(30.0, 40.0, n))
        q = np.stack([np.sin(tilt) * np.cos(ang), np.sin(tilt) * np.sin(ang), -np.cos(tilt)], 1)
        L = np.full(n, 1.2)
        p = np.array([0.0, 0.0, 0.8])
        X = p - L[:, None] * q
        m = np.full(n, 0.8)
        d = 1.0 * q  # 1 N a cable
        d[:, 2] -= m * GRAVITY
        dn = d + rng.normal(0.0, 0.1, d.shape)
        cells = []
        for dd in (d, dn):
            call = lambda dd=dd, X=X, m=m, L=L: estimate_payload(X, dd, m, L)  # noqa: E731
            best = min(timeit.repeat(call, number=200, repeat=5))
            cells.append(f"{best / 200 * 1e6:.0f} µs")
        est = estimate_payload(X, dn, m, L)
        print(f"| {n} ({int(est.taut.sum())} taut) | {cells[0]} | {cells[1]} | {est.iterations} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--controller", default="paper")
    args = ap.parse_args()
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        commit = "?"
    print(
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, commit {commit}, "
        f"load {os.getloadavg()[0]:.2f}, controller {args.controller}, seed {args.seed}"
    )
    for name, path in MISSIONS.items():
        evaluate(f"{name} ({path.name})", fly(path, args.controller, args.seed))
    timing()


if __name__ == "__main__":
    main()
