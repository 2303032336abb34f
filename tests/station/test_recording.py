"""The station's flight recordings: one MCAP file per mission flown, the API, transitions,
preflight, status and events in it; a write error is an event, never a stopped station."""

from __future__ import annotations

import asyncio
import json
from collections import Counter
from pathlib import Path

import pytest

from groundstation.bus.session import hub_config
from groundstation.client import connect
from groundstation.recorder import read_messages
from groundstation.station.model import StationConfig
from groundstation.station.recording import Recordings
from groundstation.station.service import ServiceConfig, StationService
from tests.e2e.conftest import free_tcp_port
from tests.station.conftest import MISSION

pytestmark = pytest.mark.timeout(60)


def _run(cfg: ServiceConfig, script) -> StationService:
    svc = StationService(cfg, MISSION)

    async def main():
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait_for(svc.ready.wait(), 20)
        try:
            async with connect(cfg.bus.listen[0], cfg.station.team) as gs:
                await script(gs)
        finally:
            stop.set()
            await asyncio.wait_for(task, 20)

    asyncio.run(asyncio.wait_for(main(), 50))
    return svc


def test_a_mission_is_recorded_from_install_to_stop(tmp_path: Path) -> None:
    port = free_tcp_port()
    cfg = ServiceConfig(
        station=StationConfig(team="rec"),
        bus=hub_config(port),
        mocap="none",
        record_dir=tmp_path,
    )

    async def script(gs):
        await gs.status()
        await gs.drones()
        await gs.preflight()  # fails (no drones), but it is the story of the flight
        await asyncio.sleep(0.5)

    _run(cfg, script)
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 1 and files[0].name.endswith("_exp1_short.mcap"), files
    topics = Counter(m.topic for m in read_messages(files[0]))
    for t in ("/mission", "/station/api", "/station/preflight", "/station/status"):
        assert topics[t] >= 1, topics
    assert topics["/station/transition"] >= 1, topics  # IDLE → PREFLIGHT (→ back: it failed)
    assert topics["/station/event"] >= 2, topics  # started, mission loaded, state changes
    mission = next(m for m in read_messages(files[0]) if m.topic == "/mission")
    assert "exp1_short" in mission.data.decode()
    verbs = [
        json.loads(m.data)["verb"] for m in read_messages(files[0]) if m.topic == "/station/api"
    ]
    assert {"status", "drones", "preflight"} <= set(verbs), verbs


def test_nothing_is_recorded_without_a_folder(tmp_path: Path) -> None:
    cfg = ServiceConfig(station=StationConfig(team="norec"), bus=hub_config(free_tcp_port()))
    cfg.mocap = "none"

    async def script(gs):
        await gs.status()

    svc = _run(cfg, script)
    assert svc.recordings.rec is None and svc.recordings.closed == []


def test_a_write_error_is_an_event_and_the_station_serves_on(tmp_path: Path) -> None:
    """The folder is a file: the recording cannot start; the station says so and answers."""
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    cfg = ServiceConfig(
        station=StationConfig(team="recerr"),
        bus=hub_config(free_tcp_port()),
        mocap="none",
        record_dir=blocker,
    )
    seen: list = []

    async def script(gs):
        for _ in range(50):
            seen[:] = await gs.events()
            if any(e.code == "recorder" for e in seen):
                break
            await asyncio.sleep(0.1)
        await gs.status()

    _run(cfg, script)
    rec = [e for e in seen if e.code == "recorder"]
    assert rec and rec[0].severity == 3 and "flight recording stopped" in rec[0].text, seen


class _Mission:
    class model:  # noqa: N801 - a stand-in for Mission.model
        name = "m"

    source = "m.yaml"
    sha256 = "0" * 64
    text = "version: 1"


def test_rotation_one_file_per_flight(tmp_path: Path) -> None:
    """Closed CLOSE_AFTER s after the landing; the next preflight opens a new file; a preflight
    during a flight keeps the file."""
    from groundstation.station.recording import CLOSE_AFTER

    t = [1_800_000_000_000_000_000]
    r = Recordings(tmp_path, "t", lambda: t[0], lambda why: None)
    first = r.start(_Mission())
    assert r.preflight(_Mission()) is first  # same flight
    r.flight_ended(10.0)
    r.flight_ended(10.0 + CLOSE_AFTER - 0.1)
    assert r.rec is first
    r.flight_ended(10.0 + CLOSE_AFTER)
    assert r.rec is None
    t[0] += 60 * 10**9  # a minute later: another file name
    second = r.preflight(_Mission())
    assert second is not None and second is not first
    r.flight_ended(100.0)
    r.flying()  # reset before the countdown ended: the file stays open
    r.flight_ended(100.0 + CLOSE_AFTER)
    assert r.rec is second
    r.close_all()
    assert len(sorted(tmp_path.glob("*.mcap"))) == 2
    assert all(s.closed for s in r.closed)


def test_the_same_mission_uploaded_again_before_a_flight_keeps_its_file(tmp_path: Path) -> None:
    t = [1_800_000_000_000_000_000]
    r = Recordings(tmp_path, "t", lambda: t[0], lambda why: None)
    first = r.start(_Mission())
    t[0] += 5 * 10**9
    assert r.start(_Mission()) is first  # not flown yet: the same file
    r.preflight(_Mission())
    t[0] += 5 * 10**9
    again = r.start(_Mission())  # after a preflight: a flight began, a new file
    assert again is not first
    r.close_all()
    assert len(sorted(tmp_path.glob("*.mcap"))) == 2
