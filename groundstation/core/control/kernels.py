"""Compiled (numba) kernels: one call runs a whole controller loop for all n drones.

These are the fast paths of :class:`~groundstation.core.control.paper.PaperController`,
:class:`~groundstation.core.control.attitude.AttitudeLoop` and
:class:`~groundstation.core.control.baselines.CascadeController`. They compute exactly what the
readable numpy reference functions compute (``force_control``, ``thrust_direction``,
``ForceObserver.update``, ``MotorLag.advance``, ``TorqueObserver.update``,
``euler_accel_to_torque`` ...), with scalar maths in a loop over drones, and update the callers'
state arrays **in place**. tests/core/control/test_kernels.py checks them against the reference to
~1e-12 on random inputs and over closed-loop runs.

Conventions shared by all kernels:

- Gains are passed as 2-D arrays (rows, 3) with rows = 1 (shared) or n (per drone).
- Every kernel first checks the shapes of its inputs and returns False, touching nothing, when one
  does not match; the caller then falls back to the numpy reference (which broadcasts).
- Output buffers are written, never allocated.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import overload

from groundstation.core.angles import atan2, wrap_pi

HALF_PI = math.pi / 2


def _gain(k: np.ndarray, i: int, j: int) -> float:
    """Gain j of drone i from k (3,) (shared) or (1 | n, 3)."""
    raise NotImplementedError  # compiled only, see the overload


def _okg(k: np.ndarray, n: int) -> bool:
    """k is (3,), (1, 3) or (n, 3)."""
    raise NotImplementedError  # compiled only, see the overload


@overload(_gain)
def _gain_impl(k, i, j):
    if k.ndim == 1:
        return lambda k, i, j: k[j]
    return lambda k, i, j: k[i if k.shape[0] > 1 else 0, j]


@overload(_okg)
def _okg_impl(k, n):
    if k.ndim == 1:
        return lambda k, n: k.shape[0] == 3
    if k.ndim == 2:
        return lambda k, n: (k.shape[0] == 1 or k.shape[0] == n) and k.shape[1] == 3
    return lambda k, n: False


@njit(cache=True, error_model="numpy")
def _ok2(a: np.ndarray, n: int) -> bool:
    return a.shape[0] == n and a.shape[1] == 3


@njit(cache=True, error_model="numpy")
def _lag_coeffs(dt: float, tau: float) -> tuple[float, float]:
    """MotorLag.advance: (a, mean_frac) of y' = (u − y)/τ over dt > 0 (τ ≤ 0: no lag)."""
    if tau > 0.0:
        a = math.exp(-dt / tau)
        return a, tau / dt * (1.0 - a)
    return 0.0, 0.0


@njit(cache=True, error_model="numpy")
def _thrust_direction(
    mx: float, my: float, mz: float, c: float, s: float, f_max: float, limit: float, cl: float
) -> tuple[float, float, float]:
    """thrust_direction for one drone → (f_d, φ_d, θ_d); (c, s) = (cos, sin) of the yaw,
    ``limit`` = min(tilt_max, π/2), ``cl`` = cos(limit).

    The tilt test atan2(|μ_xy|, μ_z) > limit is written μ_z < |μ| cos(limit) (the same for
    μ_z > 0, where the tilt is in [0, π/2) and the cosine decreasing): no libm call."""
    horiz = math.sqrt(mx * mx + my * my)  # not hypot: a libm call per drone and tick
    norm = math.sqrt(mx * mx + my * my + mz * mz)
    if mz <= 0.0 or norm == 0.0 or mz < norm * cl:
        if horiz > 0.0:
            t_lim = min(limit, HALF_PI - 1e-9)
            st = math.sin(t_lim)
            b0 = st * mx / horiz
            b1 = st * my / horiz
            b2 = math.cos(t_lim)
        else:
            b0 = 0.0 * mx
            b1 = 0.0 * my
            b2 = 1.0
    else:
        b0 = mx / norm
        b1 = my / norm
        b2 = mz / norm
    f = mx * b0 + my * b1 + mz * b2
    if f < 0.0:
        f = 0.0
    if f > f_max:
        f = f_max
    bx = c * b0 + s * b1
    by = -s * b0 + c * b1
    theta = atan2(bx, b2)
    phi = atan2(-by, math.sqrt(bx * bx + b2 * b2))
    return f, phi, theta


