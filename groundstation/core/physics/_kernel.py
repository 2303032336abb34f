"""The numba inner loop: ``steps`` fixed physics steps of a whole (possibly batched) world.

State is packed in a few 2-D float arrays (one row per body, columns below) to keep the call
overhead low. Integrator: semi-implicit (symplectic) Euler, forces from the positions and velocities
at the start of the step; quaternions advanced by the exact exponential map of the new body rate.

Per step, for every drone i (payload j = payload_of[i]):

- motor lag: f ← f + α (clip(f_cmd, 0, f_max) − f), τ likewise within ±τ_max, α = 1 − e^(−dt/τ_m);
- cable (tension only): d = ‖x_j − x_i‖, q = (x_j − x_i)/d,
  T = max(0, k (d − l) + c ḋ) if d > l else 0;
- eq. (2): m ẍ_i = f R e3 − m g e3 + T q + D1, D1 = −½ ρ C_dA |v − w| (v − w);
- eq. (28): J ω̇ + ω × J ω = τ;
- eq. (4): m0 ẍ0 = −Σ T q − m0 g e3 + D3;
- floor: velocity-level inelastic contact with Coulomb friction (impulse μ J_n on the horizontal
  velocity); a body that would cross the floor this step is placed on it; a drone in contact is
  levelled (yaw kept) and stops rotating. Boxes and the ceiling exert no force: touching them is a
  collision *event*. A slack cable is checked against obstacles as a straight segment.
"""

from __future__ import annotations

import math
import os

# When the parallel kernels run on OpenMP (no TBB, see _threads), its threads sleep at the end
# of a parallel region instead of spinning: on a loaded machine (a test run, a second simulator)
# spinning threads fight the others for the cores and a parallel step ran 10x slower than a
# serial one. Read by OpenMP when numba's threading layer starts; a user's own setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
from numba import njit, prange

from groundstation.core.angles import cos_sinc_small
from groundstation.core.physics import _threads  # noqa: F401  (TBB when installed)
from groundstation.core.physics.wind import box_profile

# drone state columns
X_POS, X_VEL, X_QUAT, X_OMEGA, X_F, X_TAU, X_ACC, X_CONTACT = 0, 3, 6, 10, 13, 14, 17, 20
NX = 21
# drone parameter columns
P_M, P_J, P_R, P_H, P_FMAX, P_TMAX, P_ALPHA, P_CDA, P_LEN, P_FIXED, P_DTM, P_DTJ = (
    0,
    1,
    4,
    5,
    6,
    7,
    10,
    11,
    12,
    13,
    14,
    15,
)
NP = 18
"""P_DTM = dt / m and P_DTJ = dt / J (3): the step's divisions, done once (a division costs
~4 multiplications' throughput, and the step had 16 per drone)."""
# payload state columns
Y_POS, Y_VEL, Y_ACC, Y_CONTACT = 0, 3, 6, 9
NY = 10
# payload parameter columns
Q_M, Q_CDA, Q_R, Q_DTM = 0, 1, 2, 3
NQ = 4
# scalars
S_DT, S_G, S_RHO, S_K, S_C, S_FLOOR, S_CEIL, S_MU, S_CRASH, S_T, S_SLACK = range(11)
NS = 11
# event kinds
EV_DRONE, EV_PAYLOAD, EV_CABLE, EV_SLACK = 0, 1, 2, 3


@njit(cache=True)
def _box_point(x, y, z, lx, ly, lz, hx, hy, hz):
    """Signed distance from a point to the box [lx, hx] × [ly, hy] × [lz, hz] (scalars: the
    kernel calls it per body, box and step, where array arguments would cost reference
    counting)."""
    qx = abs(x - 0.5 * (lx + hx)) - 0.5 * (hx - lx)
    qy = abs(y - 0.5 * (ly + hy)) - 0.5 * (hy - ly)
    qz = abs(z - 0.5 * (lz + hz)) - 0.5 * (hz - lz)
    out = math.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
    return out + min(max(qx, max(qy, qz)), 0.0)


@njit(cache=True)
def _box_cylinder(x, y, z, r, half, lx, ly, lz, hx, hy, hz):
    qx = abs(x - 0.5 * (lx + hx)) - 0.5 * (hx - lx)
    qy = abs(y - 0.5 * (ly + hy)) - 0.5 * (hy - ly)
    dxy = math.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2) + min(max(qx, qy), 0.0) - r
    dz = max(lz - (z + half), (z - half) - hz)
    out = math.sqrt(max(dxy, 0.0) ** 2 + max(dz, 0.0) ** 2)
    return out + min(max(dxy, dz), 0.0)


