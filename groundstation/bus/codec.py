"""Compact, versioned binary codecs of every bus message (little-endian ``struct``).

Every message is ``header + body``; the header (16 bytes) is::

    offset  size  field
    0       1     magic     0xA7
    1       1     type      MsgType
    2       1     version   per type (all 1 today)
    3       1     src       sender: 0 = station/harness, 1..255 = drone (MAVLink system id)
    4       4     seq       u32, +1 per message per (sender, key); restarts at 0 with the sender
    8       8     stamp_ns  i64, sender's clock (CLOCK_REALTIME ns by default, see :class:`Stamper`)

Vectors are float32 in the world frame (ENU, z up, SI units), quaternions (w, x, y, z) body FLU →
world. Fixed-size types must have exactly their size; EVENT carries a length-prefixed UTF-8 text.

Policy on bad input: :func:`decode` either returns a fully valid message or raises a specific
:class:`CodecError` subclass; it never returns garbage. Non-finite floats (NaN, ±inf) never cross
the bus: the encoder refuses them and the decoder rejects them (:class:`NonFiniteError`), so
"unknown" is expressed by flags or sentinels (battery −1), never NaN.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum

MAGIC = 0xA7
HEADER = struct.Struct("<BBBBIq")
HEADER_SIZE = HEADER.size  # 16
MAX_TEXT = 200
"""Bytes of UTF-8 an EVENT may carry (MAVLink STATUSTEXT carries 50 per chunk)."""

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class MsgType(IntEnum):
    POSE = 1
    SETPOINT = 2
    TELEMETRY = 3
    OBSERVER = 4
    EVENT = 5
    COMMAND = 6
    ACK = 7
    SIM_TIME = 8
    POSE_FRAME = 9


# --- errors ---------------------------------------------------------------------------------------


class CodecError(ValueError):
    """Base of every encode/decode refusal."""


class BadMagicError(CodecError):
    pass


class UnknownTypeError(CodecError):
    pass


class VersionError(CodecError):
    pass


class SizeError(CodecError):
    """Truncated or oversize frame."""


class WrongTypeError(CodecError):
    """A valid message of another type than the one the caller expects."""


class NonFiniteError(CodecError):
    pass


class FieldError(CodecError):
    """A field out of its domain: unknown enum, bad quaternion norm, bad UTF-8, f32 overflow."""


# --- messages -------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Header:
    type: MsgType
    version: int
    src: int
    seq: int
    stamp_ns: int


@dataclass(frozen=True, slots=True)
class Pose:
    """Mocap pose of one body: position (m) and attitude quaternion, world ENU."""

    pos: Vec3
    quat: Quat = (1.0, 0.0, 0.0, 0.0)


class SetpointFlags(IntEnum):
    NONE = 0
    HOLD = 1
    """The station asks the drone to hold this position (vel, acc ignored)."""


@dataclass(frozen=True, slots=True)
class Setpoint:
    """One drone's reference x_d, ẋ_d, ẍ_d, ψ_d (eq. 8) at mission time ``t``."""

    pos: Vec3
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    t: float = 0.0
    flags: int = 0


class SupervisorState(IntEnum):
    """Setpoint supervision of the companion (see groundstation.companion.supervisor)."""

    WAITING = 0
    TRACKING = 1
    HOLD = 2
    LAND = 3
    DESCEND = 4
    """No station: lowering the payload to the floor at a set rate."""
    CLEAR = 5
    """No station, payload down: moving clear of it and its cable before landing."""


