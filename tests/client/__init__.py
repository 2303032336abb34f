"""A fake station for the client tests: a dict of verb → Reply behind ``handle(verb, payload)``."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

from groundstation.bus import api
from groundstation.bus.api import (
    BodyPose,
    CheckItem,
    Decision,
    DroneStates,
    DroneStatus,
    MissionInfo,
    PoseFrame,
    PreflightReport,
    Reply,
    StationEvent,
    TeamState,
    TeamStatus,
    Transition,
    ValidationResult,
    Verb,
)

T = TypeVar("T")

TEAM = "team1"


def status(state: TeamState = TeamState.IDLE, t: float = 1.0, **kw: Any) -> TeamStatus:
    fields: dict[str, Any] = {
        "team": TEAM,
        "state": state,
        "cause": "test",
        "since": 0.0,
        "t": t,
        "epoch": 7,
        "mission_time": 0.0,
        "plan_time": 0.0,
        "plan_rate": 0.0,
    }
    return TeamStatus(**{**fields, **kw})


def drone_states(t: float = 1.0) -> DroneStates:
    return DroneStates(t=t, drones=[DroneStatus(id=1, link="ok", telemetry_age=0.05)])


def decision(id: int = 3, accepted: bool = True, kind: str = "formation", **kw: Any) -> Decision:
    fields: dict[str, Any] = {
        "id": id,
        "kind": kind,
        "accepted": accepted,
        "reasons": [] if accepted else ["min separation 0.4 m < 0.8 m"],
        "t_start": 1.0,
        "t_end": 5.0,
        "gammas": {2: (1.0, 0.0, 0.0)},
        "payload_pos": (0.0, 0.0, 0.5),
        "tensions": [3.1, 3.2],
        "min_separation": 1.2,
        "peak_thrust_fraction": 0.55,
        "payload_lift": 0.0,
    }
    return Decision(**{**fields, **kw})


def event(seq: int = 1) -> StationEvent:
    return StationEvent(
        seq=seq, t=1.0, wall=1.7e9, severity=6, source="station", code="armed", text="armed"
    )


def pose_frame(t: float = 1.0) -> PoseFrame:
    return PoseFrame(t=t, drones=[BodyPose(id=1, pos=(0.0, 0.0, 1.0))])


MISSION = MissionInfo(
    name="exp1",
    source="mission.yaml",
    sha256="ab" * 32,
    size=123,
    drones=[1, 2, 3],
    leader=1,
    duration=20.0,
)
VALIDATION = ValidationResult(valid=True, source="mission.yaml", errors=[], warnings=["w"])
PREFLIGHT = PreflightReport(
    ok=True, items=[CheckItem(name="companion", status="pass", detail="ok", drone=1)], t=1.0
)


def transition(state: TeamState, previous: TeamState = TeamState.READY) -> Transition:
    return Transition(state=state, previous=previous, cause="api")


def default_replies() -> dict[str, Reply]:
    """A successful reply for every verb."""
    t = {
        Verb.ARM: TeamState.ARMED,
        Verb.TAKEOFF: TeamState.TAKING_OFF,
        Verb.START: TeamState.FLYING,
        Verb.PAUSE: TeamState.PAUSED,
        Verb.RESUME: TeamState.FLYING,
        Verb.LAND: TeamState.LANDING,
        Verb.ABORT: TeamState.ABORTED,
        Verb.EMERGENCY_STOP: TeamState.ABORTED,
        Verb.RESET: TeamState.IDLE,
    }
    replies: dict[str, Reply] = {v.value: api.ok(transition(s)) for v, s in t.items()}
    replies.update(
        {
            Verb.STATUS: api.ok(status()),
            Verb.DRONES: api.ok(drone_states()),
            Verb.EVENTS: api.ok({"events": [event(1).model_dump(mode="json")]}),
            Verb.MISSION: api.ok(api.MissionText(info=MISSION, text="name: exp1\n")),
            Verb.UPLOAD_MISSION: api.ok(MISSION),
            Verb.LOAD_MISSION: api.ok(MISSION),
            Verb.VALIDATE: api.ok(VALIDATION),
            Verb.PREFLIGHT: api.ok(PREFLIGHT),
            Verb.REQUEST_FORMATION: api.ok(decision()),
            Verb.APPLY_FORMATION: api.ok(decision(applied=True)),
            Verb.GOTO: api.ok(decision(kind="goto", target=(1.0, 2.0, 3.0))),
        }
    )
    return replies


Answer = Reply | bytes | Callable[[dict[str, Any]], "Reply | bytes"]


class FakeStation:
    """Answers each verb from ``replies`` (a Reply, raw bytes, or a function of the request)."""

    def __init__(self, replies: dict[str, Answer] | None = None) -> None:
        self.replies: dict[str, Answer] = {**default_replies(), **(replies or {})}
        self.requests: list[tuple[str, dict[str, Any]]] = []

    def handle(self, verb: str, payload: bytes) -> bytes:
        req = json.loads(payload)
        self.requests.append((verb, req))
        answer = self.replies.get(verb)
        if answer is None:
            answer = api.error("unknown_verb", f"no verb {verb!r}")
        if callable(answer):
            answer = answer(req)
        return answer if isinstance(answer, bytes) else answer.model_dump_json().encode()

    def last(self, verb: str) -> dict[str, Any]:
        return [r for v, r in self.requests if v == verb][-1]


def run(coro: Coroutine[Any, Any, T], timeout: float = 10.0) -> T:
    """Run a test coroutine with a bound."""
    return asyncio.run(asyncio.wait_for(coro, timeout))
