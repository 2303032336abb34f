"""The reference the station streams: the mission's plan, time-warped, with the operator's live
formation (γ) and leader moves on top. Pure: times are passed in, no clock, no I/O.

Every drone's reference is (eq. 8) x_id(t) = x_1d(t) + γ_i(t), here

    x_i(t) = L(τ(t)) + δ(t) + Γ_i(t)

- t is the **mission time** (monotone, the setpoints' ``t``); τ is the **plan time**, advanced at
  rate s ∈ [0, 1] by :class:`PlanClock` (s = 1 flying, 0 paused, a smooth ramp in between, so a
  pause decelerates the team instead of stepping its velocity reference);
- L(τ) is the plan's leader reference x_1d; Γ_i(t) is the plan's γ_i(τ) (the plan's x_i − x_1d)
  until the operator commits a live formation, then the :class:`FormationPlanner`'s γ_i(t);
- δ(t) is the operator's goto offset of the leader: a C2 (quintic) blend, 0 by default.

With time warping, d/dt L(τ) = s L'(τ) and d²/dt² L(τ) = s² L''(τ) + ṡ L'(τ).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from groundstation.core.control.types import Reference
from groundstation.core.planning.trajectory import quintic_coeffs

Array = NDArray[np.float64]

RAMP_S = 1.0
"""s, default duration of the plan-rate ramp of a pause or resume."""


def _smoothstep(u: float) -> tuple[float, float, float]:
    """h(u) = 3u² − 2u³ on [0, 1], its derivative, and H(u) = ∫₀ᵘ h = u³ − u⁴/2."""
    u = min(max(u, 0.0), 1.0)
    return 3 * u * u - 2 * u**3, 6 * u * (1 - u), u**3 - 0.5 * u**4


@dataclass
class PlanClock:
    """Plan time τ advanced at a rate s that ramps smoothly (C1) between 0 and 1.

    ``set_rate(t, target, ramp)`` starts a ramp at mission time t; :meth:`at` gives (τ, s, ṡ) at
    any t ≥ the last ramp's start, from closed forms (no integration error): during a ramp of
    length T from s0 to s1 started at t0 (u = (t − t0)/T), s = s0 + (s1 − s0) h(u) and
    τ = τ0 + s0 (t − t0) + (s1 − s0) T H(u).
    """

    tau0: float = 0.0
    t0: float = 0.0
    s0: float = 0.0
    s1: float = 0.0
    ramp: float = 0.0

    def at(self, t: float) -> tuple[float, float, float]:
        """(τ, s, ṡ) at mission time t."""
        dt = max(t - self.t0, 0.0)
        if self.ramp <= 0.0 or self.s0 == self.s1:
            return self.tau0 + self.s1 * dt, self.s1, 0.0
        T = self.ramp
        if dt >= T:
            _, _, H1 = _smoothstep(1.0)
            tau_end = self.tau0 + self.s0 * T + (self.s1 - self.s0) * T * H1
            return tau_end + self.s1 * (dt - T), self.s1, 0.0
        h, dh, H = _smoothstep(dt / T)
        ds = self.s1 - self.s0
        return self.tau0 + self.s0 * dt + ds * T * H, self.s0 + ds * h, ds * dh / T

    def set_rate(self, t: float, target: float, ramp: float = RAMP_S) -> None:
        """Ramp the rate from its value at t to ``target`` over ``ramp`` s."""
        tau, s, _ = self.at(t)
        self.tau0, self.t0, self.s0, self.s1, self.ramp = tau, t, s, float(target), float(ramp)

    def jump(self, t: float, tau: float, rate: float) -> None:
        """Set τ(t) = tau with rate ``rate`` at once (start of a flight phase, no ramp)."""
        self.tau0, self.t0, self.s0, self.s1, self.ramp = float(tau), t, rate, rate, 0.0

    def ramping(self, t: float) -> bool:
        return self.ramp > 0 and self.s0 != self.s1 and t - self.t0 < self.ramp


@dataclass
class Blend3:
    """A C2 quintic blend of a d-channel quantity from (p0, v0, a0) at t0 to rest at p1 at t0+T."""

    t0: float
    T: float
    coeffs: Array
    """(6, d)"""

    @classmethod
    def rest_to(cls, t0: float, T: float, p0: Array, v0: Array, a0: Array, p1: Array) -> Blend3:
        z = np.zeros_like(p1)
        return cls(t0, T, quintic_coeffs(p0, v0, a0, p1, z, z, T))

    def at(self, ts: Array) -> tuple[Array, Array, Array]:
        """(T, d) each: value, first and second derivative at times ts (held outside)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        tau = np.clip(ts - self.t0, 0.0, self.T)[:, None]
        c = self.coeffs
        p, v, a = c[5], 5 * c[5], 20 * c[5]
        for k in (4, 3, 2, 1, 0):
            p = p * tau + c[k]
            if k >= 1:
                v = v * tau + k * c[k]
            if k >= 2:
                a = a * tau + k * (k - 1) * c[k]
        out = (ts - self.t0 >= self.T) | (ts < self.t0)
        return p, np.where(out[:, None], 0.0, v), np.where(out[:, None], 0.0, a)


