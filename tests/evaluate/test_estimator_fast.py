"""The evaluator's fast paths equal the modular reference paths they replace."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.core.physics.world import World
from groundstation.core.planning.reference import compile_plan
from groundstation.evaluate.estimator import TeamNavigation
from groundstation.evaluate.runner import _RefTicks
from groundstation.mission import load_mission

EXP1 = Path(__file__).resolve().parents[2] / "mission_files" / "paper_exp1_dynamic_formation.yaml"


def _world(mission):
    team = mission.team_params()
    w = World(team, mission.environment(), mission.wind(), dt=0.001, seed=3)
    ref = compile_plan(mission).sample(0.0)
    w.reset(ref.pos[:, :2], yaw=ref.yaw)
    return w


def test_fused_navigation_equals_modular_path() -> None:
    """Sensors + estimator in one kernel call give the NavState of SensorSuite.poll → predict →
    update, tick for tick (same draws), through mocap samples, latency and motion."""
    mission = load_mission(EXP1)
    navs = []
    for fused in (True, False):
        w = _world(mission)
        nav = TeamNavigation(w, mission, seed=5, fused=fused)
        rng = np.random.default_rng(0)
        out = []
        k = 0
        for _ in range(400):  # 1 s at 400 Hz with thrust and torque noise: the drones move
            thrust = 9.0 + rng.standard_normal(w.n)
            torque = 1e-3 * rng.standard_normal((w.n, 3))
            steps = 3 if k % 5 == 0 else 2
            w.step(thrust, torque, steps)
            k += steps
            s = nav.update(k * w.dt)
            out.append(np.concatenate([s.pos, s.vel, s.acc, s.euler, s.omega]))
        navs.append(np.array(out))
    assert np.abs(navs[0]).max() > 0.0
    np.testing.assert_allclose(navs[0], navs[1], rtol=0, atol=1e-12)


def test_reference_ticks_equal_plan_sample() -> None:
    """The chunked sample_many references equal plan.sample at every force tick (to rounding),
    one team and tiled over teams."""
    plan = compile_plan(load_mission(EXP1))
    per_force, dt = 2.5, 0.001
    for teams in (1, 3):
        refs = _RefTicks(plan, teams, per_force, dt)
        for j in [0, 1, 2, 7, 2047, 2048, 2049, 5000, 40000]:
            t = np.ceil(j * per_force - 1e-9) * dt
            r = refs.at(j)
            e = plan.sample(t)
            for got, want in ((r.pos, e.pos), (r.vel, e.vel), (r.acc, e.acc)):
                np.testing.assert_allclose(got, np.tile(want, (teams, 1)), rtol=0, atol=1e-9)
            np.testing.assert_array_equal(r.yaw, np.tile(e.yaw, teams))
