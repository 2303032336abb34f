"""The mission language (version 1): one pydantic model tree for YAML and JSON mission files.

A mission names the team (drones with ids 1..n, a leader, per-drone parameters with defaults from
:class:`~groundstation.core.vehicle.DroneParams`, the initial formation γ of every follower and the
leader's start on the floor), the payload, the controller gains (defaults from
:class:`~groundstation.core.control.gains.PaperGains` / ``CascadeGains``), safety limits, the
environment, wind, sensors and a plan: a list of steps tagged by ``type`` (``takeoff``, ``goto``,
``hold``, ``formation``, ``land``). World frame z up, SI units; positions are absolute world
coordinates of the leader's reference x_1d (eq. 8), γ are offsets from it.

Every model forbids unknown fields. Cross-field rules (leader exists, ids unique, γ only for
followers, the plan starts with take-off and ends with landing, ...) raise
:class:`~groundstation.mission.errors.MissionError` with the path of each offending field.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    create_model,
    model_validator,
)

from groundstation.core.control.gains import CascadeGains, PaperGains
from groundstation.core.physics.wind import BlowerZone, WindConfig
from groundstation.core.vehicle import CableParams, DroneParams, PayloadParams, TeamParams
from groundstation.mission.errors import MissionError, MissionIssue, describe_value, format_loc

SCHEMA_VERSION = 1

# Strict scalars: a number is an int or a float (never a bool, never a string: YAML's ``true`` or
# ``"1.5"`` is a mistake, not 1.0 or 1.5); an integer is an int; a flag is a bool.
FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]
StrictInt = Annotated[int, Strict()]
StrictBool = Annotated[bool, Strict()]


def _integer(v: Any) -> Any:
    """An int; never a bool, a float or a string."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise ValueError(f"expected an integer, got {describe_value(v)}")
    return v


def _integer_key(v: Any) -> Any:
    """An int, or the decimal text of one (JSON's mapping keys are strings)."""
    if isinstance(v, str) and v.isascii() and v.isdigit() and len(v) < 20:
        return int(v)
    return _integer(v)


DroneKey = Annotated[int, BeforeValidator(_integer_key)]
"""A drone id as a mapping key: YAML's ``2:`` or JSON's ``"2":``."""

Vec3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]
Vec2 = tuple[FiniteFloat, FiniteFloat]
Pos = Annotated[float, Strict(), Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Strict(), Field(ge=0, allow_inf_nan=False)]
Positive3 = tuple[Pos, Pos, Pos]
NonNeg3 = tuple[NonNeg, NonNeg, NonNeg]

_D = DroneParams()
_P = PayloadParams()
_C = CableParams()
_W = WindConfig()
_B = BlowerZone(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0))


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# --- team ------------------------------------------------------------------------------------


class DroneDefaults(_Model):
    """Parameters shared by every drone unless a drone overrides them (DroneParams defaults)."""

    mass: Pos = _D.mass
    inertia: Positive3 = _D.inertia
    radius: Pos = _D.radius
    height: Pos = _D.height
    f_max: Pos = _D.f_max
    tau_max: Positive3 = _D.tau_max
    motor_tau: NonNeg = _D.motor_tau
    drag_area: NonNeg = _D.drag_area
    cable_length: Pos = _D.cable_length


class DroneSpec(_Model):
    """One drone: an id (1..n) and optional overrides of :class:`DroneDefaults`."""

    id: StrictInt
    mass: Pos | None = None
    inertia: Positive3 | None = None
    radius: Pos | None = None
    height: Pos | None = None
    f_max: Pos | None = None
    tau_max: Positive3 | None = None
    motor_tau: NonNeg | None = None
    drag_area: NonNeg | None = None
    cable_length: Pos | None = None

    def params(self, defaults: DroneDefaults) -> DroneParams:
        """This drone's parameters: its overrides on top of ``defaults``."""
        values = defaults.model_dump()
        values.update({k: v for k, v in self.model_dump(exclude={"id"}).items() if v is not None})
        return DroneParams(**values)


class CableSpec(_Model):
    stiffness: Pos = _C.stiffness
    damping: NonNeg = _C.damping