PF_MASS, PF_K1, PF_K2, PF_FMAX, PF_MOTOR, PF_LIMIT, PF_W3, PF_OBS, PF_ACCEL = (
    0,
    1,
    4,
    7,
    8,
    9,
    10,
    11,
    12,
)
PF_COLS = 13


def pack_paper_force(
    mass: np.ndarray,
    k1: np.ndarray,
    k2: np.ndarray,
    f_max: np.ndarray,
    motor_tau: np.ndarray | None,
    tilt_max: float,
    W3: float | None,
    accel_form: bool,
) -> np.ndarray:
    """The constants of :func:`paper_force_step`, one row per drone. ``W3`` None: no observer
    (D̂ fixed); ``motor_tau`` None: no motor lag in the observer."""
    n = np.asarray(mass).shape[0]
    P = np.zeros((n, PF_COLS))
    P[:, PF_MASS] = mass
    P[:, PF_K1 : PF_K1 + 3] = np.broadcast_to(np.asarray(k1, dtype=float), (n, 3))
    P[:, PF_K2 : PF_K2 + 3] = np.broadcast_to(np.asarray(k2, dtype=float), (n, 3))
    P[:, PF_FMAX] = f_max
    P[:, PF_MOTOR] = 0.0 if motor_tau is None else motor_tau
    P[:, PF_LIMIT] = min(float(tilt_max), HALF_PI)
    P[:, PF_W3] = 1.0 if W3 is None else W3
    P[:, PF_OBS] = 0.0 if W3 is None else 1.0
    P[:, PF_ACCEL] = 1.0 if accel_form else 0.0
    return P


