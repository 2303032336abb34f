"""The companion process's I/O shell: Zenoh bus ↔ pure core ↔ MAVLink (UDP) flight controller.

Threads: the asyncio loop owns the bus (Zenoh callbacks are bridged in with
``call_soon_threadsafe``), telemetry, heartbeats, commands and the flight controller's low-rate
messages. One real-time thread owns the flight controller's UDP socket for receiving and runs the
force loop (:meth:`Companion._rt_run`); everything is sent on that one connected socket. Shared
state is a few references swapped atomically plus one lock around the supervisor and the MAVLink
encoder.

Loop timing (event-driven, paced at 400 Hz):

- The real-time thread blocks in ``select`` on the socket until a datagram arrives or the next
  fallback deadline passes (no polling, µs timeouts). It parses what arrived (pymavlink, filtered by
  source system); LOCAL_POSITION_NED, ATTITUDE and HIGHRES_IMU are handled on the thread (plain
  floats), anything else is handed to the asyncio loop.
- A control input is complete when a position sample (LOCAL_POSITION_NED) and an attitude sample
  (ATTITUDE) have both arrived since the last one, in either order. The force step runs at once on
  it and SET_ATTITUDE_TARGET goes out (state → target in well under 1 ms), so the loop's cadence is
  the flight controller's 400 Hz stream and its clock (the samples carry time_boot_ms; the observer
  integrates the FC's own intervals).
- Pacing: the :class:`~groundstation.companion.scheduler.RateScheduler` is re-anchored at every
  event step (``sync``): its next deadline is one period later. An input completing sooner than
  ``MIN_EVENT_GAP`` periods after the last event step waits until then (a stream faster than
  400 Hz is not followed; a burst of late samples gives one step on the newest). If no complete
  input has come by the deadline plus ``FALLBACK_GRACE`` periods (stream slower than 400 Hz, an
  ATTITUDE missing, a late sample) the step runs anyway on the latest state,
  as a clock-driven loop would, and the following fallback ticks keep absolute deadlines
  t_k = t_0 + k·T (drift-free) until the stream is back.
- **Lockstep** (``lockstep=True``, with ``groundstation sitl --lockstep``): the companion's clock
  is its flight controller's time_boot (the latest state's), so setpoint staleness, hold and land
  timers run on simulated time; the force loop steps exactly once per complete input and never on
  a deadline (the SITL waits for that step's SET_ATTITUDE_TARGET, which carries the state's
  time_boot_ms, before it simulates on).

Commands (arm, disarm, mode, take-off, land) are relayed by the companion from the bus to its flight
controller as COMMAND_LONG, and answered on the bus with the flight controller's COMMAND_ACK.
Commands are idempotent per (sender, seq), so the station may retry until it has the ack:

- A new command passes the command filter (malformed, stale > 2 s, future-stamped, replayed and
  reordered ones are dropped; a sender restart is accepted and starts a new ledger) and is
  recorded in a ledger of the last ``CMD_LEDGER`` commands with its answer.
- A repeat is the recorded message byte for byte (answered at any age), or the same sender, seq
  and body re-stamped: fresh, and stamped within ``CMD_RETRY_WINDOW_NS`` (10 s) of the first
  copy. (So a station restarted within 10 s whose seq and command equal one of the previous
  station's gets that command's recorded answer, not a second run.)
  Answered: the recorded ack is published again. Still waiting for the flight controller: the
  COMMAND_LONG is sent again (``confirmation`` counts the copies), but only while no other
  command has been relayed since, so a retry never reorders commands at the flight controller.
  Never executed twice (START_CONTROL does not reset the controller again, for one). A copy
  reaches the flight controller only if no ACK came back. There a repeated ARM is ACCEPTED and
  changes nothing; a repeated TAKEOFF while airborne changes nothing but is answered FAILED
  ("can't takeoff again", ArduCopter and the SITL alike: a TAKEOFF FAILED after retries is to
  be read against the telemetry); a repeated DO_SET_MODE is a no-op in ArduCopter but re-enters
  the mode in the SITL (GUIDED: holds where it is, ending a take-off climb; LAND: restarts).
- COMMAND_ACK carries no sequence number, so relayed commands wait in a FIFO per MAVLink
  command id with one in flight at a time (SET_MODE and LAND are both DO_SET_MODE; the
  companion's own failsafe LAND joins the same queue): an ACK answers the head of its queue.
- No COMMAND_ACK within ``CMD_ACK_TIMEOUT`` (1.5 s, copies included) → the companion answers
  MAV_RESULT_FAILED itself and says so in an event: the outcome is unknown (look at the
  telemetry); the next command of that id goes out. An ACK arriving later still would be taken
  for that next command's (a flight controller silent for 1.5 s is down or far behind).

Commands, acks and events go on the bus reliably (``AsyncBus.publish(reliable=True)``); poses,
telemetry and the observer estimates as best-effort streams.

MAVLink 2 signing (``signing_key``, ``groundstation companion --signing-key FILE``; the flight
controller has the same key, e.g. ``groundstation sitl --signing-keys DIR``): everything sent to
the flight controller is signed (link id ``SIGNING_LINK_ID``, the timestamp kept on the wall
clock), the 400 Hz SET_ATTITUDE_TARGET included (``_mavfast`` signs as pymavlink does), and sent
while the encoder's lock is held, so frames leave both threads in timestamp order (one overtaken
by a later one would be refused as a replay: timestamps must increase per stream), and only
frames from it that a :class:`~groundstation.secure.signing.Verifier` accepts are used: correctly
signed with a timestamp after the last of their stream (RADIO_STATUS/RADIO unsigned, as
ArduPilot). Refused frames are counted (``Counters.fc_unauthenticated``, by reason in
``signing_stats``) and reported in an event at most every ``SIGNING_REPORT`` s; with a wrong key
the flight-controller link never comes up.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import select
import socket
import threading
import time
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from groundstation.bus import codec as c
from groundstation.bus import keys
from groundstation.bus.filter import SequenceFilter
from groundstation.bus.session import AsyncBus, BusConfig, member_config
from groundstation.bus.udp import roomy_receive_buffer
from groundstation.companion._mavfast import decode_hot, fields_of, pack_set_attitude_target
from groundstation.companion.control import (
    TYPE_MASK_IGNORE_RATES,
    FcState,
    ForceLoop,
    acc_from_highres_imu_f,
    attitude_from_mavlink_f,
)
from groundstation.companion.guard import refusal
from groundstation.companion.scheduler import Decimator, PeriodStats, RateScheduler
from groundstation.companion.starvation import StarvationLimits, StarvationWatch
from groundstation.companion.supervisor import Limits, SetpointSupervisor
from groundstation.core.control.gains import PaperGains
from groundstation.core.frames import GRAVITY, enu_to_ned, euler_enu_to_ned, quat_to_euler
from groundstation.core.vehicle import DroneParams

log = logging.getLogger("groundstation.companion")

MODE_GUIDED = 4
MODE_LAND = 9
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5

CMD_ACK_TIMEOUT = 1.5
"""s the flight controller has to ACK a relayed command before the companion answers FAILED."""
CMD_LEDGER = 64
"""Commands remembered with their answers (repeats of older ones are dropped by the filter)."""
CMD_QUEUE_MAX = 8
"""Relayed commands waiting per MAVLink command id; more are answered TEMPORARILY_REJECTED."""
CMD_RETRY_WINDOW_NS = 10_000_000_000
"""A re-stamped copy (same sender, seq and body) is a retry if stamped within 10 s of the first."""
CMD_RESEND_GAP = 0.1
"""s between two copies of one COMMAND_LONG, however fast the station retries."""
RELIABLE_KINDS = frozenset({keys.Kind.EVENT, keys.Kind.ACK})
LAND_RETRY = 2.0
"""s between the companion's own LAND requests until the flight controller is in LAND."""
SIGNING_LINK_ID = 1
"""The link id in our signatures (any; with our system and component it names our stream)."""
SIGNING_REPORT = 5.0
"""s between two events reporting frames refused by signing."""

