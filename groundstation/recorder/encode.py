"""Message encoders: Python values to the JSON bytes of one MCAP message.

They run on the recorder's writer thread, never on the caller's. The hot ones (poses, setpoints,
telemetry, observer estimates: thousands a second) fill a ``%``-format template, ~4x cheaper than
``json.dumps`` of a dict. Floats are written with 9 significant digits, exact for every value that
travelled the bus (float32) and sub-micrometre for positions; times keep full precision; a
non-finite float becomes ``null`` (JSON has no NaN). Encoders take duck-typed objects (the bus
codec's dataclasses and the API's pydantic models fit), so this package imports no other shell.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
from collections.abc import Callable
from typing import Any

Encoder = Callable[[Any, int], Any]
"""encoder(value, log_time_ns) -> the message's bytes, or a list of (topic, log_time_ns, bytes)
for several messages from one value (topic "" is the item's own)."""

_G = "%.9g"
_TS = '"timestamp":{"sec":%d,"nsec":%d}'
_XYZ = '{"x":%.9g,"y":%.9g,"z":%.9g}'
_Q = '{"x":%.9g,"y":%.9g,"z":%.9g,"w":%.9g}'
_V = "[%.9g,%.9g,%.9g]"


_isfinite = math.isfinite
_NS = 1_000_000_000


def _lit(v: float) -> str:
    v = float(v)
    return repr(v) if math.isfinite(v) else "null"


class Template:
    """A ``%`` template: integer slots first, then float slots (``%.9g``, or ``%.17g`` for full
    precision), then ``%s``/``%d`` slots for ready-made values (``tail``). ``fast`` is the
    template as bytes, for finite floats (hot encoders use it inline); calling the template
    writes a non-finite float as ``null``."""

    __slots__ = ("_safe", "fast")

    def __init__(self, text: str) -> None:
        self.fast = text.encode()
        self._safe = text.replace(_G, "%s").replace("%.17g", "%s")

    def __call__(self, ints: tuple, floats: tuple, tail: tuple = ()) -> bytes:
        if _isfinite(sum(floats)):
            return self.fast % (*ints, *floats, *tail)
        return (self._safe % (*ints, *map(_lit, floats), *tail)).encode()


def sec_nsec(t_ns: int) -> tuple[int, int]:
    """Foxglove's time: whole seconds and nanoseconds."""
    return divmod(int(t_ns), 1_000_000_000)


# --- poses ----------------------------------------------------------------------------------------

_POSE_BODY = _TS + ',"frame_id":"world","pose":{"position":' + _XYZ + ',"orientation":' + _Q + "}"
_POSE = Template("{" + _POSE_BODY + "}")
_POSE_OUT = Template("{" + _POSE_BODY + ',"stamp_ns":%d,"seq":%d}')
_POSE_F, _POSE_OUT_F = _POSE.fast, _POSE_OUT.fast


def pose(value: tuple, t_ns: int) -> bytes:
    """``(pos, quat_wxyz)`` → foxglove.PoseInFrame stamped at ``t_ns``."""
    p, q = value
    f = (p[0], p[1], p[2], q[1], q[2], q[3], q[0])
    if _isfinite(sum(f)):
        return _POSE_F % (*divmod(t_ns, _NS), *f)
    return _POSE(divmod(t_ns, _NS), f)


def pose_out(value: tuple, t_ns: int) -> bytes:
    """``(pos, quat_wxyz, stamp_ns, seq)`` → foxglove.PoseInFrame stamped at the measurement time
    ``stamp_ns`` (what the companion was told), with the bus sequence number."""
    p, q, stamp, seq = value
    f = (p[0], p[1], p[2], q[1], q[2], q[3], q[0])
    if _isfinite(sum(f)):
        return _POSE_OUT_F % (*divmod(stamp, _NS), *f, stamp, seq)
    return _POSE_OUT(divmod(stamp, _NS), f, (int(stamp), int(seq)))


_PART = Template('{"position":' + _XYZ + ',"orientation":' + _Q + "}")
_PART_F = _PART.fast
_HEAD = ("{" + _TS + ',"frame_id":"world","pose":').encode()
_TAIL = b',"stamp_ns":%d,"seq":%d}'


def pose_pair(value: tuple, t_ns: int) -> list[tuple[str, int, bytes]]:
    """``(topic_out, pos, quat_wxyz, stamp_ns, seq)`` → the pose_in message (stamped ``t_ns``)
    and the pose_out one (stamped ``stamp_ns``), the pose's numbers formatted once."""
    topic_out, p, q, stamp, seq = value
    f = (p[0], p[1], p[2], q[1], q[2], q[3], q[0])
    part = _PART_F % f if _isfinite(sum(f)) else _PART((), f)
    return [
        ("", t_ns, _HEAD % divmod(t_ns, _NS) + part + b"}"),
        (topic_out, t_ns, _HEAD % divmod(stamp, _NS) + part + _TAIL % (stamp, seq)),
    ]


# --- bus streams ----------------------------------------------------------------------------------

_SETPOINT = Template(
    '{"pos":' + _V + ',"vel":' + _V + ',"acc":' + _V + ',"yaw":%.9g,"t":%.17g,"flags":%d}'
)
_SETPOINT_F = _SETPOINT.fast


def setpoint(sp: Any, t_ns: int) -> bytes:
    """A setpoint (``pos, vel, acc, yaw, t, flags`` as the bus codec's ``Setpoint``); the mission
    time ``t`` keeps full precision (an hour-long flight needs more than 9 digits)."""
    p, v, a = sp.pos, sp.vel, sp.acc
    f = (p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2], sp.yaw, sp.t)
    if _isfinite(sum(f)):
        return _SETPOINT_F % (*f, sp.flags)
    return _SETPOINT((), f, (int(sp.flags),))


