"""Validate a mission: schema (the loader), compilation (the planner) and flight feasibility.

:func:`validate_file` / :func:`validate_mission` return a :class:`ValidationReport`: every schema
issue with its field path and line, plan-compilation errors, the feasibility findings of
:func:`groundstation.core.planning.feasibility.check_samples` on the compiled plan sampled every
``dt`` seconds (and densely along every formation blend), each tied to the plan step it happens in
(path ``plan[k]`` and that step's line), and a summary: duration, distance, the payload's predicted
height per formation, minimum clearances and separation, peak thrust fraction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.core.geometry import Box, Environment
from groundstation.core.planning.equilibrium import hanging_equilibrium
from groundstation.core.planning.feasibility import (
    ERROR,
    WARNING,
    FeasibilityReport,
    Finding,
    PlanSamples,
    SafetyLimits,
    check_samples,
)
from groundstation.mission.errors import MissionError, MissionIssue
from groundstation.mission.loader import (
    DEFAULT_LIMITS,
    SourceMap,
    parse_mission_with_positions,
    read_text,
    source_map,
)

MAX_DURATION = 86400.0
"""s: longer plans are rejected rather than sampled (a typo like ``duration: 4e61``)."""
BLEND_SAMPLES = 61
"""Minimum number of samples along every formation blend."""


@dataclass
class Problem:
    """One line of the report: a schema issue, a plan error or a feasibility finding."""

    severity: str
    source: str
    """"schema", "plan" or "feasibility"."""
    path: str
    message: str
    line: int | None = None
    column: int | None = None
    finding: Finding | None = None

    def __str__(self) -> str:
        where = f"line {self.line}: " if self.line is not None else ""
        path = f"{self.path}: " if self.path else ""
        return f"{where}{path}{self.message}"

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "severity": self.severity,
            "source": self.source,
            "path": self.path,
            "line": self.line,
            "column": self.column,
            "message": self.message,
        }
        if self.finding is not None:
            f = self.finding
            d.update(
                kind=f.kind,
                t=f.t,
                t_start=f.t_start,
                t_end=f.t_end,
                drones=list(f.drones),
                obstacle=f.obstacle,
                value=f.value,
                limit=f.limit,
            )
        return d


@dataclass
class ValidationReport:
    source: str
    problems: list[Problem] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    feasibility: FeasibilityReport | None = None

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == ERROR]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == WARNING]

    @property
    def ok(self) -> bool:
        return not self.errors

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "valid": self.ok,
            "errors": [p.to_dict() for p in self.errors],
            "warnings": [p.to_dict() for p in self.warnings],
            "summary": self.summary,
        }

    def format_text(self) -> str:
        ne, nw = len(self.errors), len(self.warnings)
        verdict = "valid" if self.ok else "INVALID"
        out = [
            f"{self.source}: {verdict} ({ne} error{'s' * (ne != 1)}, {nw} warning{'s' * (nw != 1)})"
        ]
        if self.errors:
            out.append("errors:")
            out += [f"  {p}" for p in self.errors]
        if self.warnings:
            out.append("warnings:")
            out += [f"  {p}" for p in self.warnings]
        s = self.summary
        if s:
            out.append("summary:")
            out.append(
                f"  duration {s['duration_s']:.1f} s, leader path {s['distance_m']:.2f} m, "
                f"peak speed {s['peak_speed']:.2f} m/s, peak acceleration "
                f"{s['peak_acceleration']:.2f} m/s²"
            )
            for f in s["formations"]:
                gam = ", ".join(f"γ{k}={_v(g)}" for k, g in f["gammas"].items())
                if f["ok"]:
                    flown = (
                        f", flown with the payload at z {f['payload_z_min']:.2f}–"
                        f"{f['payload_z_max']:.2f} m"
                        if f["payload_z_min"] is not None
                        else ""
                    )
                    ten = "/".join(f"{x:.2f}" for x in f["tensions"])
                    out.append(
                        f"  formation {f['index']} ({gam}): payload "
                        f"{f['depth_below_leader']:.2f} m below the leader{flown}; tensions {ten} N"
                    )
                else:
                    out.append(f"  formation {f['index']} ({gam}): {f['reason']}")
            sep = s["min_separation"]
            if sep["value"] is not None:
                out.append(
                    f"  min separation {sep['value']:.2f} m (drones {sep['drones'][0]} and "
                    f"{sep['drones'][1]} at t={sep['t']:.1f} s)"
                )
            for key, c in s["min_clearance"].items():
                out.append(f"  min clearance {key}: {c['value']:.2f} m at t={c['t']:.1f} s")
            th = s["peak_thrust"]
            out.append(
                f"  peak thrust {th['fraction']:.0%} of f_max (drone {th['drone']} at "
                f"t={th['t']:.1f} s; limit {th['limit']:.0%})"
            )
        return "\n".join(out)


def _v(g: Any) -> str:
    return "[" + ", ".join(f"{x:.2f}" for x in g) + "]"


# --- conversions ---------------------------------------------------------------------------------


def safety_limits(mission: Any) -> SafetyLimits:
    s = mission.safety
    fence = s.geofence
    return SafetyLimits(
        separation=s.separation,
        geofence=Box(fence.name or "geofence", fence.lo, fence.hi),
        max_speed=s.max_speed,
        max_acceleration=s.max_acceleration,
        max_tilt_deg=s.max_tilt_deg,
        drone_clearance=s.drone_clearance,
        payload_clearance=s.payload_clearance,
        cable_clearance=s.cable_clearance,
        thrust_margin=s.thrust_margin,
        payload_swing=s.payload_swing,
    )


def environment(mission: Any) -> Environment:
    """The mission's environment (the same conversion the simulator uses)."""
    return mission.environment()


