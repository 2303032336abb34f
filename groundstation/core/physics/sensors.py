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

Each sensor has its own ``np.random.Generator`` spawned from one seed; the suite's IMU/AHRS white
noise comes from one stream per drone (:mod:`groundstation.core.noise`), so compiled kernels can
draw it on any thread. All poll-driven: call
``update``/``sample`` with the world's time; nothing reads a clock.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import get_num_threads, njit, prange
from numpy.typing import ArrayLike, NDArray

from groundstation.core import frames, noise
from groundstation.core.angles import atan2, cos_sinc_small, wrap_pi

Array = NDArray[np.float64]


@njit(cache=True, nogil=True)
def _mocap_rows(
    pos, quat, pay, lost, u, r, sp, sa, p_enter, p_exit, pos_m, quat_m, pay_m, ok, yaw_m,
    gd, gp, kn, wn, fn, d0, d1, q0, q1,
):  # fmt: skip
    """One mocap frame for drones d0:d1 and payloads q0:q1 (each body's rows only, so disjoint
    ranges may run in parallel): their deviates from each body's own stream (``gd`` drones, 6
    a frame; ``gp`` payloads, 3) into ``r``, then Gilbert dropouts, position noise,
    small-rotation attitude noise; yaw_m the measured quaternion's yaw (as
    :attr:`MocapSample.drone_yaw`)."""
    n = pos.shape[0]
    noise.fill_normals(gd, r, d0, d1, 6, kn, wn, fn)
    noise.fill_normals(gp, r[6 * n :], q0, q1, 3, kn, wn, fn)
    if p_enter > 0.0:
        for b in range(d0, d1):
            lost[b] = (u[b] >= p_exit) if lost[b] else (u[b] < p_enter)
        for b in range(n + q0, n + q1):
            lost[b] = (u[b] >= p_exit) if lost[b] else (u[b] < p_enter)
    for i in range(d0, d1):
        ok[i] = not lost[i]
        if not ok[i]:
            pos_m[i, :] = np.nan
            quat_m[i, :] = np.nan
            yaw_m[i] = np.nan
            continue
        for k in range(3):
            pos_m[i, k] = pos[i, k] + r[6 * i + k] * sp
        vx, vy, vz = r[6 * i + 3] * sa, r[6 * i + 4] * sa, r[6 * i + 5] * sa
        ang = math.sqrt(vx * vx + vy * vy + vz * vz)
        h = 0.5 * ang
        if h < 0.02:  # Taylor to h⁶ (as the physics' quaternion step): exact to rounding
            dw, sc = cos_sinc_small(h)
            sk = 0.5 * sc
        else:
            dw = math.cos(h)
            sk = math.sin(h) / ang
        dx, dy, dz = vx * sk, vy * sk, vz * sk
        qw, qx, qy, qz = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        quat_m[i, 0] = qw * dw - qx * dx - qy * dy - qz * dz
        quat_m[i, 1] = qw * dx + qx * dw + qy * dz - qz * dy
        quat_m[i, 2] = qw * dy - qx * dz + qy * dw + qz * dx
        quat_m[i, 3] = qw * dz + qx * dy - qy * dx + qz * dw
        mw, mx, my, mz = quat_m[i, 0], quat_m[i, 1], quat_m[i, 2], quat_m[i, 3]
        yaw_m[i] = atan2(2.0 * (mw * mz + mx * my), 1.0 - 2.0 * (my * my + mz * mz))
    for j in range(q0, q1):
        ok[n + j] = not lost[n + j]
        for k in range(3):
            pay_m[j, k] = pay[j, k] + r[6 * n + 3 * j + k] * sp if ok[n + j] else np.nan


@njit(cache=True, nogil=True)
def _mocap_frame(
    pos, quat, pay, lost, u, r, sp, sa, p_enter, p_exit, pos_m, quat_m, pay_m, ok, yaw_m,
    gd, gp, kn, wn, fn,
):  # fmt: skip
    """One mocap frame of every body (:func:`_mocap_rows`), in one compiled call."""
    _mocap_rows(
        pos, quat, pay, lost, u, r, sp, sa, p_enter, p_exit, pos_m, quat_m, pay_m, ok, yaw_m,
        gd, gp, kn, wn, fn, 0, pos.shape[0], 0, pay.shape[0],
    )  # fmt: skip


