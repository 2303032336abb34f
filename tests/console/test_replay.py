"""``console --replay``: a station's flight recording read back into the API's models, played
with pause, rate and seek on an injected clock, and served to the console through the client."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.bus import api
from groundstation.console.replay import Player, ReplayError, ReplayStation, Timeline
from groundstation.recorder import Recorder

T0 = 1_800_000_000 * 10**9  # ns, the recording's first message


def _status(t: float, state: api.TeamState = api.TeamState.FLYING) -> api.TeamStatus:
    return api.TeamStatus(
        team="rp", state=state, cause="", since=0.0, t=t, epoch=1, mission_time=t,
        plan_time=t, plan_rate=1.0,
    )  # fmt: skip


def _event(seq: int, t: float, text: str) -> api.StationEvent:
    return api.StationEvent(
        seq=seq, t=t, wall=0.0, severity=5, source="station", code="state", text=text
    )


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    """10 s of a flight as the station records it: status at 2 Hz, drones at 10 Hz, poses at
    30 Hz (drone 1 at x = t), an event at 2 s and 7 s, the mission text."""
    path = tmp_path / "flight.mcap"
    rec = Recorder(path, metadata={"team": "rp", "mission": "m"})
    rec.mission(T0, "m", "version: 1\nname: m\n")
    for k in range(301):
        t = k / 30
        ns = T0 + round(t * 1e9)
        rec.write(
            "/station/poses", ns, api.PoseFrame(t=t, drones=[api.BodyPose(id=1, pos=(t, 0, 1))])
        )
        if k % 3 == 0:
            ds = api.DroneStates(t=t, drones=[api.DroneStatus(id=1, link="ok", telemetry_age=0.0)])
            rec.write("/station/drones", ns, ds)
        if k % 15 == 0:
            rec.status(ns, _status(t, api.TeamState.LANDED if t >= 9.0 else api.TeamState.FLYING))
        if k in (60, 210):
            rec.station_event(ns, _event(k, t, f"at {t:.0f} s"))
    rec.close()
    return path


def test_timeline_reads_the_station_topics_into_models(recording: Path) -> None:
    tl = Timeline.load(recording)
    assert tl.duration == pytest.approx(10.0, abs=1e-6) and tl.skipped == 0
    assert tl.team == "rp"
    assert isinstance(tl.latest(api.Stream.POSES, 5.0), api.PoseFrame)
    assert tl.latest(api.Stream.POSES, 5.01).drones[0].pos[0] == pytest.approx(5.0)
    assert [e.text for e in tl.between(api.Stream.EVENTS, -1, 10)] == ["at 2 s", "at 7 s"]
    ev = tl.between(api.Stream.EVENTS, -1, 3)[0]
    assert (ev.seq, ev.t, ev.severity, ev.code) == (60, 2.0, 5, "state")  # as the station had it
    assert tl.mission is not None and "name: m" in tl.mission.text


def test_a_recording_without_the_station_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "eval.mcap"
    with Recorder(path) as rec:
        rec.pose_in(1, T0, (0, 0, 1))
    with pytest.raises(ReplayError, match="not a station's flight recording"):
        Timeline.load(path)


def test_player_pause_rate_seek_in_fast_time() -> None:
    p = Player(10.0, now=100.0)
    assert p.position(105.0) == 0.0  # paused at the start
    p.play(100.0)
    assert p.position(102.0) == pytest.approx(2.0)
    p.set_rate(4.0, 102.0)
    assert p.position(103.0) == pytest.approx(6.0)
    p.pause(103.0)
    assert p.position(200.0) == pytest.approx(6.0)
    assert p.step(200.0) == (-1.0, pytest.approx(6.0))  # first delivery: the state at 6 s
    assert p.seek(8.0, 200.0) is False  # forwards: no rewind
    assert p.step(200.0) == (pytest.approx(6.0), pytest.approx(8.0))
    assert p.seek(3.0, 200.0) is True  # backwards: the console rewinds
    assert p.step(200.0) == (-1.0, pytest.approx(3.0))
    p.play(200.0)
    assert p.position(250.0) == 10.0 and p.step(250.0)[1] == 10.0 and not p.playing  # the end
    p.play(251.0)  # play at the end starts again
    assert p.position(251.0) == 0.0
    with pytest.raises(ValueError):
        p.set_rate(0.0, 251.0)


def test_replay_station_serves_the_api_at_the_position_and_refuses_flying(recording) -> None:
    now = [0.0]
    rs = ReplayStation(Timeline.load(recording), "rp", clock=lambda: now[0])
    pushed: list[tuple[str, dict]] = []
    rs.push = lambda key, data: pushed.append((key, json.loads(data))) or 1
    rs.seek(4.0)
    st = json.loads(rs.handle("status", b""))
    assert st["ok"] and st["result"]["t"] == pytest.approx(4.0)
    evs = json.loads(rs.handle("events", b"{}"))["result"]["events"]
    assert [e["text"] for e in evs] == ["at 2 s"]
    bad = json.loads(rs.handle("start", b"{}"))
    assert (
        not bad["ok"]
        and bad["error"]["code"] == "replay"
        and "flight.mcap" in bad["error"]["message"]
    )
    keys = {k.rsplit("/", 1)[-1] for k, _ in pushed}
    assert {"status", "drones", "poses", "events"} <= keys  # the state at 4 s, and the event
    pushed.clear()
    rs.play()
    now[0] = 1.0
    rs.pump_once()
    poses = [d for k, d in pushed if k.endswith("/poses")]
    assert len(poses) == 1 and poses[0]["t"] == pytest.approx(5.0, abs=0.04)
    rewound = []
    rs.on_rewind = lambda: rewound.append(True)
    rs.seek(1.0)
    assert rewound == [True]
