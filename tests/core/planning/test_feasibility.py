"""Feasibility checker on synthetic plans (plain arrays, no mission module)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from groundstation.core.geometry import Box, Environment
from groundstation.core.planning.feasibility import PlanSamples, SafetyLimits, check_samples
from groundstation.core.vehicle import paper_team

F1 = np.array([[0, 0, 0], [1, 0.6, 0], [1, -0.6, 0]], dtype=float)
F2 = np.array([[0, 0, 0], [1.65, 0.95, 0], [1.65, -0.95, 0]], dtype=float)
WALL = Box("wall", (1.0, -3.0, 0.0), (1.4, 3.0, 0.8))
EXP3B = Environment(0.0, 2.0, (WALL,))
LIM = SafetyLimits(drone_clearance=0.1)  # a 2 m ceiling over drones at 1.8 m leaves 0.14 m


def min_jerk(t: np.ndarray, T: float, a: np.ndarray, b: np.ndarray):
    s = np.clip(t / T, 0, 1)[:, None]
    p = a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = (b - a) * (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    acc = (b - a) * (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return p, v, acc


def cruise(gammas, a=(-2.0, 0.0, 1.8), b=(3.0, 0.0, 1.8), T=30.0, dt=0.05, label="goto"):
    """Leader moves a → b (minimum jerk) with fixed γ (n, 3)."""
    t = np.arange(0.0, T + 1e-9, dt)
    p, v, acc = min_jerk(t, T, np.array(a), np.array(b))
    G = np.asarray(gammas, dtype=float)
    n = len(G)
    return PlanSamples(
        t,
        p[:, None] + G,
        np.repeat(v[:, None], n, 1),
        np.repeat(acc[:, None], n, 1),
        phase=np.zeros(len(t), dtype=np.int64),
        phase_labels=(label,),
    )


def blend(g0, g1, x1=(0.0, 0.0, 1.8), T=4.0, dt=0.05, label="formation change"):
    """Hover at x1 while γ blends g0 → g1 (minimum jerk, straight line in γ space)."""
    t = np.arange(0.0, T + 1e-9, dt)
    g0, g1 = np.asarray(g0, dtype=float), np.asarray(g1, dtype=float)
    s = np.clip(t / T, 0, 1)[:, None, None]
    sm = 10 * s**3 - 15 * s**4 + 6 * s**5
    smd = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    smdd = (60 * s - 180 * s**2 + 120 * s**3) / T**2
    return PlanSamples(
        t,
        np.asarray(x1) + g0 + (g1 - g0) * sm,
        (g1 - g0) * smd,
        (g1 - g0) * smdd,
        phase=np.zeros(len(t), dtype=np.int64),
        phase_labels=(label,),
    )


def kinds(report):
    return sorted({f.kind for f in report.errors})


def test_exp3b_formation1_hits_wall_formation2_passes() -> None:
    team = paper_team()
    r1 = check_samples(cruise(F1), team, EXP3B, LIM)
    assert not r1.ok
    hit = [f for f in r1.errors if f.obstacle == "wall" and "payload" in f.message]
    assert len(hit) == 1
    assert "payload passes 0.04 m into obstacle 'wall'" in hit[0].message
    # the payload centre is about 1 cm above the wall top (radius 0.05 m)
    assert r1.min_clearance["payload / wall"][0] == pytest.approx(0.011 - 0.05, abs=0.005)
    r2 = check_samples(cruise(F2), team, EXP3B, LIM)
    assert r2.ok, [f.message for f in r2.errors]
    assert r2.min_clearance["payload / wall"][0] == pytest.approx(0.517 - 0.05, abs=0.005)


def test_blend_swapping_followers_rejected_though_ends_legal() -> None:
    team = paper_team()
    env = Environment(0.0, None, ())
    swapped = F1[[0, 2, 1]]
    assert check_samples(blend(F1, F1), team, env).ok
    assert check_samples(blend(swapped, swapped), team, env).ok
    r = check_samples(blend(F1, swapped), team, env)
    sep = [f for f in r.errors if f.kind == "separation"]
    assert len(sep) == 1 and sep[0].drones == (1, 2)
    assert sep[0].message.startswith(
        "formation change at t=2.0 s: drones 2 and 3 come 0.00 m apart"
    )
    assert "(limit 0.80 m)" in sep[0].message
    assert 0.0 < sep[0].t_start < 2.0 < sep[0].t_end < 4.0


def test_leader_separation_gamma_norm() -> None:
    g = F1.copy()
    g[1] = [0.5, 0.3, 0.0]  # ‖γ_2‖ = 0.58 < L
    r = check_samples(cruise(g), paper_team(), Environment(), SafetyLimits())
    sep = [f for f in r.errors if f.kind == "separation"]
    assert [f.drones for f in sep] == [(0, 1)]
    assert "drones 1 and 2 come 0.58 m apart (limit 0.80 m)" in sep[0].message


def test_reach_failure() -> None:
    g = np.array([[0, 0, 0], [2.6, 0.6, 0], [2.6, -0.6, 0]])  # 2.67 m > 2 × 1.2 m
    r = check_samples(cruise(g), paper_team(), Environment(), SafetyLimits())
    reach = [f for f in r.errors if f.kind == "reach"]
    assert len(reach) == 1
    assert "cables of drones 1 and 2 cannot reach a common point" in reach[0].message
    assert "2.67 m apart, cables 2.40 m together" in reach[0].message


def test_thrust_margin() -> None:
    team = paper_team()
    weak = replace(team, f_max=np.array([20.0, 11.0, 20.0]))  # drone 2: 0.8 g + share of 0.3 kg
    r = check_samples(cruise(F1), weak, Environment(), SafetyLimits())
    thr = [f for f in r.errors if f.kind == "thrust"]
    assert [f.drones for f in thr] == [(1,)]
    assert "drone 2 needs" in thr[0].message and "of its f_max 11.0 N (limit 80%)" in thr[0].message
    # analytic at hover: ‖m g e3 − T q‖ with the equilibrium tensions
    assert r.thrust_fraction[0, 1] * 11.0 == pytest.approx(
        np.linalg.norm([0, 0, 0.8 * 9.80665] - r.tensions[0, 1] * _q(r, 0, 1, F1)), rel=1e-9
    )
    assert check_samples(cruise(F1), team, Environment(), SafetyLimits()).ok


def _q(r, k, i, G):
    x = np.array([-2.0, 0.0, 1.8]) + G[i]
    d = r.payload_pos[k] - x
    return d / np.linalg.norm(d)


def test_geofence_ceiling_floor() -> None:
    team = paper_team()
    fence = Box("geofence", (-3, -3, -0.1), (3.5, 3, 4))
    r = check_samples(cruise(F1), team, Environment(), SafetyLimits(geofence=fence))
    geo = [f for f in r.errors if f.kind == "geofence"]
    # followers reach x = 4.0 (+ radius 0.2), the payload 3.68 (+ 0.05); the leader stays inside
    assert {f.drones for f in geo} == {(1,), (2,), ()}
    assert "drone 2 leaves the geofence by 0.70 m" in geo[0].message
    assert any("payload leaves the geofence by 0.23 m" in f.message for f in geo)
    # ceiling too low for the drones
    r = check_samples(cruise(F1), team, Environment(0.0, 1.82, ()), SafetyLimits())
    ceil = [f for f in r.errors if f.kind == "ceiling"]
    assert len(ceil) == 3 and "drone 1 passes 0.04 m into the ceiling" in ceil[0].message
    # flying too low puts the payload on the floor
    r = check_samples(
        cruise(F1, a=(-2, 0, 1.1), b=(3, 0, 1.1)), team, Environment(), SafetyLimits()
    )
    fl = [f for f in r.errors if f.kind == "floor"]
    assert len(fl) == 1 and "payload" in fl[0].message
    # ... unless the samples are flagged as on the ground (take-off / landing)
    s = cruise(F1, a=(-2, 0, 1.1), b=(3, 0, 1.1))
    s = replace(s, on_ground=np.ones(len(s.t), dtype=bool))
    assert not [f for f in check_samples(s, team, Environment(), SafetyLimits()).errors]


def test_speed_and_acceleration_limits() -> None:
    team = paper_team()
    s = cruise(F1, T=2.5)  # 5 m in 2.5 s: peak 3.75 m/s, peak acc 5.77·5/2.5² = 4.62 m/s²
    r = check_samples(s, team, Environment(), SafetyLimits())
    assert kinds(r) == ["acceleration", "speed"]
    spd = [f for f in r.errors if f.kind == "speed"]
    assert len(spd) == 3 and "reference speed 3.75 m/s exceeds the limit 2.00 m/s" in spd[0].message
    assert spd[0].t == pytest.approx(1.25)
    acc = [f for f in r.errors if f.kind == "acceleration"]
    assert len(acc) == 6  # two bursts (speeding up, slowing down) per drone
    assert "reference acceleration 4.61 m/s² exceeds the limit 3.00 m/s²" in acc[0].message
    # the thrust vector of a 4.6 m/s² manoeuvre leans about atan(4.6 / 9.8) ≈ 25°
    tilt = [
        f
        for f in check_samples(s, team, Environment(), SafetyLimits(max_tilt_deg=20)).errors
        if f.kind == "tilt"
    ]
    assert tilt and all(23.0 < f.value < 28.0 for f in tilt)


def test_slack_cable_warning() -> None:
    g = np.array([[0, 0, 0], [0.9, 0.0, 0], [0.45, 0.9, 0.0]])
    team = replace(paper_team(), cable_length=np.array([1.2, 1.2, 3.0]))
    r = check_samples(cruise(g), team, Environment(), SafetyLimits(geofence=None))
    assert r.ok
    assert [f.drones for f in r.warnings if f.kind == "slack"] == [(2,)]


def test_obstacle_hit_by_drone_and_cable() -> None:
    post = Box("tripod", (0.3, -0.2, 0.0), (0.5, 0.2, 1.85))
    r = check_samples(cruise(F1), paper_team(), Environment(0.0, None, (post,)), SafetyLimits())
    obs = {(f.obstacle, f.drones) for f in r.errors if f.kind == "clearance"}
    assert ("tripod", (0,)) in obs  # the leader flies through the post
    msgs = [f.message for f in r.errors if f.drones == (0,) and f.obstacle == "tripod"]
    assert any("drone 1 passes" in m and "into obstacle 'tripod'" in m for m in msgs)
    assert any(m.startswith("goto at t=") and "cable of drone 1" in m for m in msgs)


def test_drone_inside_another_cable() -> None:
    # drone 3 sits 0.6 m below the leader, beside the leader's cable to the payload
    g = np.array([[0, 0, 0], [1.0, 0.6, 0.0], [0.5, 0.3, -0.6]])
    r = check_samples(cruise(g), paper_team(), Environment(), SafetyLimits(separation=0.6))
    cab = [f for f in r.errors if f.kind == "cable"]
    assert cab and (2, 0) in {f.drones for f in cab}
    msg = next(f.message for f in cab if f.drones == (2, 0))
    assert "the cable of drone 1 passes only 0.02 m from drone 3 (needs 0.05 m)" in msg
    assert check_samples(cruise(F1), paper_team(), Environment(), SafetyLimits()).ok
