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

Speed: this runs 400 times a second for one drone, so :class:`ForceLoop` and the boundary
conversions work on plain floats with ``math`` (a few µs); numpy on 3-vectors costs more in call
overhead than in arithmetic. :class:`ReferenceForceLoop` is the same loop on the vectorised core
(``ForceObserver``, ``force_control``, ``thrust_direction``); the tests hold the two equal to 1e-9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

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


Vec3 = Any
"""A 3-vector: a tuple of floats on the companion's hot path (numpy arrays also work)."""


@dataclass
class FcState:
    """The latest flight-controller state, in world ENU / body FLU (one drone)."""

    pos: Vec3
    vel: Vec3
    euler: Vec3
    omega: Vec3
    acc: Vec3
    t_fc: float
    """Flight controller's time of the position sample, s (time_boot_ms / 1000)."""
    t_rx: float
    """Local monotonic time it arrived, s."""
    time_boot_ms: int = -1
    """The position sample's time_boot_ms as sent (echoed in SET_ATTITUDE_TARGET)."""

    def nav(self) -> NavState:
        return NavState(
            pos=np.asarray(self.pos, dtype=float)[None, :],
            vel=np.asarray(self.vel, dtype=float)[None, :],
            acc=np.asarray(self.acc, dtype=float)[None, :],
            euler=np.asarray(self.euler, dtype=float)[None, :],
            omega=np.asarray(self.omega, dtype=float)[None, :],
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


# --- the same conversions on plain floats (the hot path) -----------------------------------------

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi


def _wrap(a: float) -> float:
    """To (−π, π] (``frames.wrap_angle``)."""
    if -_PI < a <= _PI:
        return a
    return _PI - (_PI - a) % _TWO_PI


def euler_swap_f(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """ZYX Euler angles FRD-in-NED ↔ FLU-in-ENU (the map is its own inverse): (φ, −θ, π/2 − ψ).

    Equal to :func:`~groundstation.core.frames.euler_ned_to_enu` / ``euler_enu_to_ned`` for
    |θ| < π/2 and angles in (−π, π] (what ``rot_to_euler`` returns), without the matrices.
    """
    return _wrap(roll), -pitch, _wrap(_HALF_PI - yaw)


def pos_vel_from_local_ned_f(x, y, z, vx, vy, vz) -> tuple[Vec3, Vec3]:
    return (y, x, -z), (vy, vx, -vz)


def attitude_from_mavlink_f(roll, pitch, yaw, p, q, r) -> tuple[Vec3, Vec3]:
    """:func:`attitude_from_mavlink` on floats → (η, ω) tuples."""
    return euler_swap_f(roll, pitch, yaw), (p, -q, -r)


def acc_from_highres_imu_f(xacc, yacc, zacc, euler_enu: Vec3) -> Vec3:
    """:func:`acc_from_highres_imu` on floats."""
    phi, th, psi = euler_enu[0], euler_enu[1], euler_enu[2]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(th), math.sin(th)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    fx, fy, fz = xacc, -yacc, -zacc
    r01, r02 = cpsi * sth * sphi - spsi * cphi, cpsi * sth * cphi + spsi * sphi
    r11, r12 = spsi * sth * sphi + cpsi * cphi, spsi * sth * cphi - cpsi * sphi
    return (
        cpsi * cth * fx + r01 * fy + r02 * fz,
        spsi * cth * fx + r11 * fy + r12 * fz,
        -sth * fx + cth * sphi * fy + cth * cphi * fz - GRAVITY,
    )


def thrust_axis_f(euler: Vec3) -> tuple[float, float, float]:
    """R(η) e3 on floats."""
    phi, th, psi = euler[0], euler[1], euler[2]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(th), math.sin(th)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return cpsi * sth * cphi + spsi * sphi, spsi * sth * cphi - cpsi * sphi, cth * cphi


def attitude_target_quat_f(
    phi: float, theta: float, yaw: float
) -> tuple[float, float, float, float]:
    """:func:`attitude_target_quat` on floats → (w, x, y, z)."""
    r, p, y = euler_swap_f(phi, theta, yaw)
    cr, sr = math.cos(0.5 * r), math.sin(0.5 * r)
    cp, sp = math.cos(0.5 * p), math.sin(0.5 * p)
    cy, sy = math.cos(0.5 * y), math.sin(0.5 * y)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def thrust_direction_f(
    mx: float, my: float, mz: float, yaw: float, f_max: float, limit: float
) -> tuple[float, float, float]:
    """Eq. (27) with limits for one drone (as ``core.control.thrust_direction``) → (f_d, φ_d, θ_d);
    ``limit`` = min(tilt_max, π/2)."""
    horiz = math.hypot(mx, my)
    norm = math.sqrt(mx * mx + my * my + mz * mz)
    if math.atan2(horiz, mz) > limit or mz <= 0.0 or norm == 0.0:
        if horiz > 0.0:
            t_lim = min(limit, _HALF_PI - 1e-9)
            st = math.sin(t_lim)
            b0, b1, b2 = st * mx / horiz, st * my / horiz, math.cos(t_lim)
        else:
            b0, b1, b2 = 0.0, 0.0, 1.0
    else:
        b0, b1, b2 = mx / norm, my / norm, mz / norm
    f = min(max(mx * b0 + my * b1 + mz * b2, 0.0), f_max)
    c, s = math.cos(yaw), math.sin(yaw)
    bx = c * b0 + s * b1
    by = -s * b0 + c * b1
    return f, math.atan2(-by, math.hypot(bx, b2)), math.atan2(bx, b2)


@dataclass(frozen=True)
class AttitudeTarget:
    q_ned: tuple[float, float, float, float]
    thrust_norm: float
    thrust: float
    """N"""
    euler: tuple[float, float, float]
    """Desired η, ENU."""


class ForceLoop:
    """Eq. (22)/(12) + (25) + (27) for one drone, on floats (see :class:`ReferenceForceLoop`).

    The observer is ``ForceObserver(mode="velocity")`` without motor lag: each new sample closes
    the interval dt_fc: D̂ ← a D̂ + (1 − a)(m Δv/Δt − f̄ (b_prev + b)/2), a = exp(−W3 dt_fc).
    """

    def __init__(self, drone: DroneParams | None = None, gains: PaperGains | None = None) -> None:
        self.drone = drone or DroneParams()
        self.gains = gains or PaperGains()
        self._mass = m = float(self.drone.mass)
        k1 = np.broadcast_to(np.asarray(self.gains.k1, dtype=float), (3,))
        k2 = np.broadcast_to(np.asarray(self.gains.k2, dtype=float), (3,))
        self._kp = tuple(m * (1.0 + float(a) * float(b)) for a, b in zip(k1, k2, strict=True))
        self._kd = tuple(m * (float(a) + float(b)) for a, b in zip(k1, k2, strict=True))
        self._limit = min(float(np.deg2rad(self.gains.tilt_max_deg)), _HALF_PI)
        self._fmax = float(self.drone.f_max)
        self._w3 = float(self.gains.W3)
        if self._w3 <= 0.0:
            raise ValueError(f"W3 must be positive, got {self._w3}")
        self._last_t_fc: float | None = None
        self._d = (0.0, 0.0, -m * GRAVITY)
        self._v_prev: Vec3 = (0.0, 0.0, 0.0)
        self._b_prev: Vec3 = (0.0, 0.0, 1.0)
        self._f_cmd = m * GRAVITY
        self.thrust = m * GRAVITY

    @property
    def D_hat(self) -> np.ndarray:
        """D̂, N, shape (1, 3)."""
        return np.array([self._d])

    @property
    def d_hat(self) -> tuple[float, float, float]:
        return self._d  # type: ignore[return-value]

    def reset(self, state: FcState, thrust: float | None = None) -> None:
        """Restart the observer at D̂ = −m g e3 (call when airborne: at control start)."""
        m = self._mass
        self._d = (0.0, 0.0, -m * GRAVITY)
        self._f_cmd = m * GRAVITY if thrust is None else float(thrust)
        v = state.vel
        self._v_prev = (float(v[0]), float(v[1]), float(v[2]))
        self._b_prev = thrust_axis_f(state.euler)
        self._last_t_fc = state.t_fc

    def step(self, state: FcState, pos_d, vel_d, acc_d, yaw_d: float) -> AttitudeTarget:
        if self._last_t_fc is None:
            self.reset(state)
        dt = state.t_fc - (self._last_t_fc or state.t_fc)
        v = state.vel
        vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
        if dt > 0.0:  # a new sample: integrate the interval it closes
            b0, b1, b2 = thrust_axis_f(state.euler)
            bp, vp, m = self._b_prev, self._v_prev, self._mass
            hf = 0.5 * self._f_cmd
            a = math.exp(-self._w3 * dt)
            c = 1.0 - a
            d0, d1, d2 = self._d
            self._d = (
                a * d0 + c * (m * (vx - vp[0]) / dt - hf * (bp[0] + b0)),
                a * d1 + c * (m * (vy - vp[1]) / dt - hf * (bp[1] + b1)),
                a * d2 + c * (m * (vz - vp[2]) / dt - hf * (bp[2] + b2)),
            )
            self._v_prev = (vx, vy, vz)
            self._b_prev = (b0, b1, b2)
            self._last_t_fc = state.t_fc
        elif dt < 0.0:  # the flight controller's clock went back: it restarted
            self.reset(state)
        p, d, kp, kd = state.pos, self._d, self._kp, self._kd
        m = self._mass
        mx = kp[0] * (pos_d[0] - p[0]) + kd[0] * (vel_d[0] - vx) + m * acc_d[0] - d[0]
        my = kp[1] * (pos_d[1] - p[1]) + kd[1] * (vel_d[1] - vy) + m * acc_d[1] - d[1]
        mz = kp[2] * (pos_d[2] - p[2]) + kd[2] * (vel_d[2] - vz) + m * acc_d[2] - d[2]
        yaw = float(yaw_d)
        f, phi, theta = thrust_direction_f(
            float(mx), float(my), float(mz), yaw, self._fmax, self._limit
        )
        self._f_cmd = f
        self.thrust = f
        return AttitudeTarget(
            q_ned=attitude_target_quat_f(phi, theta, yaw),
            thrust_norm=min(max(f / self._fmax, 0.0), 1.0),
            thrust=f,
            euler=(phi, theta, yaw),
        )


class ReferenceForceLoop:
    """:class:`ForceLoop` on the vectorised core (numpy): the reference the tests compare with."""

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
        self.observer.reset(
            np.asarray(state.vel, dtype=float)[None, :], b[None, :], thrust=np.array([f0])
        )
        self.D_hat = self.observer.D_hat.copy()
        self._last_t_fc = state.t_fc

    def step(self, state: FcState, pos_d, vel_d, acc_d, yaw_d: float) -> AttitudeTarget:
        if self._last_t_fc is None:
            self.reset(state)
        dt_fc = state.t_fc - (self._last_t_fc or state.t_fc)
        if dt_fc > 0.0:  # a new sample: integrate the interval it closes
            b = euler_to_rot(state.euler)[:, 2]
            self.D_hat = self.observer.update(
                dt_fc, np.asarray(state.vel, dtype=float)[None, :], b[None, :]
            ).copy()
            self._last_t_fc = state.t_fc
        elif dt_fc < 0.0:  # the flight controller's clock went back: it restarted
            self.reset(state)
        mu = force_control(
            self._m,
            self._k1,
            self._k2,
            np.asarray(state.pos, dtype=float)[None, :],
            np.asarray(state.vel, dtype=float)[None, :],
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