@njit(cache=True)
def _segment_hits_box(ax, ay, az, bx, by, bz, lx, ly, lz, hx, hy, hz):
    t0 = 0.0
    t1 = 1.0
    a = (ax, ay, az)
    d = (bx - ax, by - ay, bz - az)
    lo = (lx, ly, lz)
    hi = (hx, hy, hz)
    for k in range(3):
        if d[k] == 0.0:
            if a[k] < lo[k] or a[k] > hi[k]:
                return False
        else:
            u = (lo[k] - a[k]) / d[k]
            v = (hi[k] - a[k]) / d[k]
            if u > v:
                u, v = v, u
            t0 = max(t0, u)
            t1 = min(t1, v)
            if t0 > t1:
                return False
    return True


@njit(cache=True)
def _record_isl(ev_fc, ev_ic, ev_nc, c, t, kind, idx, obs, other, x, y, z, depth):
    """Record an event in island c's slice of the per-island event buffers (a full slice counts
    the event as dropped in ev_nc[c, 1])."""
    cap = ev_fc.shape[0] // ev_nc.shape[0]
    m = ev_nc[c, 0]
    if m < cap:
        k = c * cap + m
        ev_fc[k, 0] = t
        ev_fc[k, 1] = x
        ev_fc[k, 2] = y
        ev_fc[k, 3] = z
        ev_fc[k, 4] = depth
        ev_ic[k, 0] = kind
        ev_ic[k, 1] = idx
        ev_ic[k, 2] = obs
        ev_ic[k, 3] = other
        ev_nc[c, 0] = m + 1
    else:
        ev_nc[c, 1] += 1


@njit(cache=True, inline="always")
def _floor_contact(vx, vy, vz, z, half, floor, mu, dt):
    """Inelastic floor contact on a velocity (after the free update); returns (hit, v_in, vx, vy,
    vz). (Scalars, not a (3,) array: an array argument costs numba's reference counting ~20 ns
    per call, here per body and step.)"""
    if z + vz * dt >= floor + half:
        return False, 0.0, vx, vy, vz
    v_in = -vz
    if v_in > 0.0:
        vz = 0.0
        vt = math.sqrt(vx * vx + vy * vy)
        dv = mu * v_in
        if vt <= dv:
            vx = 0.0
            vy = 0.0
        else:
            s = 1.0 - dv / vt
            vx *= s
            vy *= s
    return True, v_in, vx, vy, vz


