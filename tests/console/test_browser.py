"""The console in real Chromium against the real stack (station with NatNet, SITL, companions, all
as ``groundstation sim --lockstep`` starts them, plus ``groundstation console``).

In lockstep simulation time (the SITL advances a period only when the station and every companion
have answered): Chromium renders WebGL on the CPU here, and in real time a loaded machine starved
the SITL's pose path into the flight controllers' EKF failsafe (the team landed mid-test). Waits
for the flight are on the station's mission time, not the wall clock.

One stack and one browser for the module; the tests run in order as one operator's session:
connect, see the team, upload a mission, start, pause, widen the formation by dragging two gizmos
with the mouse (green, applied, the payload rises as predicted, checked through the client), try a
side swap (red with the separation reason, Apply impossible), cancel, move the leader (drag its
gizmo, jog it up: the whole team's ghosts green at the target, flown, the team's reference moved,
checked through the client), and stop the motors (two actions). Screenshots of each step go to
``out/console/``. SwiftShader renders about one frame a second: everything is asserted on page
state (viser's scene tree, the DOM), never on pixels.
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from groundstation.bus.api import TeamState
from groundstation.client import Station, connect_sync
from groundstation.commands.sim import console_argv
from tests.console import browser as br
from tests.e2e.conftest import MISSIONS, Ports, Procs, free_tcp_port
from tests.e2e.stack import IDS, start_stack
from tests.sitl.conftest import free_base_port

why = br.missing()
pytestmark = [
    pytest.mark.skipif(
        why is not None, reason=f"browser tests need chromium and playwright: {why}"
    ),
    pytest.mark.timeout(240),
]

MISSION = MISSIONS / "exp1_short.yaml"
WIDEN = {2: (1.65, 0.95, 0.0), 3: (1.65, -0.95, 0.0)}
SWAP = (1.65, -0.95, 0.0)
"""Follower 2 dragged onto follower 3's slot."""
LEADER_DRAG = (0.4, 0.0, 0.0)
"""m the leader's gizmo is dragged by (then one jog of +z, the default 0.25 m step)."""
JOG = 0.25


class Session:
    def __init__(self, procs: Procs, station: Station, page: Any, url: str) -> None:
        self.procs = procs
        self.station = station
        self.page = page
        self.url = url
        self.notes: dict[str, Any] = {}

    def state(self) -> TeamState:
        return self.station.status().state

    def wait_state(self, *states: TeamState, timeout: float = 60.0) -> None:
        self.station.wait_for_state(*states, timeout=timeout)

    def failsafes(self) -> list[str]:
        """The flight controllers' failsafes the station heard of (statustext events)."""
        return [f"{e.source}: {e.text}" for e in self.station.events(after=-1, limit=2000)
                if "Failsafe:" in e.text]  # fmt: skip

    def text(self, selector: str) -> str:
        return self.page.locator(selector).first.inner_text()

    def wait_mission_time(self, t: float, timeout: float = 90.0) -> None:
        """Until the station's mission time reaches ``t`` (simulated time in lockstep)."""
        end = time.monotonic() + timeout
        while (now := self.station.status().mission_time) < t:
            if time.monotonic() > end:
                raise AssertionError(f"mission time {now:.2f} s, not {t:.2f}, after {timeout} s")
            time.sleep(0.2)

    def payload(self, seconds: float = 1.0) -> np.ndarray | None:
        got = []
        end = time.monotonic() + seconds
        with self.station.poses() as sub:
            while time.monotonic() < end:
                try:
                    f = sub.get(timeout=max(end - time.monotonic(), 0.05))
                except TimeoutError:
                    break
                if f.payload is not None and f.payload.valid:
                    got.append(f.payload.pos)
        return np.mean(got, axis=0) if got else None


@pytest.fixture(scope="module")
def s(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Session]:
    from playwright.sync_api import sync_playwright

    procs = Procs(tmp_path_factory.mktemp("console_stack"))
    ports = Ports(free_tcp_port(), free_base_port(3))
    web = free_tcp_port()
    try:
        stack = start_stack(procs, ports, MISSION, "con", lockstep=True)
        procs.start("console", *console_argv(MISSION, "con", stack.endpoint, web))
        br.wait_port(web, 60)
        with connect_sync(stack.endpoint, "con", timeout=10.0) as station, sync_playwright() as pw:
            b = br.launch(pw)
            page = br.open_console(b.new_context(viewport=br.VIEWPORT), f"http://127.0.0.1:{web}")
            sess = Session(procs, station, page, f"http://127.0.0.1:{web}")
            sess.browser = b
            yield sess
            b.close()
    finally:
        procs.stop_all()


def _eventually(pred, timeout: float, what: str, every: float = 0.25):
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        last = pred()
        if last:
            return last
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what} (last: {last!r})")


