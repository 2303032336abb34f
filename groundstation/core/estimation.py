"""Navigation estimator: mocap position/yaw (delayed, sometimes missing) fused with the IMU.

Per drone and per world axis, a 3-state Kalman filter x = (p, v, b): position, velocity and the
accelerometer bias seen in the world axis, driven by the IMU's world acceleration
a = R(φ̂, θ̂, ψ̂) a_specific − g e3 (the input of the paper's force observer, eq. 25):

    p⁺ = p + v dt + ½ (a − b) dt²,  v⁺ = v + (a − b) dt,  b⁺ = b (random walk).

Roll and pitch come from the flight controller's AHRS (the paper takes them from the autopilot's
IMU fusion; here :class:`~groundstation.core.physics.sensors.Ahrs` models it). Yaw is propagated
with the gyro (ψ̇ of eq. 7) and pulled toward the mocap yaw with a fixed gain.

Latency: every prediction is kept in a ring buffer. A mocap sample taken at t_s is compared with
the buffered state at t_s; the correction δ = K (z − p_s) (gain from the buffered covariance)
and the covariance reduction K H P_s are carried to now through the transition Φ(t − t_s) and
applied to the current and every newer buffered state (the process noise added since t_s is
kept: a standard, slightly conservative approximation of re-running the filter). Dropped bodies
(``valid`` False) and innovations beyond ``gate_sigma`` are not fused: the filter coasts on the IMU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from groundstation.core.angles import wrap_pi
from groundstation.core.control.types import NavState

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NavEstimatorConfig:
    pos_noise: float = 0.001
    """Mocap position noise σ assumed by the filter, m."""
    accel_noise: float = 0.5
    """Process noise on the acceleration input (IMU noise + vibration), m/s²."""
    bias_walk: float = 0.02
    """Accelerometer-bias random walk, m/s²/√s."""
    init_pos_sigma: float = 0.05
    init_vel_sigma: float = 0.2
    init_bias_sigma: float = 0.3
    yaw_gain: float = 0.2
    """Fraction of the mocap yaw innovation applied per sample."""
    gate_sigma: float = 6.0
    """Innovations beyond this many σ are rejected (outliers)."""
    buffer: int = 128
    """Predictions kept for latency compensation (at 1 kHz: 128 ms)."""


@njit(cache=True)
def _predict_kernel(
    x, P, yaw, eta, w, f, dt, qa, qb, acc, euler, bt, bx, bP, byaw, head, t_new, trig, i0
):  # fmt: skip
    """Propagate (p, v, b) per drone/axis and the yaw; write ring-buffer slot ``head``.

    The ring buffer (``bt``, ``bx``, ``bP``, ``byaw``) holds every drone; drone i of ``x`` is
    its row ``i0 + i`` (a range of drones passes its first row; the whole team 0).

    ``trig`` (n, 9) receives (φ, θ, ψ, cφ, sφ, cθ, sθ, cψ, sψ) of the new ``euler``: the
    control kernels take their sines and cosines from it when the angles still match exactly
    (``math.sin``/``math.cos`` of the same double: the same result, computed once a tick)."""
    n = x.shape[0]
    g = 9.80665
    for i in range(n):
        ir = i0 + i  # the drone's row of the ring buffer (a range's rows start at i0)
        phi, th = eta[i, 0], eta[i, 1]
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(th), math.cos(th)
        psi = yaw[i] + (w[i, 1] * sphi + w[i, 2] * cphi) / cth * dt
        psi = wrap_pi(psi)
        yaw[i] = psi
        euler[i, 0], euler[i, 1], euler[i, 2] = phi, th, psi
        byaw[head, ir] = psi
        cps, sps = math.cos(psi), math.sin(psi)
        trig[i, 0], trig[i, 1], trig[i, 2] = phi, th, psi
        trig[i, 3], trig[i, 4], trig[i, 5], trig[i, 6] = cphi, sphi, cth, sth
        trig[i, 7], trig[i, 8] = cps, sps
        # R(η) f, eq. (27)'s convention R = Rz Ry Rx
        fx, fy, fz = f[i, 0], f[i, 1], f[i, 2]
        a0 = (
            cps * cth * fx
            + (cps * sth * sphi - sps * cphi) * fy
            + (cps * sth * cphi + sps * sphi) * fz
        )
        a1 = (
            sps * cth * fx
            + (sps * sth * sphi + cps * cphi) * fy
            + (sps * sth * cphi - cps * sphi) * fz
        )
        a2 = -sth * fx + cth * sphi * fy + cth * cphi * fz - g
        for a, av in ((0, a0), (1, a1), (2, a2)):
            ac = av - x[i, a, 2]
            acc[i, a] = ac
            x[i, a, 0] += x[i, a, 1] * dt + 0.5 * ac * dt * dt
            x[i, a, 1] += ac * dt
            # P ← F P Fᵀ + Q, F = [[1, dt, −dt²/2], [0, 1, −dt], [0, 0, 1]]
            p00, p01, p02 = P[i, a, 0, 0], P[i, a, 0, 1], P[i, a, 0, 2]
            p11, p12, p22 = P[i, a, 1, 1], P[i, a, 1, 2], P[i, a, 2, 2]
            h = -0.5 * dt * dt
            # rows of F P
            r00 = p00 + dt * p01 + h * p02
            r01 = p01 + dt * p11 + h * p12
            r02 = p02 + dt * p12 + h * p22
            r11 = p11 - dt * p12
            r12 = p12 - dt * p22
            r10 = p01 - dt * p02
            n00 = r00 + dt * r01 + h * r02
            n01 = r01 - dt * r02
            n02 = r02
            n11 = r11 - dt * r12
            n12 = r12
            g0 = 0.5 * dt * dt
            n00 += g0 * g0 * qa
            n01 += g0 * dt * qa
            n11 += dt * dt * qa
            n22 = p22 + qb * dt
            _ = r10
            P[i, a, 0, 0] = n00
            P[i, a, 0, 1] = P[i, a, 1, 0] = n01
            P[i, a, 0, 2] = P[i, a, 2, 0] = n02
            P[i, a, 1, 1] = n11
            P[i, a, 1, 2] = P[i, a, 2, 1] = n12
            P[i, a, 2, 2] = n22
            # the ring-buffer slot, written here (a separate copy of x and P afterwards cost
            # 60 ns per drone: a second pass over arrays that no longer sit in the cache)
            for c in range(3):
                bx[head, ir, a, c] = x[i, a, c]
            bP[head, ir, a, 0, 0] = n00
            bP[head, ir, a, 0, 1] = bP[head, ir, a, 1, 0] = n01
            bP[head, ir, a, 0, 2] = bP[head, ir, a, 2, 0] = n02
            bP[head, ir, a, 1, 1] = n11
            bP[head, ir, a, 1, 2] = bP[head, ir, a, 2, 1] = n12
            bP[head, ir, a, 2, 2] = n22
    bt[head] = t_new


@njit(cache=True)
def _update_kernel(
    z, yz, ok, t_meas, r2, gate, yaw_gain, bt, bx, bP, byaw, head, x, P, yaw, i0
):  # fmt: skip
    """Delayed fix: correct buffered slot k (nearest t_meas) and carry it to every newer slot:
    x_m += F(τ_m) K y and P_m −= F(τ_m) K H P_k F(τ_m)ᵀ, the second as the rank-one product
    (F K)(F Pᵀ_k Hᵀ)ᵀ (26 flops a slot and axis instead of ~70 for the 3×3 products). Drone i
    of ``z``/``x`` is row ``i0 + i`` of the ring buffer (as in :func:`_predict_kernel`)."""
    B = bt.shape[0]
    k = 0
    best = np.inf
    for m in range(B):
        d = abs(bt[m] - t_meas)
        if d < best:
            best = d
            k = m
    tk = bt[k]
    # the slots at or after the measurement (the only ones corrected), found once
    newer = np.empty(B, dtype=np.int64)
    nm = 0
    for m in range(B):
        if bt[m] >= tk:
            newer[nm] = m
            nm += 1
    # F(τ) of each newer slot, τ after the measurement's: [[1, τ, −τ²/2], [0, 1, −τ], [0, 0, 1]]
    tau = np.empty(nm)
    hh = np.empty(nm)
    for mm in range(nm):
        tau[mm] = bt[newer[mm]] - tk
        hh[mm] = -0.5 * tau[mm] * tau[mm]
    n = x.shape[0]
    for i in range(n):
        ir = i0 + i
        if ok[i]:
            for a in range(3):
                # Pr = row 0 of P (H P), K = P Hᵀ / S (column 0), the correction K H P = K Pr
                p0, p1, p2 = bP[k, ir, a, 0, 0], bP[k, ir, a, 0, 1], bP[k, ir, a, 0, 2]
                S = p0 + r2
                y = z[i, a] - bx[k, ir, a, 0]
                if abs(y) > gate * math.sqrt(S):
                    continue
                k0, k1, k2 = p0 / S, bP[k, ir, a, 1, 0] / S, bP[k, ir, a, 2, 0] / S
                d0, d1, d2 = k0 * y, k1 * y, k2 * y
                for mm in range(nm):
                    m = newer[mm]
                    t1 = tau[mm]
                    t2 = hh[mm]
                    # x ← x + F δ, δ = K y
                    bx[m, ir, a, 0] += d0 + t1 * d1 + t2 * d2
                    bx[m, ir, a, 1] += d1 - t1 * d2
                    bx[m, ir, a, 2] += d2
                    # P ← P − F (K Pr) Fᵀ = P − (F K)(F Pr)ᵀ: a rank-one update
                    u0 = k0 + t1 * k1 + t2 * k2
                    u1 = k1 - t1 * k2
                    v0 = p0 + t1 * p1 + t2 * p2
                    v1 = p1 - t1 * p2
                    bP[m, ir, a, 0, 0] -= u0 * v0
                    bP[m, ir, a, 0, 1] -= u0 * v1
                    bP[m, ir, a, 0, 2] -= u0 * p2
                    bP[m, ir, a, 1, 0] -= u1 * v0
                    bP[m, ir, a, 1, 1] -= u1 * v1
                    bP[m, ir, a, 1, 2] -= u1 * p2
                    bP[m, ir, a, 2, 0] -= k2 * v0
                    bP[m, ir, a, 2, 1] -= k2 * v1
                    bP[m, ir, a, 2, 2] -= k2 * p2
            if yaw_gain > 0.0 and math.isfinite(yz[i]):
                e = yz[i] - byaw[k, ir]
                e = wrap_pi(e)
                dy = yaw_gain * e
                for mm in range(nm):
                    byaw[newer[mm], ir] += dy
        # the current state = the newest slot (per drone, while its rows are in the cache)
        for a in range(3):
            for j in range(3):
                x[i, a, j] = bx[head, ir, a, j]
                for c in range(3):
                    P[i, a, j, c] = bP[head, ir, a, j, c]
            # P ← ½ (P + Pᵀ) (the diagonal is unchanged: ½ (p + p) = p)
            for j in range(3):
                for c in range(j + 1, 3):
                    sm = 0.5 * (P[i, a, j, c] + P[i, a, c, j])
                    P[i, a, j, c] = sm
                    P[i, a, c, j] = sm
        yaw[i] = wrap_pi(byaw[head, ir])


@njit(cache=True)
def _update_mocap_kernel(
    pos, yz, valid, t_meas, r2, gate, yaw_gain, bt, bx, bP, byaw, head, x, P, yaw, euler, i0
):  # fmt: skip
    """NavEstimator.update_mocap of a complete sample in one call: ok = finite position and
    ``valid``; :func:`_update_kernel`; euler[:, 2] = yaw."""
    n = x.shape[0]
    ok = np.empty(n, dtype=np.bool_)
    for i in range(n):
        ok[i] = (
            valid[i]
            and math.isfinite(pos[i, 0])
            and math.isfinite(pos[i, 1])
            and math.isfinite(pos[i, 2])
        )
    _update_kernel(pos, yz, ok, t_meas, r2, gate, yaw_gain, bt, bx, bP, byaw, head, x, P, yaw, i0)
    for i in range(n):
        euler[i, 2] = yaw[i]


class NavEstimator:
    """Vectorised over n drones; see the module docstring. dt is passed in; no clock."""

    def __init__(self, n: int, config: NavEstimatorConfig | None = None) -> None:
        self.n = n
        self.config = config or NavEstimatorConfig()
        self.reset(np.zeros((n, 3)))

    def reset(
        self,
        pos: ArrayLike,
        yaw: ArrayLike | None = None,
        vel: ArrayLike | None = None,
        t: float = 0.0,
    ) -> None:
        n, c = self.n, self.config
        self.t = float(t)
        self.x = np.zeros((n, 3, 3))
        self.x[:, :, 0] = np.asarray(pos, dtype=float).reshape(n, 3)
        if vel is not None:
            self.x[:, :, 1] = np.asarray(vel, dtype=float).reshape(n, 3)
        self.P = np.zeros((n, 3, 3, 3))
        self.P[..., 0, 0] = c.init_pos_sigma**2
        self.P[..., 1, 1] = c.init_vel_sigma**2
        self.P[..., 2, 2] = c.init_bias_sigma**2
        self.yaw = np.zeros(n) if yaw is None else np.broadcast_to(np.asarray(yaw, float), (n,))
        self.yaw = self.yaw.copy()
        self.euler = np.zeros((n, 3))
        self.euler[:, 2] = self.yaw
        self.omega = np.zeros((n, 3))
        self.acc = np.zeros((n, 3))
        # (φ, θ, ψ, cφ, sφ, cθ, sθ, cψ, sψ) of the last prediction's euler (_predict_kernel);
        # the yaw columns go stale when a mocap fix moves the yaw (users compare the angles)
        self.trig = np.full((n, 9), np.nan)
        B = c.buffer
        self._bt = np.full(B, -np.inf)
        self._bx = np.zeros((B, n, 3, 3))
        self._bP = np.zeros((B, n, 3, 3, 3))
        self._byaw = np.zeros((B, n))
        self._head = -1
        self._push()

    def _push(self) -> None:
        self._head = (self._head + 1) % self.config.buffer
        h = self._head
        self._bt[h] = self.t
        self._bx[h] = self.x
        self._bP[h] = self.P
        self._byaw[h] = self.yaw

    def predict(
        self, dt: float, accel_body: ArrayLike, gyro: ArrayLike, ahrs_euler: ArrayLike
    ) -> None:
        """Propagate by dt with an IMU reading (specific force, body rates) and the AHRS angles."""
        c = self.config
        n = self.n
        self._head = (self._head + 1) % c.buffer
        self.t += dt
        _predict_kernel(
            self.x, self.P, self.yaw,
            np.asarray(ahrs_euler, dtype=float).reshape(n, 3),
            np.asarray(gyro, dtype=float).reshape(n, 3),
            np.asarray(accel_body, dtype=float).reshape(n, 3),
            float(dt), c.accel_noise**2, c.bias_walk**2, self.acc, self.euler,
            self._bt, self._bx, self._bP, self._byaw, self._head, self.t, self.trig, 0,
        )  # fmt: skip
        self.omega[:] = gyro

    def update_mocap(
        self,
        t_meas: float,
        pos: ArrayLike,
        yaw: ArrayLike | None = None,
        valid: ArrayLike | None = None,
    ) -> NDArray[np.bool_]:
        """Fuse a pose measured at ``t_meas`` (≤ now); returns which drones were updated."""
        c = self.config
        n = self.n
        z = np.asarray(pos, dtype=float).reshape(n, 3)
        ok = np.isfinite(z).all(axis=1)
        if valid is not None:
            ok &= np.asarray(valid, dtype=bool)
        yz = np.full(n, np.nan) if yaw is None else np.asarray(yaw, dtype=float).reshape(n)
        _update_kernel(
            z, yz, ok, float(t_meas), c.pos_noise**2, c.gate_sigma, c.yaw_gain,
            self._bt, self._bx, self._bP, self._byaw, self._head, self.x, self.P, self.yaw, 0,
        )  # fmt: skip
        self.euler[:, 2] = self.yaw
        return ok

    def update(self, sample) -> NDArray[np.bool_]:
        """Fuse a :class:`~groundstation.core.physics.sensors.MocapSample`."""
        return self.update_mocap(sample.t, sample.drone_pos, sample.drone_yaw, sample.drone_valid)

    def update_sample_fast(self, sample) -> None:
        """:meth:`update` in one compiled call (same arithmetic) for a sample with (n, 3) float
        positions, (n,) bool validity and a computed yaw; anything else takes :meth:`update`."""
        z, valid, yz = sample.drone_pos, sample.drone_valid, sample.yaw
        n = self.n
        if not (
            type(z) is np.ndarray
            and z.shape == (n, 3)
            and z.dtype == np.float64
            and type(yz) is np.ndarray
            and yz.shape == (n,)
            and type(valid) is np.ndarray
            and valid.shape == (n,)
            and valid.dtype == np.bool_
        ):
            self.update(sample)
            return
        c = self.config
        _update_mocap_kernel(
            z, yz, valid, float(sample.t), c.pos_noise**2, c.gate_sigma, c.yaw_gain, self._bt,
            self._bx, self._bP, self._byaw, self._head, self.x, self.P, self.yaw, self.euler, 0,
        )  # fmt: skip

    @property
    def accel_bias(self) -> Array:
        return self.x[:, :, 2].copy()

    def nav(self) -> NavState:
        """The current estimate as the controllers' :class:`NavState` (copies)."""
        return NavState(
            pos=self.x[:, :, 0].copy(),
            vel=self.x[:, :, 1].copy(),
            acc=self.acc.copy(),
            euler=self.euler.copy(),
            omega=self.omega.copy(),
        )
