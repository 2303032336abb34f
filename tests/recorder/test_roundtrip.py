"""Every topic type written by the Recorder comes back from read_messages with its values."""

from __future__ import annotations

import hashlib
import math
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from groundstation.bus import api
from groundstation.recorder import (
    ReadReport,
    Recorder,
    read_messages,
    recording_path,
    safe_name,
    schema_for_topic,
)
from tests.recorder.conftest import ACK, OBSERVER, SETPOINT, T0, TEL, write_every_topic


def _by_topic(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in read_messages(path):
        out.setdefault(m.topic, []).append(m)
    return out


def test_every_topic_round_trips(recording: Path) -> None:
    rep = ReadReport()
    msgs = {m.topic: m for m in read_messages(recording, rep)}
    assert rep.complete and not rep.stopped and rep.messages == 17
    assert rep.metadata == {"groundstation": {"team": "team1"}}
    expected_schema = {
        "/drone/1/pose_in": "foxglove.PoseInFrame",
        "/drone/1/pose_out": "foxglove.PoseInFrame",
        "/payload/pose_in": "foxglove.PoseInFrame",
        "/drone/1/setpoint": "groundstation.Setpoint",
        "/drone/1/telemetry": "groundstation.Telemetry",
        "/drone/1/observer": "groundstation.Observer",
        "/drone/1/event": "foxglove.Log",
        "/drone/1/command": "groundstation.Command",
        "/drone/1/ack": "groundstation.Ack",
        "/station/api": "groundstation.ApiCall",
        "/station/decision": "groundstation.Json",
        "/station/transition": "groundstation.Transition",
        "/station/preflight": "groundstation.Json",
        "/station/status": "groundstation.Json",
        "/station/event": "foxglove.Log",
        "/mission": "groundstation.Mission",
        "/scene": "foxglove.SceneUpdate",
    }
    assert {t: m.schema_name for t, m in msgs.items()} == expected_schema
    assert all(m.encoding == "json" and m.log_time_ns >= T0 for m in msgs.values())

    pose = msgs["/drone/1/pose_in"].json()
    assert pose["timestamp"] == {"sec": T0 // 10**9, "nsec": T0 % 10**9}
    assert pose["frame_id"] == "world"
    assert pose["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    # the bus's quaternion is (w, x, y, z); Foxglove's has named fields
    assert pose["pose"]["orientation"] == {"x": 0.5, "y": -0.5, "z": 0.5, "w": 0.5}
    out = msgs["/drone/1/pose_out"].json()
    assert out["stamp_ns"] == T0 - 4_000_000 and out["seq"] == 42
    assert out["timestamp"]["nsec"] == (T0 - 4_000_000) % 10**9  # the measurement time

    sp = msgs["/drone/1/setpoint"].json()
    assert sp["pos"] == list(SETPOINT.pos) and sp["acc"] == list(SETPOINT.acc)
    assert sp["t"] == SETPOINT.t  # full precision for mission time
    assert sp["flags"] == 1 and sp["yaw"] == 0.25
    tel = msgs["/drone/1/telemetry"].json()
    for name in ("pos", "vel", "euler", "d_hat", "ref_pos"):
        assert tel[name] == pytest.approx(list(getattr(TEL, name)), rel=1e-8)
    for name in ("thrust", "thrust_norm", "loop_hz", "battery_v", "setpoint_age", "fc_age"):
        assert tel[name] == pytest.approx(getattr(TEL, name), rel=1e-8)
    assert (tel["overruns"], tel["custom_mode"], tel["supervisor"], tel["battery_pct"]) == (
        3,
        4,
        1,
        87,
    )
    assert msgs["/drone/1/observer"].json() == {
        "force": list(OBSERVER.force),
        "torque": list(OBSERVER.torque),
        "w3": 12.0,
    }

    ev = msgs["/drone/1/event"].json()
    assert ev["level"] == 3 and ev["severity"] == 4  # MAV warning -> foxglove WARNING
    assert ev["message"] == "setpoints stale for 0.5 s" and ev["name"] == "drone 1"
    assert ev["code"] == "SETPOINT_STALE" and ev["source"] == "companion"
    sev = msgs["/station/event"].json()
    assert sev["level"] == 4 and sev["code"] == "lost" and sev["name"] == "station/mocap"
    assert msgs["/drone/1/command"].json() == {
        "seq": 17,
        "code": 4,
        "name": "takeoff",
        "p1": 0.5,
        "p2": 0.0,
        "p3": 0.0,
    }
    assert msgs["/drone/1/ack"].json()["cmd_seq"] == ACK.cmd_seq
    call = msgs["/station/api"].json()
    assert call == {
        "verb": "status",
        "request": None,
        "reply": {"ok": True, "state": "IDLE"},
        "seconds": 0.002,
    }
    assert msgs["/station/decision"].json()["reasons"] == ["too close"]
    assert msgs["/station/transition"].json() == {
        "from": "IDLE",
        "to": "PREFLIGHT",
        "event": "PREFLIGHT",
        "reason": "operator",
    }
    assert msgs["/station/preflight"].json()["items"][0]["result"] == "pass"
    assert msgs["/station/status"].json() == {"state": "IDLE", "drones": 3}
    mission = msgs["/mission"].json()
    text = "version: 1\nname: exp1\n"
    assert mission["text"] == text and mission["name"] == "exp1.yaml"
    assert mission["sha256"] == hashlib.sha256(text.encode()).hexdigest()

    scene = msgs["/scene"].json()
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {"drone/1", "drone/2", "payload", "cables"}
    assert ents["drone/2"]["cubes"][0]["pose"]["position"] == {"x": 1.0, "y": 0.0, "z": 1.0}
    assert ents["payload"]["spheres"][0]["size"]["x"] == pytest.approx(0.2)
    lines = ents["cables"]["lines"]
    assert [ln["points"][1] for ln in lines] == [{"x": 0.5, "y": 0.0, "z": 0.2}] * 2
    assert lines[0]["color"] != lines[1]["color"]  # drone 2's cable is slack


def test_generic_write_accepts_json_values(tmp_path: Path) -> None:
    path = tmp_path / "generic.mcap"
    ev = api.StationEvent(seq=1, t=0.5, wall=1.0, severity=6, source="api", code="x", text="y")
    with Recorder(path) as rec:
        assert rec.write("/a", T0, {"v": np.float32(0.5), "n": np.int64(3), "arr": np.eye(2)})
        assert rec.write("/b", T0, b'{"raw": 1}')
        assert rec.write("/c", T0, '{"text": 2}')
        assert rec.write("/d", T0, ev)  # a pydantic model, by its own serialiser
        assert rec.write("/e", T0, {"nan": math.nan, "inf": [math.inf, 1.0]})
        rec.pose_in(9, T0, (math.nan, 1.0, 2.0))  # a lost body's NaN pose stays valid JSON
        rec.telemetry(9, T0, TEL.__class__(**{**_fields(TEL), "battery_v": math.inf}))
    got = {m.topic: m.json() for m in read_messages(path)}
    assert got["/a"] == {"v": 0.5, "n": 3, "arr": [[1.0, 0.0], [0.0, 1.0]]}
    assert got["/b"] == {"raw": 1} and got["/c"] == {"text": 2}
    assert got["/d"]["code"] == "x" and got["/d"]["severity"] == 6
    assert got["/e"] == {"nan": None, "inf": [None, 1.0]}
    assert got["/drone/9/pose_in"]["pose"]["position"] == {"x": None, "y": 1.0, "z": 2.0}
    assert got["/drone/9/telemetry"]["battery_v"] is None
    assert got["/drone/9/telemetry"]["loop_hz"] == pytest.approx(399.5)


def _fields(obj: object) -> dict:
    return {k: getattr(obj, k) for k in obj.__dataclass_fields__}  # type: ignore[attr-defined]


def test_many_messages_keep_order_and_times(tmp_path: Path) -> None:
    """Thousands of messages over many chunks: every one back, per topic in the order written."""
    rng = np.random.default_rng(12)
    path = tmp_path / "many.mcap"
    xs = rng.normal(size=(3000, 3))
    with Recorder(path, chunk_size=4096, flush_s=0.05) as rec:
        for k, x in enumerate(xs):
            rec.pose_in(k % 5, T0 + k * 1000, tuple(x))
    rep = ReadReport()
    by = _by_topic_rep(path, rep)
    assert rep.complete and rep.chunks > 20 and rep.messages == 3000
    for d in range(5):
        got = by[f"/drone/{d}/pose_in"]
        assert [m.log_time_ns for m in got] == [T0 + k * 1000 for k in range(d, 3000, 5)]
        pos = np.array([[m.json()["pose"]["position"][a] for a in "xyz"] for m in got])
        np.testing.assert_allclose(pos, xs[d::5], rtol=1e-8, atol=1e-12)


def _by_topic_rep(path: Path, rep: ReadReport) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in read_messages(path, rep):
        out.setdefault(m.topic, []).append(m)
    return out


def test_schema_of_a_topic() -> None:
    assert schema_for_topic("/drone/12/pose_out").name == "foxglove.PoseInFrame"
    assert schema_for_topic("/station/event").name == "foxglove.Log"
    assert schema_for_topic("/scene").name == "foxglove.SceneUpdate"
    assert schema_for_topic("/anything/else").name == "groundstation.Json"


def test_recording_path_names_the_mission_and_time(tmp_path: Path) -> None:
    now = datetime(2026, 12, 18, 15, 20, 3)
    p = recording_path(tmp_path / "recordings", "mission_files/paper exp1.yaml", now)
    assert p == tmp_path / "recordings" / "2026-12-18T15-20-03_paper_exp1.mcap"
    assert safe_name("../../etc/passwd") == "passwd"
    assert safe_name("") == "mission" and safe_name("a/b/.yaml") == "mission"
    assert safe_name("Ölflug #2.yml") == "lflug_2"


def test_an_existing_recording_is_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "r" / "same.mcap"
    for k in range(3):
        with Recorder(path) as rec:
            rec.write("/k", T0, {"k": k})
    names = sorted(p.name for p in path.parent.iterdir())
    assert names == ["same.mcap", "same_2.mcap", "same_3.mcap"]
    assert [next(read_messages(path.parent / n)).json()["k"] for n in names] == [0, 1, 2]


def test_close_is_idempotent_and_later_writes_are_discarded(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "c.mcap")
    write_every_topic(rec)
    st = rec.close()
    assert st.closed and st.written == 17 and not st.failed and st.bytes > 0
    assert not rec.write("/late", T0, {}) and not rec.pose_in(1, T0, (0, 0, 0))
    st2 = rec.close()
    assert st2.discarded == 2 and st2.written == 17


def test_a_relayed_pose_is_the_same_two_messages_as_pose_in_and_pose_out(tmp_path: Path) -> None:
    pos, quat = (1.5, -2.25, 0.875), (0.9, 0.1, -0.3, 0.2)
    one, two = tmp_path / "one.mcap", tmp_path / "two.mcap"
    with Recorder(one) as rec:
        rec.pose_relayed(3, T0, pos, quat, T0 - 2_500_000, 77)
        rec.pose_relayed(3, T0 + 5, (math.nan, 0.0, 0.0), quat, T0, 78)
    with Recorder(two) as rec:
        rec.pose_in(3, T0, pos, quat)
        rec.pose_out(3, T0, pos, quat, T0 - 2_500_000, 77)
        rec.pose_in(3, T0 + 5, (math.nan, 0.0, 0.0), quat)
        rec.pose_out(3, T0 + 5, (math.nan, 0.0, 0.0), quat, T0, 78)
    a = [(m.topic, m.log_time_ns, m.schema_name, m.json()) for m in read_messages(one)]
    b = [(m.topic, m.log_time_ns, m.schema_name, m.json()) for m in read_messages(two)]
    assert a == b and len(a) == 4
    assert [x[0] for x in a] == ["/drone/3/pose_in", "/drone/3/pose_out"] * 2
    assert a[2][3]["pose"]["position"]["x"] is None


def test_enums_by_their_api_names_and_replies_as_memoryviews(tmp_path: Path) -> None:
    path = tmp_path / "enums.mcap"
    with Recorder(path) as rec:
        rec.transition(T0, api.TeamState.IDLE, api.TeamState.PREFLIGHT, api.Verb.PREFLIGHT, "op")
        rec.api(T0, api.Verb.STATUS, memoryview(b'{"a": 1}'), bytearray(b"not json"), 0.5)
    got = {m.topic: m.json() for m in read_messages(path)}
    assert got["/station/transition"] == {
        "from": api.TeamState.IDLE.value,
        "to": api.TeamState.PREFLIGHT.value,
        "event": api.Verb.PREFLIGHT.value,
        "reason": "op",
    }
    assert got["/station/api"] == {
        "verb": api.Verb.STATUS.value,
        "request": {"a": 1},
        "reply": "not json",
        "seconds": 0.5,
    }