def _applied(s: Session, sub: Any, timeout: float = 20.0) -> Any:
    """The next applied decision on ``sub``; if none comes, why (state, failsafes, the page)."""
    end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < end:
        try:
            dec = sub.get(timeout=max(end - time.monotonic(), 0.05))
        except TimeoutError:
            break
        if dec.applied:
            return dec
        seen.append(f"{dec.kind} {dec.id} accepted={dec.accepted} {dec.reasons[:2]}")
    raise AssertionError(
        f"nothing applied in {timeout:g} s; team {s.state().value}; decisions {seen}; "
        f"failsafes {s.failsafes()}; page: {s.page.inner_text('body')[:600]!r}"
    )


def _label_agrees(s: Session, verdict: str) -> bool:
    """The page's ghost payload label names the payload height of the page's verdict."""
    m = re.search(r"payload z (-?[0-9.]+) m", s.text(verdict))
    label = br.node_props(s.page, "/ghost/payload/label")
    return bool(m and label and f"payload {m.group(1)} m" in label["text"])


def test_the_page_connects_and_holds_control(s: Session) -> None:
    page = s.page
    _eventually(lambda: "you have control" in page.inner_text("body"), 30, "control")
    assert page.get_by_role("button", name="LAND ALL").is_enabled()
    br.shot(page, "01_connected")


def test_drones_appear_at_their_mocap_poses(s: Session) -> None:
    page = s.page

    def at_mocap() -> list[list[float]] | None:
        pos = br.batched_positions(page, "/team/drones")
        with s.station.poses() as sub:
            try:
                frame = sub.get(timeout=5)
            except TimeoutError:  # a stack still starting (the simulation clock not yet up)
                return None
        want = {b.id: b.pos for b in frame.drones if b.valid}
        if len(pos) != 3 or set(want) != set(IDS):
            return None
        ok = all(np.linalg.norm(np.subtract(pos[k], want[i])) < 0.1 for k, i in enumerate(IDS))
        return pos if ok else None

    _eventually(at_mocap, 60, "three drones at their mocap poses", every=1.0)
    for i in IDS:
        assert br.node_props(page, f"/team/label{i}")["text"].startswith(str(i))
    assert br.node_props(page, "/room/geofence") is not None
    br.shot(page, "02_team_on_the_ground")


def test_an_uploaded_mission_shows_its_report(s: Session, tmp_path) -> None:
    page = s.page
    bad = tmp_path / "exp1_too_high.yaml"
    bad.write_text(MISSION.read_text().replace("altitude: 1.8", "altitude: 9.8"))
    page.set_input_files("input[type=file]", str(bad))
    _eventually(lambda: "not a valid mission" in page.inner_text("body"), 30, "the refusal")
    body = page.inner_text("body")
    assert "line 30" in body and "geofence" in body
    br.shot(page, "03_upload_refused_with_line_numbers")
    page.set_input_files("input[type=file]", str(MISSION))
    _eventually(lambda: "exp1_short.yaml loaded" in page.inner_text("body"), 30, "the upload")
    assert "payload at" in page.inner_text("body")
    assert s.station.status().mission.name == "exp1_short"
    br.shot(page, "04_upload_accepted")


def test_the_flight_is_started_from_the_page(s: Session) -> None:
    page = s.page
    z0 = [p[2] for p in br.batched_positions(page, "/team/drones")]
    page.get_by_role("button", name="Start (preflight, arm, fly)").click()
    _eventually(lambda: s.state() in (TeamState.TAKING_OFF, TeamState.FLYING), 90, "take-off")
    s.wait_state(TeamState.FLYING, timeout=90)
    page.get_by_role("button", name="Pause").click()
    s.wait_state(TeamState.PAUSED, timeout=20)
    s.wait_mission_time(s.station.status().mission_time + 2.0)  # the pause ramp, a hover
    z = _eventually(lambda: [p[2] for p in br.batched_positions(page, "/team/drones")]
                    if min(p[2] for p in br.batched_positions(page, "/team/drones")) > 1.0
                    else None, 20, "the drones up in the page")  # fmt: skip
    assert min(z) - max(z0) > 1.0
    page.get_by_role("tab", name="Preflight").click()
    _eventually(lambda: "preflight passed" in page.inner_text("body"), 10, "the checklist")
    br.shot(page, "05b_preflight_checklist")
    page.get_by_role("tab", name="Drones").click()
    assert br.node_props(page, "/payload")["__visible"]
    br.shot(page, "05_flying_paused")


