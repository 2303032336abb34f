"""The flight controllers' own navigation estimates, vectorised over all vehicles.

Each row is one flight controller's "EKF": position and velocity propagated with its IMU
(specific force rotated by the attitude, minus gravity) and corrected by external navigation
samples with a complementary observer: position and velocity at bandwidth ``omega`` plus a slow
accelerometer-bias state (world axes, bandwidth ``bias_omega``), the poles at
(s + omega)²(s + bias_omega). Without the bias state a constant acceleration error b (the IMU's
accelerometer bias, σ 0.05 m/s², and g times the AHRS's level offset, σ 0.005 rad) leaves the
velocity estimate biased by 2b/omega at rest, which the force loop's velocity gain turns into a
steady position offset of ~ (k1 + k2)/(1 + k1 k2) · 2b/omega (about 1-2 cm with the paper's
gains): ArduPilot's EKF3 estimates these biases too. Roll, pitch and body
rates come from the IMU (the AHRS itself is not simulated: the attitude is the model's AHRS); yaw is
corrected towards external navigation yaw when it is given. Without external navigation the
position dead-reckons and :meth:`NavBank.nav_age` grows, which the flight controller's EKF
failsafe watches.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from groundstation.core.control.types import NavState
from groundstation.core.frames import (
    E3,
    GRAVITY,
    body_rates_to_euler_rates,
    euler_to_rot,
    wrap_angle,
)

Array = NDArray[np.float64]

HISTORY = 64
"""Predictions remembered for delayed external navigation (64 at 200 Hz: 0.32 s)."""


class NavBank:
    """n navigation estimates."""

    def __init__(
        self, n: int, omega: float = 8.0, yaw_tau: float = 0.2, bias_omega: float = 1.0
    ) -> None:
        self.n = n
        self.omega = omega
        self.bias_omega = bias_omega
        self.bias = np.zeros((n, 3))
        """Estimated acceleration bias, world ENU, m/s² (subtracted from R f − g e3)."""
        self.yaw_tau = yaw_tau
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.acc = np.zeros((n, 3))
        self.euler = np.zeros((n, 3))
        self.omega_body = np.zeros((n, 3))
        self.gyro = np.zeros((n, 3))
        self.accel = np.tile(GRAVITY * E3, (n, 1))
        self.last_nav = np.full(n, -np.inf)
        self.nav_count = np.zeros(n, dtype=np.int64)
        self.initialised = np.zeros(n, dtype=bool)
        self.t = 0.0
        # the predicted displacement, accumulated, at the last HISTORY prediction times: a sample
        # measured ``delay`` s ago is compared with the estimate then, p̂(now) − (Σ(now) − Σ(then))
        self._hist_t = np.full(HISTORY, -np.inf)
        self._hist_disp = np.zeros((HISTORY, n, 3))
        self._disp = np.zeros((n, 3))
        self._hist_k = 0

    def predict(self, t: float, gyro: Array, accel: Array, euler: Array) -> None:
        """Propagate every row to time ``t`` with IMU data and the AHRS attitude ``euler``."""
        dt = t - self.t
        self.t = t
        self.gyro = gyro
        self.accel = accel
        yaw = self.euler[:, 2] + body_rates_to_euler_rates(self.euler, gyro)[:, 2] * max(dt, 0.0)
        self.euler = np.array(euler, dtype=float)
        # yaw: gyro-propagated and corrected by external yaw once that arrives; the AHRS (model)
        # heading before
        ext = self.nav_count > 0
        self.euler[ext, 2] = wrap_angle(yaw[ext])
        self.omega_body = gyro
        R = euler_to_rot(self.euler)
        self.acc = np.einsum("nij,nj->ni", R, accel) - GRAVITY * E3 - self.bias
        if dt > 0:
            step = self.vel * dt + 0.5 * self.acc * dt * dt
            self.pos += step
            self.vel += self.acc * dt
            self._disp += step
            self._hist_k = k = (self._hist_k + 1) % HISTORY
            self._hist_t[k] = t
            self._hist_disp[k] = self._disp

    def _moved_since(self, i: int, t: float) -> Array:
        """Row ``i``'s predicted displacement from time ``t`` to now (zero beyond the history)."""
        ht = self._hist_t
        older = ht <= t
        if not older.any():
            return np.zeros(3)
        k = int(np.argmax(np.where(older, ht, -np.inf)))
        return self._disp[i] - self._hist_disp[k, i]

    def correct(
        self,
        i: int,
        t: float,
        pos: Array,
        yaw: float | None = None,
        vel: Array | None = None,
        delay: float = 0.0,
    ) -> None:
        """Fuse one external navigation sample (world ENU) of row ``i`` received at time ``t`` and
        measured ``delay`` s earlier (``VISO_DELAY_MS``): its innovation is taken against the
        estimate at the time of measurement, the correction applied to the current state."""
        pos = np.asarray(pos, dtype=float)
        dtn = min(max(t - self.last_nav[i], 0.0), 0.1)
        err = pos - self.pos[i]
        if delay > 0.0:
            err = err + self._moved_since(i, t - delay)
        if not self.initialised[i] or np.linalg.norm(err) > 1.0:
            self.pos[i] = pos
            self.vel[i] = 0.0 if vel is None else vel
            self.initialised[i] = True
        else:
            # poles at (s + w)²(s + wb): gains 2w + wb, w² + 2 w wb, w² wb
            w, wb = self.omega, self.bias_omega
            self.pos[i] += (2.0 * w + wb) * dtn * err
            self.vel[i] += (w * w + 2.0 * w * wb) * dtn * err
            self.bias[i] -= w * w * wb * dtn * err
            if vel is not None:
                self.vel[i] += min(1.0, 5.0 * dtn) * (np.asarray(vel) - self.vel[i])
        if yaw is not None:
            if self.nav_count[i] == 0:
                self.euler[i, 2] = yaw
            else:
                a = min(1.0, max(dtn, 0.005) / self.yaw_tau)
                self.euler[i, 2] += a * float(wrap_angle(yaw - self.euler[i, 2]))
        self.last_nav[i] = t
        self.nav_count[i] += 1

    def correct_height(self, rows: Array, z: Array, dt: float, omega: float = 2.0) -> None:
        """Fuse a barometric height ``z`` (m, world up) into ``rows``: the EKF's fallback for
        height when external navigation is lost (slow: bandwidth ``omega``)."""
        if not rows.any():
            return
        e = z[rows] - self.pos[rows, 2]
        self.pos[rows, 2] += 2.0 * omega * dt * e
        self.vel[rows, 2] += omega * omega * dt * e

    def nav_age(self, i: int, now: float) -> float:
        return float(now - self.last_nav[i])

    def state(self) -> NavState:
        return NavState(
            pos=self.pos.copy(),
            vel=self.vel.copy(),
            acc=self.acc.copy(),
            euler=self.euler.copy(),
            omega=self.omega_body.copy(),
        )