@njit(cache=True, error_model="numpy")
def paper_force_step(
    dt: float,
    P: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    euler: np.ndarray,
    pos_d: np.ndarray,
    vel_d: np.ndarray,
    acc_d: np.ndarray,
    yaw: np.ndarray,
    motor_y: np.ndarray,
    f_cmd: np.ndarray,
    v_prev: np.ndarray,
    b_prev: np.ndarray,
    D_hat: np.ndarray,
    out_f: np.ndarray,
    out_eta: np.ndarray,
    etrig: np.ndarray,
    ytrig: np.ndarray,
) -> bool:
    """PaperController.force_step: ForceObserver.update (if the observer is on), eq. (22)/(12),
    thrust_direction (27), record_thrust. ``P`` (n, PF_COLS) the packed constants (see
    :func:`pack_paper_force`). ``D_hat`` is the observer's state (updated) or, without observer,
    the fixed feed-forward (read only).

    Sines and cosines computed once: ``etrig`` (n, 9) (φ, θ, ψ, cφ, sφ, cθ, sθ, cψ, sψ) of the
    estimator's last prediction (:attr:`NavEstimator.trig`) is used for the drones whose
    ``euler`` still equals its angles, exactly ((0, 9): compute them all); ``ytrig`` (n, 3)
    (ψ_d, cψ_d, sψ_d) caches the reference yaw's (updated; (0, 3): no cache)."""
    n = P.shape[0]
    observer = P[0, PF_OBS] > 0.5
    accel_form = P[0, PF_ACCEL] > 0.5
    W3 = P[0, PF_W3]
    limit = P[0, PF_LIMIT]
    if not (
        P.shape[1] == PF_COLS
        and _ok2(pos, n)
        and _ok2(vel, n)
        and _ok2(acc, n)
        and _ok2(euler, n)
        and _ok2(pos_d, n)
        and _ok2(vel_d, n)
        and _ok2(acc_d, n)
        and _ok2(D_hat, n)
        and yaw.shape[0] == n
        and out_f.shape[0] == n
        and _ok2(out_eta, n)
        and etrig.shape[1] == 9
        and (etrig.shape[0] == n or etrig.shape[0] == 0)
        and ytrig.shape[1] == 3
        and (ytrig.shape[0] == n or ytrig.shape[0] == 0)
    ):
        return False
    if observer and not (
        motor_y.shape[0] == n and f_cmd.shape[0] == n and _ok2(v_prev, n) and _ok2(b_prev, n)
    ):
        return False
    a_obs = math.exp(-W3 * dt)
    cl = math.cos(limit)
    lag_tau = math.nan
    a_m = frac = 0.0
    have_et = etrig.shape[0] == n
    have_yt = ytrig.shape[0] == n
    for i in range(n):
        if observer:
            # b = R(η) e3
            if have_et and etrig[i, 0] == euler[i, 0] and etrig[i, 1] == euler[i, 1]:
                cphi, sphi, cth, sth = etrig[i, 3], etrig[i, 4], etrig[i, 5], etrig[i, 6]
            else:
                cphi = math.cos(euler[i, 0])
                sphi = math.sin(euler[i, 0])
                cth = math.cos(euler[i, 1])
                sth = math.sin(euler[i, 1])
            if have_et and etrig[i, 2] == euler[i, 2]:
                cpsi, spsi = etrig[i, 7], etrig[i, 8]
            else:
                cpsi = math.cos(euler[i, 2])
                spsi = math.sin(euler[i, 2])
            b0 = cpsi * sth * cphi + spsi * sphi
            b1 = spsi * sth * cphi - cpsi * sphi
            b2 = cth * cphi
            if dt > 0.0:
                tau_i = P[i, PF_MOTOR]
                if tau_i != lag_tau:  # drones mostly share τ: one exp per distinct value
                    lag_tau = tau_i
                    a_m, frac = _lag_coeffs(dt, tau_i)
                u = f_cmd[i]
                y0 = motor_y[i]
                f_mean = u + (y0 - u) * frac
                motor_y[i] = u + (y0 - u) * a_m
                m = P[i, PF_MASS]
                for j in range(3):
                    bj = b0 if j == 0 else (b1 if j == 1 else b2)
                    F = f_mean * 0.5 * (b_prev[i, j] + bj)
                    if accel_form:
                        target = m * acc[i, j] - F
                    else:
                        target = m * (vel[i, j] - v_prev[i, j]) / dt - F
                    D_hat[i, j] = a_obs * D_hat[i, j] + (1.0 - a_obs) * target
            for j in range(3):
                v_prev[i, j] = vel[i, j]
            b_prev[i, 0] = b0
            b_prev[i, 1] = b1
            b_prev[i, 2] = b2
        m = P[i, PF_MASS]
        mx = 0.0
        my = 0.0
        mz = 0.0
        for j in range(3):
            g1 = P[i, PF_K1 + j]
            g2 = P[i, PF_K2 + j]
            e = pos_d[i, j] - pos[i, j]
            de = vel_d[i, j] - vel[i, j]
            mu = m * ((1.0 + g1 * g2) * e + (g1 + g2) * de + acc_d[i, j]) - D_hat[i, j]
            if j == 0:
                mx = mu
            elif j == 1:
                my = mu
            else:
                mz = mu
        if have_yt and ytrig[i, 0] == yaw[i]:
            cy, sy = ytrig[i, 1], ytrig[i, 2]
        else:
            cy = math.cos(yaw[i])
            sy = math.sin(yaw[i])
            if have_yt:
                ytrig[i, 0], ytrig[i, 1], ytrig[i, 2] = yaw[i], cy, sy
        f, phi, theta = _thrust_direction(mx, my, mz, cy, sy, P[i, PF_FMAX], limit, cl)
        out_f[i] = f
        out_eta[i, 0] = phi
        out_eta[i, 1] = theta
        out_eta[i, 2] = yaw[i]
        if observer:
            f_cmd[i] = f
    return True


