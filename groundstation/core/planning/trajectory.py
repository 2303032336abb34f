"""Piecewise-quintic trajectories: minimum-jerk segments that join with continuous position,
velocity and acceleration.

A :class:`PiecewisePoly` holds breakpoints t_0 < … < t_K and, per segment, the coefficients of a
degree-5 polynomial in local time τ = t − t_k, for any number of channels (columns). Quintics with
matched (p, v, a) at both ends are C2 across every joint; rest-to-rest segments are the classic
minimum-jerk profile x(τ) = x0 + Δ s(τ/T), s = 10u³ − 15u⁴ + 6u⁵, whose peak speed is
1.875 |Δ|/T and peak acceleration (10/√3) |Δ|/T².
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

DEGREE = 5
PEAK_SPEED = 1.875
"""max s'(u) of the quintic smoothstep."""
PEAK_ACC = 10.0 / math.sqrt(3.0)
"""max |s''(u)| of the quintic smoothstep (≈ 5.7735)."""
_TOL = 1e-9


class PlanError(ValueError):
    """A plan cannot be turned into a reference (a duration breaks a limit, ...).

    ``step`` is the index of the offending plan step (None when not tied to one) and ``field``
    the name of the offending field of that step.
    """

    def __init__(self, message: str, step: int | None = None, field: str | None = None):
        super().__init__(message)
        self.step = step
        self.field = field


# --- single quintics --------------------------------------------------------------------------


def quintic_coeffs(
    p0: ArrayLike,
    v0: ArrayLike,
    a0: ArrayLike,
    p1: ArrayLike,
    v1: ArrayLike,
    a1: ArrayLike,
    T: float,
) -> Array:
    """Coefficients (6, d) of the quintic in τ ∈ [0, T] with the given end states (each (d,))."""
    p0, v0, a0, p1, v1, a1 = (
        np.atleast_1d(np.asarray(x, dtype=float)) for x in (p0, v0, a0, p1, v1, a1)
    )
    if T <= 0:
        raise ValueError(f"segment duration must be positive, got {T}")
    T2, T3, T4, T5 = T * T, T**3, T**4, T**5
    c = np.zeros((6, p0.shape[0]))
    c[0], c[1], c[2] = p0, v0, 0.5 * a0
    dp = p1 - p0 - v0 * T - 0.5 * a0 * T2
    dv = v1 - v0 - a0 * T
    da = a1 - a0
    c[3] = (10 * dp - 4 * dv * T + 0.5 * da * T2) / T3
    c[4] = (-15 * dp + 7 * dv * T - da * T2) / T4
    c[5] = (6 * dp - 3 * dv * T + 0.5 * da * T2) / T5
    return c


