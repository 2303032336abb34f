"""The compiled plan: every drone's reference x_id(t) = x_1d(t) + γ_i(t) (eq. 8) as one table of
piecewise quintics, sampled in a few microseconds.

:func:`compile_plan` turns a mission (anything shaped like
:class:`groundstation.mission.schema.Mission`; this module never imports the mission package) into
a :class:`CompiledPlan`:

- take-off: the drones start on the floor at x_1d(0) + γ_i with the payload resting below; they
  climb, pass slowly (``lift_speed``) through the band where the cables go taut (the payload leaves
  the floor gently) and stop at ``altitude``;
- goto: a rest-to-rest minimum-jerk move of the leader's reference (C2 at both ends);
- hold: the reference is stationary (these are the steady-state intervals);
- formation: a C2 blend of γ, on its own (the leader holds) or concurrent with the next step;
- land: descend to just above the height where the payload touches the floor, set it down
  slowly, then come down beside it to the floor.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from groundstation.core.control.types import Reference
from groundstation.core.planning.equilibrium import hanging_equilibrium
from groundstation.core.planning.formation import Blend, FormationSchedule
from groundstation.core.planning.trajectory import (
    PiecewisePoly,
    PlanError,
    SegmentBuilder,
    fit_quintic_1d,
    merge,
    min_jerk_duration,
    min_jerk_peaks,
)

Array = NDArray[np.float64]

LIFT_BAND_BELOW = 0.10
"""m below the drone height at which the cables go taut where the slow lift starts."""
LIFT_BAND_ABOVE = 0.15
"""m above it where the slow lift ends (the payload is clear of the floor)."""
DEFAULT_BLEND = 4.0
"""s, blend of a formation step that neither gives ``blend`` nor runs with the next step."""
MIN_BLEND = 0.01
"""s, shortest formation blend: anything shorter is a step in x_id (and below ~1e-12 s the
trajectory builder would drop the segment altogether, so the samples would never see it)."""


@dataclass(frozen=True)
class Phase:
    """One plan step on the timeline."""

    name: str
    kind: str
    """takeoff, goto, hold, formation or land."""
    start: float
    end: float
    step: int
    """Index of the plan step."""
    stationary: bool = False
    """True when x_1d and every γ_i are constant throughout (steady-state measurements)."""

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass
class CompiledPlan:
    """All drones' references over [0, duration]; held at the end state outside."""

    breaks: Array
    """(K+1,) segment start times."""
    coeffs: Array
    """(K, 6, 3n) quintic coefficients in local time, drone-major channels."""
    leader: PiecewisePoly
    """x_1d(t), 3 channels."""
    formation: FormationSchedule
    phases: list[Phase]
    yaw: Array
    """(n,) rad, constant yaw reference."""
    payload_start: Array
    """(3,) where the payload rests at t = 0 (below the drones' static hanging point)."""
    payload_landing: Array
    """(3,) where the landing sets the payload down."""
    lift: tuple[float, float]
    """Times of the slow take-off band (payload leaves the floor inside it)."""
    setdown: tuple[float, float]
    """Times of the slow landing band (payload touches the floor inside it)."""
    leader_index: int = 0
    ids: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._break_list = self.breaks.tolist()
        self._K = len(self._break_list) - 1
        self._n = self.coeffs.shape[2] // 3
        self._t_end = self._break_list[-1]

    @property
    def n(self) -> int:
        return self._n

    @property
    def duration(self) -> float:
        return self._t_end

    @property
    def takeoff_end(self) -> float:
        """End of the take-off step (tracking metrics start here)."""
        return next(p.end for p in self.phases if p.kind == "takeoff")

    @property
    def landing_start(self) -> float:
        """Start of the landing step (tracking metrics stop here)."""
        return next(p.start for p in self.phases if p.kind == "land")

    def stationary_intervals(self) -> list[tuple[float, float]]:
        """(start, end) of every interval where all references are constant."""
        return [(p.start, p.end) for p in self.phases if p.stationary]

    def phase_at(self, t: float) -> Phase:
        for p in self.phases:
            if p.start <= t < p.end:
                return p
        return self.phases[-1] if t >= self.duration else self.phases[0]

    def formation_at(self, t: float) -> int:
        """Index of the formation in force at t (0 = initial; during a blend, its target)."""
        return self.formation.formation_at(t)

    def gammas_at(self, t: float) -> Array:
        """(n, 3) γ_i(t)."""
        return self.formation.gamma([t])[0][0]

    def sample(self, t: float) -> Reference:
        """Every drone's reference at time t (clamped to [0, duration])."""
        t = min(max(float(t), 0.0), self._t_end)
        k = bisect.bisect_right(self._break_list, t) - 1
        if k >= self._K:
            k = self._K - 1
        x = t - self._break_list[k]
        x2 = x * x
        x3 = x2 * x
        B = np.array(
            [
                [1.0, x, x2, x3, x2 * x2, x3 * x2],
                [0.0, 1.0, 2 * x, 3 * x2, 4 * x3, 5 * x2 * x2],
                [0.0, 0.0, 2.0, 6 * x, 12 * x2, 20 * x3],
            ]
        )
        out = (B @ self.coeffs[k]).reshape(3, self._n, 3)
        return Reference(pos=out[0], vel=out[1], acc=out[2], yaw=self.yaw.copy())

    def sample_many(self, ts: Any) -> tuple[Array, Array, Array]:
        """Positions, velocities, accelerations at times ts (T,) → each (T, n, 3)."""
        ts = np.clip(np.atleast_1d(np.asarray(ts, dtype=float)), 0.0, self._t_end)
        idx = np.clip(np.searchsorted(self.breaks, ts, side="right") - 1, 0, self._K - 1)
        x = (ts - self.breaks[idx])[:, None]
        c = self.coeffs[idx]
        pos = c[:, 5]
        vel = 5 * c[:, 5]
        acc = 20 * c[:, 5]
        for j in (4, 3, 2, 1, 0):
            pos = pos * x + c[:, j]
            if j >= 1:
                vel = vel * x + j * c[:, j]
            if j >= 2:
                acc = acc * x + j * (j - 1) * c[:, j]
        shape = (ts.size, self._n, 3)
        return pos.reshape(shape), vel.reshape(shape), acc.reshape(shape)

    def leader_many(self, ts: Any) -> tuple[Array, Array, Array]:
        """x_1d, ẋ_1d, ẍ_1d at times ts → each (T, 3)."""
        return self.leader.eval_many(np.clip(np.asarray(ts, dtype=float), 0.0, self._t_end))


