"""A pure emulation of an ArduPilot Copter flight controller, where this project touches it.

No sockets, no clock: :meth:`FlightController.handle` takes one decoded MAVLink message from link
``link`` at time ``now``, :meth:`FlightController.tick` advances modes, failsafes and streams to
``now``; both return :class:`Outgoing` messages. What the vehicle should fly is
:attr:`FlightController.sp` (a :class:`Setpoint`), which the vectorised control bank reads.
Navigation is a row of a shared :class:`~groundstation.sitl.estimator.NavBank`.

Frames: everything inside is world ENU / body FLU; MAVLink's NED / FRD only at this boundary.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from groundstation.core.frames import GRAVITY
from groundstation.sitl.codec import MAVLink_message, mavlink
from groundstation.sitl.estimator import NavBank
from groundstation.sitl.params import ParamStore

# --- Copter custom modes -------------------------------------------------------------------------
STABILIZE, ALT_HOLD, GUIDED, LOITER, LAND, BRAKE, GUIDED_NOGPS = 0, 2, 4, 5, 9, 17, 20
MODE_NAMES = {
    STABILIZE: "STABILIZE",
    ALT_HOLD: "ALT_HOLD",
    GUIDED: "GUIDED",
    LOITER: "LOITER",
    LAND: "LAND",
    BRAKE: "BRAKE",
    GUIDED_NOGPS: "GUIDED_NOGPS",
}
POSITION_MODES = {GUIDED, LOITER, BRAKE}
"""Modes that need a position estimate (ArduPilot's ``requires_GPS``)."""
ARMABLE_MODES = {STABILIZE, ALT_HOLD, GUIDED, LOITER, GUIDED_NOGPS}

NAV_TIMEOUT = 0.3
"""s: external navigation older than this is stale: position untrusted (land detection, arming);
the estimate runs on the IMU alone."""
EKF_CHECK_TIME = 1.0
"""s of stale navigation before the EKF failsafe, as ArduPilot's ekf_check (10 iterations at
10 Hz of bad variances, EKF_CHECK_ITERATIONS_MAX): a short gap in the vision stream is flown
through on the IMU, not landed on."""
MAX_NAV = 1e4
"""m, m/s: the largest external navigation position or velocity taken (as position targets)."""
MAX_STAMPED_DELAY = 0.3
"""s: an older stamped vision sample is refused (the estimator keeps 0.32 s of history)."""
LAND_DETECT_TIME = 1.0
FORCE_ARM_MAGIC = 21196.0
M = mavlink

# --- what the vehicle flies ----------------------------------------------------------------------
SP_OFF, SP_POS, SP_ATT, SP_ATT_CLIMB = 0, 1, 2, 3


@dataclass
class Setpoint:
    """The control target of one vehicle (world ENU, SI units).

    SP_OFF: motors stopped. SP_POS: position/velocity/acceleration reference for the force loop.
    SP_ATT: attitude ``euler`` with collective ``thrust`` (N). SP_ATT_CLIMB: attitude with a
    vertical-speed target ``climb`` (m/s) for the altitude loop.
    """

    kind: int = SP_OFF
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    euler: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thrust: float = 0.0
    climb: float = 0.0


@dataclass
class Outgoing:
    """A message for link ``link`` (``None``: every link)."""

    link: int | None
    msg: MAVLink_message


@dataclass
class VehicleSpec:
    """What the flight controller knows of its airframe."""

    mass: float = 0.8
    f_max: float = 20.0


@dataclass
class Counters:
    rx: int = 0
    bad_frames: int = 0
    truncated: int = 0
    wrong_target: int = 0
    refused: int = 0
    """Out-of-range or non-finite values, unsupported masks and frames."""
    unhandled: int = 0
    vision_failed: int = 0
    """External navigation samples dropped by the injected fault SIM_VICON_FAIL."""
    unauthenticated: int = 0
    """Frames refused by MAVLink signing (counted by the runner; by reason in its verifier)."""
    peers_refused: int = 0
    """Datagrams from newcomers the runner's peer table did not admit."""


# Streamable messages and REQUEST_DATA_STREAM groups
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_HIGHRES_IMU,),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: (
        M.MAVLINK_MSG_ID_ATTITUDE_TARGET,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    ),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_BATTERY_STATUS),
}

SR_GROUPS = {
    M.MAV_DATA_STREAM_RAW_SENSORS: "RAW_SENS",
    M.MAV_DATA_STREAM_EXTENDED_STATUS: "EXT_STAT",
    M.MAV_DATA_STREAM_RAW_CONTROLLER: "RAW_CTRL",
    M.MAV_DATA_STREAM_POSITION: "POSITION",
    M.MAV_DATA_STREAM_EXTRA1: "EXTRA1",
    M.MAV_DATA_STREAM_EXTRA2: "EXTRA2",
    M.MAV_DATA_STREAM_EXTRA3: "EXTRA3",
}
"""REQUEST_DATA_STREAM group → the SRn_ parameter suffix of its default rate."""

# world ENU/FLU <-> NED/FRD quaternions: q_ned = QA ⊗ q ⊗ QB (both 180° rotations)
_S = math.sqrt(0.5)


def _qmul(p: tuple[float, ...], q: tuple[float, ...]) -> tuple[float, float, float, float]:
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


_QA = (0.0, _S, _S, 0.0)
_QB = (0.0, 1.0, 0.0, 0.0)


