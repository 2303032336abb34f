"""The vehicle-model interface the SITL flies, and a small stand-alone implementation.

:class:`VehicleModel` is all the SITL needs of a physics world: step n vehicles with held thrust
and torque commands, report their true state, their IMU and their mocap poses. :class:`RigidQuads`
is a cheap vectorised rigid-body model (no cable, flat ground) so that the MAVLink side can be built
and tested on its own; :class:`CoreWorldModel` adapts the project's physics world
(:class:`groundstation.core.physics.world.World` with its sensor suite) to the same interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from groundstation.core.frames import E3, GRAVITY, quat_integrate, quat_to_rot
from groundstation.core.vehicle import TeamParams

Array = NDArray[np.float64]


@dataclass
class Readings:
    """What the flight controllers' sensors read at time ``t``."""

    t: float
    gyro: Array
    """(n, 3) rad/s, body FLU"""
    accel: Array
    """(n, 3) m/s², specific force, body FLU"""
    euler: Array
    """(n, 3) the AHRS attitude (φ, θ, ψ)"""
    mocap: MocapFrame | None


@dataclass
class MocapFrame:
    """Mocap poses of all vehicles as published at time ``t`` (world ENU, body FLU)."""

    t: float
    pos: Array
    """(n, 3) m"""
    quat: Array
    """(n, 4) (w, x, y, z) body → world"""
    valid: NDArray[np.bool_]
    """(n,) False where the sample dropped out"""
    payload_pos: Array | None = None
    """(p, 3) m, NaN where not seen"""


class VehicleModel(Protocol):
    """n vehicles stepped together at a fixed physics rate."""

    params: TeamParams
    dt: float
    """Physics step, s."""

    @property
    def t(self) -> float:
        """Simulated time, s."""

    def step(self, thrust: Array, torque: Array, steps: int) -> None:
        """Hold thrust (n,) N and body torque (n, 3) N·m for ``steps`` physics steps."""

    def poll(self) -> Readings:
        """Sensors now (the mocap frame delivered now, if any)."""

    def pos(self) -> Array:
        """(n, 3) true positions, m (for tests and benches)."""

    def quat(self) -> Array:
        """(n, 4) true attitudes."""