TEL_ARMED = 1
TEL_FC_LINK = 2
TEL_STATE_FRESH = 4
TEL_CONTROLLING = 8
TEL_STARVED = 16
"""The companion's force loop is starved of CPU (companion.starvation)."""
"""Bits of :attr:`Telemetry.flags`."""


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The companion's view of its drone, published at a few tens of Hz."""

    pos: Vec3
    vel: Vec3
    euler: Vec3
    d_hat: Vec3
    """Force-observer estimate D̂ (N, world), eq. (25)."""
    ref_pos: Vec3
    """The position reference the force loop is tracking now."""
    thrust: float
    """Commanded collective thrust f_d, N."""
    thrust_norm: float
    """f_d / f_max as sent in SET_ATTITUDE_TARGET."""
    loop_hz: float
    loop_err_p99_us: float
    """p99 of |period − nominal| over the last window, µs."""
    battery_v: float
    """Volts, −1 unknown."""
    setpoint_age: float
    """s since the last accepted setpoint, −1 none yet."""
    fc_age: float
    """s since the last message from the flight controller, −1 never."""
    overruns: int
    custom_mode: int
    """ArduPilot Copter mode number (GUIDED 4, LAND 9, ...)."""
    flags: int
    """TEL_* bits."""
    supervisor: SupervisorState
    battery_pct: int
    """0..100, −1 unknown."""


@dataclass(frozen=True, slots=True)
class Observer:
    """Disturbance estimates: force D̂ (N, world) and torque D̂_η (rad/s², per Euler axis)."""

    force: Vec3
    torque: Vec3 = (0.0, 0.0, 0.0)
    w3: float = 0.0
    """Force-observer bandwidth, rad/s."""


class EventSource(IntEnum):
    COMPANION = 0
    FLIGHT_CONTROLLER = 1
    STATION = 2


class EventCode(IntEnum):
    STATUSTEXT = 0
    """A relayed STATUSTEXT from the flight controller."""
    FC_LINK_LOST = 1
    FC_LINK_UP = 2
    SETPOINT_STALE = 3
    SETPOINT_RESUMED = 4
    LANDING = 5
    MODE_CHANGED = 6
    ARMED_CHANGED = 7
    STARTED = 8
    STOPPED = 9
    NAV_FAILSAFE = 10
    STARVED = 11
    """The companion's timing check: starved, or recovered (companion.starvation)."""


@dataclass(frozen=True, slots=True)
class Event:
    severity: int
    """MAV_SEVERITY 0 (emergency) .. 7 (debug)."""
    code: EventCode
    text: str = ""
    source: EventSource = EventSource.COMPANION


FORCE_DISARM = 21196.0
"""DISARM's p2 (MAV_CMD_COMPONENT_ARM_DISARM param2) that disarms in flight: motors off at once."""


class CommandCode(IntEnum):
    ARM = 1
    DISARM = 2
    SET_MODE = 3
    """p1 = ArduPilot Copter custom mode number."""
    TAKEOFF = 4
    """p1 = altitude above home, m."""
    LAND = 5
    HOLD = 6
    """Hold the current position (companion-side)."""
    START_CONTROL = 7
    """Start sending SET_ATTITUDE_TARGET from the force controller (GUIDED, airborne)."""
    STOP_CONTROL = 8
    DESCEND = 9
    """The team's coordinated descent: lower the payload from here at the companion's descent
    rate, clear it, land (the companion's own procedure, started now; companion-side)."""


@dataclass(frozen=True, slots=True)
class Command:
    code: CommandCode
    p1: float = 0.0
    p2: float = 0.0
    p3: float = 0.0


@dataclass(frozen=True, slots=True)
class Ack:
    """Result of the command with sequence number ``cmd_seq`` (MAV_RESULT numbers)."""

    cmd_seq: int
    code: CommandCode
    result: int


@dataclass(frozen=True, slots=True)
class SimTime:
    """Lockstep simulation time (``gs/<team>/sim/clock`` and ``…/sim/ack``).

    On the clock (SITL →): ``t_ns`` is the simulation's time now, the flight controllers'
    time_boot; ``mission_ns`` −1. On the ack (station → SITL): the station has handled every clock
    tick up to ``t_ns`` (its setpoints for that time are out); ``mission_ns`` is its mission time
    at ``t_ns`` (so a recorder can put setpoints on the simulation's time axis)."""

    t_ns: int
    mission_ns: int = -1


@dataclass(frozen=True, slots=True)
class FrameBody:
    """One body of a :class:`PoseFrame`: drone ``id`` (payload k: 100 + k)."""

    id: int
    pos: Vec3
    quat: Quat = (1.0, 0.0, 0.0, 0.0)
    valid: bool = True


