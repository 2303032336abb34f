"""Force loop: eq. (22) law, the closed-loop poles it gives, and the force observer eq. (25)."""

import numpy as np
import pytest

from groundstation.core.control.force import ForceObserver, MotorLag, force_control
from groundstation.core.control.poles import position_poles
from groundstation.core.frames import GRAVITY

M = np.array([0.8, 1.1])


def test_force_control_formula() -> None:
    rng = np.random.default_rng(1)
    x, v, xd, vd, ad, D = (rng.normal(size=(2, 3)) for _ in range(6))
    k1, k2 = np.array([1.0, 2.0, 3.0]), np.array([0.5, 4.0, 3.0])
    mu = force_control(M, k1, k2, x, v, xd, vd, ad, D)
    expected = M[:, None] * ((1 + k1 * k2) * (xd - x) + (k1 + k2) * (vd - v) + ad) - D
    np.testing.assert_allclose(mu, expected, rtol=1e-12)
    np.testing.assert_allclose(force_control(M, k1, k2, x, v, xd, vd, ad), expected + D)


@pytest.mark.parametrize("k", [(1.0, 1.0), (3.0, 3.0), (4.0, 2.5)])
def test_position_error_matrix_has_the_analytic_poles(k: tuple[float, float]) -> None:
    """Closed-loop matrix of e = x_d − x with m ë = −μ0 (perfect D̂), built from the law itself."""
    k1, k2 = k
    m = np.array([0.8])
    z = np.zeros((1, 3))

    def ddot_e(e: float, de: float) -> float:
        mu = force_control(
            m, k1, k2, z, z - np.array([[0, 0, de]]), z + np.array([[0, 0, e]]), z, z
        )
        return -mu[0, 2] / m[0]

    A = np.array([[0.0, 1.0], [ddot_e(1.0, 0.0), ddot_e(0.0, 1.0)]])
    eig = np.sort_complex(np.linalg.eigvals(A))
    np.testing.assert_allclose(eig, np.sort_complex(np.array(position_poles(k1, k2))), atol=1e-9)
    # −k ± j for k1 = k2 = k: the roots of s² + 2k s + k² + 1.
    if k1 == k2:
        np.testing.assert_allclose(eig, [-k1 - 1j, -k1 + 1j], atol=1e-9)


def test_position_error_simulation_decays_at_the_poles() -> None:
    """Simulate m ẍ = μ0 (disturbance perfectly cancelled) and compare with the analytic e(t)."""
    m = np.array([0.8])
    k = 3.0
    dt, T = 1e-4, 3.0
    x, v = np.array([[0.0, 0.0, 0.3]]), np.zeros((1, 3))
    z = np.zeros((1, 3))
    ts, es = [], []
    for i in range(int(T / dt)):
        mu = force_control(m, k, k, x, v, z, z, z)
        v = v + mu / m[:, None] * dt
        x = x + v * dt
        ts.append((i + 1) * dt)
        es.append(-x[0, 2])
    t = np.array(ts)
    # e(0) = −0.3, ė(0) = 0, poles −k ± j: e = −0.3 e^{−kt}(cos t + k sin t)
    analytic = -0.3 * np.exp(-k * t) * (np.cos(t) + k * np.sin(t))
    np.testing.assert_allclose(es, analytic, atol=2e-4)


@pytest.mark.parametrize("form", ["velocity", "acceleration"])
@pytest.mark.parametrize("dt", [1 / 400, 5e-3])
def test_force_observer_time_constant(form: str, dt: float) -> None:
    """A constant unmodelled force F: D̂ − D̂0 reaches 63.2 % of F at t = 1/W3."""
    W3 = 8.0
    m = M
    F = np.array([[1.0, -0.5, -2.0], [0.0, 3.0, 1.0]])
    obs = ForceObserver(m, W3, mode=form)  # type: ignore[arg-type]
    b = np.tile([0.0, 0.0, 1.0], (2, 1))
    thrust = m * GRAVITY
    v = np.zeros((2, 3))
    obs.reset(v, b)  # D̂0 = −m g e3
    D0 = obs.D_hat.copy()
    true = D0 + F
    t, hist = 0.0, []
    while t < 3.0 / W3:
        acc = (thrust[:, None] * b + true) / m[:, None]  # exact: the force is constant
        v = v + acc * dt
        t += dt
        obs.record_thrust(thrust)
        hist.append((t, obs.update(dt, v, b, acc=acc).copy()))
    ts = np.array([h[0] for h in hist])
    frac = np.array([(h[1] - D0)[F != 0] / F[F != 0] for h in hist])
    expected = np.broadcast_to((1.0 - np.exp(-W3 * ts))[:, None], frac.shape)
    np.testing.assert_allclose(frac, expected, atol=1e-9)
    i = np.argmin(np.abs(ts - 1.0 / W3))
    assert abs(frac[i].mean() - (1 - np.exp(-W3 * ts[i]))) < 1e-9
    assert abs(np.interp(1.0 / W3, ts, frac[:, 0]) - 0.632) < 0.02


def test_force_observer_uses_the_recorded_thrust_and_axis() -> None:
    """While accelerating with a tilted thrust and no disturbance, D̂ stays at its true value."""
    m = np.array([0.8])
    obs = ForceObserver(m, 10.0)
    b = np.array([[np.sin(0.3), 0.0, np.cos(0.3)]])
    f = np.array([12.0])
    obs.reset(np.zeros((1, 3)), b, thrust=f)
    D = np.array([[0.0, 0.0, -m[0] * GRAVITY]])
    obs.reset(np.zeros((1, 3)), b, D0=D, thrust=f)
    v = np.zeros((1, 3))
    for _ in range(400):
        obs.record_thrust(f)
        v = v + (f[:, None] * b + D) / m * 2.5e-3
        obs.update(2.5e-3, v, b)
    np.testing.assert_allclose(obs.D_hat, D, atol=1e-9)
    # A wrong thrust record shows up as a disturbance of the difference: f is what matters.
    for _ in range(800):
        obs.record_thrust(f - 1.0)
        v = v + (f[:, None] * b + D) / m * 2.5e-3
        obs.update(2.5e-3, v, b)
    np.testing.assert_allclose(obs.D_hat, D + b, atol=1e-3)


def test_force_observer_validation() -> None:
    with pytest.raises(ValueError):
        ForceObserver(M, 0.0)
    with pytest.raises(ValueError):
        ForceObserver(M, 5.0, mode="bogus")  # type: ignore[arg-type]
    obs = ForceObserver(M, 5.0, mode="acceleration")
    obs.reset(np.zeros((2, 3)), np.tile([0, 0, 1.0], (2, 1)))
    with pytest.raises(ValueError):
        obs.update(0.01, np.zeros((2, 3)), np.tile([0, 0, 1.0], (2, 1)))


def test_motor_lag_exact_and_mean() -> None:
    lag = MotorLag(np.array([0.02, 0.0]), (2,))
    lag.reset([0.0, 0.0])
    mean = lag.advance(0.01, np.array([1.0, 1.0]))
    a = np.exp(-0.5)
    np.testing.assert_allclose(lag.y, [1 - a, 1.0])
    np.testing.assert_allclose(mean, [1 - 0.02 / 0.01 * (1 - a), 1.0])
