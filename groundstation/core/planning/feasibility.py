"""Feasibility and safety of a planned flight, checked on dense samples of the references.

The checker works on plain arrays (:class:`PlanSamples`: times, per-drone x_id, ẋ_id, ẍ_id and a
phase label per sample) so it is testable without the mission module; the mission adapter lives in
:mod:`groundstation.mission.validate`. Every violation becomes a :class:`Finding` whose message says
what, where and when; a violation that lasts several samples is one finding (its worst sample).

Definitions (all documented limits are :class:`SafetyLimits` fields):

- **separation**: the centre distance of every pair of drones must be at least
  ``max(L, r_i + r_j + drone_clearance)``. As x_1d − x_id = −γ_i and x_id − x_jd = γ_i − γ_j,
  this is the paper's ‖γ_i‖ ≥ L, ‖γ_i − γ_j‖ ≥ L (section III.A), checked along every blend.
- **reach / payload**: at each sample the payload is put at its quasi-static equilibrium
  (:mod:`.equilibrium`) under gravity and the d'Alembert force −m0 a (a = the drones' mean reference
  acceleration; exact for a rigidly translating formation) plus an optional steady force (wind). No
  point within every cable's reach is a ``reach`` error; a cable that goes slack is a warning.
- **thrust**: f_i = ‖m_i (ẍ_id + g e3) − T_i q_i − D_i‖ (own weight, reference acceleration,
  static cable pull, optional steady force D_i such as drag) must stay ≤ (1 − thrust_margin)
  f_max,i; its angle from vertical ≤ max_tilt.
- **clearance**: drones are upright cylinders (radius, height), the payload a sphere of its radius,
  cables segments drone → payload (:mod:`groundstation.core.geometry`). Required: drone ≥
  drone_clearance, cable ≥ cable_clearance, payload ≥ payload_swing + payload_clearance from every
  box, the ceiling and the floor. The floor is not checked for any body during samples flagged
  ``on_ground`` (take-off, landing: drones and payload start and end on the floor); there the
  payload is put on the floor when its equilibrium would be below it.
- **cables and drones**: every other drone's cable (a segment) stays cable_clearance away from
  drone i's rotor disc (distance from its centre minus its radius).
- **geofence**: every drone cylinder and the payload sphere must lie inside the geofence box.
- **limits**: ‖ẋ_id‖ ≤ max_speed, ‖ẍ_id‖ ≤ max_acceleration.

Drone indices in :class:`Finding` are 0-based (core order); messages name drones by ``drone_ids``
(default 1..n, the paper's numbering, drone 1 the leader).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import GRAVITY
from groundstation.core.geometry import (
    Box,
    Environment,
    cylinder_box_distance,
    point_box_distance,
    segment_box_distance,
)
from groundstation.core.planning.equilibrium import hanging_equilibrium_many
from groundstation.core.vehicle import TeamParams

Array = NDArray[np.float64]

ERROR = "error"
WARNING = "warning"


DEFAULT_GEOFENCE = Box("geofence", (-5.0, -5.0, -0.1), (5.0, 5.0, 4.0))


@dataclass(frozen=True)
class SafetyLimits:
    """Safety limits of a plan (mirrors the mission's ``safety`` section; same defaults)."""

    separation: float = 0.8
    """L, minimum centre distance between any two drones, m."""
    geofence: Box | None = DEFAULT_GEOFENCE
    max_speed: float = 2.0
    max_acceleration: float = 3.0
    max_tilt_deg: float = 35.0
    drone_clearance: float = 0.15
    payload_clearance: float = 0.10
    cable_clearance: float = 0.05
    thrust_margin: float = 0.2
    """Fraction of f_max kept in reserve."""
    payload_swing: float = 0.3
    """Extra radius around the quasi-static payload position allowed for swing, m."""


@dataclass(frozen=True)
class Finding:
    """One problem found in a plan."""

    severity: str
    """"error" or "warning"."""
    kind: str
    """separation, reach, slack, thrust, tilt, clearance, cable, floor, ceiling, geofence, speed,
    acceleration."""
    message: str
    t: float | None = None
    """Time of the worst sample, s."""
    drones: tuple[int, ...] = ()
    """0-based drone indices involved."""
    obstacle: str | None = None
    """Box name, "floor", "ceiling" or "geofence"."""
    value: float | None = None
    limit: float | None = None
    t_start: float | None = None
    t_end: float | None = None

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class PlanSamples:
    """Dense samples of a plan's per-drone references."""

    t: Array
    """(T,) s, increasing."""
    pos: Array
    """(T, n, 3) x_id."""
    vel: Array
    """(T, n, 3)"""
    acc: Array
    """(T, n, 3)"""
    phase: NDArray[np.int64] | None = None
    """(T,) index into ``phase_labels`` (None: one unnamed phase)."""
    phase_labels: tuple[str, ...] = ("plan",)
    on_ground: NDArray[np.bool_] | None = None
    """(T,) True where touching the floor is expected (take-off, landing)."""

    def label(self, k: int) -> str:
        if self.phase is None:
            return self.phase_labels[0]
        return self.phase_labels[int(self.phase[k])]


@dataclass
class FeasibilityReport:
    findings: list[Finding]
    payload_pos: Array
    """(T, 3) quasi-static payload position (NaN where unreachable)."""
    tensions: Array
    """(T, n) N."""
    thrust_fraction: Array
    """(T, n) needed thrust / f_max."""
    min_clearance: dict[str, tuple[float, float]] = field(default_factory=dict)
    """{"<body> / <obstacle>": (min clearance m, at t s)}, body ∈ drone, payload, cable."""
    min_separation: tuple[float, float, tuple[int, int]] = (np.inf, np.nan, (-1, -1))
    """(m, t, (i, j))"""
    peak_thrust_fraction: tuple[float, float, int] = (0.0, np.nan, -1)
    """(fraction of f_max, t, drone)"""
    peak_speed: float = 0.0
    peak_acceleration: float = 0.0

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == ERROR]

    @property
    def warnings(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == WARNING]

    @property
    def ok(self) -> bool:
        return not self.errors