def test_a_gizmo_drag_shows_a_green_preview_and_apply_flies_it(s: Session) -> None:
    page = s.page
    _eventually(lambda: br.world_position(page, "/edit/slot2") is not None, 20, "the gizmos")
    before = s.payload(1.0)
    for i, g in WIDEN.items():
        br.drag_gizmo(page, f"/edit/slot{i}", g)
        time.sleep(0.5)
    _eventually(lambda: "ACCEPTED" in page.inner_text("body"), 30, "a green verdict")
    ghosts = br.node_props(page, "/formation/ghosts")
    assert ghosts is not None and ghosts["__visible"]
    assert tuple(ghosts["batched_colors"][:3]) == (40, 190, 80)
    _eventually(lambda: _label_agrees(s, ".gs-verdict"), 10, "the ghost's label on the verdict")
    time.sleep(2.0)  # SwiftShader draws about a frame a second: the canvas catches up
    br.shot(page, "06_widen_preview_green")
    apply_btn = page.get_by_role("button", name="Apply")
    assert apply_btn.is_enabled()
    with s.station.decisions() as sub:
        apply_btn.click()
        dec = _applied(s, sub)
    for i, want in WIDEN.items():  # the mouse put the slots within a few cm of the target
        assert np.linalg.norm(np.subtract(dec.gammas[i], want)) < 0.08, (i, dec.gammas[i], want)
    s.wait_mission_time(dec.t_end + 3.0)  # the blend, then the payload settles
    after = s.payload(1.5)
    assert before is not None and after is not None and dec.payload_pos is not None
    landed = [d.id for d in s.station.drones().drones if d.mode == 9]
    assert not landed, f"drones {landed} in LAND (machine overloaded?): {s.failsafes()}"
    assert after[2] - before[2] > 0.3, (before, after, s.failsafes())
    err = float(np.linalg.norm(after - np.array(dec.payload_pos)))
    assert err < 0.05, (after, dec.payload_pos)
    s.notes["widen"] = {"lift": after[2] - before[2], "error_cm": 100 * err}
    print(f"widen: payload rose {after[2] - before[2]:.3f} m, {100 * err:.1f} cm from prediction")
    _eventually(lambda: "applied" in page.inner_text("body"), 10, "the applied note")
    br.shot(page, "07_widen_applied_payload_up")


def test_a_side_swap_drag_is_red_and_cannot_be_applied(s: Session) -> None:
    page = s.page
    flying = s.station.status().gammas
    with s.station.decisions() as sub:
        for attempt in range(3):  # a browser that lost its websocket for a moment rebuilds
            _eventually(lambda: br.world_position(page, "/edit/slot2"), 30, "the gizmo")
            br.drag_gizmo(page, "/edit/slot2", SWAP)
            try:
                _eventually(lambda: "REFUSED" in page.inner_text("body"), 15, "a red verdict")
                break
            except AssertionError:
                br.shot(page, f"08_side_swap_attempt{attempt}")
                if attempt == 2:
                    raise
        time.sleep(1.0)
        decs = []
        with contextlib.suppress(TimeoutError):
            while True:
                decs.append(sub.get(timeout=0.5))  # every check of the drag, the last one last
    dec = decs[-1]
    assert not dec.accepted
    assert any("separation" in r or "apart" in r for r in dec.reasons), dec.reasons
    _eventually(lambda: dec.reasons[0][-40:] in page.inner_text("body"), 10, "its reasons")
    ghosts = br.node_props(page, "/formation/ghosts")
    assert tuple(ghosts["batched_colors"][:3]) == (225, 45, 45)
    apply_btn = page.get_by_role("button", name="Apply")
    assert apply_btn.is_disabled()
    apply_btn.click(force=True)  # pressed anyway: nothing may fly
    time.sleep(1.0)
    assert s.station.status().gammas == flying
    br.shot(page, "08_side_swap_red")
    page.get_by_role("button", name="Cancel", exact=True).click()
    _eventually(lambda: "drag a slot gizmo" in page.inner_text("body"), 10, "the edit closed")
    g = _eventually(lambda: (p := br.world_position(page, "/edit/slot2")) and
                    np.linalg.norm(np.subtract(p, flying[2])) < 0.02 and p,
                    10, "the gizmo back on its slot")  # fmt: skip
    assert g
    br.shot(page, "09_cancelled")


