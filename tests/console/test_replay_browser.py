"""``groundstation console --replay FILE`` in real Chromium: a station's recording (written here
with the recorder, as the station writes it) played to the page: the team at its recorded poses,
read-only (no browser holds control), Play moves the drones and the replay's clock."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.bus import api
from groundstation.recorder import Recorder
from groundstation.station.model import accept_mission
from tests.console import browser as br
from tests.e2e.conftest import MISSIONS, Procs, free_tcp_port

why = br.missing()
pytestmark = [
    pytest.mark.skipif(why is not None, reason=f"browser tests need chromium: {why}"),
    pytest.mark.timeout(180),
]
MISSION = MISSIONS / "exp1_short.yaml"
START = {1: (-0.75, -1.0, 1.8), 2: (0.25, -0.4, 1.8), 3: (0.25, -1.6, 1.8)}
SPEED = 0.1
"""m/s along x, every drone, in the recorded flight."""


def _record(path: Path, seconds: float = 20.0) -> None:
    m = accept_mission(MISSION.read_text(), str(MISSION))
    rec = Recorder(path, metadata={"team": "rpl", "mission": "exp1_short"})
    t0 = 1_800_000_000 * 10**9
    rec.mission(t0, "exp1_short", m.text)
    for k in range(int(seconds * 30) + 1):
        t = k / 30
        ns = t0 + round(t * 1e9)
        bodies = [api.BodyPose(id=i, pos=(p[0] + SPEED * t, p[1], p[2])) for i, p in START.items()]
        rec.write("/station/poses", ns, api.PoseFrame(t=t, drones=bodies))
        if k % 3 == 0:
            ds = [
                api.DroneStatus(id=i, link="ok", telemetry_age=0.0, pos=b.pos, ref_pos=b.pos)
                for i, b in zip(START, bodies, strict=True)
            ]
            rec.write("/station/drones", ns, api.DroneStates(t=t, drones=ds))
        if k % 15 == 0:
            st = api.TeamStatus(
                team="rpl", state=api.TeamState.FLYING, cause="replayed", since=0.0, t=t,
                epoch=1, mission_time=t, plan_time=t, plan_rate=1.0, mission=m.info(),
            )  # fmt: skip
            rec.status(ns, st)
    rec.close()


def test_a_recording_plays_in_the_browser(tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright

    path = tmp_path / "flight.mcap"
    _record(path)
    procs = Procs(tmp_path)
    web = free_tcp_port()
    try:
        procs.start("console", "console", "--replay", str(path), "--port", str(web))
        br.wait_port(web, 60)
        with sync_playwright() as pw:
            b = br.launch(pw)
            page = b.new_context(viewport=br.VIEWPORT).new_page()
            page.goto(f"http://127.0.0.1:{web}")
            page.wait_for_selector("text=Connecting...", state="detached", timeout=90_000)
            page.wait_for_selector("text=Replay", timeout=90_000)

            def xs() -> list[float]:
                return [p[0] for p in br.batched_positions(page, "/team/drones")]

            end = time.monotonic() + 60
            while len(xs()) != 3 and time.monotonic() < end:
                time.sleep(0.5)
            first = xs()
            assert len(first) == 3, first
            np.testing.assert_allclose(first, [p[0] for p in START.values()], atol=0.02)
            body = page.inner_text("body")
            assert "flight.mcap" in body and "paused" in body, body[:800]
            assert "you have control" not in body  # read-only: nobody holds control
            assert br.node_props(page, "/room/geofence") is not None  # the recorded mission
            br.shot(page, "replay_01_loaded")
            page.get_by_role("button", name="Play").click()
            end = time.monotonic() + 60
            while time.monotonic() < end and not (xs() and xs()[0] > first[0] + 0.2):
                time.sleep(0.5)
            moved = xs()
            assert moved[0] > first[0] + 0.2, (first, moved)  # ≥ 2 s of the flight played
            assert "playing" in page.inner_text("body")
            br.shot(page, "replay_02_playing")
            b.close()
    finally:
        procs.stop_all()
    log = (tmp_path / "console.log").read_text()
    assert "Traceback" not in log, log[-2000:]
