"""Attitude loop: ESO poles and step response (eq. 38), the law (36) vs eq. (40), torque maps,
clamp with observer anti-windup, yaw wrap."""

import numpy as np
import pytest
from scipy import signal

from groundstation.core import frames
from groundstation.core.control.attitude import (
    AttitudeLoop,
    TorqueObserver,
    euler_accel_to_torque,
    gamma,
    torque_to_euler_accel,
)

INERTIA = np.array([[0.0085, 0.0085, 0.015]])
BIG = np.array([[1e6, 1e6, 1e6]])


@pytest.mark.parametrize("W0", [20.0, 50.0, 120.0])
def test_eso_error_poles_at_minus_W0(W0: float) -> None:
    obs = TorqueObserver(W0, 1)
    assert obs.W5 == 2 * W0 and obs.W6 == W0**2
    eig = np.linalg.eigvals(obs.error_matrix)
    np.testing.assert_allclose(eig.real, -W0, rtol=1e-6)
    np.testing.assert_allclose(eig.imag, 0.0, atol=1e-5 * W0)
    # characteristic polynomial s² + W5 s + W6 = (s + W0)²
    np.testing.assert_allclose(np.poly(obs.error_matrix), [1.0, 2 * W0, W0**2], rtol=1e-12)


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
def test_eso_step_response(dt: float) -> None:
    """Constant disturbance d from t = 0 on η̈ = u + d: D̂ = d (1 − (1 + W0 t) e^{−W0 t})."""
    W0 = 50.0
    d = np.array([[2.0, -3.0, 0.5]])
    u = np.array([[1.0, 0.0, -2.0]])
    obs = TorqueObserver(W0, 1)
    obs.reset(np.zeros((1, 3)))
    rate = np.zeros((1, 3))
    for k in range(1, int(0.2 / dt) + 1):
        rate = rate + (u + d) * dt  # exact: constant acceleration
        D = obs.update(dt, rate, u)
        t = k * dt
        np.testing.assert_allclose(D, d * (1 - (1 + W0 * t) * np.exp(-W0 * t)), atol=1e-9)
    np.testing.assert_allclose(D, d, rtol=1e-3)


def _linear_roll(loop: AttitudeLoop, step: float, T: float, dt: float, d: float = 0.0):
    """φ̈ = Γ_x τ_x + d (the linear model of eq. 32), roll only; exact for held torque."""
    phi, dphi = 0.0, 0.0
    out = []
    loop.reset(np.zeros((1, 3)), np.zeros((1, 3)))
    ref = np.array([[step, 0.0, 0.0]])
    for k in range(round(T / dt) + 1):
        if k > 0:  # the step arrives at t = 0, one run after the reset (no derivative history)
            out.append(phi)
        eta = np.array([[phi, 0.0, 0.0]])
        tau = loop.step(dt, eta, np.array([[dphi, 0.0, 0.0]]), ref if k > 0 else 0 * ref)
        acc = tau[0, 0] / INERTIA[0, 0] + d
        phi += dphi * dt + 0.5 * acc * dt * dt
        dphi += acc * dt
    return np.arange(len(out)) * dt, np.array(out)


@pytest.mark.parametrize("W0", [None, 50.0])
@pytest.mark.parametrize("gains", [(40.0, 10.0, 0.02), (9.0, 0.135 * 50, 0.1)])
def test_attitude_loop_matches_eq40(gains: tuple[float, float, float], W0: float | None) -> None:
    k3, k4, k5 = gains
    dt = 1e-4
    loop = AttitudeLoop(INERTIA, BIG, (k3, k3, k3), (k4, k4, k4), (k5, k5, k5), W0, 1500.0, "paper")
    t, phi = _linear_roll(loop, 0.2, 0.4, dt)
    sys = signal.TransferFunction([k4 * k5, k3 * k4], [k5 + 1.0, k3 + k4 * k5, k3 * k4])
    _, y = signal.step(sys, T=t)
    assert np.max(np.abs(phi - 0.2 * y)) < 0.002 * 0.2  # measured: 0.04 % of the step


def test_observer_removes_constant_disturbance() -> None:
    k3, k4, k5 = 40.0, 10.0, 0.02
    d = 8.0  # rad/s²
    kw = dict(k3=(k3,) * 3, k4=(k4,) * 3, k5=(k5,) * 3, derivative_cutoff_hz=30.0)
    with_obs = AttitudeLoop(INERTIA, BIG, W0=50.0, torque_map="paper", **kw)
    without = AttitudeLoop(INERTIA, BIG, W0=None, torque_map="paper", **kw)
    _, p1 = _linear_roll(with_obs, 0.1, 1.5, 5e-3, d=d)
    _, p0 = _linear_roll(without, 0.1, 1.5, 5e-3, d=d)
    assert abs(p1[-1] - 0.1) < 1e-5
    assert abs(with_obs.D_hat[0, 0] - d) < 1e-3
    # without the ESO: steady error d / (k3 k4) from eq. (36) with φ̈ = 0
    assert abs((p0[-1] - 0.1) - d / (k3 * k4)) < 1e-4


