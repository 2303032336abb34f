"""Obstacles and signed distances: axis-aligned boxes, a floor, an optional ceiling.

Shared by the physics world (collision events) and the mission planner (clearance margins).
World frame z up, SI units. Every distance is *signed*: positive is clearance, negative is
penetration depth (for convex pairs: the depth along the cheapest direction).

Bodies (EQUATIONS.md, "Notes for an implementer"):

- a drone is a **vertical short cylinder** (radius r, height h, centred on its position), never a
  sphere, so that the paper's 1.8 m flight under a 2 m ceiling is clear (0.2 − h/2 left);
  tilt is ignored by default; pass ``tilt`` to use the conservative bounding cylinder of the tilted
  disc (half-height h/2·cos t + r·sin t);
- the payload is a sphere (radius from :class:`~groundstation.core.vehicle.PayloadParams`);
- a cable is a segment drone → payload (zero thickness).

Box–cylinder and box–sphere distances are exact. The box–segment distance is exact to 1e-9 m: the
signed distance of a convex set is a convex function, so its minimum along a segment is found by a
vectorised golden-section search (60 iterations), with the slab test deciding exact intersection.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def _vec3(v: ArrayLike) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass(frozen=True)
class Box:
    """Axis-aligned box obstacle [lo, hi] (a wall of boxes, a tripod, a slit's post)."""

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo, hi = _vec3(self.lo), _vec3(self.hi)
        if any(h < low for low, h in zip(lo, hi, strict=True)):
            raise ValueError(f"box {self.name!r}: hi {hi} below lo {lo}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def lo_arr(self) -> Array:
        return np.array(self.lo)

    @property
    def hi_arr(self) -> Array:
        return np.array(self.hi)


@dataclass(frozen=True)
class Environment:
    """The flight volume: floor plane z = floor_z, optional ceiling plane, box obstacles."""

    floor_z: float = 0.0
    ceiling_z: float | None = None
    boxes: tuple[Box, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "boxes", tuple(self.boxes))
        if self.ceiling_z is not None and self.ceiling_z <= self.floor_z:
            raise ValueError("ceiling_z must be above floor_z")
        names = [b.name for b in self.boxes]
        if len(set(names)) != len(names):
            raise ValueError(f"box names must be unique: {names}")

    def box_arrays(self) -> tuple[Array, Array]:
        """(lo, hi), each (nb, 3)."""
        if not self.boxes:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return (
            np.array([b.lo for b in self.boxes], dtype=float),
            np.array([b.hi for b in self.boxes], dtype=float),
        )


# --- primitive signed distances (vectorised, broadcasting) ------------------------------------


def point_box_distance(p: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> Array:
    """Signed distance from points p (..., 3) to the box [lo, hi] (broadcast); < 0 inside."""
    p = np.asarray(p, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    c = 0.5 * (lo + hi)
    e = 0.5 * (hi - lo)
    q = np.abs(p - c) - e
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def _rect_distance_2d(p: Array, lo: Array, hi: Array) -> Array:
    """Signed distance from 2-D points to 2-D rectangles (last axis 2)."""
    c = 0.5 * (lo + hi)
    e = 0.5 * (hi - lo)
    q = np.abs(p - c) - e
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(np.max(q, axis=-1), 0.0)


def cylinder_box_distance(
    centre: ArrayLike,
    radius: ArrayLike,
    height: ArrayLike,
    lo: ArrayLike,
    hi: ArrayLike,
    tilt: ArrayLike | None = None,
) -> Array:
    """Signed distance between vertical cylinders (centre (..., 3), radius, height) and boxes.

    Exact for upright cylinders: the cylinder is disc × interval and the box rectangle × interval,
    so the outside distance is √(d_xy² + d_z²) of the two factor distances and the penetration is
    the smaller of the two overlaps. ``tilt`` (rad) inflates the half-height to h/2·cos t + r·sin t
    (bounding cylinder of the tilted disc: conservative).
    """
    centre = np.asarray(centre, dtype=float)
    radius = np.asarray(radius, dtype=float)
    half = 0.5 * np.asarray(height, dtype=float)
    if tilt is not None:
        t = np.abs(np.asarray(tilt, dtype=float))
        half = half * np.cos(t) + radius * np.sin(t)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    d_xy = _rect_distance_2d(centre[..., :2], lo[..., :2], hi[..., :2]) - radius
    zc = centre[..., 2]
    d_z = np.maximum(lo[..., 2] - (zc + half), (zc - half) - hi[..., 2])
    outside = np.hypot(np.maximum(d_xy, 0.0), np.maximum(d_z, 0.0))
    inside = np.minimum(np.maximum(d_xy, d_z), 0.0)
    return outside + inside


def cylinder_floor_distance(
    centre: ArrayLike, height: ArrayLike, floor_z: float, radius: ArrayLike = 0.0, tilt=None
) -> Array:
    """Height of the cylinder's bottom above the floor (negative: below it)."""
    centre = np.asarray(centre, dtype=float)
    half = 0.5 * np.asarray(height, dtype=float)
    if tilt is not None:
        t = np.abs(np.asarray(tilt, dtype=float))
        half = half * np.cos(t) + np.asarray(radius, dtype=float) * np.sin(t)
    return centre[..., 2] - half - floor_z


def cylinder_ceiling_distance(
    centre: ArrayLike,
    height: ArrayLike,
    ceiling_z: float | None,
    radius: ArrayLike = 0.0,
    tilt=None,
) -> Array:
    """Gap between the cylinder's top and the ceiling (+inf without a ceiling)."""
    centre = np.asarray(centre, dtype=float)
    if ceiling_z is None:
        return np.full(centre.shape[:-1], np.inf)
    half = 0.5 * np.asarray(height, dtype=float)
    if tilt is not None:
        t = np.abs(np.asarray(tilt, dtype=float))
        half = half * np.cos(t) + np.asarray(radius, dtype=float) * np.sin(t)
    return ceiling_z - (centre[..., 2] + half)


def segment_intersects_box(a: ArrayLike, b: ArrayLike, lo: ArrayLike, hi: ArrayLike) -> NDArray:
    """Exact slab test: does the segment a→b (..., 3) meet the closed box [lo, hi]?"""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - a) * inv
        t2 = (hi - a) * inv
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    parallel = d == 0.0
    inside_slab = (a >= lo) & (a <= hi)
    tmin = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), tmin)
    tmax = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), tmax)
    t_enter = np.maximum(np.max(tmin, axis=-1), 0.0)
    t_exit = np.minimum(np.min(tmax, axis=-1), 1.0)
    return t_enter <= t_exit


