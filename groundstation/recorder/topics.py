"""Topic names of a recording (the same for a real flight and a fast-time evaluation).

Per drone ``/drone/<id>/<leaf>`` with leaf one of :data:`DRONE_LEAVES`; the payload
``/payload/pose_in``; the station ``/station/<leaf>`` (:data:`STATION_LEAVES`); ``/mission`` and
``/scene``. The schema of each follows from its leaf (:func:`~groundstation.recorder.schemas.
schema_for_topic`).
"""

from __future__ import annotations

import re

DRONE_LEAVES = (
    "pose_in",  # mocap pose as received (foxglove.PoseInFrame)
    "pose_out",  # the pose relayed to the companion, stamped with its measurement time
    "setpoint",
    "telemetry",
    "observer",
    "event",  # foxglove.Log
    "command",
    "ack",
    "sim",  # evaluate only: simulated truths (tension, wind, true disturbance)
)
STATION_LEAVES = (
    "api",
    "decision",
    "transition",
    "preflight",
    "status",
    "event",
    "drones",
    "poses",
)
"""``drones`` and ``poses``: the station's 10 Hz DroneStates and 30 Hz PoseFrame streams as the
console received them (what ``console --replay`` plays)."""
PAYLOAD_POSE = "/payload/pose_in"
MISSION = "/mission"
SCENE = "/scene"

_DRONE = re.compile(r"^/drone/(\d+)/(\w+)$")


def drone(i: int, leaf: str) -> str:
    """``/drone/<i>/<leaf>``."""
    return f"/drone/{int(i)}/{leaf}"


def station(leaf: str) -> str:
    """``/station/<leaf>``."""
    return f"/station/{leaf}"


def parse_drone(topic: str) -> tuple[int, str] | None:
    """``/drone/3/telemetry`` → (3, "telemetry"); None for any other topic."""
    m = _DRONE.match(topic)
    return (int(m.group(1)), m.group(2)) if m else None
