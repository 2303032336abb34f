"""The payload's position and every cable's tension from the drones' force observers.

What the observer gives. Each drone's force-disturbance observer (eq. 25) is a first-order filter,
time constant 1/W3, of m a − f R e3: the force on the drone that its thrust does not explain. By
eqs. (2) and (11) that is D̃_i = −m_i g e3 + T_i q_i + D_i1, so the measured acceleration's m a
term is *inside* the observer already and there is no inertial term left to remove: the pull of
drone i's cable is

    f_i = D̂_i + m_i g e3 = T_i q_i + b_i,

q_i the unit vector from drone i to the payload (eq. 1: x_i = x0 − l_i q_i) and b_i what the
cable does not explain: D_i1 (wind drag on the drone), the observer's lag behind a changing pull,
and its noise (attitude and velocity estimation error times the model of eq. 25).

The model estimated here, for every *taut* cable i (|f_i| ≥ ``slack_below``):

- geometry (eq. 1): ‖p − x_i‖ = L_i, with a standard deviation ``length_sigma`` (the drone's
  position error and the cable's stretch T/k);
- force: f_i = T_i u_i(p) + b_i, u_i = (p − x_i)/‖p − x_i‖, T_i ≥ 0, b_i ~ N(0, Σ) with
  Σ = diag(σ_h², σ_h², σ_f²), σ_f = ``force_sigma`` and σ_h² = σ_f² + ``wind_sigma``²: a wind
  blows horizontally, so the drag it puts on a drone is a horizontal bias the vertical axis of
  the pull does not see.

Maximum likelihood is the nonlinear least squares over (p, T_1..T_k)

    min Σ_i (f_i − T_i u_i)ᵀ Σ⁻¹ (f_i − T_i u_i) + (‖p − x_i‖ − L_i)² / length_sigma²,

solved by Gauss–Newton from the pull-weighted mean of the candidates x_i + L_i f_i/‖f_i‖ (the
point each cable's direction alone gives). The tensions enter linearly and couple only to p, so
each step eliminates them (a Schur complement) and solves a 3 × 3 system: O(n) per iteration.

Why this and not the mean of the candidates: with three or more taut cables from drones that are
not in a line, the spheres ‖p − x_i‖ = L_i alone fix p up to its mirror image in the drones'
plane, and the drones' positions come from motion capture to a few millimetres, whereas a
direction from an observer whose pull is ~1 N and whose error is ~0.1 N (more in wind) is good to
several degrees, i.e. several centimetres at the payload. The least squares lets the geometry fix
what it can and the directions the rest: the branch of the mirror pair (below the drones when they
pull down), the position along the circle when only two cables are taut, and all of it (p =
x_i + L_i f̂_i exactly) when only one is. The cost weighs each direction by T_i², as it should: a
direction error of |b|/T rad.

At the optimum T_i = uᵀΣ⁻¹f / uᵀΣ⁻¹u: with ``wind_sigma`` = 0 that is the projection f_i · û_i;
as ``wind_sigma`` grows it tends to f_i,z / û_i,z, the vertical part of the pull, which a
horizontal wind does not bias (but which the observer's vertical noise reaches amplified by
1/|û_i,z|).

Slack cables: a cable is taut when its pull is at least ``slack_below``. A slack cable's drone in
a wind still reads a (horizontal) pull; after the fit, a cable whose tension is below the
threshold both as fitted and as f_z/û_z is left out and the fit run again (unless that puts the
payload out of the cable's reach, ‖p − x_i‖ > L_i + 3 length_sigma).

Consistency check (eq. 4): the payload's balance m0 ẍ0 = −Σ T_i q_i − m0 g e3 + D3 gives
Σ T_i û_i = −m0 (g e3 + a0) (the cables pull the payload up by −Σ T_i û_i), so a payload mass
m̂0 = −(Σ T_i û_i) · (g e3 + a0) / ‖g e3 + a0‖² with a0 the payload's acceleration when known (0:
quasi-static), and what remains, ‖Σ T_i û_i + m̂0 (g e3 + a0)‖, is the force on the payload the
model does not explain (wind on it, a0 not given, a slack cable taken for taut, bias).

Inputs for a live station: the drones' positions (mocap, or the telemetry's), each drone's D̂
(the companion's ``observer`` message, 20 Hz) paired with positions of the same time, the masses
and cable lengths of :class:`~groundstation.core.vehicle.TeamParams`. D̂ lags the pull by ~1/W3;
the figures and the cost per call are in BENCHMARKS.md (``bench/bench_payload_estimate.py``).

Pure: numpy in, numpy out; vectorised over drones and over a leading batch axis
(:func:`estimate_payload_many`); :func:`estimate_payload` is the one-configuration wrapper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import GRAVITY

Array = NDArray[np.float64]

SLACK_BELOW = 0.3
"""N: a pull below this is a slack cable (the paper's team: ~1–2.5 N a cable; the observer's
pull error is ~0.1 N an axis without wind, so a slack cable's |f| stays below 0.3 N)."""
FORCE_SIGMA = 0.1
"""N: standard deviation of an observer's pull error per axis (measured ~0.08 N in the fast-time
evaluation of experiment 1, W3 = 12 rad/s)."""
WIND_SIGMA = 0.5
"""N: standard deviation of a horizontal bias on a drone's pull (wind drag: ½ ρ C_dA v² is 0.5 N
at 4.5 m/s for the paper's drone, 1.2 N at 7 m/s). 0.5 N cost 1.2 points of tension error in calm
air (experiment 1) and saved 8 in the blower's 3–7 m/s (experiment 2); see BENCHMARKS.md."""
LENGTH_SIGMA = 0.005
"""m: standard deviation of ‖p − x_i‖ − L_i for a taut cable (mocap error, cable stretch)."""
MAX_ITER = 12
"""Gauss–Newton iterations at most (4–7 sufficed on every sample of the paper's experiments 1
and 2; exact pulls from a static equilibrium need one)."""
TOL = 1e-7
"""m: stop when every configuration's position step is below this (the step before the last is
then ~1e-4 m or less, and Gauss–Newton's last step leaves far less than that: exact inputs are
recovered to ~1e-12 m, see the tests)."""


@dataclass(frozen=True)
class PayloadEstimate:
    """The estimate for one configuration of n drones."""

    ok: bool
    """False when no cable is taut (or no drone's input is finite): ``pos`` is then NaN."""
    pos: Array
    """(3,) payload position, m, world ENU."""
    tensions: Array
    """(n,) cable tensions, N: 0 for slack cables, NaN for drones whose input was not finite."""
    taut: NDArray[np.bool_]
    """(n,) the cables used (|f_i| ≥ slack_below, finite input)."""
    residual: float
    """N: RMS over taut cables of ‖f_i − T_i û_i‖, the pull the cable does not explain (NaN if
    not ok)."""
    length_residual: float
    """m: max over taut cables of |‖p − x_i‖ − L_i| (NaN if not ok)."""
    payload_mass: float
    """kg: m̂0 from the payload's balance (eq. 4), NaN if not ok."""
    balance_residual: float
    """N: ‖Σ T_i û_i + m̂0 (g e3 + a0)‖, the payload's unexplained force (NaN if not ok)."""
    iterations: int
    """Gauss–Newton iterations run."""
    reason: str | None = None


@dataclass(frozen=True)
class PayloadEstimateBatch:
    """Estimates for B configurations (arrays with leading axis B); fields as
    :class:`PayloadEstimate`."""

    ok: NDArray[np.bool_]
    """(B,)"""
    pos: Array
    """(B, 3)"""
    tensions: Array
    """(B, n)"""
    taut: NDArray[np.bool_]
    """(B, n)"""
    residual: Array
    """(B,) N"""
    length_residual: Array
    """(B,) m"""
    payload_mass: Array
    """(B,) kg"""
    balance_residual: Array
    """(B,) N"""
    valid: NDArray[np.bool_]
    """(B, n) drones whose position and pull were finite."""
    iterations: int

    def __len__(self) -> int:
        return int(self.ok.shape[0])

    def reason(self, b: int) -> str | None:
        """Why configuration b has no estimate (None when it has one)."""
        if self.ok[b]:
            return None
        if not self.valid[b].any():
            return "no drone has a finite position and pull"
        return "no taut cable (every pull below slack_below)"

    def item(self, b: int) -> PayloadEstimate:
        return PayloadEstimate(
            ok=bool(self.ok[b]),
            pos=self.pos[b].copy(),
            tensions=self.tensions[b].copy(),
            taut=self.taut[b].copy(),
            residual=float(self.residual[b]),
            length_residual=float(self.length_residual[b]),
            payload_mass=float(self.payload_mass[b]),
            balance_residual=float(self.balance_residual[b]),
            iterations=self.iterations,
            reason=self.reason(b),
        )


def cable_pulls(d_hat: ArrayLike, mass: ArrayLike, g: float = GRAVITY) -> Array:
    """f_i = D̂_i + m_i g e3 (eq. 11): the observers' estimates (..., n, 3) N without the drones'
    own weights, masses (n,) or (..., n) kg."""
    f = np.array(d_hat, dtype=float)
    f[..., 2] += np.asarray(mass, dtype=float) * g
    return f


def _per_drone(name: str, value: ArrayLike, B: int, n: int) -> Array:
    a = np.asarray(value, dtype=float)
    if a.shape not in ((n,), (B, n)):
        raise ValueError(f"{name} must be (n,) = ({n},) or (B, n) = ({B}, {n}), got {a.shape}")
    return np.broadcast_to(a, (B, n))


def _gauss_newton(
    Xs: Array,
    F: Array,
    L: Array,
    taut: NDArray[np.bool_],
    p: Array,
    T: Array,
    Wd: Array,
    wl: float,
    max_iter: int,
) -> tuple[Array, Array, int]:
    """Gauss–Newton on (p, T) for the module's least squares; returns p (B, 3), T (B, n) (0 for
    cables not taut) and the iterations run.

    Residuals per taut cable: e_i = f_i − T_i u_i (weight Σ⁻¹ = diag(Wd)), with ∂e/∂p = −(T/d) P,
    P = I − u uᵀ, and ∂e/∂T = −u; and ‖p − x_i‖ − L_i (weight wl), gradient u. The tensions are
    eliminated from each step's normal equations (Schur complement): a 3 × 3 solve for p.
    """
    B = p.shape[0]
    tm = taut.astype(float)
    ok = taut.any(axis=1)
    T = T * tm
    eye = np.eye(3)
    # a step never longer than half the shortest cable (a far start, a near-singular system)
    cap = np.where(ok, 0.5 * np.min(np.where(taut, L, np.inf), axis=1, initial=np.inf), 1.0)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007  (the count is reported)
        v = p[:, None, :] - Xs
        d = np.sqrt(np.einsum("bik,bik->bi", v, v))
        ds = np.where(d > 0.0, d, 1.0)
        u = v / ds[..., None]
        e = F - T[..., None] * u
        s = T / ds
        Wu = u * Wd
        We = e * Wd
        uWu = np.einsum("bik,bik->bi", u, Wu)  # H_TT = uᵀ Σ⁻¹ u > 0 (u ≠ 0)
        uWu = np.where(uWu > 0.0, uWu, 1.0)
        uWe = np.einsum("bik,bik->bi", u, We)
        PWu = Wu - uWu[..., None] * u  # P Σ⁻¹ u, P = I − u uᵀ
        PWe = We - uWe[..., None] * u
        # H_pp = Σ s² P Σ⁻¹ P + wl u uᵀ, P Σ⁻¹ P = Σ⁻¹ − u (Σ⁻¹u)ᵀ − (Σ⁻¹u) uᵀ + (uᵀΣ⁻¹u) u uᵀ;
        # H_pT = s P Σ⁻¹ u; minus the Schur term Σ H_pT H_pTᵀ / H_TT
        a = tm * s * s
        c = tm / uWu
        Hs = np.einsum("bi,bij,bik->bjk", a * uWu + tm * wl, u, u)
        Hs -= np.einsum("bi,bij,bik->bjk", a, u, Wu)
        Hs -= np.einsum("bi,bij,bik->bjk", a, Wu, u)
        Hs -= np.einsum("bi,bij,bik->bjk", a * c * tm, PWu, PWu)
        S = Hs + a.sum(axis=1)[:, None, None] * np.diag(Wd)
        gT = -tm * uWe
        HpT = s[..., None] * PWu
        gp = np.einsum("bi,bij->bj", tm * wl * (d - L), u) - np.einsum("bi,bij->bj", tm * s, PWe)
        r = np.einsum("bi,bij->bj", c * gT, HpT) - gp
        S += eye * (~ok)[:, None, None] + (1e-12 * wl) * eye
        dp = np.linalg.solve(S, r[..., None])[..., 0]
        dn = np.sqrt(np.einsum("bk,bk->b", dp, dp))
        dp *= np.minimum(1.0, cap / np.where(dn > 0.0, dn, 1.0))[:, None]
        dT = -(gT + np.einsum("bij,bj->bi", HpT, dp)) / uWu
        p = p + dp
        T = np.maximum(T + tm * dT, 0.0)
        if B == 0 or not np.any(dn[ok] > TOL):
            break
    return p, T, it


def estimate_payload_many(
    x: ArrayLike,
    d_hat: ArrayLike,
    mass: ArrayLike,
    cable_length: ArrayLike,
    *,
    g: float = GRAVITY,
    slack_below: float = SLACK_BELOW,
    force_sigma: float = FORCE_SIGMA,
    wind_sigma: float = WIND_SIGMA,
    length_sigma: float = LENGTH_SIGMA,
    payload_acc: ArrayLike | None = None,
    max_iter: int = MAX_ITER,
) -> PayloadEstimateBatch:
    """Payload positions and cable tensions of B configurations from the force observers.

    x: (B, n, 3) drone positions, m. d_hat: (B, n, 3) the observers' D̂_i (eq. 25), N.
    mass: (n,) or (B, n) drone masses, kg. cable_length: (n,) or (B, n), m.
    slack_below: N, pulls |D̂_i + m_i g e3| below it are slack cables, left out.
    force_sigma: N, the observer's pull error per axis; wind_sigma: N, a horizontal bias on top
    (wind drag on the drones; 0 when there is surely none). length_sigma: m, the sphere
    constraint's.
    payload_acc: (3,) or (B, 3) m/s², the payload's acceleration for the mass check (default 0).

    A drone whose position or D̂ is not finite is left out (its tension NaN, ``valid`` False).
    Raises ValueError, naming the argument, on inconsistent shapes or bad parameters.
    """
    X = np.asarray(x, dtype=float)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise ValueError(f"x must be (B, n, 3), got {X.shape}")
    B, n, _ = X.shape
    D = np.asarray(d_hat, dtype=float)
    if D.shape != X.shape:
        raise ValueError(f"d_hat must have the shape of x {X.shape}, got {D.shape}")
    M = _per_drone("mass", mass, B, n)
    L = _per_drone("cable_length", cable_length, B, n)
    if not np.all(L > 0.0):
        raise ValueError("cable_length must be positive")
    if not np.all(np.isfinite(M)):
        raise ValueError("mass must be finite")
    for name, v in (("force_sigma", force_sigma), ("length_sigma", length_sigma)):
        if not v > 0.0:
            raise ValueError(f"{name} must be positive, got {v}")
    if not (wind_sigma >= 0.0 and slack_below >= 0.0 and g > 0.0):
        raise ValueError(
            f"wind_sigma, slack_below must be >= 0 and g > 0, got {wind_sigma}, {slack_below}, {g}"
        )
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    A0 = np.zeros((B, 3)) if payload_acc is None else np.asarray(payload_acc, dtype=float)
    if A0.shape not in ((3,), (B, 3)):
        raise ValueError(f"payload_acc must be (3,) or (B, 3) = ({B}, 3), got {A0.shape}")
    A0 = np.broadcast_to(A0, (B, 3))

    valid = np.all(np.isfinite(X), axis=-1) & np.all(np.isfinite(D), axis=-1)
    Xs = np.where(valid[..., None], X, 0.0)
    F = np.where(valid[..., None], cable_pulls(D, M, g), 0.0)
    fn = np.sqrt(np.einsum("bik,bik->bi", F, F))
    taut = valid & (fn >= slack_below) & (fn > 0.0)
    ok = taut.any(axis=1)

    # Σ⁻¹ = diag(w_h, w_h, w_v)
    w_v = 1.0 / force_sigma**2
    w_h = 1.0 / (force_sigma**2 + wind_sigma**2)
    Wd = np.array([w_h, w_h, w_v])
    wl = 1.0 / length_sigma**2

    # start: the pull-weighted mean of the single-cable candidates x_i + L_i f̂_i
    tm = taut.astype(float)
    fs = np.where(fn > 0.0, fn, 1.0)
    cand = Xs + (L / fs)[..., None] * F
    wsum = np.einsum("bi,bi->b", tm, fn)
    p0 = np.einsum("bi,bik->bk", tm * fn, cand) / np.where(ok, wsum, 1.0)[:, None]
    p, T, it = _gauss_newton(Xs, F, L, taut, p0, fn * tm, Wd, wl, max_iter)
    # A cable counted taut whose tension is below the threshold both as fitted and as read off
    # the pull's vertical part (f_z / û_z, which a horizontal wind does not bias) is slack: a slack
    # cable's drone in a wind, whose pull has no vertical part. It is left out and those
    # configurations solved again from where they are, unless that solution puts the payload out
    # of the cable's reach (‖p − x_i‖ > L_i + 3 length_sigma: then it was taut after all).
    v = p[:, None, :] - Xs
    d = np.sqrt(np.einsum("bik,bik->bi", v, v))
    uz = v[..., 2] / np.where(d > 0.0, d, 1.0)
    t_vert = np.where(uz < -0.1, F[..., 2] / np.minimum(uz, -0.1), 0.0)
    drop = taut & np.less(np.maximum(T, t_vert), slack_below)
    redo = np.flatnonzero(drop.any(axis=1))
    if redo.size:
        taut2 = taut[redo] & ~drop[redo]
        p2, T2, it2 = _gauss_newton(
            Xs[redo], F[redo], L[redo], taut2, p[redo], T[redo], Wd, wl, max_iter
        )
        d2 = np.linalg.norm(p2[:, None, :] - Xs[redo], axis=-1)
        keep = ~np.any(drop[redo] & (d2 > L[redo] + 3.0 * length_sigma), axis=1)
        redo = redo[keep]
        taut[redo], p[redo], T[redo] = taut2[keep], p2[keep], T2[keep]
        ok[redo] = taut[redo].any(axis=1)
        it += it2
    tm = taut.astype(float)

    v = p[:, None, :] - Xs
    d = np.sqrt(np.einsum("bik,bik->bi", v, v))
    u = v / np.where(d > 0.0, d, 1.0)[..., None]
    # the tensions at p (the last step's T agrees to the tolerance): T = uᵀΣ⁻¹f / uᵀΣ⁻¹u ≥ 0
    Wu = u * Wd
    uWu = np.einsum("bik,bik->bi", Wu, u)
    T = tm * np.maximum(np.einsum("bik,bik->bi", Wu, F) / np.where(uWu > 0.0, uWu, 1.0), 0.0)
    e = F - T[..., None] * u
    k = np.maximum(tm.sum(axis=1), 1.0)
    residual = np.sqrt(np.einsum("bi,bi->b", tm, np.einsum("bik,bik->bi", e, e)) / k)
    length_residual = np.max(tm * np.abs(d - L), axis=1)
    pull = np.einsum("bi,bik->bk", T, u)  # Σ T_i û_i: the cables' pull on the drones
    a = A0 + np.array([0.0, 0.0, g])
    m0 = -np.einsum("bk,bk->b", pull, a) / np.einsum("bk,bk->b", a, a)
    rest = pull + m0[:, None] * a
    bal = np.sqrt(np.einsum("bk,bk->b", rest, rest))

    tensions = np.where(valid, T, np.nan)
    nan = np.where(ok, 1.0, np.nan)
    return PayloadEstimateBatch(
        ok=ok,
        pos=p * nan[:, None],
        tensions=tensions,
        taut=taut,
        residual=residual * nan,
        length_residual=length_residual * nan,
        payload_mass=m0 * nan,
        balance_residual=bal * nan,
        valid=valid,
        iterations=it,
    )


def estimate_payload(
    x: ArrayLike,
    d_hat: ArrayLike,
    mass: ArrayLike,
    cable_length: ArrayLike,
    *,
    g: float = GRAVITY,
    slack_below: float = SLACK_BELOW,
    force_sigma: float = FORCE_SIGMA,
    wind_sigma: float = WIND_SIGMA,
    length_sigma: float = LENGTH_SIGMA,
    payload_acc: ArrayLike | None = None,
    max_iter: int = MAX_ITER,
) -> PayloadEstimate:
    """The payload's position and the cables' tensions for one configuration: x (n, 3) m,
    d_hat (n, 3) N (eq. 25), mass (n,) kg, cable_length (n,) m; see
    :func:`estimate_payload_many` for the keywords."""
    X = np.asarray(x, dtype=float)
    if X.ndim != 2 or X.shape[-1] != 3:
        raise ValueError(f"x must be (n, 3), got {X.shape}")
    D = np.asarray(d_hat, dtype=float)
    if D.shape != X.shape:
        raise ValueError(f"d_hat must have the shape of x {X.shape}, got {D.shape}")
    n = X.shape[0]
    for name, val in (("mass", mass), ("cable_length", cable_length)):
        if np.shape(val) != (n,):
            raise ValueError(f"{name} must be (n,) = ({n},), got {np.shape(val)}")
    if payload_acc is not None and np.shape(payload_acc) != (3,):
        raise ValueError(f"payload_acc must be (3,), got {np.shape(payload_acc)}")
    return estimate_payload_many(
        X[None],
        D[None],
        mass,
        cable_length,
        g=g,
        slack_below=slack_below,
        force_sigma=force_sigma,
        wind_sigma=wind_sigma,
        length_sigma=length_sigma,
        payload_acc=payload_acc,
        max_iter=max_iter,
    ).item(0)


__all__ = [
    "FORCE_SIGMA",
    "LENGTH_SIGMA",
    "SLACK_BELOW",
    "WIND_SIGMA",
    "PayloadEstimate",
    "PayloadEstimateBatch",
    "cable_pulls",
    "estimate_payload",
    "estimate_payload_many",
]
