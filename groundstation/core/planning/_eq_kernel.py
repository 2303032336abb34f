"""numba kernel of :func:`groundstation.core.planning.equilibrium.hanging_equilibrium_many`.

**Where the payload hangs** is the maximiser of d·p over the intersection of the cables' balls, a
problem of combinatorial dimension 3 (at most three constraints define the optimum). The kernel
solves it as an LP-type problem (the incremental scheme of Seidel and of Matoušek, Sharir and
Welzl): the optimum of a small working set W of balls (seeded with the previous configuration's
defining set and the lowest single cable) is found by trying its active sets of size 1 to 3; if
it lies outside some other ball, the most violated ball joins W and the new optimum is one of the
active sets that contain it. A few rounds, each O(|W|² + n), instead of the C(n, 3) triples of the
numpy path's enumeration (4060 for 30 drones). When a round finds nothing (no common point, or
round-off), the full enumeration decides, with the numpy path's candidate order and failure
causes. The optimum is unique (an intersection of balls is strictly convex), so both find the
same point up to round-off; tests compare them.

**Tensions** (:func:`cable_tensions`, shared with the numpy path) solve the force balance Σ T_i q_i
= F (eq. 4 at rest) over every cable taut at that point, for the least-norm T ≥ 0. With three or
fewer taut cables in general position that is the unique solution; with more (a symmetric ring or
square: statically indeterminate) it spreads the load evenly instead of putting it on whichever
two or three cables an enumeration happened to reach first.

Compiled with ``nogil``: a 30-drone check on a worker thread leaves the caller's thread running.
Without numba (it is a dependency) the same functions run as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency; plain Python then (slow)

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        return args[0] if args and callable(args[0]) else (lambda f: f)


FEAS_TOL = 1e-7
DEGEN = 1e-9
TIGHT = 1e-3
"""m: a cable this close to its full length at the payload's position may carry tension (a real
cable stretches more than that under load; formations written to 0.1 mm would otherwise hang on
three of their cables by rounding)."""
WMAX = 16
"""Largest working set of the incremental solve before the full enumeration takes over."""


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
def _candidate(X, L, d, i, j, k, side):
    """(ok, p): the candidate point of active set (i), (i, j) or (i, j, k) (side 0 upper)."""
    if j < 0:
        return True, X[i, 0] + L[i] * d[0], X[i, 1] + L[i] * d[1], X[i, 2] + L[i] * d[2]
    if k < 0:
        return _pair_point(X, L, i, j, d)
    return _triple_point(X, L, i, j, k, 1.0 if side == 0 else -1.0)


@njit(cache=True, nogil=True)
def _inside(px, py, pz, X, L, W, w):
    """p lies in every ball of the working set W[:w]."""
    for a in range(w):
        m = W[a]
        vx = px - X[m, 0]
        vy = py - X[m, 1]
        vz = pz - X[m, 2]
        if not math.sqrt(vx * vx + vy * vy + vz * vz) <= L[m] + FEAS_TOL:
            return False
    return True


@njit(cache=True, nogil=True)
def _try(X, L, d, W, w, i, j, k, best, best_p, basis):
    """Score active set (i[, j[, k]]) (both points of a triple); the new best score."""
    for side in range(2 if k >= 0 else 1):
        good, px, py, pz = _candidate(X, L, d, i, j, k, side)
        if good:
            s = px * d[0] + py * d[1] + pz * d[2]
            if s > best and _inside(px, py, pz, X, L, W, w):
                best = s
                best_p[0], best_p[1], best_p[2] = px, py, pz
                basis[0], basis[1], basis[2] = i, j, k
    return best


@njit(cache=True, nogil=True)
def _round(X, L, d, W, w, must, best_p, basis):
    """The best point in every ball of W[:w] over W's active sets (only those containing W[w−1]
    when ``must``); fills best_p and basis (−1 padded). False: none."""
    best = -np.inf
    if must:  # the newcomer j = W[w−1] with none, one or two of the others
        j = W[w - 1]
        best = _try(X, L, d, W, w, j, -1, -1, best, best_p, basis)
        for a in range(w - 1):
            best = _try(X, L, d, W, w, W[a], j, -1, best, best_p, basis)
            for b in range(a + 1, w - 1):
                best = _try(X, L, d, W, w, W[a], W[b], j, best, best_p, basis)
        return best > -np.inf
    for a in range(w):
        best = _try(X, L, d, W, w, W[a], -1, -1, best, best_p, basis)
        for b in range(a + 1, w):
            best = _try(X, L, d, W, w, W[a], W[b], -1, best, best_p, basis)
            for c in range(b + 1, w):
                best = _try(X, L, d, W, w, W[a], W[b], W[c], best, best_p, basis)
    return best > -np.inf


@njit(cache=True, nogil=True)
def _incremental(X, L, d, n, W, w, best_p, basis):
    """The optimum by growing the working set W[:w] (seeded by the caller); False when a round
    finds no point (the full enumeration then decides)."""
    if not _round(X, L, d, W, w, False, best_p, basis):
        return False
    while True:
        worst, jmax = FEAS_TOL, -1
        for m in range(n):
            vx = best_p[0] - X[m, 0]
            vy = best_p[1] - X[m, 1]
            vz = best_p[2] - X[m, 2]
            v = math.sqrt(vx * vx + vy * vy + vz * vz) - L[m]
            if v > worst:
                worst, jmax = v, m
        if jmax < 0:
            return True
        if w == W.shape[0]:
            return False
        W[w] = jmax
        w += 1
        if not _round(X, L, d, W, w, True, best_p, basis):
            return False


@njit(cache=True, nogil=True)
def _enumerate(X, L, d, n, best_p, basis):
    """Every active set in the numpy path's order (singles, pairs, triples upper then lower;
    the first best wins); False when no candidate lies in every ball."""
    last = np.zeros(1, dtype=np.int64)
    best = -np.inf
    best_idx = 1 << 62
    P = n * (n - 1) // 2
    Q = n * (n - 1) * (n - 2) // 6
    idx = 0
    for i in range(n):
        px = X[i, 0] + L[i] * d[0]
        py = X[i, 1] + L[i] * d[1]
        pz = X[i, 2] + L[i] * d[2]
        s = px * d[0] + py * d[1] + pz * d[2]
        if s > best and _feasible(px, py, pz, X, L, n, last):
            best, best_idx = s, idx
            best_p[0], best_p[1], best_p[2] = px, py, pz
            basis[0], basis[1], basis[2] = i, -1, -1
        idx += 1
    for i in range(n):
        for j in range(i + 1, n):
            good, px, py, pz = _pair_point(X, L, i, j, d)
            if good:
                s = px * d[0] + py * d[1] + pz * d[2]
                if s > best and _feasible(px, py, pz, X, L, n, last):
                    best, best_idx = s, idx
                    best_p[0], best_p[1], best_p[2] = px, py, pz
                    basis[0], basis[1], basis[2] = i, j, -1
            idx += 1
    t = 0
    for i in range(n):
        for j in range(i + 1, n):
            for k in range(j + 1, n):
                for side in range(2):
                    good, px, py, pz = _triple_point(X, L, i, j, k, 1.0 if side == 0 else -1.0)
                    if good:
                        s = px * d[0] + py * d[1] + pz * d[2]
                        c_idx = n + P + side * Q + t
                        if (s > best or (s == best and c_idx < best_idx)) and _feasible(
                            px, py, pz, X, L, n, last
                        ):
                            best, best_idx = s, c_idx
                            best_p[0], best_p[1], best_p[2] = px, py, pz
                            basis[0], basis[1], basis[2] = i, j, k
                t += 1
    return best > -np.inf


@njit(cache=True, nogil=True)
def _min_norm(q, keep, F, lam):
    """λ (3,) with Σ_keep q_i q_iᵀ λ = F projected on span{q_i}: the least-norm tensions of the
    kept cables are q_iᵀλ. Solved in an orthonormal basis of that span (Gram–Schmidt), so two
    cables in a plane, or many at one angle, give a well-posed 1–3 dimensional system."""
    E = np.zeros((3, 3))
    r = 0
    for m in range(q.shape[0]):
        if not keep[m] or r == 3:
            continue
        vx, vy, vz = q[m, 0], q[m, 1], q[m, 2]
        for a in range(r):
            h = vx * E[a, 0] + vy * E[a, 1] + vz * E[a, 2]
            vx, vy, vz = vx - h * E[a, 0], vy - h * E[a, 1], vz - h * E[a, 2]
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        if nv > 1e-9:
            E[r, 0], E[r, 1], E[r, 2] = vx / nv, vy / nv, vz / nv
            r += 1
    lam[0] = lam[1] = lam[2] = 0.0
    if r == 0:
        return
    M = np.zeros((3, 4))  # [Σ u uᵀ | f] in the basis, r × (r + 1)
    u = np.empty(3)
    for m in range(q.shape[0]):
        if keep[m]:
            for a in range(r):
                u[a] = q[m, 0] * E[a, 0] + q[m, 1] * E[a, 1] + q[m, 2] * E[a, 2]
            for a in range(r):
                for c in range(r):
                    M[a, c] += u[a] * u[c]
    for a in range(r):
        M[a, 3] = F[0] * E[a, 0] + F[1] * E[a, 1] + F[2] * E[a, 2]
    for c in range(r):  # Gaussian elimination, partial pivoting, on the r × r block
        piv = c
        for a in range(c + 1, r):
            if abs(M[a, c]) > abs(M[piv, c]):
                piv = a
        for cc in range(4):
            M[c, cc], M[piv, cc] = M[piv, cc], M[c, cc]
        for a in range(c + 1, r):
            f = M[a, c] / M[c, c]
            for cc in range(c, r):
                M[a, cc] -= f * M[c, cc]
            M[a, 3] -= f * M[c, 3]
    mu = np.zeros(3)
    for a in range(r - 1, -1, -1):
        v = M[a, 3]
        for cc in range(a + 1, r):
            v -= M[a, cc] * mu[cc]
        mu[a] = v / M[a, a]
    for a in range(r):
        lam[0] += mu[a] * E[a, 0]
        lam[1] += mu[a] * E[a, 1]
        lam[2] += mu[a] * E[a, 2]


@njit(cache=True, nogil=True)
def cable_tensions(X, L, F, p, T, slack, taut):
    """Tensions (n,) ≥ 0 of least norm with Σ T_i q_i = F over the cables taut at p (within
    :data:`TIGHT`); slack (n,) and taut (n,) alongside. Dual active set: T_i = max(0, q_iᵀλ)
    with λ from the normal equations of the cables kept, until the kept set is stable."""
    n = X.shape[0]
    q = np.empty((n, 3))
    cand = np.zeros(n, dtype=np.bool_)
    keep = np.zeros(n, dtype=np.bool_)
    lam = np.zeros(3)
    for m in range(n):
        vx, vy, vz = p[0] - X[m, 0], p[1] - X[m, 1], p[2] - X[m, 2]
        dn = math.sqrt(vx * vx + vy * vy + vz * vz)
        slack[m] = max(L[m] - dn, 0.0)
        if dn > 0:
            q[m, 0], q[m, 1], q[m, 2] = vx / dn, vy / dn, vz / dn
        else:
            q[m, 0], q[m, 1], q[m, 2] = 0.0, 0.0, -1.0
        cand[m] = keep[m] = dn >= L[m] - TIGHT
        T[m] = 0.0
        taut[m] = False
    fn = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    if fn <= 1e-12:
        return
    for _ in range(2 * n + 4):
        _min_norm(q, keep, F, lam)
        changed = False
        for m in range(n):
            if cand[m]:
                pos = q[m, 0] * lam[0] + q[m, 1] * lam[1] + q[m, 2] * lam[2] > 0.0
                if pos != keep[m]:
                    keep[m] = pos
                    changed = True
        if not changed:
            break
    thr = 1e-9 * fn
    for m in range(n):
        if keep[m]:
            t = q[m, 0] * lam[0] + q[m, 1] * lam[1] + q[m, 2] * lam[2]
            T[m] = max(t, 0.0)
            taut[m] = T[m] > thr


@njit(cache=True, nogil=True)
def equilibrium_kernel(X_all, L_all, F_all, pos, T_out, slack, taut, ok, cause):
    """X_all (B, n, 3), L_all (B, n), F_all (B, 3) → fills pos (B, 3), T_out (B, n),
    slack (B, n), taut (B, n), ok (B,), cause (B, 2)."""
    B = X_all.shape[0]
    n = X_all.shape[1]
    d = np.empty(3)
    best_p = np.empty(3)
    basis = np.full(3, -1, dtype=np.int64)
    prev = np.full(3, -1, dtype=np.int64)  # the previous configuration's defining set
    W = np.empty(min(WMAX, max(n, 1)), dtype=np.int64)
    for b in range(B):
        X = X_all[b]
        L = L_all[b]
        F = F_all[b]
        fn = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        if fn <= 1e-12:
            d[0], d[1], d[2] = 0.0, 0.0, -1.0
        else:
            d[0], d[1], d[2] = F[0] / fn, F[1] / fn, F[2] / fn
        # seed: the previous defining set and the single cable whose lowest point is highest
        w = 0
        for a in range(3):
            if prev[a] >= 0 and prev[a] < n:
                W[w] = prev[a]
                w += 1
        low, lo_i = np.inf, 0
        for i in range(n):
            s = X[i, 0] * d[0] + X[i, 1] * d[1] + X[i, 2] * d[2] + L[i]
            if s < low:
                low, lo_i = s, i
        seen = False
        for a in range(w):
            seen = seen or W[a] == lo_i
        if not seen:
            W[w] = lo_i
            w += 1
        found = _incremental(X, L, d, n, W, w, best_p, basis)
        if not (found and math.isfinite(best_p[0] + best_p[1] + best_p[2])):
            found = _enumerate(X, L, d, n, best_p, basis)
        if not found:
            prev[0] = prev[1] = prev[2] = -1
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
        prev[0], prev[1], prev[2] = basis[0], basis[1], basis[2]
        ok[b] = True
        cause[b, 0], cause[b, 1] = -1, -1
        pos[b, 0], pos[b, 1], pos[b, 2] = best_p[0], best_p[1], best_p[2]
        cable_tensions(X, L, F, best_p, T_out[b], slack[b], taut[b])