def smoothstep(u: ArrayLike) -> tuple[Array, Array, Array]:
    """Quintic smoothstep s(u) on [0, 1] (clamped outside) and its first two derivatives in u."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    u2 = u * u
    s = u2 * u * (10 - 15 * u + 6 * u2)
    ds = 30 * u2 * (1 - u) ** 2
    dds = 60 * u * (1 - u) * (1 - 2 * u)
    return s, ds, dds


def min_jerk_duration(distance: float, max_speed: float, max_acc: float) -> float:
    """Shortest rest-to-rest min-jerk duration over ``distance`` within both limits."""
    d = abs(float(distance))
    if d == 0.0:
        return 0.0
    return max(PEAK_SPEED * d / max_speed, math.sqrt(PEAK_ACC * d / max_acc))


def min_jerk_peaks(distance: float, duration: float) -> tuple[float, float]:
    """(peak speed, peak |acceleration|) of a rest-to-rest min-jerk move."""
    d = abs(float(distance))
    return PEAK_SPEED * d / duration, PEAK_ACC * d / duration**2


def quintic_peaks(c: Array, T: float, samples: int = 201) -> tuple[float, float, float]:
    """(max |v|, max |a|, min v along channel 0) of a quintic (6, d) on [0, T], by sampling."""
    tau = np.linspace(0.0, T, samples)
    _, v, a = _eval_local(c[None], np.zeros(samples, dtype=np.int64), tau)
    return (
        float(np.max(np.linalg.norm(v, axis=-1))),
        float(np.max(np.linalg.norm(a, axis=-1))),
        float(np.min(v[:, 0])),
    )


def fit_quintic_1d(
    p0: float,
    v0: float,
    p1: float,
    v1: float,
    max_speed: float,
    max_acc: float,
) -> tuple[Array, float]:
    """Shortest quintic (zero end accelerations) from (p0, v0) to (p1, v1) that keeps the speed
    within ``max_speed``, |acceleration| within ``max_acc`` and never reverses direction.

    Returns (coefficients (6, 1), duration). Raises :class:`PlanError` when none exists.
    """
    d = p1 - p0
    if abs(d) < _TOL:
        raise PlanError("fit_quintic_1d needs a non-zero distance")
    sgn = 1.0 if d > 0 else -1.0
    if v0 * sgn < -_TOL or v1 * sgn < -_TOL or max(abs(v0), abs(v1)) > max_speed + _TOL:
        raise PlanError("end speeds must point along the move and respect max_speed")
    T = abs(d) / max_speed
    t_limit = 50.0 * (
        abs(d) / max(min(abs(v0) + abs(v1), max_speed), 1e-3) + math.sqrt(abs(d) / max_acc)
    )
    idx = np.zeros(201, dtype=np.int64)
    while t_limit >= T:
        c = quintic_coeffs(p0, v0, 0.0, p1, v1, 0.0, T)
        _, v, a = _eval_local(c[None], idx, np.linspace(0.0, T, 201))
        if (
            np.max(np.abs(v)) <= max_speed * (1 + 1e-6)
            and np.max(np.abs(a)) <= max_acc * (1 + 1e-6)
            and np.min(v * sgn) >= -1e-9
        ):
            return c, T
        T *= 1.02
    raise PlanError(
        f"no monotone quintic from {p0:.3f} m at {v0:.3f} m/s to {p1:.3f} m at {v1:.3f} m/s "
        f"within {max_speed} m/s and {max_acc} m/s²"
    )


# --- piecewise polynomials ----------------------------------------------------------------------


def _eval_local(coeffs: Array, idx: NDArray[np.int64], tau: Array) -> tuple[Array, Array, Array]:
    """Position, velocity, acceleration of segments ``idx`` at local times ``tau`` → (T, d) each."""
    c = coeffs[idx]  # (T, 6, d)
    t = tau[:, None]
    pos = c[:, 5]
    vel = 5 * c[:, 5]
    acc = 20 * c[:, 5]
    for k in (4, 3, 2, 1, 0):
        pos = pos * t + c[:, k]
        if k >= 1:
            vel = vel * t + k * c[:, k]
        if k >= 2:
            acc = acc * t + k * (k - 1) * c[:, k]
    return pos, vel, acc


class PiecewisePoly:
    """A piecewise quintic in t over [breaks[0], breaks[-1]], d channels; held constant outside."""

    def __init__(self, breaks: ArrayLike, coeffs: ArrayLike):
        self.breaks = np.asarray(breaks, dtype=float)
        self.coeffs = np.asarray(coeffs, dtype=float)
        if self.coeffs.ndim != 3 or self.coeffs.shape[1] != DEGREE + 1:
            raise ValueError(f"coeffs must be (K, 6, d), got {self.coeffs.shape}")
        if self.breaks.shape != (self.coeffs.shape[0] + 1,):
            raise ValueError("need one more break than segments")
        if np.any(np.diff(self.breaks) <= 0):
            raise ValueError("breaks must increase strictly")
        self._break_list = self.breaks.tolist()
        self._end = self._eval_end()

    @property
    def dim(self) -> int:
        return int(self.coeffs.shape[2])

    @property
    def start(self) -> float:
        return float(self.breaks[0])

    @property
    def end(self) -> float:
        return float(self.breaks[-1])

    def _eval_end(self) -> Array:
        c = self.coeffs[-1]
        T = self.breaks[-1] - self.breaks[-2]
        return np.polynomial.polynomial.polyval(T, c).reshape(-1)

    def eval_many(self, ts: ArrayLike) -> tuple[Array, Array, Array]:
        """Position, velocity and acceleration at times ``ts`` (T,) → each (T, d)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        idx = np.clip(np.searchsorted(self.breaks, ts, side="right") - 1, 0, len(self.coeffs) - 1)
        tau = ts - self.breaks[idx]
        pos, vel, acc = _eval_local(self.coeffs, idx, tau)
        before = ts < self.breaks[0]
        after = ts > self.breaks[-1]
        if before.any():
            pos[before] = self.coeffs[0, 0]
            vel[before] = 0.0
            acc[before] = 0.0
        if after.any():
            pos[after] = self._end
            vel[after] = 0.0
            acc[after] = 0.0
        return pos, vel, acc

    def segment_index(self, t: float) -> int:
        k = bisect.bisect_right(self._break_list, t) - 1
        return min(max(k, 0), len(self.coeffs) - 1)

    @staticmethod
    def constant(value: ArrayLike, t0: float, t1: float) -> PiecewisePoly:
        c = np.zeros((1, 6, np.size(value)))
        c[0, 0] = np.ravel(value)
        return PiecewisePoly([t0, t1], c)