@njit(cache=True, nogil=True)
def _island_steps(
    X, P, pof, Y, Q, cmd, S, box_lo, box_hi, wc, gust, B, bseq, gp, noise, row0, cnt0, period,
    pairs, tension, taut, slack_since, dforce, wind_out, coll, pair_coll, ev_fc, ev_ic, ev_nc,
    isl, c0, c1, steps,
):  # fmt: skip
    """``steps`` physics steps of the islands c0:c1 (row c of ``isl``: drones d0:d1, payloads
    p0:p1, drone pairs m0:m1 that share no cable or pair with the rest of the world), one island
    after the other, each from time S[S_T].

    The island's gusts are updated at the wind updates (every ``period`` steps, the first after
    ``cnt0`` steps) from the noise rows row0, row0 + 1, ...; ``bseq[u]`` holds the blower speeds
    after the u-th update (:func:`_wind_prepass`). Island c's events go to its own slice of
    ``ev_fc``/``ev_ic`` (count in ``ev_nc[c]``). Writes only the islands' rows, so disjoint island
    ranges may run in parallel.
    """
    n = X.shape[0]
    npay = Y.shape[0]
    nb = box_lo.shape[0]
    dt = S[S_DT]
    g = S[S_G]
    rho = S[S_RHO]
    kc = S[S_K]
    cc = S[S_C]
    floor = S[S_FLOOR]
    ceil = S[S_CEIL]
    mu = S[S_MU]
    crash = S[S_CRASH]
    pf = np.zeros((npay, 3))
    idt = 1.0 / dt
    c_ceil = nb
    has_ceil = ceil < math.inf
    c_floor = nb + 1
    c_drone = nb + 2
    for c in range(c0, c1):
        d0, d1, p0, p1, m0, m1 = isl[c, 0], isl[c, 1], isl[c, 2], isl[c, 3], isl[c, 4], isl[c, 5]
        cnt = cnt0
        nrow = row0
        u = 0
        t = S[S_T]
        for _ in range(steps):
            if cnt <= 0:
                if gp[0] != 0.0:
                    r = noise[nrow]
                    for b in range(d0, d1):
                        for k in range(3):
                            gust[b, k] = gp[1] * gust[b, k] + r[3 * b + k] * gp[2 + k]
                    for b in range(n + p0, n + p1):
                        for k in range(3):
                            gust[b, k] = gp[1] * gust[b, k] + r[3 * b + k] * gp[2 + k]
                nrow += 1
                u += 1
                cnt = period
            cnt -= 1
            for j in range(p0, p1):
                pf[j, 0] = pf[j, 1] = pf[j, 2] = 0.0
            # --- cables -------------------------------------------------------------------------
            for i in range(d0, d1):
                j = pof[i]
                dx = Y[j, 0] - X[i, 0]
                dy = Y[j, 1] - X[i, 1]
                dz = Y[j, 2] - X[i, 2]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                T = 0.0
                if d > P[i, P_LEN] and d > 0.0:
                    idd = 1.0 / d
                    qx, qy, qz = dx * idd, dy * idd, dz * idd
                    ddot = (
                        (Y[j, 3] - X[i, 3]) * qx
                        + (Y[j, 4] - X[i, 4]) * qy
                        + (Y[j, 5] - X[i, 5]) * qz
                    )
                    T = kc * (d - P[i, P_LEN]) + cc * ddot
                    if T < 0.0:
                        T = 0.0
                    tension[i] = T
                    is_taut = True
                else:
                    qx = qy = qz = 0.0
                    tension[i] = 0.0
                    is_taut = False
                # a slack event: taut → slack while both ends are airborne, lasting ≥ S_SLACK
                if is_taut:
                    slack_since[i] = np.nan
                elif taut[i] and X[i, X_CONTACT] == 0.0 and Y[j, Y_CONTACT] == 0.0:
                    slack_since[i] = t
                elif slack_since[i] == slack_since[i] and t - slack_since[i] >= S[S_SLACK] - 1e-12:
                    _record_isl(
                        ev_fc,
                        ev_ic,
                        ev_nc,
                        c,
                        slack_since[i],
                        EV_SLACK,
                        i,
                        -1,
                        j,
                        X[i, 0],
                        X[i, 1],
                        X[i, 2],
                        t - slack_since[i],
                    )
                    slack_since[i] = np.nan
                taut[i] = is_taut
                # force on drone i: T q; on its payload: -T q
                dforce[i, 0] = T * qx
                dforce[i, 1] = T * qy
                dforce[i, 2] = T * qz
                pf[j, 0] -= T * qx
                pf[j, 1] -= T * qy
                pf[j, 2] -= T * qz
            # --- drones -------------------------------------------------------------------------
            for i in range(d0, d1):
                m = P[i, P_M]
                # the wind at the drone (_wind, written out: no array arguments per body)
                w0, w1, w2 = wc[0] + gust[i, 0], wc[1] + gust[i, 1], wc[2] + gust[i, 2]
                for kb in range(B.shape[0]):
                    sb = bseq[u, kb] * box_profile(
                        X[i, 0], X[i, 1], X[i, 2], B[kb, 0], B[kb, 1], B[kb, 2], B[kb, 3],
                        B[kb, 4], B[kb, 5], B[kb, 9],
                    )  # fmt: skip
                    if sb != 0.0:
                        w0 += sb * B[kb, 6]
                        w1 += sb * B[kb, 7]
                        w2 += sb * B[kb, 8]
                wind_out[i, 0] = w0
                wind_out[i, 1] = w1
                wind_out[i, 2] = w2
                rx = X[i, 3] - w0
                ry = X[i, 4] - w1
                rz = X[i, 5] - w2
                kd = -0.5 * rho * P[i, P_CDA] * math.sqrt(rx * rx + ry * ry + rz * rz)
                dforce[i, 0] += kd * rx
                dforce[i, 1] += kd * ry
                dforce[i, 2] += kd * rz - m * g
                # motor lag
                a = P[i, P_ALPHA]
                fc = min(max(cmd[i, 0], 0.0), P[i, P_FMAX])
                X[i, X_F] += a * (fc - X[i, X_F])
                for k in range(3):
                    tm = P[i, P_TMAX + k]
                    tc = min(max(cmd[i, 1 + k], -tm), tm)
                    X[i, X_TAU + k] += a * (tc - X[i, X_TAU + k])
                if P[i, P_FIXED] != 0.0:
                    X[i, 3] = X[i, 4] = X[i, 5] = 0.0
                    X[i, X_ACC] = X[i, X_ACC + 1] = X[i, X_ACC + 2] = 0.0
                    X[i, 10] = X[i, 11] = X[i, 12] = 0.0
                    continue
                qw, qx, qy, qz = X[i, 6], X[i, 7], X[i, 8], X[i, 9]
                # R e3 (third column)
                f = X[i, X_F]
                ux = 2.0 * (qx * qz + qw * qy)
                uy = 2.0 * (qy * qz - qw * qx)
                uz = 1.0 - 2.0 * (qx * qx + qy * qy)
                v0x, v0y, v0z = X[i, 3], X[i, 4], X[i, 5]
                hm = P[i, P_DTM]
                vx = v0x + (f * ux + dforce[i, 0]) * hm
                vy = v0y + (f * uy + dforce[i, 1]) * hm
                vz = v0z + (f * uz + dforce[i, 2]) * hm
                half = 0.5 * P[i, P_H]
                hit, v_in, vx, vy, vz = _floor_contact(vx, vy, vz, X[i, 2], half, floor, mu, dt)
                if hit:
                    # the contact force belongs to the disturbance (all but the thrust)
                    dforce[i, 0] = m * (vx - v0x) / dt - f * ux
                    dforce[i, 1] = m * (vy - v0y) / dt - f * uy
                    dforce[i, 2] = m * (vz - v0z) / dt - f * uz
                    if coll[i, c_floor] == 0 and v_in > crash:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_DRONE,
                            i,
                            c_floor,
                            -1,
                            X[i, 0],
                            X[i, 1],
                            X[i, 2],
                            -v_in,
                        )
                    coll[i, c_floor] = 1
                else:
                    coll[i, c_floor] = 0
                X[i, X_ACC] = (vx - v0x) * idt
                X[i, X_ACC + 1] = (vy - v0y) * idt
                X[i, X_ACC + 2] = (vz - v0z) * idt
                X[i, 3], X[i, 4], X[i, 5] = vx, vy, vz
                X[i, 0] += vx * dt
                X[i, 1] += vy * dt
                X[i, 2] += vz * dt
                # rotation, eq. (28)
                Jx, Jy, Jz = P[i, P_J], P[i, P_J + 1], P[i, P_J + 2]
                p_, q_, r_ = X[i, 10], X[i, 11], X[i, 12]
                if hit:
                    X[i, 2] = floor + half
                    X[i, X_CONTACT] = 1.0
                    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
                    X[i, 6] = math.cos(0.5 * yaw)
                    X[i, 7] = 0.0
                    X[i, 8] = 0.0
                    X[i, 9] = math.sin(0.5 * yaw)
                    X[i, 10] = X[i, 11] = X[i, 12] = 0.0
                else:
                    X[i, X_CONTACT] = 0.0
                    p_ += (X[i, X_TAU] - (Jz - Jy) * q_ * r_) * P[i, P_DTJ]
                    q_ += (X[i, X_TAU + 1] - (Jx - Jz) * r_ * p_) * P[i, P_DTJ + 1]
                    r_ += (X[i, X_TAU + 2] - (Jy - Jx) * p_ * q_) * P[i, P_DTJ + 2]
                    X[i, 10], X[i, 11], X[i, 12] = p_, q_, r_
                    wn = math.sqrt(p_ * p_ + q_ * q_ + r_ * r_)
                    if wn > 1e-12:
                        h = 0.5 * wn * dt
                        if h < 0.02:  # Taylor to h⁶: exact to rounding, no sin/cos calls
                            cw, sc = cos_sinc_small(h)
                            s = 0.5 * dt * sc
                        else:
                            s = math.sin(h) / wn
                            cw = math.cos(h)
                        dw, dx_, dy_, dz_ = cw, p_ * s, q_ * s, r_ * s
                        nw = qw * dw - qx * dx_ - qy * dy_ - qz * dz_
                        nx = qw * dx_ + qx * dw + qy * dz_ - qz * dy_
                        ny = qw * dy_ - qx * dz_ + qy * dw + qz * dx_
                        nz = qw * dz_ + qx * dy_ - qy * dx_ + qz * dw
                        inn = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
                        X[i, 6], X[i, 7], X[i, 8], X[i, 9] = nw * inn, nx * inn, ny * inn, nz * inn
            # --- payloads -----------------------------------------------------------------------
            for j in range(p0, p1):
                m = Q[j, Q_M]
                b_ = n + j
                w0, w1, w2 = wc[0] + gust[b_, 0], wc[1] + gust[b_, 1], wc[2] + gust[b_, 2]
                for kb in range(B.shape[0]):
                    sb = bseq[u, kb] * box_profile(
                        Y[j, 0], Y[j, 1], Y[j, 2], B[kb, 0], B[kb, 1], B[kb, 2], B[kb, 3],
                        B[kb, 4], B[kb, 5], B[kb, 9],
                    )  # fmt: skip
                    if sb != 0.0:
                        w0 += sb * B[kb, 6]
                        w1 += sb * B[kb, 7]
                        w2 += sb * B[kb, 8]
                wind_out[n + j, 0] = w0
                wind_out[n + j, 1] = w1
                wind_out[n + j, 2] = w2
                rx = Y[j, 3] - w0
                ry = Y[j, 4] - w1
                rz = Y[j, 5] - w2
                kd = -0.5 * rho * Q[j, Q_CDA] * math.sqrt(rx * rx + ry * ry + rz * rz)
                v0x, v0y, v0z = Y[j, 3], Y[j, 4], Y[j, 5]
                hm = Q[j, Q_DTM]
                vx = v0x + (pf[j, 0] + kd * rx) * hm
                vy = v0y + (pf[j, 1] + kd * ry) * hm
                vz = v0z + (pf[j, 2] + kd * rz - m * g) * hm
                hit, v_in, vx, vy, vz = _floor_contact(
                    vx, vy, vz, Y[j, 2], Q[j, Q_R], floor, mu, dt
                )
                row = n + j
                if hit:
                    if coll[row, c_floor] == 0 and v_in > crash:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_PAYLOAD,
                            j,
                            c_floor,
                            -1,
                            Y[j, 0],
                            Y[j, 1],
                            Y[j, 2],
                            -v_in,
                        )
                    coll[row, c_floor] = 1
                else:
                    coll[row, c_floor] = 0
                Y[j, Y_ACC] = (vx - v0x) * idt
                Y[j, Y_ACC + 1] = (vy - v0y) * idt
                Y[j, Y_ACC + 2] = (vz - v0z) * idt
                Y[j, 3], Y[j, 4], Y[j, 5] = vx, vy, vz
                Y[j, 0] += vx * dt
                Y[j, 1] += vy * dt
                Y[j, 2] += vz * dt
                if hit:
                    Y[j, 2] = floor + Q[j, Q_R]
                    Y[j, Y_CONTACT] = 1.0
                else:
                    Y[j, Y_CONTACT] = 0.0
            # --- collision events (rising edges per body/obstacle pair) ------------------------
            for i in range(d0, d1):
                half = 0.5 * P[i, P_H]
                r = P[i, P_R]
                for b in range(nb):
                    dd = _box_cylinder(
                        X[i, 0],
                        X[i, 1],
                        X[i, 2],
                        r,
                        half,
                        box_lo[b, 0],
                        box_lo[b, 1],
                        box_lo[b, 2],
                        box_hi[b, 0],
                        box_hi[b, 1],
                        box_hi[b, 2],
                    )
                    now = 1 if dd < 0.0 else 0
                    if now and not coll[i, b]:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_DRONE,
                            i,
                            b,
                            -1,
                            X[i, 0],
                            X[i, 1],
                            X[i, 2],
                            dd,
                        )
                    coll[i, b] = now
                    j = pof[i]
                    hitc = _segment_hits_box(
                        X[i, 0],
                        X[i, 1],
                        X[i, 2],
                        Y[j, 0],
                        Y[j, 1],
                        Y[j, 2],
                        box_lo[b, 0],
                        box_lo[b, 1],
                        box_lo[b, 2],
                        box_hi[b, 0],
                        box_hi[b, 1],
                        box_hi[b, 2],
                    )
                    row = n + npay + i
                    if hitc and not coll[row, b]:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_CABLE,
                            i,
                            b,
                            j,
                            X[i, 0],
                            X[i, 1],
                            X[i, 2],
                            0.0,
                        )
                    coll[row, b] = 1 if hitc else 0
                if has_ceil:  # (no ceiling: nothing can touch it, and coll stays 0)
                    dc = ceil - (X[i, 2] + half)
                    now = 1 if dc < 0.0 else 0
                    if now and not coll[i, c_ceil]:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_DRONE,
                            i,
                            c_ceil,
                            -1,
                            X[i, 0],
                            X[i, 1],
                            X[i, 2],
                            dc,
                        )
                    coll[i, c_ceil] = now
                    j = pof[i]
                    row = n + npay + i
                    now = 1 if max(X[i, 2], Y[j, 2]) > ceil else 0
                    if now and not coll[row, c_ceil]:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_CABLE,
                            i,
                            c_ceil,
                            j,
                            X[i, 0],
                            X[i, 1],
                            X[i, 2],
                            0.0,
                        )
                    coll[row, c_ceil] = now
            for j in range(p0, p1):
                r = Q[j, Q_R]
                row = n + j
                for b in range(nb):
                    dd = (
                        _box_point(
                            Y[j, 0],
                            Y[j, 1],
                            Y[j, 2],
                            box_lo[b, 0],
                            box_lo[b, 1],
                            box_lo[b, 2],
                            box_hi[b, 0],
                            box_hi[b, 1],
                            box_hi[b, 2],
                        )
                        - r
                    )
                    now = 1 if dd < 0.0 else 0
                    if now and not coll[row, b]:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_PAYLOAD,
                            j,
                            b,
                            -1,
                            Y[j, 0],
                            Y[j, 1],
                            Y[j, 2],
                            dd,
                        )
                    coll[row, b] = now
                if has_ceil:  # (no ceiling: nothing can touch it, and coll stays 0)
                    dc = ceil - (Y[j, 2] + r)
                    now = 1 if dc < 0.0 else 0
                    if now and not coll[row, c_ceil]:
                        _record_isl(
                            ev_fc,
                            ev_ic,
                            ev_nc,
                            c,
                            t,
                            EV_PAYLOAD,
                            j,
                            c_ceil,
                            -1,
                            Y[j, 0],
                            Y[j, 1],
                            Y[j, 2],
                            dc,
                        )
                    coll[row, c_ceil] = now
            for m_ in range(m0, m1):
                a_ = pairs[m_, 0]
                b_ = pairs[m_, 1]
                ex = X[a_, 0] - X[b_, 0]
                ey = X[a_, 1] - X[b_, 1]
                e2 = ex * ex + ey * ey
                lim = 1.000001 * (P[a_, P_R] + P[b_, P_R])
                if e2 > lim * lim:  # clear apart sideways: dxy > 0 beyond rounding, no sqrt
                    pair_coll[m_] = 0
                    continue
                dxy = math.sqrt(e2) - P[a_, P_R] - P[b_, P_R]
                dzz = abs(X[a_, 2] - X[b_, 2]) - 0.5 * (P[a_, P_H] + P[b_, P_H])
                dd = max(dxy, dzz)
                now = 1 if dd < 0.0 else 0
                if now and not pair_coll[m_]:
                    _record_isl(
                        ev_fc,
                        ev_ic,
                        ev_nc,
                        c,
                        t,
                        EV_DRONE,
                        a_,
                        c_drone,
                        b_,
                        X[a_, 0],
                        X[a_, 1],
                        X[a_, 2],
                        dd,
                    )
                    _record_isl(
                        ev_fc,
                        ev_ic,
                        ev_nc,
                        c,
                        t,
                        EV_DRONE,
                        b_,
                        c_drone,
                        a_,
                        X[b_, 0],
                        X[b_, 1],
                        X[b_, 2],
                        dd,
                    )
                pair_coll[m_] = now
            t = t + dt