def quat_enu_to_ned(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Body FLU → ENU quaternion to body FRD → NED (an involution)."""
    return _qmul(_qmul(_QA, q), _QB)


quat_ned_to_enu = quat_enu_to_ned


def euler_of_quat(q: tuple[float, ...]) -> tuple[float, float, float]:
    """ZYX (roll, pitch, yaw) of a unit quaternion, scalar maths."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_of_euler(r: float, p: float, y: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def _plausible(*vals: float) -> bool:
    """Finite and within MAX_NAV: an external navigation sample beyond it is garbage (one such
    sample made the estimate unpackable in GLOBAL_POSITION_INT and VFR_HUD)."""
    return all(math.isfinite(v) and abs(v) <= MAX_NAV for v in vals)


def _int_field(x: float, bits: int = 32, signed: bool = True) -> int:
    """``int(x)`` clamped to a MAVLink integer field (0 for NaN): whatever an absurd external
    navigation sample or origin did to the estimate, the message can still be packed."""
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    if math.isnan(x):
        return 0
    return hi if x >= hi else lo if x <= lo else int(x)


class Battery:
    """A 3S LiPo whose current follows thrust (≈ 8 A per hover-thrust of a 0.8 kg quad)."""

    def __init__(self, capacity_mah: float, cells: int = 3) -> None:
        self.capacity = max(capacity_mah, 1.0)
        self.cells = cells
        self.consumed_mah = 0.0
        self.energy_j = 0.0
        self.current = 0.0
        self.voltage = 4.2 * cells

    def update(self, dt: float, thrust: float, hover: float, armed: bool) -> None:
        ratio = max(thrust, 0.0) / max(hover, 1e-6)
        self.current = 0.3 + (0.7 + 8.0 * ratio**1.5 if armed else 0.0)
        self.consumed_mah += self.current * dt / 3.6
        soc = self.remaining()
        self.voltage = self.cells * (3.5 + 0.7 * soc) - 0.02 * self.cells * self.current
        self.energy_j += self.voltage * self.current * dt

    def remaining(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.capacity)


class FlightController:
    """One simulated ArduPilot Copter flight controller on ``n_links`` MAVLink links."""

    def __init__(
        self,
        params: ParamStore,
        nav: NavBank,
        row: int,
        spec: VehicleSpec | None = None,
        n_links: int = 2,
        now: float = 0.0,
        origin: tuple[float, float, float] = (-35.363261, 149.165230, 584.0),
    ) -> None:
        self.params = params
        self.nav = nav
        self.row = row
        self.spec = spec or VehicleSpec()
        self.n_links = n_links
        self.sysid = int(params["SYSID_THISMAV"])
        self.compid = M.MAV_COMP_ID_AUTOPILOT1
        self.boot = now
        self.origin = origin
        self.counters = Counters()
        self.mode = STABILIZE
        self.armed = False
        self.landed = True
        self.landing = False
        self.sp = Setpoint()
        self.thrust_out = 0.0
        """Collective thrust the controller last commanded, N (fed back by the control bank)."""
        self.home = np.zeros(3)
        self.battery = Battery(params["BATT_CAPACITY"])
        self.failsafe_ekf = False
        self.failsafe_gcs = False
        self.last_gcs_hb: float | None = None
        self.statustexts: list[str] = []
        """Every STATUSTEXT sent (for tests and logs)."""
        self.on_arm_change: Callable[[FlightController], None] | None = None
        self.stamped_nav = False
        """Lockstep simulation: a VISION_POSITION_ESTIMATE's ``usec`` is its measurement's
        simulated time (the station stamps in simulated time), so it is fused at that time, as
        ArduPilot fuses offboard samples at their (jitter-corrected) timestamps."""
        self.vision_meas = -math.inf
        """Measurement time of the newest vision sample (stamped_nav), s."""
        self.vision_rx = -math.inf
        """When the last vision sample was received, s."""
        # guided state
        self._guided_kind = "hold"  # hold, pos, vel, acc, att, takeoff
        self._target_time = now
        self._takeoff_alt = 0.0
        self._att_target: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self._att_thrust = 0.0
        self._att_use_thrust = False
        self._yaw_target = 0.0
        self._land_timer = 0.0
        self._idle_landed_time = 0.0
        self._last_tick = now
        self._next_hb = now
        # streams: per link, msgid -> [interval, next_due]
        self._streams: list[dict[int, list[float]]] = [{} for _ in range(n_links)]
        self._links_seen = [False] * n_links
        for link in range(min(n_links, 2)):
            self._default_streams(link, now)

    def _default_streams(self, link: int, now: float) -> None:
        """Stream rates of link ``link`` from its SRn_* parameters (ArduPilot's stream groups)."""
        for group, name in SR_GROUPS.items():
            rate = self.params.get(f"SR{link}_{name}", 0.0)
            for mid in STREAM_GROUPS[group]:
                if rate > 0:
                    self._streams[link][mid] = [1.0 / min(rate, 400.0), now]
                else:
                    self._streams[link].pop(mid, None)

    # ------------------------------------------------------------------ helpers
    def _text(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> Outgoing:
        self.statustexts.append(text)
        return Outgoing(None, M.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _ack(self, link: int, msg: MAVLink_message, command: int, result: int) -> Outgoing:
        return Outgoing(
            link,
            M.MAVLink_command_ack_message(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
        )

    def attitude_driven(self, now: float, recent: float = 0.5) -> bool:
        """Flown by an offboard attitude stream right now: armed, GUIDED, the last target a
        SET_ATTITUDE_TARGET received less than ``recent`` s ago (a companion's force loop)."""
        return (
            self.armed
            and self.mode == GUIDED
            and self._guided_kind == "att"
            and now - self._target_time < recent
        )

    def _boot_ms(self, now: float) -> int:
        return int((now - self.boot) * 1000) & 0xFFFFFFFF

    def nav_age(self, now: float) -> float:
        return self.nav.nav_age(self.row, now)

    def nav_healthy(self, now: float) -> bool:
        return self.nav.nav_count[self.row] >= 5 and self.nav_age(now) <= NAV_TIMEOUT

    def _pos(self) -> np.ndarray:
        return self.nav.pos[self.row]

    def _vel(self) -> np.ndarray:
        return self.nav.vel[self.row]

    def _yaw(self) -> float:
        return float(self.nav.euler[self.row, 2])

    @property
    def hover_thrust(self) -> float:
        return self.spec.mass * GRAVITY

    def _targeted(self, msg: MAVLink_message) -> bool:
        """Whether a message with target fields is for us (0 = broadcast); counts it otherwise."""
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        if ts not in (0, self.sysid) or tc not in (0, self.compid):
            self.counters.wrong_target += 1
            return False
        return True

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: int, now: float, reason: str = "") -> bool:
        """Change flight mode as ArduPilot does; False if the mode is unknown or not possible."""
        if mode not in MODE_NAMES:
            return False
        if mode in POSITION_MODES and not self.nav_healthy(now):
            return False
        if mode == self.mode:
            return True  # ArduCopter's set_mode returns early: a repeat changes nothing
        pos = self._pos().copy()
        self.mode = mode
        self.landing = mode == LAND
        self._land_timer = 0.0
        self._yaw_target = self._yaw()
        self._target_time = now
        self._guided_kind = "hold"
        self.sp.pos = pos
        self.sp.vel = np.zeros(3)
        self.sp.acc = np.zeros(3)
        self.sp.yaw = self._yaw_target
        if mode == GUIDED_NOGPS:
            self._guided_kind = "att"
            self._att_target = quat_of_euler(0.0, 0.0, self._yaw_target)
            self._att_thrust = 0.5
            self._att_use_thrust = False
        return True

    def _arm(self, now: float, force: bool) -> tuple[int, list[Outgoing]]:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED, []
        if self.params["ARMING_CHECK"] != 0 and not force:
            reason = None
            if self.nav.nav_count[self.row] < 5 or self.nav_age(now) > NAV_TIMEOUT:
                reason = "PreArm: VisOdom: not healthy (no external navigation)"
            elif self.mode not in ARMABLE_MODES:
                reason = "Arm: Mode not armable"
            elif self.battery.voltage < self.params["BATT_LOW_VOLT"]:
                reason = "PreArm: Battery below minimum arming voltage"
            if reason is not None:
                return M.MAV_RESULT_FAILED, [self._text(reason, M.MAV_SEVERITY_CRITICAL)]
        elif self.mode not in ARMABLE_MODES and not force:
            return M.MAV_RESULT_FAILED, [self._text("Arm: Mode not armable", 2)]
        self.armed = True
        self.landed = True
        self.home = self._pos().copy()
        self._idle_landed_time = 0.0
        self.sp.pos = self.home.copy()
        self._yaw_target = self._yaw()
        self.sp.yaw = self._yaw_target
        if self.on_arm_change:
            self.on_arm_change(self)
        return M.MAV_RESULT_ACCEPTED, []

    def _disarm(self, reason: str = "") -> list[Outgoing]:
        if not self.armed:
            return []
        self.armed = False
        self.landed = True
        self.landing = False
        self._guided_kind = "hold"
        if self.on_arm_change:
            self.on_arm_change(self)
        return [self._text(f"Disarming motors{': ' + reason if reason else ''}")]

    # ------------------------------------------------------------------ input
    def handle(self, link: int, msg: MAVLink_message, now: float) -> list[Outgoing]:
        """React to one decoded message from link ``link``."""
        self.counters.rx += 1
        if 0 <= link < self.n_links:
            self._links_seen[link] = True
        try:
            handler = self._handlers.get(msg.get_msgId())
            if handler is None:
                self.counters.unhandled += 1
                return []
            return handler(self, link, msg, now)
        except (ValueError, TypeError, OverflowError, IndexError, AttributeError):
            self.counters.refused += 1
            return []

    def _on_heartbeat(self, link: int, msg: MAVLink_message, now: float) -> list[Outgoing]:
        # ArduPilot (GCS_MAVLINK::handle_heartbeat): any heartbeat from system SYSID_MYGCS counts as
        # the ground station's, whatever its MAV_TYPE; companions use the vehicle's own system id
        if msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
            self.last_gcs_hb = now
            if self.failsafe_gcs:
                self.failsafe_gcs = False
                return [self._text("GCS Failsafe Cleared")]
        return []

    # parameters
    def _param_value(self, name: str, index: int) -> MAVLink_message:
        p = self.params.by_name(name)
        assert p is not None
        return M.MAVLink_param_value_message(
            p.name.encode(), p.value, p.ptype, len(self.params), index & 0xFFFF
        )

    def _on_param_request_list(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        out = [
            self._text("ArduCopter V4.5.7 (groundstation SITL)"),
            self._text("Frame: QUAD/X"),
        ]
        for i in range(len(self.params)):
            p = self.params.by_index(i)
            assert p is not None
            out.append(Outgoing(link, self._param_value(p.name, i)))
        return out

    def _on_param_request_read(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        if msg.param_index >= 0:
            p = self.params.by_index(msg.param_index)
            idx = msg.param_index
        else:
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
            p = self.params.by_name(name)
            idx = -1
        if p is None:
            self.counters.refused += 1
            return []
        return [Outgoing(link, self._param_value(p.name, idx))]

    def _on_param_set(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
        p = self.params.set(name, float(msg.param_value))
        if p is None:
            self.counters.refused += 1
            return []
        if name == "BATT_CAPACITY":
            self.battery.capacity = max(p.value, 1.0)
        return [Outgoing(None, self._param_value(p.name, -1))]

    # commands
    def _on_command_long(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
        return self._command(link, msg, now, msg.command, params, msg.param7)

    def _on_command_int(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y))
        return self._command(link, msg, now, msg.command, params, msg.z)

    def _command(
        self, link: int, msg, now: float, cmd: int, p: tuple[float, ...], p7: float
    ) -> list[Outgoing]:
        out: list[Outgoing] = []
        result = M.MAV_RESULT_UNSUPPORTED
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - FORCE_ARM_MAGIC) < 0.5
            if p[0] == 1.0:
                result, out = self._arm(now, force)
            elif p[0] == 0.0:
                if self.armed and not self.landed and not force:
                    result = M.MAV_RESULT_FAILED
                    out.append(self._text("Disarm: vehicle is flying", M.MAV_SEVERITY_WARNING))
                else:
                    out += self._disarm()
                    result = M.MAV_RESULT_ACCEPTED
            else:
                result = M.MAV_RESULT_DENIED
                self.counters.refused += 1
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]) or not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = M.MAV_RESULT_DENIED
                self.counters.refused += 1
            elif self.set_mode(int(p[1]), now):
                result = M.MAV_RESULT_ACCEPTED
            else:
                result = M.MAV_RESULT_FAILED
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            result = self._takeoff(now, p7)
        elif cmd == M.MAV_CMD_NAV_LAND:
            result = M.MAV_RESULT_ACCEPTED if self.set_mode(LAND, now) else M.MAV_RESULT_FAILED
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, p[0], p[1], now)
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if _finite(p[0]) else -1
            if mid in self._streamers:
                iv = self._streams[link].get(mid)
                us = -1 if iv is None else int(iv[0] * 1e6)
                if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                    us = 1_000_000
                out.append(Outgoing(link, M.MAVLink_message_interval_message(mid, us)))
                result = M.MAV_RESULT_ACCEPTED
            else:
                result = M.MAV_RESULT_FAILED
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if _finite(p[0]) else -1
            m = self._one_shot(mid, now)
            if m is None:
                result = M.MAV_RESULT_FAILED
            else:
                out.append(Outgoing(link, m))
                result = M.MAV_RESULT_ACCEPTED
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            out.append(Outgoing(link, self._autopilot_version()))
            result = M.MAV_RESULT_ACCEPTED
        elif cmd == M.MAV_CMD_SET_EKF_SOURCE_SET:
            result = M.MAV_RESULT_ACCEPTED if p[0] in (1.0, 2.0, 3.0) else M.MAV_RESULT_DENIED
        if result == M.MAV_RESULT_UNSUPPORTED:
            self.counters.unhandled += 1
        return [self._ack(link, msg, cmd, result), *out]

    def _on_set_mode(self, link: int, msg, now: float) -> list[Outgoing]:
        if msg.target_system not in (0, self.sysid):
            self.counters.wrong_target += 1
            return []
        ok = msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and self.set_mode(
            msg.custom_mode, now
        )
        res = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED
        return [self._ack(link, msg, M.MAVLINK_MSG_ID_SET_MODE, res)]

    def _takeoff(self, now: float, alt: float) -> int:
        if not _finite(alt) or alt < 0 or alt > 100:
            self.counters.refused += 1
            return M.MAV_RESULT_DENIED
        if self.mode != GUIDED or not self.armed or not self.landed:
            return M.MAV_RESULT_FAILED
        alt = alt if alt > 0 else max(self.params["PILOT_TKOFF_ALT"] / 100.0, 1.0)
        self.landed = False
        self._guided_kind = "takeoff"
        self._takeoff_alt = self.home[2] + alt
        self.sp.pos = self._pos().copy()
        self.sp.vel = np.zeros(3)
        return M.MAV_RESULT_ACCEPTED

    # streams
    def _set_interval(self, link: int, msgid: float, interval_us: float, now: float) -> int:
        if not _finite(msgid, interval_us):
            self.counters.refused += 1
            return M.MAV_RESULT_DENIED
        mid = int(msgid)
        if mid not in self._streamers or mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAV_RESULT_FAILED
        if interval_us == 0:
            # 0 restores the default rate (from the link's SRn_ parameter)
            self._streams[link].pop(mid, None)
            for group, name in SR_GROUPS.items():
                rate = self.params.get(f"SR{link}_{name}", 0.0)
                if mid in STREAM_GROUPS[group] and rate > 0:
                    self._streams[link][mid] = [1.0 / min(rate, 400.0), now]
        elif interval_us < 0:
            self._streams[link].pop(mid, None)
        else:
            self._streams[link][mid] = [max(interval_us * 1e-6, 0.002), now]
        return M.MAV_RESULT_ACCEPTED

    def _on_request_data_stream(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        rate = msg.req_message_rate if msg.start_stop == 1 else 0
        if msg.start_stop not in (0, 1):
            return []
        groups = (
            list(STREAM_GROUPS)
            if msg.req_stream_id == M.MAV_DATA_STREAM_ALL
            else [msg.req_stream_id]
        )
        for g in groups:
            for mid in STREAM_GROUPS.get(g, ()):
                if rate > 0:
                    self._streams[link][mid] = [1.0 / min(rate, 400), now]
                else:
                    self._streams[link].pop(mid, None)
        return []

    # external navigation
    def external_nav(
        self,
        now: float,
        pos_enu: np.ndarray,
        yaw_enu: float | None,
        vel_enu=None,
        delay: float | None = None,
    ) -> None:
        """Fuse one external navigation sample (used by mocap-direct and the MAVLink handlers),
        measured ``delay`` s ago (default ``VISO_DELAY_MS``)."""
        if self.params["VISO_TYPE"] == 0:
            self.counters.unhandled += 1
            return
        if self.params["SIM_VICON_FAIL"] != 0:  # the injected fault: the EKF gets no vision
            self.counters.vision_failed += 1
            return
        if delay is None:
            delay = max(float(self.params["VISO_DELAY_MS"]), 0.0) * 1e-3
        self.nav.correct(self.row, now, pos_enu, yaw_enu, vel_enu, delay=delay)

    def _on_att_pos_mocap(self, link: int, msg, now: float) -> list[Outgoing]:
        q = tuple(float(v) for v in msg.q)
        if (
            not _plausible(msg.x, msg.y, msg.z)
            or not _finite(*q)
            or abs(math.fsum(v * v for v in q) - 1) > 0.1
        ):
            self.counters.refused += 1
            return []
        yaw = euler_of_quat(quat_ned_to_enu(q))[2]
        self.external_nav(now, np.array([msg.y, msg.x, -msg.z]), yaw)
        return []

    def _on_vision_position(self, link: int, msg, now: float) -> list[Outgoing]:
        if not _plausible(msg.x, msg.y, msg.z) or not _finite(msg.yaw):
            self.counters.refused += 1
            return []
        delay = None
        if self.stamped_nav:
            meas = msg.usec * 1e-6
            delay = now - meas
            if not 0.0 <= delay <= MAX_STAMPED_DELAY:
                self.counters.refused += 1
                return []
            self.vision_meas = max(self.vision_meas, meas)
        self.vision_rx = now
        self.external_nav(
            now, np.array([msg.y, msg.x, -msg.z]), _wrap(math.pi / 2 - msg.yaw), delay=delay
        )
        return []

    def _on_odometry(self, link: int, msg, now: float) -> list[Outgoing]:
        q = tuple(float(v) for v in msg.q)
        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not _plausible(*vals) or not _finite(*q) or abs(math.fsum(v * v for v in q) - 1) > 0.1:
            self.counters.refused += 1
            return []
        qe = quat_ned_to_enu(q)
        vel = np.array([msg.vy, msg.vx, -msg.vz])
        if msg.child_frame_id in (M.MAV_FRAME_BODY_FRD, M.MAV_FRAME_BODY_NED):
            # velocity in the body frame: rotate FRD -> NED, then to ENU
            from groundstation.core.frames import quat_to_rot

            v_ned = quat_to_rot(q) @ np.array([msg.vx, msg.vy, msg.vz])
            vel = np.array([v_ned[1], v_ned[0], -v_ned[2]])
        self.external_nav(now, np.array([msg.y, msg.x, -msg.z]), euler_of_quat(qe)[2], vel)
        return []

    def _on_set_gps_global_origin(self, link: int, msg, now: float) -> list[Outgoing]:
        if msg.target_system not in (0, self.sysid):
            self.counters.wrong_target += 1
            return []
        lat, lon = msg.latitude * 1e-7, msg.longitude * 1e-7
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):  # ArduPilot's check_latlng
            self.counters.refused += 1
            return []
        self.origin = (lat, lon, msg.altitude * 1e-3)
        return [Outgoing(None, self._gps_origin())]

    # guided targets
    def _on_set_attitude_target(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        if self.mode not in (GUIDED, GUIDED_NOGPS):
            self.counters.unhandled += 1
            return []
        q = tuple(float(v) for v in msg.q)
        ignore_att = msg.type_mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        norm2 = math.fsum(v * v for v in q)
        if (
            not _finite(msg.thrust, *q)
            or (not ignore_att and abs(norm2 - 1.0) > 0.1)
            or not 0.0 <= msg.thrust <= 1.0
        ):
            self.counters.refused += 1
            return []
        if ignore_att:
            # body rates only are not flown: hold the current attitude
            e = self.nav.euler[self.row]
            qe = quat_of_euler(float(e[0]), float(e[1]), float(e[2]))
        else:
            n = math.sqrt(norm2)
            qe = quat_ned_to_enu(tuple(v / n for v in q))
        self._att_target = qe
        self._att_use_thrust = bool(int(self.params["GUID_OPTIONS"]) & 8)
        self._att_thrust = float(msg.thrust)
        self._guided_kind = "att"
        self._target_time = now
        if self.landed and self.armed:
            lift = self._att_thrust > 0.0 if self._att_use_thrust else self._att_thrust > 0.5
            if lift:
                self.landed = False
        return []

    def _on_set_position_target(self, link: int, msg, now: float) -> list[Outgoing]:
        if not self._targeted(msg):
            return []
        if self.mode != GUIDED:
            self.counters.unhandled += 1
            return []
        mask = msg.type_mask
        use_pos = not mask & 0b111
        use_vel = not mask & 0b111000
        use_acc = not mask & 0b111000000
        frame = msg.coordinate_frame
        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz)
        if (
            not _finite(*vals)
            or frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)
            or mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET
            or not (use_pos or use_vel or use_acc)
            or (use_pos and use_acc and not use_vel)
            or max(abs(v) for v in vals) > 1e4
        ):
            self.counters.refused += 1
            return []
        pos = np.array([msg.y, msg.x, -msg.z])
        if frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            pos = pos + self._pos()
        vel = np.array([msg.vy, msg.vx, -msg.vz]) if use_vel else np.zeros(3)
        acc = np.array([msg.afy, msg.afx, -msg.afz]) if use_acc else np.zeros(3)
        if not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE and _finite(msg.yaw):
            self._yaw_target = _wrap(math.pi / 2 - msg.yaw)
        if self._guided_kind not in ("pos", "vel", "acc") or not use_pos:
            self.sp.pos = self._pos().copy() if not use_pos else pos
        if use_pos:
            self.sp.pos = pos
        self.sp.vel = vel
        self.sp.acc = acc
        self.sp.yaw = self._yaw_target
        self._guided_kind = "pos" if use_pos else ("vel" if use_vel else "acc")
        self._target_time = now
        return []

    # ------------------------------------------------------------------ one-shot messages
    def _autopilot_version(self) -> MAVLink_message:
        caps = (
            M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        )
        sw = (4 << 24) | (5 << 16) | (7 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
        return M.MAVLink_autopilot_version_message(
            caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x1209, 0x5741, self.sysid
        )

    def _gps_origin(self) -> MAVLink_message:
        lat, lon, alt = self.origin
        return M.MAVLink_gps_global_origin_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1e3))

    def _one_shot(self, mid: int, now: float) -> MAVLink_message | None:
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat(now)
        if mid == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            return self._gps_origin()
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position()
        f = self._streamers.get(mid)
        return None if f is None else f(self, now)

    def _home_position(self) -> MAVLink_message:
        lat, lon, alt = self._global(self.home)
        h = self.home
        return M.MAVLink_home_position_message(
            lat, lon, alt, float(h[1]), float(h[0]), float(-h[2]), [1.0, 0, 0, 0], 0, 0, 0
        )

    def _global(self, pos: np.ndarray) -> tuple[int, int, int]:
        lat0, lon0, alt0 = self.origin
        lat = lat0 + math.degrees(pos[1] / 6378137.0)
        lon = lon0 + math.degrees(pos[0] / (6378137.0 * math.cos(math.radians(lat0))))
        return _int_field(lat * 1e7), _int_field(lon * 1e7), _int_field((alt0 + pos[2]) * 1000)

    # ------------------------------------------------------------------ telemetry
    def _heartbeat(self, now: float) -> MAVLink_message:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in (GUIDED, GUIDED_NOGPS):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if self.failsafe_ekf or self.failsafe_gcs:
            state = M.MAV_STATE_CRITICAL
        else:
            state = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, state, 3
        )

    def _q_ned(self) -> tuple[float, float, float, float]:
        e = self.nav.euler[self.row]
        return quat_enu_to_ned(quat_of_euler(float(e[0]), float(e[1]), float(e[2])))

    def _rates_frd(self) -> tuple[float, float, float]:
        w = self.nav.omega_body[self.row]
        return float(w[0]), float(-w[1]), float(-w[2])

    def _s_attitude(self, now: float) -> MAVLink_message:
        r, p, y = euler_of_quat(self._q_ned())
        wr, wp, wy = self._rates_frd()
        return M.MAVLink_attitude_message(self._boot_ms(now), r, p, y, wr, wp, wy)

    def _s_attitude_quaternion(self, now: float) -> MAVLink_message:
        q = self._q_ned()
        wr, wp, wy = self._rates_frd()
        return M.MAVLink_attitude_quaternion_message(
            self._boot_ms(now), *q, wr, wp, wy, [0.0, 0.0, 0.0, 0.0]
        )

    def _s_local_position(self, now: float) -> MAVLink_message:
        p, v = self._pos(), self._vel()
        return M.MAVLink_local_position_ned_message(
            self._boot_ms(now), p[1], p[0], -p[2], v[1], v[0], -v[2]
        )

    def _s_global_position(self, now: float) -> MAVLink_message:
        p, v = self._pos(), self._vel()
        lat, lon, alt = self._global(p)
        hdg = _int_field(math.degrees(_wrap(math.pi / 2 - self._yaw())) % 360 * 100, 16, False)
        return M.MAVLink_global_position_int_message(
            self._boot_ms(now),
            lat,
            lon,
            alt,
            _int_field((p[2] - self.home[2]) * 1000),
            _int_field(v[1] * 100, 16),
            _int_field(v[0] * 100, 16),
            _int_field(-v[2] * 100, 16),
            hdg,
        )

    def _s_highres_imu(self, now: float) -> MAVLink_message:
        g = self.nav.gyro[self.row]
        a = self.nav.accel[self.row]
        return M.MAVLink_highres_imu_message(
            int((now - self.boot) * 1e6),
            float(a[0]),
            float(-a[1]),
            float(-a[2]),
            float(g[0]),
            float(-g[1]),
            float(-g[2]),
            0.0,
            0.0,
            0.0,
            1013.25,
            0.0,
            float(self._pos()[2]),
            25.0,
            0b1100111111,
            0,
        )

    def _sensor_bits(self, now: float) -> tuple[int, int, int]:
        S = M
        present = (
            S.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | S.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | S.MAV_SYS_STATUS_AHRS
            | S.MAV_SYS_STATUS_SENSOR_BATTERY
            | S.MAV_SYS_STATUS_PREARM_CHECK
        )
        health = present
        if not self.nav_healthy(now):
            health &= ~(S.MAV_SYS_STATUS_SENSOR_VISION_POSITION | S.MAV_SYS_STATUS_PREARM_CHECK)
        if self.failsafe_ekf:
            health &= ~S.MAV_SYS_STATUS_AHRS
        return present, present, health

    def _s_sys_status(self, now: float) -> MAVLink_message:
        present, enabled, health = self._sensor_bits(now)
        c = self.counters
        b = self.battery
        return M.MAVLink_sys_status_message(
            present,
            enabled,
            health,
            200,
            int(b.voltage * 1000),
            int(b.current * 100),
            int(b.remaining() * 100),
            0,
            min(c.bad_frames + c.truncated, 65535),
            min(c.wrong_target, 65535),
            min(c.refused, 65535),
            min(c.unhandled, 65535),
            min(c.unauthenticated, 65535),  # errors_count4: refused by signing
        )

    def _s_battery(self, now: float) -> MAVLink_message:
        b = self.battery
        cell = int(b.voltage / b.cells * 1000)
        volts = [cell] * b.cells + [65535] * (10 - b.cells)
        return M.MAVLink_battery_status_message(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            32767,
            volts,
            int(b.current * 100),
            int(b.consumed_mah),
            int(b.energy_j / 100),
            int(b.remaining() * 100),
        )

    def _s_extended_sys_state(self, now: float) -> MAVLink_message:
        if not self.armed or self.landed:
            state = M.MAV_LANDED_STATE_ON_GROUND
        elif self._guided_kind == "takeoff":
            state = M.MAV_LANDED_STATE_TAKEOFF
        elif self.landing:
            state = M.MAV_LANDED_STATE_LANDING
        else:
            state = M.MAV_LANDED_STATE_IN_AIR
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, state)

    def _s_vfr_hud(self, now: float) -> MAVLink_message:
        v = self._vel()
        hdg = int(math.degrees(_wrap(math.pi / 2 - self._yaw())) % 360)
        thr = int(100 * self.thrust_out / max(self.spec.f_max, 1e-6))
        gs = float(math.hypot(v[0], v[1]))
        return M.MAVLink_vfr_hud_message(gs, gs, hdg, thr, float(self._pos()[2]), float(v[2]))

    def _s_system_time(self, now: float) -> MAVLink_message:
        return M.MAVLink_system_time_message(0, self._boot_ms(now))

    def _s_attitude_target(self, now: float) -> MAVLink_message:
        e = self.sp.euler
        q = quat_enu_to_ned(quat_of_euler(float(e[0]), float(e[1]), float(e[2])))
        thr = self.thrust_out / max(self.spec.f_max, 1e-6)
        return M.MAVLink_attitude_target_message(self._boot_ms(now), 0, q, 0.0, 0.0, 0.0, thr)

    def _s_position_target(self, now: float) -> MAVLink_message:
        p, v, a = self.sp.pos, self.sp.vel, self.sp.acc
        return M.MAVLink_position_target_local_ned_message(
            self._boot_ms(now),
            M.MAV_FRAME_LOCAL_NED,
            0,
            p[1],
            p[0],
            -p[2],
            v[1],
            v[0],
            -v[2],
            a[1],
            a[0],
            -a[2],
            _wrap(math.pi / 2 - self.sp.yaw),
            0.0,
        )

    # ------------------------------------------------------------------ periodic
    def tick(self, now: float) -> list[Outgoing]:
        """Advance modes, failsafes, the battery and streams to ``now``."""
        dt = max(0.0, now - self._last_tick)
        self._last_tick = now
        out: list[Outgoing] = []
        self.battery.update(dt, self.thrust_out, self.hover_thrust, self.armed)
        if self.armed:
            out += self._failsafes(now)
            out += self._land_detect(now, dt)
        self._update_setpoint(now, dt)
        # heartbeat at 1 Hz on every link
        if now >= self._next_hb:
            self._next_hb = max(self._next_hb + 1.0, now - 0.5)
            out.append(Outgoing(None, self._heartbeat(now)))
        for link, streams in enumerate(self._streams):
            for mid, st in streams.items():
                if now + 1e-9 >= st[1]:
                    st[1] = max(st[1] + st[0], now - st[0])
                    out.append(Outgoing(link, self._streamers[mid](self, now)))
        return out

    def _failsafes(self, now: float) -> list[Outgoing]:
        out: list[Outgoing] = []
        stale = self.nav_age(now) > NAV_TIMEOUT + EKF_CHECK_TIME
        if stale and not self.failsafe_ekf:
            action = int(self.params["FS_EKF_ACTION"])
            if action and (self.mode in POSITION_MODES or action == 3):
                self.failsafe_ekf = True
                if self.landed:
                    out += self._disarm("EKF failsafe")
                elif action == 2:
                    self.set_mode(ALT_HOLD, now)
                    out.append(self._text("EKF Failsafe: changed to ALT_HOLD Mode", 2))
                else:
                    self.set_mode(LAND, now)
                    out.append(self._text("EKF Failsafe: changed to LAND Mode", 2))
        elif not stale and self.failsafe_ekf:
            self.failsafe_ekf = False
            out.append(self._text("EKF Failsafe Cleared", M.MAV_SEVERITY_WARNING))
        fs_gcs = int(self.params["FS_GCS_ENABLE"])
        if (
            fs_gcs
            and not self.failsafe_gcs
            and self.last_gcs_hb is not None
            and now - self.last_gcs_hb > self.params["FS_GCS_TIMEOUT"]
        ):
            self.failsafe_gcs = True
            if self.landed:
                out += self._disarm("GCS failsafe")
            elif self.mode != LAND:
                # RTL/SmartRTL are not emulated: every action lands here
                self.set_mode(LAND, now)
                out.append(self._text("GCS Failsafe: changed to LAND Mode", 2))
            else:
                out.append(self._text("GCS Failsafe", 2))
        return out

    def _land_detect(self, now: float, dt: float) -> list[Outgoing]:
        out: list[Outgoing] = []
        if not self.landed and self.landing:
            # ArduPilot-like: throttle low and not accelerating (the floor carries it); the
            # descent rate is trusted only while navigation is healthy
            vz_ok = abs(float(self._vel()[2])) < 0.3 if self.nav_healthy(now) else True
            low = self.thrust_out < 0.8 * self.hover_thrust
            sf = float(np.linalg.norm(self.nav.accel[self.row]))
            if vz_ok and low and abs(sf - GRAVITY) < 1.5:
                self._land_timer += dt
            else:
                self._land_timer = 0.0
            if self._land_timer >= LAND_DETECT_TIME:
                self.landed = True
                out.append(self._text("Land complete"))
        if self.landed:
            if self.mode == LAND:
                out += self._disarm("landed")
            else:
                self._idle_landed_time += dt
                delay = self.params["DISARM_DELAY"]
                if delay > 0 and self._idle_landed_time >= delay:
                    out += self._disarm("auto disarm")
        else:
            self._idle_landed_time = 0.0
        return out

    def _update_setpoint(self, now: float, dt: float) -> None:
        sp = self.sp
        if not self.armed or (self.landed and self._guided_kind != "att"):
            sp.kind = SP_OFF
            if self.landed:
                p = self._pos()
                sp.pos = p.copy()
            return
        if self.landed and self._guided_kind == "att":
            sp.kind = SP_OFF
            return
        healthy = self.nav_healthy(now)
        yaw_hold = self._yaw_target
        mode = self.mode
        if mode == LAND:
            if healthy and not self.failsafe_ekf:
                sp.kind = SP_POS
                speed = self.params["LAND_SPEED"] / 100.0
                sp.vel = np.array([0.0, 0.0, -speed])
                sp.acc = np.zeros(3)
                z = self._pos()[2]
                sp.pos = sp.pos.copy()
                sp.pos[2] = max(sp.pos[2] - speed * dt, z - 0.5)
                sp.yaw = yaw_hold
            else:
                sp.kind = SP_ATT_CLIMB
                sp.euler = np.array([0.0, 0.0, yaw_hold])
                sp.climb = -self.params["LAND_SPEED"] / 100.0
            return
        if mode in (LOITER, BRAKE):
            sp.kind = SP_POS
            sp.vel = np.zeros(3)
            sp.acc = np.zeros(3)
            sp.yaw = yaw_hold
            return
        if mode == STABILIZE:
            # no pilot: level, throttle at hover (the stick in the middle)
            sp.kind = SP_ATT
            sp.euler = np.array([0.0, 0.0, yaw_hold])
            sp.thrust = self.hover_thrust
            return
        if mode == ALT_HOLD:
            sp.kind = SP_ATT_CLIMB
            sp.euler = np.array([0.0, 0.0, yaw_hold])
            sp.climb = 0.0
            return
        # GUIDED, GUIDED_NOGPS
        kind = self._guided_kind
        timeout = self.params["GUID_TIMEOUT"]
        if kind in ("att", "vel", "acc") and now - self._target_time > timeout:
            if mode == GUIDED and healthy:
                # brake and hold where we are
                self._guided_kind = kind = "hold"
                sp.pos = self._pos().copy()
                sp.vel = np.zeros(3)
                sp.acc = np.zeros(3)
                sp.yaw = self._yaw()
            elif kind == "att":
                self._att_target = quat_of_euler(0.0, 0.0, self._yaw())
                self._att_use_thrust = False
                self._att_thrust = 0.5
                self._target_time = now
        if kind == "att":
            r, p, y = euler_of_quat(self._att_target)
            sp.euler = np.array([r, p, y])
            if self._att_use_thrust:
                sp.kind = SP_ATT
                sp.thrust = self._att_thrust * self.spec.f_max
            else:
                sp.kind = SP_ATT_CLIMB
                t = self._att_thrust
                up = self.params["PILOT_SPEED_UP"] / 100.0
                dn = self.params["PILOT_SPEED_DN"] / 100.0 or up
                sp.climb = (t - 0.5) * 2 * (up if t >= 0.5 else dn)
            return
        if mode == GUIDED_NOGPS:
            sp.kind = SP_ATT_CLIMB
            sp.euler = np.array([0.0, 0.0, yaw_hold])
            sp.climb = 0.0
            return
        sp.kind = SP_POS
        if kind == "takeoff":
            speed = self.params["WPNAV_SPEED_UP"] / 100.0
            sp.pos = sp.pos.copy()
            sp.pos[2] = min(sp.pos[2] + speed * dt, self._takeoff_alt)
            sp.vel = np.array([0.0, 0.0, speed if sp.pos[2] < self._takeoff_alt else 0.0])
            sp.yaw = yaw_hold
            if sp.pos[2] >= self._takeoff_alt and abs(self._pos()[2] - self._takeoff_alt) < 0.1:
                self._guided_kind = "hold"
                sp.vel = np.zeros(3)
        elif kind in ("vel", "acc"):
            sp.pos = sp.pos + sp.vel * dt
        elif kind == "hold":
            sp.vel = np.zeros(3)
            sp.acc = np.zeros(3)

    # dispatch tables
    _handlers: ClassVar[dict[int, Callable[..., list[Outgoing]]]] = {
        M.MAVLINK_MSG_ID_HEARTBEAT: _on_heartbeat,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        M.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        M.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
        M.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
        M.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
        M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: _on_request_data_stream,
        M.MAVLINK_MSG_ID_ATT_POS_MOCAP: _on_att_pos_mocap,
        M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE: _on_vision_position,
        M.MAVLINK_MSG_ID_ODOMETRY: _on_odometry,
        M.MAVLINK_MSG_ID_SET_GPS_GLOBAL_ORIGIN: _on_set_gps_global_origin,
        M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _on_set_attitude_target,
        M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _on_set_position_target,
    }
    _streamers: ClassVar[dict[int, Callable[..., MAVLink_message]]] = {
        M.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
        M.MAVLINK_MSG_ID_SYS_STATUS: _s_sys_status,
        M.MAVLINK_MSG_ID_SYSTEM_TIME: _s_system_time,
        M.MAVLINK_MSG_ID_ATTITUDE: _s_attitude,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _s_attitude_quaternion,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _s_local_position,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _s_global_position,
        M.MAVLINK_MSG_ID_VFR_HUD: _s_vfr_hud,
        M.MAVLINK_MSG_ID_ATTITUDE_TARGET: _s_attitude_target,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: _s_position_target,
        M.MAVLINK_MSG_ID_HIGHRES_IMU: _s_highres_imu,
        M.MAVLINK_MSG_ID_BATTERY_STATUS: _s_battery,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _s_extended_sys_state,
    }
