"""The float hot path of the companion equals the numpy reference (conversions and force loop)."""

import math

import numpy as np
import pytest

from groundstation.companion.control import (
    FcState,
    ForceLoop,
    ReferenceForceLoop,
    acc_from_highres_imu,
    acc_from_highres_imu_f,
    attitude_from_mavlink,
    attitude_from_mavlink_f,
    attitude_target_quat,
    attitude_target_quat_f,
    pos_vel_from_local_ned,
    pos_vel_from_local_ned_f,
)


def _ang_close(a, b, tol=1e-9):
    d = (np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi
    return np.all(np.abs(d) < tol)


def test_float_conversions_match_numpy():
    rng = np.random.default_rng(1)
    for _ in range(500):
        roll, yaw = rng.uniform(-math.pi, math.pi, 2)
        pitch = rng.uniform(-1.5, 1.5)
        w = rng.normal(size=3)
        eta, om = attitude_from_mavlink(roll, pitch, yaw, *w)
        eta_f, om_f = attitude_from_mavlink_f(roll, pitch, yaw, *w)
        assert _ang_close(eta, eta_f) and np.allclose(om, om_f, atol=1e-12)
        sf = rng.normal(size=3) * 5
        assert np.allclose(acc_from_highres_imu(*sf, eta), acc_from_highres_imu_f(*sf, eta_f))
        q = attitude_target_quat(eta)
        q_f = attitude_target_quat_f(*eta_f)
        assert np.allclose(q, q_f, atol=1e-9) or np.allclose(q, -np.asarray(q_f), atol=1e-9)
        x = rng.normal(size=6)
        p, v = pos_vel_from_local_ned(*x)
        p_f, v_f = pos_vel_from_local_ned_f(*x)
        assert np.allclose(p, p_f) and np.allclose(v, v_f)
    # yaw wrap: out-of-range yaw_d gives the same quaternion as the reference
    for yaw in (4.0, -4.0, 7.5, math.pi, -math.pi):
        eta = np.array([0.1, -0.2, yaw])
        q, q_f = attitude_target_quat(eta), attitude_target_quat_f(*eta)
        assert np.allclose(q, q_f, atol=1e-9) or np.allclose(q, -np.asarray(q_f), atol=1e-9)


def test_float_force_loop_matches_reference():
    rng = np.random.default_rng(2)
    fast, ref = ForceLoop(), ReferenceForceLoop()
    pos, vel, eta = np.array([0.0, 0.0, 1.8]), np.zeros(3), np.zeros(3)
    t = 0.0
    for k in range(3000):
        if k % 3 != 2:  # some steps without a new sample (the loop reuses the last one)
            t += 0.0025
            vel = vel + rng.normal(size=3) * 0.05
            pos = pos + vel * 0.0025
            eta = np.array([*rng.normal(size=2) * 0.2, rng.uniform(-3, 3)])
        if k == 2000:
            t = 0.5  # flight-controller restart: clock goes back
        st = FcState(pos.copy(), vel.copy(), eta.copy(), np.zeros(3), np.zeros(3), t, 0.0)
        st_f = FcState(tuple(pos), tuple(vel), tuple(eta), (0.0,) * 3, (0.0,) * 3, t, 0.0)
        pd = rng.normal(size=3) * (3.0 if k % 97 == 0 else 0.2) + [0, 0, 1.8]  # some saturate
        vd, ad = rng.normal(size=3) * 0.3, rng.normal(size=3) * 0.3
        yaw = rng.uniform(-4, 4)
        a = ref.step(st, pd, vd, ad, yaw)
        b = fast.step(st_f, tuple(pd), tuple(vd), tuple(ad), yaw)
        assert b.thrust == pytest.approx(a.thrust, abs=1e-9)
        assert b.thrust_norm == pytest.approx(a.thrust_norm, abs=1e-9)
        assert np.allclose(b.euler, a.euler, atol=1e-9)
        assert np.allclose(b.q_ned, a.q_ned, atol=1e-9) or np.allclose(
            b.q_ned, -np.asarray(a.q_ned)
        )
        assert np.allclose(fast.D_hat, ref.D_hat, atol=1e-8)
    st = FcState(tuple(pos), tuple(vel), tuple(eta), (0.0,) * 3, (0.0,) * 3, t, 0.0)
    fast.reset(st, thrust=9.0)
    ref.reset(st, thrust=9.0)
    assert np.allclose(fast.D_hat, ref.D_hat)