@njit(cache=True, nogil=True)
def _wind_prepass(noise, nstate, bu, bp, bspeed, gp, ng, steps):
    """The serial part of the wind for up to ``steps`` steps: how many steps the noise block
    allows (an update needs a fresh row), the blower speeds after each update (shared by every
    island), and the advanced counters. Returns (steps, row0, cnt0, bseq) and updates nstate,
    bu and bspeed to their values after those steps."""
    row0 = nstate[0]
    cnt0 = nstate[1]
    cnt = cnt0
    row = row0
    done = 0
    for _ in range(steps):
        if cnt <= 0:
            if row >= noise.shape[0]:
                break
            row += 1
            cnt = nstate[2]
        cnt -= 1
        done += 1
    nupd = row - row0
    bseq = np.empty((nupd + 1, bu.shape[0]))
    bseq[0, :] = bspeed
    off = ng if gp[0] != 0.0 else 0
    for u in range(nupd):
        r = noise[row0 + u]
        for k in range(bu.shape[0]):
            bu[k] = bp[k, 0] * bu[k] + bp[k, 1] * r[off + k]
            phi = 0.5 * (1.0 + math.erf(bu[k] * 0.7071067811865476))
            bspeed[k] = bp[k, 2] + bp[k, 3] * phi
        bseq[u + 1, :] = bspeed
    nstate[0] = row
    nstate[1] = cnt
    return done, row0, cnt0, bseq