@njit(cache=True, error_model="numpy")
def _b2e(
    cphi: float, sphi: float, cth: float, tth: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """frames.body_rates_to_euler_rates for one drone."""
    t = q * sphi + r * cphi
    return p + t * tth, q * cphi - r * sphi, t / cth


@njit(cache=True, error_model="numpy")
def _psidot_deta(
    cphi: float, sphi: float, cth: float, sth: float, d0: float, d1: float, d2: float
) -> tuple[float, float, float]:
    """attitude.euler_rate_matrix_dot(η, η̇) @ η̇ for one drone."""
    return (
        -cth * d1 * d2,
        -sphi * d0 * d1 + (-sth * sphi * d1 + cth * cphi * d0) * d2,
        -cphi * d0 * d1 + (-sth * cphi * d1 - cth * sphi * d0) * d2,
    )


def pack_attitude(inertia: np.ndarray, tau_max: np.ndarray, motor_tau: np.ndarray) -> np.ndarray:
    """The constants of :func:`attitude_step`: (n, 7) = inertia (3), tau_max (3), motor τ."""
    n = np.asarray(inertia).shape[0]
    PA = np.empty((n, 7))
    PA[:, 0:3] = inertia
    PA[:, 3:6] = tau_max
    PA[:, 6] = motor_tau
    return PA


@njit(cache=True, error_model="numpy")
def attitude_step(
    dt: float,
    euler: np.ndarray,
    omega: np.ndarray,
    euler_d: np.ndarray,
    PA: np.ndarray,
    k3: np.ndarray,
    k4: np.ndarray,
    k5: np.ndarray,
    cutoff_hz: float,
    exact_map: bool,
    observer: bool,
    E: np.ndarray,
    obs_x: np.ndarray,
    obs_y_prev: np.ndarray,
    motor_y: np.ndarray,
    tau_cmd: np.ndarray,
    have_er_prev: bool,
    er_prev: np.ndarray,
    der: np.ndarray,
    prev_eta: np.ndarray,
    prev_omega: np.ndarray,
    trig: np.ndarray,
    out_tau: np.ndarray,
    etrig: np.ndarray,
) -> bool:
    """AttitudeLoop.step: ESO update (if ``observer`` and dt > 0) with the motor-lagged torque
    that acted, law (36), torque map (35)/exact, clamp. ``PA`` (n, 7) = inertia, tau_max,
    motor τ (see :func:`pack_attitude`); ``k3``, ``k4``, ``k5`` (3,) or (1 | n, 3). ``E`` (2, 5) the
    ESO's discretisation for this dt. ``er_prev`` receives e_r (its old content is used iff
    ``have_er_prev``). ``trig`` (n, 7) a private cache (φ, θ, cφ, sφ, cθ, sθ, tθ) of the last
    attitude, used for ``prev_eta`` only when its angles match exactly (any content is safe);
    ``etrig`` (n, 9) or (0, 9) the estimator's, used for ``euler`` on the same terms (see
    :func:`paper_force_step`)."""
    n = euler.shape[0]
    if not (
        PA.shape[0] == n
        and PA.shape[1] == 7
        and _ok2(euler, n)
        and _ok2(omega, n)
        and _ok2(euler_d, n)
        and _okg(k3, n)
        and _okg(k4, n)
        and _okg(k5, n)
        and _ok2(tau_cmd, n)
        and _ok2(er_prev, n)
        and _ok2(der, n)
        and _ok2(prev_eta, n)
        and _ok2(prev_omega, n)
        and trig.shape[0] == n
        and trig.shape[1] == 7
        and _ok2(out_tau, n)
        and etrig.shape[1] == 9
        and (etrig.shape[0] == n or etrig.shape[0] == 0)
    ):
        return False
    run_obs = observer and dt > 0.0
    if observer and not (
        E.shape[0] == 2
        and E.shape[1] == 5
        and obs_x.shape[0] == n
        and obs_x.shape[1] == 3
        and obs_x.shape[2] == 2
        and _ok2(obs_y_prev, n)
        and _ok2(motor_y, n)
    ):
        return False
    a_der = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)
    use_der = have_er_prev and dt > 0.0
    ds = np.empty(3)
    er = np.empty(3)
    tm = np.empty(3)
    lag_tau = math.nan
    a_m = frac = 0.0
    have_et = etrig.shape[0] == n
    for i in range(n):
        Ix = PA[i, 0]
        Iy = PA[i, 1]
        Iz = PA[i, 2]
        if have_et and etrig[i, 0] == euler[i, 0] and etrig[i, 1] == euler[i, 1]:
            cphi, sphi, cth, sth = etrig[i, 3], etrig[i, 4], etrig[i, 5], etrig[i, 6]
        else:
            cphi = math.cos(euler[i, 0])
            sphi = math.sin(euler[i, 0])
            cth = math.cos(euler[i, 1])
            sth = math.sin(euler[i, 1])
        tth = math.tan(euler[i, 1])
        p = omega[i, 0]
        q = omega[i, 1]
        r = omega[i, 2]
        d0, d1, d2 = _b2e(cphi, sphi, cth, tth, p, q, r)
        if run_obs:
            tau_i = PA[i, 6]
            if tau_i != lag_tau:  # drones mostly share τ: one exp per distinct value
                lag_tau = tau_i
                a_m, frac = _lag_coeffs(dt, tau_i)
            for j in range(3):
                u = tau_cmd[i, j]
                y0 = motor_y[i, j]
                tm[j] = u + (y0 - u) * frac
                motor_y[i, j] = u + (y0 - u) * a_m
            # Euler acceleration of the mean torque, at the previous attitude and rates.
            if trig[i, 0] == prev_eta[i, 0] and trig[i, 1] == prev_eta[i, 1]:
                pc, ps, pct, pst, ptt = trig[i, 2], trig[i, 3], trig[i, 4], trig[i, 5], trig[i, 6]
            else:
                pc = math.cos(prev_eta[i, 0])
                ps = math.sin(prev_eta[i, 0])
                pct = math.cos(prev_eta[i, 1])
                pst = math.sin(prev_eta[i, 1])
                ptt = math.tan(prev_eta[i, 1])
            if exact_map:
                wp = prev_omega[i, 0]
                wq = prev_omega[i, 1]
                wr = prev_omega[i, 2]
                e0, e1, e2 = _b2e(pc, ps, pct, ptt, wp, wq, wr)
                # ω × Jω
                jp = Ix * wp
                jq = Iy * wq
                jr = Iz * wr
                c0 = wq * jr - wr * jq
                c1 = wr * jp - wp * jr
                c2 = wp * jq - wq * jp
                w0 = (tm[0] - c0) / Ix
                w1 = (tm[1] - c1) / Iy
                w2 = (tm[2] - c2) / Iz
                g0, g1, g2 = _psidot_deta(pc, ps, pct, pst, e0, e1, e2)
                u0, u1, u2 = _b2e(pc, ps, pct, ptt, w0 - g0, w1 - g1, w2 - g2)
            else:
                u0 = 1.0 / Ix * tm[0]
                u1 = 1.0 / (Iy * pc) * tm[1]
                u2 = 1.0 / (Iz * pc * pct) * tm[2]
            # ESO, exact discretisation E over the interval, rate linear in between.
            for j in range(3):
                y1 = d0 if j == 0 else (d1 if j == 1 else d2)
                uj = u0 if j == 0 else (u1 if j == 1 else u2)
                y0 = obs_y_prev[i, j]
                slope = (y1 - y0) / dt
                x0 = obs_x[i, j, 0]
                x1 = obs_x[i, j, 1]
                for s in range(2):
                    ds[s] = (
                        E[s, 0] * x0 + E[s, 1] * x1 + E[s, 2] * uj + E[s, 3] * y0 + E[s, 4] * slope
                    )
                obs_x[i, j, 0] = ds[0]
                obs_x[i, j, 1] = ds[1]
                obs_y_prev[i, j] = y1
        # Law (36).
        for j in range(3):
            dj = d0 if j == 0 else (d1 if j == 1 else d2)
            e_r = _gain(k4, i, j) * wrap_pi(euler_d[i, j] - euler[i, j]) - dj
            if use_der:
                raw = (e_r - er_prev[i, j]) / dt
                der[i, j] = der[i, j] + a_der * (raw - der[i, j])
            er_prev[i, j] = e_r
            Dj = obs_x[i, j, 1] if observer else 0.0
            er[j] = _gain(k3, i, j) * e_r + _gain(k5, i, j) * der[i, j] - Dj
        # Torque map and clamp.
        if exact_map:
            g0, g1, g2 = _psidot_deta(cphi, sphi, cth, sth, d0, d1, d2)
            wd0 = er[0] - sth * er[2] + g0
            wd1 = cphi * er[1] + cth * sphi * er[2] + g1
            wd2 = -sphi * er[1] + cth * cphi * er[2] + g2
            jp = Ix * p
            jq = Iy * q
            jr = Iz * r
            tm[0] = Ix * wd0 + (q * jr - r * jq)
            tm[1] = Iy * wd1 + (r * jp - p * jr)
            tm[2] = Iz * wd2 + (p * jq - q * jp)
        else:
            tm[0] = er[0] / (1.0 / Ix)
            tm[1] = er[1] / (1.0 / (Iy * cphi))
            tm[2] = er[2] / (1.0 / (Iz * cphi * cth))
        for j in range(3):
            t = tm[j]
            lo = -PA[i, 3 + j]
            hi = PA[i, 3 + j]
            if t < lo:
                t = lo
            if t > hi:
                t = hi
            tau_cmd[i, j] = t
            out_tau[i, j] = t
            prev_eta[i, j] = euler[i, j]
            prev_omega[i, j] = omega[i, j]
        trig[i, 0] = euler[i, 0]
        trig[i, 1] = euler[i, 1]
        trig[i, 2] = cphi
        trig[i, 3] = sphi
        trig[i, 4] = cth
        trig[i, 5] = sth
        trig[i, 6] = tth
    return True


