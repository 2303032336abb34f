"""Acceptance tests of the physics world against analytic results."""

import numpy as np
import pytest

from groundstation.core.frames import GRAVITY
from groundstation.core.geometry import Box, Environment
from groundstation.core.physics.wind import BlowerZone, WindConfig
from groundstation.core.physics.world import World
from groundstation.core.vehicle import DroneParams, PayloadParams, TeamParams, paper_team

G = GRAVITY
ZERO3 = np.zeros((1, 3))


def _one(drag: float = 0.0, damping: float | None = None) -> TeamParams:
    from groundstation.core.vehicle import CableParams

    cable = CableParams() if damping is None else CableParams(damping=damping)
    return TeamParams.from_drones(
        [DroneParams(drag_area=drag)], PayloadParams(drag_area=drag), cable=cable
    )


def _pendulum(angle: float, vel=(0.0, 0.0, 0.0), damping=None) -> tuple[World, float]:
    team = _one(damping=damping)
    w = World(team, dt=0.001)
    l_eff = team.cable_length[0] + team.payload_mass[0] * G / team.cable.stiffness
    anchor = np.array([0.0, 0.0, 3.0])
    p0 = anchor + l_eff * np.array([np.sin(angle), 0.0, -np.cos(angle)])
    w.reset(anchor[None], payload_pos=p0[None], payload_vel=np.array(vel)[None], fixed=[True])
    return w, l_eff


def test_pendulum_small_swing_period():
    w, l_eff = _pendulum(0.05)
    xs = []
    for _ in range(12000):
        w.step(np.zeros(1), ZERO3, 1)
        xs.append(w.payload_pos[0, 0])
    xs = np.array(xs)
    t = (np.arange(xs.size) + 1) * 1e-3
    s = np.signbit(xs)
    idx = np.nonzero(s[1:] != s[:-1])[0]
    # linear interpolation of the zero crossings
    tc = t[idx] - xs[idx] * (t[idx + 1] - t[idx]) / (xs[idx + 1] - xs[idx])
    period = 2.0 * np.mean(np.diff(tc))
    expected = 2 * np.pi * np.sqrt(l_eff / G) * (1 + 0.05**2 / 16)
    assert period == pytest.approx(expected, rel=0.01)
    assert period == pytest.approx(expected, rel=0.002)  # measured ≈ 2e-4


def test_energy_drift_over_20s():
    w, _ = _pendulum(0.4, vel=(0.0, 0.8, 0.0))  # a 3-D swing
    # at rest: the payload hanging 1.2 m under the anchor, the (held) drone's own weight at 3 m
    e_rest = G * (w.team.payload_mass[0] * (3.0 - w.team.cable_length[0]) + w.team.mass[0] * 3.0)
    e0 = w.energy()
    energies = [e0]
    for _ in range(200):
        w.step(np.zeros(1), ZERO3, 100)
        energies.append(w.energy())
        assert w.tension.min() >= 0.0
    energies = np.array(energies)
    swing = e0 - e_rest  # the part of the energy that can drift
    assert swing > 0.3
    assert np.max(np.abs(energies - e0)) / swing < 0.005
    assert abs(energies[-1] - e0) / abs(e0) < 0.005


def test_slack_cable_exerts_no_force_and_tension_never_negative():
    w, _ = _pendulum(0.0, vel=(0.0, 0.0, 2.0), damping=8.0)  # thrown up: the cable goes slack
    slack_acc = []
    tensions = []
    for _ in range(3000):
        w.step(np.zeros(1), ZERO3, 1)
        tensions.append(w.tension[0])
        if not w.taut[0]:
            slack_acc.append(w.payload_acc[0].copy())
    tensions = np.array(tensions)
    assert tensions.min() >= 0.0
    assert len(slack_acc) > 100
    np.testing.assert_allclose(np.array(slack_acc), np.tile([0.0, 0.0, -G], (len(slack_acc), 1)),
                               atol=1e-9)  # fmt: skip
    assert tensions.max() > 3.0 * 0.3 * G  # it snapped taut again, hard
    _, slack = w.pop_events()
    assert slack, "going slack in the air is reported"


