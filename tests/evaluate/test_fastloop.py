"""The fast loop (one compiled flight-computer call per tick) flies exactly the modular path."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.core.control import make_controller
from groundstation.core.physics.world import World
from groundstation.evaluate.estimator import TeamNavigation
from groundstation.evaluate.fastloop import supports
from groundstation.evaluate.runner import RunConfig, run_mission
from groundstation.mission import load_mission

EXP1 = Path(__file__).resolve().parents[2] / "mission_files" / "paper_exp1_dynamic_formation.yaml"


def _assert_same(fast, ref) -> None:
    for f in dataclasses.fields(ref.log):
        if f.name == "drone_ids":
            continue
        a, b = getattr(fast.log, f.name), getattr(ref.log, f.name)
        assert a.shape == b.shape, f.name
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9, err_msg=f.name)
    mf, mr = fast.metrics.to_json(), ref.metrics.to_json()
    for m in (mf, mr):
        m.pop("wall_seconds", None)
    assert _close(mf, mr), (mf, mr)
    ef, er = dict(fast.extra), dict(ref.extra)
    np.testing.assert_allclose(ef.pop("final_state"), er.pop("final_state"), rtol=0, atol=1e-9)
    ef.pop("parallel"), er.pop("parallel")
    assert ef == er


def _close(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9 * max(1.0, abs(b))
    return a == b


@pytest.mark.parametrize(
    ("controller", "teams"),
    [("paper", 1), ("no-observer", 1), ("cascade", 1), ("paper", 3), ("cascade", 12)],
)
def test_fast_loop_equals_reference_loop(controller: str, teams: int) -> None:
    mission = load_mission(EXP1)
    runs = [
        run_mission(
            mission,
            RunConfig(controller=controller, teams=teams, seed=2, stop_after_s=25.0, fast=fast),
        )
        for fast in (True, False)
    ]
    assert np.abs(runs[0].log.pos).max() > 0.5  # the team flew
    _assert_same(*runs)


def test_fast_loop_equals_reference_through_landing_and_disarm() -> None:
    """The whole mission: the plan's end disarms the loops (zero thrust and torque)."""
    mission = load_mission(EXP1)
    runs = [
        run_mission(mission, RunConfig(controller=c, fast=f))
        for c, f in (("paper", True), ("paper", False))
    ]
    assert runs[0].log.t[-1] > runs[0].plan.duration
    _assert_same(*runs)


def test_fast_loop_is_used_for_every_controller() -> None:
    mission = load_mission(EXP1)
    team = mission.team_params()
    world = World(team, mission.environment(), mission.wind())
    nav = TeamNavigation(world, mission)
    for name in ("paper", "no-observer", "cascade"):
        ctl = make_controller(name, team, mission.paper_gains(), mission.cascade_gains())
        ctl.reset(nav.update(0.0))
        assert supports(ctl, nav), name
    assert not supports(ctl, TeamNavigation(world, mission, perfect=True))


@pytest.mark.parametrize("controller", ["paper", "cascade"])
def test_parallel_batched_run_equals_serial_bit_for_bit(controller: str) -> None:
    """12 teams: every team's flight software and physics on numba's threads, against the same
    run on one thread (the final state of every team, and team 0's log)."""
    mission = load_mission(EXP1)
    runs = [
        run_mission(
            mission,
            RunConfig(controller=controller, teams=12, seed=1, stop_after_s=14.0, parallel=par),
        )
        for par in (True, False)
    ]
    assert runs[0].extra["parallel"] and not runs[1].extra["parallel"]
    final = [r.extra["final_state"] for r in runs]
    assert np.abs(final[0]).max() > 0.5
    np.testing.assert_array_equal(final[0], final[1])
    _assert_same(*runs)


def test_latency_buffer_sized_by_the_loop_rate_changes_nothing(monkeypatch):
    """The estimator keeps 16 predictions at 400 Hz (10 ms mocap latency), not 34 (one per
    physics step): every fix still finds its slot, so the flight is the same bit for bit."""
    from groundstation.evaluate import estimator

    mission = load_mission(EXP1.parent / "paper_exp2_wind.yaml")
    cfg = RunConfig(stop_after_s=10.0, teams=2)
    small = run_mission(mission, cfg)
    assert small.extra["final_state"].size > 0
    latency = mission.sensor_config().mocap.latency
    assert estimator.buffer_slots(latency, 400.0) < estimator.buffer_slots(latency, 1000.0)
    monkeypatch.setattr(estimator, "buffer_slots", lambda lat, hz: 34)
    big = run_mission(mission, cfg)
    np.testing.assert_array_equal(small.extra["final_state"], big.extra["final_state"])
    np.testing.assert_array_equal(small.log.est_pos, big.log.est_pos)
