"""Where a cable-suspended payload hangs: the static equilibrium of n inextensible cables.

With inextensible, tension-only cables of lengths l_i from drones at x_i, the payload can be
anywhere in the intersection of the balls ‖p − x_i‖ ≤ l_i. Under a net static force F (gravity
−m0 g e3 plus any steady extra force, e.g. wind drag or the d'Alembert force −m0 a of an
accelerating formation) it settles where the potential −F·p is least, i.e. it maximises d·p,
d = F/‖F‖ (the lowest point when F is gravity alone). That is a small convex problem; slack cables
are its inactive constraints, and its multipliers are the tensions.

The optimum has at most three active constraints (in 3-D): each candidate is the point of an
active set of size 1 (the point l_i along d from one drone), 2 (the extreme point along d of a
two-sphere intersection circle) or 3 (the two intersection points of three spheres), and the
optimum is the best candidate inside every ball. The solver (``_eq_kernel``) finds it by an
incremental LP-type search over a few working sets; the numpy path here enumerates every
candidate and is the reference the solver is tested against. Tensions then follow from the force
balance on the payload over the cables taut there, Σ T_i q_i = F with q_i the unit vector from
drone i to the payload (eq. 4 at rest), T_i ≥ 0, least-norm when more than three cables are taut
(:func:`~groundstation.core.planning._eq_kernel.cable_tensions`).

Everything is vectorised over a leading batch axis (:func:`hanging_equilibrium_many`);
:func:`hanging_equilibrium` is the single-configuration convenience wrapper.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import GRAVITY
from groundstation.core.planning._eq_kernel import cable_tensions, equilibrium_kernel

Array = NDArray[np.float64]

_FEAS_TOL = 1e-7
"""m: a candidate may lie this far outside a ball and still count as inside it (round-off)."""
_DEGEN = 1e-9
"""m: centre distances below this make a pair/triple degenerate (its candidate is skipped)."""


@dataclass(frozen=True)
class Equilibrium:
    """Static payload equilibrium for one configuration of drones."""

    ok: bool
    """False when no point is within reach of every cable (``reason`` says why)."""
    pos: Array
    """(3,) payload position, m (NaN when not ok)."""
    tensions: Array
    """(n,) cable tensions, N (0 for slack cables; NaN when not ok)."""
    taut: NDArray[np.bool_]
    """(n,) True for cables that carry tension."""
    slack: Array
    """(n,) l_i − ‖p − x_i‖ ≥ 0, m: how far each cable is from taut (0 when taut)."""
    reason: str | None = None


@dataclass(frozen=True)
class EquilibriumBatch:
    """Static payload equilibria for a batch of B configurations (arrays with leading axis B)."""

    ok: NDArray[np.bool_]
    """(B,)"""
    pos: Array
    """(B, 3) payload positions (NaN where not ok)."""
    tensions: Array
    """(B, n) cable tensions, N (NaN where not ok)."""
    taut: NDArray[np.bool_]
    """(B, n)"""
    slack: Array
    """(B, n) l_i − ‖p − x_i‖, m."""
    cause: NDArray[np.int64]
    """(B, 2) where not ok: a pair (i, j) of drones whose balls do not meet, or (−1, −1) when every
    pair meets but all balls have no common point; (−1, −1) where ok."""

    def __len__(self) -> int:
        return int(self.ok.shape[0])

    def reason(self, b: int) -> str | None:
        """Human-readable cause of failure of configuration b (drones numbered from 1)."""
        if self.ok[b]:
            return None
        i, j = (int(v) for v in self.cause[b])
        if i >= 0:
            return f"cables of drones {i + 1} and {j + 1} cannot reach a common point"
        return "the cables' reach spheres have no common point"

    def item(self, b: int) -> Equilibrium:
        return Equilibrium(
            ok=bool(self.ok[b]),
            pos=self.pos[b].copy(),
            tensions=self.tensions[b].copy(),
            taut=self.taut[b].copy(),
            slack=self.slack[b].copy(),
            reason=self.reason(b),
        )


@lru_cache(maxsize=16)
def _combos(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Index arrays of all pairs (P, 2) and triples (Q, 3) of n drones.

    Candidate order: n singles, P pairs, Q triples (upper point), Q triples (lower point).
    """
    pairs = np.array(list(combinations(range(n), 2)), dtype=np.int64).reshape(-1, 2)
    triples = np.array(list(combinations(range(n), 3)), dtype=np.int64).reshape(-1, 3)
    return pairs, triples


