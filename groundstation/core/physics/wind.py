"""Wind: a constant field, turbulent gusts and blower zones (the paper's experiment 2).

The wind at a point is w(x, t) = w_const + g_b(t) + Σ_k s_k(t) · P_k(x) · d_k for body b, where

- g_b is the gust of body b: a first-order Gauss–Markov (the first-order form of the Dryden
  spectrum), stationary standard deviation ``gust_intensity`` horizontally and
  ``gust_vertical_ratio`` × that vertically, time constant τ = L / V with L the length scale and V
  ``gust_reference_speed`` (Dryden's frozen-turbulence airspeed; a hovering team sees the gusts
  the mean wind carries past it). Each body has its own gust (conservative: the drones of a team
  are pushed apart, not together). Gusts are updated exactly (discretised Gauss–Markov) at
  ``update_hz`` and held between updates (inside the physics kernel, from pre-drawn blocks of
  normal deviates), so the per-physics-step cost is nil;
- P_k is a blower's spatial profile: a product over axes of smoothsteps, 1 deeper than edge/2
  inside the box, 0 farther than edge/2 outside, 1/2 on the faces;
- s_k(t) = s_min + (s_max − s_min) Φ(u_k(t)), u_k a unit Gauss–Markov process with time constant
  ``fluctuation_time`` and Φ the normal CDF: the speed wanders smoothly and uniformly over
  [s_min, s_max] (3–7 m/s in the paper), never outside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BlowerZone:
    """A box [lo, hi] of wind along ``direction`` with a fluctuating speed in [min, max] m/s."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    speed_min: float = 3.0
    speed_max: float = 7.0
    edge: float = 0.4
    """Width of the smooth ramp across each face, m."""
    fluctuation_time: float = 1.0
    """Correlation time of the speed fluctuation, s."""

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, dtype=float).reshape(3)
        nd = float(np.linalg.norm(d))
        if nd == 0.0:
            raise ValueError("blower direction must be non-zero")
        if not 0.0 <= self.speed_min <= self.speed_max:
            raise ValueError("need 0 <= speed_min <= speed_max")
        object.__setattr__(self, "direction", tuple(float(v) for v in d / nd))
        object.__setattr__(self, "lo", tuple(float(v) for v in np.asarray(self.lo, float)))
        object.__setattr__(self, "hi", tuple(float(v) for v in np.asarray(self.hi, float)))


@dataclass(frozen=True)
class WindConfig:
    constant: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_intensity: float = 0.0
    """Horizontal gust standard deviation σ, m/s."""
    gust_length_scale: float = 5.0
    """Dryden length scale L, m."""
    gust_reference_speed: float = 2.0
    """Airspeed V for the gust time constant τ = L / V, m/s."""
    gust_vertical_ratio: float = 0.5
    update_hz: float = 100.0
    """Rate at which gusts and blower speeds are updated (and held), Hz."""
    blowers: tuple[BlowerZone, ...] = ()


def blower_array(blowers: tuple[BlowerZone, ...]) -> Array:
    """Pack blowers as (nb, 10): lo(3), hi(3), direction(3), edge."""
    out = np.zeros((len(blowers), 10))
    for k, b in enumerate(blowers):
        out[k, 0:3] = b.lo
        out[k, 3:6] = b.hi
        out[k, 6:9] = b.direction
        out[k, 9] = max(b.edge, 1e-9)
    return out


@njit(cache=True, inline="always")
def _smooth(u: float) -> float:
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return u * u * (3.0 - 2.0 * u)


@njit(cache=True)
def blower_profile(x: float, y: float, z: float, B: np.ndarray, k: int) -> float:
    """P_k(x) of blower row k of the packed array B."""
    return box_profile(x, y, z, B[k, 0], B[k, 1], B[k, 2], B[k, 3], B[k, 4], B[k, 5], B[k, 9])


@njit(cache=True)
def box_profile(
    x: float, y: float, z: float, x0: float, y0: float, z0: float, x1: float, y1: float,
    z1: float, e: float,
) -> float:  # fmt: skip
    """The smooth box profile of a blower from (x0, y0, z0) to (x1, y1, z1) with edge width e
    (scalars: the physics kernel calls it per body and step, where an array argument would cost
    numba's reference counting)."""
    h = 0.5 * e
    p = _smooth((x - x0 + h) / e) * _smooth((x1 - x + h) / e)
    if p == 0.0:
        return 0.0
    p *= _smooth((y - y0 + h) / e) * _smooth((y1 - y + h) / e)
    if p == 0.0:
        return 0.0
    # smoothstep up across lo, down across hi, each over [face - e/2, face + e/2]
    return p * _smooth((z - z0 + h) / e) * _smooth((z1 - z + h) / e)