@njit(cache=True, nogil=True)
def _merge_events(isl, ev_fc, ev_ic, ev_nc, ev_f, ev_i, ev_n):
    """Move the islands' events into the world's buffer, ordered by time and, at equal times,
    by island (each island's own order kept): the same order however the islands were run."""
    C = isl.shape[0]
    total = 0
    for c in range(C):
        total += ev_nc[c, 0]
        ev_n[1] += ev_nc[c, 1]
    if total == 0:
        ev_nc[:, 1] = 0
        return
    cap = ev_fc.shape[0] // C
    ts = np.empty(total)
    src = np.empty(total, dtype=np.int64)
    m = 0
    for c in range(C):
        for e in range(ev_nc[c, 0]):
            ts[m] = ev_fc[c * cap + e, 0]
            src[m] = c * cap + e
            m += 1
    order = np.argsort(ts, kind="mergesort")
    for q in range(total):
        s = src[order[q]]
        k = ev_n[0]
        if k < ev_f.shape[0]:
            for col in range(5):
                ev_f[k, col] = ev_fc[s, col]
            for col in range(4):
                ev_i[k, col] = ev_ic[s, col]
            ev_n[0] = k + 1
        else:
            ev_n[1] += 1
    ev_nc[:, :] = 0


@njit(cache=True, nogil=True)
def run_steps(
    X, P, pof, Y, Q, cmd, S, box_lo, box_hi, wc, gust, B, bspeed, bu, gp, bp, noise, nstate,
    pairs, tension, taut, slack_since, dforce, wind_out, coll, pair_coll, ev_f, ev_i, ev_n,
    isl, ev_fc, ev_ic, ev_nc, steps,
):  # fmt: skip
    """Advance the world up to ``steps`` physics steps with the commands ``cmd`` (n, 4) held,
    island by island (rows of ``isl``: drones d0:d1, payloads p0:p1, pairs m0:m1).

    Gusts and blower speeds are updated every nstate[2] steps from row nstate[0] of ``noise``
    (nstate[1] counts down to the next update). Returns the steps done: fewer than asked when the
    noise block runs out at an update (the caller refills it and calls again).
    """
    steps, row0, cnt0, bseq = _wind_prepass(
        noise, nstate, bu, bp, bspeed, gp, gust.shape[0] * 3, steps
    )
    _island_steps(
        X, P, pof, Y, Q, cmd, S, box_lo, box_hi, wc, gust, B, bseq, gp, noise, row0, cnt0,
        nstate[2], pairs, tension, taut, slack_since, dforce, wind_out, coll, pair_coll, ev_fc,
        ev_ic, ev_nc, isl, 0, isl.shape[0], steps,
    )  # fmt: skip
    return _finish(S, steps, isl, ev_fc, ev_ic, ev_nc, ev_f, ev_i, ev_n)