class RigidQuads:
    """n independent quadcopter rigid bodies over flat ground at z = 0.

    First-order motor lag on thrust and torque, quadratic drag, ground contact that stops a vehicle
    whose thrust is below its weight. Mocap at ``mocap_hz`` with Gaussian noise ``mocap_noise`` m.
    """

    def __init__(
        self,
        params: TeamParams,
        pos0: Array,
        dt: float = 0.001,
        mocap_hz: float = 100.0,
        mocap_noise: float = 0.0005,
        imu_noise: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.params = params
        n = params.n
        self.dt = dt
        self._t = 0.0
        self._pos = np.array(pos0, dtype=float).reshape(n, 3)
        self._vel = np.zeros((n, 3))
        self._q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        self._w = np.zeros((n, 3))
        self._f = np.zeros(n)
        self._tau = np.zeros((n, 3))
        self._acc = np.zeros((n, 3))
        self._J = params.inertia
        self._rng = np.random.default_rng(seed)
        self._mocap_period = 1.0 / mocap_hz
        self._next_mocap = 0.0
        self.mocap_noise = mocap_noise
        self.imu_noise = imu_noise
        self.mocap_dropout = np.zeros(n, dtype=bool)
        """Set rows True to drop those vehicles' mocap samples."""

    def step(self, thrust: Array, torque: Array, steps: int) -> None:
        p = self.params
        dt = self.dt
        a_m = dt / np.maximum(p.motor_tau, dt)
        f_cmd = np.clip(thrust, 0.0, p.f_max)
        tau_cmd = np.clip(torque, -p.tau_max, p.tau_max)
        m = p.mass[:, None]
        kd = 0.5 * p.air_density * p.drag_area[:, None]
        J = self._J
        for _ in range(steps):
            self._f += a_m * (f_cmd - self._f)
            self._tau += a_m[:, None] * (tau_cmd - self._tau)
            R = quat_to_rot(self._q)
            speed = np.linalg.norm(self._vel, axis=1, keepdims=True)
            acc = self._f[:, None] * R[:, :, 2] / m - GRAVITY * E3 - kd * speed * self._vel / m
            w = self._w
            wdot = (self._tau - np.cross(w, J * w)) / J
            self._vel += acc * dt
            self._pos += self._vel * dt
            self._w = w + wdot * dt
            self._q = quat_integrate(self._q, self._w, dt)
            ground = self._pos[:, 2] <= 0.0
            if ground.any():
                self._pos[ground, 2] = 0.0
                down = ground & (self._vel[:, 2] < 0.0)
                self._vel[down] = 0.0
                acc[down] = 0.0
                resting = ground & (self._f < p.mass * GRAVITY)
                if resting.any():
                    self._w[resting] = 0.0
                    # on its feet: levelled, yaw kept
                    qr = self._q[resting]
                    yaw = np.arctan2(
                        2 * (qr[:, 0] * qr[:, 3] + qr[:, 1] * qr[:, 2]),
                        1 - 2 * (qr[:, 2] ** 2 + qr[:, 3] ** 2),
                    )
                    self._q[resting] = np.stack(
                        [np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1
                    )
                    self._vel[resting] = 0.0
                    acc[resting] = 0.0
            self._acc = acc
            self._t += dt

    @property
    def t(self) -> float:
        return self._t

    def poll(self) -> Readings:
        gyro, accel = self.imu()
        from groundstation.core.frames import quat_to_euler

        return Readings(self._t, gyro, accel, quat_to_euler(self._q), self.mocap())

    def pos(self) -> Array:
        return self._pos.copy()

    def vel(self) -> Array:
        return self._vel.copy()

    def quat(self) -> Array:
        return self._q.copy()

    def imu(self) -> tuple[Array, Array]:
        R = quat_to_rot(self._q)
        sf = np.einsum("nji,nj->ni", R, self._acc + GRAVITY * E3)
        gyro = self._w.copy()
        if self.imu_noise > 0:
            sf += self._rng.normal(0, self.imu_noise, sf.shape)
            gyro += self._rng.normal(0, self.imu_noise * 0.01, gyro.shape)
        return gyro, sf

    def mocap(self) -> MocapFrame | None:
        if self._t + 1e-9 < self._next_mocap:
            return None
        self._next_mocap = max(self._next_mocap + self._mocap_period, self._t)
        noise = self._rng.normal(0.0, self.mocap_noise, self._pos.shape)
        return MocapFrame(self._t, self._pos + noise, self._q.copy(), ~self.mocap_dropout)


class CoreWorldModel:
    """The project's physics world and sensor suite behind :class:`VehicleModel`."""

    def __init__(
        self,
        params: TeamParams,
        drone_pos: Array,
        env=None,
        wind=None,
        sensors=None,
        yaw: Array | None = None,
        dt: float = 0.001,
        seed: int = 0,
    ) -> None:
        from groundstation.core.physics.sensors import SensorSuite
        from groundstation.core.physics.world import World

        self.params = params
        self.dt = dt
        self.world = World(params, env, wind, dt=dt, seed=seed)
        self.world.reset(drone_pos, yaw=yaw)
        self.sensors = SensorSuite(self.world, sensors, seed=seed)
        self.mocap_dropout = np.zeros(params.n, dtype=bool)
        """Set rows True to hide those vehicles from mocap (tests: external navigation stops)."""

    @property
    def t(self) -> float:
        return float(self.world.t)

    def step(self, thrust: Array, torque: Array, steps: int) -> None:
        self.world.step(thrust, torque, steps)

    def poll(self) -> Readings:
        r = self.sensors.poll()
        frame = None
        if r.mocap is not None:
            m = r.mocap
            frame = MocapFrame(
                m.t, m.drone_pos, m.drone_quat, m.drone_valid & ~self.mocap_dropout, m.payload_pos
            )
        return Readings(r.t, r.imu.gyro, r.imu.accel, r.ahrs_euler, frame)

    def pos(self) -> Array:
        return np.array(self.world.drone_pos)

    def quat(self) -> Array:
        return np.array(self.world.drone_quat)
