"""The companion's force loop on one drone, and the MAVLink ↔ world conversions at its boundary.

State in (NED/FRD, MAVLink) → :class:`~groundstation.core.control.types.NavState` (ENU/FLU):

- LOCAL_POSITION_NED x, y, z, vx, vy, vz → pos, vel via ``ned_to_enu``;
- ATTITUDE roll, pitch, yaw (FRD in NED) → η via ``euler_ned_to_enu``; rates (p, q, r)_FRD →
  ω_FLU = (p, −q, −r);
- HIGHRES_IMU xacc, yacc, zacc (specific force, FRD) → FLU (x, −y, −z) → a = R(η) f_FLU − g e3.

Out: :meth:`ForceLoop.step` runs eqs. (25) (observer, on each new state sample, with the flight
controller's own sample interval), (22)/(12) and (27) (tilt and thrust limits), and returns
:class:`AttitudeTarget`: the SET_ATTITUDE_TARGET quaternion (body FRD → NED, w x y z) and
``thrust_norm = f_d / f_max`` in [0, 1]. The flight controller must have GUID_OPTIONS bit 3 set
("SetAttitudeTarget interprets thrust as thrust"), so it applies ``thrust_norm · f_max`` newtons;
without that bit ArduPilot reads the field as a climb rate. ``f_max`` must match the vehicle's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.core.control.force import ForceObserver, force_control
from groundstation.core.control.gains import PaperGains
from groundstation.core.control.thrust_direction import thrust_direction
from groundstation.core.control.types import NavState
from groundstation.core.frames import (
    GRAVITY,
    euler_enu_to_ned,
    euler_ned_to_enu,
    euler_to_quat,
    euler_to_rot,
    ned_to_enu,
)
from groundstation.core.vehicle import DroneParams

TYPE_MASK_IGNORE_RATES = 0b0000_0111
"""SET_ATTITUDE_TARGET type_mask: ignore body roll/pitch/yaw rates, use quaternion and thrust."""


@dataclass
class FcState:
    """The latest flight-controller state, in world ENU / body FLU (one drone)."""

    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    omega: np.ndarray
    acc: np.ndarray
    t_fc: float
    """Flight controller's time of the position sample, s (time_boot_ms / 1000)."""
    t_rx: float
    """Local monotonic time it arrived, s."""

    def nav(self) -> NavState:
        return NavState(
            pos=self.pos[None, :],
            vel=self.vel[None, :],
            acc=self.acc[None, :],
            euler=self.euler[None, :],
            omega=self.omega[None, :],
        )


def pos_vel_from_local_ned(x, y, z, vx, vy, vz) -> tuple[np.ndarray, np.ndarray]:
    return ned_to_enu([x, y, z]), ned_to_enu([vx, vy, vz])


def attitude_from_mavlink(roll, pitch, yaw, p, q, r) -> tuple[np.ndarray, np.ndarray]:
    """ATTITUDE (FRD in NED) → η (FLU in ENU), ω_FLU."""
    return euler_ned_to_enu([roll, pitch, yaw]), np.array([p, -q, -r], dtype=float)


def acc_from_highres_imu(xacc, yacc, zacc, euler_enu: np.ndarray) -> np.ndarray:
    """Specific force (FRD, m/s²) → world kinematic acceleration ẍ (ENU)."""
    f_flu = np.array([xacc, -yacc, -zacc], dtype=float)
    return euler_to_rot(euler_enu) @ f_flu - np.array([0.0, 0.0, GRAVITY])


def attitude_target_quat(euler_enu: np.ndarray) -> np.ndarray:
    """Desired η (FLU in ENU) → SET_ATTITUDE_TARGET q (FRD in NED), (w, x, y, z)."""
    return euler_to_quat(euler_enu_to_ned(euler_enu))


@dataclass(frozen=True)
class AttitudeTarget:
    q_ned: tuple[float, float, float, float]
    thrust_norm: float
    thrust: float
    """N"""
    euler: tuple[float, float, float]
    """Desired η, ENU."""


class ForceLoop:
    """Eq. (22)/(12) + (25) + (27) for one drone."""

    def __init__(self, drone: DroneParams | None = None, gains: PaperGains | None = None) -> None:
        self.drone = drone or DroneParams()
        self.gains = gains or PaperGains()
        m = np.array([self.drone.mass])
        self._m = m
        self._k1 = np.asarray(self.gains.k1, dtype=float)
        self._k2 = np.asarray(self.gains.k2, dtype=float)
        self._tilt = float(np.deg2rad(self.gains.tilt_max_deg))
        self._fmax = np.array([self.drone.f_max])
        self.observer = ForceObserver(m, self.gains.W3, mode="velocity")
        self._last_t_fc: float | None = None
        self.D_hat = np.array([[0.0, 0.0, -self.drone.mass * GRAVITY]])
        self.thrust = self.drone.mass * GRAVITY

    def reset(self, state: FcState, thrust: float | None = None) -> None:
        """Restart the observer at D̂ = −m g e3 (call when airborne: at control start)."""
        b = euler_to_rot(state.euler)[:, 2]
        f0 = self.drone.mass * GRAVITY if thrust is None else thrust
        self.observer.reset(state.vel[None, :], b[None, :], thrust=np.array([f0]))
        self.D_hat = self.observer.D_hat.copy()
        self._last_t_fc = state.t_fc

    def step(self, state: FcState, pos_d, vel_d, acc_d, yaw_d: float) -> AttitudeTarget:
        if self._last_t_fc is None:
            self.reset(state)
        dt_fc = state.t_fc - (self._last_t_fc or state.t_fc)
        if dt_fc > 0.0:  # a new sample: integrate the interval it closes
            b = euler_to_rot(state.euler)[:, 2]
            self.D_hat = self.observer.update(dt_fc, state.vel[None, :], b[None, :]).copy()
            self._last_t_fc = state.t_fc
        elif dt_fc < 0.0:  # the flight controller's clock went back: it restarted
            self.reset(state)
        mu = force_control(
            self._m,
            self._k1,
            self._k2,
            state.pos[None, :],
            state.vel[None, :],
            np.asarray(pos_d, dtype=float)[None, :],
            np.asarray(vel_d, dtype=float)[None, :],
            np.asarray(acc_d, dtype=float)[None, :],
            self.D_hat,
        )
        f_d, eta_d = thrust_direction(mu, np.array([yaw_d]), self._fmax, self._tilt)
        self.observer.record_thrust(f_d)
        f = float(f_d[0])
        self.thrust = f
        q = attitude_target_quat(eta_d[0])
        return AttitudeTarget(
            q_ned=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            thrust_norm=min(max(f / self.drone.f_max, 0.0), 1.0),
            thrust=f,
            euler=(float(eta_d[0, 0]), float(eta_d[0, 1]), float(eta_d[0, 2])),
        )
