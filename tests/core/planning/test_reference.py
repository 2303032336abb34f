"""Compiled plans: x_id = x_1d + γ_i, C2 everywhere, limits, take-off/landing, phases, speed."""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.core.planning.reference import compile_plan
from groundstation.core.planning.trajectory import PlanError
from groundstation.mission.loader import load_mission
from groundstation.mission.schema import Mission

FILES = Path(__file__).resolve().parents[3] / "mission_files"
EXP1 = FILES / "paper_exp1_dynamic_formation.yaml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(EXP1)


@pytest.fixture(scope="module")
def plan(mission):
    return compile_plan(mission)


def _joints(plan) -> np.ndarray:
    return plan.breaks[1:-1]


def test_sample_is_leader_plus_gamma(plan):
    ts = np.linspace(0, plan.duration, 997)
    P, V, A = plan.sample_many(ts)
    L, LV, LA = plan.leader_many(ts)
    G, GV, GA = plan.formation.gamma(ts)
    np.testing.assert_allclose(P, L[:, None] + G, atol=1e-9)
    np.testing.assert_allclose(V, LV[:, None] + GV, atol=1e-9)
    np.testing.assert_allclose(A, LA[:, None] + GA, atol=1e-8)
    for t in ts[::50]:
        r = plan.sample(t)
        k = np.searchsorted(ts, t)
        np.testing.assert_allclose(r.pos, P[k], atol=1e-10)
        np.testing.assert_allclose(r.vel, V[k], atol=1e-10)
        np.testing.assert_allclose(r.acc, A[k], atol=1e-9)
        assert r.yaw.shape == (3,)


def test_continuity_at_every_joint(plan):
    """Position, velocity and acceleration of every drone agree on both sides of each joint."""
    eps = 1e-7
    for t in _joints(plan):
        P, V, A = plan.sample_many([t - eps, t + eps])
        assert np.abs(P[1] - P[0]).max() < 1e-6, t
        assert np.abs(V[1] - V[0]).max() < 1e-5, t
        assert np.abs(A[1] - A[0]).max() < 1e-4, t


def test_derivatives_match_finite_differences_around_joints(plan):
    h = 1e-4
    for t in _joints(plan):
        ts = t + np.arange(-20, 21) * h
        P, V, A = plan.sample_many(ts)
        fv = (P[2:] - P[:-2]) / (2 * h)
        fa = (V[2:] - V[:-2]) / (2 * h)
        np.testing.assert_allclose(fv, V[1:-1], atol=1e-5)
        np.testing.assert_allclose(fa, A[1:-1], atol=1e-3)


def test_limits_and_end_states(plan, mission):
    ts = np.linspace(0, plan.duration, 40001)
    P, V, A = plan.sample_many(ts)
    _, LV, LA = plan.leader_many(ts)
    assert np.linalg.norm(LV, axis=1).max() <= 0.5 + 1e-6  # the steps' max_speed
    assert np.linalg.norm(LA, axis=1).max() <= 0.5 + 1e-6
    assert np.linalg.norm(V, axis=2).max() <= mission.safety.max_speed
    assert np.linalg.norm(A, axis=2).max() <= mission.safety.max_acceleration
    for k in (0, -1):
        assert np.allclose(V[k], 0) and np.allclose(A[k], 0)
        np.testing.assert_allclose(P[k, :, 2], 0.0, atol=1e-12)  # on the floor
    np.testing.assert_allclose(P[0], [[-0.75, -2, 0], [0.25, -1.4, 0], [0.25, -2.6, 0]])
    assert P[:, :, 2].min() >= -1e-9  # never below the floor
    # drones start and land >= 0.8 m apart, clear of the payload's resting spot
    for k in (0, -1):
        d = np.linalg.norm(P[k][:, None] - P[k][None], axis=-1) + np.eye(3) * 9
        assert d.min() >= 0.8
    for pl, k in ((plan.payload_start, 0), (plan.payload_landing, -1)):
        gap = np.linalg.norm(P[k, :, :2] - pl[:2], axis=1)
        assert gap.min() > 0.2 + 0.05 + 0.2


def test_phases_and_stationary_intervals(plan, mission):
    names = [p.name for p in plan.phases]
    assert names[0] == "takeoff" and names[-1] == "land"
    assert len(plan.phases) == len(mission.plan)
    for a, b in zip(plan.phases, plan.phases[1:], strict=False):
        assert b.start == pytest.approx(a.end)
    assert plan.takeoff_end == plan.phases[0].end
    assert plan.landing_start == plan.phases[-1].start
    assert 100 <= plan.duration <= 140
    still = plan.stationary_intervals()
    assert len(still) == 7 and all(e - s >= 4 for s, e in still)
    for s, e in still:
        P, V, A = plan.sample_many(np.linspace(s, e, 50))
        assert np.abs(V).max() < 1e-12 and np.abs(A).max() < 1e-12
        assert np.ptp(P, axis=0).max() < 1e-12
    # formation indices: 0 until the first change, 1 after it, 2 after the return blend
    assert plan.formation_at(10.0) == 0
    assert plan.formation_at(plan.phases[7].start + 1) == 1
    assert plan.formation_at(plan.duration) == 2
    np.testing.assert_allclose(plan.gammas_at(plan.phases[7].start + 1)[1], [1.65, 0.95, 0])


