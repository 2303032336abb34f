"""The station's API contract: request/response verbs and state streams, as JSON on the bus.

Beside the binary per-drone contract (:mod:`groundstation.bus.codec`), the station serves a typed,
versioned API that scripts (:mod:`groundstation.client`) and the browser console use. Everything an
operator can do goes through it; nothing else moves a drone.

Keys (``<team>`` as in :mod:`groundstation.bus.keys`)::

    gs/<team>/station/api/<verb>    Zenoh queryable: request JSON in the query payload, one reply
    gs/<team>/station/status        TeamStatus, a few Hz and on every change
    gs/<team>/station/drones        DroneStates (every drone's DroneStatus), ~10 Hz
    gs/<team>/station/poses         PoseFrame (every tracked body), ~30 Hz
    gs/<team>/station/events        StationEvent, each once, reliable
    gs/<team>/station/decisions     Decision, each once (formation and goto checks), reliable

Every request and reply carries ``v`` (:data:`API_VERSION`); a station refuses a request of another
major version with ``error.code == "version"``. A reply is a :class:`Reply`: ``ok`` with a
``result`` (the verb's result model as a dict), or not ``ok`` with an :class:`ErrorInfo` whose
``reasons`` say why (a refused state transition, a mission's line-numbered problems, a formation's
failed checks). Requests are validated with ``extra="forbid"``; a malformed request is refused
with ``error.code == "bad_request"`` and pydantic's message. Results and stream messages ignore
unknown fields, so a station may add one within a version without breaking older clients.

Units and frames as on the rest of the bus: SI, world ENU z up, drone ids = MAVLink system ids.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from groundstation.bus.keys import PREFIX, _team

API_VERSION = 1
MAX_MISSION_BYTES = 256 * 1024
"""Largest mission text the station accepts in an upload."""

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
_Finite = Annotated[float, Field(allow_inf_nan=False)]
FiniteVec3 = tuple[_Finite, _Finite, _Finite]
"""A request's vector: NaN and infinities are refused at the boundary (bad_request)."""


class Verb(StrEnum):
    """The API's verbs: the last chunk of ``gs/<team>/station/api/<verb>``."""

    STATUS = "status"
    DRONES = "drones"
    EVENTS = "events"
    MISSION = "mission"
    UPLOAD_MISSION = "upload_mission"
    LOAD_MISSION = "load_mission"
    VALIDATE = "validate"
    PREFLIGHT = "preflight"
    ARM = "arm"
    TAKEOFF = "takeoff"
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    LAND = "land"
    ABORT = "abort"
    EMERGENCY_STOP = "emergency_stop"
    RESET = "reset"
    REQUEST_FORMATION = "request_formation"
    APPLY_FORMATION = "apply_formation"
    GOTO = "goto"


class Stream(StrEnum):
    STATUS = "status"
    DRONES = "drones"
    POSES = "poses"
    EVENTS = "events"
    DECISIONS = "decisions"


def api_key(team: str, verb: Verb | str) -> str:
    """``gs/<team>/station/api/<verb>``."""
    return f"{PREFIX}/{_team(team)}/station/api/{Verb(verb).value}"


def api_wildcard(team: str) -> str:
    return f"{PREFIX}/{_team(team)}/station/api/*"


def stream_key(team: str, stream: Stream | str) -> str:
    """``gs/<team>/station/<stream>``."""
    return f"{PREFIX}/{_team(team)}/station/{Stream(stream).value}"


class _Model(BaseModel):
    """Requests: unknown fields are refused (``extra="forbid"``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class _Result(BaseModel):
    """Results and stream messages: fields added within a version are ignored by older clients."""

    model_config = ConfigDict(extra="ignore", frozen=True)


# --- requests ------------------------------------------------------------------------------------


class Request(_Model):
    v: int = API_VERSION


class Empty(Request):
    """Verbs without arguments (status, preflight, arm, takeoff, start, pause, ...)."""


class CommandRequest(Request):
    """Verbs that move the team: ``reason`` is logged with the transition."""

    reason: str = Field(default="", max_length=200)


class UploadMission(Request):
    text: str = Field(max_length=MAX_MISSION_BYTES)
    filename: str = Field(default="mission.yaml", max_length=200)
    """Its suffix picks the format (.yaml/.yml or .json); it names the mission in reports."""


class LoadMission(Request):
    path: str = Field(max_length=4096)
    """A file on the station's host."""