@njit(cache=True, nogil=True, parallel=True)
def run_steps_parallel(
    X, P, pof, Y, Q, cmd, S, box_lo, box_hi, wc, gust, B, bspeed, bu, gp, bp, noise, nstate,
    pairs, tension, taut, slack_since, dforce, wind_out, coll, pair_coll, ev_f, ev_i, ev_n,
    isl, ev_fc, ev_ic, ev_nc, steps,
):  # fmt: skip
    """:func:`run_steps` with the islands split into nstate[3] contiguous ranges run on numba's
    threads: the same result, bit for bit and event for event, whatever that number."""
    steps, row0, cnt0, bseq = _wind_prepass(
        noise, nstate, bu, bp, bspeed, gp, gust.shape[0] * 3, steps
    )
    C = isl.shape[0]
    T = max(1, min(nstate[3], C))
    for k in prange(T):
        _island_steps(
            X, P, pof, Y, Q, cmd, S, box_lo, box_hi, wc, gust, B, bseq, gp, noise, row0, cnt0,
            nstate[2], pairs, tension, taut, slack_since, dforce, wind_out, coll, pair_coll, ev_fc,
            ev_ic, ev_nc, isl, k * C // T, (k + 1) * C // T, steps,
        )  # fmt: skip
    return _finish(S, steps, isl, ev_fc, ev_ic, ev_nc, ev_f, ev_i, ev_n)


