"""The flight controllers' navigation estimate (NavBank): accelerometer bias and mocap delay."""

from __future__ import annotations

import numpy as np

from groundstation.core.frames import E3, GRAVITY
from groundstation.sitl.estimator import NavBank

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