def _unit(v: Array) -> tuple[Array, Array]:
    nrm = np.sqrt(np.einsum("...k,...k->...", v, v))
    return v / np.where(nrm > 0, nrm, 1.0)[..., None], nrm


def _cross(a: Array, b: Array) -> Array:
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _any_perpendicular(u: Array) -> Array:
    """A unit vector perpendicular to each unit vector u (..., 3)."""
    a = np.where(np.abs(u[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    return _unit(_cross(u, a))[0]


def hanging_equilibrium_many(
    drones: ArrayLike,
    cable_lengths: ArrayLike,
    payload_mass: float,
    extra_force: ArrayLike | None = None,
    gravity: float = GRAVITY,
) -> EquilibriumBatch:
    """Static payload equilibria of B configurations.

    drones: (B, n, 3) positions, m. cable_lengths: (n,) or (B, n), m. payload_mass: kg.
    extra_force: steady force on the payload besides gravity and the cables, (3,) or (B, 3), N
    (wind drag; −m0 a for a quasi-static formation accelerating at a).
    """
    X = np.asarray(drones, dtype=float)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise ValueError(f"drones must be (B, n, 3), got {X.shape}")
    B, n, _ = X.shape
    L = np.broadcast_to(np.asarray(cable_lengths, dtype=float), (B, n))
    F = np.zeros((B, 3))
    F[:, 2] = -payload_mass * gravity
    if extra_force is not None:
        F = F + np.broadcast_to(np.asarray(extra_force, dtype=float), (B, 3))
    if B > 0:  # the numpy path is the reference (tests) and answers an empty batch
        return _many_kernel(X, L, F)
    return _many_numpy(X, L, F)


def _many_kernel(X: Array, L: Array, F: Array) -> EquilibriumBatch:
    B, n, _ = X.shape
    pos = np.empty((B, 3))
    T = np.empty((B, n))
    slack = np.empty((B, n))
    taut = np.empty((B, n), dtype=bool)
    ok = np.empty(B, dtype=bool)
    cause = np.empty((B, 2), dtype=np.int64)
    equilibrium_kernel(
        np.ascontiguousarray(X), np.ascontiguousarray(L), np.ascontiguousarray(F),
        pos, T, slack, taut, ok, cause,
    )  # fmt: skip
    return EquilibriumBatch(ok=ok, pos=pos, tensions=T, taut=taut, slack=slack, cause=cause)


def _many_numpy(X: Array, L: Array, F: Array) -> EquilibriumBatch:
    """The vectorised numpy path (reference implementation of the kernel)."""
    B, n, _ = X.shape
    d, fnorm = _unit(F)
    no_force = fnorm <= 1e-12
    d[no_force] = (0.0, 0.0, -1.0)

    pairs, triples = _combos(n)
    cands = [X + L[..., None] * d[:, None, :]]  # singles (B, n, 3)

    if len(pairs):
        xi, xj = X[:, pairs[:, 0]], X[:, pairs[:, 1]]  # (B, P, 3)
        li, lj = L[:, pairs[:, 0]], L[:, pairs[:, 1]]
        u, D = _unit(xj - xi)
        Ds = np.where(D > _DEGEN, D, 1.0)
        a = (D * D + li * li - lj * lj) / (2 * Ds)
        r2 = li * li - a * a
        c = xi + a[..., None] * u
        dd = d[:, None, :]
        w = dd - np.sum(dd * u, axis=-1, keepdims=True) * u
        w, wn = _unit(w)
        par = wn <= 1e-12  # d along the centre line: every point of the circle is optimal
        if par.any():
            w[par] = _any_perpendicular(u[par])
        p2 = c + np.sqrt(np.maximum(r2, 0.0))[..., None] * w
        p2[(D <= _DEGEN) | (r2 < -_FEAS_TOL)] = np.nan
        cands.append(p2)

    if len(triples):
        p1, pb, pc = (X[:, triples[:, k]] for k in range(3))  # (B, Q, 3)
        r1, rb, rc = (L[:, triples[:, k]] for k in range(3))
        ex, dab = _unit(pb - p1)
        v13 = pc - p1
        i = np.sum(ex * v13, axis=-1)
        ey, jn = _unit(v13 - i[..., None] * ex)
        j = np.sum(ey * v13, axis=-1)
        ez = _cross(ex, ey)
        bad = (dab <= _DEGEN) | (jn <= _DEGEN) | ~(np.abs(j) > _DEGEN)
        dabs = np.where(bad, 1.0, dab)
        js = np.where(bad, 1.0, j)
        x = (r1 * r1 - rb * rb + dabs * dabs) / (2 * dabs)
        y = (r1 * r1 - rc * rc + i * i + j * j) / (2 * js) - (i / js) * x
        z2 = r1 * r1 - x * x - y * y
        bad |= z2 < -_FEAS_TOL * (1.0 + r1)
        z = np.sqrt(np.maximum(z2, 0.0))
        base = p1 + x[..., None] * ex + y[..., None] * ey
        up = base + z[..., None] * ez
        dn = base - z[..., None] * ez
        up[bad] = np.nan
        dn[bad] = np.nan
        cands += [up, dn]

    P = np.concatenate(cands, axis=1)  # (B, C, 3)
    dP = P[:, :, None, :] - X[:, None, :, :]
    dist = np.sqrt(np.einsum("bcnk,bcnk->bcn", dP, dP))  # (B, C, n)
    with np.errstate(invalid="ignore"):
        feasible = np.all(dist <= L[:, None, :] + _FEAS_TOL, axis=-1)
        score = np.where(feasible, np.einsum("bck,bk->bc", P, d), -np.inf)
    best = np.argmax(score, axis=1)
    ok = np.isfinite(score[np.arange(B), best])

    pos = P[np.arange(B), best]
    T = np.zeros((B, n))
    slack = np.zeros((B, n))
    taut = np.zeros((B, n), dtype=bool)
    for b in np.flatnonzero(ok):  # the kernel's tension solve: one implementation
        cable_tensions(X[b], L[b], F[b], pos[b], T[b], slack[b], taut[b])

    cause = np.full((B, 2), -1, dtype=np.int64)
    if not np.all(ok):
        bad_b = np.flatnonzero(~ok)
        pos[bad_b] = np.nan
        T[bad_b] = np.nan
        slack[bad_b] = np.nan
        taut[bad_b] = False
        if len(pairs):
            Dp = np.linalg.norm(X[bad_b][:, pairs[:, 1]] - X[bad_b][:, pairs[:, 0]], axis=-1)
            gap = Dp - (L[bad_b][:, pairs[:, 0]] + L[bad_b][:, pairs[:, 1]])
            k = np.argmax(gap, axis=1)
            apart = gap[np.arange(len(bad_b)), k] > 0
            cause[bad_b[apart]] = pairs[k[apart]]
    return EquilibriumBatch(ok=ok, pos=pos, tensions=T, taut=taut, slack=slack, cause=cause)


def hanging_equilibrium(
    drones: ArrayLike,
    cable_lengths: ArrayLike,
    payload_mass: float,
    extra_force: ArrayLike | None = None,
    gravity: float = GRAVITY,
) -> Equilibrium:
    """Static payload equilibrium for drones (n, 3) on cables (n,) holding payload_mass kg.

    extra_force (3,), N: a steady force on the payload besides gravity (e.g. wind drag).
    The one-configuration case of :func:`hanging_equilibrium_many`.
    """
    X = np.asarray(drones, dtype=float)
    if X.ndim != 2 or X.shape[-1] != 3:
        raise ValueError(f"drones must be (n, 3), got {X.shape}")
    ef = None if extra_force is None else np.asarray(extra_force, dtype=float)[None]
    return hanging_equilibrium_many(X[None], cable_lengths, payload_mass, ef, gravity).item(0)


def cable_directions(drones: ArrayLike, payload_pos: ArrayLike) -> Array:
    """q_i, unit vectors from each drone to the payload; (..., n, 3) and (..., 3) → (..., n, 3)."""
    X = np.asarray(drones, dtype=float)
    p = np.asarray(payload_pos, dtype=float)
    return _unit(p[..., None, :] - X)[0]