class TeamSpec(_Model):
    """The drones, the leader, the initial formation and where the leader starts."""

    leader: StrictInt = 1
    drones: list[DroneSpec] = Field(min_length=1)
    defaults: DroneDefaults = DroneDefaults()
    cable: CableSpec = CableSpec()
    formation: dict[DroneKey, Vec3] = Field(default_factory=dict)
    """Initial γ_i for every follower, keyed by drone id (the leader's γ is 0)."""
    start: Vec2 = (0.0, 0.0)
    """Leader's x, y on the floor at t = 0; drone i starts at (start, floor) + γ_i."""
    yaw_deg: FiniteFloat = 0.0
    """Constant yaw reference ψ_d of every drone (the paper uses 0)."""


class PayloadSpec(_Model):
    mass: Pos = _P.mass
    drag_area: NonNeg = _P.drag_area
    radius: Pos = _P.radius


# --- gains: generated from the controller dataclasses so they never drift ----------------------


def _model_from_dataclass(cls: type, name: str, doc: str) -> type[BaseModel]:
    hints = typing.get_type_hints(cls)
    default = cls()
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if tp is float:
            tp = FiniteFloat
        elif tp is bool:
            tp = StrictBool
        elif tp is int:
            tp = StrictInt
        elif typing.get_origin(tp) is tuple:
            tp = tuple[tuple(FiniteFloat for _ in typing.get_args(tp))]  # type: ignore[misc]
        fields[f.name] = (tp, getattr(default, f.name))
    model = create_model(name, __base__=_Model, __doc__=doc, **fields)
    return model


PaperGainsSpec = _model_from_dataclass(
    PaperGains, "PaperGainsSpec", "Gains of the paper's controller; defaults are PaperGains()."
)
CascadeGainsSpec = _model_from_dataclass(
    CascadeGains, "CascadeGainsSpec", "PID cascade baseline gains; defaults are CascadeGains()."
)


class GainsSpec(_Model):
    paper: PaperGainsSpec = PaperGainsSpec()  # type: ignore[valid-type]
    cascade: CascadeGainsSpec = CascadeGainsSpec()  # type: ignore[valid-type]


# --- safety, environment, wind, sensors ---------------------------------------------------------


class BoxSpec(_Model):
    """An axis-aligned box from corner ``lo`` to corner ``hi``."""

    name: str = ""
    lo: Vec3
    hi: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> BoxSpec:
        if any(a >= b for a, b in zip(self.lo, self.hi, strict=True)):
            raise ValueError(
                f"box corners must satisfy lo < hi on every axis: {self.lo}, {self.hi}"
            )
        return self


class SafetySpec(_Model):
    separation: Pos = 0.8
    """L: minimum distance between any two drones (and ‖γ_i‖, ‖γ_i − γ_j‖), m."""
    geofence: BoxSpec = BoxSpec(name="geofence", lo=(-5.0, -5.0, -0.1), hi=(5.0, 5.0, 4.0))
    max_speed: Pos = 2.0
    """m/s, any drone's reference."""
    max_acceleration: Pos = 3.0
    """m/s², any drone's reference."""
    max_tilt_deg: Annotated[float, Strict(), Field(gt=0, lt=90, allow_inf_nan=False)] = 35.0
    drone_clearance: NonNeg = 0.15
    """Margin between a drone's body (cylinder) and obstacles, ceiling, other drones, m."""
    payload_clearance: NonNeg = 0.10
    """Margin between the payload and obstacles (the floor outside take-off/landing), m."""
    cable_clearance: NonNeg = 0.05
    """Margin between cables and obstacles, m."""
    thrust_margin: Annotated[float, Strict(), Field(ge=0, lt=1, allow_inf_nan=False)] = 0.2
    """Fraction of f_max kept in reserve: the plan may need at most (1 − margin) f_max."""
    payload_swing: NonNeg = 0.3
    """Extra radius around the static payload position allowed for swing, m."""


class EnvironmentSpec(_Model):
    floor_z: FiniteFloat = 0.0
    ceiling_z: FiniteFloat | None = None
    boxes: list[BoxSpec] = Field(default_factory=list)

    @model_validator(mode="after")
    def _ceiling_above_floor(self) -> EnvironmentSpec:
        if self.ceiling_z is not None and self.ceiling_z <= self.floor_z:
            raise ValueError(f"ceiling_z ({self.ceiling_z}) must be above floor_z ({self.floor_z})")
        return self


