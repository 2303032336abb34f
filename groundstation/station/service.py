"""The ground-station service: the asyncio shell around :class:`StationModel`.

One process beside the mocap system. It

- listens on the bus (by default the hub on ``tcp/127.0.0.1:7447``; a Zenoh config file for a
  router or TLS deployment) and feeds every drone's telemetry, observer, events and acks to the
  model;
- ingests mocap (NatNet, or the SITL's bus poses), checks each body's health and relays each
  drone's pose to its companion on ``gs/<team>/drone/<id>/pose`` at once, the mocap's
  measurement time carried in the stamp;
- serves the API (:mod:`groundstation.bus.api`) as Zenoh queryables, answering on the loop;
  the formation planner's checks (request_formation, apply_formation, goto and scheduled
  applies) run on a worker thread from a snapshot the loop took, and are finished on the loop
  (:class:`~groundstation.station.model.DecisionJob`), so poses are booked and setpoints
  stream while a 30-drone check runs;
- ticks the model and streams setpoints at 50 Hz on absolute deadlines, and publishes the state
  streams (status, drones, poses, events, decisions).

Commands, acks, events and decisions travel reliably (BLOCK, INTERACTIVE_HIGH); setpoints, poses
and the state streams at DATA priority with DROP (the newest wins). Poses and setpoints are not
express: Zenoh's transmission thread batches what is queued when it wakes, instead of one write
per message on the calling thread (30 poses of a frame: ~0.1 ms of puts instead of 1.7–3.3 ms;
``ServiceConfig.express_streams`` restores express puts; figures in BENCHMARKS.md). The clock is
injected.

**Lockstep** (``ServiceConfig.lockstep``, with ``groundstation sitl --lockstep``): the station's
clock is the simulation's, ``gs/<team>/sim/clock``. The model is built at the first tick; every
tick runs the setpoint ticks due up to it (on the 50 Hz grid of simulated time) and is then
acknowledged on ``gs/<team>/sim/ack`` with the mission time, which the SITL waits for. Bus stamps
are simulated time (poses: the mocap's measurement time), and poses and setpoints go reliably:
the SITL waits for them, so a dropped one would stall it, and nothing is stale in lockstep.
While a decision is computed the newest clock tick is held (neither run nor acknowledged) until
it is finished, so in simulated time a decision takes no time, as when it ran on the loop, and
the loop still answers the API meanwhile.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from groundstation.bus import api, keys
from groundstation.bus import codec as c
from groundstation.bus.session import AsyncBus, BusConfig, hub_config
from groundstation.mocap.health import HealthConfig
from groundstation.mocap.ingest import PAYLOAD_ID_BASE
from groundstation.mocap.relay import MocapMap, PoseRelay, RelayStats
from groundstation.recorder import SceneFrame
from groundstation.station.handler import PendingDecision, StationApi
from groundstation.station.machine import Ev, Step
from groundstation.station.model import (
    DecisionJob,
    Mission,
    StationConfig,
    StationModel,
    accept_mission,
)
from groundstation.station.recording import Recordings

log = logging.getLogger("groundstation.station")
events_log = logging.getLogger("groundstation.station.events")
"""Every station event, at a level from its MAV_SEVERITY (0–3 error, 4 warning, 5–6 info,
7 debug): ``groundstation station`` prints info and above."""
_LEVEL = {0: 40, 1: 40, 2: 40, 3: 40, 4: 30, 5: 20, 6: 20, 7: 10}

SETPOINT_HZ = 50.0
STATUS_HZ = 5.0
DRONES_HZ = 10.0
POSES_HZ = 30.0
_PLAIN_EMPTY = frozenset({b"", b"{}", api.Empty().model_dump_json().encode()})
"""Argument-less requests as clients send them (anything else goes to the loop's checks)."""
SNAPSHOT_MAX_AGE = 1.5 / DRONES_HZ
"""s: ``drones()`` is answered from the drones stream's newest snapshot while it is this fresh."""
DECISIONS_QUEUED = 8
"""Decisions waiting for or on the worker at most; more are refused with code ``busy``."""
RELAY_SILENT = 1.0
"""s without a health report from the mocap relay process before every drone's mocap is LOST."""
BUS_MAP = MocapMap(payload=PAYLOAD_ID_BASE + 1)
"""Bodies of bus poses (:class:`~groundstation.mocap.ingest.BusPoseSource`): drone i is body i."""

__all__ = ["MocapMap", "ServiceConfig", "StationService"]


@dataclass
class ServiceConfig:
    station: StationConfig = field(default_factory=StationConfig)
    bus: BusConfig = field(default_factory=hub_config)
    mocap: str = "bus"
    """"natnet[:PORT]" (OptiTrack NatNet on 127.0.0.1:PORT, relayed to the companions here),
    "relay" (the poses and health from ``groundstation relay``, a process of its own), "bus"
    (the SITL's bus poses, health checked here; not relayed: the companions already get them),
    or "none"."""
    mocap_host: str = "127.0.0.1"
    mocap_multicast: str | None = None
    mocap_axis: str = "yup"
    mocap_server: tuple[str, int] | None = None
    """NatNet command port to ask for the version and body names (Motive: 1510)."""
    mocap_map: MocapMap = field(default_factory=lambda: MocapMap(payload=101))
    mocap_rate_hz: float = 120.0
    max_speed: float = 5.0
    """m/s: a mocap jump faster than this is an outlier (rejected, counted)."""
    lockstep: bool = False
    """Take the clock from the lockstep SITL's ``gs/<team>/sim/clock`` (module docstring)."""
    express_streams: bool = False
    """Poses and setpoints as express puts (each written at once by the calling thread) instead
    of batched by Zenoh's transmission thread (module docstring). Lockstep sends them
    reliably (express) either way."""
    switch_interval: float | None = None
    """s, Python's GIL switch interval while the service runs (``sys.setswitchinterval``; the
    process's own restored at the end); None leaves it (5 ms by default). The mocap thread
    waits for the GIL at most about this long when the loop is busy in Python."""
    record_dir: Path | str | None = None
    """Folder of the flight recordings (one MCAP file per mission flown,
    :mod:`~groundstation.station.recording`); None records nothing."""


@dataclass
class ServiceStats:
    relay: RelayStats = field(default_factory=RelayStats)
    """The pose path's: latency (sample received → its pose put), relayed, rejected, unmapped."""
    relay_reports: int = 0
    """Health reports taken from the mocap relay process (``mocap="relay"``)."""
    malformed: dict[str, int] = field(default_factory=dict)
    setpoint_late_max: float = 0.0
    setpoint_ticks: int = 0
    setpoint_skipped: int = 0
    api_time: deque[float] = field(default_factory=lambda: deque(maxlen=5000))
    """s each API call spent on the loop (a decision: its begin and finish, not the check)."""
    decision_time: deque[float] = field(default_factory=lambda: deque(maxlen=5000))
    """s each decision's check took on the worker."""
    decisions_busy: int = 0
    """Decisions refused because :data:`DECISIONS_QUEUED` were already waiting."""
    snapshot_answers: int = 0
    """``drones()`` calls answered on Zenoh's thread from the newest stream snapshot."""
    clock_ticks: int = 0
    clock_backwards: int = 0
    """Lockstep clock ticks older than the last one (a restarted SITL), ignored."""

    def p99(self, xs: deque[float]) -> float:
        return float(np.percentile(np.asarray(xs), 99)) if xs else float("nan")


class _BusOutbox:
    """The model's effects on the bus."""

    def __init__(self, svc: StationService) -> None:
        self.svc = svc

    def send_command(self, drone: int, seq: int, command: c.Command) -> None:
        svc = self.svc
        stamp = svc.wall_ns()
        data = c.encode(command, src=0, seq=seq, stamp_ns=stamp)
        svc.bus.publish(keys.command_key(svc.team, drone), data, reliable=True)
        if rec := svc.recordings.rec:
            rec.command(drone, stamp, seq, command)

    def emit(self, event: api.StationEvent) -> None:
        events_log.log(_LEVEL[event.severity], "[%s] %s: %s", event.source, event.code, event.text)
        self.svc._publish_json(api.Stream.EVENTS, event, reliable=True)
        if rec := self.svc.recordings.rec:
            rec.station_event(self.svc.wall_ns(), event)

    def decision(self, decision: api.Decision) -> None:
        self.svc._publish_json(api.Stream.DECISIONS, decision, reliable=True)
        self.svc._status_dirty = True
        if rec := self.svc.recordings.rec:
            rec.decision(self.svc.wall_ns(), decision)

    def transition(self, step: Step, ev: Ev) -> None:
        if rec := self.svc.recordings.rec:
            rec.transition(self.svc.wall_ns(), step.previous, step.state, ev, step.cause)

    def mission(self, mission: Mission) -> None:
        self.svc.recordings.start(mission)

    def preflight(self, report: api.PreflightReport) -> None:
        svc = self.svc
        m = svc.model.mission if svc.model is not None else None
        rec = svc.recordings.preflight(m) if m is not None else svc.recordings.rec
        if rec:
            rec.preflight(svc.wall_ns(), report)


def _name_os_thread(name: str) -> None:
    """Name the calling thread as ``top -H`` and ``/proc/<pid>/task/*/comm`` show it (Linux's
    PR_SET_NAME, 15 bytes); elsewhere nothing."""
    with contextlib.suppress(Exception):
        import ctypes
        import sys

        if sys.platform.startswith("linux"):
            ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)


