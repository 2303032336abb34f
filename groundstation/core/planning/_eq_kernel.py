"""numba kernel of :func:`groundstation.core.planning.equilibrium.hanging_equilibrium_many`.

The same active-set enumeration as the vectorised numpy path (singles, pairs, triples' upper
then lower points, in that order; the first best candidate wins), the same tolerances, the same
least-squares tension solve on the active cables and the same failure causes, one configuration
at a time in compiled loops: no temporaries, so a batch of 40 costs tens of µs instead of the
numpy path's fixed ~0.7 ms of array overhead. Tests compare the two paths.

Two shortcuts that do not change the answer: a candidate's score is computed before its
feasibility (one that cannot beat the best so far is not checked against the n balls), and the
previous configuration's winning active set is scored first (consecutive samples of a plan are
close, so the best is usually found at once and almost every other candidate is dismissed by its
score). Candidates carry their enumeration index, and a tie goes to the lower index, so the
winner is the numpy path's "first best" whatever order they are looked at in. Compiled with
``nogil``: a 30-drone check on a worker thread leaves the caller's thread running.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

FEAS_TOL = 1e-7
DEGEN = 1e-9


@njit(cache=True, nogil=True)
def _feasible(px, py, pz, X, L, n, last):
    """p lies in every ball. ``last[0]``: the ball that refused the previous candidate, tried
    first (neighbouring candidates tend to fail on the same ball)."""
    m0 = last[0]
    vx = px - X[m0, 0]
    vy = py - X[m0, 1]
    vz = pz - X[m0, 2]
    if not math.sqrt(vx * vx + vy * vy + vz * vz) <= L[m0] + FEAS_TOL:
        return False
    for m in range(n):
        vx = px - X[m, 0]
        vy = py - X[m, 1]
        vz = pz - X[m, 2]
        if not math.sqrt(vx * vx + vy * vy + vz * vz) <= L[m] + FEAS_TOL:
            last[0] = m
            return False
    return True


@njit(cache=True, nogil=True)
def _pair_point(X, L, i, j, d):
    """(ok, p): the extreme point along d of the circle where balls i and j meet."""
    ex = X[j, 0] - X[i, 0]
    ey = X[j, 1] - X[i, 1]
    ez = X[j, 2] - X[i, 2]
    D = math.sqrt(ex * ex + ey * ey + ez * ez)
    if not D > DEGEN:
        return False, 0.0, 0.0, 0.0
    ux, uy, uz = ex / D, ey / D, ez / D
    a = (D * D + L[i] * L[i] - L[j] * L[j]) / (2 * D)
    r2 = L[i] * L[i] - a * a
    if r2 < -FEAS_TOL:
        return False, 0.0, 0.0, 0.0
    du = d[0] * ux + d[1] * uy + d[2] * uz
    wx, wy, wz = d[0] - du * ux, d[1] - du * uy, d[2] - du * uz
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    if wn > 1e-12:
        wx, wy, wz = wx / wn, wy / wn, wz / wn
    else:  # d along the centre line: any point of the circle
        if abs(ux) < 0.9:
            ax, ay, az = 1.0, 0.0, 0.0
        else:
            ax, ay, az = 0.0, 1.0, 0.0
        wx = uy * az - uz * ay
        wy = uz * ax - ux * az
        wz = ux * ay - uy * ax
        wn = math.sqrt(wx * wx + wy * wy + wz * wz)
        if wn > 0:
            wx, wy, wz = wx / wn, wy / wn, wz / wn
    r = math.sqrt(max(r2, 0.0))
    return True, X[i, 0] + a * ux + r * wx, X[i, 1] + a * uy + r * wy, X[i, 2] + a * uz + r * wz


@njit(cache=True, nogil=True)
def _triple_point(X, L, i, j, k, sgn):
    """(ok, p): the upper (sgn 1) or lower (sgn −1) point where balls i, j and k meet."""
    ex = X[j, 0] - X[i, 0]
    ey = X[j, 1] - X[i, 1]
    ez = X[j, 2] - X[i, 2]
    dab = math.sqrt(ex * ex + ey * ey + ez * ez)
    if not dab > DEGEN:
        return False, 0.0, 0.0, 0.0
    ex, ey, ez = ex / dab, ey / dab, ez / dab
    vx = X[k, 0] - X[i, 0]
    vy = X[k, 1] - X[i, 1]
    vz = X[k, 2] - X[i, 2]
    ii = ex * vx + ey * vy + ez * vz
    fx, fy, fz = vx - ii * ex, vy - ii * ey, vz - ii * ez
    jn = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not jn > DEGEN:
        return False, 0.0, 0.0, 0.0
    fx, fy, fz = fx / jn, fy / jn, fz / jn
    jj = fx * vx + fy * vy + fz * vz
    if not abs(jj) > DEGEN:  # collinear to rounding (huge coordinates)
        return False, 0.0, 0.0, 0.0
    gx = ey * fz - ez * fy
    gy = ez * fx - ex * fz
    gz = ex * fy - ey * fx
    r1, rb, rc = L[i], L[j], L[k]
    x = (r1 * r1 - rb * rb + dab * dab) / (2 * dab)
    y = (r1 * r1 - rc * rc + ii * ii + jj * jj) / (2 * jj) - (ii / jj) * x
    z2 = r1 * r1 - x * x - y * y
    if z2 < -FEAS_TOL * (1.0 + r1):
        return False, 0.0, 0.0, 0.0
    z = sgn * math.sqrt(max(z2, 0.0))
    return (
        True,
        X[i, 0] + x * ex + y * fx + z * gx,
        X[i, 1] + x * ey + y * fy + z * gy,
        X[i, 2] + x * ez + y * fz + z * gz,
    )


@njit(cache=True, nogil=True)
def _beats(s, idx, best, best_idx):
    """Candidate ``idx`` of score s wins over the best so far (ties: the lower index)."""
    return s > best or (s == best and idx < best_idx)


@njit(cache=True, nogil=True)
def _triple_index(n, i, j, k):
    """Position of triple (i, j, k), i < j < k, in itertools.combinations(range(n), 3) order."""
    q = 0
    for a in range(i):
        m = n - 1 - a
        q += m * (m - 1) // 2
    for b in range(i + 1, j):
        q += n - 1 - b
    return q + k - j - 1


@njit(cache=True, nogil=True)
def equilibrium_kernel(X_all, L_all, F_all, pos, T_out, slack, taut, ok, cause):
    """X_all (B, n, 3), L_all (B, n), F_all (B, 3) → fills pos (B, 3), T_out (B, n),
    slack (B, n), taut (B, n), ok (B,), cause (B, 2)."""
    B = X_all.shape[0]
    n = X_all.shape[1]
    P = n * (n - 1) // 2
    Q = n * (n - 1) * (n - 2) // 6
    d = np.empty(3)
    best_p = np.empty(3)
    act = np.zeros(n, dtype=np.bool_)
    q = np.empty((n, 3))
    M = np.empty((n, n))
    rhs = np.empty(n)
    last = np.zeros(1, dtype=np.int64)
    prev0, prev1, prev2, prev_side = -1, -1, -1, 0  # the previous configuration's winner
    for b in range(B):
        X = X_all[b]
        L = L_all[b]
        F = F_all[b]
        fn = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        no_force = fn <= 1e-12
        if no_force:
            d[0], d[1], d[2] = 0.0, 0.0, -1.0
        else:
            d[0], d[1], d[2] = F[0] / fn, F[1] / fn, F[2] / fn
        best = -np.inf
        best_idx = 1 << 62
        bk0, bk1, bk2 = -1, -1, -1  # active set of the best candidate
        # the previous winner first (a seed: it is looked at again in order below, harmlessly)
        if prev0 >= 0:
            if prev1 < 0:
                good = True
                px = X[prev0, 0] + L[prev0] * d[0]
                py = X[prev0, 1] + L[prev0] * d[1]
                pz = X[prev0, 2] + L[prev0] * d[2]
                idx = prev0
            elif prev2 < 0:
                good, px, py, pz = _pair_point(X, L, prev0, prev1, d)
                i, j = prev0, prev1
                idx = n + i * (2 * n - i - 1) // 2 + (j - i - 1)
            else:
                sgn = 1.0 if prev_side == 0 else -1.0
                good, px, py, pz = _triple_point(X, L, prev0, prev1, prev2, sgn)
                idx = n + P + prev_side * Q + _triple_index(n, prev0, prev1, prev2)
            if good:
                s = px * d[0] + py * d[1] + pz * d[2]
                if _beats(s, idx, best, best_idx) and _feasible(px, py, pz, X, L, n, last):
                    best, best_idx = s, idx
                    best_p[0], best_p[1], best_p[2] = px, py, pz
                    bk0, bk1, bk2 = prev0, prev1, prev2
        side_best = prev_side
        # singles
        idx = 0
        for i in range(n):
            px = X[i, 0] + L[i] * d[0]
            py = X[i, 1] + L[i] * d[1]
            pz = X[i, 2] + L[i] * d[2]
            s = px * d[0] + py * d[1] + pz * d[2]
            if _beats(s, idx, best, best_idx) and _feasible(px, py, pz, X, L, n, last):
                best, best_idx = s, idx
                best_p[0], best_p[1], best_p[2] = px, py, pz
                bk0, bk1, bk2 = i, -1, -1
            idx += 1
        # pairs
        for i in range(n):
            for j in range(i + 1, n):
                good, px, py, pz = _pair_point(X, L, i, j, d)
                if good:
                    s = px * d[0] + py * d[1] + pz * d[2]
                    if _beats(s, idx, best, best_idx) and _feasible(px, py, pz, X, L, n, last):
                        best, best_idx = s, idx
                        best_p[0], best_p[1], best_p[2] = px, py, pz
                        bk0, bk1, bk2 = i, j, -1
                idx += 1
        # triples (i, j, k): both points at once, the upper one indexed before every lower one
        # as in the numpy path; what depends on (i, j) only is computed once
        t = 0  # the triple's position in combinations order
        for i in range(n):
            for j in range(i + 1, n):
                ex = X[j, 0] - X[i, 0]
                ey = X[j, 1] - X[i, 1]
                ez = X[j, 2] - X[i, 2]
                dab = math.sqrt(ex * ex + ey * ey + ez * ez)
                if not dab > DEGEN:
                    t += n - j - 1
                    continue
                ex, ey, ez = ex / dab, ey / dab, ez / dab
                r1, rb = L[i], L[j]
                x = (r1 * r1 - rb * rb + dab * dab) / (2 * dab)
                for k in range(j + 1, n):
                    vx = X[k, 0] - X[i, 0]
                    vy = X[k, 1] - X[i, 1]
                    vz = X[k, 2] - X[i, 2]
                    ii = ex * vx + ey * vy + ez * vz
                    fx, fy, fz = vx - ii * ex, vy - ii * ey, vz - ii * ez
                    jn = math.sqrt(fx * fx + fy * fy + fz * fz)
                    if not jn > DEGEN:
                        t += 1
                        continue
                    fx, fy, fz = fx / jn, fy / jn, fz / jn
                    jj = fx * vx + fy * vy + fz * vz
                    if not abs(jj) > DEGEN:  # collinear to rounding (huge coordinates)
                        t += 1
                        continue
                    rc = L[k]
                    y = (r1 * r1 - rc * rc + ii * ii + jj * jj) / (2 * jj) - (ii / jj) * x
                    z2 = r1 * r1 - x * x - y * y
                    if z2 < -FEAS_TOL * (1.0 + r1):
                        t += 1
                        continue
                    gx = ey * fz - ez * fy
                    gy = ez * fx - ex * fz
                    gz = ex * fy - ey * fx
                    bx = X[i, 0] + x * ex + y * fx
                    by = X[i, 1] + x * ey + y * fy
                    bz = X[i, 2] + x * ez + y * fz
                    z = math.sqrt(max(z2, 0.0))
                    for side in range(2):
                        zs = z if side == 0 else -z
                        px, py, pz = bx + zs * gx, by + zs * gy, bz + zs * gz
                        s = px * d[0] + py * d[1] + pz * d[2]
                        idx = n + P + side * Q + t
                        if _beats(s, idx, best, best_idx) and _feasible(px, py, pz, X, L, n, last):
                            best, best_idx = s, idx
                            best_p[0], best_p[1], best_p[2] = px, py, pz
                            bk0, bk1, bk2 = i, j, k
                            side_best = side
                    t += 1
        if not best > -np.inf:
            prev0 = -1
            ok[b] = False
            pos[b, 0] = pos[b, 1] = pos[b, 2] = np.nan
            for m in range(n):
                T_out[b, m] = np.nan
                slack[b, m] = np.nan
                taut[b, m] = False
            # the pair of balls farthest apart, when some pair does not meet
            gbest = -np.inf
            ci, cj = -1, -1
            for i in range(n):
                for j in range(i + 1, n):
                    ex = X[j, 0] - X[i, 0]
                    ey = X[j, 1] - X[i, 1]
                    ez = X[j, 2] - X[i, 2]
                    gap = math.sqrt(ex * ex + ey * ey + ez * ez) - (L[i] + L[j])
                    if gap > gbest:
                        gbest = gap
                        ci, cj = i, j
            if gbest > 0:
                cause[b, 0], cause[b, 1] = ci, cj
            else:
                cause[b, 0], cause[b, 1] = -1, -1
            continue
        prev0, prev1, prev2, prev_side = bk0, bk1, bk2, side_best
        ok[b] = True
        cause[b, 0], cause[b, 1] = -1, -1
        pos[b, 0], pos[b, 1], pos[b, 2] = best_p[0], best_p[1], best_p[2]
        for m in range(n):
            act[m] = m in (bk0, bk1, bk2)
            vx = best_p[0] - X[m, 0]
            vy = best_p[1] - X[m, 1]
            vz = best_p[2] - X[m, 2]
            dn = math.sqrt(vx * vx + vy * vy + vz * vz)
            slack[b, m] = max(L[m] - dn, 0.0)
            s = dn if dn > 0 else 1.0
            q[m, 0], q[m, 1], q[m, 2] = vx / s, vy / s, vz / s
        # least squares on the active cables: (QᵀQ) T = Qᵀ F, inactive rows pinned to T = 0
        for r in range(n):
            for c in range(n):
                v = 0.0
                if act[r] and act[c]:
                    v = q[r, 0] * q[c, 0] + q[r, 1] * q[c, 1] + q[r, 2] * q[c, 2]
                if r == c:
                    v += 1e-12 + (0.0 if act[c] else 1.0)
                M[r, c] = v
            rhs[r] = (q[r, 0] * F[0] + q[r, 1] * F[1] + q[r, 2] * F[2]) if act[r] else 0.0
        # Gaussian elimination with partial pivoting
        for c in range(n):
            p = c
            for r in range(c + 1, n):
                if abs(M[r, c]) > abs(M[p, c]):
                    p = r
            if p != c:
                for cc in range(n):
                    M[c, cc], M[p, cc] = M[p, cc], M[c, cc]
                rhs[c], rhs[p] = rhs[p], rhs[c]
            for r in range(c + 1, n):
                f = M[r, c] / M[c, c]
                for cc in range(c, n):
                    M[r, cc] -= f * M[c, cc]
                rhs[r] -= f * rhs[c]
        for r in range(n - 1, -1, -1):
            v = rhs[r]
            for cc in range(r + 1, n):
                v -= M[r, cc] * T_out[b, cc]
            T_out[b, r] = v / M[r, r]
        thr = 1e-9 * max(fn, 1e-12)
        for m in range(n):
            t = max(T_out[b, m], 0.0) if act[m] else 0.0
            if no_force:
                t = 0.0
            T_out[b, m] = t
            taut[b, m] = t > thr