@njit(cache=True, nogil=True)
def _finish(S, steps, isl, ev_fc, ev_ic, ev_nc, ev_f, ev_i, ev_n):
    """After the islands: the clock (advanced as each island did, step by step) and the events."""
    t = S[S_T]
    dt = S[S_DT]
    for _ in range(steps):
        t = t + dt
    S[S_T] = t
    _merge_events(isl, ev_fc, ev_ic, ev_nc, ev_f, ev_i, ev_n)
    return steps


# --- packed entry point: three flat buffers instead of ~30 arrays (call overhead ~1 µs) ------

FLOATS = (
    ("X", 2), ("P", 2), ("Y", 2), ("Q", 2), ("cmd", 2), ("S", 1), ("box_lo", 2), ("box_hi", 2),
    ("wc", 1), ("gust", 2), ("B", 2), ("bspeed", 1), ("bu", 1), ("gp", 1), ("bp", 2),
    ("noise", 2), ("tension", 1), ("slack_since", 1), ("dforce", 2), ("wind_out", 2), ("ev_f", 2),
    ("ev_fc", 2),
)  # fmt: skip
INTS = (
    ("pof", 1), ("nstate", 1), ("pairs", 2), ("ev_i", 2), ("ev_n", 1), ("isl", 2), ("ev_ic", 2),
    ("ev_nc", 2),
)  # fmt: skip
INT8S = (("taut", 1), ("coll", 2), ("pair_coll", 1))
# rows of the layout L (FLOATS, then INTS, then INT8S)
(L_X, L_P, L_Y, L_Q, L_CMD, L_S, L_BOX_LO, L_BOX_HI, L_WC, L_GUST, L_B, L_BSPEED, L_BU, L_GP,
 L_BP, L_NOISE, L_TENSION, L_SLACK_SINCE, L_DFORCE, L_WIND_OUT, L_EV_F, L_EV_FC,
 L_POF, L_NSTATE, L_PAIRS, L_EV_I, L_EV_N, L_ISL, L_EV_IC, L_EV_NC,
 L_TAUT, L_COLL, L_PAIR_COLL) = range(33)  # fmt: skip