class _WorkerRunner:
    """The model's :class:`~groundstation.station.model.JobRunner`: the service's worker."""

    def __init__(self, svc: StationService) -> None:
        self.svc = svc

    def submit(self, job: DecisionJob, done: Any) -> None:
        self.svc._compute(job, done)


class StationService:
    """``await StationService(cfg, mission).run(stop)``."""

    def __init__(
        self,
        cfg: ServiceConfig,
        mission: Mission | str | Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.cfg = cfg
        self.team = cfg.station.team
        keys.team_wildcard(self.team, keys.Kind.POSE)  # validates the team name
        self.clock = self._sim_clock if cfg.lockstep else clock
        self.wall_ns = self._sim_ns if cfg.lockstep else wall_ns
        """The bus stamps' clock: CLOCK_REALTIME, or in lockstep simulated time (ns)."""
        self._real_wall_ns = wall_ns
        self._sim_t = 0.0
        self._next_tick = 0.0
        self._first_clock: asyncio.Event | None = None
        self._ack_stamper = c.Stamper(0, wall_ns)
        self.recordings = Recordings(
            cfg.record_dir,
            self.team,
            self.wall_ns,
            lambda why: self._to_loop(self._recorder_failed, why),
            date_ns=wall_ns,
        )
        if isinstance(mission, (str, Path)):
            p = Path(mission)
            mission = accept_mission(p.read_text(encoding="utf-8"), str(p))
        self._mission = mission
        self.stats = ServiceStats()
        self.bus: AsyncBus = None  # type: ignore[assignment]
        self.model: StationModel = None  # type: ignore[assignment]
        self.api: StationApi = None  # type: ignore[assignment]
        self._sp_stampers: dict[int, c.Stamper] = {}
        self._stream_pubs: dict[str, Callable[[bytes], None]] = {}
        self._relay: PoseRelay | None = None
        self._relay_health: list[tuple[int, api.MocapHealth]] = []
        self._relay_seen = -math.inf
        """Clock time of the relay process's newest health report (``mocap="relay"``)."""
        self._status_dirty = True
        self._queryable = None
        self._drones_snapshot: tuple[float, bytes] | None = None
        """(when, the encoded ``drones()`` reply) from the drones stream's last tick."""
        self._mocap_source = None
        self._mocap_thread: Any = None
        self._ids: frozenset[int] = frozenset()
        self._last_state = None
        self._decisions: ThreadPoolExecutor | None = None
        self._computing = 0
        """Decisions submitted to the worker and not finished yet."""
        self._held_clock: float | None = None
        """Lockstep: the newest clock tick, held while a decision is computed."""
        self.ready = asyncio.Event()

    # --- publishing -----------------------------------------------------------------------------

    def _publish_json(self, stream: api.Stream, body: Any, reliable: bool = False) -> None:
        if self.bus is not None:
            self.bus.publish(
                api.stream_key(self.team, stream),
                body.model_dump_json().encode(),
                reliable=reliable,
            )

    def _put_stream(self, key: str, data: bytes) -> None:
        """A pose or setpoint: DROP at DATA priority, batched by Zenoh (reliable in lockstep,
        express with ``express_streams``). Each key is put from one thread only (poses from the
        mocap thread, setpoints from the loop)."""
        self._stream_sender(key)(data)

    def _stream_sender(self, key: str) -> Callable[[bytes], None]:
        """What :meth:`_put_stream` calls for ``key`` (cached: one declared publisher a key)."""
        send = self._stream_pubs.get(key)
        if send is None:
            reliable = self.cfg.lockstep
            send = self.bus.stream_sender(key, reliable=reliable, express=self.cfg.express_streams)
            self._stream_pubs[key] = send
        return send

    def _publish_setpoints(self, now: float) -> None:
        out = self.model.setpoints(now)
        if out is None:
            return
        t, ref = out
        for k, i in enumerate(self.model.ids):
            st = self._sp_stampers.setdefault(i, c.Stamper(0, self.wall_ns))
            sp = c.Setpoint(
                tuple(map(float, ref.pos[k])),
                tuple(map(float, ref.vel[k])),
                tuple(map(float, ref.acc[k])),
                float(ref.yaw[k]),
                float(t),
            )  # type: ignore[arg-type]
            try:
                data = st.encode(sp)
            except c.CodecError as e:
                log.error("setpoint for drone %d not sent: %s", i, e)
                continue
            self._put_stream(keys.setpoint_key(self.team, i), data)
            if rec := self.recordings.rec:
                rec.setpoint(i, self.wall_ns(), sp)

    # --- lockstep clock ---------------------------------------------------------------------------

    def _sim_clock(self) -> float:
        return self._sim_t

    def _sim_ns(self) -> int:
        return round(self._sim_t * 1e9)

    def _on_clock_sample(self, key: str, data: bytes) -> None:
        """Zenoh's thread: a tick of the simulation's clock."""
        try:
            _, body = c.decode(data, c.SimTime)
        except c.CodecError as e:
            name = type(e).__name__
            self.stats.malformed[name] = self.stats.malformed.get(name, 0) + 1
            return
        assert isinstance(body, c.SimTime)
        t = body.t_ns * 1e-9
        if t < self._sim_t:
            self.stats.clock_backwards += 1
            return
        self._sim_t = t  # one float: the mocap thread reads it as its clock
        self._to_loop(self._on_clock, t)

    def _on_clock(self, t: float) -> None:
        """The loop: run the setpoint ticks due up to simulated time ``t``, then acknowledge it
        (held while a decision is computed: :meth:`_release_clock` runs it)."""
        self.stats.clock_ticks += 1
        if self._computing:
            self._held_clock = t if self._held_clock is None else max(self._held_clock, t)
            return
        if self.model is None:
            if self._first_clock is not None:
                self._first_clock.set()
            return
        period = 1.0 / SETPOINT_HZ
        while self._next_tick <= t + 1e-9:
            self._tick(self._next_tick)
            self._next_tick += period
            if self._computing:  # the tick began a scheduled apply: the rest waits for it
                self._held_clock = t
                return
        mission_ns = max(round(self.model.mission_time(t) * 1e9), 0)
        ack = self._ack_stamper.encode(c.SimTime(round(t * 1e9), mission_ns))
        self.bus.publish(keys.sim_ack_key(self.team), ack, reliable=True)

    def _release_clock(self) -> None:
        if self._computing == 0 and self._held_clock is not None:
            t, self._held_clock = self._held_clock, None
            self.stats.clock_ticks -= 1  # counted once, when it arrived
            self._on_clock(t)

    async def _await_first_clock(self) -> None:
        """Lockstep: subscribe to the simulation's clock and wait for its first tick."""
        self._first_clock = asyncio.Event()
        self.bus.subscribe_thread(keys.sim_clock_key(self.team), self._on_clock_sample)
        log.warning(
            "lockstep: waiting for the simulation clock on %s", keys.sim_clock_key(self.team)
        )
        await self._first_clock.wait()
        self._next_tick = self._sim_t

    # --- bus input ------------------------------------------------------------------------------

    def _decode(self, key: str, data: bytes, expect: type) -> tuple[int, c.Header, Any] | None:
        try:
            drone = keys.parse_drone_key(key).drone
            h, body = c.decode(data, expect)
        except (c.CodecError, keys.BusKeyError) as e:
            name = type(e).__name__
            self.stats.malformed[name] = self.stats.malformed.get(name, 0) + 1
            return None
        return drone, h, body

    def _on_telemetry(self, key: str, data: bytes) -> None:
        if got := self._decode(key, data, c.Telemetry):
            self.model.on_telemetry(got[0], got[2], self.clock())
            if rec := self.recordings.rec:
                rec.telemetry(got[0], self.wall_ns(), got[2])

    def _on_observer(self, key: str, data: bytes) -> None:
        if got := self._decode(key, data, c.Observer):
            self.model.on_observer(got[0], got[2], self.clock())
            if rec := self.recordings.rec:
                rec.observer(got[0], self.wall_ns(), got[2])

    def _on_event(self, key: str, data: bytes) -> None:
        if got := self._decode(key, data, c.Event):
            self.model.on_event(got[0], got[2], self.clock())
            if rec := self.recordings.rec:
                rec.drone_event(got[0], self.wall_ns(), got[2])

    def _on_ack(self, key: str, data: bytes) -> None:
        if got := self._decode(key, data, c.Ack):
            self.model.on_ack(got[0], got[2], self.clock())
            self._status_dirty = True
            if rec := self.recordings.rec:
                rec.ack(got[0], self.wall_ns(), got[2])

    def _recorder_failed(self, why: str) -> None:
        """The loop: the recording stopped (a write error); the station flies on."""
        self.model.emit(3, "recorder", f"flight recording stopped: {why}", self.clock())

    # --- API ------------------------------------------------------------------------------------

    def _on_query(self, query: Any) -> None:
        """Zenoh's thread: hand the query to the loop, which answers it and drops it; or, for
        ``drones()``, answer at once with the drones stream's newest snapshot (at most
        :data:`SNAPSHOT_MAX_AGE` old, its ``t`` says when): 30 drones' statuses and the
        payload estimate are built at the stream's 10 Hz, not once per caller."""
        key = str(query.key_expr)
        payload = query.payload.to_bytes() if query.payload is not None else b""
        verb = key.rsplit("/", 1)[-1]
        snap = self._drones_snapshot
        if verb == api.Verb.DRONES.value and snap is not None and payload in _PLAIN_EMPTY:
            t0 = time.perf_counter()
            if 0.0 <= self.clock() - snap[0] <= SNAPSHOT_MAX_AGE:
                try:
                    query.reply(key, snap[1])
                finally:
                    query.drop()
                self.stats.snapshot_answers += 1
                dt = time.perf_counter() - t0
                self.stats.api_time.append(dt)
                if rec := self.recordings.rec:
                    rec.api(self.wall_ns(), verb, payload, snap[1], dt)
                return
        try:
            if verb in StationApi.SLOW:
                asyncio.run_coroutine_threadsafe(self._answer_slow(query, key, payload), self._loop)
            elif verb in StationApi.DECISIONS:
                self._loop.call_soon_threadsafe(self._answer_decision, query, key, payload)
            else:
                self._loop.call_soon_threadsafe(self._answer, query, key, payload)
        except RuntimeError:  # loop closed
            query.drop()

    async def _answer_slow(self, query: Any, key: str, payload: bytes) -> None:
        """Missions are parsed and checked on a worker thread first (the loop keeps relaying
        poses and streaming setpoints), then the request runs on the loop as any other."""
        await asyncio.to_thread(self.api.prepare, key.rsplit("/", 1)[-1], payload)
        self._answer(query, key, payload)

    def _answer_decision(self, query: Any, key: str, payload: bytes) -> None:
        """The loop: the decision's checks of the state and its snapshot, the planner on the
        worker, then the verdict finished and answered on the loop."""
        t0 = time.perf_counter()
        verb = key.rsplit("/", 1)[-1]
        try:
            if self._computing >= DECISIONS_QUEUED:
                self.stats.decisions_busy += 1
                rep = api.error(
                    "busy",
                    f"{verb}: {self._computing} decisions are being checked; ask again",
                )
                got: bytes | PendingDecision = rep.model_dump_json().encode()
            else:
                got = self.api.begin(verb, payload)
        except Exception:
            log.exception("cannot answer %s", key)
            query.drop()
            return
        if isinstance(got, bytes):
            self._reply(query, key, got, t0, payload)
            return
        self.stats.api_time.append(time.perf_counter() - t0)

        def done(job: DecisionJob, now: float) -> None:
            t1 = time.perf_counter()
            try:
                data = self.api.finish(got)
            except Exception:
                log.exception("cannot answer %s", key)
                query.drop()
                return
            self._reply(query, key, data, t1, payload)

        self._compute(got.job, done)

    def _compute(self, job: DecisionJob, done: Any) -> None:
        """The loop: ``job.run()`` on the decisions' worker thread, then ``done(job, now)`` on
        the loop (in lockstep the clock is held meanwhile)."""
        if self._decisions is None:
            self._decisions = ThreadPoolExecutor(
                1,
                thread_name_prefix="decisions",
                initializer=_name_os_thread,
                initargs=("gs-decisions",),
            )
        self._computing += 1
        fut = self._loop.run_in_executor(self._decisions, job.run)

        def finished(_: Any) -> None:
            self._computing -= 1
            self.stats.decision_time.append(job.elapsed)
            try:
                done(job, self.clock())
            finally:
                self._status_dirty = True
                self._release_clock()

        fut.add_done_callback(finished)

    def _reply(self, query: Any, key: str, data: bytes, t0: float, request: bytes = b"") -> None:
        try:
            query.reply(key, data)
        except Exception:
            log.exception("cannot answer %s", key)
        finally:
            query.drop()
        dt = time.perf_counter() - t0
        self.stats.api_time.append(dt)
        self._status_dirty = True
        if rec := self.recordings.rec:
            rec.api(self.wall_ns(), key.rsplit("/", 1)[-1], request, data, dt)

    def _answer(self, query: Any, key: str, payload: bytes) -> None:
        t0 = time.perf_counter()
        verb = key.rsplit("/", 1)[-1]
        reply = b""
        try:
            reply = self.api.handle(verb, payload)
            query.reply(key, reply)
            ids = frozenset(self.model.ids)  # a new mission may have other drones
            if ids != self._ids:
                self._ids, self._drones_snapshot = ids, None
        except Exception:
            log.exception("cannot answer %s", key)
        finally:
            query.drop()
        dt = time.perf_counter() - t0
        self.stats.api_time.append(dt)
        self._status_dirty = True
        if rec := self.recordings.rec:
            rec.api(self.wall_ns(), verb, payload, reply, dt)

    # --- mocap ----------------------------------------------------------------------------------

    def _make_mocap(self) -> Any:
        spec = self.cfg.mocap
        if spec == "none":
            return None
        if spec == "relay":
            from groundstation.mocap.ingest import RelayFrameSource

            self.bus.subscribe_thread(keys.mocap_health_key(self.team), self._on_relay_report)
            return RelayFrameSource(self.bus, team=self.team, clock=self.clock)
        if spec == "bus":
            from groundstation.mocap.ingest import BusPoseSource

            return BusPoseSource(self.bus, team=self.team, clock=self.clock)
        kind, _, port = spec.partition(":")
        if kind != "natnet":
            raise ValueError(f"mocap source {spec!r}: expected natnet[:PORT], relay, bus or none")
        from groundstation.mocap.ingest import NatNetSource

        data_port = int(port or 1511)
        server = self.cfg.mocap_server
        return NatNetSource(
            host=self.cfg.mocap_host,
            port=data_port,
            multicast=self.cfg.mocap_multicast,
            axis=self.cfg.mocap_axis,  # type: ignore[arg-type]
            server=server,
            clock=self.clock,
        )

    @property
    def _mocap_map(self) -> MocapMap:
        """Bus poses name their drone in the key; NatNet bodies go through the configured map."""
        return BUS_MAP if self.cfg.mocap in ("bus", "relay") else self.cfg.mocap_map

    def _pose_relay(self) -> PoseRelay:
        """The pose path (the mocap thread's): health per drone; the poses put on the bus unless
        they are on it already (``bus``, ``relay``)."""
        if self._relay is None:
            self._relay = PoseRelay(
                self.team,
                self._ids,
                self._stream_sender,
                mocap_map=self._mocap_map,
                health=HealthConfig(rate_hz=self.cfg.mocap_rate_hz, max_speed=self.cfg.max_speed),
                relay=self.cfg.mocap not in ("bus", "relay", "none"),
                lockstep=self.cfg.lockstep,
                clock=self.clock,
                stats=self.stats.relay,
                on_relayed=self._record_relayed,
            )
        return self._relay

    def _record_relayed(self, drone: int, s: Any, stamp_ns: int, seq: int) -> None:
        """The mocap thread: a pose received and put for its companion."""
        if rec := self.recordings.rec:
            rec.pose_relayed(drone, self.wall_ns(), s.pos, s.quat, stamp_ns, seq)

    def _on_samples(self, samples: list) -> None:
        """The mocap thread: one frame's samples. Each accepted drone pose is relayed at once
        (the pose path never waits for the station's loop); the bookkeeping goes to the loop.
        Poses from the relay process were checked there: they are booked as they come."""
        now = self.clock()
        if self.cfg.mocap == "relay":
            mmap, ids = BUS_MAP, self._ids
            book = []
            payload = None
            for s in samples:
                if mmap.is_payload(s.body_id, s.name):
                    payload = s.pos
                elif (d := mmap.drone_of(s.body_id, s.name)) in ids:
                    book.append((d, s))
        else:
            book, payload = self._pose_relay().process(samples, now, self.wall_ns())
        if rec := self.recordings.rec:
            wall = self.wall_ns()
            if self.cfg.mocap == "relay" or not self._relay.relay:  # not relayed here: as received
                for d, s in book:
                    rec.pose_in(d, wall, s.pos, s.quat)
            if payload is not None:
                rec.payload_pose(wall, payload)
        self._to_loop(self._book, book, payload, now)

    def _book(self, book: list[tuple[int, Any]], payload: Any, now: float) -> None:
        """The loop: the frame's poses into the model."""
        for drone, s in book:
            self.model.on_mocap_pose(drone, s.pos, s.quat, s.valid, now)
        if payload is not None:
            self.model.on_payload_pose(payload, now)

    def _on_relay_report(self, key: str, data: bytes) -> None:
        """Zenoh's thread: the relay process's health of every body."""
        try:
            rep = api.MocapReport.model_validate_json(data)
        except ValueError:
            self.stats.malformed["MocapReport"] = self.stats.malformed.get("MocapReport", 0) + 1
            return
        self.stats.relay_reports += 1
        self._relay_health = [(b.id, b.health) for b in rep.bodies if b.id in self._ids]
        self._relay_seen = self.clock()

    def _check_health(self) -> None:
        """The mocap thread, ~10 Hz: time-based health transitions, then the states to the loop.
        With the relay process, its newest report, or LOST for every drone when it is silent."""
        now = self.clock()
        if self.cfg.mocap == "relay":
            age = now - self._relay_seen
            if age > RELAY_SILENT:
                why = "no report yet" if math.isinf(age) else f"silent for {age:.1f} s"
                lost = api.MocapHealth(state="LOST", reason=f"mocap relay {why}")
                out = [(d, lost) for d in self._ids]
            else:
                out = list(self._relay_health)
        else:
            out = self._pose_relay().check(now)
        self._to_loop(self._book_health, out, now)

    def _book_health(self, out: list[tuple[int, api.MocapHealth]], now: float) -> None:
        for drone, health in out:
            self.model.on_mocap_health(drone, health, now)

    def _to_loop(self, fn: Any, *args: Any) -> None:
        with contextlib.suppress(RuntimeError):  # the loop closed: shutting down
            self._loop.call_soon_threadsafe(fn, *args)

    async def _mocap_main(self, source: Any, started: Any, stop: Any) -> None:
        """The mocap thread's own loop: the source, and the health checks."""
        try:
            await source.start(self._on_samples)
        except BaseException as e:
            started.set_exception(e)
            return
        started.set_result(None)
        while not stop.is_set():
            self._check_health()
            await asyncio.sleep(1.0 / DRONES_HZ)
        source.close()

    async def _start_mocap(self) -> None:
        """Run the mocap source on a thread of its own (its own event loop)."""
        source = self._make_mocap()
        if source is None:
            return
        import concurrent.futures
        import threading

        started: concurrent.futures.Future = concurrent.futures.Future()
        self._mocap_stop = threading.Event()

        def main() -> None:
            _name_os_thread("gs-mocap")
            asyncio.run(self._mocap_main(source, started, self._mocap_stop))

        self._mocap_thread = threading.Thread(target=main, name="mocap", daemon=True)
        self._mocap_thread.start()
        await asyncio.wrap_future(started)
        self._mocap_source = source

    def _stop_mocap(self) -> None:
        if self._mocap_thread is not None:
            self._mocap_stop.set()
            self._mocap_thread.join(2.0)

    # --- loops ----------------------------------------------------------------------------------

    def _tick(self, now: float) -> None:
        """One 50 Hz tick: the model's timers and sequences, then the setpoints."""
        self.model.tick(now)
        self._publish_setpoints(now)
        self.stats.setpoint_ticks += 1
        if self.model.machine.state in (api.TeamState.LANDED, api.TeamState.ABORTED):
            self.recordings.flight_ended(now)
        else:
            self.recordings.flying()
        if self.model.machine.state is not self._last_state:
            self._last_state = self.model.machine.state
            self._status_dirty = True

    async def _control_loop(self, stop: asyncio.Event) -> None:
        """Tick and stream setpoints at 50 Hz on absolute deadlines (late ticks skipped); in
        lockstep the simulation's clock ticks instead (:meth:`_on_clock`)."""
        if self.cfg.lockstep:
            await stop.wait()
            return
        period = 1.0 / SETPOINT_HZ
        t0 = self.clock()
        k = 0
        st = self.stats
        while not stop.is_set():
            now = self.clock()
            st.setpoint_late_max = max(st.setpoint_late_max, now - (t0 + k * period))
            self._tick(now)
            k += 1
            behind = int((self.clock() - t0) / period) - k
            if behind > 0:
                st.setpoint_skipped += behind
                k += behind
            await asyncio.sleep(max(0.0, t0 + k * period - self.clock()))

    async def _stream_loop(self, stop: asyncio.Event) -> None:
        period = 1.0 / POSES_HZ
        n = 0
        while not stop.is_set():
            now = self.clock()
            frame = self._pose_frame(now)
            self._publish_json(api.Stream.POSES, frame)
            if rec := self.recordings.rec:
                rec.write("/station/poses", self.wall_ns(), frame)
            if n % round(POSES_HZ / DRONES_HZ) == 0:
                states = self.model.drone_states(now)
                self._publish_json(api.Stream.DRONES, states)
                self._drones_snapshot = (now, api.ok(states).model_dump_json().encode())
                if rec := self.recordings.rec:
                    rec.scene(self.wall_ns(), self._scene(states))
                    rec.write("/station/drones", self.wall_ns(), states)
            if self._status_dirty or n % round(POSES_HZ / STATUS_HZ) == 0:
                self._status_dirty = False
                status = self.model.status(now)
                self._publish_json(api.Stream.STATUS, status)
                if rec := self.recordings.rec:
                    rec.status(self.wall_ns(), status)
            n += 1
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), period)

    def _scene(self, states: api.DroneStates) -> SceneFrame:
        """The recording's 3D view: each drone at its mocap pose (else its FC's), the payload
        as tracked (else the observers' estimate)."""
        pos, quats = {}, {}
        for i in self.model.ids:
            r = self.model.registry[i]
            if r.mocap_pos is not None:
                pos[i] = tuple(r.mocap_pos)
                if r.mocap_quat is not None:
                    quats[i] = tuple(r.mocap_quat)
            elif r.telemetry is not None:
                pos[i] = tuple(r.telemetry.pos)
        pay = self.model.payload_pos
        if pay is None and states.payload_estimate is not None:
            pay = states.payload_estimate.pos
        return SceneFrame(pos, None if pay is None else tuple(pay), quats)

    def _pose_frame(self, now: float) -> api.PoseFrame:
        drones = []
        for i in self.model.ids:
            r = self.model.registry[i]
            if r.mocap_pos is not None:
                drones.append(
                    api.BodyPose(id=i, pos=r.mocap_pos, quat=r.mocap_quat, valid=r.mocap_valid)
                )
        pay = self.model.payload_pos
        return api.PoseFrame(
            t=self.model.mission_time(now),
            drones=drones,
            payload=None if pay is None else api.BodyPose(id=0, pos=pay),
        )

    # --- life cycle -----------------------------------------------------------------------------

    def open(self) -> None:
        """Join the bus, build the model, declare the API and subscriptions (in the loop)."""
        self._loop = asyncio.get_running_loop()
        if self.bus is None:
            self.bus = AsyncBus.open(self.cfg.bus)
        self.model = StationModel(
            self.cfg.station,
            _BusOutbox(self),
            self.clock(),
            self._mission,
            wall=lambda: self._real_wall_ns() * 1e-9,
        )
        self.api = StationApi(self.model, self.clock)
        self.model.runner = _WorkerRunner(self)
        self._ids = frozenset(self.model.ids)
        t = self.team
        for kind, fn in (
            (keys.Kind.TELEMETRY, self._on_telemetry),
            (keys.Kind.OBSERVER, self._on_observer),
            (keys.Kind.EVENT, self._on_event),
            (keys.Kind.ACK, self._on_ack),
        ):
            self.bus.subscribe_callback(keys.team_wildcard(t, kind), fn)
        self._queryable = self.bus.session.declare_queryable(api.api_wildcard(t), self._on_query)

    async def run(self, stop: asyncio.Event) -> None:
        """Serve until ``stop`` is set."""
        import sys

        switch = sys.getswitchinterval()
        if self.cfg.switch_interval is not None:
            sys.setswitchinterval(self.cfg.switch_interval)
        try:
            await self._run(stop)
        finally:
            sys.setswitchinterval(switch)

    async def _run(self, stop: asyncio.Event) -> None:
        if self.cfg.lockstep:
            self._loop = asyncio.get_running_loop()
            self.bus = AsyncBus.open(self.cfg.bus)
            waiting = asyncio.create_task(self._await_first_clock())
            await asyncio.wait(
                {waiting, asyncio.create_task(stop.wait())}, return_when=asyncio.FIRST_COMPLETED
            )
            if not waiting.done():
                waiting.cancel()
                self.bus.close()
                return
        self.open()
        try:
            await self._start_mocap()
            self.model.emit(
                6,
                "started",
                f"station for team {self.team} up (epoch "
                f"{self.model.epoch}, mocap {self.cfg.mocap})",
                self.clock(),
            )
            self.ready.set()
            await asyncio.gather(self._control_loop(stop), self._stream_loop(stop))
        finally:
            self._stop_mocap()
            if self._queryable is not None:
                self._queryable.undeclare()
            if self._decisions is not None:
                self._decisions.shutdown(wait=False, cancel_futures=True)
            self._stream_pubs.clear()
            self.bus.close()
            await asyncio.to_thread(self.recordings.close_all)
