"""Sensor models driven by world truth: motion capture, IMU, the flight controller's AHRS.

- :class:`Mocap`: pose of every drone (position, attitude quaternion) and payload position, sampled
  at ``rate_hz`` with Gaussian noise, delivered ``latency`` s later (a delay queue), with per-body
  dropouts from a two-state (Gilbert) Markov chain: stationary loss fraction ``dropout_prob``,
  mean burst ``dropout_burst`` samples. A dropped body's entries are NaN and ``valid`` is False.
- :class:`Imu`: gyro ω + b_g + n_g and accelerometer (specific force, body)
  Rᵀ(ẍ + g e3) + b_a + n_a;
  biases start at N(0, σ_b²) and random-walk.
- :class:`Ahrs`: the autopilot's attitude estimate, modelled as truth ⊕ a constant small offset
  ⊕ white noise (the paper takes roll and pitch from the flight controller's IMU fusion).

Each sensor has its own ``np.random.Generator`` spawned from one seed. All poll-driven: call
``update``/``sample`` with the world's time; nothing reads a clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core import frames

Array = NDArray[np.float64]


def _small_rotation_quat(rotvec: Array) -> Array:
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(angle > 1e-15, rotvec / np.where(angle > 0, angle, 1.0), 0.0)
    return np.concatenate([np.cos(half), axis * np.sin(half)], axis=-1)


@dataclass(frozen=True)
class MocapConfig:
    rate_hz: float = 120.0
    pos_noise: float = 0.0005
    """Position noise σ per axis, m."""
    att_noise: float = 0.002
    """Attitude noise σ per axis (small rotation), rad."""
    latency: float = 0.010
    """Delay from sampling to delivery, s."""
    dropout_prob: float = 0.0
    """Stationary fraction of samples lost per body."""
    dropout_burst: float = 1.0
    """Mean length of a loss burst, samples (1: independent losses)."""


@dataclass(frozen=True)
class MocapSample:
    t: float
    """Time the pose was measured (the delivery time is t + latency)."""
    t_delivered: float
    drone_pos: Array  # (n, 3), NaN where not valid
    drone_quat: Array  # (n, 4)
    drone_valid: NDArray[np.bool_]  # (n,)
    payload_pos: Array  # (p, 3)
    payload_valid: NDArray[np.bool_]  # (p,)

    @property
    def drone_yaw(self) -> Array:
        q = self.drone_quat
        return np.arctan2(
            2.0 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1.0 - 2.0 * (q[:, 2] ** 2 + q[:, 3] ** 2)
        )


class Mocap:
    """Delayed, noisy, lossy motion capture."""

    def __init__(self, config: MocapConfig, n: int, n_payloads: int = 0, seed: int = 0) -> None:
        self.config = config
        self.n, self.p = n, n_payloads
        self._seed = seed
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._seed = seed
        self.rng = np.random.default_rng(self._seed)
        self._period = 1.0 / self.config.rate_hz
        self._next = 0.0
        self._k = 0
        self._queue: deque[MocapSample] = deque()
        self._lost = np.zeros(self.n + self.p, dtype=bool)
        c = self.config
        if c.dropout_prob > 0.0:
            self._p_exit = 1.0 / max(c.dropout_burst, 1.0)
            self._p_enter = min(
                1.0, c.dropout_prob * self._p_exit / max(1.0 - c.dropout_prob, 1e-9)
            )
            self._lost = self.rng.random(self.n + self.p) < c.dropout_prob
        else:
            self._p_exit = 1.0
            self._p_enter = 0.0

    def _sample(self, t: float, pos: Array, quat: Array, payload_pos: Array | None) -> MocapSample:
        c = self.config
        rng = self.rng
        n, p = self.n, self.p
        if self._p_enter > 0.0:
            u = rng.random(n + p)
            self._lost = np.where(self._lost, u >= self._p_exit, u < self._p_enter)
        pos_m = pos + rng.standard_normal((n, 3)) * c.pos_noise
        dq = _small_rotation_quat(rng.standard_normal((n, 3)) * c.att_noise)
        quat_m = frames.quat_mul(quat, dq)
        valid = ~self._lost[:n]
        pos_m[~valid] = np.nan
        quat_m[~valid] = np.nan
        if p:
            pay = np.asarray(payload_pos, dtype=float).reshape(p, 3)
            pay_m = pay + rng.standard_normal((p, 3)) * c.pos_noise
            pvalid = ~self._lost[n:]
            pay_m[~pvalid] = np.nan
        else:
            pay_m = np.zeros((0, 3))
            pvalid = np.zeros(0, dtype=bool)
        return MocapSample(t, t + c.latency, pos_m, quat_m, valid, pay_m, pvalid)

    def update(
        self,
        t: float,
        drone_pos: ArrayLike,
        drone_quat: ArrayLike,
        payload_pos: ArrayLike | None = None,
    ) -> MocapSample | None:
        """Sample if a sampling instant has come (call at least at rate_hz, ideally every physics
        step); return the newest sample delivered by time t, or None."""
        eps = 1e-9
        if t + eps >= self._next:
            s = self._sample(
                t,
                np.asarray(drone_pos, dtype=float),
                np.asarray(drone_quat, dtype=float),
                payload_pos,
            )
            self._queue.append(s)
            self._k += 1
            self._next = self._k * self._period
            if self._next <= t + eps:  # called too rarely: skip missed instants
                self._k = math.floor((t + eps) / self._period) + 1
                self._next = self._k * self._period
        out = None
        q = self._queue
        while q and q[0].t_delivered <= t + eps:
            out = q.popleft()
        return out


@dataclass(frozen=True)
class ImuConfig:
    gyro_noise: float = 0.003
    """Gyro white noise σ per sample, rad/s."""
    accel_noise: float = 0.05
    """Accelerometer white noise σ per sample, m/s²."""
    gyro_bias: float = 0.005
    """Initial gyro bias σ, rad/s."""
    accel_bias: float = 0.05
    """Initial accelerometer bias σ, m/s²."""
    gyro_bias_walk: float = 1e-4
    """Gyro bias random walk, rad/s/√s."""
    accel_bias_walk: float = 1e-3
    """Accelerometer bias random walk, m/s²/√s."""


@dataclass(frozen=True)
class ImuSample:
    gyro: Array  # (n, 3) rad/s, body
    accel: Array  # (n, 3) m/s², specific force, body


class Imu:
    def __init__(self, config: ImuConfig, n: int, seed: int = 0) -> None:
        self.config = config
        self.n = n
        self._seed = seed
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._seed = seed
        c = self.config
        self.rng = np.random.default_rng(self._seed)
        self.gyro_bias = self.rng.standard_normal((self.n, 3)) * c.gyro_bias
        self.accel_bias = self.rng.standard_normal((self.n, 3)) * c.accel_bias

    def sample(
        self, dt: float, acc_world: ArrayLike, quat: ArrayLike, omega: ArrayLike
    ) -> ImuSample:
        """One reading; ``dt`` is the time since the previous one (for the bias walk)."""
        c = self.config
        rng = self.rng
        n = self.n
        sq = math.sqrt(max(dt, 0.0))
        self.gyro_bias += rng.standard_normal((n, 3)) * (c.gyro_bias_walk * sq)
        self.accel_bias += rng.standard_normal((n, 3)) * (c.accel_bias_walk * sq)
        R = frames.quat_to_rot(quat)
        f_world = np.asarray(acc_world, dtype=float) + np.array([0.0, 0.0, frames.GRAVITY])
        f_body = np.einsum("nji,nj->ni", R, f_world)
        gyro = (
            np.asarray(omega, dtype=float)
            + self.gyro_bias
            + rng.standard_normal((n, 3)) * (c.gyro_noise)
        )
        accel = f_body + self.accel_bias + rng.standard_normal((n, 3)) * c.accel_noise
        return ImuSample(gyro, accel)


@dataclass(frozen=True)
class AhrsConfig:
    noise: float = 0.002
    """White noise σ on each Euler angle, rad."""
    offset: float = 0.005
    """σ of the constant per-drone offset on roll and pitch (level calibration), rad."""
    yaw_offset: float = 0.02
    """σ of the constant yaw offset (magnetometer), rad; the estimator corrects yaw with mocap."""


class Ahrs:
    """The flight controller's attitude estimate: truth ⊕ constant offset ⊕ noise (a model)."""

    def __init__(self, config: AhrsConfig, n: int, seed: int = 0) -> None:
        self.config = config
        self.n = n
        self._seed = seed
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._seed = seed
        c = self.config
        self.rng = np.random.default_rng(self._seed)
        self.offset = self.rng.standard_normal((self.n, 3)) * np.array(
            [c.offset, c.offset, c.yaw_offset]
        )

    def sample(self, quat: ArrayLike) -> Array:
        """(n, 3) Euler estimate η̂ = (φ, θ, ψ)."""
        eta = frames.quat_to_euler(quat)
        eta = eta + self.offset + self.rng.standard_normal((self.n, 3)) * self.config.noise
        eta[:, 2] = frames.wrap_angle(eta[:, 2])
        return eta