def _phase_label(ph: Any) -> str:
    kind = {"takeoff": "take-off", "land": "landing", "formation": "formation change"}.get(
        ph.kind, ph.kind
    )
    default = f"{ph.kind}{ph.step}"
    named = f" '{ph.name}'" if ph.name and ph.name != default else ""
    return f"{kind}{named} (plan[{ph.step}])"


def plan_samples(plan: Any, dt: float = 0.05, blend_samples: int = BLEND_SAMPLES) -> PlanSamples:
    """Dense samples of a compiled plan: every ``dt``, every phase boundary, and at least
    ``blend_samples`` along every formation blend. Phases label the samples; take-off and landing
    are ``on_ground`` (the payload rests on, leaves or returns to the floor there: no floor check).
    """
    return _plan_samples(plan, dt, blend_samples)[0]


def _plan_samples(
    plan: Any, dt: float = 0.05, blend_samples: int = BLEND_SAMPLES
) -> tuple[PlanSamples, list[int]]:
    """:func:`plan_samples` and, per phase label, the plan step its findings belong to: the
    step's own, or for a blend running alongside a goto/hold, the formation step's."""
    T = float(plan.duration)
    parts = [np.arange(0.0, T, dt), [T]]
    for ph in plan.phases:
        parts.append([ph.start, ph.end])
    for b in plan.formation.blends:
        parts.append(np.linspace(b.start, b.end, blend_samples))
    ts = np.unique(np.clip(np.concatenate([np.asarray(p, dtype=float) for p in parts]), 0.0, T))
    pos, vel, acc = plan.sample_many(ts)
    starts = np.array([ph.start for ph in plan.phases])
    idx = np.clip(np.searchsorted(starts, ts, side="right") - 1, 0, len(plan.phases) - 1)
    labels = [_phase_label(ph) for ph in plan.phases]
    label_steps = [int(ph.step) for ph in plan.phases]
    by_step = {ph.step: ph for ph in plan.phases}
    # samples of a blend running concurrently with a goto/hold (inside the same phase, so the
    # blend's end sample, which is the next phase's start, stays with the next phase) carry a
    # combined label and belong to the formation step
    phase = idx.copy()
    extra: dict[tuple[int, int], int] = {}
    for b in plan.formation.blends:
        inside = (ts >= b.start) & (ts <= b.end)
        for k in np.unique(idx[inside]).tolist():
            ph = plan.phases[k]
            if ph.kind == "formation":
                continue
            sel = inside & (idx == k)
            if ph.start >= b.end - 1e-9 and not (ts[sel] < b.end - 1e-9).any():
                continue  # only the blend's end point falls in this phase: γ is already still
            key = (id(b), k)
            if key not in extra:
                extra[key] = len(labels)
                f_step = b.step if b.step is not None else ph.step
                fph = by_step.get(f_step)
                head = _phase_label(fph) if fph is not None else "formation change"
                labels.append(f"{head} during {labels[k]}")
                label_steps.append(int(f_step))
            phase[sel] = extra[key]
    kinds = np.array([ph.kind for ph in plan.phases])[idx]
    on_ground = (kinds == "takeoff") | (kinds == "land")
    samples = PlanSamples(ts, pos, vel, acc, phase.astype(np.int64), tuple(labels), on_ground)
    return samples, label_steps


