"""Live formation changes: check an operator's request for new γ before the team flies it.

:class:`FormationPlanner` holds the current plan state (team, environment, safety limits, the
leader's reference and the γ trajectory, including a blend in progress). :meth:`request` builds the
blend the team would fly — a quintic per follower from the current γ(t_now), γ̇, γ̈ to the new γ at
rest after ``blend_s`` (C2, so a request during a blend never steps the references) — samples it
densely and runs the same checks as the mission validator
(:func:`~groundstation.core.planning.feasibility.check_samples`): separation along the blend, cable
reach, payload clearance, thrust margin, geofence, speed limits. Accepted requests become the
current γ trajectory only when passed to :meth:`commit` (or with ``apply=True``).

Pure: no clocks (the caller passes t_now), no I/O. Drone keys are drone ids (default 1..n, the
leader is ``drone_ids[leader]``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.geometry import Environment
from groundstation.core.planning.feasibility import (
    ERROR,
    FeasibilityReport,
    Finding,
    PlanSamples,
    SafetyLimits,
    check_samples,
)
from groundstation.core.planning.trajectory import quintic_coeffs
from groundstation.core.vehicle import TeamParams

Array = NDArray[np.float64]
LeaderRef = Callable[[Array], tuple[Array, Array, Array]]
"""ts (T,) → (pos, vel, acc), each (T, 3): the leader's reference x_1d and its derivatives."""


@dataclass(frozen=True)
class FormationDecision:
    """The verdict on one formation request."""

    accepted: bool
    reasons: list[str]
    """One line per blocking problem (empty when accepted)."""
    payload_pos: Array
    """(3,) predicted static payload position at the end of the blend (NaN when unreachable)."""
    tensions: Array
    """(n,) cable tensions at the end of the blend, N."""
    t_start: float
    t_end: float
    gammas: Array
    """(n, 3) target γ (leader row 0)."""
    payload_lift: float
    """Change of the payload's height relative to the leader, m (+ up)."""
    min_separation: float
    peak_thrust_fraction: float
    findings: list[Finding] = field(default_factory=list)
    """Every finding of the check, warnings included."""
    _coeffs: Array | None = field(default=None, repr=False, compare=False)