@njit(cache=True, inline="always")
def _v2(buf, L, k):
    o = L[k, 0]
    return buf[o : o + L[k, 1] * L[k, 2]].reshape((L[k, 1], L[k, 2]))


@njit(cache=True, inline="always")
def _v1(buf, L, k):
    o = L[k, 0]
    return buf[o : o + L[k, 1]]


@njit(cache=True, inline="always")
def _unpack(F, IB, C, L):
    """:func:`run_steps`'s arrays, as views of the flat buffers, in its argument order."""
    return (
        _v2(F, L, L_X), _v2(F, L, L_P), _v1(IB, L, L_POF), _v2(F, L, L_Y), _v2(F, L, L_Q),
        _v2(F, L, L_CMD), _v1(F, L, L_S), _v2(F, L, L_BOX_LO), _v2(F, L, L_BOX_HI),
        _v1(F, L, L_WC), _v2(F, L, L_GUST), _v2(F, L, L_B), _v1(F, L, L_BSPEED),
        _v1(F, L, L_BU), _v1(F, L, L_GP), _v2(F, L, L_BP), _v2(F, L, L_NOISE),
        _v1(IB, L, L_NSTATE), _v2(IB, L, L_PAIRS), _v1(F, L, L_TENSION), _v1(C, L, L_TAUT),
        _v1(F, L, L_SLACK_SINCE), _v2(F, L, L_DFORCE), _v2(F, L, L_WIND_OUT), _v2(C, L, L_COLL),
        _v1(C, L, L_PAIR_COLL), _v2(F, L, L_EV_F), _v2(IB, L, L_EV_I), _v1(IB, L, L_EV_N),
        _v2(IB, L, L_ISL), _v2(F, L, L_EV_FC), _v2(IB, L, L_EV_IC), _v2(IB, L, L_EV_NC),
    )  # fmt: skip


@njit(cache=True, nogil=True)
def run_packed(F, IB, C, L, steps):
    """:func:`run_steps` on views of the flat buffers F (float64), IB (int64), C (int8); row k of
    L = (offset, rows, cols) of the k-th array of FLOATS + INTS + INT8S."""
    return run_steps(*_unpack(F, IB, C, L), steps)


@njit(cache=True, nogil=True)
def run_packed_parallel(F, IB, C, L, steps):
    """:func:`run_steps_parallel` on the flat buffers (as :func:`run_packed`)."""
    return run_steps_parallel(*_unpack(F, IB, C, L), steps)