@dataclass(frozen=True, slots=True)
class PoseFrame:
    """Every body of one mocap frame, as the relay accepted it (``gs/<team>/mocap/frame``: relay
    → station; the header's stamp is the frame's measurement time). Variable length: a count
    and :data:`FRAME_BODY` per body, at most :data:`MAX_FRAME_BODIES`."""

    bodies: tuple[FrameBody, ...]
    frame: int = 0
    """The mocap's frame number (u32)."""


Body = Pose | Setpoint | Telemetry | Observer | Event | Command | Ack | SimTime | PoseFrame

# --- layouts --------------------------------------------------------------------------------------

_VERSION: dict[MsgType, int] = {t: 1 for t in MsgType}
_BODY: dict[MsgType, struct.Struct] = {
    MsgType.POSE: struct.Struct("<3f4f"),
    MsgType.SETPOINT: struct.Struct("<3f3f3fffB3x"),
    MsgType.TELEMETRY: struct.Struct("<3f3f3f3f3f7fIIBBbx"),
    MsgType.OBSERVER: struct.Struct("<3f3ff"),
    MsgType.EVENT: struct.Struct("<BBHB"),  # + text
    MsgType.COMMAND: struct.Struct("<B3xfff"),
    MsgType.ACK: struct.Struct("<IBB2x"),
    MsgType.SIM_TIME: struct.Struct("<qq"),
    MsgType.POSE_FRAME: struct.Struct("<IH"),  # + count x FRAME_BODY
}
FRAME_BODY = struct.Struct("<HB3f4f")
"""id, valid, pos, quat (w, x, y, z): 31 bytes."""
MAX_FRAME_BODIES = 1000
_FULL = {t: struct.Struct("<BBBBIq" + s.format[1:]) for t, s in _BODY.items()}
_TYPE_OF: dict[type, MsgType] = {
    Pose: MsgType.POSE,
    Setpoint: MsgType.SETPOINT,
    Telemetry: MsgType.TELEMETRY,
    Observer: MsgType.OBSERVER,
    Event: MsgType.EVENT,
    Command: MsgType.COMMAND,
    Ack: MsgType.ACK,
    SimTime: MsgType.SIM_TIME,
    PoseFrame: MsgType.POSE_FRAME,
}
_POSE, _POSE_TYPE, _POSE_VERSION = _FULL[MsgType.POSE], int(MsgType.POSE), _VERSION[MsgType.POSE]
SIZES: dict[MsgType, int] = {t: s.size for t, s in _FULL.items()}
"""Exact frame size per type (EVENT: size with empty text; POSE_FRAME: with no body)."""

_isfinite = math.isfinite


def _finite(values: Sequence[float], what: str) -> None:
    for v in values:
        if not _isfinite(v):
            raise NonFiniteError(f"{what}: non-finite value {v!r}")


def _fields(body: Body) -> tuple:
    """Body → flat tuple of struct fields (not the header)."""
    if isinstance(body, Setpoint):
        f = (*body.pos, *body.vel, *body.acc, body.yaw, body.t)
        _finite(f, "setpoint")
        return (*f, int(body.flags))
    if isinstance(body, Telemetry):
        f = (
            *body.pos, *body.vel, *body.euler, *body.d_hat, *body.ref_pos,
            body.thrust, body.thrust_norm, body.loop_hz, body.loop_err_p99_us,
            body.battery_v, body.setpoint_age, body.fc_age,
        )  # fmt: skip
        _finite(f, "telemetry")
        return (
            *f, int(body.overruns), int(body.custom_mode), int(body.flags),
            int(body.supervisor), int(body.battery_pct),
        )  # fmt: skip
    if isinstance(body, Observer):
        f = (*body.force, *body.torque, body.w3)
        _finite(f, "observer")
        return f
    if isinstance(body, Command):
        f = (body.p1, body.p2, body.p3)
        _finite(f, "command")
        return (int(CommandCode(body.code)), *f)
    if isinstance(body, Ack):
        return (int(body.cmd_seq), int(CommandCode(body.code)), int(body.result))
    if isinstance(body, SimTime):
        if body.t_ns < 0 or body.mission_ns < -1:
            raise FieldError(f"sim time: t_ns {body.t_ns} < 0 or mission_ns {body.mission_ns} < -1")
        return (int(body.t_ns), int(body.mission_ns))
    raise FieldError(f"cannot encode {type(body).__name__}")


