"""Shared helpers of the recorder tests: a message of every topic type, and a recording of them."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.bus import api
from groundstation.bus import codec as c
from groundstation.recorder import Recorder, SceneFrame

T0 = 1_797_000_000_123_456_789
"""A log time (UNIX ns) with every digit significant."""

TEL = c.Telemetry(
    pos=(1.25, -0.5, 1.75),
    vel=(0.1, 0.0, -0.2),
    euler=(0.01, -0.02, 1.5),
    d_hat=(0.3, -0.1, -9.5),
    ref_pos=(1.2, -0.5, 1.8),
    thrust=10.5,
    thrust_norm=0.42,
    loop_hz=399.5,
    loop_err_p99_us=35.0,
    battery_v=16.2,
    setpoint_age=0.012,
    fc_age=0.0025,
    overruns=3,
    custom_mode=4,
    flags=c.TEL_ARMED | c.TEL_FC_LINK,
    supervisor=c.SupervisorState.TRACKING,
    battery_pct=87,
)
SETPOINT = c.Setpoint((1.0, 2.0, 1.5), (0.1, 0.2, 0.0), (0.0, 0.0, 0.5), 0.25, 3600.123456789, 1)
OBSERVER = c.Observer((0.5, -0.25, -9.0), (0.01, 0.02, -0.03), 12.0)
EVENT = c.Event(4, c.EventCode.SETPOINT_STALE, "setpoints stale for 0.5 s")
COMMAND = c.Command(c.CommandCode.TAKEOFF, 0.5)
ACK = c.Ack(17, c.CommandCode.TAKEOFF, 0)
STATION_EVENT = api.StationEvent(
    seq=3,
    t=12.5,
    wall=1.797e9,
    severity=3,
    source="mocap",
    code="lost",
    text="body 2 lost",
    drone=2,
)


def write_every_topic(rec: Recorder, t: int = T0) -> dict[str, object]:
    """One message of every kind; returns {topic: what was recorded} for the checks."""
    pos, quat = (1.0, 2.0, 3.0), (0.5, 0.5, -0.5, 0.5)
    rec.pose_in(1, t, pos, quat)
    rec.pose_out(1, t + 1, pos, quat, t - 4_000_000, 42)
    rec.payload_pose(t, (0.5, 0.0, 0.2))
    rec.setpoint(1, t, SETPOINT)
    rec.telemetry(1, t, TEL)
    rec.observer(1, t, OBSERVER)
    rec.drone_event(1, t, EVENT)
    rec.command(1, t, 17, COMMAND)
    rec.ack(1, t, ACK)
    rec.api(t, "status", b"", b'{"ok": true, "state": "IDLE"}', 0.002)
    rec.decision(t, {"id": 1, "kind": "formation", "accepted": False, "reasons": ["too close"]})
    rec.transition(t, "IDLE", "PREFLIGHT", "PREFLIGHT", "operator")
    rec.preflight(t, {"ok": True, "items": [{"name": "link", "result": "pass"}]})
    rec.status(t, {"state": "IDLE", "drones": 3})
    rec.station_event(t, STATION_EVENT)
    rec.mission(t, "exp1.yaml", "version: 1\nname: exp1\n")
    rec.scene(t, SceneFrame({1: (0, 0, 1), 2: (1, 0, 1)}, (0.5, 0, 0.2), taut={2: False}))
    return {"pos": pos, "quat": quat}


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    """A closed recording holding one message of every topic type."""
    path = tmp_path / "every.mcap"
    with Recorder(path, metadata={"team": "team1"}) as rec:
        write_every_topic(rec)
    return path