# --- compilation --------------------------------------------------------------------------------


def hang_depth(
    gammas: Array,
    cable_lengths: Array,
    payload_mass: float,
    step: int | None = None,
    field: str | None = None,
    what: str = "this formation",
) -> tuple[float, Array]:
    """Static depth of the payload below level drones at offsets γ (and its (x, y) offset).

    Raises :class:`PlanError` carrying ``step`` and ``field`` (the plan step and field that set
    the formation) when no point is within reach of every cable.
    """
    X = np.asarray(gammas, dtype=float).copy()
    X[:, 2] = 0.0
    eq = hanging_equilibrium(X, cable_lengths, payload_mass)
    if not eq.ok:
        raise PlanError(f"the payload cannot hang from {what}: {eq.reason}", step, field)
    return float(-eq.pos[2]), np.asarray(eq.pos[:2], dtype=float)


def _vertical(
    b: SegmentBuilder,
    z_to: float,
    speed: float,
    lift_speed: float,
    max_acc: float,
    band: tuple[float, float],
    step: int,
) -> tuple[float, float]:
    """Move the builder vertically (at rest → at rest) to z_to, crossing ``band`` (lo, hi) at
    ``lift_speed``. Returns the times the band crossing starts and ends."""
    x, y, z0 = (float(v) for v in b.pos)
    up = z_to > z0
    lo, hi = band
    lift_speed = min(lift_speed, speed)
    near, far = (lo, hi) if up else (hi, lo)
    margin = 0.02
    ok = (near - z0) * (1 if up else -1) > margin and (z_to - far) * (1 if up else -1) > margin
    t_a = b.t
    if not ok:
        # too short for a fast part: the whole move at lift speed
        T = min_jerk_duration(z_to - z0, lift_speed, max_acc)
        b.rest_to([x, y, z_to], T)
        return t_a, b.t
    vl = lift_speed if up else -lift_speed
    try:
        _, T1 = fit_quintic_1d(z0, 0.0, near, vl, speed, max_acc)
        _, T3 = fit_quintic_1d(far, vl, z_to, 0.0, speed, max_acc)
    except PlanError as e:
        raise PlanError(str(e), step) from None
    b.quintic_to([x, y, near], [0, 0, vl], [0, 0, 0], T1)
    t_band0 = b.t
    b.linear([0.0, 0.0, vl], abs(far - near) / lift_speed)
    t_band1 = b.t
    b.quintic_to([x, y, z_to], [0, 0, 0], [0, 0, 0], T3)
    return t_band0, t_band1