# --- helpers -------------------------------------------------------------------------------------


def _norm(v: Array, keepdims: bool = False) -> Array:
    """Euclidean norm along the last axis (faster than np.linalg.norm for small arrays)."""
    out = np.sqrt(np.einsum("...k,...k->...", v, v))
    return out[..., None] if keepdims else out


def _gram_dist2(A: Array, B: Array) -> Array:
    """Squared distances (T, i, j) between the points A (T, i, 3) and B (T, j, 3), from their
    products about each sample's mean of A (small batched matmuls instead of (T, i, j, 3)
    differences; the centring keeps the cancellation at round-off for any offset)."""
    c = A.mean(axis=1, keepdims=True)
    a, b = A - c, B - c
    d2 = (
        np.einsum("tik,tik->ti", a, a)[:, :, None]
        + np.einsum("tjk,tjk->tj", b, b)[:, None, :]
        - 2.0 * (a @ b.transpose(0, 2, 1))
    )
    return np.maximum(d2, 0.0)


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Contiguous True runs of a 1-D mask as (start, stop) index pairs."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(m))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def _emit(
    out: list[Finding],
    samples: PlanSamples,
    bad: NDArray[np.bool_],
    score: Array,
    make: Callable[[int, int, float], Finding],
) -> None:
    """One finding per column and run of ``bad`` (T, K); the worst sample minimises ``score``."""
    if not bad.any():  # the common case, cheaply
        return
    t = samples.t
    for k in np.flatnonzero(bad.any(axis=0)):
        col = bad[:, k]
        for a, b in _runs(col):
            w = a + int(np.argmin(score[a:b, k]))
            f = make(int(k), w, float(score[w, k]))
            out.append(
                Finding(
                    f.severity,
                    f.kind,
                    f.message,
                    float(t[w]),
                    f.drones,
                    f.obstacle,
                    f.value,
                    f.limit,
                    float(t[a]),
                    float(t[b - 1]),
                )
            )


def _where(samples: PlanSamples, w: int) -> str:
    return f"{samples.label(w)} at t={samples.t[w]:.1f} s"


def _geofence_margin(p: Array, ext: Array, fence: Box) -> Array:
    """Smallest inside margin (..., ) of bodies at p (..., 3) with half-extents ext (..., 3)."""
    lo, hi = fence.lo_arr, fence.hi_arr
    return np.minimum(p - ext - lo, hi - p - ext).min(axis=-1)