def _wind_forces(mission: Any, team: Any, samples: PlanSamples) -> tuple[Any, Any]:
    """Steady drag of the constant wind (relative to the references' motion) on payload, drones."""
    w = np.asarray(mission.wind_spec.constant, dtype=float)
    rho = float(team.air_density)
    rel_d = w - samples.vel  # (T, n, 3)
    drone = 0.5 * rho * team.drag_area[None, :, None] * np.linalg.norm(rel_d, axis=-1)[..., None]
    drone = drone * rel_d
    rel_p = w - samples.vel.mean(axis=1)
    payload = 0.5 * rho * float(team.payload_drag_area[0]) * np.linalg.norm(rel_p, axis=-1)
    return payload[:, None] * rel_p, drone


# --- plan steps and formations in the file ------------------------------------------------------


def _where(positions: SourceMap, *paths: tuple) -> tuple[int | None, int | None]:
    """Line and column of the first of ``paths`` in the file (deepest present part)."""
    for p in paths:
        lc = positions.get(p)
        if lc is not None:
            return lc
    return positions.locate(paths[-1]) if paths else (None, None)


def _formation_reach(mission: Any, positions: SourceMap) -> list[Problem]:
    """Every formation the plan reaches must be able to hold the payload (tied to its step)."""
    team = mission.team_params()
    out: list[Problem] = []
    gam = dict(mission.team.formation)
    ids = list(mission.ids)

    def hang(k: int | None) -> None:
        X = np.zeros((len(ids), 3))
        for i, drone in enumerate(ids):
            if drone in gam and drone != mission.team.leader:
                X[i] = gam[drone]
        eq = hanging_equilibrium(X, team.cable_length, float(team.payload_mass[0]))
        if eq.ok:
            return
        if k is None:
            path, loc = "team.formation", ("team", "formation")
        else:
            path, loc = f"plan[{k}].gammas", ("plan", k, "gammas")
        line, col = _where(positions, loc, loc[:2])
        msg = f"the payload cannot hang from this formation: {eq.reason}"
        out.append(Problem(ERROR, "plan", path, msg, line, col))

    hang(None)
    for k, step in enumerate(mission.plan):
        if step.type == "formation":
            gam.update(step.gammas)
            hang(k)
    return out


# --- the validator -------------------------------------------------------------------------------


def check_plan(
    mission: Any, plan: Any, dt: float = 0.05
) -> tuple[FeasibilityReport, PlanSamples, SafetyLimits, Environment]:
    """Feasibility of a compiled plan of ``mission`` (see :func:`plan_samples`)."""
    env = environment(mission)
    lim = safety_limits(mission)
    rep, samples, _ = _check_plan(mission, plan, dt)
    return rep, samples, lim, env


def _check_plan(
    mission: Any, plan: Any, dt: float
) -> tuple[FeasibilityReport, PlanSamples, list[int]]:
    team = mission.team_params()
    samples, label_steps = _plan_samples(plan, dt)
    pf, df = _wind_forces(mission, team, samples)
    rep = check_samples(
        samples,
        team,
        environment(mission),
        safety_limits(mission),
        payload_force=pf,
        drone_ids=mission.ids,
        drone_force=df,
    )
    return rep, samples, label_steps


def _summary(
    mission: Any, plan: Any, rep: FeasibilityReport, samples: PlanSamples, lim: SafetyLimits
) -> dict[str, Any]:
    team = mission.team_params()
    ids = list(mission.ids)
    lead = plan.leader_index
    lp, _, _ = plan.leader_many(samples.t)
    dist = float(np.linalg.norm(np.diff(lp, axis=0), axis=1).sum())
    formations = []
    sched = plan.formation
    in_blend = np.zeros(len(samples.t), dtype=bool)
    for b in sched.blends:
        in_blend |= (samples.t >= b.start) & (samples.t < b.end)
    which = np.searchsorted([b.start for b in sched.blends], samples.t, side="right")
    air = ~samples.on_ground if samples.on_ground is not None else np.ones(len(samples.t), bool)
    for k, g in enumerate(sched.formations):
        X = np.array(g, dtype=float)
        X[lead] = 0.0
        eq = hanging_equilibrium(X, team.cable_length, float(team.payload_mass[0]))
        sel = (which == k) & ~in_blend & air & np.isfinite(rep.payload_pos[:, 2])
        zs = rep.payload_pos[sel, 2]
        formations.append(
            {
                "index": k,
                "gammas": {ids[i]: [float(x) for x in g[i]] for i in range(len(ids)) if i != lead},
                "ok": bool(eq.ok),
                "reason": eq.reason,
                "depth_below_leader": float(-eq.pos[2]) if eq.ok else None,
                "tensions": [float(x) for x in eq.tensions] if eq.ok else None,
                "payload_z_min": float(zs.min()) if zs.size else None,
                "payload_z_max": float(zs.max()) if zs.size else None,
            }
        )
    sep, sep_t, pair = rep.min_separation
    frac, frac_t, frac_i = rep.peak_thrust_fraction
    return {
        "duration_s": float(plan.duration),
        "distance_m": dist,
        "samples": len(samples.t),
        "peak_speed": rep.peak_speed,
        "peak_acceleration": rep.peak_acceleration,
        "formations": formations,
        "min_separation": {
            "value": float(sep) if np.isfinite(sep) else None,
            "t": float(sep_t),
            "drones": [ids[pair[0]], ids[pair[1]]] if pair[0] >= 0 else [],
            "limit": lim.separation,
        },
        "min_clearance": {k: {"value": v, "t": t} for k, (v, t) in rep.min_clearance.items()},
        "peak_thrust": {
            "fraction": float(frac),
            "t": float(frac_t),
            "drone": ids[frac_i] if frac_i >= 0 else None,
            "limit": 1.0 - lim.thrust_margin,
        },
    }