FALLBACK_GRACE = 0.5
"""Periods past the deadline the loop waits for a complete input before stepping on the latest."""
MIN_EVENT_GAP = 0.75
_ZERO3 = (0.0, 0.0, 0.0)
"""Periods an event step must be after the previous step (inputs faster than this wait)."""
_NOT_REFUSED = ("ok", "accepted_unsigned")


@dataclass
class CompanionConfig:
    drone_id: int
    fc_host: str = "127.0.0.1"
    fc_port: int = 14551
    team: str = "team1"
    bus: BusConfig = field(default_factory=member_config)
    drone: DroneParams = field(default_factory=DroneParams)
    gains: PaperGains = field(default_factory=PaperGains)
    stale_after: float = 0.5
    land_after: float = 5.0
    pose_rate_hz: float = 50.0
    telemetry_rate_hz: float = 20.0
    state_rate_hz: float = 400.0
    """Rate asked of the flight controller for LOCAL_POSITION_NED, ATTITUDE and HIGHRES_IMU."""
    fc_timeout: float = 1.0
    ext_nav: str = "vision"
    """'vision' (VISION_POSITION_ESTIMATE) or 'mocap' (ATT_POS_MOCAP)."""
    mav_sysid: int | None = None
    mav_compid: int = 191
    """We speak as a component of the drone's own system (sysid = ``drone_id`` unless set) with
    MAV_COMP_ID_ONBOARD_COMPUTER (191), as companion computers do. Not as SYSID_MYGCS (255):
    ArduPilot counts any heartbeat from SYSID_MYGCS as the ground station's, so a companion
    speaking as 255 would mask the flight controller's GCS failsafe."""
    spin: float = 0.0
    lockstep: bool = False
    """Simulated time from the flight controller's time_boot, one step per input (docstring)."""
    wait_after: float | None = 5.0
    """s after a control start with no setpoint before the drone lands (None: never)."""
    limits: Limits | None = None
    """The mission's geofence and speed limit: setpoints beyond them are refused."""
    descent_rate: float = 0.3
    """m/s of the payload-lowering descent when the station is lost."""
    signing_key: bytes | None = None
    """The vehicle's 32-byte MAVLink 2 signing key (None: nothing signed or checked)."""
    max_pose_age: float | None = 0.04
    """s: in real time a pose older than this at arrival (wall clock − its measurement stamp) is
    dropped, not forwarded: the flight controller fuses every sample as VISO_DELAY_MS old, so a
    late one pulls its estimate back (under CPU load a backlog of poses once did, and the force
    observer read the estimate's lag as load). None: no limit; not applied in lockstep."""
    starvation: StarvationLimits = field(default_factory=StarvationLimits)
    """When the force loop counts as starved (not judged in lockstep: time is simulated)."""


@dataclass
class Counters:
    fc_rx: int = 0
    fc_wrong_sys: int = 0
    fc_bad: int = 0
    fc_unauthenticated: int = 0
    """Frames from the flight controller refused by signing (by reason: ``signing_stats``)."""
    fc_restarts: int = 0
    targets_sent: int = 0
    poses_forwarded: int = 0
    pose_age: deque[float] = field(default_factory=lambda: deque(maxlen=4000))
    """Real time: each forwarded pose's age (wall clock − its measurement stamp), s."""
    poses_stale: int = 0
    """Real time: poses dropped as older than ``max_pose_age``."""
    latency: deque[float] = field(default_factory=lambda: deque(maxlen=4000))
    """State arrival (the datagram that opened the input) → SET_ATTITUDE_TARGET sent, s."""
    steps_event: int = 0
    """Force steps run on a completed input."""
    steps_fallback: int = 0
    """Force steps run on the deadline (no complete input in time)."""
    cmd_repeats: int = 0
    """Repeated commands answered from the ledger (or re-sent while pending), not re-executed."""
    cmd_resent: int = 0
    """COMMAND_LONG copies sent again for a repeat of a command still waiting for its ACK."""
    cmd_timeouts: int = 0
    """Relayed commands the flight controller never ACKed (answered FAILED)."""
    cmd_conflicts: int = 0
    cmd_refused: Counter[str] = field(default_factory=Counter)
    """Commands refused for their parameters, by reason (companion.guard)."""
    """Commands dropped because their (sender, seq) was recorded with another body."""