def test_the_leader_is_dragged_and_jogged_with_a_preview_and_flown(s: Session) -> None:
    """Drag the leader's gizmo, jog it up: the goto verdict (the station's goto check) turns
    green with the whole team's ghosts at the target; "Fly the leader there" flies it and the
    team's reference moves there (the client's drones(): leader and followers)."""
    page = s.page
    assert s.state() is TeamState.PAUSED
    before = {d.id: np.array(d.ref_pos) for d in s.station.drones().drones}
    lead = before[1]

    def leader_gizmo() -> bool:
        props = br.node_props(page, "/edit_leader")
        return bool(props and props["__visible"])

    _eventually(leader_gizmo, 30, "the leader's gizmo")
    target = lead + np.array(LEADER_DRAG)
    for attempt in range(3):  # a browser that lost its websocket for a moment rebuilds
        br.drag_gizmo(page, "/edit_leader", tuple(target))
        try:
            _eventually(lambda: "leader to" in s.text(".gs-goto"), 15, "a goto verdict")
            break
        except AssertionError:
            br.shot(page, f"09b_leader_drag_attempt{attempt}")
            if attempt == 2:
                raise
    with s.station.decisions() as sub:
        page.get_by_role("button", name="+z", exact=True).click()
        _eventually(lambda: "ACCEPTED" in s.text(".gs-goto"), 30, "a green goto verdict")
        time.sleep(1.0)
        checks = []
        with contextlib.suppress(TimeoutError):
            while True:
                checks.append(sub.get(timeout=0.5))
    check = [d for d in checks if d.kind == "goto"][-1]
    assert check.accepted and not check.applied and check.target is not None
    moved = np.subtract(check.target, lead)
    assert abs(moved[2] - JOG) < 1e-3, moved  # the drag kept z (locked), the jog added 0.25
    assert np.linalg.norm(moved[:2] - LEADER_DRAG[:2]) < 0.08, moved  # the mouse, within cm
    ghosts = br.node_props(page, "/formation/ghosts")
    assert ghosts["__visible"] and tuple(ghosts["batched_colors"][:3]) == (40, 190, 80)
    _eventually(lambda: _label_agrees(s, ".gs-goto"), 10, "the ghost's label on the verdict")
    time.sleep(2.0)  # the canvas catches up
    br.shot(page, "09b_leader_goto_preview_green")
    fly = page.get_by_role("button", name="Fly the leader there")
    assert fly.is_enabled()
    with s.station.decisions() as sub:
        fly.click()
        dec = _applied(s, sub)
    assert dec.kind == "goto" and np.allclose(dec.target, check.target, atol=1e-6)
    s.wait_mission_time(dec.t_end + 2.0)  # the move, then the team settles

    def at_target() -> dict[int, np.ndarray] | None:
        now = {d.id: np.array(d.ref_pos) for d in s.station.drones().drones}
        ok = all(np.linalg.norm(now[i] - before[i] - moved) < 0.02 for i in IDS)
        return now if ok else None

    now = _eventually(at_target, 20, "every drone's reference moved with the leader")
    assert np.allclose(s.station.status().leader_offset, moved, atol=0.02)
    landed = [d.id for d in s.station.drones().drones if d.mode == 9]
    assert not landed, f"drones {landed} in LAND (machine overloaded?): {s.failsafes()}"
    flown = {d.id: np.array(d.pos) for d in s.station.drones().drones}
    for i in IDS:  # and the drones flew there
        assert np.linalg.norm(flown[i] - now[i]) < 0.1, (i, flown[i], now[i])
    _eventually(lambda: "flying" in s.text(".gs-goto"), 10, "the move in the page")
    br.shot(page, "09c_leader_moved")


def test_emergency_stop_needs_two_actions(s: Session) -> None:
    from groundstation.console.model import CONFIRM_WINDOW

    page = s.page
    t0 = time.monotonic()
    page.get_by_role("button", name="EMERGENCY STOP…").click()
    _eventually(lambda: page.get_by_role("button", name="MOTORS OFF").is_visible(), 10, "modal")
    time.sleep(0.5)
    assert s.state() is TeamState.PAUSED  # the first action sent nothing
    if time.monotonic() - t0 < CONFIRM_WINDOW / 3:  # a screenshot takes seconds in SwiftShader:
        br.shot(page, "10_emergency_stop_confirm")  # only while the confirmation window allows
    page.get_by_role("button", name="MOTORS OFF").click()
    s.wait_state(TeamState.ABORTED, timeout=10)
    _eventually(lambda: "ABORTED" in page.inner_text("body"), 10, "ABORTED in the page")
    br.shot(page, "11_emergency_stopped")


@pytest.mark.slow
@pytest.mark.timeout(360)
def test_a_second_browser_observes(s: Session) -> None:
    """Read-only while the first holds control; LAND ALL stays available (loading a second
    page under SwiftShader takes about a minute here, hence slow)."""
    other = br.open_console(
        s.browser.new_context(viewport={"width": 900, "height": 600}), s.url, timeout_ms=180_000
    )  # the second page shares the one SwiftShader core: 90 s was not enough at load 7
    _eventually(lambda: "observing (read-only)" in other.inner_text("body"), 60, "observer")
    assert not other.get_by_role("button", name="Start (preflight, arm, fly)").is_enabled()
    assert other.get_by_role("button", name="LAND ALL").is_enabled()
    br.shot(other, "12_second_browser_observes")
    other.context.close()