class ValidateRequest(Request):
    text: str | None = Field(default=None, max_length=MAX_MISSION_BYTES)
    """Mission text to check without loading it; None checks the loaded mission."""
    filename: str = Field(default="mission.yaml", max_length=200)


class EventsRequest(Request):
    after: int = -1
    """Events with ``seq`` greater than this (the station keeps the last few thousand)."""
    limit: Annotated[int, Field(ge=1, le=5000)] = 500


class EmergencyStop(Request):
    confirm: bool = False
    """Must be True: cuts every motor at once and drops the payload."""
    reason: str = Field(default="", max_length=200)


class FormationRequest(Request):
    gammas: dict[int, FiniteVec3]
    """New γ_i (m, world) by follower drone id; drones left out keep their γ."""
    blend: Annotated[float, Field(gt=0, le=600)] = 4.0
    """s, the C2 blend from the current γ(t) to the new γ."""
    apply: bool = False
    """Commit at once when accepted."""


class ApplyFormation(Request):
    decision: int
    """Id of an accepted decision (from request_formation)."""
    at: float | None = None
    """Mission time to start the blend (default now); the checks run again then."""


class Goto(Request):
    target: FiniteVec3
    """Where the leader's reference x_1d should go (m, world)."""
    duration: Annotated[float, Field(gt=0, le=600)] | None = None
    """s; default: a minimum-jerk move at the mission's speed and acceleration limits."""
    apply: bool = True
    """False: only check it (a decision back, nothing flies)."""


# --- results -------------------------------------------------------------------------------------


class ErrorInfo(_Result):
    code: str
    """bad_request, version, refused, invalid_mission, unknown_verb, timeout, internal, ..."""
    message: str
    reasons: list[str] = Field(default_factory=list)
    details: dict[str, Any] = Field(default_factory=dict)


class Reply(_Result):
    v: int = API_VERSION
    ok: bool
    result: dict[str, Any] | None = None
    error: ErrorInfo | None = None


class TeamState(StrEnum):
    """The station's flight state machine (groundstation.station.machine)."""

    IDLE = "IDLE"
    PREFLIGHT = "PREFLIGHT"
    READY = "READY"
    ARMED = "ARMED"
    TAKING_OFF = "TAKING_OFF"
    FLYING = "FLYING"
    PAUSED = "PAUSED"
    LANDING = "LANDING"
    LANDED = "LANDED"
    ABORTED = "ABORTED"


class Transition(_Result):
    """The answer to a state-changing verb."""

    state: TeamState
    previous: TeamState
    cause: str


class MissionInfo(_Result):
    name: str
    source: str
    sha256: str
    size: int
    drones: list[int]
    leader: int
    duration: float
    """s, plan duration."""
    warnings: list[str] = Field(default_factory=list)


class MissionText(_Result):
    """The loaded mission as accepted (what the console draws: geofence, obstacles, plan)."""

    info: MissionInfo
    text: str


class ValidationResult(_Result):
    valid: bool
    source: str
    errors: list[str]
    """Line-numbered problems, e.g. ``line 12: plan[3].target: outside the geofence``."""
    warnings: list[str]
    report: dict[str, Any] = Field(default_factory=dict)
    """The validator's full report (``ValidationReport.to_dict()``)."""
    sha256: str = ""


CheckStatus = Literal["pass", "warn", "fail"]


class CheckItem(_Result):
    name: str
    """companion, fc_link, ext_nav, mocap, params, battery, mission, start_position, geofence."""
    status: CheckStatus
    detail: str
    drone: int | None = None
    """None for a team-level item."""


class PreflightReport(_Result):
    ok: bool
    """No item failed (warnings allowed)."""
    items: list[CheckItem]
    t: float

    def failures(self) -> list[CheckItem]:
        return [i for i in self.items if i.status == "fail"]

    def warnings(self) -> list[CheckItem]:
        return [i for i in self.items if i.status == "warn"]


LinkState = Literal["never", "ok", "warn", "lost"]