def merge(polys: Sequence[PiecewisePoly], t0: float, t1: float) -> tuple[Array, Array]:
    """Re-expand several piecewise polynomials on their common breakpoints within [t0, t1].

    Returns (breaks (K+1,), coeffs (K, 6, Σd)): the channels of every input side by side. Each
    input is extended as a constant beyond its own span.
    """
    pts = {float(t0), float(t1)}
    for p in polys:
        pts.update(float(b) for b in p.breaks if t0 < b < t1)
    breaks = np.array(sorted(pts))
    # drop breakpoints closer than 1 ns (round-off duplicates)
    keep = np.concatenate([[True], np.diff(breaks) > 1e-9])
    breaks = breaks[keep]
    K = len(breaks) - 1
    out = np.zeros((K, 6, sum(p.dim for p in polys)))
    for k in range(K):
        a, b = breaks[k], breaks[k + 1]
        mid = 0.5 * (a + b)
        col = 0
        for p in polys:
            if mid < p.start or mid > p.end:
                edge = p.start if mid < p.start else p.end
                pos, _, _ = p.eval_many([edge])
                out[k, 0, col : col + p.dim] = pos[0]
            else:
                seg = p.segment_index(mid)
                c = p.coeffs[seg]
                tau = a - p.breaks[seg]
                for j in range(DEGREE + 1):
                    for m in range(j, DEGREE + 1):
                        out[k, j, col : col + p.dim] += math.comb(m, j) * c[m] * tau ** (m - j)
            col += p.dim
    return breaks, out


class SegmentBuilder:
    """Appends segments to a trajectory in time order, tracking its end state."""

    def __init__(self, start: ArrayLike, t0: float = 0.0):
        self.pos = np.asarray(start, dtype=float).copy()
        self.vel = np.zeros_like(self.pos)
        self.acc = np.zeros_like(self.pos)
        self.t = float(t0)
        self._breaks = [self.t]
        self._coeffs: list[Array] = []

    def add(self, coeffs: Array, T: float) -> None:
        """Append a segment; its start state must be the current end state (checked)."""
        if T <= 1e-12:
            return
        c = np.asarray(coeffs, dtype=float).reshape(6, -1)
        if not (
            np.allclose(c[0], self.pos, atol=1e-9)
            and np.allclose(c[1], self.vel, atol=1e-9)
            and np.allclose(2 * c[2], self.acc, atol=1e-9)
        ):
            raise ValueError("segment does not start at the trajectory's end state")
        self._coeffs.append(c)
        self.t += float(T)
        self._breaks.append(self.t)
        tt = np.array([T**k for k in range(6)])
        self.pos = tt @ c
        self.vel = np.array([k * T ** (k - 1) if k else 0.0 for k in range(6)]) @ c
        self.acc = np.array([k * (k - 1) * T ** (k - 2) if k > 1 else 0.0 for k in range(6)]) @ c

    def quintic_to(self, pos: ArrayLike, vel: ArrayLike, acc: ArrayLike, T: float) -> None:
        self.add(quintic_coeffs(self.pos, self.vel, self.acc, pos, vel, acc, T), T)
        if T > 1e-12:
            # the requested end state exactly: evaluating a short, steep quintic at T leaves
            # round-off (~1e-11 m/s for 0.1 s) that a following hold would take for motion
            self.pos = np.broadcast_to(np.asarray(pos, dtype=float), self.pos.shape).copy()
            self.vel = np.broadcast_to(np.asarray(vel, dtype=float), self.pos.shape).copy()
            self.acc = np.broadcast_to(np.asarray(acc, dtype=float), self.pos.shape).copy()

    def rest_to(self, pos: ArrayLike, T: float) -> None:
        """Minimum-jerk move to ``pos`` ending at rest (from the current state)."""
        z = np.zeros_like(self.pos)
        self.quintic_to(pos, z, z, T)

    def hold(self, T: float) -> None:
        """Stay still for T seconds (the current state must be at rest)."""
        if T <= 1e-12:
            return
        c = np.zeros((6, self.pos.size))
        c[0] = self.pos
        c[1] = self.vel
        if np.any(np.abs(self.vel) > 1e-12) or np.any(np.abs(self.acc) > 1e-12):
            raise ValueError("hold needs the trajectory at rest")
        self.add(c, T)

    def linear(self, vel: ArrayLike, T: float) -> None:
        """Constant velocity for T seconds (the current velocity must equal ``vel``)."""
        c = np.zeros((6, self.pos.size))
        c[0] = self.pos
        c[1] = np.asarray(vel, dtype=float)
        self.add(c, T)

    def build(self) -> PiecewisePoly:
        if not self._coeffs:
            return PiecewisePoly.constant(self.pos, self._breaks[0], self._breaks[0] + 1e-6)
        return PiecewisePoly(self._breaks, np.stack(self._coeffs))