def test_symmetric_hover_tensions_match_static_balance():
    team = TeamParams.from_drones([DroneParams() for _ in range(3)], PayloadParams(drag_area=0.05))
    w = World(team)
    a, z = 0.6, 2.0
    ang = np.deg2rad([0.0, 120.0, 240.0])
    drones = np.stack([a * np.cos(ang), a * np.sin(ang), np.full(3, z)], axis=1)
    cl = team.cable_length[0]
    cos_a = np.sqrt(cl**2 - a**2) / cl
    w.reset(drones, payload_pos=[[0.0, 0.0, z - cl * cos_a]], fixed=[True] * 3)
    w.step(np.zeros(3), np.zeros((3, 3)), 2000)
    ts = []
    for _ in range(500):
        w.step(np.zeros(3), np.zeros((3, 3)), 2)
        ts.append(w.tension)
    expected = team.payload_mass[0] * G / (3 * cos_a)
    np.testing.assert_allclose(np.mean(ts, axis=0), expected, rtol=0.02)
    np.testing.assert_allclose(np.mean(ts, axis=0), expected, rtol=0.002)
    # the disturbance force on a held drone: its weight plus its cable's pull (no drag: v = 0)
    q = w.cable_directions()
    D = w.true_force_disturbance()
    np.testing.assert_allclose(D, w.tension[:, None] * q - np.array([0, 0, 0.8 * G]), atol=1e-9)


def test_payload_dropped_on_floor_comes_to_rest_and_stays():
    team = paper_team(3)
    w = World(team)
    w.reset(np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]]), payload_pos=[[0.2, 0.2, 1.0]],
            payload_vel=[[1.0, 0.0, 0.0]])  # fmt: skip
    r = team.payload_radius[0]
    w.step(np.zeros(3), np.zeros((3, 3)), 1500)
    assert w.payload_contact[0]
    assert w.payload_pos[0, 2] == pytest.approx(r, abs=1e-12)
    assert np.abs(w.payload_vel[0]).max() < 1e-12
    p_rest, e_rest = w.payload_pos, w.energy()
    for _ in range(20):
        w.step(np.zeros(3), np.zeros((3, 3)), 100)
        np.testing.assert_allclose(w.payload_pos, p_rest, atol=1e-12)
        assert w.energy() <= e_rest + 1e-12
    # drones on the floor idle at zero thrust, level, not sinking
    np.testing.assert_allclose(w.drone_pos[:, 2], team.height / 2, atol=1e-12)
    assert w.drone_contact.all()


def test_drone_below_weight_sits_and_above_takes_off():
    w = World(paper_team(1))
    w.reset(np.array([[0.0, 0.0]]))
    m = 0.8
    w.step(np.array([0.6 * m * G]), ZERO3, 500)
    assert w.drone_pos[0, 2] == pytest.approx(0.06, abs=1e-12)
    # the floor carries the rest: disturbance = −thrust (the drone does not accelerate)
    np.testing.assert_allclose(w.true_force_disturbance()[0], [0, 0, -0.6 * m * G], atol=1e-9)
    w.step(np.array([1.5 * m * G]), ZERO3, 500)
    assert w.drone_pos[0, 2] > 0.3
    assert not w.drone_contact[0]


def test_motor_lag_first_order():
    w = World(paper_team(1))
    w.reset(np.array([[0.0, 0.0]]))
    tau = 0.02
    w.step(np.array([10.0]), ZERO3, round(tau / 0.001))
    assert w.thrust[0] == pytest.approx(10.0 * (1 - np.exp(-1)), rel=1e-6)
    w.step(np.array([100.0]), np.array([[5.0, -5.0, 0.0]]), 400)
    assert w.thrust[0] == pytest.approx(20.0, rel=1e-6)  # clipped at f_max
    np.testing.assert_allclose(w.torque[0], [1.2, -1.2, 0.0], rtol=1e-6)


def test_free_rotation_conserves_angular_momentum():
    w = World(paper_team(1))
    w.reset(np.array([[0.0, 0.0, 100.0]]), payload_pos=[[0.0, 0.0, 99.0]])
    J = w.team.inertia[0]
    w._X[0, 10:13] = [0.3, 4.0, 0.2]
    h0 = np.linalg.norm(J * w.drone_omega[0])
    w.step(np.zeros(1), ZERO3, 1000)
    h1 = np.linalg.norm(J * w.drone_omega[0])
    assert h1 == pytest.approx(h0, rel=0.01)
    assert abs(np.linalg.norm(w.drone_quat[0]) - 1.0) < 1e-12


