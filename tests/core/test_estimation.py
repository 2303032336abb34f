"""NavEstimator against an analytic trajectory with simulated IMU, AHRS and delayed, lossy mocap."""

import numpy as np
import pytest

from groundstation.core.estimation import NavEstimator
from groundstation.core.frames import euler_to_quat
from groundstation.core.physics.sensors import (
    Ahrs,
    AhrsConfig,
    Imu,
    ImuConfig,
    Mocap,
    MocapConfig,
)

N = 3
W = 1.3  # rad/s


def truth(t: float):
    k = np.arange(N)[:, None]
    ph = W * t + k
    pos = np.concatenate([np.sin(ph), np.cos(ph), 1.0 + 0.2 * np.sin(2 * ph)], axis=1)
    vel = np.concatenate([W * np.cos(ph), -W * np.sin(ph), 0.4 * W * np.cos(2 * ph)], axis=1)
    acc = np.concatenate(
        [-(W**2) * np.sin(ph), -(W**2) * np.cos(ph), -0.8 * W**2 * np.sin(2 * ph)], axis=1
    )
    eta = np.concatenate([0.1 * np.sin(ph), 0.1 * np.cos(ph), 0.3 * t + 0 * ph], axis=1)
    # body rates for these Euler rates (ω = Ψ(η) η̇, eq. 7)
    from groundstation.core.frames import euler_rate_matrix

    eta_dot = np.concatenate([0.1 * W * np.cos(ph), -0.1 * W * np.sin(ph), 0.3 + 0 * ph], axis=1)
    omega = np.einsum("nij,nj->ni", euler_rate_matrix(eta), eta_dot)
    return pos, vel, acc, eta, omega


def run(duration=6.0, dropout=0.1, blackout=(3.0, 3.5), latency=0.012, seed=0, dt=0.002):
    imu = Imu(ImuConfig(), N, seed=seed)
    ahrs = Ahrs(AhrsConfig(offset=0.0, yaw_offset=0.0), N, seed=seed + 1)
    mocap = Mocap(MocapConfig(latency=latency, dropout_prob=dropout), N, seed=seed + 2)
    pos, vel, _, eta, _ = truth(0.0)
    est = NavEstimator(N)
    est.reset(pos + 0.03, yaw=eta[:, 2] + 0.05)
    log = []
    for k in range(1, int(duration / dt) + 1):
        t = k * dt
        pos, vel, acc, eta, omega = truth(t)
        q = euler_to_quat(eta)
        s = imu.sample(dt, acc, q, omega)
        est.predict(dt, s.accel, s.gyro, ahrs.sample(q))
        m = mocap.update(t, pos, q)
        if m is not None and not (blackout[0] <= m.t <= blackout[1]):
            est.update(m)
        nav = est.nav()
        log.append((t, nav.pos - pos, nav.vel - vel, nav.acc - acc, nav.euler[:, 2] - eta[:, 2]))
    return log, imu, est


def test_converges_and_stays_bounded_with_latency_noise_and_dropouts():
    log, _, _ = run()
    t = np.array([r[0] for r in log])
    ep = np.array([r[1] for r in log])
    ev = np.array([r[2] for r in log])
    ey = np.array([r[4] for r in log])
    settled = (t > 2.0) & (t < 3.0) | (t > 4.0)
    assert np.abs(ep[settled]).max() < 0.005  # < 5 mm with 0.5 mm noise, 12 ms latency
    assert np.sqrt(np.mean(ev[settled] ** 2)) < 0.03
    assert np.abs(ey[t > 3.0]).max() < 0.01
    # the accelerometer bias (world axes ≈ body axes here: small tilt, slow yaw) is learned
    assert np.abs(ep[t < 0.01]).max() > 0.02  # it did start off
    # during a 0.5 s total mocap blackout it coasts on the IMU: bounded drift, then recovers
    black = (t > 3.0) & (t < 3.5 + 0.02)
    assert np.abs(ep[black]).max() < 0.05
    assert np.abs(ep[(t > 4.0)]).max() < 0.005


def test_latency_compensation_matters():
    """Without the buffered state, 40 ms-old fixes would bias the estimate by v·40 ms ≈ 5 cm."""
    log, _, _ = run(duration=2.5, dropout=0.0, latency=0.04)
    ep = np.array([r[1] for r in log[750:]])
    # |v| ≈ 1.3 m/s: a lag of 40 ms uncompensated would be a 5 cm error
    assert np.sqrt(np.mean(ep**2)) < 0.004


def test_nav_state_shapes_and_acc_is_world_kinematic():
    log, _, est = run(duration=1.5)
    nav = est.nav()
    for a in (nav.pos, nav.vel, nav.acc, nav.euler, nav.omega):
        assert a.shape == (N, 3)
    ea = np.array([r[3] for r in log[300:]])
    # IMU noise 0.05 m/s² white plus the bias residual
    assert np.sqrt(np.mean(ea**2)) == pytest.approx(0.05, abs=0.04)