@njit(cache=True, error_model="numpy")
def cascade_force_step(
    dt: float,
    mass: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    pos_d: np.ndarray,
    vel_d: np.ndarray,
    acc_d: np.ndarray,
    yaw: np.ndarray,
    f_max: np.ndarray,
    limit: float,
    tilt: float,
    gains: np.ndarray,
    vi_limit: float,
    vi: np.ndarray,
    out_f: np.ndarray,
    out_eta: np.ndarray,
) -> bool:
    """CascadeController.force_step; ``gains`` (4, 3) = pos_p, vel_p, vel_i, vel_d; ``limit``
    = min(tilt, π/2) for thrust_direction, ``tilt`` (rad) the anti-windup's tilt limit."""
    n = mass.shape[0]
    if not (
        _ok2(pos, n)
        and _ok2(vel, n)
        and _ok2(acc, n)
        and _ok2(pos_d, n)
        and _ok2(vel_d, n)
        and _ok2(acc_d, n)
        and yaw.shape[0] == n
        and f_max.shape[0] == n
        and gains.shape[0] == 4
        and gains.shape[1] == 3
        and _ok2(vi, n)
        and out_f.shape[0] == n
        and _ok2(out_eta, n)
    ):
        return False
    ev = np.empty(3)
    mu = np.empty(3)
    gz = 9.80665
    cl = math.cos(limit)
    for i in range(n):
        m = mass[i]
        for j in range(3):
            v_sp = gains[0, j] * (pos_d[i, j] - pos[i, j]) + vel_d[i, j]
            ev[j] = v_sp - vel[i, j]
            a = gains[1, j] * ev[j] + vi[i, j] - gains[3, j] * (acc[i, j] - acc_d[i, j])
            a = a + acc_d[i, j]
            mu[j] = m * (a + (gz if j == 2 else 0.0))
        f, phi, theta = _thrust_direction(
            mu[0], mu[1], mu[2], math.cos(yaw[i]), math.sin(yaw[i]), f_max[i], limit, cl
        )
        out_f[i] = f
        out_eta[i, 0] = phi
        out_eta[i, 1] = theta
        out_eta[i, 2] = yaw[i]
        saturated = f >= f_max[i] - 1e-9 or f <= 0.0
        saturated = saturated or math.atan2(math.hypot(mu[0], mu[1]), mu[2]) > tilt
        if dt > 0.0:
            for j in range(3):
                step = 0.0 if saturated else gains[2, j] * ev[j] * dt
                v = vi[i, j] + step
                if v < -vi_limit:
                    v = -vi_limit
                if v > vi_limit:
                    v = vi_limit
                vi[i, j] = v
    return True