class MocapHealth(_Result):
    state: str
    """OK, WARN or LOST (groundstation.mocap.health), or "none" without a mocap source."""
    rate_hz: float = 0.0
    latency_ms: float = -1.0
    dropouts: int = 0
    outliers: int = 0
    reason: str = ""


class BodyHealthReport(_Result):
    id: int
    """Drone id."""
    health: MocapHealth


class MocapReport(_Result):
    """The mocap relay process's health of every drone's body (``keys.mocap_health_key``, 10 Hz;
    the station marks every body LOST when it stops)."""

    v: int = API_VERSION
    t: float
    """s on the relay's clock (simulated in lockstep)."""
    bodies: list[BodyHealthReport] = Field(default_factory=list, max_length=1000)
    relayed: int = 0
    rejected: int = 0
    unmapped: int = 0
    frames: int = 0
    stale_skipped: int = 0
    malformed: dict[str, int] = Field(default_factory=dict)


class DroneStatus(_Result):
    id: int
    link: LinkState
    """ok while telemetry is fresh, warn after 1 s, lost after 4 s (as MAVProxy's swarm panel)."""
    telemetry_age: float
    """s since the last telemetry, −1 never."""
    pos: Vec3 = (0.0, 0.0, 0.0)
    vel: Vec3 = (0.0, 0.0, 0.0)
    euler: Vec3 = (0.0, 0.0, 0.0)
    ref_pos: Vec3 = (0.0, 0.0, 0.0)
    d_hat: Vec3 = (0.0, 0.0, 0.0)
    """Force-observer estimate D̂ (N, world), eq. (25)."""
    torque_hat: Vec3 = (0.0, 0.0, 0.0)
    thrust: float = 0.0
    armed: bool = False
    mode: int = -1
    fc_link: bool = False
    state_fresh: bool = False
    controlling: bool = False
    supervisor: str = "WAITING"
    battery_v: float = -1.0
    battery_pct: int = -1
    loop_hz: float = 0.0
    loop_p99_us: float = 0.0
    setpoint_age: float = -1.0
    fc_age: float = -1.0
    mocap: MocapHealth = MocapHealth(state="none")
    mocap_pos: Vec3 | None = None
    acks: int = 0
    retries: int = 0
    last_error: str = ""


class PayloadEstimate(_Result):
    """The payload's position and cable tensions from the force observers alone
    (``core.payload_estimate``: each drone's D̂ + m g e3 is its cable's pull; least squares over
    the taut cables with the cable lengths). Compare with the mocap's payload when it is tracked."""

    ok: bool
    pos: Vec3 | None
    tensions: dict[int, float]
    """N by drone id (0 for a slack cable, −1 unknown)."""
    taut: list[int]
    payload_mass: float
    """kg, from the payload's balance (eq. 4); −1 unknown."""
    residual: float
    """N, how well the pulls fit the geometry."""
    reason: str = ""


class DroneStates(_Result):
    t: float
    drones: list[DroneStatus]
    payload_estimate: PayloadEstimate | None = None


class TeamStatus(_Result):
    team: str
    state: TeamState
    cause: str
    since: float
    """Station time of the last transition, s."""
    t: float
    """Station time now, s (monotone)."""
    epoch: int
    """Changes when the station restarts: companions accept the new stream."""
    mission_time: float
    """The setpoints' mission time (monotone within an epoch)."""
    plan_time: float
    """Where in the mission's plan the team is (frozen while PAUSED)."""
    plan_rate: float
    """d(plan_time)/dt: 1 flying, 0 paused, in between while pausing or resuming."""
    phase: str = ""
    mission: MissionInfo | None = None
    gammas: dict[int, Vec3] = Field(default_factory=dict)
    """The formation flying now (the γ of every follower at ``mission_time``)."""
    leader_offset: Vec3 = (0.0, 0.0, 0.0)
    """Operator goto offset of the leader's reference from the plan's x_1d."""
    preflight_ok: bool | None = None
    pending_commands: int = 0
    commands: dict[str, int] = Field(default_factory=dict)
    """Since the station started: sent, copies, acked, refused, timeouts, unmatched_acks."""
    events: int = 0
    """Sequence number of the newest event."""


class StationEvent(_Result):
    seq: int
    t: float
    """Station time, s."""
    wall: float
    """UNIX time, s (for logs)."""
    severity: int
    """MAV_SEVERITY: 0 emergency .. 7 debug."""
    source: str
    """station, mocap, drone <id>, api."""
    code: str
    text: str
    drone: int | None = None