def _segment_box(a: Array, b: Array, lo: Array, hi: Array, near: float) -> Array:
    """Signed segment–box distances (..., nb), exact where the segment's bounding box is within
    ``near`` of the box, a lower-bounded +inf-free estimate elsewhere (only its sign matters)."""
    smin = np.minimum(a, b)[..., None, :]
    smax = np.maximum(a, b)[..., None, :]
    gap = np.maximum(lo - smax, smin - hi).max(axis=-1)  # AABB separation (lower bound)
    out = np.array(gap, dtype=float)
    close = gap < near
    if close.any():
        idx = np.nonzero(close)
        nb_i = idx[-1]
        A = a[idx[:-1]]
        B = b[idx[:-1]]
        out[idx] = segment_box_distance(A, B, lo[nb_i], hi[nb_i])
    return out


# --- the checker ---------------------------------------------------------------------------------


def check_samples(
    samples: PlanSamples,
    team: TeamParams,
    env: Environment,
    limits: SafetyLimits | None = None,
    payload_force: ArrayLike | None = None,
    drone_ids: Sequence[int] | None = None,
    quasi_static: bool = True,
    drone_force: ArrayLike | None = None,
) -> FeasibilityReport:
    """Check dense samples of a plan; see the module docstring for every definition.

    payload_force: steady extra force on the payload, (3,) or (T, 3), N (e.g. wind drag).
    drone_force: steady extra force on each drone, (n, 3) or (T, n, 3), N (e.g. wind drag); the
    thrust must cancel it.
    quasi_static: include the d'Alembert force −m0 a in the payload equilibrium.
    """
    lim = limits or SafetyLimits()
    t = np.asarray(samples.t, dtype=float)
    X = np.asarray(samples.pos, dtype=float)
    V = np.asarray(samples.vel, dtype=float)
    A = np.asarray(samples.acc, dtype=float)
    T_, n, _ = X.shape
    ids = list(drone_ids) if drone_ids is not None else list(range(1, n + 1))
    ground = (
        np.zeros(T_, dtype=bool)
        if samples.on_ground is None
        else np.asarray(samples.on_ground, dtype=bool)
    )
    airborne = ~ground
    m0 = float(team.payload_mass[0])
    rp = float(team.payload_radius[0])
    r = team.radius
    h = team.height
    Lc = team.cable_length
    findings: list[Finding] = []
    report = FeasibilityReport(findings, np.zeros((T_, 3)), np.zeros((T_, n)), np.zeros((T_, n)))

    def drone(i: int) -> str:
        return f"drone {ids[i]}"

    # --- speed and acceleration limits
    speed = _norm(V)
    accn = _norm(A)
    report.peak_speed = float(speed.max(initial=0.0))
    report.peak_acceleration = float(accn.max(initial=0.0))
    _emit(
        findings,
        samples,
        speed > lim.max_speed + 1e-9,
        -speed,
        lambda i, w, s: Finding(
            ERROR,
            "speed",
            f"{_where(samples, w)}: {drone(i)}'s reference speed {-s:.2f} m/s exceeds the "
            f"limit {lim.max_speed:.2f} m/s",
            drones=(i,),
            value=-s,
            limit=lim.max_speed,
        ),
    )
    _emit(
        findings,
        samples,
        accn > lim.max_acceleration + 1e-9,
        -accn,
        lambda i, w, s: Finding(
            ERROR,
            "acceleration",
            f"{_where(samples, w)}: {drone(i)}'s reference acceleration {-s:.2f} m/s² exceeds "
            f"the limit {lim.max_acceleration:.2f} m/s²",
            drones=(i,),
            value=-s,
            limit=lim.max_acceleration,
        ),
    )

    # --- separation (‖γ_i‖ ≥ L, ‖γ_i − γ_j‖ ≥ L, and the bodies)
    D2 = _gram_dist2(X, X)  # (T, n, n) squared drone–drone distances
    pairs = list(combinations(range(n), 2))
    if pairs:
        P = np.stack(np.triu_indices(n, 1), axis=1)  # the order of combinations(range(n), 2)
        sep = np.sqrt(D2[:, P[:, 0], P[:, 1]])  # (T, P)
        sep_lim = np.maximum(lim.separation, r[P[:, 0]] + r[P[:, 1]] + lim.drone_clearance)
        w = np.unravel_index(np.argmin(sep), sep.shape)
        report.min_separation = (float(sep[w]), float(t[w[0]]), pairs[int(w[1])])
        _emit(
            findings,
            samples,
            sep < sep_lim - 1e-9,
            sep,
            lambda k, w, s: Finding(
                ERROR,
                "separation",
                f"{_where(samples, w)}: drones {ids[pairs[k][0]]} and {ids[pairs[k][1]]} come "
                f"{s:.2f} m apart (limit {sep_lim[k]:.2f} m)",
                drones=pairs[k],
                value=s,
                limit=float(sep_lim[k]),
            ),
        )

    # --- payload equilibrium (quasi-static) and reach
    extra = np.zeros((T_, 3))
    if quasi_static:
        extra -= m0 * A.mean(axis=1)
    if payload_force is not None:
        extra += np.broadcast_to(np.asarray(payload_force, dtype=float), (T_, 3))
    eq = hanging_equilibrium_many(X, Lc, m0, extra_force=extra)
    pay = eq.pos.copy()
    if ground.any():
        low = ground & (pay[:, 2] < env.floor_z + rp)
        pay[low, 2] = env.floor_z + rp
    report.payload_pos = pay
    report.tensions = eq.tensions
    unreach = ~eq.ok
    if unreach.any():
        cause = eq.cause

        def reach_finding(_k: int, w: int, _s: float) -> Finding:
            i, j = (int(c) for c in cause[w])
            if i >= 0:
                d = float(_norm(X[w, i] - X[w, j]))
                what = (
                    f"cables of drones {ids[i]} and {ids[j]} cannot reach a common point "
                    f"(drones {d:.2f} m apart, cables {Lc[i] + Lc[j]:.2f} m together)"
                )
                dr: tuple[int, ...] = (i, j)
            else:
                what = "no point is within reach of every cable"
                dr = tuple(range(n))
            return Finding(ERROR, "reach", f"{_where(samples, w)}: {what}", drones=dr)

        _emit(findings, samples, unreach[:, None], np.zeros((T_, 1)), reach_finding)
    ok = eq.ok
    slack = ok[:, None] & ~eq.taut & airborne[:, None]
    _emit(
        findings,
        samples,
        slack,
        -np.nan_to_num(eq.slack, nan=0.0),
        lambda i, w, s: Finding(
            WARNING,
            "slack",
            f"{_where(samples, w)}: {drone(i)}'s cable is slack ({-s:.2f} m short of taut): the "
            "payload hangs from the other drones",
            drones=(i,),
            value=-s,
        ),
    )

    # --- thrust and tilt: m(a + g e3) − T q
    q = pay[:, None, :] - X
    q /= np.maximum(_norm(q, keepdims=True), 1e-12)
    Tn = np.nan_to_num(eq.tensions, nan=0.0)
    own = team.mass[None, :, None] * (A + GRAVITY * np.array([0.0, 0.0, 1.0]))
    if drone_force is not None:
        own = own - np.broadcast_to(np.asarray(drone_force, dtype=float), own.shape)
    f = np.where(ok[:, None, None], own - Tn[..., None] * q, own)
    fn = _norm(f)
    frac = fn / team.f_max
    report.thrust_fraction = frac
    w = np.unravel_index(np.argmax(frac), frac.shape)
    report.peak_thrust_fraction = (float(frac[w]), float(t[w[0]]), int(w[1]))
    fmax_ok = 1.0 - lim.thrust_margin
    _emit(
        findings,
        samples,
        frac > fmax_ok + 1e-9,
        -frac,
        lambda i, w, s: Finding(
            ERROR,
            "thrust",
            f"{_where(samples, w)}: {drone(i)} needs {fn[w, i]:.1f} N of thrust, {-s:.0%} of its "
            f"f_max {team.f_max[i]:.1f} N (limit {fmax_ok:.0%})",
            drones=(i,),
            value=-s,
            limit=fmax_ok,
        ),
    )
    tilt = np.degrees(np.arctan2(_norm(f[..., :2]), f[..., 2]))
    _emit(
        findings,
        samples,
        tilt > lim.max_tilt_deg + 1e-9,
        -tilt,
        lambda i, w, s: Finding(
            ERROR,
            "tilt",
            f"{_where(samples, w)}: {drone(i)} must tilt {-s:.0f}° (limit {lim.max_tilt_deg:.0f}°)",
            drones=(i,),
            value=-s,
            limit=lim.max_tilt_deg,
        ),
    )

    # --- clearances
    mins = report.min_clearance

    def track(key: str, vals: Array, mask: NDArray[np.bool_] | None = None) -> None:
        v = vals if mask is None else np.where(mask, vals, np.inf)
        if v.size == 0:
            return
        # per-sample minimum ignoring NaN (fmin keeps the non-NaN operand; all-NaN rows → inf)
        flat = np.fmin.reduce(v.reshape(T_, -1), axis=1, initial=np.inf)
        k = int(np.argmin(flat))
        if np.isfinite(flat[k]) and (key not in mins or flat[k] < mins[key][0]):
            mins[key] = (float(flat[k]), float(t[k]))

    def clearance_finding(
        body: str, obstacle: str, value: float, need: float, w: int, drones: tuple[int, ...]
    ) -> Finding:
        kind = obstacle if obstacle in ("floor", "ceiling", "geofence") else "clearance"
        obs = f"obstacle '{obstacle}'" if kind == "clearance" else f"the {obstacle}"
        if obstacle == "geofence":
            if value < 0:
                txt = f"{body} leaves the geofence by {-value:.2f} m"
            else:
                txt = f"{body} comes within {value:.2f} m of the geofence (needs {need:.2f} m)"
        elif value < 0:
            txt = f"{body} passes {-value:.2f} m into {obs}"
        else:
            txt = f"{body} clears {obs} by only {value:.2f} m (needs {need:.2f} m)"
        return Finding(
            ERROR,
            kind,
            f"{_where(samples, w)}: {txt}",
            drones=drones,
            obstacle=obstacle,
            value=value,
            limit=need,
        )

    lo, hi = env.box_arrays()
    names = [b.name or f"box {k + 1}" for k, b in enumerate(env.boxes)]
    nb = len(names)
    pay_need = lim.payload_swing + lim.payload_clearance
    finite_pay = np.isfinite(pay).all(axis=1)
    pay_safe = np.where(finite_pay[:, None], pay, 0.0)
    if nb:
        dbox = cylinder_box_distance(X[..., None, :], r[:, None], h[:, None], lo, hi)  # (T,n,nb)
        pbox = point_box_distance(pay_safe[:, None, :], lo, hi) - rp  # (T, nb)
        pbox = np.where(finite_pay[:, None], pbox, np.inf)
        near = max(lim.cable_clearance, 0.0) + 1e-6
        cbox = _segment_box(X, np.broadcast_to(pay_safe[:, None, :], X.shape), lo, hi, near)
        cbox = np.where(finite_pay[:, None, None], cbox, np.inf)
        for k, name in enumerate(names):
            track(f"drone / {name}", dbox[..., k])
            track(f"payload / {name}", pbox[:, k])
            track(f"cable / {name}", cbox[..., k])
            _emit(
                findings,
                samples,
                dbox[..., k] < lim.drone_clearance,
                dbox[..., k],
                lambda i, w, s, name=name: clearance_finding(
                    drone(i), name, s, lim.drone_clearance, w, (i,)
                ),
            )
            _emit(
                findings,
                samples,
                pbox[:, k : k + 1] < pay_need,
                pbox[:, k : k + 1],
                lambda _i, w, s, name=name: clearance_finding("payload", name, s, pay_need, w, ()),
            )
            _emit(
                findings,
                samples,
                cbox[..., k] < lim.cable_clearance,
                cbox[..., k],
                lambda i, w, s, name=name: clearance_finding(
                    f"cable of {drone(i)}", name, s, lim.cable_clearance, w, (i,)
                ),
            )

    # drones vs the other drones' cables (a cable through a rotor disc)
    if n > 1:
        # cable j runs from drone j along seg_d_j to the payload; drone i's nearest point on it
        # is at u = clip(rel·seg_d / |seg_d|², 0, 1), rel = x_i − x_j, and
        # |rel − u seg_d|² = |rel|² − 2u rel·seg_d + u²|seg_d|², from (T, n, n) products only
        seg_d = np.where(finite_pay[:, None, None], pay_safe[:, None, :] - X, 0.0)  # (T, j, 3)
        L2 = np.maximum(np.einsum("tjk,tjk->tj", seg_d, seg_d), 1e-12)[:, None, :]
        rd = X @ seg_d.transpose(0, 2, 1) - np.einsum("tjk,tjk->tj", X, seg_d)[:, None, :]
        u = np.clip(rd / L2, 0.0, 1.0)  # (T, i, j)
        g2 = D2 - 2 * u * rd + u * u * L2
        dc = np.sqrt(np.maximum(g2, 0.0)) - r[None, :, None]
        dc = np.where(np.eye(n, dtype=bool)[None] | ~finite_pay[:, None, None], np.inf, dc)
        dc = dc.reshape(T_, n * n)
        track("drone / cables", dc)
        _emit(
            findings,
            samples,
            dc < lim.cable_clearance,
            dc,
            lambda k, w, s: Finding(
                ERROR,
                "cable",
                f"{_where(samples, w)}: the cable of drone {ids[k % n]} "
                + (
                    f"passes {-s:.2f} m inside drone {ids[k // n]}'s rotor disc"
                    if s < 0
                    else f"passes only {s:.2f} m from drone {ids[k // n]} (needs "
                    f"{lim.cable_clearance:.2f} m)"
                ),
                drones=(k // n, k % n),
                value=s,
                limit=lim.cable_clearance,
            ),
        )

    # floor (airborne only) and ceiling
    dfloor = X[..., 2] - 0.5 * h - env.floor_z
    pfloor = np.where(finite_pay, pay_safe[:, 2] - rp - env.floor_z, np.inf)
    air = airborne[:, None]
    track("drone / floor", dfloor, air)
    track("payload / floor", pfloor, airborne)
    specs = [
        ("floor", dfloor, lim.drone_clearance, lambda i: (drone(i), (i,))),
        ("floor", pfloor[:, None], pay_need, lambda _i: ("payload", ())),
    ]
    if env.ceiling_z is not None:
        dceil = env.ceiling_z - (X[..., 2] + 0.5 * h)
        pceil = np.where(finite_pay, env.ceiling_z - pay_safe[:, 2] - rp, np.inf)
        track("drone / ceiling", dceil)
        track("payload / ceiling", pceil)
        specs += [
            ("ceiling", dceil, lim.drone_clearance, lambda i: (drone(i), (i,))),
            ("ceiling", pceil[:, None], pay_need, lambda _i: ("payload", ())),
        ]
    for obstacle, vals, need, who in specs:
        bad = vals < need
        if obstacle == "floor":
            bad &= air
        _emit(
            findings,
            samples,
            bad,
            vals,
            lambda i, w, s, obstacle=obstacle, need=need, who=who: clearance_finding(
                who(i)[0], obstacle, s, need, w, who(i)[1]
            ),
        )

    # geofence: drone cylinders and the payload sphere inside the box
    if lim.geofence is not None:
        ext_d = np.stack([r, r, 0.5 * h], axis=-1)  # (n, 3)
        gd = _geofence_margin(X, ext_d, lim.geofence)  # (T, n)
        gp = np.where(finite_pay, _geofence_margin(pay_safe, np.full(3, rp), lim.geofence), np.inf)
        track("drone / geofence", gd)
        track("payload / geofence", gp)
        _emit(
            findings,
            samples,
            gd < 0,
            gd,
            lambda i, w, s: clearance_finding(drone(i), "geofence", s, 0.0, w, (i,)),
        )
        _emit(
            findings,
            samples,
            gp[:, None] < 0,
            gp[:, None],
            lambda _i, w, s: clearance_finding("payload", "geofence", s, 0.0, w, ()),
        )

    findings.sort(key=lambda f: (f.severity != ERROR, f.t if f.t is not None else -1.0))
    return report