@njit(cache=True, error_model="numpy")
def cascade_attitude_step(
    dt: float,
    euler: np.ndarray,
    omega: np.ndarray,
    euler_d: np.ndarray,
    inertia: np.ndarray,
    tau_max: np.ndarray,
    gains: np.ndarray,
    ri_limit: float,
    ri: np.ndarray,
    have_prev: bool,
    rate_err_prev: np.ndarray,
    out_tau: np.ndarray,
) -> bool:
    """CascadeController.attitude_step; ``gains`` (4, 3) = att_p, rate_p, rate_i, rate_d.
    ``rate_err_prev`` receives e_ω (its old content is used iff ``have_prev``)."""
    n = euler.shape[0]
    if not (
        _ok2(euler, n)
        and _ok2(omega, n)
        and _ok2(euler_d, n)
        and _ok2(inertia, n)
        and _ok2(tau_max, n)
        and gains.shape[0] == 4
        and gains.shape[1] == 3
        and _ok2(ri, n)
        and _ok2(rate_err_prev, n)
        and _ok2(out_tau, n)
    ):
        return False
    use_d = have_prev and dt > 0.0
    ee = np.empty(3)
    ew = np.empty(3)
    for i in range(n):
        cphi = math.cos(euler[i, 0])
        sphi = math.sin(euler[i, 0])
        cth = math.cos(euler[i, 1])
        sth = math.sin(euler[i, 1])
        for j in range(3):
            ee[j] = gains[0, j] * wrap_pi(euler_d[i, j] - euler[i, j])
        rs0 = ee[0] - sth * ee[2]
        rs1 = cphi * ee[1] + cth * sphi * ee[2]
        rs2 = -sphi * ee[1] + cth * cphi * ee[2]
        ew[0] = rs0 - omega[i, 0]
        ew[1] = rs1 - omega[i, 1]
        ew[2] = rs2 - omega[i, 2]
        p = omega[i, 0]
        q = omega[i, 1]
        r = omega[i, 2]
        jp = inertia[i, 0] * p
        jq = inertia[i, 1] * q
        jr = inertia[i, 2] * r
        for j in range(3):
            d = (ew[j] - rate_err_prev[i, j]) / dt if use_d else 0.0
            rate_err_prev[i, j] = ew[j]
            alpha = gains[1, j] * ew[j] + ri[i, j] + gains[3, j] * d
            if j == 0:
                cr = q * jr - r * jq
            elif j == 1:
                cr = r * jp - p * jr
            else:
                cr = p * jq - q * jp
            t = inertia[i, j] * alpha + cr
            tc = t
            if tc < -tau_max[i, j]:
                tc = -tau_max[i, j]
            if tc > tau_max[i, j]:
                tc = tau_max[i, j]
            out_tau[i, j] = tc
            if dt > 0.0:
                step = gains[2, j] * ew[j] * dt if abs(tc - t) < 1e-12 else 0.0
                v = ri[i, j] + step
                if v < -ri_limit:
                    v = -ri_limit
                if v > ri_limit:
                    v = ri_limit
                ri[i, j] = v
    return True
