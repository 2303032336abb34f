"""What each drone's flight controller knows: the world's sensors run through the estimator.

``TeamNavigation`` samples the mocap (with its noise, latency and dropouts), the IMU and the AHRS of
the world and fuses them with :class:`groundstation.core.estimation.NavEstimator` into the
:class:`NavState` the controllers consume. With ``perfect=True`` it hands over the world's truth
(a diagnostic, to separate estimation error from control error).

Speed (the fast-time evaluator calls ``update`` at 400 Hz): the IMU/AHRS read-out of
:meth:`SensorSuite.poll` and :meth:`NavEstimator.predict` run as one compiled call
(:func:`_imu_predict`, which calls the two modules' own kernels, so the maths is theirs), with
the same random-number draws in the same order; the mocap path is the modules' own
(``Mocap.update``, ``NavEstimator.update``). ``fused=False`` runs the modular reference path
(``SensorSuite.poll`` → ``predict`` → ``update``); tests/evaluate/test_estimator_fast.py checks
both give the same NavState to rounding.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from groundstation.core.control.types import NavState
from groundstation.core.estimation import _predict_kernel
from groundstation.core.physics.sensors import (
    SensorSuite,
    _imu_ahrs_kernel,
)
from groundstation.core.physics.world import World


@njit(cache=True)
def _imu_predict(
    X, r, sq, gn, an, gw, aw, ahn, gb, ab, off, gyro, accel, eta,
    x, P, yaw, dt, qa, qb, acc, euler, omega, bt, bx, bP, byaw, head, t_new, trig,
):  # fmt: skip
    """SensorSuite.poll's IMU/AHRS kernel, then NavEstimator.predict's kernel, in one call."""
    _imu_ahrs_kernel(X, r, sq, gn, an, gw, aw, ahn, gb, ab, off, gyro, accel, eta)
    _predict_kernel(x, P, yaw, eta, gyro, accel, dt, qa, qb, acc, euler, bt, bx, bP, byaw, head,
                    t_new, trig, 0)  # fmt: skip
    omega[:] = gyro


def buffer_slots(latency: float, update_hz: float) -> int:
    """Predictions the estimator keeps: the mocap latency and 20 ms to spare at ``update_hz``
    predictions a second, + 4. The fix then always finds its slot, and a batched world's buffer
    stays small (16 slots at 400 Hz with 10 ms latency: 14 MB for 3000 drones, where one slot
    per 1 kHz physics step gave 34 slots, 30 MB)."""
    return int(np.ceil((latency + 0.02) * update_hz)) + 4


class TeamNavigation:
    """Sensors + estimator for every drone of a world; ``update(t)`` → NavState."""

    def __init__(
        self,
        world: World,
        mission: Any,
        seed: int = 0,
        perfect: bool = False,
        fused: bool = True,
        update_hz: float | None = None,
    ) -> None:
        """``update_hz``: the most often ``update`` will be called (the controller's fastest
        loop), which sizes the estimator's latency buffer; None: once per physics step."""
        self.world = world
        self.perfect = perfect
        self.fused = fused
        n = world.n
        base = int(mission.sensors.seed) * 1000 + int(seed) * 7919
        self.sensors = SensorSuite(world, mission.sensor_config(), seed=base)
        self._estimator: Any = None
        if not perfect:
            from groundstation.core.estimation import NavEstimator, NavEstimatorConfig

            latency = float(self.sensors.mocap.config.latency)
            slots = buffer_slots(latency, update_hz or 1.0 / world.dt)
            self._estimator = NavEstimator(n, NavEstimatorConfig(buffer=slots))
            self._estimator.reset(world.drone_pos, yaw=world.drone_euler[:, 2])
        self._gyro = np.empty((n, 3))
        self._accel = np.empty((n, 3))
        self._eta = np.empty((n, 3))
        self._consts: tuple | None = None

    def update(self, t: float) -> NavState:
        w = self.world
        if self.perfect:
            return NavState(
                pos=w.drone_pos.copy(),
                vel=w.drone_vel.copy(),
                acc=w.drone_acc.copy(),
                euler=w.drone_euler.copy(),
                omega=w.drone_omega.copy(),
            )
        est = self._estimator
        dt = t - est.t
        if self.fused:
            return self._update_fused(t, max(dt, 0.0))
        r = self.sensors.poll()
        est.predict(max(dt, 0.0), r.imu.accel, r.imu.gyro, r.ahrs_euler)
        if r.mocap is not None:
            est.update(r.mocap)
        return est.nav()

    def _update_fused(self, t: float, dt: float) -> NavState:
        """``update`` with the IMU/AHRS poll and the prediction in one kernel call (same draws,
        same arithmetic as the modular path; see the module docstring)."""
        su, est, w = self.sensors, self._estimator, self.world
        if self._consts is None:
            ic, ac, c = su.imu.config, su.ahrs.config, est.config
            self._consts = (
                ic.gyro_noise, ic.accel_noise, ic.gyro_bias_walk, ic.accel_bias_walk, ac.noise,
                c.accel_noise**2, c.bias_walk**2, c.buffer,
            )  # fmt: skip
        gn, an, gw, aw, ahn, qa, qb, nbuf = self._consts
        # --- SensorSuite.poll, IMU/AHRS part (same bookkeeping) ---
        ts = w.t
        last = su._last_t
        dts = w.dt if last is None else ts - last
        su._last_t = ts
        r = su.next_normals()
        # --- NavEstimator.predict (same bookkeeping) ---
        head = est._head = (est._head + 1) % nbuf
        t_new = est.t = est.t + dt
        X = w._X
        _imu_predict(
            X, r, math.sqrt(max(dts, 0.0)), gn, an, gw, aw, ahn, su.imu.gyro_bias,
            su.imu.accel_bias, su.ahrs.offset, self._gyro, self._accel, self._eta,
            est.x, est.P, est.yaw, dt, qa, qb, est.acc, est.euler, est.omega,
            est._bt, est._bx, est._bP, est._byaw, head, t_new, est.trig,
        )  # fmt: skip
        # --- mocap: the modules' own path ---
        mo = su.mocap
        q = mo._queue
        # Mocap.update changes nothing unless a sample is due or the oldest queued one arrives
        if ts + 1e-9 >= mo._next or (q and q[0].t_delivered <= ts + 1e-9):
            mc = mo.update(ts, X[:, 0:3], X[:, 6:10], w._Y[:, 0:3])
            if mc is not None:
                est.update(mc)
        return est.nav()


__all__ = ["TeamNavigation", "buffer_slots"]
