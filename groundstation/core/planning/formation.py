"""Formation offsets γ_i(t) (eq. 8) that change smoothly between formations.

A change from γ^a to γ^b over [t0, t0 + T] follows γ(t) = γ^a + (γ^b − γ^a) s((t − t0)/T) with the
quintic smoothstep s: position, velocity and acceleration are continuous (C2), so x_id = x_1d + γ_i
never steps. Blends may not overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.planning.trajectory import PiecewisePoly, SegmentBuilder, smoothstep

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Blend:
    """A change to formation ``gammas`` (n, 3) starting at ``start`` and lasting ``duration``."""

    start: float
    duration: float
    gammas: Array
    step: int | None = None
    """Index of the plan step that asked for this blend (None when not from a plan)."""

    @property
    def end(self) -> float:
        return self.start + self.duration


class FormationSchedule:
    """γ_i(t) for n drones: an initial formation and a time-ordered list of non-overlapping blends.

    Formation k is the one in force after k blends (0 = initial).
    """

    def __init__(self, initial: ArrayLike, blends: list[Blend] | None = None):
        self.initial = np.asarray(initial, dtype=float).reshape(-1, 3)
        self.blends = sorted(blends or [], key=lambda b: b.start)
        for a, b in zip(self.blends, self.blends[1:], strict=False):
            if b.start < a.end - 1e-9:
                raise ValueError(f"formation blends overlap: {a.start}..{a.end} and {b.start}")
        self.formations = [self.initial] + [
            np.asarray(b.gammas, float).reshape(-1, 3) for b in self.blends
        ]
        self._starts = np.array([b.start for b in self.blends])
        self._ends = np.array([b.end for b in self.blends])

    @property
    def n(self) -> int:
        return int(self.initial.shape[0])

    def poly(self, t0: float, t1: float) -> PiecewisePoly:
        """γ as a piecewise quintic with 3n channels (drone-major) over [t0, t1]."""
        b = SegmentBuilder(self.initial.reshape(-1), t0)
        for blend in self.blends:
            b.hold(blend.start - b.t)
            b.rest_to(np.asarray(blend.gammas, dtype=float).reshape(-1), blend.duration)
        b.hold(t1 - b.t)
        return b.build()

    def formation_at(self, t: float) -> int:
        """Index of the formation in force at t: the last one whose blend has finished, or
        the one being blended towards while a blend runs."""
        return int(np.searchsorted(self._starts, t, side="right"))

    def blending(self, t: float) -> bool:
        k = self.formation_at(t)
        return k > 0 and t < self._ends[k - 1]

    def gamma(self, ts: ArrayLike) -> tuple[Array, Array, Array]:
        """γ, γ̇, γ̈ at times ts (T,) → each (T, n, 3)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        g = np.broadcast_to(self.initial, (ts.size, self.n, 3)).copy()
        gv = np.zeros_like(g)
        ga = np.zeros_like(g)
        for k, blend in enumerate(self.blends):
            delta = self.formations[k + 1] - self.formations[k]
            u = (ts - blend.start) / blend.duration
            s, ds, dds = smoothstep(u)
            inside = (u > 0) & (u < 1)
            g += s[:, None, None] * delta
            gv += np.where(inside, ds, 0.0)[:, None, None] * delta / blend.duration
            ga += np.where(inside, dds, 0.0)[:, None, None] * delta / blend.duration**2
        return g, gv, ga