@njit(cache=True, nogil=True, parallel=True)
def _mocap_frame_parallel(
    pos, quat, pay, lost, u, r, sp, sa, p_enter, p_exit, pos_m, quat_m, pay_m, ok, yaw_m,
    gd, gp, kn, wn, fn, ranges,
):  # fmt: skip
    """:func:`_mocap_frame` in ``ranges`` contiguous ranges of drones and payloads on numba's
    threads: every body has its own noise stream and dropout state, so the frame is the same
    bit for bit however it is split."""
    n = pos.shape[0]
    p = pay.shape[0]
    for k in prange(ranges):
        _mocap_rows(
            pos, quat, pay, lost, u, r, sp, sa, p_enter, p_exit, pos_m, quat_m, pay_m, ok, yaw_m,
            gd, gp, kn, wn, fn, k * n // ranges, (k + 1) * n // ranges, k * p // ranges,
            (k + 1) * p // ranges,
        )  # fmt: skip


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
    yaw: Array | None = None
    """(n,) yaw of ``drone_quat`` if computed with the sample (the kernel does); else None."""

    @property
    def drone_yaw(self) -> Array:
        if self.yaw is not None:
            return self.yaw
        q = self.drone_quat
        return np.arctan2(
            2.0 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1.0 - 2.0 * (q[:, 2] ** 2 + q[:, 3] ** 2)
        )


class Mocap:
    """Delayed, noisy, lossy motion capture."""

    def __init__(
        self,
        config: MocapConfig,
        n: int,
        n_payloads: int = 0,
        seed: int = 0,
        parallel: bool = False,
    ) -> None:
        """``parallel``: draw and apply each frame's noise on numba's threads (for a large
        batched world; the same frames bit for bit)."""
        self.config = config
        self.n, self.p = n, n_payloads
        self._seed = seed
        self.parallel = bool(parallel)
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
        self._u = np.zeros((0, self.n + self.p))
        self._row = 0
        # position and attitude noise: one stream per body (6 deviates a frame for a drone, 3 for
        # a payload), drawn by the compiled generator (numpy's costs ~3x as much per deviate)
        ss = np.random.SeedSequence(self._seed).spawn(2)
        self._gd = noise.stream_states(int(ss[0].generate_state(1)[0]), self.n)
        self._gp = noise.stream_states(int(ss[1].generate_state(1)[0]), self.p)
        self._r = np.zeros(6 * self.n + 3 * self.p)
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
        n, p = self.n, self.p
        if self._row >= self._u.shape[0]:
            self._u = self.rng.random((64, n + p))
            self._row = 0
        k = self._row
        self._row += 1
        r = self._r
        pos_m = np.empty((n, 3))
        quat_m = np.empty((n, 4))
        pay_m = np.empty((p, 3))
        valid = np.empty(n + p, dtype=np.bool_)
        yaw_m = np.empty(n)
        pay = np.zeros((p, 3)) if payload_pos is None else np.asarray(payload_pos, float)
        args = (
            np.asarray(pos, float), np.asarray(quat, float), pay.reshape(p, 3), self._lost,
            self._u[k], r, c.pos_noise, c.att_noise, self._p_enter, self._p_exit,
            pos_m, quat_m, pay_m, valid, yaw_m, self._gd, self._gp, noise.KN, noise.WN, noise.FN,
        )  # fmt: skip
        if self.parallel:
            _mocap_frame_parallel(*args, get_num_threads())
        else:
            _mocap_frame(*args)
        return MocapSample(t, t + c.latency, pos_m, quat_m, valid[:n], pay_m, valid[n:], yaw_m)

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


