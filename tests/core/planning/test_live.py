"""Live formation requests."""

from __future__ import annotations

import time

import numpy as np
import pytest

from groundstation.core.geometry import Box, Environment
from groundstation.core.planning.feasibility import SafetyLimits
from groundstation.core.planning.live import FormationPlanner
from groundstation.core.vehicle import paper_team

F1 = np.array([[0, 0, 0], [1, 0.6, 0], [1, -0.6, 0]], dtype=float)
F2 = {2: [1.65, 0.95, 0.0], 3: [1.65, -0.95, 0.0]}
ENV = Environment(0.0, 2.0, (Box("wall", (2.0, -3.0, 0.0), (2.4, 3.0, 0.8)),))
LIM = SafetyLimits(drone_clearance=0.1)


def planner(**kw) -> FormationPlanner:
    return FormationPlanner(paper_team(), ENV, F1, LIM, leader_pos=[-1.0, 0.0, 1.8], **kw)


def test_formation2_accepted_and_lifts_payload() -> None:
    d = planner().request(10.0, F2, 4.0)
    assert d.accepted and d.reasons == []
    assert d.payload_pos[2] == pytest.approx(1.8 - 0.483, abs=0.005)
    assert d.payload_lift == pytest.approx(0.506, abs=0.005)
    assert d.tensions.shape == (3,) and np.all(d.tensions > 0)
    np.testing.assert_allclose(d.gammas, [[0, 0, 0], F2[2], F2[3]])


def test_swap_rejected_midway() -> None:
    d = planner().request(10.0, {2: [1, -0.6, 0], 3: [1, 0.6, 0]}, 4.0)
    assert not d.accepted
    assert d.reasons[0] == (
        "formation change at t=12.0 s: drones 2 and 3 come 0.00 m apart (limit 0.80 m)"
    )
    # ... and each passes through the other's cable
    rotor = "formation change at t=12.0 s: the cable of drone {} passes 0.20 m inside drone {}'s "
    rotor += "rotor disc"
    assert sorted(d.reasons[1:]) == [rotor.format(2, 3), rotor.format(3, 2)]


def test_bad_requests() -> None:
    p = planner()
    assert not p.request(0.0, {1: [1, 0, 0]}, 2.0).accepted  # the leader
    assert "not in the team" in p.request(0.0, {7: [1, 0, 0]}, 2.0).reasons[0]
    assert not p.request(0.0, F2, 0.0).accepted
    far = p.request(0.0, {2: [2.6, 0.6, 0]}, 3.0)
    assert not far.accepted and any("cannot reach a common point" in r for r in far.reasons)
    # γ with a drone into the ceiling
    up = p.request(0.0, {2: [1, 0.6, 0.2]}, 3.0)
    assert any("drone 2" in r and "ceiling" in r for r in up.reasons)


def test_commit_and_request_during_blend_is_continuous() -> None:
    p = planner()
    d = p.request(10.0, F2, 4.0, apply=True)
    assert d.accepted
    g, gd, _ = p.gammas_at([9.0, 12.0, 14.0, 20.0])
    np.testing.assert_allclose(g[0], F1)
    np.testing.assert_allclose(g[2:], [d.gammas, d.gammas])
    assert np.abs(gd[1]).max() > 0.1
    # back to formation 1 half-way through: starts from γ(12), γ̇(12) without a jump
    back = p.request(12.0, {2: F1[1], 3: F1[2]}, 3.0, apply=True)
    assert back.accepted
    g2, gd2, _ = p.gammas_at([12.0])
    np.testing.assert_allclose(g2[0], g[1], atol=1e-12)
    np.testing.assert_allclose(gd2[0], gd[1], atol=1e-12)
    with pytest.raises(ValueError):
        p.commit(p.request(12.0, {2: [1, -0.6, 0], 3: [1, 0.6, 0]}, 4.0))


def test_moving_leader_reference_checked() -> None:
    # the leader flies toward the wall while the team keeps formation 1: payload hits the wall
    def ref(ts):
        x = -1.0 + 0.5 * (ts - ts[0])
        p = np.stack([x, 0 * ts, 1.8 + 0 * ts], axis=1)
        v = np.tile([0.5, 0.0, 0.0], (len(ts), 1))
        return p, v, np.zeros_like(p)

    p = planner(settle_s=0.0)
    p.set_leader(ref=ref)
    d = p.request(0.0, {2: [1.0, 0.7, 0.0], 3: [1.0, -0.7, 0.0]}, 6.0)
    assert not d.accepted and any("payload clears obstacle 'wall' by only" in r for r in d.reasons)
    assert p.request(0.0, F2, 3.0).accepted  # lifting it first clears the wall


@pytest.mark.bench  # a speed check: out of the pass/fail path (fails on a starved host)
def test_request_is_fast() -> None:
    p = planner()
    p.request(0.0, F2, 4.0)
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        p.request(0.0, F2, 4.0)
        times.append(time.perf_counter() - t0)
    assert np.median(times) < 0.02  # loose (shared CI cores); bench/bench_planning.py: < 5 ms