class GustSpec(_Model):
    """Turbulent gusts: a first-order Gauss–Markov (Dryden-like) process per body
    (:class:`~groundstation.core.physics.wind.WindConfig`)."""

    intensity: NonNeg = _W.gust_intensity
    """Horizontal standard deviation σ, m/s (0: no gusts)."""
    length_scale: Pos = _W.gust_length_scale
    """Dryden length scale L, m."""
    reference_speed: Pos = _W.gust_reference_speed
    """Airspeed V for the time constant τ = L / V, m/s."""
    vertical_ratio: NonNeg = _W.gust_vertical_ratio


class BlowerSpec(_Model):
    """A blower (fan) zone: inside the box ``lo``..``hi`` the air moves along ``direction`` at a
    speed wandering over [``speed_min``, ``speed_max``] (correlation time ``fluctuation_time``),
    fading over ``edge`` m across each face."""

    name: str = ""
    lo: Vec3
    hi: Vec3
    direction: Vec3 = _B.direction
    speed_min: NonNeg = _B.speed_min
    speed_max: NonNeg = _B.speed_max
    edge: NonNeg = _B.edge
    fluctuation_time: Pos = _B.fluctuation_time

    @model_validator(mode="after")
    def _check(self) -> BlowerSpec:
        if any(a >= b for a, b in zip(self.lo, self.hi, strict=True)):
            raise ValueError(
                f"zone corners must satisfy lo < hi on every axis: {self.lo}, {self.hi}"
            )
        if float(np.linalg.norm(self.direction)) < 1e-9:
            raise ValueError("direction must be a non-zero vector")
        if self.speed_max < self.speed_min:
            raise ValueError(f"speed_max ({self.speed_max}) < speed_min ({self.speed_min})")
        return self


class WindSpec(_Model):
    constant: Vec3 = (0.0, 0.0, 0.0)
    gusts: GustSpec = GustSpec()
    blowers: list[BlowerSpec] = Field(default_factory=list)
    update_hz: Pos = _W.update_hz
    """Rate at which gusts and blower speeds are updated (and held), Hz."""
    seed: StrictInt = 0
    """Seed of the wind's random processes (WindState)."""


class MocapSpec(_Model):
    rate_hz: Pos = 120.0
    pos_noise: NonNeg = 0.002
    """Position noise standard deviation, m."""
    yaw_noise: NonNeg = 0.005
    """Yaw noise standard deviation, rad."""
    latency: NonNeg = 0.010
    """s."""
    dropout: Annotated[float, Strict(), Field(ge=0, le=1, allow_inf_nan=False)] = 0.0
    """Probability that a frame is lost."""


class SensorsSpec(_Model):
    mocap: MocapSpec = MocapSpec()
    seed: StrictInt = 0


# --- plan ----------------------------------------------------------------------------------------


class TakeoffStep(_Model):
    """Lift off: climb to ``altitude`` (absolute z of the leader's reference).

    The drones pass slowly (``lift_speed``) through the band where the cables go taut so the
    payload leaves the floor gently; the rest of the climb is at up to ``climb_speed``. A given
    ``duration`` fixes the total instead (it must allow the slow band).
    """

    type: Literal["takeoff"]
    name: str = ""
    altitude: FiniteFloat
    climb_speed: Pos = 0.4
    duration: Pos | None = None
    lift_speed: Pos = 0.1
    max_acceleration: Pos = 0.5


class GotoStep(_Model):
    """Move the leader's reference to ``target`` (rest to rest, minimum jerk). Without
    ``duration`` the shortest duration within ``max_speed`` / ``max_acceleration`` is used."""

    type: Literal["goto"]
    name: str = ""
    target: Vec3
    duration: Pos | None = None
    max_speed: Pos = 0.5
    max_acceleration: Pos = 0.5


class HoldStep(_Model):
    """Keep the reference still for ``duration`` seconds (steady-state measurements)."""

    type: Literal["hold"]
    name: str = ""
    duration: Pos


