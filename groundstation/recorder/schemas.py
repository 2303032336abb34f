"""JSON schemas of the recorded messages, and which one a topic gets.

Foxglove's well-known schemas are named as Foxglove names them (``foxglove.PoseInFrame``,
``foxglove.SceneUpdate``, ``foxglove.Log``) with ``jsonschema`` encoding, so a standard viewer draws
poses and scenes and lists events without any plug-in. The schemas below describe the fields this
recorder writes (a subset of Foxglove's, plus a few extra fields a viewer ignores). Everything else
has a ``groundstation.*`` schema of its own.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from typing import Any


@dataclass(frozen=True, eq=False)
class Schema:
    """A message schema: its name and the JSON schema (a dict) of its messages (hashed by
    identity: one object per schema)."""

    name: str
    body: dict[str, Any]

    @property
    def data(self) -> bytes:
        return _dump(self)


@cache
def _dump(schema: Schema) -> bytes:
    return json.dumps({"title": schema.name, **schema.body}, separators=(",", ":")).encode()


def _obj(props: dict[str, Any], required: tuple[str, ...] = (), **extra: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object", "properties": props, **extra}
    if required:
        out["required"] = list(required)
    return out


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_VEC = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3, "description": "x, y, z"}
TIME = _obj({"sec": _INT, "nsec": _INT}, ("sec", "nsec"), title="time")
XYZ = _obj({"x": _NUM, "y": _NUM, "z": _NUM}, ("x", "y", "z"), title="foxglove.Vector3")
QUAT = _obj(
    {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}, ("x", "y", "z", "w"), title="foxglove.Quaternion"
)
POSE = _obj(
    {"position": XYZ, "orientation": QUAT}, ("position", "orientation"), title="foxglove.Pose"
)
COLOR = _obj({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}, ("r", "g", "b", "a"))

POSE_IN_FRAME = Schema(
    "foxglove.PoseInFrame",
    _obj(
        {
            "timestamp": TIME,
            "frame_id": _STR,
            "pose": POSE,
            "stamp_ns": {**_INT, "description": "measurement time on the bus (pose_out)"},
            "seq": _INT,
        },
        ("timestamp", "frame_id", "pose"),
        description="A pose in the world frame (ENU, metres)",
    ),
)

LOG = Schema(
    "foxglove.Log",
    _obj(
        {
            "timestamp": TIME,
            "level": {
                "type": "integer",
                "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal",
            },
            "message": _STR,
            "name": _STR,
            "file": _STR,
            "line": _INT,
            "severity": {**_INT, "description": "MAV_SEVERITY 0 (emergency) .. 7 (debug)"},
            "code": {"description": "event code (number or name)"},
            "source": {"description": "companion, flight controller or station"},
        },
        ("timestamp", "level", "message", "name", "file", "line"),
    ),
)

_PRIM_POSE = {"pose": POSE, "color": COLOR}
_UNUSED = ("arrows", "cylinders", "triangles", "texts", "models")
"""SceneEntity primitives the recorder writes empty."""
SCENE_UPDATE = Schema(
    "foxglove.SceneUpdate",
    _obj(
        {
            "deletions": {
                "type": "array",
                "items": _obj({"timestamp": TIME, "type": _INT, "id": _STR}),
            },
            "entities": {
                "type": "array",
                "items": _obj(
                    {
                        "timestamp": TIME,
                        "frame_id": _STR,
                        "id": _STR,
                        "lifetime": _obj({"sec": _INT, "nsec": _INT}),
                        "frame_locked": _BOOL,
                        "metadata": {"type": "array", "items": _obj({"key": _STR, "value": _STR})},
                        **{k: {"type": "array"} for k in _UNUSED},
                        "cubes": {"type": "array", "items": _obj({**_PRIM_POSE, "size": XYZ})},
                        "spheres": {"type": "array", "items": _obj({**_PRIM_POSE, "size": XYZ})},
                        "lines": {
                            "type": "array",
                            "items": _obj(
                                {
                                    **_PRIM_POSE,
                                    "type": {**_INT, "description": "0 strip, 1 loop, 2 list"},
                                    "thickness": _NUM,
                                    "scale_invariant": _BOOL,
                                    "points": {"type": "array", "items": XYZ},
                                    "colors": {"type": "array", "items": COLOR},
                                    "indices": {"type": "array", "items": _INT},
                                }
                            ),
                        },
                    },
                    ("timestamp", "frame_id", "id"),
                ),
            },
        },
        ("deletions", "entities"),
    ),
)

SETPOINT = Schema(
    "groundstation.Setpoint",
    _obj(
        {"pos": _VEC, "vel": _VEC, "acc": _VEC, "yaw": _NUM, "t": _NUM, "flags": _INT},
        ("pos",),
        description="One drone's reference x_d, v_d, a_d, yaw (eq. 8) at mission time t",
    ),
)
TELEMETRY = Schema(
    "groundstation.Telemetry",
    _obj(
        {
            **{k: _VEC for k in ("pos", "vel", "euler", "d_hat", "ref_pos")},
            **{
                k: _NUM
                for k in (
                    "thrust",
                    "thrust_norm",
                    "loop_hz",
                    "loop_err_p99_us",
                    "battery_v",
                    "setpoint_age",
                    "fc_age",
                )
            },
            **{k: _INT for k in ("overruns", "custom_mode", "flags", "supervisor", "battery_pct")},
        },
        ("pos",),
        description="The companion's view of its drone (bus Telemetry)",
    ),
)
OBSERVER = Schema(
    "groundstation.Observer",
    _obj(
        {"force": _VEC, "torque": _VEC, "w3": _NUM},
        ("force",),
        description="Force D̂ (N, world, eq. 25) and torque D̂_η (eq. 38) estimates",
    ),
)
COMMAND = Schema(
    "groundstation.Command",
    _obj({"seq": _INT, "code": _INT, "name": _STR, "p1": _NUM, "p2": _NUM, "p3": _NUM}, ("code",)),
)
ACK = Schema(
    "groundstation.Ack",
    _obj({"cmd_seq": _INT, "code": _INT, "name": _STR, "result": _INT}, ("cmd_seq", "result")),
)
API_CALL = Schema(
    "groundstation.ApiCall",
    _obj(
        {"verb": _STR, "request": {}, "reply": {}, "seconds": _NUM},
        ("verb",),
        description="One API request and the station's reply (both as JSON where they parse)",
    ),
)
TRANSITION = Schema(
    "groundstation.Transition",
    _obj({"from": _STR, "to": _STR, "event": _STR, "reason": _STR}, ("from", "to")),
)
SIM = Schema(
    "groundstation.SimTruth",
    _obj(
        {"euler_cmd": _VEC, "tension": _NUM, "wind_speed": _NUM, "force_dist_true": _VEC},
        description="Fast-time evaluation only: commanded attitude, cable tension (N), wind "
        "speed at the drone (m/s), the world's total disturbance force (N, eq. 11)",
    ),
)
MISSION = Schema(
    "groundstation.Mission",
    _obj({"name": _STR, "sha256": _STR, "text": _STR}, ("sha256", "text")),
)
JSON = Schema("groundstation.Json", {"type": "object"})
"""Any JSON object (decisions, preflight reports, status: the API's own models)."""

_BY_LEAF = {
    "pose_in": POSE_IN_FRAME,
    "pose_out": POSE_IN_FRAME,
    "setpoint": SETPOINT,
    "telemetry": TELEMETRY,
    "observer": OBSERVER,
    "event": LOG,
    "command": COMMAND,
    "ack": ACK,
    "api": API_CALL,
    "transition": TRANSITION,
    "mission": MISSION,
    "sim": SIM,
    "scene": SCENE_UPDATE,
}


def schema_for_topic(topic: str) -> Schema:
    """The schema a topic's channel gets when the writer is not told: by its last path segment
    (``/drone/3/telemetry`` → Telemetry, ``/station/event`` → foxglove.Log), else any JSON."""
    return _BY_LEAF.get(topic.rsplit("/", 1)[-1], JSON)