@njit(cache=True)
def _imu_ahrs_kernel(X, r, sq, gn, an, gw, aw, ahn, gb, ab, off, gyro, accel, eta):
    """IMU (gyro, specific force) and AHRS angles of every drone from the packed world state X
    (columns as in ``_kernel``: quat 6:10, omega 10:13, acc 17:20); r: 15 normals per drone."""
    g = 9.80665
    for i in range(X.shape[0]):
        qw, qx, qy, qz = X[i, 6], X[i, 7], X[i, 8], X[i, 9]
        fx, fy, fz = X[i, 17], X[i, 18], X[i, 19] + g
        # Rᵀ f
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r02 = 2 * (qx * qz + qw * qy)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qw * qx)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        fb0 = r00 * fx + r10 * fy + r20 * fz
        fb1 = r01 * fx + r11 * fy + r21 * fz
        fb2 = r02 * fx + r12 * fy + r22 * fz
        b = 15 * i
        for k in range(3):
            gb[i, k] += r[b + k] * gw * sq
            ab[i, k] += r[b + 3 + k] * aw * sq
            gyro[i, k] = X[i, 10 + k] + gb[i, k] + r[b + 6 + k] * gn
        accel[i, 0] = fb0 + ab[i, 0] + r[b + 9] * an
        accel[i, 1] = fb1 + ab[i, 1] + r[b + 10] * an
        accel[i, 2] = fb2 + ab[i, 2] + r[b + 11] * an
        phi = atan2(r21, r22)
        th = -math.asin(min(1.0, max(-1.0, r20)))
        psi = atan2(r10, r00)
        eta[i, 0] = phi + off[i, 0] + r[b + 12] * ahn
        eta[i, 1] = th + off[i, 1] + r[b + 13] * ahn
        e = psi + off[i, 2] + r[b + 14] * ahn
        eta[i, 2] = wrap_pi(e)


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
        s1, s2, s3, s4 = np.random.SeedSequence(seed).spawn(4)
        n, p = world.n, world.n_payloads
        self.mocap = Mocap(
            self.config.mocap,
            n,
            p,
            seed=int(s1.generate_state(1)[0]),
            parallel=world.parallel,
        )
        self.imu = Imu(self.config.imu, n, seed=int(s2.generate_state(1)[0]))
        self.ahrs = Ahrs(self.config.ahrs, n, seed=int(s3.generate_state(1)[0]))
        self._last_t: float | None = None
        # every drone's own stream of the IMU/AHRS white noise and bias walks (15 per poll),
        # drawn by the compiled kernels (groundstation.core.noise)
        self.noise_state = noise.stream_states(int(s4.generate_state(1)[0]), n)
        self.normals = np.zeros(15 * n)

    def next_normals(self) -> Array:
        """The next 15 deviates of every drone's stream into :attr:`normals` (returned): gyro
        walk, accel walk, gyro noise, accel noise, AHRS noise (3 each)."""
        n = self.world.n
        noise.fill_normals(self.noise_state, self.normals, 0, n, 15, noise.KN, noise.WN, noise.FN)
        return self.normals

    def poll(self) -> SensorReadings:
        """IMU and AHRS now; the mocap sample delivered now, if any. Call every control step.

        The IMU and AHRS models are those of :class:`Imu` and :class:`Ahrs` (same biases and
        offsets), evaluated by one numba kernel from every drone's own noise stream
        (:mod:`groundstation.core.noise`).
        """
        w = self.world
        t = w.t
        dt = w.dt if self._last_t is None else t - self._last_t
        self._last_t = t
        r = self.next_normals()
        ic, ac = self.imu.config, self.ahrs.config
        n = w.n
        gyro, accel, eta = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        X = w._X
        _imu_ahrs_kernel(
            X, r, math.sqrt(max(dt, 0.0)), ic.gyro_noise, ic.accel_noise, ic.gyro_bias_walk,
            ic.accel_bias_walk, ac.noise, self.imu.gyro_bias, self.imu.accel_bias,
            self.ahrs.offset, gyro, accel, eta,
        )  # fmt: skip
        mc = None
        if t + 1e-9 >= self.mocap._next or self.mocap._queue:
            mc = self.mocap.update(t, X[:, 0:3], X[:, 6:10], w._Y[:, 0:3])
        return SensorReadings(t, ImuSample(gyro, accel), eta, mc)