def wind_at(
    pos: ArrayLike, config: WindConfig, blower_speed: ArrayLike, gust: ArrayLike | None = None
) -> Array:
    """Wind (..., 3) at points ``pos`` (..., 3) for the given blower speeds and gusts (numpy)."""
    pos = np.asarray(pos, dtype=float)
    w = np.broadcast_to(np.asarray(config.constant, dtype=float), pos.shape).copy()
    if gust is not None:
        w += np.asarray(gust, dtype=float)
    B = blower_array(config.blowers)
    flat = pos.reshape(-1, 3)
    wf = w.reshape(-1, 3)
    speed = np.asarray(blower_speed, dtype=float).reshape(-1)
    for k in range(B.shape[0]):
        for i in range(flat.shape[0]):
            wf[i] += speed[k] * blower_profile(flat[i, 0], flat[i, 1], flat[i, 2], B, k) * B[k, 6:9]
    return wf.reshape(pos.shape)


class WindState:
    """The time-varying part of the wind (gusts per body, blower speeds), seeded and held."""

    def __init__(self, config: WindConfig, n_bodies: int, seed: int = 0) -> None:
        self.config = config
        self.n_bodies = n_bodies
        self.blowers = blower_array(config.blowers)
        self._seed = seed
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._seed = seed
        c = self.config
        self.rng = np.random.default_rng(self._seed)
        self.sigma = c.gust_intensity * np.array([1.0, 1.0, c.gust_vertical_ratio])
        self.gust = self.rng.standard_normal((self.n_bodies, 3)) * self.sigma
        nb = len(c.blowers)
        self.u = self.rng.standard_normal(nb)
        self.speed = np.zeros(nb)
        self._dt = None
        self._update_speed()

    def _update_speed(self) -> None:
        for k, b in enumerate(self.config.blowers):
            phi = 0.5 * (1.0 + math.erf(self.u[k] / math.sqrt(2.0)))
            self.speed[k] = b.speed_min + (b.speed_max - b.speed_min) * phi

    def _coefficients(self, dt: float) -> None:
        c = self.config
        tau = c.gust_length_scale / max(c.gust_reference_speed, 1e-6)
        self._a = math.exp(-dt / tau)
        self._b = self.sigma * math.sqrt(1.0 - self._a * self._a)
        taus = np.array([b.fluctuation_time for b in c.blowers])
        self._ua = np.exp(-dt / taus)
        self._ub = np.sqrt(1.0 - self._ua * self._ua)
        self._lo = np.array([b.speed_min for b in c.blowers])
        self._span = np.array([b.speed_max - b.speed_min for b in c.blowers])
        self._dt = dt

    def kernel_arrays(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(gp, bp) for the physics kernel's in-loop update: gp = (on, a, b_x, b_y, b_z),
        bp (nb, 4) = (a_u, b_u, s_min, span) per blower. Same arithmetic as :meth:`advance`."""
        self._coefficients(dt)
        on = 1.0 if self.config.gust_intensity > 0.0 else 0.0
        gp = np.array([on, self._a, *self._b])
        bp = np.stack([self._ua, self._ub, self._lo, self._span], axis=1).reshape(-1, 4)
        return gp, np.ascontiguousarray(bp)

    def draw_block(self, rows: int = 64) -> np.ndarray:
        """Normal deviates for ``rows`` updates, (rows, m) as :meth:`advance` consumes them."""
        m = (self.gust.size if self.config.gust_intensity > 0.0 else 0) + self.u.size
        return self.rng.standard_normal((rows, m))

    def advance(self, dt: float) -> None:
        """Advance gusts and blower speeds by dt (exact Gauss–Markov discretisation).

        Normal deviates are drawn in blocks of 64 updates (same stream for a seed and dt).
        """
        if getattr(self, "_dt", None) != dt:
            self._coefficients(dt)
            self._block = np.zeros((0, 0))
            self._bi = 0
        gust_on = self.config.gust_intensity > 0.0
        m = (self.gust.size if gust_on else 0) + self.u.size
        if m == 0:
            return
        if self._bi >= self._block.shape[0]:
            self._block = self.draw_block(64)
            self._bi = 0
        r = self._block[self._bi]
        self._bi += 1
        if gust_on:
            k = self.gust.size
            self.gust *= self._a
            self.gust += r[:k].reshape(self.gust.shape) * self._b
            r = r[k:]
        if self.u.size:
            self.u[:] = self._ua * self.u + self._ub * r
            for k in range(self.u.size):
                phi = 0.5 * (1.0 + math.erf(self.u[k] * 0.7071067811865476))
                self.speed[k] = self._lo[k] + self._span[k] * phi