class FormationPlanner:
    """Current formation state and checker for live γ requests."""

    def __init__(
        self,
        team: TeamParams,
        env: Environment,
        gammas: ArrayLike,
        limits: SafetyLimits | None = None,
        leader: int = 0,
        drone_ids: Sequence[int] | None = None,
        leader_pos: ArrayLike | None = None,
        leader_ref: LeaderRef | None = None,
        payload_force: ArrayLike | None = None,
        samples_per_blend: int = 41,
        settle_s: float = 0.0,
    ) -> None:
        """gammas: (n, 3) current γ (the leader's row is ignored and set to 0).

        The leader's reference is ``leader_ref`` when given, else a hover at ``leader_pos``.
        ``settle_s``: also check this long after the blend ends (the new formation held).
        """
        self.team = team
        self.env = env
        self.limits = limits or SafetyLimits()
        self.n = team.n
        self.leader = int(leader)
        self.ids = list(drone_ids) if drone_ids is not None else list(range(1, self.n + 1))
        g = np.array(gammas, dtype=float).reshape(self.n, 3)
        g[self.leader] = 0.0
        self._g0 = g
        self._coeffs: Array | None = None  # (6, n*3) blend quintic in τ = t − t0
        self._t0 = 0.0
        self._T = 0.0
        self.leader_ref = leader_ref
        self.leader_pos = np.zeros(3) if leader_pos is None else np.asarray(leader_pos, float)
        self.payload_force = payload_force
        self.samples_per_blend = int(samples_per_blend)
        self.settle_s = float(settle_s)

    # --- state ---------------------------------------------------------------------------------

    def set_leader(self, pos: ArrayLike | None = None, ref: LeaderRef | None = None) -> None:
        """Hover the leader at ``pos`` or follow ``ref`` (one of them)."""
        self.leader_ref = ref
        if pos is not None:
            self.leader_pos = np.asarray(pos, dtype=float)

    def gammas_at(self, ts: ArrayLike) -> tuple[Array, Array, Array]:
        """γ, γ̇, γ̈ at times ts (T,) → each (T, n, 3)."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        T_ = ts.shape[0]
        if self._coeffs is None:
            z = np.zeros((T_, self.n, 3))
            return np.broadcast_to(self._g0, (T_, self.n, 3)).copy(), z, z.copy()
        tau = np.clip(ts - self._t0, 0.0, self._T)[:, None]
        c = self._coeffs
        pos = c[5]
        vel = 5 * c[5]
        acc = 20 * c[5]
        for k in (4, 3, 2, 1, 0):
            pos = pos * tau + c[k]
            if k >= 1:
                vel = vel * tau + k * c[k]
            if k >= 2:
                acc = acc * tau + k * (k - 1) * c[k]
        done = (ts - self._t0 >= self._T) | (ts < self._t0)
        vel = np.where(done[:, None], 0.0, vel)
        acc = np.where(done[:, None], 0.0, acc)
        shape = (T_, self.n, 3)
        return pos.reshape(shape), vel.reshape(shape), acc.reshape(shape)

    def _leader(self, ts: Array) -> tuple[Array, Array, Array]:
        if self.leader_ref is not None:
            p, v, a = self.leader_ref(ts)
            return np.asarray(p, float), np.asarray(v, float), np.asarray(a, float)
        z = np.zeros((ts.shape[0], 3))
        return np.broadcast_to(self.leader_pos, z.shape), z, z

    # --- requests ------------------------------------------------------------------------------

    def request(
        self,
        t_now: float,
        new_gammas: Mapping[int, ArrayLike],
        blend_s: float,
        apply: bool = False,
    ) -> FormationDecision:
        """Check a blend from the current γ(t_now) to ``new_gammas`` (by drone id) over blend_s."""
        reasons: list[str] = []
        g0, gd0, gdd0 = (a[0] for a in self.gammas_at([t_now]))
        target = g0.copy()
        for key, g in new_gammas.items():
            if key not in self.ids:
                reasons.append(f"drone {key} is not in the team")
                continue
            i = self.ids.index(key)
            if i == self.leader:
                reasons.append(f"drone {key} is the leader: γ is for followers")
                continue
            gv = np.asarray(g, dtype=float).reshape(-1)
            if gv.shape != (3,) or not np.all(np.isfinite(gv)):
                reasons.append(f"γ for drone {key} must be three finite numbers")
                continue
            target[i] = gv
        if not (np.isfinite(blend_s) and blend_s > 0):
            reasons.append(f"blend time must be positive, got {blend_s}")
        if reasons:
            nan = np.full(3, np.nan)
            return FormationDecision(
                False, reasons, nan, np.full(self.n, np.nan), t_now, t_now, target,
                float("nan"), float("nan"), float("nan"),
            )  # fmt: skip

        shape = (self.n * 3,)
        z = np.zeros(shape)
        coeffs = quintic_coeffs(
            g0.reshape(shape), gd0.reshape(shape), gdd0.reshape(shape), target.reshape(shape),
            z, z, blend_s,
        )  # fmt: skip
        k = max(self.samples_per_blend, 2)
        ts = t_now + np.linspace(0.0, blend_s, k)
        if self.settle_s > 0:
            ts = np.concatenate([ts, t_now + blend_s + np.linspace(0, self.settle_s, 5)[1:]])
        tau = np.clip(ts - t_now, 0.0, blend_s)[:, None]
        gp = coeffs[5]
        gv = 5 * coeffs[5]
        ga = 20 * coeffs[5]
        for j in (4, 3, 2, 1, 0):
            gp = gp * tau + coeffs[j]
            if j >= 1:
                gv = gv * tau + j * coeffs[j]
            if j >= 2:
                ga = ga * tau + j * (j - 1) * coeffs[j]
        Tn = ts.shape[0]
        gp = gp.reshape(Tn, self.n, 3)
        gv = gv.reshape(Tn, self.n, 3)
        ga = ga.reshape(Tn, self.n, 3)
        lp, lv, la = self._leader(ts)
        samples = PlanSamples(
            ts,
            lp[:, None, :] + gp,
            lv[:, None, :] + gv,
            la[:, None, :] + ga,
            phase=None,
            phase_labels=("formation change",),
        )
        rep: FeasibilityReport = check_samples(
            samples, self.team, self.env, self.limits, self.payload_force, self.ids
        )
        errors = [f for f in rep.findings if f.severity == ERROR]
        last = ts.shape[0] - 1 if self.settle_s <= 0 else k - 1
        pay = rep.payload_pos[last]
        rel0 = rep.payload_pos[0, 2] - lp[0, 2]
        rel1 = pay[2] - lp[last, 2]
        dec = FormationDecision(
            accepted=not errors,
            reasons=[f.message for f in errors],
            payload_pos=pay.copy(),
            tensions=rep.tensions[last].copy(),
            t_start=float(t_now),
            t_end=float(t_now + blend_s),
            gammas=target,
            payload_lift=float(rel1 - rel0),
            min_separation=float(rep.min_separation[0]),
            peak_thrust_fraction=float(rep.peak_thrust_fraction[0]),
            findings=list(rep.findings),
            _coeffs=coeffs,
        )
        if apply and dec.accepted:
            self.commit(dec)
        return dec

    def commit(self, decision: FormationDecision) -> None:
        """Make an accepted decision the current γ trajectory."""
        if not decision.accepted or decision._coeffs is None:
            raise ValueError("only accepted decisions can be committed")
        self._coeffs = decision._coeffs
        self._t0 = decision.t_start
        self._T = decision.t_end - decision.t_start
        self._g0 = decision.gammas.copy()