class LiveReference:
    """x_i(t) = L(τ) + δ(t) + Γ_i(t) over a compiled plan (see the module docstring)."""

    def __init__(self, plan, gamma_live=None) -> None:
        """``plan``: a :class:`~groundstation.core.planning.reference.CompiledPlan`;
        ``gamma_live``: None, or a callable ts → (γ, γ̇, γ̈) each (T, n, 3) that replaces the
        plan's γ (set by :meth:`override_gammas`)."""
        self.plan = plan
        self.n = plan.n
        self.clock = PlanClock()
        self.gamma_live = gamma_live
        self._offset: Blend3 | None = None
        self._offset_end = np.zeros(3)
        self.rev = 0
        """Counts the operator's changes (:meth:`override_gammas`, :meth:`set_offset`); with
        :attr:`clock`'s fields it tells whether the reference changed (:meth:`version`)."""

    def snapshot(self) -> LiveReference:
        """A copy that later changes of this one do not reach (its own clock; the plan, the
        blends and the γ source are never modified in place, so they are shared): what a
        formation check on a worker thread reads while the loop goes on."""
        snap = copy.copy(self)
        snap.clock = copy.copy(self.clock)
        return snap

    def version(self) -> tuple[int, float, float, float, float, float]:
        """Equal before and after a stretch of time iff nothing changed the reference: no
        formation committed, no goto offset set, no pause, resume or plan-clock jump."""
        c = self.clock
        return (self.rev, c.tau0, c.t0, c.s0, c.s1, c.ramp)

    # --- pieces ----------------------------------------------------------------------------------

    def leader(self, ts: Array) -> tuple[Array, Array, Array]:
        """The leader's reference L(τ(t)) + δ(t) and its t-derivatives, each (T, 3).

        Times after the last rate change are predicted with the plan clock as it stands (for the
        planner's checks of a request)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        warp = np.array([self.clock.at(float(t)) for t in ts]).reshape(-1, 3)
        s, ds = warp[:, 1:2], warp[:, 2:3]
        p, v, a = self.plan.leader_many(warp[:, 0])
        dp, dv, da = self.offset(ts)
        return p + dp, s * v + dv, s * s * a + ds * v + da

    def offset(self, ts: Array) -> tuple[Array, Array, Array]:
        """δ(t), δ̇, δ̈ each (T, 3)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        if self._offset is None:
            z = np.zeros((ts.size, 3))
            return z + self._offset_end, z, z.copy()
        return self._offset.at(ts)

    def plan_gammas(self, t: float) -> tuple[Array, Array, Array]:
        """The plan's Γ = x_i − x_1d at τ(t), time-warped, each (n, 3)."""
        tau, s, ds = self.clock.at(t)
        P, V, A = self.plan.sample_many([tau])
        lp, lv, la = self.plan.leader_many([tau])
        g, gv, ga = P[0] - lp[0], V[0] - lv[0], A[0] - la[0]
        return g, s * gv, s * s * ga + ds * gv

    def gammas(self, t: float) -> tuple[Array, Array, Array]:
        """Γ(t), Γ̇, Γ̈ flying now, each (n, 3)."""
        if self.gamma_live is not None:
            g, gv, ga = self.gamma_live(np.array([t]))
            return g[0], gv[0], ga[0]
        return self.plan_gammas(t)

    # --- operator changes ------------------------------------------------------------------------

    def override_gammas(self, gamma_live) -> None:
        """From now on Γ comes from ``gamma_live`` (ts → (γ, γ̇, γ̈)), not the plan."""
        self.gamma_live = gamma_live
        self.rev += 1

    def offset_blend(self, t: float, target_offset: Array, duration: float) -> Blend3:
        """The blend δ(t) → ``target_offset`` over ``duration`` (not applied)."""
        p0, v0, a0 = (x[0] for x in self.offset(np.array([t])))
        return Blend3.rest_to(t, duration, p0, v0, a0, np.asarray(target_offset, dtype=float))

    def set_offset(self, blend: Blend3) -> None:
        self._offset = blend
        self._offset_end = blend.at(np.array([blend.t0 + blend.T]))[0][0]
        self.rev += 1

    # --- sampling --------------------------------------------------------------------------------

    def sample(self, t: float) -> Reference:
        """Every drone's reference at mission time t."""
        lp, lv, la = (x[0] for x in self.leader(np.array([t])))
        g, gv, ga = self.gammas(t)
        return Reference(pos=lp + g, vel=lv + gv, acc=la + ga, yaw=self.plan.yaw.copy())

    def plan_time(self, t: float) -> float:
        return self.clock.at(t)[0]
