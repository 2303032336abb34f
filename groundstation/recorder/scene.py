"""The ``/scene`` topic: drones, payload and cables as one foxglove.SceneUpdate."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from groundstation.recorder.encode import dumps, sec_nsec

_DRONE = {"r": 0.15, "g": 0.45, "b": 0.9, "a": 1.0}
_PAYLOAD = {"r": 0.95, "g": 0.6, "b": 0.1, "a": 1.0}
_CABLE = {"r": 0.2, "g": 0.2, "b": 0.2, "a": 1.0}
_SLACK = {"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.6}
_IDENTITY = (1.0, 0.0, 0.0, 0.0)
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


@dataclass(frozen=True, slots=True)
class SceneFrame:
    """What one scene message shows. Positions world ENU (m); quaternions (w, x, y, z)."""

    drones: Mapping[int, Sequence[float]]
    payload: Sequence[float] | None = None
    quats: Mapping[int, Sequence[float]] = field(default_factory=dict)
    taut: Mapping[int, bool] = field(default_factory=dict)
    """Per drone: its cable taut (drawn dark) or slack (light); all taut when absent."""
    drone_size: float = 0.3
    payload_radius: float = 0.1


def _xyz(p: Sequence[float]) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _pose(p: Sequence[float], q: Sequence[float] = _IDENTITY) -> dict[str, Any]:
    w, x, y, z = (float(v) for v in q)
    return {"position": _xyz(p), "orientation": {"x": x, "y": y, "z": z, "w": w}}


def scene_dict(frame: SceneFrame, t_ns: int) -> dict[str, Any]:
    """The SceneUpdate: entity ``drone/<id>`` (a flat box each), ``payload`` (a sphere) and
    ``cables`` (a line list from each drone to the payload)."""
    sec, nsec = sec_nsec(t_ns)
    ts = {"sec": sec, "nsec": nsec}

    def entity(eid: str, **prims: Any) -> dict[str, Any]:
        # every field of foxglove.SceneEntity present (a JSON reader gets no protobuf defaults)
        return {
            "timestamp": ts,
            "frame_id": "world",
            "id": eid,
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False,
            "metadata": [],
            **{k: prims.get(k, []) for k in _PRIMITIVES},
        }

    s = frame.drone_size
    out = []
    for i, p in frame.drones.items():
        cube = {
            "pose": _pose(p, frame.quats.get(i, _IDENTITY)),
            "color": _DRONE,
            "size": {"x": s, "y": s, "z": s / 3},
        }
        out.append(entity(f"drone/{i}", cubes=[cube]))
    if frame.payload is not None:
        d = 2 * frame.payload_radius
        sphere = {"pose": _pose(frame.payload), "color": _PAYLOAD, "size": {"x": d, "y": d, "z": d}}
        out.append(entity("payload", spheres=[sphere]))
        lines = []
        for i, p in frame.drones.items():
            color = _CABLE if frame.taut.get(i, True) else _SLACK
            lines.append(
                {
                    "type": 2,
                    "pose": _pose((0, 0, 0)),
                    "thickness": 0.01,
                    "scale_invariant": False,
                    "points": [_xyz(p), _xyz(frame.payload)],
                    "color": color,
                    "colors": [],
                    "indices": [],
                }
            )
        out.append(entity("cables", lines=lines))
    return {"deletions": [], "entities": out}


def scene(frame: SceneFrame, t_ns: int) -> bytes:
    """Encoder of the ``/scene`` topic."""
    return dumps(scene_dict(frame, t_ns))