class Decision(_Result):
    """A formation or goto request checked by the FormationPlanner before anything flies."""

    id: int
    kind: Literal["formation", "goto"]
    accepted: bool
    reasons: list[str]
    t_start: float
    t_end: float
    gammas: dict[int, Vec3]
    """Target γ by drone id (the leader's is 0)."""
    payload_pos: Vec3 | None
    """Predicted static payload position at the end (None where it has none)."""
    tensions: list[float]
    min_separation: float
    peak_thrust_fraction: float
    payload_lift: float
    """Change of the payload's height relative to the leader, m."""
    warnings: list[str] = Field(default_factory=list)
    applied: bool = False
    target: Vec3 | None = None
    """Goto: the leader's target."""
    elapsed_ms: float = 0.0
    """Time the check took."""


class BodyPose(_Result):
    id: int
    pos: Vec3
    quat: Quat = (1.0, 0.0, 0.0, 0.0)
    valid: bool = True


class PoseFrame(_Result):
    t: float
    drones: list[BodyPose]
    payload: BodyPose | None = None


def request_model(verb: Verb) -> type[Request]:
    """The request model of a verb."""
    return _REQUEST[verb]


_REQUEST: dict[Verb, type[Request]] = {
    Verb.STATUS: Empty,
    Verb.DRONES: Empty,
    Verb.EVENTS: EventsRequest,
    Verb.MISSION: Empty,
    Verb.UPLOAD_MISSION: UploadMission,
    Verb.LOAD_MISSION: LoadMission,
    Verb.VALIDATE: ValidateRequest,
    Verb.PREFLIGHT: Empty,
    Verb.ARM: CommandRequest,
    Verb.TAKEOFF: CommandRequest,
    Verb.START: CommandRequest,
    Verb.PAUSE: CommandRequest,
    Verb.RESUME: CommandRequest,
    Verb.LAND: CommandRequest,
    Verb.ABORT: CommandRequest,
    Verb.EMERGENCY_STOP: EmergencyStop,
    Verb.RESET: CommandRequest,
    Verb.REQUEST_FORMATION: FormationRequest,
    Verb.APPLY_FORMATION: ApplyFormation,
    Verb.GOTO: Goto,
}

RESULT: dict[Verb, type[BaseModel] | None] = {
    Verb.STATUS: TeamStatus,
    Verb.DRONES: DroneStates,
    Verb.EVENTS: None,  # {"events": [StationEvent, ...]}
    Verb.MISSION: MissionText,
    Verb.UPLOAD_MISSION: MissionInfo,
    Verb.LOAD_MISSION: MissionInfo,
    Verb.VALIDATE: ValidationResult,
    Verb.PREFLIGHT: PreflightReport,
    Verb.ARM: Transition,
    Verb.TAKEOFF: Transition,
    Verb.START: Transition,
    Verb.PAUSE: Transition,
    Verb.RESUME: Transition,
    Verb.LAND: Transition,
    Verb.ABORT: Transition,
    Verb.EMERGENCY_STOP: Transition,
    Verb.RESET: Transition,
    Verb.REQUEST_FORMATION: Decision,
    Verb.APPLY_FORMATION: Decision,
    Verb.GOTO: Decision,
}
"""The result model of each verb's successful reply."""


class ApiError(Exception):
    """A refused or failed API call, carrying the station's :class:`ErrorInfo`."""

    def __init__(self, info: ErrorInfo) -> None:
        super().__init__(
            info.message + ("".join(f"\n  - {r}" for r in info.reasons) if info.reasons else "")
        )
        self.info = info

    @property
    def code(self) -> str:
        return self.info.code

    @property
    def reasons(self) -> list[str]:
        return list(self.info.reasons)


def ok(result: BaseModel | dict[str, Any] | None = None) -> Reply:
    body = result.model_dump(mode="json") if isinstance(result, BaseModel) else result
    return Reply(ok=True, result=body)


def error(code: str, message: str, reasons: list[str] | None = None, **details: Any) -> Reply:
    return Reply(
        ok=False,
        error=ErrorInfo(code=code, message=message, reasons=reasons or [], details=details),
    )
