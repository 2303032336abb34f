"""Closed loop on the test simulator (rigid body, 20 ms motor lag, 400/200 Hz loops)."""

import numpy as np
import pytest

from groundstation.core.control import (
    CONTROLLER_NAMES,
    CascadeController,
    NoObserverController,
    PaperController,
    PaperGains,
    make_controller,
)
from groundstation.core.control.types import NavState, Reference
from groundstation.core.frames import GRAVITY
from groundstation.core.vehicle import paper_team

from .sim import hold, simulate

TEAM3 = paper_team(3)
TEAM1 = paper_team(1)
P0 = np.array([[0.0, 0.0, 1.5], [1.0, 0.6, 1.5], [1.0, -0.6, 1.5]])
# Constant unmodelled forces (payload share pulling down, steady wind), one per drone.
F_CONST = np.array([[0.0, 0.0, -1.0], [0.6, 0.0, -0.8], [0.0, -0.5, 0.4]])


def test_no_observer_steady_state_error() -> None:
    g = PaperGains()
    res = simulate(NoObserverController(TEAM3, g), TEAM3, hold(P0), 3.0, P0, lambda t: F_CONST)
    err = res.pos[-1] - res.ref_pos[-1]
    k1, k2 = np.asarray(g.k1), np.asarray(g.k2)
    expected = F_CONST / (TEAM3.mass[:, None] * (1 + k1 * k2))
    big = np.abs(F_CONST) > 0
    np.testing.assert_allclose(err[big], expected[big], rtol=0.05)
    assert np.all(np.abs(err[~big]) < 2e-3)


def test_paper_controller_removes_constant_force() -> None:
    res = simulate(PaperController(TEAM3), TEAM3, hold(P0), 3.0, P0, lambda t: F_CONST)
    err = res.pos[-1] - res.ref_pos[-1]
    assert np.all(np.abs(err) < 1e-3)
    assert np.all(np.abs(err[:, 2]) < 1e-3)  # altitude: goal < 1 cm
    D_true = F_CONST - TEAM3.mass[:, None] * GRAVITY * np.array([0, 0, 1.0])
    np.testing.assert_allclose(res.D_hat[-1], D_true, atol=0.01)


def test_paper_controller_wind_gust_goal() -> None:
    """1 N payload pull from t = 0 and a 1 N step gust along e1 for 2 s, then a 0.7 N gust
    oscillating at 0.5 Hz along e2: max error < 5 cm, RMS < 2 cm (measured 2.9 / 1.3 cm)."""

    def wind(t: float) -> np.ndarray:
        gx = 1.0 if 1.0 < t < 3.0 else 0.0
        gy = 0.7 * np.sin(np.pi * t) if t > 3.0 else 0.0
        return np.array([[gx, gy, -1.0]])

    p0 = P0[:1]
    res = simulate(PaperController(TEAM1), TEAM1, hold(p0), 4.5, p0, wind)
    e = np.linalg.norm(res.pos[:, 0] - res.ref_pos[:, 0], axis=1)
    assert e.max() < 0.05
    assert np.sqrt(np.mean(e**2)) < 0.02
    # the no-observer baseline misses the goal by far on the same run
    res0 = simulate(NoObserverController(TEAM1), TEAM1, hold(p0), 4.5, p0, wind)
    e0 = np.linalg.norm(res0.pos[:, 0] - res0.ref_pos[:, 0], axis=1)
    assert e0.max() > 2 * e.max()


def test_torque_disturbance_is_estimated_and_rejected() -> None:
    """A constant body torque (off-centre cable, say): the ESO finds it, attitude stays level."""
    tau = np.array([[0.05, -0.03, 0.01]])
    ctrl = PaperController(TEAM1)
    res = simulate(ctrl, TEAM1, hold(P0[:1]), 1.5, P0[:1], torque=lambda t: tau)
    expected = tau / TEAM1.inertia  # Euler accelerations at level attitude, rad/s²
    np.testing.assert_allclose(ctrl.torque_disturbance(), expected, rtol=0.02, atol=0.05)
    assert np.all(np.abs(res.euler[-1, 0]) < 1e-3)
    assert np.all(np.abs(res.pos[-1] - res.ref_pos[-1]) < 2e-3)


def test_cascade_hover_with_payload_and_step() -> None:
    def ref(t: float) -> Reference:
        p = P0[:1].copy()
        if t >= 3.0:
            p[0, 0] += 1.0
        return Reference.hold(p)

    res = simulate(CascadeController(TEAM1), TEAM1, ref, 6.0, P0[:1], lambda t: F_CONST[:1])
    t = res.t
    e = res.pos[:, 0] - res.ref_pos[:, 0]
    before = (t > 2.5) & (t < 3.0)
    assert np.all(np.abs(e[before]) < 0.01)  # the integrator took the payload's weight
    after = t > 5.5
    assert np.all(np.abs(e[after]) < 0.03)
    overshoot = res.pos[t > 3.0, 0, 0].max() - (P0[0, 0] + 1.0)
    assert overshoot < 0.25
    assert np.degrees(np.abs(res.euler[:, 0, :2]).max()) <= 35.0 + 1.0


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_interface_and_reset(name: str) -> None:
    ctrl = make_controller(name, TEAM3)
    assert ctrl.name == name
    assert ctrl.force_rate_hz == 400.0 and ctrl.attitude_rate_hz == 200.0
    n = TEAM3.n
    nav = NavState(
        P0.copy(), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    )
    ctrl.reset(nav)
    cmd = ctrl.force_step(2.5e-3, nav, Reference.hold(P0))
    # hover at the reference: thrust m g (the observer starts at −m g e3), level
    np.testing.assert_allclose(cmd.thrust, TEAM3.mass * GRAVITY, rtol=1e-6)
    np.testing.assert_allclose(cmd.euler, 0.0, atol=1e-9)
    tau = ctrl.attitude_step(5e-3, nav, cmd)
    assert tau.shape == (n, 3)
    np.testing.assert_allclose(tau, 0.0, atol=1e-12)
    assert ctrl.force_disturbance().shape == (n, 3)
    assert ctrl.torque_disturbance().shape == (n, 3)


def test_make_controller_rejects_unknown_names() -> None:
    with pytest.raises(ValueError, match="paper, no-observer, cascade"):
        make_controller("pid", TEAM1)
    assert isinstance(make_controller("no-observer", TEAM1), NoObserverController)
    assert np.all(make_controller("no-observer", TEAM1).force_disturbance() == 0.0)


@pytest.mark.parametrize(
    "options",
    [
        {"force_observer_form": "acceleration"},
        {"torque_map": "paper"},
        {"motor_model": False},
    ],
)
def test_paper_controller_variants_remove_constant_force(options: dict) -> None:
    g = PaperGains(**options)
    p0, F = P0[1:2], F_CONST[1:2]
    res = simulate(PaperController(TEAM1, g), TEAM1, hold(p0), 2.5, p0, lambda t: F)
    assert np.all(np.abs(res.pos[-1] - res.ref_pos[-1]) < 2e-3)