def test_gamma_eqs_32_to_34() -> None:
    eta = np.array([[0.3, -0.2, 1.0]])
    g = gamma(INERTIA, eta)
    np.testing.assert_allclose(
        g[0],
        [
            1 / INERTIA[0, 0],
            1 / (INERTIA[0, 1] * np.cos(0.3)),
            1 / (INERTIA[0, 2] * np.cos(0.3) * np.cos(-0.2)),
        ],
    )


def test_exact_torque_map_against_rigid_body() -> None:
    """τ from euler_accel_to_torque produces η̈ = α in the rigid-body model (eq. 28)."""
    rng = np.random.default_rng(3)
    eta = np.column_stack(
        [rng.uniform(-0.6, 0.6, 5), rng.uniform(-0.6, 0.6, 5), rng.uniform(-3, 3, 5)]
    )
    w = rng.normal(size=(5, 3))
    alpha = rng.normal(size=(5, 3)) * 10
    J = np.tile(INERTIA, (5, 1))
    tau = euler_accel_to_torque(alpha, eta, w, J)
    np.testing.assert_allclose(torque_to_euler_accel(tau, eta, w, J), alpha, atol=1e-9)
    # finite differences of the true motion: η(0), η(h), η(2h) from the rigid body
    h, n = 2e-4, 20

    def advance(q: np.ndarray, ww: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
        for _ in range(n):
            wdot = (tau - np.cross(ww, J * ww)) / J
            q = frames.quat_integrate(q, ww + 0.5 * wdot * s / n, s / n)
            ww = ww + wdot * s / n
        return q, ww

    q1, w1 = advance(frames.euler_to_quat(eta), w.copy(), h)
    q2, _ = advance(q1, w1, h)
    e1, e2 = frames.quat_to_euler(q1), frames.quat_to_euler(q2)
    num = frames.wrap_angle(e2 - 2 * e1 + eta) / h**2
    np.testing.assert_allclose(num, alpha, atol=0.02 * np.abs(alpha).max())


def test_clamp_and_observer_antiwindup() -> None:
    """A large step saturates τ; the ESO, fed the clamped torque, sees no disturbance."""
    tau_max = np.array([[0.2, 0.2, 0.05]])
    loop = AttitudeLoop(
        INERTIA, tau_max, (40.0,) * 3, (10.0,) * 3, (0.02,) * 3, 50.0, 30.0, "paper"
    )
    phi, dphi = 0.0, 0.0
    loop.reset(np.zeros((1, 3)), np.zeros((1, 3)))
    saturated, Dmax = 0, 0.0
    dt = 5e-3
    for _ in range(200):
        tau = loop.step(dt, np.array([[phi, 0, 0]]), np.array([[dphi, 0, 0]]), [[0.5, 0, 0]])
        assert np.all(np.abs(tau) <= tau_max + 1e-15)
        saturated += abs(tau[0, 0]) >= tau_max[0, 0] - 1e-12
        Dmax = max(Dmax, abs(loop.D_hat[0, 0]))
        acc = tau[0, 0] / INERTIA[0, 0]
        phi += dphi * dt + 0.5 * acc * dt * dt
        dphi += acc * dt
    assert saturated >= 10
    assert Dmax < 1e-6 * tau_max[0, 0] / INERTIA[0, 0]
    assert abs(phi - 0.5) < 1e-3


def test_yaw_error_is_wrapped() -> None:
    loop = AttitudeLoop(INERTIA, BIG, (40.0,) * 3, (10.0,) * 3, (0.0,) * 3, None, 30.0, "exact")
    eta = np.array([[0.0, 0.0, -np.pi + 0.1]])
    loop.reset(eta, np.zeros((1, 3)))
    tau = loop.step(5e-3, eta, np.zeros((1, 3)), np.array([[0.0, 0.0, np.pi - 0.1]]))
    # shortest way is −0.2 rad: negative yaw torque of k3 k4 (−0.2) I_z
    np.testing.assert_allclose(tau[0], [0.0, 0.0, 40.0 * 10.0 * -0.2 * INERTIA[0, 2]], atol=1e-12)


def test_torque_map_validation() -> None:
    with pytest.raises(ValueError):
        AttitudeLoop(INERTIA, BIG, (1,) * 3, (1,) * 3, (0,) * 3, None, 30.0, "bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        TorqueObserver(0.0, 1)
