"""A fast-time evaluation's flight log (``groundstation evaluate --mcap``) as a recording.

The same topics as a real flight where they mean the same thing, so one set of tools reads both:
``/drone/<id>/pose_in`` (the simulated truth, where a real flight has its mocap),
``/drone/<id>/setpoint`` (the reference x_id, ẋ_id), ``/drone/<id>/telemetry`` (the controller's
position estimate, attitude, D̂, commanded thrust), ``/drone/<id>/observer`` (D̂ and D̂_η),
``/payload/pose_in``, ``/scene`` and ``/mission``; plus ``/drone/<id>/sim`` for what only a
simulation knows (cable tension, wind speed, the true disturbance, the commanded attitude).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from groundstation.core.frames import euler_to_quat
from groundstation.recorder import encode, topics
from groundstation.recorder.mcapfile import McapWriter
from groundstation.recorder.scene import SceneFrame, scene
from groundstation.recorder.schemas import schema_for_topic

_V = encode.Template("[%.9g,%.9g,%.9g]")
_SETPOINT = encode.Template('{"pos":[%.9g,%.9g,%.9g],"vel":[%.9g,%.9g,%.9g],"t":%.9g}')
_TEL = encode.Template(
    '{"pos":[%.9g,%.9g,%.9g],"euler":[%.9g,%.9g,%.9g],"d_hat":[%.9g,%.9g,%.9g],'
    '"ref_pos":[%.9g,%.9g,%.9g],"thrust":%.9g}'
)
_OBS = encode.Template('{"force":[%.9g,%.9g,%.9g],"torque":[%.9g,%.9g,%.9g]}')
_SIM = encode.Template(
    '{"euler_cmd":[%.9g,%.9g,%.9g],"tension":%.9g,"wind_speed":%.9g,'
    '"force_dist_true":[%.9g,%.9g,%.9g]}'
)


class _Out:
    """A writer with channels registered per topic on first use."""

    def __init__(self, w: McapWriter) -> None:
        self.w = w
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.count = 0

    def add(self, topic: str, t_ns: int, data: bytes) -> None:
        ch = self.channels.get(topic)
        if ch is None:
            s = schema_for_topic(topic)
            sid = self.schemas.get(s.name)
            if sid is None:
                sid = self.schemas[s.name] = self.w.register_schema(s.name, "jsonschema", s.data)
            ch = self.channels[topic] = self.w.register_channel(topic, "json", sid)
        self.w.add_message(ch, t_ns, data, t_ns)
        self.count += 1


def write_flight_log(
    path: str | Path,
    log: Any,
    *,
    start_ns: int = 0,
    mission_name: str = "",
    mission_text: str | None = None,
    scene_hz: float = 10.0,
    payload_radius: float = 0.1,
    metadata: dict[str, str] | None = None,
) -> int:
    """Write ``log`` (a :class:`groundstation.evaluate.log.FlightLog`) to ``path`` as MCAP;
    log time is ``start_ns`` + the simulated time (default: from the UNIX epoch, so the same run
    gives the same bytes). Returns the number of messages."""
    ids = [int(i) for i in (log.drone_ids or range(1, log.n + 1))]
    t = np.asarray(log.t, dtype=float)
    t_ns = (start_ns + np.round(t * 1e9)).astype(np.int64).tolist()
    quat = euler_to_quat(log.euler)  # (T, n, 4) w, x, y, z
    pos = log.pos.tolist()
    q = quat.tolist()
    ref, vel = log.ref_pos.tolist(), log.ref_vel.tolist()
    est, eul, fde, thr = (
        log.est_pos.tolist(),
        log.euler.tolist(),
        log.force_dist_est.tolist(),
        (log.thrust_cmd.tolist()),
    )
    tde, ecmd = log.torque_dist_est.tolist(), log.euler_cmd.tolist()
    ten, wind, fdt = log.tension.tolist(), log.wind_speed.tolist(), log.force_dist_true.tolist()
    pay = log.payload_pos.tolist()
    names = {i: {leaf: topics.drone(i, leaf) for leaf in topics.DRONE_LEAVES} for i in ids}
    n_pay = int(log.payload_pos.shape[1])
    pay_topics = [topics.PAYLOAD_POSE if b == 0 else f"/payload/{b}/pose_in" for b in range(n_pay)]
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    next_scene = t[0] if len(t) else 0.0
    with open(out, "wb") as f:
        w = McapWriter(f, chunk_size=1024 * 1024)
        w.start()
        w.add_metadata(
            "groundstation",
            {"source": "groundstation evaluate", "mission": mission_name, **(metadata or {})},
        )
        o = _Out(w)
        if mission_text is not None:
            o.add(
                topics.MISSION,
                t_ns[0] if t_ns else start_ns,
                encode.mission((mission_name, mission_text), 0),
            )
        for k, tk in enumerate(t_ns):
            for j, i in enumerate(ids):
                n = names[i]
                o.add(n["pose_in"], tk, encode.pose((pos[k][j], q[k][j]), tk))
                o.add(n["setpoint"], tk, _SETPOINT((), (*ref[k][j], *vel[k][j], t[k])))
                o.add(
                    n["telemetry"],
                    tk,
                    _TEL((), (*est[k][j], *eul[k][j], *fde[k][j], *ref[k][j], thr[k][j])),
                )
                o.add(n["observer"], tk, _OBS((), (*fde[k][j], *tde[k][j])))
                o.add(n["sim"], tk, _SIM((), (*ecmd[k][j], ten[k][j], wind[k][j], *fdt[k][j])))
            for b, topic in enumerate(pay_topics):
                o.add(topic, tk, encode.pose((pay[k][b], (1.0, 0.0, 0.0, 0.0)), tk))
            if scene_hz > 0 and t[k] >= next_scene:
                next_scene += 1.0 / scene_hz
                frame = SceneFrame(
                    {i: pos[k][j] for j, i in enumerate(ids)},
                    pay[k][0] if pay_topics else None,
                    quats={i: q[k][j] for j, i in enumerate(ids)},
                    taut={i: ten[k][j] > 0 for j, i in enumerate(ids)},
                    payload_radius=payload_radius,
                )
                o.add(topics.SCENE, tk, scene(frame, tk))
        w.finish()
    return o.count