def compile_plan(mission: Any) -> CompiledPlan:
    """Compile a mission (see module docstring) into every drone's reference.

    Raises :class:`PlanError` (with the step index) when a given duration breaks its step's
    speed/acceleration limits or a formation cannot hold the payload.
    """
    ids: list[int] = list(mission.ids)
    n = len(ids)
    index = {i: k for k, i in enumerate(ids)}
    leader = mission.team.leader
    team = mission.team_params()
    cables = np.asarray(team.cable_length, dtype=float)
    m0 = float(team.payload_mass[0])
    r0 = float(team.payload_radius[0])
    floor = float(mission.environment_spec.floor_z)
    safety = mission.safety

    gam = np.zeros((n, 3))
    for i, g in mission.team.formation.items():
        if i in index and i != leader:
            gam[index[i]] = g
    initial = gam.copy()

    start = np.array([*mission.team.start, floor], dtype=float)
    b = SegmentBuilder(start, 0.0)
    phases: list[Phase] = []
    blends: list[Blend] = []
    pending: tuple[Array, float | None, int] | None = None
    lift = (0.0, 0.0)
    setdown = (0.0, 0.0)
    payload_start = np.zeros(3)
    payload_landing = np.zeros(3)

    def name_of(step: Any, k: int) -> str:
        return step.name or f"{step.type}{k}"

    for k, step in enumerate(mission.plan):
        t0 = b.t
        kind = step.type
        if kind == "takeoff":
            depth, off = hang_depth(
                gam, cables, m0, k, None, "the initial formation (team.formation)"
            )
            payload_start = np.array([start[0] + off[0], start[1] + off[1], floor + r0])
            z_taut = floor + r0 + depth
            band = (max(z_taut - LIFT_BAND_BELOW, floor), z_taut + LIFT_BAND_ABOVE)
            speed = min(step.climb_speed, safety.max_speed)
            acc = min(step.max_acceleration, safety.max_acceleration)
            lift = _vertical(b, step.altitude, speed, step.lift_speed, acc, band, k)
            if step.duration is not None:
                need = b.t - t0
                if step.duration < need - 1e-9:
                    raise PlanError(
                        f"take-off needs at least {need:.2f} s at climb_speed {step.climb_speed} "
                        f"and lift_speed {step.lift_speed} m/s; duration is {step.duration} s",
                        k,
                        "duration",
                    )
                b.hold(t0 + step.duration - b.t)
            phases.append(Phase(name_of(step, k), kind, t0, b.t, k))
        elif kind in ("goto", "hold"):
            if kind == "goto":
                target = np.asarray(step.target, dtype=float)
                dist = float(np.linalg.norm(target - b.pos))
                vmax = min(step.max_speed, safety.max_speed)
                amax = min(step.max_acceleration, safety.max_acceleration)
                if step.duration is None:
                    T = min_jerk_duration(dist, vmax, amax)
                else:
                    T = float(step.duration)
                    v_pk, a_pk = min_jerk_peaks(dist, T)
                    if v_pk > vmax * (1 + 1e-9) or a_pk > amax * (1 + 1e-9):
                        T_min = min_jerk_duration(dist, vmax, amax)
                        raise PlanError(
                            f"goto over {dist:.2f} m in {T} s peaks at {v_pk:.2f} m/s and "
                            f"{a_pk:.2f} m/s² (limits {vmax} m/s, {amax} m/s²); it needs at "
                            f"least {T_min:.2f} s",
                            k,
                            "duration",
                        )
                if dist > 0 and T > 0:
                    b.rest_to(target, T)
                elif T > 0:
                    b.hold(T)
            else:
                T = float(step.duration)
                b.hold(T)
            blending = False
            if pending is not None:
                new, blend, kf = pending
                Tb = T if blend is None else float(blend)
                if Tb > T + 1e-9 or Tb <= 0:
                    raise PlanError(
                        f"the formation blend ({Tb:.2f} s) must fit within the next step "
                        f"({T:.2f} s)",
                        kf,
                        "blend",
                    )
                if Tb < MIN_BLEND:
                    raise PlanError(
                        f"the formation blend ({Tb:.3g} s) is shorter than {MIN_BLEND} s: a step "
                        "in the drones' references",
                        kf,
                        "blend" if blend is not None else "with_next",
                    )
                blends.append(Blend(t0, Tb, new, kf))
                gam = new
                pending = None
                blending = True
            phases.append(
                Phase(
                    name_of(step, k), kind, t0, b.t, k, stationary=kind == "hold" and not blending
                )
            )
        elif kind == "formation":
            new = gam.copy()
            for i, g in step.gammas.items():
                if i in index and i != leader:
                    new[index[i]] = g
            hang_depth(new, cables, m0, k, "gammas")  # the payload must be able to hang from it
            if step.with_next:
                pending = (new, step.blend, k)
            else:
                Tb = DEFAULT_BLEND if step.blend is None else float(step.blend)
                if Tb < MIN_BLEND:
                    raise PlanError(
                        f"the formation blend ({Tb:.3g} s) is shorter than {MIN_BLEND} s: a step "
                        "in the drones' references",
                        k,
                        "blend",
                    )
                blends.append(Blend(t0, Tb, new, k))
                b.hold(Tb)
                gam = new
            phases.append(Phase(name_of(step, k), kind, t0, b.t, k))
        elif kind == "land":
            depth, off = hang_depth(gam, cables, m0, k)  # checked where γ was set; never fails
            x, y = float(b.pos[0]), float(b.pos[1])
            payload_landing = np.array([x + off[0], y + off[1], floor + r0])
            z_touch = floor + r0 + depth
            band = (max(z_touch - LIFT_BAND_BELOW, floor), z_touch + LIFT_BAND_ABOVE)
            speed = min(step.descent_speed, safety.max_speed)
            acc = min(step.max_acceleration, safety.max_acceleration)
            setdown = _vertical(b, floor, speed, step.lift_speed, acc, band, k)
            phases.append(Phase(name_of(step, k), kind, t0, b.t, k))
        else:  # pragma: no cover - the schema admits no other step
            raise PlanError(f"unknown step type {kind!r}", k, "type")

    if b.t <= 0:
        raise PlanError("the plan has zero duration")
    leader_poly = b.build()
    schedule = FormationSchedule(initial, blends)
    gamma_poly = schedule.poly(0.0, b.t)
    breaks, coeffs = merge([leader_poly, gamma_poly], 0.0, b.t)
    # x_id = x_1d + γ_i: add the leader's three channels to every drone's
    lead = coeffs[:, :, :3]
    gam_c = coeffs[:, :, 3:].reshape(len(breaks) - 1, 6, n, 3)
    drones = (gam_c + lead[:, :, None, :]).reshape(len(breaks) - 1, 6, 3 * n)
    yaw = np.full(n, math.radians(float(mission.team.yaw_deg)))
    return CompiledPlan(
        breaks=breaks,
        coeffs=drones,
        leader=leader_poly,
        formation=schedule,
        phases=phases,
        yaw=yaw,
        payload_start=payload_start,
        payload_landing=payload_landing,
        lift=lift,
        setdown=setdown,
        leader_index=index[leader],
        ids=ids,
    )


def handover_time(plan: CompiledPlan, alt: float) -> float:
    """First plan time at which every drone's reference is at or above ``alt`` (bisection): where
    force control takes over from the flight controllers' own take-off."""
    lo, hi = 0.0, plan.takeoff_end
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if plan.sample(mid).pos[:, 2].min() >= alt:
            hi = mid
        else:
            lo = mid
    return hi