def test_drone_falling_into_box_reports_collision():
    env = Environment(boxes=(Box("crate", [-0.5, -0.5, 0.0], [0.5, 0.5, 0.8]),
                             Box("far", [5, 5, 0], [6, 6, 1])))  # fmt: skip
    w = World(TeamParams.from_drones([DroneParams(cable_length=4.0)]), env)
    w.reset(np.array([[0.0, 0.0, 1.5]]), payload_pos=[[3.0, 0.0, 0.05]])
    w.step(np.zeros(1), ZERO3, 1000)
    coll, _ = w.pop_events()
    names = [(c.body, c.obstacle) for c in coll]
    assert ("drone", "crate") in names
    assert ("cable", "crate") in names  # its (slack, straight) cable clips the crate's edge first
    ev = next(c for c in coll if c.obstacle == "crate" and c.body == "drone")
    # falls from 1.5 m until its bottom (z − 0.06) crosses 0.8: t = √(2·0.64/g)
    assert ev.t == pytest.approx(np.sqrt(2 * (1.5 - 0.06 - 0.8) / G), abs=0.003)
    assert ev.depth < 0 and ev.index == 0
    assert not any(c.obstacle == "far" for c in coll)


def test_ceiling_and_drone_drone_and_cable_events():
    env = Environment(ceiling_z=2.0, boxes=(Box("wall", [-1, 0.9, 0], [1, 1.1, 0.8]),))
    w = World(paper_team(2), env)
    # two drones climbing into the ceiling, drifting into each other; the payload is in the wall
    w.reset(np.array([[-0.3, 0.5, 1.7], [0.3, 0.5, 1.7]]), payload_pos=[[0.0, 1.0, 0.75]],
            drone_vel=[[0.8, 0, 2.0], [-0.8, 0, 2.0]])  # fmt: skip
    w.step(np.full(2, 0.8 * G), np.zeros((2, 3)), 300)
    coll, _ = w.pop_events()
    pairs = {(c.body, c.obstacle) for c in coll}
    assert ("drone", "ceiling") in pairs
    assert ("drone", "drone") in pairs
    assert ("payload", "wall") in pairs
    assert ("cable", "wall") in pairs  # its end is inside the wall
    dd = [c for c in coll if c.obstacle == "drone"]
    assert {(c.index, c.other) for c in dd} == {(0, 1), (1, 0)}
    with pytest.raises(ValueError, match="stretched"):
        w.reset(np.array([[0, 0, 3.0], [1, 0, 3.0]]))  # payload on the floor, 3 m below


def test_batched_teams_do_not_interact():
    team = paper_team(3).tiled(2)
    w = World(team)
    pos = np.array([[0, 0, 0.06], [0.6, 0, 0.06], [0, 0.6, 0.06]] * 2)  # both teams superposed
    w.reset(pos)
    w.step(np.full(6, 1.2 * 0.8 * G), np.zeros((6, 3)), 2000)
    coll, _ = w.pop_events()
    assert all(c.index // 3 == c.other // 3 for c in coll if c.obstacle == "drone")
    np.testing.assert_allclose(w.payload_pos[0], w.payload_pos[1], atol=1e-12)
    assert w.payload_pos[0, 2] > 0.5  # lifted by its own team


def _gusty_run(seed: int) -> np.ndarray:
    wind = WindConfig(constant=(1.0, 0, 0), gust_intensity=1.0,
                      blowers=(BlowerZone((-1, -1, 0), (1, 1, 3), (0, 1, 0)),))  # fmt: skip
    w = World(paper_team(3), wind=wind, seed=seed)
    w.reset(np.array([[0, 0], [0.6, 0], [0, 0.6]]))
    rng = np.random.default_rng(1)
    for _ in range(50):
        w.step(rng.uniform(8, 11, 3), rng.normal(0, 0.01, (3, 3)), 20)
    return np.concatenate([w.drone_pos.ravel(), w.payload_pos.ravel(), w.tension])


def test_deterministic_for_a_seed():
    a, b, c = _gusty_run(3), _gusty_run(3), _gusty_run(4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-6
