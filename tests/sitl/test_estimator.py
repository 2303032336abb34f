"""The flight controllers' navigation estimate (NavBank): accelerometer bias and mocap delay."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.frames import E3, GRAVITY
from groundstation.sitl.estimator import NavBank
from tests.sitl.conftest import M

RATE = 200.0
MOCAP_EVERY = 2  # 100 Hz


def _fly(
    bank: NavBank, seconds: float, accel_bias, vel, delay: float, told: float | None = None
) -> tuple[float, float]:
    """Constant true velocity ``vel`` (ENU), an accelerometer reading off by ``accel_bias``, mocap
    at 100 Hz measured ``delay`` s before it is fused, the estimator told ``told`` (default: the
    true delay). Returns the final |p̂ − p|, |v̂ − v|."""
    vel = np.asarray(vel, dtype=float)
    dt = 1.0 / RATE
    gyro = np.zeros((1, 3))
    euler = np.zeros((1, 3))
    accel = (GRAVITY * E3 + np.asarray(accel_bias, dtype=float))[None, :]
    t = 0.0
    for k in range(int(seconds * RATE)):
        t = (k + 1) * dt
        bank.predict(t, gyro, accel, euler)
        if k % MOCAP_EVERY == 0:
            bank.correct(0, t, vel * (t - delay), yaw=0.0, delay=delay if told is None else told)
    p_err = float(np.linalg.norm(bank.pos[0] - vel * t))
    v_err = float(np.linalg.norm(bank.vel[0] - vel))
    return p_err, v_err


def test_accelerometer_bias_is_estimated_at_rest() -> None:
    # 0.1 m/s² (an accelerometer bias plus g times a 5 mrad level offset): without the bias state
    # the velocity estimate settles 2 b / omega = 2.5 cm/s off, a ~1.5 cm position offset through
    # the force loop's velocity gain
    bank = NavBank(1)
    p_err, v_err = _fly(bank, 10.0, [0.07, -0.07, 0.05], np.zeros(3), 0.0)
    assert v_err < 1e-3, v_err
    assert p_err < 2e-4, p_err
    np.testing.assert_allclose(bank.bias[0], [0.07, -0.07, 0.05], atol=2e-3)


def test_delayed_mocap_does_not_lag_the_estimate() -> None:
    # 0.5 m/s with 10 ms old samples: uncompensated the estimate trails by ~5 mm
    p_lag, _ = _fly(NavBank(1), 5.0, np.zeros(3), [0.5, 0.0, 0.0], 0.010)
    assert p_lag < 5e-4, p_lag
    p_raw, _ = _fly(NavBank(1), 5.0, np.zeros(3), [0.5, 0.0, 0.0], 0.010, told=0.0)
    assert p_raw > 3e-3, p_raw


def test_jitter_correction_keeps_the_fastest_transport_and_the_lag_bound() -> None:
    """ArduPilot's JitterCorrection: the offset is the smallest local − remote seen (nothing comes
    from the future), a late sample keeps its lateness, and no sample is older than max_lag."""
    from groundstation.sitl.fc import JitterCorrection

    j = JitterCorrection(max_lag=0.5, convergence=100)
    got = [j.correct(100.0, 5.010), j.correct(100.02, 5.025), j.correct(100.04, 5.075)]
    # the first sets the offset, the second is faster and moves it down, the third arrived 30 ms
    # later than that and is placed where it was measured
    assert got == pytest.approx([5.010, 5.025, 5.045])
    assert j.correct(101.0, 7.0) == pytest.approx(6.5)  # beyond max_lag: clamped, re-anchored


def test_vision_with_transport_jitter_is_fused_at_its_timestamp() -> None:
    """A flight controller fed VISION_POSITION_ESTIMATE whose transport delay varies 0-40 ms
    while it accelerates (3 m/s² peaks): fused at arrival minus VISO_DELAY_MS the estimate is off
    by centimetres; fused at its jitter-corrected timestamp, as ArduPilot does, by millimetres."""
    from groundstation.sitl.fc import FlightController, JitterCorrection
    from groundstation.sitl.params import ParamStore

    def fly(correct: bool) -> float:
        rng = np.random.default_rng(7)
        params = ParamStore()
        params.set("VISO_TYPE", 1)
        bank = NavBank(1)
        fc = FlightController(params, bank, 0)
        fc.jitter = JitterCorrection() if correct else None
        dt, t, z, vz = 1.0 / RATE, 0.0, 0.5, 0.0
        pending, errs, wall0 = [], [], 1.7e9
        for k in range(int(6.0 * RATE)):
            az = 3.0 * np.sin(np.pi * t) if t > 1.0 else 0.0
            bank.predict(
                t, np.zeros((1, 3)), (GRAVITY * E3 + [0, 0, az])[None, :], np.zeros((1, 3))
            )
            if k % 4 == 0:  # 50 Hz, measured now, delivered 10-50 ms later
                pending.append((t + 0.01 + rng.uniform(0.0, 0.04), t, z))
            for item in [p for p in pending if p[0] <= t]:
                pending.remove(item)
                usec = int((wall0 + item[1]) * 1e6)
                msg = M.MAVLink_vision_position_estimate_message(usec, 0.0, 0.0, -item[2], 0, 0, 0)
                fc._on_vision_position(0, msg, t)
            if t > 1.5:
                errs.append(abs(bank.pos[0, 2] - z))
            z, vz, t = z + vz * dt + 0.5 * az * dt * dt, vz + az * dt, t + dt
        return max(errs)

    plain, corrected = fly(False), fly(True)
    print(
        f"max |ẑ − z|: at arrival {100 * plain:.1f} cm, at the timestamp {100 * corrected:.2f} cm"
    )
    assert plain > 0.02, plain  # the failure mode: centimetres off while accelerating
    assert corrected < 0.005, (corrected, plain)