@dataclass(frozen=True)
class SensorConfig:
    mocap: MocapConfig = MocapConfig()
    imu: ImuConfig = ImuConfig()
    ahrs: AhrsConfig = AhrsConfig()


@dataclass(frozen=True)
class SensorReadings:
    t: float
    imu: ImuSample
    ahrs_euler: Array
    mocap: MocapSample | None


class SensorSuite:
    """All sensors of a :class:`~groundstation.core.physics.world.World`, read from its truth."""

    def __init__(self, world, config: SensorConfig | None = None, seed: int = 0) -> None:
        self.world = world
        self.config = config or SensorConfig()
        s1, s2, s3 = np.random.SeedSequence(seed).spawn(3)
        n, p = world.n, world.n_payloads
        self.mocap = Mocap(self.config.mocap, n, p, seed=int(s1.generate_state(1)[0]))
        self.imu = Imu(self.config.imu, n, seed=int(s2.generate_state(1)[0]))
        self.ahrs = Ahrs(self.config.ahrs, n, seed=int(s3.generate_state(1)[0]))
        self._last_t: float | None = None

    def poll(self) -> SensorReadings:
        """IMU and AHRS now; the mocap sample delivered now, if any. Call every control step."""
        w = self.world
        t = w.t
        dt = w.dt if self._last_t is None else t - self._last_t
        self._last_t = t
        quat = w.drone_quat
        imu = self.imu.sample(dt, w.drone_acc, quat, w.drone_omega)
        ahrs = self.ahrs.sample(quat)
        mc = self.mocap.update(t, w.drone_pos, quat, w.payload_pos)
        return SensorReadings(t, imu, ahrs, mc)