class FormationStep(_Model):
    """Blend to new offsets γ_i (some or all followers, by id) over ``blend`` seconds.

    With ``with_next: true`` the step takes no time of its own: the blend runs concurrently with
    the next step (a goto or hold) and lasts that step's duration unless ``blend`` is given.
    """

    type: Literal["formation"]
    name: str = ""
    gammas: dict[DroneKey, Vec3] = Field(min_length=1)
    blend: Pos | None = None
    with_next: StrictBool = False


class LandStep(_Model):
    """Come down: set the payload on the floor first (slowly, ``lift_speed``), then descend
    beside it to the floor at up to ``descent_speed``."""

    type: Literal["land"]
    name: str = ""
    descent_speed: Pos = 0.3
    lift_speed: Pos = 0.1
    max_acceleration: Pos = 0.5


Step = Annotated[
    TakeoffStep | GotoStep | HoldStep | FormationStep | LandStep, Field(discriminator="type")
]

DEFAULT_BLEND = 4.0
"""Blend duration (s) of a formation step that gives none and does not run with the next step."""


# --- the mission ---------------------------------------------------------------------------------


class Mission(_Model):
    """A whole mission file. The ``environment`` and ``wind`` sections are the fields
    ``environment_spec`` / ``wind_spec``; :meth:`environment` / :meth:`wind` convert them."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    version: Annotated[Literal[1], BeforeValidator(_integer)]
    name: str = ""
    description: str = ""
    team: TeamSpec
    payload: PayloadSpec = PayloadSpec()
    gains: GainsSpec = GainsSpec()
    safety: SafetySpec = SafetySpec()
    environment_spec: EnvironmentSpec = Field(EnvironmentSpec(), alias="environment")
    wind_spec: WindSpec = Field(WindSpec(), alias="wind")
    sensors: SensorsSpec = SensorsSpec()
    plan: list[Step] = Field(min_length=2)

    @model_validator(mode="after")
    def _semantics(self) -> Mission:
        issues = self.semantic_issues()
        if issues:
            raise MissionError(issues)
        return self

    def semantic_issues(self) -> list[MissionIssue]:
        """Cross-field rules; each issue names the offending field."""
        found: list[tuple[tuple, str]] = []

        def add(loc: tuple, msg: str) -> None:
            found.append((loc, msg))

        self._check_rules(add)
        if not found:
            return []
        doc = self.to_document()
        return [MissionIssue(format_loc(loc, doc), msg, loc=loc) for loc, msg in found]

    def _check_rules(self, add: Any) -> None:

        ids = [d.id for d in self.team.drones]
        seen: set[int] = set()
        for k, i in enumerate(ids):
            if i in seen:
                add(("team", "drones", k, "id"), f"duplicate drone id {i}")
            seen.add(i)
        n = len(ids)
        if seen != set(range(1, n + 1)) and len(seen) == n:
            add(("team", "drones"), f"drone ids must be 1..{n}, got {sorted(ids)}")
        if self.team.leader not in seen:
            add(("team", "leader"), f"leader {self.team.leader} is not one of the drones {ids}")
            return
        followers = seen - {self.team.leader}
        for key in self.team.formation:
            if key == self.team.leader:
                add(("team", "formation", key), f"γ given for the leader {key}: γ is for followers")
            elif key not in seen:
                add(
                    ("team", "formation", key), f"γ given for drone {key}, which is not in the team"
                )
        for f in sorted(followers - set(self.team.formation)):
            add(("team", "formation"), f"initial formation lacks γ for follower {f}")
        for key, g in self.team.formation.items():
            if g[2] != 0.0 and key in followers:
                add(
                    ("team", "formation", key),
                    "initial γ must have z = 0 (drones start on the floor)",
                )

        names = [b.name for b in self.environment_spec.boxes if b.name]
        for k, b in enumerate(self.environment_spec.boxes):
            if b.name and names.count(b.name) > 1:
                add(("environment", "boxes", k, "name"), f"duplicate box name {b.name!r}")

        steps = self.plan
        if steps[0].type != "takeoff":
            add(("plan", 0, "type"), f"the plan must start with takeoff, not {steps[0].type}")
        if steps[-1].type != "land":
            add(
                ("plan", len(steps) - 1, "type"),
                f"the plan must end with land, not {steps[-1].type}",
            )
        gamma = {k: v for k, v in self.team.formation.items()}
        floor = self.environment_spec.floor_z
        ceiling = self.environment_spec.ceiling_z
        for k, s in enumerate(steps):
            if s.type == "takeoff" and k != 0:
                add(("plan", k, "type"), "takeoff is only allowed as the first step")
            if s.type == "land" and k != len(steps) - 1:
                add(("plan", k, "type"), "land is only allowed as the last step")
            if isinstance(s, TakeoffStep):
                if s.altitude <= floor:
                    add(
                        ("plan", k, "altitude"),
                        f"altitude {s.altitude} is not above floor_z {floor}",
                    )
                if ceiling is not None and s.altitude >= ceiling:
                    add(
                        ("plan", k, "altitude"),
                        f"altitude {s.altitude} is not below ceiling_z {ceiling}",
                    )
            if isinstance(s, GotoStep) and s.target[2] <= floor:
                add(("plan", k, "target"), f"target z {s.target[2]} is not above floor_z {floor}")
            if isinstance(s, FormationStep):
                for key in s.gammas:
                    if key == self.team.leader:
                        add(
                            ("plan", k, "gammas", key),
                            f"γ given for the leader {key}: γ is for followers",
                        )
                    elif key not in seen:
                        add(
                            ("plan", k, "gammas", key),
                            f"γ given for drone {key}, which is not in the team",
                        )
                gamma.update(s.gammas)
                if s.with_next:
                    nxt = steps[k + 1].type if k + 1 < len(steps) else None
                    if nxt not in ("goto", "hold"):
                        add(
                            ("plan", k, "with_next"),
                            f"with_next needs a following goto or hold step, not {nxt}",
                        )
        if steps[-1].type == "land":
            for key, g in gamma.items():
                if key in followers and g[2] != 0.0:
                    add(
                        ("plan", len(steps) - 1),
                        f"landing needs γ with z = 0; follower {key} has z = {g[2]}",
                    )

    # --- conversions to core objects --------------------------------------------------------------

    @property
    def ids(self) -> list[int]:
        """Drone ids in core order (index i ↔ ids[i], ascending)."""
        return sorted(d.id for d in self.team.drones)

    @property
    def leader_index(self) -> int:
        return self.ids.index(self.team.leader)

    def drone_params(self) -> list[DroneParams]:
        by_id = {d.id: d for d in self.team.drones}
        return [by_id[i].params(self.team.defaults) for i in self.ids]

    def team_params(self) -> TeamParams:
        p = self.payload
        c = self.team.cable
        return TeamParams.from_drones(
            self.drone_params(),
            PayloadParams(mass=p.mass, drag_area=p.drag_area, radius=p.radius),
            CableParams(stiffness=c.stiffness, damping=c.damping),
        )

    def initial_gammas(self) -> np.ndarray:
        """(n, 3) initial γ in core order; the leader's row is 0."""
        return self._gamma_array(self.team.formation)

    def _gamma_array(self, gammas: dict[int, tuple[float, float, float]]) -> np.ndarray:
        out = np.zeros((len(self.ids), 3))
        for k, i in enumerate(self.ids):
            if i in gammas and i != self.team.leader:
                out[k] = gammas[i]
        return out

    def paper_gains(self) -> PaperGains:
        return PaperGains(**self.gains.paper.model_dump())

    def cascade_gains(self) -> CascadeGains:
        return CascadeGains(**self.gains.cascade.model_dump())

    def environment(self) -> Any:
        """The core :class:`~groundstation.core.geometry.Environment`."""
        from groundstation.mission.convert import environment_from_spec

        return environment_from_spec(self.environment_spec)

    def wind(self) -> Any:
        """The core wind model (:mod:`groundstation.core.physics.wind`)."""
        from groundstation.mission.convert import wind_from_spec

        return wind_from_spec(self.wind_spec)

    def sensor_config(self) -> Any:
        """The core sensor models' config (:mod:`groundstation.core.physics.sensors`)."""
        from groundstation.mission.convert import sensors_from_spec

        return sensors_from_spec(self.sensors)

    def to_document(self) -> dict[str, Any]:
        """A plain JSON-able dict that parses back to an equal mission."""
        return self.model_dump(mode="json", by_alias=True)


def mission_json_schema() -> dict[str, Any]:
    """The JSON Schema of a mission file (for editors)."""
    schema = Mission.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "groundstation mission"
    return schema
