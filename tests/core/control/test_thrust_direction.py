"""Eq. (27): μ → (f_d, η_d) round trips, its limits and the μ_z ≤ 0 answer."""

import numpy as np

from groundstation.core.control.thrust_direction import thrust_direction, thrust_vector
from groundstation.core.frames import euler_to_rot, wrap_angle

RNG = np.random.default_rng(27)


def test_round_trip_random_mu_and_yaw() -> None:
    mu = RNG.normal(size=(200, 3)) * [4.0, 4.0, 3.0]
    mu[:, 2] = np.abs(mu[:, 2]) + 0.1  # μ_z > 0
    yaw = RNG.uniform(-np.pi, np.pi, 200)
    f, eta = thrust_direction(mu, yaw)
    np.testing.assert_allclose(f, np.linalg.norm(mu, axis=1), rtol=1e-12)
    np.testing.assert_allclose(eta[:, 2], yaw)
    np.testing.assert_allclose(thrust_vector(f, eta), mu, atol=1e-10)
    # and the inverse direction: (f, η) → μ → (f, η)
    eta0 = np.column_stack(
        [RNG.uniform(-1.0, 1.0, 50), RNG.uniform(-1.0, 1.0, 50), RNG.uniform(-3, 3, 50)]
    )
    f0 = RNG.uniform(1.0, 15.0, 50)
    f1, eta1 = thrust_direction(thrust_vector(f0, eta0), eta0[:, 2])
    np.testing.assert_allclose(f1, f0, rtol=1e-12)
    np.testing.assert_allclose(wrap_angle(eta1 - eta0), 0.0, atol=1e-10)


def test_sign_convention_small_angles() -> None:
    """+x force ⇒ positive pitch; +y force ⇒ negative roll (ZYX, z up, ψ = 0)."""
    _, eta = thrust_direction(np.array([[1.0, 0.0, 10.0], [0.0, 1.0, 10.0]]), np.zeros(2))
    assert eta[0, 1] > 0 and abs(eta[0, 0]) < 1e-12
    assert eta[1, 0] < 0 and abs(eta[1, 1]) < 1e-12
    # with yaw 90°, a +y world force is "forward": positive pitch
    _, eta = thrust_direction(np.array([[0.0, 1.0, 10.0]]), np.array([np.pi / 2]))
    assert eta[0, 1] > 0 and abs(eta[0, 0]) < 1e-12


def test_tilt_limit_keeps_heading_and_limits_angle() -> None:
    tilt_max = np.deg2rad(30.0)
    mu = np.array([[10.0, 5.0, 4.0], [-3.0, 8.0, 1.0], [1.0, 1.0, 10.0]])
    f, eta = thrust_direction(mu, np.array([0.3, -1.0, 0.0]), tilt_max=tilt_max)
    b = euler_to_rot(eta)[:, :, 2]
    tilt = np.arccos(b[:, 2])
    np.testing.assert_allclose(tilt[:2], tilt_max, atol=1e-12)
    # horizontal heading unchanged
    for i in range(2):
        np.testing.assert_allclose(
            b[i, :2] / np.linalg.norm(b[i, :2]), mu[i, :2] / np.linalg.norm(mu[i, :2])
        )
    # thrust is the projection μ·b, and the vertical thrust is at least what was asked
    np.testing.assert_allclose(f[:2], np.sum(mu[:2] * b[:2], axis=1))
    assert np.all(f[:2] * b[:2, 2] >= mu[:2, 2])
    # inside the limit: untouched
    np.testing.assert_allclose(f[2], np.linalg.norm(mu[2]))


def test_mu_z_nonpositive() -> None:
    tilt_max = np.deg2rad(35.0)
    mu = np.array([[0.0, 0.0, -5.0], [0.0, 0.0, 0.0], [3.0, 0.0, -1.0], [3.0, 0.0, -10.0]])
    f, eta = thrust_direction(mu, np.zeros(4), tilt_max=tilt_max)
    # straight down or zero: level, no thrust
    np.testing.assert_allclose(f[:2], 0.0)
    np.testing.assert_allclose(eta[:2], 0.0)
    # with a horizontal part: tilted to the limit towards it, thrust the (non-negative) projection
    np.testing.assert_allclose(eta[2:, 1], tilt_max)
    np.testing.assert_allclose(f[2], 3.0 * np.sin(tilt_max) - np.cos(tilt_max))
    assert f[3] == 0.0
    # without a tilt limit the answer is still defined (no NaN)
    f2, eta2 = thrust_direction(mu, np.zeros(4))
    assert np.all(np.isfinite(f2)) and np.all(np.isfinite(eta2))
    np.testing.assert_allclose(f2[:2], 0.0)


def test_thrust_clamp() -> None:
    mu = np.array([[0.0, 3.0, 30.0], [0.0, 0.0, 5.0]])
    f, eta = thrust_direction(mu, np.zeros(2), f_max=np.array([20.0, 20.0]))
    np.testing.assert_allclose(f, [20.0, 5.0])
    # direction kept while the magnitude is clamped
    np.testing.assert_allclose(thrust_vector(f, eta)[0], mu[0] * 20.0 / np.linalg.norm(mu[0]))