@dataclass
class _Relay:
    """A COMMAND_LONG waiting for its COMMAND_ACK; ``key`` None: the companion's own."""

    key: tuple[int, int] | None
    code: c.CommandCode | None
    mav_cmd: int
    params: tuple[float, ...]
    sent: int = 0
    order: int = 0
    """Relay number of the first copy (the companion's relays are numbered 1, 2, ...)."""
    t_sent: float = 0.0
    deadline: float = float("inf")


@dataclass
class _Recorded:
    """A command in the ledger: its message, and its answer once known (or its relay)."""

    data: bytes
    cmd: c.Command
    stamp_ns: int
    ack: c.Ack | None = None
    relay: _Relay | None = None


class Companion:
    """One drone's companion. ``await run(stop)``; everything else is internal."""

    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.id = cfg.drone_id
        self.counters = Counters()
        self.supervisor = SetpointSupervisor(
            cfg.stale_after,
            cfg.land_after,
            wait_after=cfg.wait_after,
            limits=cfg.limits,
            descent_rate=cfg.descent_rate,
            cable_length=cfg.drone.cable_length,
        )
        self._mg = cfg.drone.mass * GRAVITY
        self._land_sent = -1e9
        self.force = ForceLoop(cfg.drone, cfg.gains)
        self.loop_stats = PeriodStats(1.0 / cfg.gains.force_rate_hz)
        self.starve = StarvationWatch(cfg.gains.force_rate_hz, cfg.starvation)
        self.pose_decimator = Decimator(cfg.pose_rate_hz)
        ns = self.clock_ns
        self.sp_filter = SequenceFilter(max_age=cfg.stale_after, clock_ns=ns)
        self.pose_filter = SequenceFilter(max_age=0.3, clock_ns=ns)
        self.cmd_filter = SequenceFilter(max_age=2.0, clock_ns=ns)
        self._lock = threading.Lock()
        sysid = cfg.drone_id if cfg.mav_sysid is None else cfg.mav_sysid
        self._mav = mavlink.MAVLink(None, sysid, cfg.mav_compid)
        self._mav.robust_parsing = True
        self._parser = mavlink.MAVLink(None, sysid, cfg.mav_compid)
        self._parser.robust_parsing = True
        self._verifier: Any = None
        """The flight controller's frames' checker when signing (module docstring)."""
        self._advance: Any = None
        self._signing_reported = (0, -1e9)
        if cfg.signing_key is not None:
            from groundstation.secure.signing import Verifier, advance, setup_signing

            setup_signing(self._mav, cfg.signing_key, SIGNING_LINK_ID)
            self._verifier = Verifier(cfg.signing_key)
            self._advance = advance
        self._sock: socket.socket | None = None
        self._stampers = {k: c.Stamper(self.id, ns) for k in keys.Kind}
        self.state: FcState | None = None
        self._att: tuple[Any, Any] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._acc: Any = (0.0, 0.0, 0.0)
        self._pos_vel: tuple[Any, Any] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._pos_rx = 0.0
        self._pos_tb = -1
        self._pos_pending = False
        self._att_fresh = False
        self._restart_pending = False
        self._link_pending = False
        self._rt_handlers = {
            "LOCAL_POSITION_NED": self._rt_LOCAL_POSITION_NED,
            "ATTITUDE": self._rt_ATTITUDE,
            "HIGHRES_IMU": self._rt_HIGHRES_IMU,
        }
        self.fc_last_rx: float | None = None
        self.fc_link_up = False
        self.fc_time_boot = -1.0
        self.custom_mode = -1
        self.armed = False
        self.battery_v = -1.0
        self.battery_pct = -1
        self.controlling = False
        self._pending: dict[int, deque[_Relay]] = {}
        """Relayed commands by MAVLink command id, the head in flight (module docstring)."""
        self._ledger: OrderedDict[tuple[int, int], _Recorded] = OrderedDict()
        self._relays = 0
        self._last_target: Any = None
        self._last_state_used: FcState | None = None
        self._sup_state = self.supervisor.state
        self._loop: asyncio.AbstractEventLoop | None = None
        self.bus: AsyncBus | None = None
        self.sched = None

    def clock(self) -> float:
        """The companion's time for its timers: monotonic, or in lockstep the flight
        controller's time_boot of the latest state (s)."""
        return max(self.fc_time_boot, 0.0) if self.cfg.lockstep else time.monotonic()

    def clock_ns(self) -> int:
        """The bus stamps' clock: CLOCK_REALTIME, or in lockstep simulated time (ns)."""
        return round(max(self.fc_time_boot, 0.0) * 1e9) if self.cfg.lockstep else time.time_ns()

    # --- outgoing ---------------------------------------------------------------------------

    def _send_mav(self, msg: Any) -> None:
        sock = self._sock
        if sock is None:
            return
        mav = self._mav
        with self._lock:
            if self._advance is not None:  # signing: the timestamp on the clock, and sent in
                self._advance(mav)  # its order (a later one sent first makes this a replay)
                data = msg.pack(mav)
                mav.seq = (mav.seq + 1) % 256
                with contextlib.suppress(OSError):
                    sock.send(data)
                return
            data = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256  # as MAVLink.send does: the FC counts gaps as losses
        with contextlib.suppress(OSError):
            sock.send(data)

    def _publish(self, kind: keys.Kind, body: c.Body) -> None:
        if self.bus is None:
            return
        try:
            data = self._stampers[kind].encode(body)
        except c.CodecError as exc:
            log.warning("not published (%s): %s", kind, exc)
            return
        self.bus.publish(
            keys.drone_key(self.cfg.team, self.id, kind), data, reliable=kind in RELIABLE_KINDS
        )

    def event(self, code: c.EventCode, text: str = "", severity: int = 6) -> None:
        log.info("event %s %s", code.name, text)
        self._publish(keys.Kind.EVENT, c.Event(severity, code, text))

    def _command_long(self, command: int, *params: float, confirmation: int = 0) -> None:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self._send_mav(self._mav.command_long_encode(self.id, 1, command, confirmation, *p))

    def _set_mode(self, mode: int) -> None:
        """The companion's own mode change, queued with the station's (its ACK is absorbed)."""
        self._relay(_Relay(None, None, mavlink.MAV_CMD_DO_SET_MODE, (1.0, float(mode))))

    def _request_streams(self) -> None:
        us = int(1e6 / self.cfg.state_rate_hz)
        for msg_id, interval in (
            (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, us),
            (mavlink.MAVLINK_MSG_ID_ATTITUDE, us),
            (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, us),
            (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 500_000),
            (mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 1_000_000),
        ):
            self._command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), float(interval))

    def _heartbeat(self) -> None:
        self._send_mav(
            self._mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
        )

    # --- flight-controller input ------------------------------------------------------------

    def _on_fc_datagram(self, data: bytes, now: float) -> bool:
        """Real-time thread: one datagram received at ``now``; True if it completed an input."""
        verifier = self._verifier
        hot = decode_hot(data, verifier is not None)
        if hot is not None:  # the common case: one 400 Hz state message (CRC checked)
            if verifier is not None and verifier.check(data) is not None:
                self.counters.fc_unauthenticated += 1
                return False
            name, sysid, _, values = hot
            if sysid != self.id:
                self.counters.fc_wrong_sys += 1
                return False
            self.counters.fc_rx += 1
            self.fc_last_rx = now
            if not self.fc_link_up and not self._link_pending:
                self._link_pending = True
                self._to_loop(self._on_link_up)
            return self._rt_handlers[name](values, now)
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some corrupt frames even when robust
            self.counters.fc_bad += 1
            return False
        ready = False
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA":
                self.counters.fc_bad += 1
                continue
            if verifier is not None and verifier.check(m.get_msgbuf()) is not None:
                self.counters.fc_unauthenticated += 1
                continue
            if m.get_srcSystem() != self.id:
                self.counters.fc_wrong_sys += 1
                continue
            self.counters.fc_rx += 1
            self.fc_last_rx = now
            if not self.fc_link_up and not self._link_pending:
                self._link_pending = True
                self._to_loop(self._on_link_up)
            rt = self._rt_handlers.get(t)
            if rt is not None:
                ready = rt(fields_of(m), now) or ready
                continue
            handler = getattr(self, f"_fc_{t}", None)
            if handler is not None:
                self._to_loop(handler, m, now)
        return ready

    def _to_loop(self, fn: Any, *args: Any) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # loop closed: shutting down
                loop.call_soon_threadsafe(fn, *args)

    def _on_link_up(self) -> None:
        self._link_pending = False
        if not self.fc_link_up:
            self.fc_link_up = True
            self.event(c.EventCode.FC_LINK_UP, f"flight controller {self.id} link up")
            self._request_streams()

    def _on_fc_restart(self) -> None:
        self.counters.fc_restarts += 1
        self.event(c.EventCode.FC_LINK_UP, "flight controller restarted", 4)
        self._stop_control("flight controller restarted")
        self._request_streams()
        self._restart_pending = False

    def _fc_HEARTBEAT(self, m: Any, now: float) -> None:
        if m.get_srcComponent() != 1:
            return
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if m.custom_mode != self.custom_mode:
            old, self.custom_mode = self.custom_mode, m.custom_mode
            self.event(c.EventCode.MODE_CHANGED, f"mode {old} -> {m.custom_mode}")
            if self.controlling and m.custom_mode != MODE_GUIDED:
                self._stop_control("flight controller left GUIDED")
        if armed != self.armed:
            self.armed = armed
            self.event(c.EventCode.ARMED_CHANGED, "armed" if armed else "disarmed")
            if not armed and self.controlling:
                self._stop_control("disarmed")

    # real-time thread: the control input (plain floats; values in _mavfast.FIELDS order)

    def _rt_ATTITUDE(self, v: tuple, now: float) -> bool:
        self._att = attitude_from_mavlink_f(*v)
        if self._pos_pending:  # the position sample came first: this completes the input
            self._pos_pending = False
            self._build_state()
            return True
        self._att_fresh = True
        return False

    def _rt_HIGHRES_IMU(self, v: tuple, now: float) -> bool:
        self._acc = acc_from_highres_imu_f(v[0], v[1], v[2], self._att[0])
        return False

    def _rt_LOCAL_POSITION_NED(self, v: tuple, now: float) -> bool:
        tb, x, y, z, vx, vy, vz = v
        t_fc = tb / 1000.0
        if t_fc + 1.0 < self.fc_time_boot and not self._restart_pending:
            self._restart_pending = True  # no force step until the loop has stopped control
            self._to_loop(self._on_fc_restart)
        self.fc_time_boot = t_fc
        self._pos_vel = ((y, x, -z), (vy, vx, -vz))
        self._pos_rx, self._pos_tb = now, tb
        self._build_state()  # with the latest attitude, in case none follows
        if self._att_fresh:  # the attitude sample came first: complete
            self._att_fresh = False
            self._pos_pending = False
            return True
        self._pos_pending = True
        return False

    def _build_state(self) -> None:
        (pos, vel), (euler, omega) = self._pos_vel, self._att
        self.state = FcState(
            pos, vel, euler, omega, self._acc, self._pos_tb / 1000.0, self._pos_rx, self._pos_tb
        )

    def _fc_SYS_STATUS(self, m: Any, now: float) -> None:
        if m.voltage_battery != 65535:
            self.battery_v = m.voltage_battery / 1000.0
        self.battery_pct = int(m.battery_remaining)

    def _fc_BATTERY_STATUS(self, m: Any, now: float) -> None:
        self.battery_pct = int(m.battery_remaining)

    def _fc_STATUSTEXT(self, m: Any, now: float) -> None:
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("utf-8", "replace")
        self._publish(
            keys.Kind.EVENT,
            c.Event(
                min(int(m.severity), 7),
                c.EventCode.STATUSTEXT,
                text.rstrip("\0"),
                c.EventSource.FLIGHT_CONTROLLER,
            ),
        )

    def _fc_COMMAND_ACK(self, m: Any, now: float) -> None:
        q = self._pending.get(m.command)
        if not q or int(m.result) == MAV_RESULT_IN_PROGRESS:
            return
        r = q.popleft()
        if r.key is not None and r.code is not None:
            self._answer(r.key, c.Ack(r.key[1], r.code, int(m.result)))
        self._next_relay(m.command)

    # --- bus input ----------------------------------------------------------------------------

    def _on_setpoint(self, key: str, data: bytes) -> None:
        restarts = self.sp_filter.stats.restarts
        got = self.sp_filter.feed(data, c.Setpoint)
        if got is None:
            return
        with self._lock:
            if self.sp_filter.stats.restarts != restarts:  # the station restarted: its mission
                self.supervisor.new_epoch()  # time begins again
            self.supervisor.offer(got[1], self.clock())  # type: ignore[arg-type]
        if self.sp_filter.stats.restarts != restarts:
            self.event(
                c.EventCode.STATUSTEXT,
                f"setpoint sender restarted: epoch {self.supervisor.epochs}",
                5,
            )

    def _on_pose(self, key: str, data: bytes) -> None:
        got = self.pose_filter.feed(data, c.Pose)
        if got is None:
            return
        h, pose = got
        # lockstep: decimate on the measurement's (simulated) time, so which frames pass does not
        # depend on when they arrive
        age = 0.0
        if self.cfg.lockstep:
            t = h.stamp_ns * 1e-9
        else:
            t = time.monotonic()
            age = time.time_ns() * 1e-9 - h.stamp_ns * 1e-9
            if self.cfg.max_pose_age is not None and age > self.cfg.max_pose_age:
                self.counters.poses_stale += 1  # before the decimator: a fresh one may follow
                return
        if not self.pose_decimator.offer(t):
            return
        assert isinstance(pose, c.Pose)
        p = enu_to_ned(pose.pos)
        eta_ned = euler_enu_to_ned(quat_to_euler(pose.quat))
        usec = h.stamp_ns // 1000
        if self.cfg.ext_nav == "mocap":
            from groundstation.core.frames import euler_to_quat

            q = euler_to_quat(eta_ned)
            msg = self._mav.att_pos_mocap_encode(usec, [float(v) for v in q], *map(float, p))
        else:
            msg = self._mav.vision_position_estimate_encode(
                usec, *map(float, p), *map(float, eta_ned)
            )
        self._send_mav(msg)
        self.counters.poses_forwarded += 1
        if not self.cfg.lockstep:
            self.counters.pose_age.append(age)

    def _on_command(self, key: str, data: bytes) -> None:
        try:
            h, cmd = c.decode(data, c.Command)
        except c.CodecError as exc:
            self.cmd_filter.stats.dropped[f"malformed:{type(exc).__name__}"] += 1
            return
        assert isinstance(cmd, c.Command)
        k = (h.src, h.seq)
        rec = self._ledger.get(k)
        if rec is not None and data == rec.data:  # a copy: answered whatever its age
            self._repeat(rec)
            return
        if (
            rec is not None
            and cmd == rec.cmd
            and 0 <= h.stamp_ns - rec.stamp_ns <= CMD_RETRY_WINDOW_NS
        ):  # re-stamped: a copy if fresh
            if self.cmd_filter.fresh(h):
                self._repeat(rec)
            return
        restarts = self.cmd_filter.stats.restarts
        if not self.cmd_filter.accept(h):
            return
        if self.cmd_filter.stats.restarts != restarts:
            self._new_command_epoch()
        elif rec is not None:  # same (sender, seq) as a recorded command, another body
            self.counters.cmd_conflicts += 1
            return
        self._execute(k, data, cmd, h.stamp_ns)

    def _execute(self, k: tuple[int, int], data: bytes, cmd: c.Command, stamp_ns: int) -> None:
        """Run a new command once; its answer is recorded in the ledger and published."""
        self._ledger[k] = rec = _Recorded(data, cmd, stamp_ns)
        while len(self._ledger) > CMD_LEDGER:
            self._ledger.popitem(last=False)
        code = cmd.code
        why = refusal(cmd, self.cfg.limits)
        if why is not None:  # a command that asks what no station may: never relayed
            self.counters.cmd_refused[why] += 1
            self.event(
                c.EventCode.STATUSTEXT,
                f"refused {code.name} ({why}: p1={cmd.p1:g}, p2={cmd.p2:g})",
                3,
            )
            self._answer(k, c.Ack(k[1], code, MAV_RESULT_DENIED))
            return
        relay = {
            c.CommandCode.ARM: (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)),
            # p2 = 21196 (the station's emergency stop): disarm even in flight, motors off
            c.CommandCode.DISARM: (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, cmd.p2)),
            c.CommandCode.SET_MODE: (mavlink.MAV_CMD_DO_SET_MODE, (1.0, cmd.p1)),
            c.CommandCode.TAKEOFF: (mavlink.MAV_CMD_NAV_TAKEOFF, (0.0,) * 6 + (cmd.p1,)),
            c.CommandCode.LAND: (mavlink.MAV_CMD_DO_SET_MODE, (1.0, float(MODE_LAND))),
        }
        if code in relay:
            mav_cmd, params = relay[code]
            if len(self._pending.get(mav_cmd, ())) >= CMD_QUEUE_MAX:
                self._answer(k, c.Ack(k[1], code, MAV_RESULT_TEMPORARILY_REJECTED))
                return
            if code is c.CommandCode.LAND:
                self._stop_control("land commanded", send_hold=False)
            rec.relay = _Relay(k, code, mav_cmd, params)
            self._relay(rec.relay)
            return
        result = MAV_RESULT_ACCEPTED
        if code is c.CommandCode.START_CONTROL:
            result = self._start_control()
        elif code is c.CommandCode.STOP_CONTROL:
            self._stop_control("stop commanded")
        elif code is c.CommandCode.HOLD:
            with self._lock:
                self.supervisor.hold(self.clock())
        elif code is c.CommandCode.DESCEND:
            with self._lock:
                ok = self.controlling and self.supervisor.descend(self.clock())
            result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        self._answer(k, c.Ack(k[1], code, result))

    def _repeat(self, rec: _Recorded) -> None:
        """A recorded command again: its ack again, or (still pending) its COMMAND_LONG again."""
        self.counters.cmd_repeats += 1
        if rec.ack is not None:
            self._publish(keys.Kind.ACK, rec.ack)
            return
        r = rec.relay
        now = time.monotonic()
        if (
            r is not None
            and r.sent > 0
            and r.order == self._relays  # nothing relayed since: re-sending cannot reorder
            and now - r.t_sent >= CMD_RESEND_GAP
        ):
            self.counters.cmd_resent += 1
            self._send_relay(r, now)

    def _answer(self, k: tuple[int, int], ack: c.Ack) -> None:
        rec = self._ledger.get(k)
        if rec is not None:
            rec.ack, rec.relay = ack, None
        self._publish(keys.Kind.ACK, ack)

    def _new_command_epoch(self) -> None:
        """The station restarted: its sequence numbers mean new commands now. Relays still in
        flight keep their place (their ACKs must be absorbed) but are answered to nobody."""
        self._ledger.clear()
        for q in self._pending.values():
            for r in q:
                r.key = None

    def _relay(self, r: _Relay) -> None:
        q = self._pending.setdefault(r.mav_cmd, deque())
        q.append(r)
        if len(q) == 1:
            self._send_relay(r, time.monotonic())

    def _send_relay(self, r: _Relay, now: float) -> None:
        if r.sent == 0:
            self._relays += 1
            r.order, r.deadline = self._relays, now + CMD_ACK_TIMEOUT
        self._command_long(r.mav_cmd, *r.params, confirmation=min(r.sent, 255))
        r.sent += 1
        r.t_sent = now

    def _next_relay(self, mav_cmd: int) -> None:
        q = self._pending.get(mav_cmd)
        if q:
            self._send_relay(q[0], time.monotonic())
        else:
            self._pending.pop(mav_cmd, None)

    def _expire_commands(self, now: float) -> None:
        """Answer FAILED for relayed commands whose COMMAND_ACK is overdue (module docstring)."""
        for mav_cmd, q in list(self._pending.items()):
            if not q or now <= q[0].deadline:
                continue
            r = q.popleft()
            self.counters.cmd_timeouts += 1
            what = "own command" if r.key is None or r.code is None else f"{r.code.name} {r.key}"
            self.event(
                c.EventCode.STATUSTEXT,
                f"{what}: no COMMAND_ACK {mav_cmd} from the flight controller in "
                f"{CMD_ACK_TIMEOUT:g} s ({r.sent} sent): answered FAILED",
                4,
            )
            if r.key is not None and r.code is not None:
                self._answer(r.key, c.Ack(r.key[1], r.code, MAV_RESULT_FAILED))
            self._next_relay(mav_cmd)

    # --- control ------------------------------------------------------------------------------

    def _start_control(self) -> int:
        st = self.state
        if st is None or not self.fc_link_up:
            self.event(c.EventCode.STATUSTEXT, "start control refused: no state", 4)
            return MAV_RESULT_DENIED
        with self._lock:
            self.supervisor.start(self.clock())
            self.force.reset(st)
            self._sup_state = self.supervisor.state
        self.controlling = True
        return MAV_RESULT_ACCEPTED

    def _stop_control(self, why: str, send_hold: bool = True) -> None:
        if not self.controlling:
            return
        self.controlling = False
        with self._lock:  # nothing left to supervise (its own landing keeps its LAND retries)
            if self.supervisor.state is not c.SupervisorState.LAND:
                self.supervisor.reset()
        self.event(c.EventCode.STATUSTEXT, f"control stopped: {why}", 4)
        st = self.state
        # lockstep: always, so the flight controller leaves the attitude stream at once (the SITL
        # waits for an answer to every state while a companion flies its vehicle)
        if (send_hold or self.cfg.lockstep) and st is not None and self.fc_link_up:
            p = enu_to_ned(st.pos)
            mask = 0b0000_1101_1111_1000  # position only, ignore yaw rate
            self._send_mav(
                self._mav.set_position_target_local_ned_encode(
                    0, self.id, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, *map(float, p),
                    0, 0, 0, 0, 0, 0, 0, 0,
                )
            )  # fmt: skip

    def _rt_run(self, stop: threading.Event) -> None:
        """The real-time thread: flight-controller receive and the force loop, until ``stop``.

        Event-driven with the 400 Hz deadline as pacing and fallback (module docstring)."""
        if self.cfg.lockstep:
            self._rt_run_lockstep(stop)
            return
        sock = self._sock
        assert sock is not None
        clock = time.monotonic
        rate = self.cfg.gains.force_rate_hz
        sched = RateScheduler(rate, clock())
        self.sched = sched
        grace = FALLBACK_GRACE * sched.period
        min_gap = MIN_EVENT_GAP * sched.period
        spin = self.cfg.spin
        recv, rlist, wait_readable = sock.recv, [sock], select.select
        on_datagram, step, counters = self._on_fc_datagram, self._control_step, self.counters
        last = last_event = sched.t0
        ready = False  # a complete input not yet stepped on
        while not stop.is_set():
            due = last_event + min_gap if ready else sched.next_deadline + grace
            wait = due - clock()
            if wait > spin:
                wait_readable(rlist, (), (), wait - spin)
            # one datagram per wake-up (select again costs less than a failing recv)
            try:
                data = recv(65536)
            except (BlockingIOError, InterruptedError):
                data = None
            except OSError:  # ICMP port unreachable: the flight controller is down
                data = None
            if data is not None and on_datagram(data, clock()):
                ready = True
            now = clock()
            if ready and now - last_event >= min_gap:
                ready = False
                last_event = now
                sched.sync(now)
                counters.steps_event += 1
            elif now >= sched.next_deadline + grace:
                sched.tick(now)
                counters.steps_fallback += 1
            else:
                continue
            step(now, now - last)
            last = now

    def _rt_run_lockstep(self, stop: threading.Event) -> None:
        """Lockstep: one force step per complete input, at once; no deadlines, no fallback."""
        sock = self._sock
        assert sock is not None
        self.sched = RateScheduler(self.cfg.gains.force_rate_hz, time.monotonic())
        recv, rlist, wait_readable = sock.recv, [sock], select.select
        last = time.monotonic()
        while not stop.is_set():
            wait_readable(rlist, (), (), 0.05)
            try:
                data = recv(65536)
            except OSError:  # nothing there, or ICMP port unreachable: the SITL is down
                continue
            now = time.monotonic()
            if self._on_fc_datagram(data, now):
                self.counters.steps_event += 1
                self._control_step(now, now - last)
                last = now

    def _control_step(self, now: float, dt: float) -> None:
        """400 Hz, on the real-time thread (``now``: monotonic)."""
        self.loop_stats.add(now)
        t = self.clock() if self.cfg.lockstep else now
        with self._lock:
            ref = self.supervisor.reference(t)
            sup = self.supervisor.state
        if sup is not self._sup_state:
            self._sup_state = sup
            self._to_loop(self._on_supervisor_change, sup)
        st = self.state
        if (
            not self.controlling
            or ref is None
            or st is None
            or now - st.t_rx > 0.1
            or self._restart_pending
        ):
            return
        tgt = self.force.step(st, ref.pos, ref.vel, ref.acc, ref.yaw)
        self._last_target = tgt
        self.starve.step(now, now - st.t_rx)
        d = self.force.D_hat[0]
        with self._lock:  # the cable's pull (eq. 11: D = −m g e3 + tension + drag)
            self.supervisor.cable(t, (float(d[0]), float(d[1]), float(d[2]) + self._mg))
        tb = (st.time_boot_ms if st.time_boot_ms >= 0 else int(st.t_fc * 1000)) & 0xFFFFFFFF
        mav, sock = self._mav, self._sock
        with self._lock:
            if self._advance is not None:
                self._advance(mav)  # signing: the timestamp on the clock
            data = pack_set_attitude_target(
                mav, tb, self.id, 1, TYPE_MASK_IGNORE_RATES, tgt.q_ned, _ZERO3, tgt.thrust_norm
            )
            if data is None:  # no fastcrc: pymavlink frames it (signed when signing)
                data = mav.set_attitude_target_encode(
                    tb, self.id, 1, TYPE_MASK_IGNORE_RATES, tgt.q_ned, 0.0, 0.0, 0.0,
                    tgt.thrust_norm,
                ).pack(mav)  # fmt: skip
            mav.seq = (mav.seq + 1) % 256
            if self._advance is not None and sock is not None:  # signing: in timestamp order
                with contextlib.suppress(OSError):
                    sock.send(data)
                sock = None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.send(data)
        self.counters.targets_sent += 1
        if st is not self._last_state_used:
            self._last_state_used = st
            self.counters.latency.append(time.monotonic() - st.t_rx)

    def _on_supervisor_change(self, sup: c.SupervisorState) -> None:
        if sup is c.SupervisorState.HOLD:
            self.event(c.EventCode.SETPOINT_STALE, "setpoints stale: holding position", 4)
        elif sup is c.SupervisorState.TRACKING:
            self.event(c.EventCode.SETPOINT_RESUMED, "setpoints resumed")
        elif sup is c.SupervisorState.DESCEND:
            self.event(
                c.EventCode.LANDING,
                f"setpoints lost: lowering the payload at {self.cfg.descent_rate:g} m/s",
                3,
            )
        elif sup is c.SupervisorState.CLEAR:
            self.event(c.EventCode.LANDING, "payload down: moving clear of it to land", 4)
        elif sup is c.SupervisorState.LAND:
            self.event(c.EventCode.LANDING, "landing on its own", 3)
            self._stop_control("landing", send_hold=False)
            self._land_on_own()

    def _land_on_own(self) -> None:
        """LAND mode, relayed (its ACK absorbed); :meth:`_periodic` repeats it until the flight
        controller is in LAND or disarmed."""
        self._land_sent = time.monotonic()
        self._set_mode(MODE_LAND)

    # --- periodic -----------------------------------------------------------------------------

    def telemetry(self) -> c.Telemetry:
        now = time.monotonic()
        t = self.clock()
        st = self.state
        z3 = (0.0, 0.0, 0.0)
        with self._lock:
            ref = self.supervisor.reference(t)
            sup = self.supervisor.state
            sp_age = self.supervisor.age(t)
        tgt = self._last_target
        flags = (
            (c.TEL_ARMED if self.armed else 0)
            | (c.TEL_FC_LINK if self.fc_link_up else 0)
            | (c.TEL_STATE_FRESH if st is not None and now - st.t_rx < 0.1 else 0)
            | (c.TEL_CONTROLLING if self.controlling else 0)
            | (c.TEL_STARVED if self.starve.starved else 0)
        )
        sched = self.sched
        return c.Telemetry(
            pos=tuple(map(float, st.pos)) if st else z3,
            vel=tuple(map(float, st.vel)) if st else z3,
            euler=tuple(map(float, st.euler)) if st else z3,
            d_hat=tuple(map(float, self.force.D_hat[0])),
            ref_pos=ref.pos if ref else z3,
            thrust=tgt.thrust if tgt else 0.0,
            thrust_norm=tgt.thrust_norm if tgt else 0.0,
            loop_hz=self.loop_stats.rate_hz(),
            loop_err_p99_us=self.loop_stats.err_p99_us(),
            battery_v=self.battery_v,
            setpoint_age=sp_age,
            fc_age=-1.0 if self.fc_last_rx is None else now - self.fc_last_rx,
            overruns=sched.overruns if sched else 0,
            custom_mode=max(self.custom_mode, 0),
            flags=flags,
            supervisor=sup,
            battery_pct=max(min(self.battery_pct, 100), -1),
        )  # type: ignore[arg-type]

    async def _periodic(self, stop: asyncio.Event) -> None:
        period = 1.0 / self.cfg.telemetry_rate_hz
        next_hb = 0.0
        while not stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                self._heartbeat()
                if not self.fc_link_up:
                    self._request_streams()
            if self.fc_link_up and (
                self.fc_last_rx is None or now - self.fc_last_rx > self.cfg.fc_timeout
            ):
                self.fc_link_up = False
                self._stop_control("flight-controller link lost", send_hold=False)
                self.event(c.EventCode.FC_LINK_LOST, f"no data from flight controller {self.id}", 2)
            self._expire_commands(now)
            self._report_signing(now)
            said = self.starve.check(now, self.controlling and not self.cfg.lockstep)
            if said is not None:
                self.event(
                    c.EventCode.STARVED,
                    f"companion {self.id} {said}",
                    3 if self.starve.starved else 5,
                )
            if (
                self.supervisor.state is c.SupervisorState.LAND
                and self.armed
                and self.custom_mode != MODE_LAND
                and now - self._land_sent > LAND_RETRY
                and not self._pending.get(mavlink.MAV_CMD_DO_SET_MODE)
            ):
                self.event(c.EventCode.LANDING, "still not in LAND: asking again", 4)
                self._land_on_own()
            self._publish(keys.Kind.TELEMETRY, self.telemetry())
            self._publish(
                keys.Kind.OBSERVER,
                c.Observer(tuple(map(float, self.force.D_hat[0])), w3=self.cfg.gains.W3),  # type: ignore[arg-type]
            )
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), period)

    @property
    def signing_stats(self) -> Any:
        """The flight controller's frames checked, by outcome (None without signing)."""
        return None if self._verifier is None else self._verifier.stats

    def _report_signing(self, now: float) -> None:
        """An event when frames from the flight controller were refused since the last one."""
        st = self.signing_stats
        if st is None or st.refused == self._signing_reported[0]:
            return
        if now - self._signing_reported[1] < SIGNING_REPORT:
            return
        self._signing_reported = (st.refused, now)
        why = ", ".join(f"{k} {n}" for k, n in st.as_dict().items() if n and k not in _NOT_REFUSED)
        self.event(
            c.EventCode.STATUSTEXT,
            f"MAVLink signing: {st.refused} frames from the flight controller refused ({why})",
            4,
        )

    def _age_text(self) -> str:
        ages = sorted(self.counters.pose_age)
        if not ages:
            return ""
        q = [1e3 * ages[min(int(f * len(ages)), len(ages) - 1)] for f in (0.5, 0.99)]
        return f" (age at forwarding p50 {q[0]:.1f} ms, p99 {q[1]:.1f}, max {1e3 * ages[-1]:.1f})"

    def summary(self) -> str:
        """One line of closing figures: what came in, what was refused and why, what went out."""
        k = self.counters

        def drops(f: SequenceFilter) -> str:
            d = f.stats.dropped
            return ", ".join(f"{n} {r}" for r, n in sorted(d.items())) or "none refused"

        return (
            f"companion {self.id} stopped: poses {self.pose_filter.stats.accepted} in "
            f"({drops(self.pose_filter)}), {k.poses_stale} too old, "
            f"{self.pose_decimator.dropped} decimated, "
            f"{k.poses_forwarded} forwarded{self._age_text()}; setpoints "
            f"{self.sp_filter.stats.accepted} in "
            f"({drops(self.sp_filter)}); {k.targets_sent} attitude targets "
            f"({k.steps_fallback} on the deadline); commands: {k.cmd_repeats} repeats, "
            f"{k.cmd_timeouts} never acked by the flight controller"
            + (
                f", refused {', '.join(f'{n} {r}' for r, n in sorted(k.cmd_refused.items()))}"
                if k.cmd_refused
                else ""
            )
        )

    async def run(self, stop: asyncio.Event) -> None:
        """Run until ``stop`` is set."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        roomy_receive_buffer(sock)
        sock.bind(
            ("0.0.0.0" if self.cfg.fc_host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0)
        )
        sock.connect((self.cfg.fc_host, self.cfg.fc_port))
        self._sock = sock
        self.bus = AsyncBus.open(self.cfg.bus)
        t, i = self.cfg.team, self.id
        self.bus.subscribe_callback(keys.setpoint_key(t, i), self._on_setpoint)
        self.bus.subscribe_callback(keys.pose_key(t, i), self._on_pose)
        self.bus.subscribe_callback(keys.command_key(t, i), self._on_command)
        self.event(c.EventCode.STARTED, f"companion {i} of team {t} started")
        rt_stop = threading.Event()
        thread = threading.Thread(
            target=self._rt_run, args=(rt_stop,), name=f"force-loop-{i}", daemon=True
        )
        thread.start()
        try:
            await self._periodic(stop)
        finally:
            rt_stop.set()
            await asyncio.to_thread(thread.join, 2.0)
            self.event(c.EventCode.STOPPED, f"companion {i} stopped")
            await asyncio.sleep(0.05)
            self._sock = None
            sock.close()
            self.bus.close()
            self.bus = None