def validate_mission(
    mission: Any,
    source: str = "<mission>",
    text: str | None = None,
    dt: float = 0.05,
    positions: SourceMap | None = None,
) -> ValidationReport:
    """Compile and check a parsed mission. ``positions`` (from
    :func:`~groundstation.mission.loader.parse_mission_with_positions`) or else ``text`` (the
    file, parsed again for its positions) give findings their lines."""
    from groundstation.core.planning.reference import compile_plan
    from groundstation.core.planning.trajectory import PlanError

    report = ValidationReport(source)
    if positions is None:
        positions = source_map(text, source) if text else SourceMap()
    report.problems += _formation_reach(mission, positions)
    if report.problems:
        return report
    try:
        plan = compile_plan(mission)
    except (ValueError, ArithmeticError) as e:  # PlanError, or a numerically hopeless plan
        if not isinstance(e, PlanError):
            e = PlanError(f"cannot compile the plan: {e}")
        loc: tuple = ("plan",) if e.step is None else ("plan", e.step)
        if e.step is not None and e.field:
            loc = (*loc, e.field)
        path = "plan" if e.step is None else f"plan[{e.step}]" + (f".{e.field}" if e.field else "")
        line, col = _where(positions, loc, loc[:2])
        report.problems.append(Problem(ERROR, "plan", path, str(e), line, col))
        return report
    if not plan.duration <= MAX_DURATION:
        msg = (
            f"the plan lasts {plan.duration:.3g} s; the validator checks plans of up to "
            f"{MAX_DURATION:.0f} s (24 h)"
        )
        report.problems.append(Problem(ERROR, "plan", "plan", msg, *_where(positions, ("plan",))))
        return report
    lim = safety_limits(mission)
    rep, samples, label_steps = _check_plan(mission, plan, dt)
    report.feasibility = rep
    for f in rep.findings:
        k = None
        if f.t is not None:
            w = min(int(np.searchsorted(samples.t, f.t)), len(samples.t) - 1)
            if samples.phase is not None and samples.t[w] == f.t:
                k = label_steps[int(samples.phase[w])]
            else:
                k = plan.phase_at(f.t).step
        path = f"plan[{k}]" if k is not None else ""
        line, col = _where(positions, ("plan", k)) if k is not None else (None, None)
        report.problems.append(Problem(f.severity, "feasibility", path, f.message, line, col, f))
    report.summary = _summary(mission, plan, rep, samples, lim)
    return report


def validate_text(
    text: str, source: str = "<mission>.yaml", dt: float = 0.05, max_bytes: int | None = None
) -> ValidationReport:
    """Parse, compile and check mission text (YAML or JSON by ``source``'s suffix); text over
    ``max_bytes`` (default the loader's 1 MiB) is a schema error."""
    try:
        mission, positions = parse_mission_with_positions(text, source, max_bytes=max_bytes)
    except MissionError as e:
        return _schema_report(source, e.issues)
    return validate_mission(mission, source, text, dt, positions)


def validate_file(
    path: str | Path, dt: float = 0.05, max_bytes: int | None = None
) -> ValidationReport:
    """:func:`validate_text` of a file, read no further than ``max_bytes``."""
    try:
        text = read_text(path, DEFAULT_LIMITS.max_bytes if max_bytes is None else max_bytes)
    except MissionError as e:
        return _schema_report(str(path), e.issues)
    return validate_text(text, str(path), dt, max_bytes)


def _schema_report(source: str, issues: list[MissionIssue]) -> ValidationReport:
    rep = ValidationReport(source)
    for i in issues:
        rep.problems.append(Problem(ERROR, "schema", i.path, i.message, i.line, i.column))
    return rep