def test_takeoff_is_slow_through_the_taut_band(plan):
    t0, t1 = plan.lift
    assert 0 < t0 < t1 < plan.takeoff_end
    _, V, _ = plan.sample_many(np.linspace(t0, t1, 20))
    np.testing.assert_allclose(V[:, :, 2], 0.1, atol=1e-9)
    P, _, _ = plan.sample_many([t0, t1])
    # the band brackets the height at which the cables go taut (payload resting on the floor)
    z_taut = 0.05 + 0.99  # payload radius + static hang depth of formation 1 (EQUATIONS.md)
    assert P[0, 0, 2] < z_taut < P[1, 0, 2]
    s0, s1 = plan.setdown
    assert plan.landing_start < s0 < s1 < plan.duration
    _, V, _ = plan.sample_many(np.linspace(s0, s1, 20))
    np.testing.assert_allclose(V[:, :, 2], -0.1, atol=1e-9)


def test_given_duration_checked_against_limits(mission):
    doc = mission.to_document()
    bad = copy.deepcopy(doc)
    bad["plan"][2]["duration"] = 5.0  # 4 m in 5 s peaks at 1.5 m/s > 0.5
    with pytest.raises(PlanError, match="needs at") as e:
        compile_plan(Mission.model_validate(bad))
    assert e.value.step == 2 and e.value.field == "duration"
    bad = copy.deepcopy(doc)
    bad["plan"][12]["blend"] = 20.0  # longer than the concurrent 10 s goto
    with pytest.raises(PlanError, match="blend") as e:
        compile_plan(Mission.model_validate(bad))
    assert e.value.step == 12
    bad = copy.deepcopy(doc)
    bad["plan"][0]["duration"] = 3.0
    with pytest.raises(PlanError, match="take-off needs"):
        compile_plan(Mission.model_validate(bad))
    ok = copy.deepcopy(doc)
    ok["plan"][0]["duration"] = 20.0
    assert compile_plan(Mission.model_validate(ok)).takeoff_end == pytest.approx(20.0)


@pytest.mark.bench  # a speed check: out of the pass/fail path (fails on a starved host)
def test_sample_is_fast(plan):
    ts = np.linspace(0, plan.duration, 4000)
    plan.sample(1.0)
    t0 = time.perf_counter()
    for t in ts:
        plan.sample(t)
    per_call = (time.perf_counter() - t0) / ts.size
    assert per_call < 100e-6  # ~6 µs on a quiet core; generous for a shared CI machine


def test_unreachable_formation_error_names_its_step(mission):
    doc = mission.to_document()
    bad = copy.deepcopy(doc)
    bad["plan"][6]["gammas"] = {"2": [2.6, 0.95, 0.0]}  # 2.6 m from the leader: 2 x 1.2 m cables
    with pytest.raises(PlanError, match="cannot hang from this formation") as e:
        compile_plan(Mission.model_validate(bad))
    assert (e.value.step, e.value.field) == (6, "gammas")
    bad = copy.deepcopy(doc)
    bad["team"]["formation"]["2"] = [2.6, 0.6, 0.0]
    with pytest.raises(PlanError, match=r"initial formation \(team.formation\)") as e:
        compile_plan(Mission.model_validate(bad))
    assert (e.value.step, e.value.field) == (0, None)


def test_blends_know_their_plan_step(plan, mission):
    steps = [k for k, s in enumerate(mission.plan) if s.type == "formation"]
    assert [b.step for b in plan.formation.blends] == steps


def test_too_short_blend_is_a_plan_error_not_a_step(mission):
    bad = mission.to_document()
    bad["plan"][6]["blend"] = 1e-200  # the builder would drop such a segment: a step in γ
    with pytest.raises(PlanError, match="shorter than") as e:
        compile_plan(Mission.model_validate(bad))
    assert (e.value.step, e.value.field) == (6, "blend")
    ok = mission.to_document()
    ok["plan"][6]["blend"] = 0.1  # short but real: the builder's end state stays exactly at rest
    p = compile_plan(Mission.model_validate(ok))
    np.testing.assert_allclose(p.gammas_at(p.formation.blends[0].end + 1.0)[1], [1.65, 0.95, 0.0])