_TEL_VEC = ("pos", "vel", "euler", "d_hat", "ref_pos")
_TEL_NUM = ("thrust", "thrust_norm", "loop_hz", "loop_err_p99_us", "battery_v")
_TEL_NUM += ("setpoint_age", "fc_age")
_TEL_INT = ("overruns", "custom_mode", "flags", "supervisor", "battery_pct")
_TELEMETRY = Template(
    "{"
    + ",".join([f'"{k}":{_V}' for k in _TEL_VEC] + [f'"{k}":{_G}' for k in _TEL_NUM])
    + ","
    + ",".join(f'"{k}":%d' for k in _TEL_INT)
    + "}"
)


def telemetry(tel: Any, t_ns: int) -> bytes:
    """A companion's telemetry (the bus codec's ``Telemetry`` fields)."""
    f = (*tel.pos, *tel.vel, *tel.euler, *tel.d_hat, *tel.ref_pos, tel.thrust, tel.thrust_norm)
    f += (tel.loop_hz, tel.loop_err_p99_us, tel.battery_v, tel.setpoint_age, tel.fc_age)
    i = (tel.overruns, tel.custom_mode, tel.flags, tel.supervisor, tel.battery_pct)
    if _isfinite(sum(f)):
        return _TELEMETRY_F % (*f, *i)
    return _TELEMETRY((), f, i)


_OBSERVER = Template('{"force":' + _V + ',"torque":' + _V + ',"w3":%.9g}')


def observer(obs: Any, t_ns: int) -> bytes:
    """Disturbance estimates (``force``, ``torque``, ``w3``)."""
    f = (*obs.force, *obs.torque, obs.w3)
    if _isfinite(sum(f)):
        return _OBSERVER_F % f
    return _OBSERVER((), f)


_TELEMETRY_F, _OBSERVER_F = _TELEMETRY.fast, _OBSERVER.fast


# --- low-rate messages (json.dumps) ---------------------------------------------------------------


