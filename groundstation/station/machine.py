"""The team's flight state machine: an explicit table, pure, time passed in.

::

    IDLE ─preflight─► PREFLIGHT ─passed─► READY ─arm─► ARMED ─takeoff/start─► TAKING_OFF
                         ▲  failed: stays, cause lists the failures        │ plan's take-off done
                         └──────────── a drone's link or mocap lost ◄ READY │ (start: FLYING;
                                                                            ▼  takeoff: PAUSED)
    LANDED ◄─all disarmed─ LANDING ◄─land / plan's landing step─ FLYING ⇄ PAUSED (pause/resume)
    any airborne state ─abort / emergency_stop / sequence failure─► ABORTED ─reset─► IDLE

Each transition names its cause; an event that the table does not allow in the current state is
refused with a reason (nothing changes). Operator requests and internal events (a command
sequence that finished or failed, the plan reaching a step, the team landed) share the table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from groundstation.bus.api import TeamState as S


class Ev(StrEnum):
    """Events: operator requests (lower case verbs) and internal outcomes."""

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
    LOAD = "load_mission"
    # internal
    PREFLIGHT_PASSED = "preflight passed"
    PREFLIGHT_FAILED = "preflight failed"
    NOT_READY = "not ready"
    ARMED = "armed"
    ARM_FAILED = "arm failed"
    TAKEOFF_DONE = "take-off done"
    PLAN_LANDING = "plan landing"
    LANDED = "landed"
    FAILED = "sequence failed"
    FAILSAFE = "team failsafe"
    """A trigger of the team's safety (a member lost...) whose response lands the team."""


AIRBORNE = frozenset({S.TAKING_OFF, S.FLYING, S.PAUSED, S.LANDING})
"""States in which drones may be in the air (setpoints stream, landing needs a LAND)."""
GROUNDED = frozenset({S.IDLE, S.PREFLIGHT, S.READY, S.LANDED, S.ABORTED})

_T: dict[tuple[S, Ev], S] = {}


def _allow(states, ev: Ev, to: S | None) -> None:
    for s in states:
        _T[(s, ev)] = s if to is None else to


_allow([S.IDLE, S.PREFLIGHT, S.READY, S.LANDED], Ev.PREFLIGHT, S.PREFLIGHT)
_allow([S.PREFLIGHT], Ev.PREFLIGHT_PASSED, S.READY)
_allow([S.PREFLIGHT], Ev.PREFLIGHT_FAILED, S.PREFLIGHT)
_allow([S.READY], Ev.NOT_READY, S.PREFLIGHT)
_allow([S.READY], Ev.ARM, S.READY)  # arming runs in READY; ARMED once every drone acked
_allow([S.READY], Ev.ARMED, S.ARMED)
_allow([S.READY, S.ARMED], Ev.ARM_FAILED, S.ABORTED)
_allow([S.READY, S.ARMED], Ev.TAKEOFF, S.TAKING_OFF)
_allow([S.READY, S.ARMED], Ev.START, S.TAKING_OFF)
_allow([S.PAUSED], Ev.START, S.FLYING)
_allow([S.TAKING_OFF], Ev.START, S.TAKING_OFF)  # flies on after the take-off instead of pausing
_allow([S.TAKING_OFF], Ev.TAKEOFF_DONE, S.FLYING)
_allow([S.TAKING_OFF, S.FLYING], Ev.PAUSE, S.PAUSED)
_allow([S.PAUSED], Ev.RESUME, S.FLYING)
_allow([S.FLYING, S.PAUSED], Ev.PLAN_LANDING, S.LANDING)
_allow([S.ARMED, S.TAKING_OFF, S.FLYING, S.PAUSED], Ev.LAND, S.LANDING)
_allow([S.LANDING], Ev.LANDED, S.LANDED)
_allow([S.TAKING_OFF, S.FLYING, S.PAUSED], Ev.FAILSAFE, S.LANDING)
_allow([S.ARMED, *AIRBORNE], Ev.ABORT, S.ABORTED)
_allow([S.READY, S.ARMED, *AIRBORNE], Ev.FAILED, S.ABORTED)
_allow([S.PREFLIGHT, S.READY], Ev.ABORT, S.IDLE)
_allow(list(S), Ev.EMERGENCY_STOP, S.ABORTED)
_allow([S.LANDED, S.ABORTED, S.PREFLIGHT, S.READY], Ev.RESET, S.IDLE)
_allow([S.IDLE, S.PREFLIGHT, S.READY, S.LANDED, S.ABORTED], Ev.LOAD, S.IDLE)

TABLE: dict[tuple[S, Ev], S] = dict(_T)
"""(state, event) → next state: every allowed pair, nothing else."""

_HINTS: dict[Ev, str] = {
    Ev.ARM: "run preflight until it passes (state READY) first",
    Ev.TAKEOFF: "arm first (or use start, which arms)",
    Ev.START: "the team must be READY, ARMED, TAKING_OFF or PAUSED",
    Ev.PAUSE: "only a flying team can pause",
    Ev.RESUME: "only a PAUSED team resumes",
    Ev.LAND: "nothing is airborne",
    Ev.RESET: "land first: reset is for a team on the ground",
    Ev.LOAD: "land first: the mission cannot change in flight",
}


@dataclass(frozen=True)
class Step:
    """A transition taken (or a refusal: ``ok`` False, ``reason`` says why)."""

    ok: bool
    state: S
    previous: S
    cause: str
    reason: str = ""


@dataclass
class Machine:
    """The current state, its cause and when it was entered, and the history of transitions."""

    state: S = S.IDLE
    cause: str = "station started"
    since: float = 0.0
    history: list[tuple[float, S, S, str]] = field(default_factory=list)
    """(t, from, to, cause) of every transition."""

    def allowed(self, ev: Ev) -> bool:
        return (self.state, ev) in TABLE

    def fire(self, ev: Ev, now: float, cause: str = "") -> Step:
        """Take the transition for ``ev`` or refuse it (state unchanged)."""
        prev = self.state
        to = TABLE.get((prev, ev))
        if to is None:
            hint = _HINTS.get(ev)
            if ev is Ev.LAND and prev is S.LANDING:
                hint = "the team is landing already (LAND is retried until every drone disarms)"
            reason = f"cannot {ev.value} while {prev.value}" + (f": {hint}" if hint else "")
            return Step(False, prev, prev, self.cause, reason)
        why = cause or ev.value
        if to is not prev or why != self.cause:
            self.history.append((now, prev, to, why))
            if len(self.history) > 1000:
                del self.history[:500]
            self.cause, self.since = why, now
        self.state = to
        return Step(True, to, prev, why)