_GOLDEN = 0.5 * (np.sqrt(5.0) - 1.0)


def segment_box_distance(
    a: ArrayLike, b: ArrayLike, lo: ArrayLike, hi: ArrayLike, iterations: int = 60
) -> Array:
    """Signed min distance along the segment a→b to the box; < 0 when it passes inside.

    Golden-section search on the (convex) signed distance along the segment: exact to
    0.618^iterations × length. A segment that only grazes a face (slab test true, minimum ≥ 0)
    returns 0.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    a, b = np.broadcast_arrays(a, b)
    shape = np.broadcast_shapes(a.shape[:-1], lo.shape[:-1], hi.shape[:-1])
    d = b - a
    x0 = np.zeros(shape)
    x1 = np.ones(shape)
    c = x1 - _GOLDEN * (x1 - x0)
    e = x0 + _GOLDEN * (x1 - x0)

    def f(t: Array) -> Array:
        return point_box_distance(a + t[..., None] * d, lo, hi)

    fc, fe = f(c), f(e)
    for _ in range(iterations):
        left = fc < fe
        x1 = np.where(left, e, x1)
        x0 = np.where(left, x0, c)
        # one new evaluation per iteration: when left, the new e is the old c, else the new c is e
        t_new = np.where(left, x1 - _GOLDEN * (x1 - x0), x0 + _GOLDEN * (x1 - x0))
        f_new = f(t_new)
        c, e, fc, fe = (
            np.where(left, t_new, e),
            np.where(left, c, t_new),
            np.where(left, f_new, fe),
            np.where(left, fc, f_new),
        )
    best = np.minimum(np.minimum(fc, fe), np.minimum(f(np.zeros(shape)), f(np.ones(shape))))
    hit = segment_intersects_box(a, b, lo, hi)
    return np.where(hit, np.minimum(best, 0.0), np.maximum(best, 0.0))


def cylinder_cylinder_distance(
    c1: ArrayLike, r1: ArrayLike, h1: ArrayLike, c2: ArrayLike, r2: ArrayLike, h2: ArrayLike
) -> Array:
    """Signed distance between two upright cylinders (exact; same factorisation as the box)."""
    c1 = np.asarray(c1, dtype=float)
    c2 = np.asarray(c2, dtype=float)
    d_xy = np.linalg.norm(c1[..., :2] - c2[..., :2], axis=-1) - np.asarray(r1) - np.asarray(r2)
    d_z = np.abs(c1[..., 2] - c2[..., 2]) - 0.5 * (np.asarray(h1) + np.asarray(h2))
    outside = np.hypot(np.maximum(d_xy, 0.0), np.maximum(d_z, 0.0))
    inside = np.minimum(np.maximum(d_xy, d_z), 0.0)
    return outside + inside


# --- the shared helper ------------------------------------------------------------------------


@dataclass(frozen=True)
class Clearances:
    """Signed clearances of every body against every obstacle (m; < 0 is a penetration).

    Columns of the ``*_box`` arrays follow ``box_names``. Floors/ceilings are per body; +inf where
    there is no ceiling. ``drone_drone`` is each drone's clearance to its nearest team-mate
    (+inf alone); drones in different teams (different ``team`` ids) never meet.
    """

    box_names: tuple[str, ...]
    drone_box: Array  # (n, nb)
    payload_box: Array  # (p, nb)
    cable_box: Array  # (n, nb)
    drone_floor: Array  # (n,)
    drone_ceiling: Array  # (n,)
    payload_floor: Array  # (p,)
    payload_ceiling: Array  # (p,)
    cable_floor: Array  # (n,)
    cable_ceiling: Array  # (n,)
    drone_drone: Array  # (n,)
    nearest_drone: NDArray[np.int64]  # (n,) index of the nearest team-mate, -1 if none
    minima: dict[tuple[str, str], float] = field(default_factory=dict)
    """{(body, obstacle): min clearance}: body ∈ drone/payload/cable, obstacle a box name,
    "floor", "ceiling" or "drone"."""

    def min_clearance(self, exclude: tuple[str, ...] = ("floor",)) -> float:
        """Smallest clearance over all pairs whose obstacle is not excluded."""
        vals = [v for (_, obs), v in self.minima.items() if obs not in exclude]
        return min(vals) if vals else float("inf")

    def worst(self, exclude: tuple[str, ...] = ("floor",)) -> tuple[str, str, float]:
        """(body, obstacle, clearance) of the tightest pair."""
        items = [(k, v) for k, v in self.minima.items() if k[1] not in exclude]
        if not items:
            return ("", "", float("inf"))
        (body, obs), v = min(items, key=lambda kv: kv[1])
        return body, obs, v


def _min_or_inf(a: Array) -> float:
    return float(np.min(a)) if a.size else float("inf")


def clearances(
    env: Environment,
    drone_pos: ArrayLike,
    drone_radius: ArrayLike,
    drone_height: ArrayLike,
    payload_pos: ArrayLike,
    payload_radius: ArrayLike,
    cables: ArrayLike | None = None,
    team: ArrayLike | None = None,
    drone_tilt: ArrayLike | None = None,
) -> Clearances:
    """Clearances of drones (cylinders), payloads (spheres) and cables (segments) to ``env``.

    ``cables`` is (n, 3): the payload end of each drone's cable (the cable runs from the drone's
    centre to it), e.g. ``payload_pos[team.payload_of]``; None skips cables. ``team`` (n,) groups
    drones for drone–drone clearance (default: all one team; pass ``payload_of``).
    """
    dp = np.atleast_2d(np.asarray(drone_pos, dtype=float))
    n = dp.shape[0]
    r = np.broadcast_to(np.asarray(drone_radius, dtype=float), (n,))
    h = np.broadcast_to(np.asarray(drone_height, dtype=float), (n,))
    pp = np.asarray(payload_pos, dtype=float).reshape(-1, 3)
    pr = np.broadcast_to(np.asarray(payload_radius, dtype=float), (pp.shape[0],))
    lo, hi = env.box_arrays()
    names = tuple(b.name for b in env.boxes)

    drone_box = cylinder_box_distance(
        dp[:, None, :],
        r[:, None],
        h[:, None],
        lo[None],
        hi[None],
        tilt=None if drone_tilt is None else np.asarray(drone_tilt, dtype=float)[:, None],
    )
    payload_box = point_box_distance(pp[:, None, :], lo[None], hi[None]) - pr[:, None]
    drone_floor = cylinder_floor_distance(dp, h, env.floor_z, r, drone_tilt)
    drone_ceiling = cylinder_ceiling_distance(dp, h, env.ceiling_z, r, drone_tilt)
    payload_floor = pp[:, 2] - pr - env.floor_z
    payload_ceiling = (
        np.full(pp.shape[0], np.inf) if env.ceiling_z is None else env.ceiling_z - pp[:, 2] - pr
    )
    if cables is not None:
        ce = np.asarray(cables, dtype=float).reshape(n, 3)
        cable_box = segment_box_distance(dp[:, None, :], ce[:, None, :], lo[None], hi[None])
        cable_floor = np.minimum(dp[:, 2], ce[:, 2]) - env.floor_z
        cable_ceiling = (
            np.full(n, np.inf)
            if env.ceiling_z is None
            else env.ceiling_z - np.maximum(dp[:, 2], ce[:, 2])
        )
    else:
        cable_box = np.full((n, len(names)), np.inf)
        cable_floor = np.full(n, np.inf)
        cable_ceiling = np.full(n, np.inf)

    tm = np.zeros(n, dtype=np.int64) if team is None else np.asarray(team, dtype=np.int64)
    dd = cylinder_cylinder_distance(dp[:, None], r[:, None], h[:, None], dp[None], r[None], h[None])
    mask = (tm[:, None] != tm[None, :]) | np.eye(n, dtype=bool)
    dd = np.where(mask, np.inf, dd)
    drone_drone = dd.min(axis=1) if n else np.zeros(0)
    nearest = np.where(np.isfinite(drone_drone), dd.argmin(axis=1), -1) if n else np.zeros(0, int)

    minima: dict[tuple[str, str], float] = {}
    for k, name in enumerate(names):
        minima[("drone", name)] = _min_or_inf(drone_box[:, k])
        minima[("payload", name)] = _min_or_inf(payload_box[:, k])
        if cables is not None:
            minima[("cable", name)] = _min_or_inf(cable_box[:, k])
    minima[("drone", "floor")] = _min_or_inf(drone_floor)
    minima[("payload", "floor")] = _min_or_inf(payload_floor)
    if env.ceiling_z is not None:
        minima[("drone", "ceiling")] = _min_or_inf(drone_ceiling)
        minima[("payload", "ceiling")] = _min_or_inf(payload_ceiling)
        if cables is not None:
            minima[("cable", "ceiling")] = _min_or_inf(cable_ceiling)
    if cables is not None:
        minima[("cable", "floor")] = _min_or_inf(cable_floor)
    minima[("drone", "drone")] = _min_or_inf(drone_drone)

    return Clearances(
        box_names=names,
        drone_box=drone_box,
        payload_box=payload_box,
        cable_box=cable_box,
        drone_floor=drone_floor,
        drone_ceiling=drone_ceiling,
        payload_floor=payload_floor,
        payload_ceiling=payload_ceiling,
        cable_floor=cable_floor,
        cable_ceiling=cable_ceiling,
        drone_drone=drone_drone,
        nearest_drone=nearest.astype(np.int64),
        minima=minima,
    )