def _plain(v: Any) -> Any:
    """JSON-able form of numpy values, enums, tuples, dataclasses and pydantic models, with
    non-finite floats as None."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, bool | int | str) or v is None:
        return int(v) if isinstance(v, enum.IntEnum) else v
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if hasattr(v, "model_dump"):
        return _plain(v.model_dump(mode="json"))
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if hasattr(v, "tolist"):  # numpy arrays and scalars
        return _plain(v.tolist())
    if isinstance(v, enum.Enum):
        return _plain(v.value)
    raise TypeError(f"cannot record a {type(v).__name__} as JSON")


def dumps(v: Any) -> bytes:
    """Compact JSON of any value :func:`_plain` accepts."""
    return json.dumps(_plain(v), separators=(",", ":"), allow_nan=False).encode()


def json_value(v: Any, t_ns: int) -> bytes:
    """``bytes`` (already JSON) as they are, ``str`` as UTF-8, pydantic models by their own
    serialiser, anything else through :func:`dumps`."""
    if isinstance(v, bytes | bytearray | memoryview):
        return bytes(v)
    if isinstance(v, str):
        return v.encode()
    if hasattr(v, "model_dump_json"):
        return v.model_dump_json().encode()
    return dumps(v)


def _name(v: Any) -> str:
    """A string enum by its value (the API's states and events), another enum by its name in
    lower case (``CommandCode.TAKEOFF`` → ``takeoff``), anything else as ``str``."""
    if isinstance(v, enum.Enum):
        return v.value if isinstance(v.value, str) else v.name.lower()
    return str(v)


def log_level(severity: int) -> int:
    """MAV_SEVERITY (0 emergency .. 7 debug) → foxglove.Log level (5 fatal .. 1 debug)."""
    s = int(severity)
    return 5 if s <= 2 else 4 if s == 3 else 3 if s == 4 else 2 if s <= 6 else 1


def event(value: tuple, t_ns: int) -> bytes:
    """``(name, event)`` → foxglove.Log; ``event`` has ``severity``, ``code``, ``text`` and
    ``source`` (the bus codec's ``Event`` and the API's ``StationEvent`` both do)."""
    name, ev = value
    sec, nsec = sec_nsec(t_ns)
    code = ev.code
    text = ev.text or _name(code)
    body = {
        "timestamp": {"sec": sec, "nsec": nsec},
        "level": log_level(ev.severity),
        "message": text,
        "name": name,
        "file": "",
        "line": 0,
        "severity": int(ev.severity),
        "code": code.name if isinstance(code, enum.Enum) else code,
        "source": _name(getattr(ev, "source", "")),
    }
    for k in ("seq", "t", "drone"):  # a station event's own (the console's replay reads them)
        v = getattr(ev, k, None)
        if v is not None:
            body[k] = v
    return dumps(body)


def command(value: tuple, t_ns: int) -> bytes:
    """``(seq, command)``; ``command`` has ``code, p1, p2, p3``."""
    seq, cmd = value
    code = cmd.code
    return dumps(
        {
            "seq": seq,
            "code": int(code),
            "name": _name(code),
            "p1": cmd.p1,
            "p2": cmd.p2,
            "p3": cmd.p3,
        }
    )


def ack(a: Any, t_ns: int) -> bytes:
    """An ack: ``cmd_seq, code, result`` (MAV_RESULT)."""
    return dumps(
        {"cmd_seq": a.cmd_seq, "code": int(a.code), "name": _name(a.code), "result": int(a.result)}
    )


def _maybe_json(raw: Any) -> Any:
    if isinstance(raw, bytearray | memoryview):
        raw = bytes(raw)
    if isinstance(raw, bytes | str):
        try:
            return json.loads(raw) if raw else None
        except ValueError:
            return bytes(raw).decode("utf-8", "replace") if not isinstance(raw, str) else raw
    return raw


def api_call(value: tuple, t_ns: int) -> bytes:
    """``(verb, request, reply, seconds)``; request and reply as bytes/str (JSON where they
    parse, else kept as text) or values."""
    verb, request, reply, seconds = value
    return dumps(
        {
            "verb": str(verb),
            "request": _maybe_json(request),
            "reply": _maybe_json(reply),
            "seconds": seconds,
        }
    )


def transition(value: tuple, t_ns: int) -> bytes:
    """``(from_state, to_state, event, reason)`` (enums by their names)."""
    a, b, ev, reason = value
    return dumps({"from": _name(a), "to": _name(b), "event": _name(ev), "reason": str(reason)})


def mission(value: tuple, t_ns: int) -> bytes:
    """``(name, text)`` → the mission text with its SHA-256 (the file's exact bytes)."""
    name, text = value
    raw = text.encode() if isinstance(text, str) else bytes(text)
    return dumps(
        {
            "name": name,
            "sha256": hashlib.sha256(raw).hexdigest(),
            "text": raw.decode("utf-8", "replace"),
        }
    )