def encode_pose(pos: Vec3, quat: Quat, *, src: int, seq: int, stamp_ns: int) -> bytes:
    """``encode(Pose(pos, quat), ...)`` without building the Pose (the relay's hot path: 30
    bodies a frame, 120 frames a second)."""
    f = (*pos, *quat)
    _finite(f, "pose")
    try:
        return _POSE.pack(MAGIC, _POSE_TYPE, _POSE_VERSION, src, seq & 0xFFFFFFFF, stamp_ns, *f)
    except (struct.error, OverflowError) as exc:
        raise FieldError(f"POSE: field out of range: {exc}") from exc


def encode(body: Body, *, src: int, seq: int, stamp_ns: int) -> bytes:
    """One message → bytes; raises :class:`CodecError` rather than send NaN or bad fields."""
    if type(body) is Pose:
        return encode_pose(body.pos, body.quat, src=src, seq=seq, stamp_ns=stamp_ns)
    t = _TYPE_OF.get(type(body))
    if t is None:
        raise FieldError(f"cannot encode {type(body).__name__}")
    head = (MAGIC, int(t), _VERSION[t], src, seq & 0xFFFFFFFF, stamp_ns)
    try:
        if t is MsgType.EVENT:
            assert isinstance(body, Event)
            text = body.text.encode("utf-8")[:MAX_TEXT]
            text = text.decode("utf-8", "ignore").encode("utf-8")  # never cut a code point
            return (
                _FULL[t].pack(
                    *head, int(body.severity), int(body.source), int(body.code), len(text)
                )
                + text
            )
        if t is MsgType.POSE_FRAME:
            assert isinstance(body, PoseFrame)
            return _FULL[t].pack(*head, body.frame, len(body.bodies)) + _frame_bodies(body)
        return _FULL[t].pack(*head, *_fields(body))
    except (struct.error, OverflowError) as exc:
        raise FieldError(f"{t.name}: field out of range: {exc}") from exc


def _frame_bodies(body: PoseFrame) -> bytes:
    if len(body.bodies) > MAX_FRAME_BODIES:
        raise FieldError(f"pose frame: {len(body.bodies)} bodies > {MAX_FRAME_BODIES}")
    out = []
    pack = FRAME_BODY.pack
    for b in body.bodies:
        f = (*b.pos, *b.quat)
        _finite(f, f"pose frame body {b.id}")
        out.append(pack(b.id, 1 if b.valid else 0, *f))
    return b"".join(out)


def _check_quat(q: Quat) -> None:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if abs(n - 1.0) > 1e-3:
        raise FieldError(f"pose: quaternion norm {n:.6g} is not 1")


def peek_header(data: bytes) -> Header:
    """Validate and return the header only (magic, type, version, size)."""
    n = len(data)
    if n < HEADER_SIZE:
        raise SizeError(f"truncated: {n} bytes < header {HEADER_SIZE}")
    magic, t, version, src, seq, stamp = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise BadMagicError(f"bad magic 0x{magic:02x} (want 0x{MAGIC:02x})")
    try:
        mt = MsgType(t)
    except ValueError as exc:
        raise UnknownTypeError(f"unknown message type {t}") from exc
    if version != _VERSION[mt]:
        raise VersionError(f"{mt.name} version {version} not supported (want {_VERSION[mt]})")
    size = SIZES[mt]
    if mt is MsgType.EVENT:
        if n < size:
            raise SizeError(f"EVENT truncated: {n} bytes < {size}")
        text_len = data[size - 1]
        if text_len > MAX_TEXT:
            raise FieldError(f"EVENT text length {text_len} > {MAX_TEXT}")
        size += text_len
    elif mt is MsgType.POSE_FRAME:
        if n < size:
            raise SizeError(f"POSE_FRAME truncated: {n} bytes < {size}")
        count = int.from_bytes(data[size - 2 : size], "little")
        if count > MAX_FRAME_BODIES:
            raise FieldError(f"POSE_FRAME: {count} bodies > {MAX_FRAME_BODIES}")
        size += count * FRAME_BODY.size
    if n != size:
        kind = "truncated" if n < size else "oversize"
        raise SizeError(f"{mt.name} {kind}: {n} bytes, want {size}")
    return Header(mt, version, src, seq, stamp)


