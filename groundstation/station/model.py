"""The station's pure core: registry, flight state machine, command sequences, the live reference
and formation decisions, mission and preflight — fed with timestamped inputs, acting through an
injected :class:`Outbox`. No clock, no socket: :mod:`groundstation.station.service` is the shell.

Inputs: ``on_telemetry / on_observer / on_event / on_ack / on_mocap`` (bus and mocap adapters),
``request(verb, req, now)`` (the API), ``tick(now)`` (a few tens of Hz: timers, sequences, link
states). Outputs: ``Outbox.send_command`` (each copy of a retried command), ``Outbox.emit``
(events), ``Outbox.decision``; and :meth:`StationModel.setpoints` for the 50 Hz stream.

The flight procedures (each a :class:`Sequence` of command batches and waits, run by ``tick``):

- arm: GUIDED, ARM (every drone acked) → ARMED;
- take-off: the flight controllers' own take-off to ``handover`` m (cables still slack), wait
  until every drone is up, setpoints stream at the plan time where the plan's reference reaches
  that height (plan rate 0), START_CONTROL, then the plan rate ramps to 1 and the force loops fly
  the plan's take-off (the payload lifts off); at the take-off step's end → FLYING (``start``) or
  PAUSED (``takeoff``);
- landing: the plan's landing step sets the payload down, then LAND; LANDED once all disarmed.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from groundstation.bus import api
from groundstation.bus import codec as c
from groundstation.bus.api import ApiError, ErrorInfo, TeamState
from groundstation.core.frames import GRAVITY
from groundstation.core.planning.trajectory import min_jerk_duration
from groundstation.station import safety
from groundstation.station.commands import Batch, CommandTracker, Outcome, Pending
from groundstation.station.machine import AIRBORNE, Ev, Machine, Step
from groundstation.station.preflight import PreflightConfig, PreflightInputs, run_preflight
from groundstation.station.reference import RAMP_S, LiveReference
from groundstation.station.registry import Registry

GUIDED = 4
EVENTS_KEPT = 5000
DECISIONS_KEPT = 200
DECISION_VERBS = frozenset({api.Verb.REQUEST_FORMATION, api.Verb.APPLY_FORMATION, api.Verb.GOTO})
"""Verbs that run the FormationPlanner: :meth:`StationModel.begin` / :class:`DecisionJob` /
:meth:`StationModel.finish`, so the shell can compute them off its loop."""
DECISION_LATE_S = 0.5
"""s: a blend is committed from the time it was checked at; a check that finished later than
this (a starved worker) is refused rather than applied (the team would jump into the blend)."""


PAYLOAD_ESTIMATE_PERIOD = 0.05
"""s a payload estimate from the observers is reused for (the companions' telemetry period)."""

"""Team responses a trigger can be given (:class:`StationConfig`)."""

MISSION_SUFFIXES = (".yaml", ".yml", ".json")
"""What ``load_mission`` reads on the station's host (a client cannot make it read any file)."""


class Outbox(Protocol):
    """Where the model's effects go (the shell publishes them; tests record them)."""

    def send_command(self, drone: int, seq: int, command: c.Command) -> None: ...
    def emit(self, event: api.StationEvent) -> None: ...
    def decision(self, decision: api.Decision) -> None: ...
    def transition(self, step: Step, ev: Ev) -> None: ...
    def mission(self, mission: Mission) -> None: ...
    def preflight(self, report: api.PreflightReport) -> None: ...


@dataclass
class DecisionJob:
    """One formation or goto check between :meth:`StationModel.begin` and
    :meth:`StationModel.finish`.

    ``begin`` (on the loop) refuses what the state does not allow and takes a snapshot of the live
    reference and the planner, which ``compute`` closes over; :meth:`run` may then be called on
    any thread, since it reads only that snapshot (and the mission's immutable plan and
    parameters); ``finish`` (on the loop again) checks ``guard`` and that the reference is still
    at ``version``, then records the verdict and commits it when asked. A job whose reference
    changed meanwhile (a formation committed, a goto applied, a pause or resume) is refused
    with code ``conflict``: "ask again"."""

    verb: api.Verb
    now: float
    """Station time at begin."""
    live: Any
    """The model's LiveReference at begin (a new mission or a reset replaces it)."""
    version: tuple
    compute: Callable[[], Any] | None
    """The planner's check on the snapshot (None: nothing to compute, e.g. a scheduled apply)."""
    finish: Callable[[DecisionJob, float], api.Decision]
    guard: Callable[[float], object]
    """Raises :class:`ApiError` when the state no longer allows the decision."""
    result: Any = None
    error: BaseException | None = None
    elapsed: float = 0.0
    """s the computation took (its thread's wall time)."""
    done: bool = False

    def run(self) -> None:
        """Compute the verdict (thread-safe; an exception is kept for ``finish`` to raise)."""
        t0 = time.perf_counter()
        try:
            if self.compute is not None:
                self.result = self.compute()
        except Exception as e:
            self.error = e
        self.elapsed = time.perf_counter() - t0
        self.done = True


class JobRunner(Protocol):
    """Where the model's own decisions (scheduled applies, from :meth:`StationModel.tick`) are
    computed: the shell runs ``job.run()`` off its loop, then ``done(job, now)`` on it."""

    def submit(self, job: DecisionJob, done: Callable[[DecisionJob, float], None]) -> None: ...


@dataclass
class StationConfig:
    team: str = "team1"
    handover: float = 0.5
    """m, height of the flight controllers' own take-off before force control takes over."""
    airborne_timeout: float = 20.0
    """s for every drone to reach the handover height."""
    settle: float = 1.0
    """s of flight-controller hover before control starts."""
    land_timeout: float = 60.0
    """s for every drone to disarm after LAND."""
    setdown_margin: float = 0.5
    """s after the plan's payload set-down before LAND."""
    ramp: float = RAMP_S
    """s, plan-rate ramp of pause and resume."""
    goto_speed_fraction: float = 0.5
    """A goto without a duration moves at this fraction of the mission's speed limits."""
    mocap_required: bool = True
    preflight: PreflightConfig = field(default_factory=PreflightConfig)
    member_stale: float = 1.0
    """s without telemetry from one drone in flight before the team responds (trigger
    ``member_lost``)."""
    member_response: str = "descend"
    """The response to a lost member (:data:`~groundstation.station.safety.RESPONSES`):
    ``descend`` (coordinated descent: every other drone lowers the payload together, clears it
    and lands, each companion's own procedure started by the station's DESCEND), ``hold``
    (pause: every drone holds its slot, plan time frozen), ``land`` (LAND to every drone: each
    autopilot lands where it is), or ``none``."""
    triggers: Mapping[str, Any] = field(default_factory=dict)
    """Every other trigger's settings by name, over :data:`~groundstation.station.safety.
    DEFAULT_TRIGGERS` (``member_lost`` is ``member_stale``/``member_response``)."""

    def __post_init__(self) -> None:
        if self.member_response not in safety.RESPONSES:
            raise ValueError(
                f"member_response must be one of {', '.join(safety.RESPONSES)}, "
                f"got {self.member_response!r}"
            )
        if not self.member_stale > 0:
            raise ValueError(f"member_stale must be > 0 s, got {self.member_stale}")
        over = dict(self.triggers)
        over.setdefault(
            "member_lost", {"threshold": self.member_stale, "response": self.member_response}
        )
        self.trigger_specs = safety.triggers(over)


@dataclass
class Mission:
    """An accepted mission with what the station derives from it."""

    model: Any
    plan: Any
    text: str
    source: str
    sha256: str
    warnings: list[str]
    report: dict[str, Any]

    def info(self) -> api.MissionInfo:
        m = self.model
        return api.MissionInfo(
            name=m.name,
            source=self.source,
            sha256=self.sha256,
            size=len(self.text.encode()),
            drones=list(m.ids),
            leader=m.team.leader,
            duration=float(self.plan.duration),
            warnings=self.warnings,
        )


def refused(message: str, reasons: list[str] | None = None, code: str = "refused") -> ApiError:
    return ApiError(ErrorInfo(code=code, message=message, reasons=reasons or []))


class Prepared:
    """Missions accepted and reports computed ahead, off the station's loop (a worker thread
    calls :meth:`mission` / :meth:`report`, then the loop's request finds the result here). A few
    are kept, by (text, source)."""

    KEEP = 4

    def __init__(self) -> None:
        self._missions: dict[tuple[str, str], Mission | ApiError] = {}
        self._reports: dict[tuple[str, str], Any] = {}

    @staticmethod
    def _put(d: dict, key: tuple[str, str], value: Any) -> Any:
        d[key] = value
        while len(d) > Prepared.KEEP:
            d.pop(next(iter(d)))
        return value

    def mission(self, text: str, source: str) -> Mission:
        key = (text, source)
        got = self._missions.get(key)
        if got is None:
            try:
                got = accept_mission(text, source)
            except ApiError as e:
                got = e
            self._put(self._missions, key, got)
        if isinstance(got, ApiError):
            raise got
        return got

    def report(self, text: str, source: str) -> Any:
        from groundstation.mission.validate import validate_text

        key = (text, source)
        got = self._reports.get(key)
        return (
            got if got is not None else self._put(self._reports, key, validate_text(text, source))
        )


def _planned_tension(m: Mission) -> float:
    """N: the largest static cable tension of the mission's formations (its validation's
    summary), else the payload's whole weight (one cable carrying it)."""
    forms = (m.report.get("summary") or {}).get("formations") or []
    ts = [float(t) for f in forms for t in (f.get("tensions") or []) if t is not None]
    ts = [t for t in ts if math.isfinite(t)]
    if ts:
        return max(ts)
    return float(m.model.team_params().payload_mass[0]) * GRAVITY


def accept_mission(text: str, source: str) -> Mission:
    """Validate mission text with the project's validator; raise with its line-numbered report."""
    from groundstation.core.planning.reference import compile_plan
    from groundstation.mission import parse_mission
    from groundstation.mission.validate import validate_text

    size = len(text.encode("utf-8"))
    if size > api.MAX_MISSION_BYTES:
        raise refused(
            f"mission {source} is {size} bytes; the limit is {api.MAX_MISSION_BYTES}",
            code="invalid_mission",
        )
    rep = validate_text(text, source)
    if not rep.ok:
        raise ApiError(
            ErrorInfo(
                code="invalid_mission",
                message=f"{source} is not a valid mission",
                reasons=[str(p) for p in rep.errors],
                details={"report": rep.to_dict()},
            )
        )
    model = parse_mission(text, source)
    plan = compile_plan(model)
    return Mission(
        model,
        plan,
        text,
        source,
        hashlib.sha256(text.encode()).hexdigest(),
        [str(p) for p in rep.warnings],
        rep.to_dict(),
    )


# --- sequences -----------------------------------------------------------------------------------


@dataclass
class CmdStep:
    code: c.CommandCode
    p1: float = 0.0
    p2: float = 0.0
    deadline: float | None = None
    drones: tuple[int, ...] | None = None
    """To these drones only; None: the whole team."""


@dataclass
class WaitStep:
    what: str
    pred: Callable[[float], bool] = lambda now: True
    timeout: float | None = None
    """None: wait forever (until the sequence is superseded)."""
    at_least: float = 0.0
    """s the step lasts even when ``pred`` holds at once (a settling time)."""


@dataclass
class CallStep:
    fn: Callable[[float], None]


SeqStep = CmdStep | WaitStep | CallStep


@dataclass
class Sequence:
    """Steps run in order by :meth:`StationModel.tick`; ``on_fail(reason, now)`` on a refusal or
    timeout, ``on_done(now)`` after the last step."""

    name: str
    steps: list[SeqStep]
    on_done: Callable[[float], None]
    on_fail: Callable[[str, float], None]
    k: int = 0
    batch: Batch | None = None
    t_step: float = 0.0


# --- the model -----------------------------------------------------------------------------------


class StationModel:
    def __init__(
        self,
        cfg: StationConfig,
        outbox: Outbox,
        now: float,
        mission: Mission | None = None,
        epoch: int | None = None,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.cfg = cfg
        self.out = outbox
        self.t0 = now
        self.epoch = int(epoch if epoch is not None else time.time_ns() // 1_000_000) & 0x7FFFFFFF
        self._wall = wall
        self.machine = Machine(since=now)
        self.prepared = Prepared()
        self.tracker = CommandTracker()
        self.events: deque[api.StationEvent] = deque(maxlen=EVENTS_KEPT)
        self._event_seq = 0
        self.decisions: dict[int, api.Decision] = {}
        self._decision_args: dict[int, tuple[dict[int, Any], float]] = {}
        self._decision_seq = 0
        self._scheduled: list[tuple[float, int]] = []
        self.mission: Mission | None = None
        self.registry = Registry([])
        self.live: LiveReference | None = None
        self.planner = None
        self._planning: tuple[Any, Any] | None = None
        self.runner: JobRunner | None = None
        """Computes scheduled applies off the loop; None: at once, in :meth:`tick`."""
        self.streaming = False
        self.seq: Sequence | None = None
        self.preflight_report: api.PreflightReport | None = None
        self.after_takeoff = Ev.PAUSE
        self.payload_pos: tuple[float, float, float] | None = None
        self.params_diff: Mapping[int, list[str]] | None = None
        self._land_sent = False
        self._payload_cache: tuple[float, api.PayloadEstimate | None] | None = None
        self._lost_members: set[int] = set()
        """Drones left out of the team's response (silent, or landing on their own)."""
        self._watch = safety.Watch(cfg.trigger_specs)
        self._response = "none"
        """The strongest team response applied this flight."""
        """Drones the team's safety has responded to in this flight."""
        self._disarmed_since: float | None = None
        self._land_seen = False
        if mission is not None:
            self._install(mission, now)

    # --- helpers -------------------------------------------------------------------------------

    def mission_time(self, now: float) -> float:
        return now - self.t0

    def emit(
        self,
        severity: int,
        code: str,
        text: str,
        now: float,
        source: str = "station",
        drone: int | None = None,
    ) -> api.StationEvent:
        self._event_seq += 1
        ev = api.StationEvent(
            seq=self._event_seq,
            t=self.mission_time(now),
            wall=self._wall(),
            severity=severity,
            source=source,
            code=code,
            text=text,
            drone=drone,
        )
        self.events.append(ev)
        self.out.emit(ev)
        return ev

    def _fire(self, ev: Ev, now: float, cause: str = "") -> Step:
        step = self.machine.fire(ev, now, cause)
        if step.ok and step.state is not step.previous:
            self.out.transition(step, ev)
            self.emit(5, "state", f"{step.previous.value} → {step.state.value}: {step.cause}", now)
        return step

    def _require(self, ev: Ev, now: float) -> None:
        if not self.machine.allowed(ev):
            raise refused(self.machine.fire(ev, now).reason)

    def _transition(self, step: Step) -> api.Transition:
        return api.Transition(state=step.state, previous=step.previous, cause=step.cause)

    @property
    def ids(self) -> list[int]:
        return self.registry.ids

    def _install(self, m: Mission, now: float) -> None:
        self.mission = m
        self.registry = Registry(list(m.model.ids), self.cfg.preflight.ext_nav_tolerance)
        self.live = LiveReference(m.plan)
        self._team_params = m.model.team_params()
        self._payload_cache = None
        self._planning = None
        self.planner = None
        self.preflight_report = None
        self._planned_tension = _planned_tension(m)
        self.out.mission(m)
        self.emit(
            6,
            "mission",
            f"mission {m.model.name} loaded from {m.source} "
            f"(sha256 {m.sha256[:12]}, {len(m.text)} bytes)",
            now,
        )

    # --- inputs from the bus and the mocap ------------------------------------------------------

    def on_telemetry(self, drone: int, tel: c.Telemetry, now: float) -> None:
        if drone in self.registry:
            self.registry.on_telemetry(drone, tel, now)

    def on_observer(self, drone: int, obs: c.Observer, now: float) -> None:
        if drone in self.registry:
            self.registry.on_observer(drone, obs, now)

    def on_event(self, drone: int, ev: c.Event, now: float) -> None:
        if drone not in self.registry:
            return
        self.registry.on_event(drone, ev)
        self.emit(ev.severity, ev.code.name.lower(), ev.text, now, f"drone {drone}", drone)

    def on_ack(self, drone: int, ack: c.Ack, now: float) -> None:
        out = self.tracker.on_ack(drone, ack, now)
        if out is None:
            return
        if drone in self.registry:
            r = self.registry[drone]
            r.acks += 1
            if not out.ok:
                r.last_error = out.describe()
        self._outcome(out, now)

    def on_mocap_pose(self, drone: int, pos, quat, valid: bool, now: float) -> None:
        if drone in self.registry:
            self.registry.on_mocap(drone, pos, quat, valid, now)

    def on_mocap_health(self, drone: int, health: api.MocapHealth, now: float) -> None:
        if drone not in self.registry:
            return
        r = self.registry[drone]
        if health.state != r.mocap_health.state:
            sev = 6 if health.state == "OK" else (4 if health.state == "WARN" else 2)
            self.emit(
                sev,
                "mocap",
                f"drone {drone} mocap {r.mocap_health.state} → "
                f"{health.state}{': ' + health.reason if health.reason else ''}",
                now,
                "mocap",
                drone,
            )
        r.mocap_health = health

    def on_payload_pose(self, pos, now: float) -> None:
        self.payload_pos = tuple(map(float, pos))  # type: ignore[assignment]

    # --- commands -------------------------------------------------------------------------------

    def _send_all(self, step: CmdStep, now: float, tag: str) -> Batch:
        to = tuple(self.ids) if step.drones is None else step.drones
        batch = Batch(step.code, to)
        for i in to:
            self.tracker.submit(
                i, c.Command(step.code, step.p1, step.p2), now, step.deadline, tag=tag
            )
        self._flush(now)
        return batch

    def _flush(self, now: float) -> None:
        send, expired = self.tracker.due(now)
        for p in send:
            self._send(p)
        for out in expired:
            self._outcome(out, now)

    def _send(self, p: Pending) -> None:
        if p.copies > 1 and p.drone in self.registry:
            self.registry[p.drone].retries += 1
        self.out.send_command(p.drone, p.seq, p.command)

    def _outcome(self, out: Outcome, now: float) -> None:
        if not out.ok:
            self.emit(3, "command", out.describe(), now, f"drone {out.drone}", out.drone)
        seq = self.seq
        batch = seq.batch if seq is not None and out.tag == seq.name else None
        if batch is not None and out.drone in batch.drones and out.code == batch.code:
            batch.outcomes[out.drone] = out

    # --- sequences ------------------------------------------------------------------------------

    def _run(self, seq: Sequence, now: float) -> None:
        if self.seq is not None:
            self.tracker.cancel(lambda p, name=self.seq.name: p.tag == name)
        self.seq = seq
        seq.t_step = now
        self._advance(now)

    def _advance(self, now: float) -> None:
        while (seq := self.seq) is not None:
            if seq.k >= len(seq.steps):
                self.seq = None
                seq.on_done(now)
                return
            st = seq.steps[seq.k]
            if isinstance(st, CallStep):
                st.fn(now)
                if self.seq is not seq:
                    return
            elif isinstance(st, CmdStep):
                if seq.batch is None:
                    seq.batch = self._send_all(st, now, seq.name)
                    if self.seq is not seq:
                        return
                if not seq.batch.done:
                    return
                if not seq.batch.ok:
                    self.seq = None
                    seq.on_fail("; ".join(seq.batch.failures()), now)
                    return
                seq.batch = None
            elif now - seq.t_step < st.at_least or not st.pred(now):
                if st.timeout is not None and now - seq.t_step > st.timeout:
                    self.seq = None
                    seq.on_fail(f"timed out after {st.timeout:.0f} s waiting for {st.what}", now)
                return
            seq.k += 1
            seq.t_step = now

    # --- flight procedures ----------------------------------------------------------------------

    def _arm_steps(self) -> list[SeqStep]:
        return [CmdStep(c.CommandCode.SET_MODE, float(GUIDED)), CmdStep(c.CommandCode.ARM)]

    def _airborne(self, now: float) -> bool:
        h = self.cfg.handover - 0.05
        return all((z := self.registry.z(i)) is not None and z > h for i in self.ids)

    def _takeoff_steps(self) -> list[SeqStep]:
        from groundstation.core.planning.reference import handover_time

        assert self.mission is not None and self.live is not None
        plan, live = self.mission.plan, self.live
        t_hand = handover_time(plan, self.cfg.handover)

        def begin_stream(now: float) -> None:
            live.clock.jump(self.mission_time(now), t_hand, 0.0)
            self.streaming = True

        def go(now: float) -> None:
            live.clock.set_rate(self.mission_time(now), 1.0, self.cfg.ramp)
            self.emit(6, "control", f"force control on: flying the plan from τ={t_hand:.2f} s", now)

        return [
            CmdStep(c.CommandCode.TAKEOFF, self.cfg.handover),
            WaitStep(
                f"every drone above {self.cfg.handover - 0.05:.2f} m",
                self._airborne,
                self.cfg.airborne_timeout,
            ),
            WaitStep("the flight controllers' hover to settle", at_least=self.cfg.settle),
            CallStep(begin_stream),
            WaitStep("the first setpoints", at_least=0.15),
            CmdStep(c.CommandCode.START_CONTROL),
            CallStep(go),
        ]

    def _fail(self, what: str) -> Callable[[str, float], None]:
        def fail(reason: str, now: float) -> None:
            self.emit(2, "sequence", f"{what} failed: {reason}", now)
            airborne = self.machine.state in AIRBORNE or self.machine.state is TeamState.ARMED
            self._fire(Ev.FAILED, now, f"{what} failed: {reason}")
            if airborne:
                self._land_all(now, "after a failed " + what)

        return fail

    def _land_all(self, now: float, why: str) -> None:
        """LAND to every drone (retried until acked, generous deadline), stop streaming."""
        self.streaming = False
        self._land_sent = True

        def landed(now: float) -> bool:
            return all(not self.registry.armed(i) for i in self.ids)

        def done(now: float) -> None:
            if self.machine.state is TeamState.LANDING:
                self._fire(Ev.LANDED, now, "every drone disarmed")

        def again(reason: str, now: float) -> None:
            """A LAND refused or never acked, or a drone still armed: say so and land again
            (the team is never left airborne without a command in flight)."""
            armed = [i for i in self.ids if self.registry.armed(i)]
            self.emit(1, "land", f"landing {why}: {reason}; still armed: {armed}; LAND again", now)
            if armed:
                self._land_all(now, why)
            else:
                done(now)

        self._run(
            Sequence(
                "land",
                [
                    CmdStep(c.CommandCode.LAND, deadline=30.0),
                    WaitStep("every drone to disarm", landed, self.cfg.land_timeout),
                ],
                done,
                again,
            ),
            now,
        )

    def _descend_all(self, now: float, why: str, drones: tuple[int, ...]) -> None:
        """The coordinated descent: stop the setpoints and DESCEND to ``drones`` at once (each
        companion lowers the payload at its descent rate from where it is, feels the cable go
        slack, moves clear of the payload and lands; they start together, so the formation is
        kept), then wait for each of them, and for every other drone still heard from (one landing
        on its own), to disarm; a silent drone's state is unknown: said so. A DESCEND refused or
        never acked falls back to LAND for every drone."""
        self.streaming = False
        self._land_sent = True
        others = [i for i in self.ids if i not in drones]
        silent: list[int] = []

        def heard(i: int, now: float) -> bool:
            age = self.registry[i].age(now)
            return age is not None and age <= self.cfg.trigger_specs["member_lost"].threshold

        def landed(now: float) -> bool:
            silent[:] = [i for i in others if not heard(i, now)]
            return all(not self.registry.armed(i) for i in self.ids if i not in silent)

        def done(now: float) -> None:
            if silent:
                self.emit(
                    3,
                    "failsafe",
                    f"drone {', '.join(map(str, silent))}: no telemetry; landed or not is unknown "
                    "(its flight controller's own failsafe should have landed it)",
                    now,
                )
            if self.machine.state is TeamState.LANDING:
                why = "every drone disarmed" if not silent else "every drone heard from disarmed"
                self._fire(Ev.LANDED, now, why)

        def failed(reason: str, now: float) -> None:
            self.emit(1, "failsafe", f"coordinated descent failed ({reason}): LAND to all", now)
            self._land_all(now, why)

        self._run(
            Sequence(
                "descend",
                [
                    CmdStep(c.CommandCode.DESCEND, deadline=5.0, drones=drones),
                    WaitStep("every drone to disarm", landed, 3 * self.cfg.land_timeout),
                ],
                done,
                failed,
            ),
            now,
        )

    def _team_safety(self, now: float) -> None:
        """The team triggers (:mod:`~groundstation.station.safety`) in flight: the strongest
        response of those that fired, when it outranks the one already applied."""
        state = self.machine.state
        if state not in (TeamState.TAKING_OFF, TeamState.FLYING, TeamState.PAUSED):
            return
        if state is TeamState.TAKING_OFF and self.seq is not None:
            return  # the take-off sequence answers for its own commands (ack deadlines)
        if not any(self.registry.armed(i) for i in self.ids):
            return  # every flight controller disarmed: the flight is over (aborted below)
        specs = self.cfg.trigger_specs
        active = safety.conditions(
            (self.registry[i] for i in self.ids), now, specs, self._safety_context()
        )
        trips = self._watch.update(active, now)
        if not trips:
            return
        for t in trips:
            sev = 4 if t.response == "none" else 2  # "none" only reports: a warning
            self.emit(sev, "failsafe", f"{t.trigger}: {t.text} → {t.response}", now, drone=t.drone)
            if t.trigger in safety.LEFT_OUT:
                self._lost_members.add(t.drone)
        resp = safety.strongest(trips)
        if safety.RANK[resp] <= safety.RANK[self._response]:
            return
        self._response = resp
        top = next(t for t in trips if t.response == resp)
        cause = f"{top.trigger}: {top.text}"
        if resp == "hold":
            if state is not TeamState.PAUSED and self.live is not None:
                self.live.clock.set_rate(self.mission_time(now), 0.0, self.cfg.ramp)
                self._fire(Ev.PAUSE, now, cause)
            return
        self._fire(Ev.FAILSAFE, now, cause)
        if resp == "land":
            self._land_all(now, f"after {cause}")
        else:
            alive = tuple(
                i
                for i in self.ids
                if i not in self._lost_members and safety.can_follow(self.registry[i].telemetry)
            )
            if alive:
                self._descend_all(now, f"after {cause}", alive)
            else:  # nobody can fly a descent: each flight controller lands
                self._land_all(now, f"after {cause}")

    def _safety_context(self) -> safety.Context:
        m = self.mission
        if m is None:
            return safety.Context(station_lands=self._land_sent)
        fence = m.model.safety.geofence
        team = self._team_params
        return safety.Context(
            fence_lo=tuple(fence.lo),
            fence_hi=tuple(fence.hi),
            mass={i: float(team.mass[k]) for k, i in enumerate(self.ids)},
            planned_tension=self._planned_tension,
            station_lands=self._land_sent,
        )

    def _on_armed(self, then: Callable[[float], None] | None = None) -> Callable[[float], None]:
        def done(now: float) -> None:
            self._fire(Ev.ARMED, now, "every drone armed in GUIDED")
            if then is not None:
                then(now)

        return done

    def _start_takeoff(self, now: float) -> None:
        self._lost_members.clear()
        self._watch.reset()
        self._response = "none"
        self._fire(Ev.TAKEOFF, now, "take-off: flight controllers to the handover height")
        self._run(
            Sequence("takeoff", self._takeoff_steps(), lambda now: None, self._fail("take-off")),
            now,
        )

    # --- the API --------------------------------------------------------------------------------

    def request(self, verb: api.Verb, req: api.Request, now: float) -> Any:
        """Serve one API call: its result model, or :class:`ApiError` with reasons."""
        fn = getattr(self, f"_api_{verb.value}", None)
        if fn is None:
            raise refused(f"verb {verb.value} is not served", code="unknown_verb")
        return fn(req, now)

    def _api_status(self, req: api.Empty, now: float) -> api.TeamStatus:
        return self.status(now)

    def _api_drones(self, req: api.Empty, now: float) -> api.DroneStates:
        return self.drone_states(now)

    def _api_events(self, req: api.EventsRequest, now: float) -> dict[str, Any]:
        evs = [e for e in self.events if e.seq > req.after][: req.limit]
        return {"events": [e.model_dump(mode="json") for e in evs]}

    def _api_mission(self, req: api.Empty, now: float) -> api.MissionText:
        if self.mission is None:
            raise refused("no mission loaded: upload one (upload_mission) or load one by path")
        return api.MissionText(info=self.mission.info(), text=self.mission.text)

    def _api_upload_mission(self, req: api.UploadMission, now: float) -> api.MissionInfo:
        self._require(Ev.LOAD, now)
        m = self.prepared.mission(req.text, req.filename)
        self._fire(Ev.LOAD, now, f"mission {m.model.name} loaded")
        self._install(m, now)
        return m.info()

    def _api_load_mission(self, req: api.LoadMission, now: float) -> api.MissionInfo:
        self._require(Ev.LOAD, now)
        from pathlib import Path

        from groundstation.mission.loader import MissionError, read_text

        p = Path(req.path)
        if "\0" in req.path or p.suffix.lower() not in MISSION_SUFFIXES:
            raise refused(
                f"{req.path!r} is not a mission file path: the station loads only "
                f"{', '.join(MISSION_SUFFIXES)} files",
                code="invalid_mission",
            )
        try:
            if not p.is_file():
                raise refused(f"no mission file {req.path} on the station", code="invalid_mission")
            text = read_text(p, api.MAX_MISSION_BYTES)
        except MissionError as e:
            why = "; ".join(i.message for i in e.issues)
            raise refused(
                f"cannot load {req.path} on the station: {why}", code="invalid_mission"
            ) from None
        return self._api_upload_mission(api.UploadMission(text=text, filename=str(p)), now)

    def _api_validate(self, req: api.ValidateRequest, now: float) -> api.ValidationResult:
        if req.text is None:
            if self.mission is None:
                raise refused("no mission loaded: upload one or pass text to validate")
            text, source = self.mission.text, self.mission.source
        else:
            text, source = req.text, req.filename
        rep = self.prepared.report(text, source)
        return api.ValidationResult(
            valid=rep.ok,
            source=source,
            errors=[str(p) for p in rep.errors],
            warnings=[str(p) for p in rep.warnings],
            report=rep.to_dict(),
            sha256=hashlib.sha256(text.encode()).hexdigest(),
        )

    def run_preflight(self, now: float) -> api.PreflightReport:
        m = self.mission
        start = None
        fence = None
        if m is not None:
            ref0 = m.plan.sample(0.0)
            start = {i: ref0.pos[k] for k, i in enumerate(self.ids)}
            g = m.model.safety.geofence
            fence = (g.lo, g.hi)
        rep = run_preflight(
            PreflightInputs(
                self.registry,
                None if m is None else True,
                (),
                m.warnings if m else (),
                start,
                fence,
                self.payload_pos,
                self.params_diff,
                self.cfg.mocap_required,
            ),
            now,
            self.cfg.preflight,
        ).model_copy(update={"t": self.mission_time(now)})
        self.preflight_report = rep
        self.out.preflight(rep)
        return rep

    def _api_preflight(self, req: api.Empty, now: float) -> api.PreflightReport:
        self._require(Ev.PREFLIGHT, now)
        self._fire(Ev.PREFLIGHT, now, "preflight checks")
        rep = self.run_preflight(now)
        if rep.ok:
            self._fire(
                Ev.PREFLIGHT_PASSED, now, f"preflight passed ({len(rep.warnings())} warnings)"
            )
        else:
            fails = [
                f"{'drone ' + str(i.drone) + ' ' if i.drone else ''}{i.name}: {i.detail}"
                for i in rep.failures()
            ]
            self._fire(Ev.PREFLIGHT_FAILED, now, "preflight failed: " + "; ".join(fails[:4]))
        return rep

    def _check_ready(self, now: float) -> None:
        rep = self.run_preflight(now)
        if not rep.ok:
            fails = [
                f"{'drone ' + str(i.drone) + ' ' if i.drone else ''}{i.name}: {i.detail}"
                for i in rep.failures()
            ]
            self._fire(Ev.NOT_READY, now, "preflight no longer passes: " + "; ".join(fails[:4]))
            raise refused("preflight no longer passes", fails)

    def _api_arm(self, req: api.CommandRequest, now: float) -> api.Transition:
        self._require(Ev.ARM, now)
        self._check_ready(now)
        step = self._fire(Ev.ARM, now, req.reason or "arming: GUIDED, ARM")
        self._run(Sequence("arm", self._arm_steps(), self._on_armed(), self._arm_failed), now)
        return self._transition(step)

    def _arm_failed(self, reason: str, now: float) -> None:
        self._fire(Ev.ARM_FAILED, now, f"arming failed: {reason}")
        self._run(
            Sequence(
                "disarm", [CmdStep(c.CommandCode.DISARM)], lambda now: None, lambda r, now: None
            ),
            now,
        )

    def _takeoff_or_start(self, ev: Ev, req: api.CommandRequest, now: float) -> api.Transition:
        state = self.machine.state
        self.after_takeoff = Ev.TAKEOFF_DONE if ev is Ev.START else Ev.PAUSE
        if state is TeamState.PAUSED and ev is Ev.START:
            return self._api_resume(req, now)
        if state is TeamState.TAKING_OFF and ev is Ev.START:
            return self._transition(self._fire(Ev.START, now, "start: fly on after the take-off"))
        self._require(ev, now)
        if state is TeamState.READY:
            self._check_ready(now)
            prev = state
            self._fire(Ev.ARM, now, "arming for " + ev.value)
            self._run(
                Sequence(
                    "arm", self._arm_steps(), self._on_armed(self._start_takeoff), self._arm_failed
                ),
                now,
            )
            return api.Transition(
                state=self.machine.state, previous=prev, cause=f"{ev.value}: arming first"
            )
        prev = self.machine.state
        self._start_takeoff(now)
        return api.Transition(state=self.machine.state, previous=prev, cause=self.machine.cause)

    def _api_takeoff(self, req: api.CommandRequest, now: float) -> api.Transition:
        return self._takeoff_or_start(Ev.TAKEOFF, req, now)

    def _api_start(self, req: api.CommandRequest, now: float) -> api.Transition:
        return self._takeoff_or_start(Ev.START, req, now)

    def _api_pause(self, req: api.CommandRequest, now: float) -> api.Transition:
        self._require(Ev.PAUSE, now)
        if self.machine.state is TeamState.TAKING_OFF and self.seq is not None:
            raise refused(
                "the flight controllers' take-off is still running: pause once force "
                "control is on, or land"
            )
        assert self.live is not None
        self.live.clock.set_rate(self.mission_time(now), 0.0, self.cfg.ramp)
        return self._transition(self._fire(Ev.PAUSE, now, req.reason or "operator pause"))

    def _api_resume(self, req: api.CommandRequest, now: float) -> api.Transition:
        self._require(Ev.RESUME, now)
        assert self.live is not None and self.mission is not None
        self.live.clock.set_rate(self.mission_time(now), 1.0, self.cfg.ramp)
        self.after_takeoff = Ev.TAKEOFF_DONE
        return self._transition(self._fire(Ev.RESUME, now, req.reason or "operator resume"))

    def _api_land(self, req: api.CommandRequest, now: float) -> api.Transition:
        self._require(Ev.LAND, now)
        step = self._fire(Ev.LAND, now, req.reason or "operator land")
        self._land_all(now, "on the operator's request")
        return self._transition(step)

    def _api_abort(self, req: api.CommandRequest, now: float) -> api.Transition:
        self._require(Ev.ABORT, now)
        airborne = self.machine.state in AIRBORNE or self.machine.state is TeamState.ARMED
        step = self._fire(Ev.ABORT, now, req.reason or "operator abort")
        if airborne:
            self._land_all(now, "after an abort")
        else:
            self.seq = None
        return self._transition(step)

    def _api_emergency_stop(self, req: api.EmergencyStop, now: float) -> api.Transition:
        if not req.confirm:
            raise refused(
                "emergency stop needs confirm=True: it cuts every motor at once and "
                "drops the team and the payload"
            )
        self.streaming = False
        step = self._fire(Ev.EMERGENCY_STOP, now, req.reason or "operator emergency stop")
        self.emit(0, "emergency_stop", "EMERGENCY STOP: motors off", now)
        self._run(
            Sequence(
                "estop",
                [CmdStep(c.CommandCode.DISARM, 0.0, c.FORCE_DISARM, 30.0)],
                lambda now: None,
                lambda r, now: self.emit(0, "emergency_stop", r, now),
            ),
            now,
        )
        return self._transition(step)

    def _api_reset(self, req: api.CommandRequest, now: float) -> api.Transition:
        self._require(Ev.RESET, now)
        armed = [i for i in self.ids if self.registry.armed(i)]
        if armed:
            raise refused(
                f"drones {armed} are still armed: land (or wait for them to disarm) before reset"
            )
        self.seq = None
        self.streaming = False
        if self.mission is not None:
            self.live = LiveReference(self.mission.plan)
        self.planner = None
        return self._transition(self._fire(Ev.RESET, now, req.reason or "reset"))

    # --- formation and leader moves -------------------------------------------------------------
    #
    # A decision is three steps (see DecisionJob): begin on the loop (the cheap checks, and a
    # snapshot of the reference and the planner), compute anywhere (the planner's check of the
    # blend, 1 ms for 3 drones, tens of ms for 30), finish on the loop (the state checked again,
    # the verdict recorded and, when asked, committed). request() runs the three in a row.

    def _planner(self, now: float):
        """The planner holding the live formation once one is committed, else a fresh one over
        the plan's γ at ``now`` (the plan's formation moves with τ)."""
        assert self.live is not None
        return self.planner if self.live.gamma_live is not None else self._new_planner(now)

    def _new_planner(self, now: float):
        from groundstation.core.planning.live import FormationPlanner

        assert self.mission is not None and self.live is not None
        m = self.mission.model
        g, _, _ = self.live.gammas(self.mission_time(now))
        env, limits = self._planning_inputs()
        return FormationPlanner(
            self._team_params,
            env,
            g,
            limits,
            m.leader_index,
            list(m.ids),
            leader_ref=self.live.leader,
            settle_s=1.0,
        )

    def _planning_inputs(self) -> tuple[Any, Any]:
        """The mission's environment and safety limits (built once per mission)."""
        if self._planning is None:
            from groundstation.mission.validate import safety_limits

            assert self.mission is not None
            m = self.mission.model
            self._planning = (m.environment(), safety_limits(m))
        return self._planning

    def _snapshot(self, now: float) -> tuple[LiveReference, Any]:
        """A copy of the live reference and of the planner to check against, which the loop's
        later changes do not reach (the planner's leader is the copy's)."""
        assert self.live is not None
        live = self.live.snapshot()
        planner = copy.copy(self._planner(now))  # commit() replaces its arrays, never edits them
        planner.set_leader(ref=live.leader)
        return live, planner

    def _job(
        self,
        verb: api.Verb,
        now: float,
        compute: Callable[[], Any] | None,
        finish: Callable[[DecisionJob, float], api.Decision],
        guard: Callable[[float], object],
    ) -> DecisionJob:
        assert self.live is not None
        return DecisionJob(verb, now, self.live, self.live.version(), compute, finish, guard)

    def _unchanged(self, job: DecisionJob, now: float) -> None:
        """Finishing on the loop: the state the check assumed still holds (``job.guard``, which
        refuses with the state's own reason), and nothing changed the reference meanwhile."""
        job.guard(now)
        if job.live is not self.live or job.version != self.live.version():
            raise refused(
                f"the formation changed while this was checked ({1e3 * job.elapsed:.0f} ms): "
                "ask again",
                code="conflict",
            )

    def _flying_check(self, what: str, now: float) -> float:
        if self.machine.state not in (TeamState.FLYING, TeamState.PAUSED) or self.seq is not None:
            raise refused(
                f"{what} needs the team FLYING or PAUSED under force control "
                f"(now {self.machine.state.value})"
            )
        assert self.live is not None
        t = self.mission_time(now)
        if self.live.gamma_live is None:
            _, gv, _ = self.live.plan_gammas(t)
            if float(np.abs(gv).max()) > 1e-6:
                raise refused(
                    f"the plan is changing formation now: {what} once its blend "
                    "is over (or pause first)"
                )
        return t

    def _decision(
        self, kind: str, dec, now: float, elapsed: float, applied: bool, target=None
    ) -> api.Decision:
        self._decision_seq += 1
        ids = self.ids
        pay = dec.payload_pos
        warnings = [f.message for f in dec.findings if f.severity != "error"]
        out = api.Decision(
            id=self._decision_seq,
            kind=kind,
            accepted=bool(dec.accepted),
            reasons=list(dec.reasons),
            t_start=dec.t_start,
            t_end=dec.t_end,
            gammas={i: tuple(map(float, dec.gammas[k])) for k, i in enumerate(ids)},
            payload_pos=None if not np.all(np.isfinite(pay)) else tuple(map(float, pay)),
            tensions=[float(x) if math.isfinite(x) else -1.0 for x in dec.tensions],
            min_separation=_finite(dec.min_separation),
            peak_thrust_fraction=_finite(dec.peak_thrust_fraction),
            payload_lift=_finite(dec.payload_lift),
            warnings=warnings[:10],
            applied=applied,
            target=None if target is None else tuple(map(float, target)),
            elapsed_ms=1e3 * elapsed,
        )
        self.decisions[out.id] = out
        while len(self.decisions) > DECISIONS_KEPT:
            self.decisions.pop(next(iter(self.decisions)))
        self.out.decision(out)
        verdict = "accepted" if out.accepted else "refused: " + "; ".join(out.reasons[:3])
        self.emit(
            5 if out.accepted else 4,
            "decision",
            f"{kind} decision {out.id} {verdict}{' and applied' if applied else ''}",
            now,
        )
        return out

    def begin(self, verb: api.Verb, req: api.Request, now: float) -> DecisionJob:
        """The loop's first step of a decision verb (:data:`DECISION_VERBS`): its checks of the
        state (refusals raise :class:`ApiError` at once) and a job to compute off the loop."""
        if verb not in DECISION_VERBS:
            raise ValueError(f"{verb.value} is not a decision verb")
        return getattr(self, f"_begin_{verb.value}")(req, now)

    def finish(self, job: DecisionJob, now: float) -> api.Decision:
        """The loop's last step: the verdict of a computed job (or the refusal that the state
        changed meanwhile), recorded and, when asked, committed."""
        if not job.done:
            raise RuntimeError("finish() before the job ran")
        if job.error is not None:
            raise job.error
        return job.finish(job, now)

    def _decide(self, job: DecisionJob, now: float) -> api.Decision:
        """All three steps at once (fast-time tests, the in-memory transport)."""
        job.run()
        return self.finish(job, now)

    def _api_request_formation(self, req: api.FormationRequest, now: float) -> api.Decision:
        return self._decide(self._begin_request_formation(req, now), now)

    def _api_apply_formation(self, req: api.ApplyFormation, now: float) -> api.Decision:
        return self._decide(self._begin_apply_formation(req, now), now)

    def _api_goto(self, req: api.Goto, now: float) -> api.Decision:
        return self._decide(self._begin_goto(req, now), now)

    def _begin_request_formation(self, req: api.FormationRequest, now: float) -> DecisionJob:
        what = "a formation change"
        t = self._flying_check(what, now)
        _, planner = self._snapshot(now)
        gammas = {int(k): v for k, v in req.gammas.items()}
        blend = req.blend

        def finish(job: DecisionJob, now: float) -> api.Decision:
            self._unchanged(job, now)
            dec = job.result
            applied = False
            if dec.accepted and req.apply:
                self._late_check(dec, now)
                self._commit(planner, dec)
                applied = True
            out = self._decision("formation", dec, now, job.elapsed, applied)
            self._decision_args[out.id] = (gammas, blend)
            return out

        return self._job(
            api.Verb.REQUEST_FORMATION,
            now,
            lambda: planner.request(t, gammas, blend),
            finish,
            lambda now: self._flying_check(what, now),
        )

    def _late_check(self, dec, now: float) -> None:
        """A blend is committed as checked, from its start time: refuse one whose check took so
        long (a starved worker) that the team would jump into the middle of it."""
        late = self.mission_time(now) - dec.t_start
        if late > DECISION_LATE_S:
            raise refused(
                f"the check took {late:.2f} s (more than {DECISION_LATE_S} s): the blend it "
                "checked has already begun; ask again",
                code="conflict",
            )

    def _commit(self, planner, dec) -> None:
        assert self.live is not None
        planner.set_leader(ref=self.live.leader)  # the live reference, not a check's snapshot
        planner.commit(dec)
        self.planner = planner
        self.live.override_gammas(planner.gammas_at)
        t = np.asarray(dec.tensions, dtype=float)
        if t.size and np.isfinite(t).any():  # the new formation's tensions join the plan's
            self._planned_tension = max(self._planned_tension, float(np.nanmax(t)))

    def _begin_apply_formation(self, req: api.ApplyFormation, now: float) -> DecisionJob:
        d = self.decisions.get(req.decision)
        if d is None or req.decision not in self._decision_args:
            raise refused(
                f"no formation decision {req.decision} (the station keeps the last "
                f"{DECISIONS_KEPT})"
            )
        if not d.accepted:
            raise refused(f"decision {d.id} was refused; it cannot be applied", d.reasons)
        if d.applied:
            raise refused(f"decision {d.id} is already applied")
        t = self.mission_time(now)
        if req.at is not None and req.at > t + 1e-9:
            if req.at > t + 60.0:
                raise refused(f"apply time {req.at:.2f} s is more than 60 s ahead (now {t:.2f})")
            self._scheduled.append((req.at, d.id))
            self.emit(6, "decision", f"decision {d.id} scheduled for t={req.at:.2f} s", now)
            return self._job(
                api.Verb.APPLY_FORMATION, now, None, lambda job, now: d, lambda now: None
            )
        return self._begin_apply(d.id, now)

    def _begin_apply(self, decision_id: int, now: float) -> DecisionJob:
        """Applying decision ``decision_id`` now: its request checked again at this time."""
        what = "applying a formation"
        gammas, blend = self._decision_args[decision_id]
        t = self._flying_check(what, now)
        _, planner = self._snapshot(now)

        def finish(job: DecisionJob, now: float) -> api.Decision:
            self._unchanged(job, now)
            d = self.decisions.get(decision_id)
            if d is not None and d.applied:
                raise refused(f"decision {decision_id} is already applied")
            dec = job.result
            if not dec.accepted:
                self._decision("formation", dec, now, job.elapsed, False)
                raise refused(
                    f"decision {decision_id} no longer passes its checks at t={t:.2f} s",
                    list(dec.reasons),
                )
            self._late_check(dec, now)
            self._commit(planner, dec)
            if d is not None:
                self.decisions[decision_id] = d.model_copy(update={"applied": True})
            return self._decision("formation", dec, now, job.elapsed, True)

        return self._job(
            api.Verb.APPLY_FORMATION,
            now,
            lambda: planner.request(t, gammas, blend),
            finish,
            lambda now: self._flying_check(what, now),
        )

    def _paused_check(self, now: float) -> None:
        if self.machine.state is not TeamState.PAUSED or self.seq is not None:
            raise refused(
                f"goto moves the leader while the plan holds: pause first (now "
                f"{self.machine.state.value})"
            )

    def _begin_goto(self, req: api.Goto, now: float) -> DecisionJob:
        self._paused_check(now)
        assert self.live is not None and self.mission is not None
        t = self.mission_time(now)
        live, planner = self._snapshot(now)
        tau = live.plan_time(t)
        leader_plan = self.mission.plan.leader_many([tau])[0][0]
        target = np.asarray(req.target, dtype=float)
        cur = live.leader(np.array([t]))[0][0]
        dist = float(np.linalg.norm(target - cur))
        s = self.mission.model.safety
        f = self.cfg.goto_speed_fraction
        T = req.duration or max(
            min_jerk_duration(dist, f * s.max_speed, f * s.max_acceleration), 1.0
        )
        blend = live.offset_blend(t, target - leader_plan, T)

        def candidate(ts):
            p, v, a = live.leader(ts)
            o, ov, oa = live.offset(ts)
            bp, bv, ba = blend.at(ts)
            return p - o + bp, v - ov + bv, a - oa + ba

        planner.set_leader(ref=candidate)

        def finish(job: DecisionJob, now: float) -> api.Decision:
            self._unchanged(job, now)
            dec = job.result
            applied = bool(dec.accepted and req.apply)
            if applied:
                assert self.live is not None
                self._late_check(dec, now)
                self.live.set_offset(blend)
            return self._decision("goto", dec, now, job.elapsed, applied, target)

        return self._job(
            api.Verb.GOTO, now, lambda: planner.request(t, {}, T), finish, self._paused_check
        )

    def _apply_scheduled(self, decision_id: int, now: float) -> None:
        """A scheduled apply is due (from :meth:`tick`): checked off the loop by ``runner``
        when there is one, else at once; a refusal is an event."""

        def done(job: DecisionJob, now: float) -> None:
            try:
                self.finish(job, now)
            except ApiError as e:
                self.emit(3, "decision", f"scheduled decision {decision_id} not applied: {e}", now)

        try:
            job = self._begin_apply(decision_id, now)
        except ApiError as e:
            self.emit(3, "decision", f"scheduled decision {decision_id} not applied: {e}", now)
            return
        if self.runner is None:
            job.run()
            done(job, now)
        else:
            self.runner.submit(job, done)

    # --- periodic -------------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        """Timers: command retries and deadlines, sequences, link states, plan progress."""
        self._flush(now)
        for drone, old, new in self.registry.update_links(now):
            sev = 6 if new == "ok" else (4 if new == "warn" else 2)
            self.emit(
                sev, "link", f"drone {drone} link {old} → {new}", now, f"drone {drone}", drone
            )
            if new == "lost" and self.machine.state is TeamState.READY:
                self._fire(Ev.NOT_READY, now, f"drone {drone} link lost")
        self._team_safety(now)
        self._advance(now)
        for at, did in list(self._scheduled):
            if self.mission_time(now) >= at:
                self._scheduled.remove((at, did))
                self._apply_scheduled(did, now)
        self._plan_progress(now)
        self._check_disarmed(now)

    def _check_disarmed(self, now: float) -> None:
        """Every drone disarmed for 2 s while the station thinks the team flies (the flight
        controllers' own failsafes landed them): the team is ABORTED, not left FLYING or PAUSED."""
        state = self.machine.state
        if state not in (TeamState.FLYING, TeamState.PAUSED) or self.seq is not None:
            self._disarmed_since = None
            return
        fresh = all(self.registry[i].link == "ok" for i in self.ids)
        if not (fresh and all(not self.registry.armed(i) for i in self.ids)):
            self._disarmed_since = None
            return
        if self._disarmed_since is None:
            self._disarmed_since = now
        elif now - self._disarmed_since >= 2.0:
            self._disarmed_since = None
            self.streaming = False
            why = "every drone disarmed without the station's landing (flight-controller failsafes)"
            self.emit(2, "disarmed", why, now)
            self._fire(Ev.FAILED, now, why)

    def _plan_progress(self, now: float) -> None:
        live, m = self.live, self.mission
        if live is None or m is None or not self.streaming:
            return
        state = self.machine.state
        tau = live.plan_time(self.mission_time(now))
        plan = m.plan
        if state is TeamState.TAKING_OFF and self.seq is None and tau >= plan.takeoff_end:
            if self.after_takeoff is Ev.PAUSE:
                live.clock.set_rate(self.mission_time(now), 0.0, self.cfg.ramp)
                self._fire(Ev.PAUSE, now, "take-off complete: holding (start flies the plan)")
            else:
                self._fire(Ev.TAKEOFF_DONE, now, "take-off complete: flying the plan")
        elif state is TeamState.FLYING and tau >= plan.landing_start:
            self._fire(Ev.PLAN_LANDING, now, "the plan's landing step: setting the payload down")
        elif (
            state is TeamState.LANDING
            and not self._land_sent
            and tau >= plan.setdown[1] + self.cfg.setdown_margin
        ):
            self._land_all(now, "after the payload set-down")

    def setpoints(self, now: float) -> tuple[float, Any] | None:
        """(mission time, Reference) to stream now, or None when the team is not streamed."""
        if not self.streaming or self.live is None:
            return None
        t = self.mission_time(now)
        return t, self.live.sample(t)

    def payload_estimate(self, now: float) -> api.PayloadEstimate | None:
        """The payload from the force observers (D̂, drone positions, cable lengths), or None
        before telemetry. The mocap's drone position is used where fresh, else the FC's.
        Computed at most once every :data:`PAYLOAD_ESTIMATE_PERIOD` (the telemetry's period):
        the least squares cost ~2.5 ms for 30 drones, and ``drones()`` callers ask far more
        often than the observers change."""
        cached = self._payload_cache
        if cached is not None and 0.0 <= now - cached[0] < PAYLOAD_ESTIMATE_PERIOD:
            return cached[1]
        est = self._payload_estimate()
        self._payload_cache = (now, est)
        return est

    def _payload_estimate(self) -> api.PayloadEstimate | None:
        from groundstation.core.payload_estimate import estimate_payload

        if self.mission is None:
            return None
        team = self._team_params
        n = len(self.ids)
        x = np.full((n, 3), np.nan)
        d = np.full((n, 3), np.nan)
        for k, i in enumerate(self.ids):
            r = self.registry[i]
            t = r.telemetry
            if t is None or r.link == "lost":
                continue
            x[k] = r.mocap_pos if r.mocap_pos is not None and r.mocap_valid else t.pos
            d[k] = r.observer.force if r.observer is not None else t.d_hat
        if not np.isfinite(d).any():
            return None
        est = estimate_payload(x, d, team.mass, team.cable_length)
        return api.PayloadEstimate(
            ok=bool(est.ok),
            pos=tuple(map(float, est.pos)) if est.ok else None,
            tensions={
                i: float(est.tensions[k]) if np.isfinite(est.tensions[k]) else -1.0
                for k, i in enumerate(self.ids)
            },
            taut=[i for k, i in enumerate(self.ids) if est.taut[k]],
            payload_mass=_finite(est.payload_mass),
            residual=_finite(est.residual),
            reason=est.reason or "",
        )

    def drone_states(self, now: float) -> api.DroneStates:
        return api.DroneStates(
            t=self.mission_time(now),
            drones=self.registry.statuses(now),
            payload_estimate=self.payload_estimate(now),
        )

    def status(self, now: float) -> api.TeamStatus:
        t = self.mission_time(now)
        live, m = self.live, self.mission
        gam: dict[int, tuple[float, float, float]] = {}
        tau, rate, phase, offset = 0.0, 0.0, "", (0.0, 0.0, 0.0)
        if live is not None and m is not None:
            tau, rate, _ = live.clock.at(t)
            phase = m.plan.phase_at(tau).name
            g, _, _ = live.gammas(t)
            gam = {i: tuple(map(float, g[k])) for k, i in enumerate(self.ids)}
            offset = tuple(map(float, live.offset(np.array([t]))[0][0]))
        pf = self.preflight_report
        return api.TeamStatus(
            team=self.cfg.team,
            state=self.machine.state,
            cause=self.machine.cause,
            since=self.machine.since - self.t0,
            t=t,
            epoch=self.epoch,
            mission_time=t,
            plan_time=tau,
            plan_rate=rate,
            phase=phase,
            mission=None if m is None else m.info(),
            gammas=gam,
            leader_offset=offset,
            preflight_ok=None if pf is None else pf.ok,
            pending_commands=len(self.tracker.pending),
            commands=dataclasses.asdict(self.tracker.stats),
            events=self._event_seq,
        )


def _finite(x: float) -> float:
    return float(x) if math.isfinite(x) else -1.0
