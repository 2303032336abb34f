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


def test_fast_mavlink_decode_and_encode_match_pymavlink():
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from groundstation.companion._mavfast import decode_hot, fields_of, pack_set_attitude_target

    rng = np.random.default_rng(3)
    fc = mavlink.MAVLink(None, 3, 1)
    parser = mavlink.MAVLink(None, 3, 191)
    for k in range(300):
        v = [float(x) for x in rng.normal(size=6)]
        if k % 3 == 0:
            v[3:] = [0.0, 0.0, 0.0]  # MAVLink 2 trims trailing zeros: padded back
        for msg in (
            fc.local_position_ned_encode(k, *v),
            fc.attitude_encode(k, *v),
            fc.highres_imu_encode(k * 1000, *v, *v, 0.0, 0, 0),
        ):
            data = msg.pack(fc)
            got = decode_hot(data)
            ref = parser.parse_buffer(data)[0]
            assert got is not None and got[0] == ref.get_type() and got[1] == 3
            assert got[3] == fields_of(ref)
            bad = bytearray(data)
            bad[len(data) // 2] ^= 0x10
            assert decode_hot(bytes(bad)) is None  # CRC refused: pymavlink decides
            assert decode_hot(data + data) is None  # two frames: pymavlink
    assert decode_hot(fc.heartbeat_encode(1, 2, 3, 4, 5).pack(fc)) is None
    mav = mavlink.MAVLink(None, 7, 191)
    for k in range(300):
        mav.seq = k % 256
        q = tuple(float(x) for x in rng.normal(size=4))
        thrust = 0.0 if k % 5 == 0 else float(rng.uniform())
        args = (k * 7, 7, 1, 0b111, q, (0.0, 0.0, 0.0), thrust)
        ref = mav.set_attitude_target_encode(*args[:5], *args[5], args[6]).pack(mav)
        assert pack_set_attitude_target(mav, *args) == ref