def decode(data: bytes | bytearray | memoryview, expect: type | None = None) -> tuple[Header, Body]:
    """Bytes → (header, body), or a :class:`CodecError` subclass naming what is wrong."""
    data = bytes(data)
    h = peek_header(data)
    t = h.type
    if expect is not None and _TYPE_OF.get(expect) is not t:
        raise WrongTypeError(f"got {t.name}, expected {getattr(expect, '__name__', expect)}")
    v = _BODY[t].unpack_from(data, HEADER_SIZE)
    body: Body
    if t is MsgType.POSE:
        _finite(v, "pose")
        q = (v[3], v[4], v[5], v[6])
        _check_quat(q)
        body = Pose((v[0], v[1], v[2]), q)
    elif t is MsgType.SETPOINT:
        _finite(v[:11], "setpoint")
        body = Setpoint(v[0:3], v[3:6], v[6:9], v[9], v[10], v[11])
    elif t is MsgType.TELEMETRY:
        _finite(v[:22], "telemetry")
        try:
            sup = SupervisorState(v[25])
        except ValueError as exc:
            raise FieldError(f"telemetry: unknown supervisor state {v[25]}") from exc
        body = Telemetry(
            v[0:3], v[3:6], v[6:9], v[9:12], v[12:15], v[15], v[16], v[17], v[18], v[19],
            v[20], v[21], v[22], v[23], v[24], sup, v[26],
        )  # fmt: skip
    elif t is MsgType.OBSERVER:
        _finite(v, "observer")
        body = Observer(v[0:3], v[3:6], v[6])
    elif t is MsgType.EVENT:
        severity, source, code, n = v
        if severity > 7:
            raise FieldError(f"event: severity {severity} > 7")
        try:
            src_e, code_e = EventSource(source), EventCode(code)
        except ValueError as exc:
            raise FieldError(f"event: {exc}") from exc
        start = SIZES[t]
        try:
            text = data[start : start + n].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise FieldError(f"event: text is not UTF-8: {exc}") from exc
        body = Event(severity, code_e, text, src_e)
    elif t is MsgType.COMMAND:
        _finite(v[1:], "command")
        try:
            code = CommandCode(v[0])
        except ValueError as exc:
            raise FieldError(f"command: unknown code {v[0]}") from exc
        body = Command(code, v[1], v[2], v[3])
    elif t is MsgType.POSE_FRAME:
        bodies = []
        for i, valid, *f in FRAME_BODY.iter_unpack(data[SIZES[t] :]):
            _finite(f, f"pose frame body {i}")
            if valid > 1:
                raise FieldError(f"pose frame body {i}: valid flag {valid}")
            q = (f[3], f[4], f[5], f[6])
            if valid:
                _check_quat(q)
            bodies.append(FrameBody(i, (f[0], f[1], f[2]), q, bool(valid)))
        body = PoseFrame(tuple(bodies), v[0])
    elif t is MsgType.SIM_TIME:
        if v[0] < 0 or v[1] < -1:
            raise FieldError(f"sim time: t_ns {v[0]} < 0 or mission_ns {v[1]} < -1")
        body = SimTime(v[0], v[1])
    else:  # ACK
        try:
            code = CommandCode(v[1])
        except ValueError as exc:
            raise FieldError(f"ack: unknown command code {v[1]}") from exc
        body = Ack(v[0], code, v[2])
    return h, body


class Stamper:
    """Numbers and stamps the messages of one sender on one key: ``seq`` 0, 1, 2, ..."""

    def __init__(self, src: int, clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.src = src
        self.seq = 0
        self._clock = clock_ns

    def encode(self, body: Body) -> bytes:
        out = encode(body, src=self.src, seq=self.seq, stamp_ns=self._clock())
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        return out
