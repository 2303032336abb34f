"""The console's logic against a live fake station (tests/console/rig.py), no browser.

Every operator action goes through the panel's viser handles (a value set server-side, a gizmo
message dispatched as a browser's would be) and reaches the station only through the client.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from groundstation.bus.api import DroneStatus, TeamState
from groundstation.console.app import ConsoleApp
from groundstation.console.mesh import ASSET, quadcopter, read_stl
from groundstation.console.model import Confirm, ConsoleModel, History, drone_look
from tests.console.conftest import airborne, click, drag, upload
from tests.console.rig import LiveStation, wait_for

pytestmark = pytest.mark.timeout(120)

WIDEN = (1.65, 0.95, 0.0)
SWAP = (1.0, -0.6, 0.0)
"""Follower 2 onto follower 3's side of the leader: 0 m from drone 3."""


# --- the pure model ------------------------------------------------------------------------


def test_drone_looks() -> None:
    ok = DroneStatus(id=1, link="ok", telemetry_age=0.1, state_fresh=True, fc_link=True,
                     battery_pct=90)  # fmt: skip
    assert drone_look(ok) == "ok"
    assert drone_look(ok.model_copy(update={"link": "lost"})) == "lost"
    assert drone_look(ok.model_copy(update={"link": "warn"})) == "warning"
    assert drone_look(ok.model_copy(update={"battery_pct": 12})) == "warning"
    assert drone_look(ok.model_copy(update={"armed": True, "supervisor": "HOLD"})) == "failsafe"
    assert drone_look(ok.model_copy(update={"armed": True, "mode": 9})) == "landing"


def test_confirm_needs_the_same_session_inside_the_window() -> None:
    c = Confirm(window=10.0)
    assert not c.confirm(1, 0.0)  # nothing armed
    c.arm(1, 0.0)
    assert not c.confirm(2, 1.0)  # another browser cannot confirm (and it disarms)
    c.arm(1, 0.0)
    assert not c.confirm(1, 10.5)  # too late
    c.arm(1, 0.0)
    assert c.confirm(1, 3.0)
    assert not c.confirm(1, 3.1)  # once


def test_history_keeps_one_sample_per_period_and_restarts() -> None:
    h = History(dt=0.5, window=2.0)
    for k in range(20):
        h.add(0.1 * k, {1: float(k)})
    t, v = h.arrays([1])
    assert np.allclose(np.diff(t), 0.5) and len(t) == 4 and v.dtype == np.float32
    h.add(0.0, {1: 1.0})  # station restarted
    assert len(h.arrays([1])[0]) == 1


def test_edit_revisions_and_stale_previews() -> None:
    m = ConsoleModel()
    m.connect(5)
    assert m.set_gamma(2, (1.0, 1.0, 0.7)) == 1
    assert m.edit.gammas[2] == (1.0, 1.0, 0.0)  # z stays where it was while locked
    m.set_unlock_z(True)
    assert m.set_gamma(2, (1.0, 1.0, 0.7)) == 2 and m.edit.gammas[2][2] == 0.7
    assert m.edit_request()[0] == 2
    from groundstation.console.model import Preview

    m.set_preview(Preview(1, None, "old"))
    assert not m.snapshot().can_apply()  # the verdict answers an older revision
    m.cancel_edit()
    assert m.edit is None and m.edit_request() is None


def test_control_moves_and_observers_are_told() -> None:
    m = ConsoleModel()
    assert m.connect(1) and not m.connect(2)
    assert m.has_control(1) and not m.has_control(2)
    assert m.take_control(2) == 1
    assert any(n.session == 1 and "took control" in n.body for n in m.notices)
    m.disconnect(2)
    assert m.controller is None


def test_quadcopter_asset_is_the_generated_mesh() -> None:
    v, f = read_stl(ASSET)
    gv, gf = quadcopter()
    assert len(f) == len(gf)
    assert np.allclose(np.sort(v, axis=0), np.sort(np.unique(gv[gf].reshape(-1, 3), axis=0), 0))
    assert np.ptp(v[:, 0]) < 0.5 and np.ptp(v[:, 2]) < 0.1  # a 40 cm frame


# --- the console on a live fake station ----------------------------------------------------


def _panels(app: ConsoleApp, session: int = 1):
    prefix = "/edit" if session == 1 else f"/edit{session}"  # one scene for both in a test
    return app.attach(session, app.server.gui, app.server.scene, prefix=prefix)


def test_scene_draws_the_mission_and_the_team(console: ConsoleApp, live: LiveStation) -> None:
    b = _panels(console)
    wait_for(lambda: console.model.poses is not None, 5, "poses")
    snap = console.draw()
    sc = console.scene
    assert sc.ids == (1, 2, 3)
    assert {"/room/floor", "/room/geofence", "/room/leader_path"} <= {h.name for h in sc._static}
    pos = np.asarray(sc.drones.batched_positions)
    want = np.array([live.model.registry[i].mocap_pos for i in (1, 2, 3)])
    assert np.allclose(pos, want, atol=0.05)
    assert [sc.labels[i].text for i in (1, 2, 3)] == ["1", "2", "3"]
    assert set(b.gizmos.gizmos) == {2, 3}
    assert snap.geometry.fence.hi == (3.0, 4.5, 3.5)


def test_gamma_input_previews_and_apply_flies_it(console: ConsoleApp, live: LiveStation) -> None:
    """A number input fires its callback server-side; the preview is checked by the station,
    Apply sends the accepted decision and the station flies it."""
    b = _panels(console)
    airborne(live, console)
    console.draw()
    p = b.panels
    assert p.apply.disabled
    p.gammas[2].value = WIDEN
    p.gammas[3].value = (1.65, -0.95, 0.0)
    assert console.model.edit is not None and console.model.edit.gammas[2] == WIDEN
    pv = console.actions.check_now()
    assert pv is not None and pv.decision is not None and pv.decision.accepted, pv
    console.draw()
    assert not p.apply.disabled
    assert "ACCEPTED" in p.verdict.content
    assert console.scene.ghost_payload.visible
    assert np.allclose(console.scene.ghost_payload.position, pv.decision.payload_pos, atol=1e-4)
    click(p.apply)
    assert live.requests("apply_formation") == 1
    assert console.model.edit is None and console.model.previous_formation is not None
    wait_for(lambda: console.model.status.gammas.get(2, (0, 0, 0))[0] > 1.6, 20, "the blend")


def test_gizmo_side_swap_is_red_and_cannot_be_applied(
    console: ConsoleApp, live: LiveStation
) -> None:
    """A drag through viser's message path fires the gizmo's on_update; the station refuses
    the swap for separation, the ghosts turn red, Apply stays disabled and sends nothing."""
    b = _panels(console)
    airborne(live, console)
    console.draw()
    drag(console, "/edit/slot2", SWAP)
    wait_for(lambda: console.model.edit is not None, 5, "the drag's callback")
    assert console.model.edit.gammas[2] == SWAP
    pv = console.actions.check_now()
    assert pv.decision is not None and not pv.decision.accepted
    assert any("separation" in r or "apart" in r for r in pv.decision.reasons), pv.decision.reasons
    console.draw()
    p = b.panels
    assert p.apply.disabled and "REFUSED" in p.verdict.content
    assert tuple(console.scene.ghosts.batched_colors[0]) == (225, 45, 45)
    click(p.apply)  # a disabled button pressed anyway (a stale page): refused here too
    assert live.requests("apply_formation") == 0
    console.draw()
    assert any("Nothing to apply" in t for t, _, _ in p.shown)


def test_cancel_snaps_the_gizmos_back(console: ConsoleApp, live: LiveStation) -> None:
    b = _panels(console)
    airborne(live, console)
    console.draw()
    flying = tuple(b.gizmos.gizmos[2].position)
    drag(console, "/edit/slot2", (1.3, 0.8, 0.0))
    wait_for(lambda: console.model.edit is not None, 5, "the drag's callback")
    console.draw()
    assert tuple(np.round(b.panels.gammas[2].value, 3)) == (1.3, 0.8, 0.0)
    click(b.panels.cancel)
    console.draw()
    assert console.model.edit is None
    assert np.allclose(b.gizmos.gizmos[2].position, flying, atol=1e-3)
    assert np.allclose(b.panels.gammas[2].value, (1.0, 0.6, 0.0), atol=1e-3)


def test_emergency_stop_needs_two_actions(console: ConsoleApp, live: LiveStation) -> None:
    b = _panels(console)
    airborne(live, console)
    console.draw()
    p = b.panels
    click(p.estop)
    assert live.requests("emergency_stop") == 0
    assert p.modal_buttons is not None
    ok, no = p.modal_buttons
    click(no)  # cancelled: still nothing sent, and the confirmation is gone
    assert live.requests("emergency_stop") == 0
    assert not console.actions.estop_confirm(1)
    click(p.estop)
    ok, _ = p.modal_buttons
    click(ok)
    assert live.requests("emergency_stop") == 1
    wait_for(lambda: live.state() is TeamState.ABORTED, 5, "ABORTED")
    body = json.loads(next(pl for v, pl in live.transport.requests if v == "emergency_stop"))
    assert body["confirm"] is True


def test_observer_is_read_only_but_may_land(console: ConsoleApp, live: LiveStation) -> None:
    _panels(console, 1)
    obs = _panels(console, 2)
    console.draw()
    assert obs.panels.start.disabled and not obs.panels.land_all.disabled
    click(obs.panels.start)
    click(obs.panels.estop)
    assert live.requests("preflight") == 0 and live.requests("start") == 0
    assert obs.panels.modal_buttons is None
    assert not console.actions.edit_gamma(2, 2, WIDEN)
    airborne(live, console)
    click(obs.panels.land_all)
    assert live.requests("land") == 1
    console.draw()
    assert any(t == "Read-only" for t, _, _ in obs.panels.shown)


def test_upload_shows_the_validators_report(console: ConsoleApp, live: LiveStation) -> None:
    b = _panels(console)
    bad = live.text.replace("altitude: 1.8", "altitude: 9.8")
    upload(b.panels.upload, "bad.yaml", bad.encode())
    console.draw()
    html = b.panels.report.content
    assert "not a valid mission" in html and "line 30" in html and "geofence" in html
    assert any(lvl == "error" for _, _, lvl in b.panels.shown)
    upload(b.panels.upload, "exp1_short.yaml", live.text.encode())
    console.draw()
    html = b.panels.report.content
    assert "exp1_short.yaml loaded" in html and "formation 1: payload at" in html
    assert console.model.geometry is not None and console.model.geometry.name == "exp1_short"


def test_start_runs_preflight_then_flies(console: ConsoleApp, live: LiveStation) -> None:
    b = _panels(console)
    console.draw()
    click(b.panels.start)
    assert live.requests("preflight") == 1 and live.requests("start") == 1
    wait_for(lambda: live.state() in (TeamState.TAKING_OFF, TeamState.FLYING), 10, "flying")
    console.draw()
    assert "passed" in b.panels.checklist.content


def test_the_preview_worker_answers_a_drag_within_100_ms(
    console: ConsoleApp, live: LiveStation
) -> None:
    """The worker (throttled, latest wins) and the update loop: drag → verdict drawn. The
    fake station steps in this process at 10× real time, so only the median is held to the
    100 ms budget here; bench/bench_console.py measures the p99 with the station elsewhere."""
    b = _panels(console)
    airborne(live, console)
    console.draw()  # the gizmos exist from the first redraw on
    console.actions.preview_interval = 0.03  # the fake station has no loop to stall
    console.actions.start_worker("preview")
    console._loop = threading.Thread(target=console._run, daemon=True)  # the update loop only
    console._loop.start()
    for k in range(12):
        drag(console, "/edit/slot2", (1.2 + 0.03 * k, 0.7, 0.0))
        wait_for(lambda: console.model.snapshot().can_apply(), 5, f"verdict {k}")
    wait_for(lambda: len(console.model.latencies) >= 12, 5, "latencies")
    lat = np.asarray(console.model.latencies)
    assert np.median(lat) < 0.1 and lat.max() < 1.0, lat
    wait_for(lambda: "ACCEPTED" in b.panels.verdict.content, 2, "the verdict drawn")


def test_the_console_is_only_a_client_of_the_station() -> None:
    """No bus sessions, no station internals: the console reaches the team through the client."""
    import ast
    from pathlib import Path

    pkg = Path(__file__).resolve().parents[2] / "groundstation" / "console"
    for path in sorted(pkg.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            banned = ("groundstation.station", "groundstation.companion", "groundstation.sitl")
            for n in names:
                assert not n.startswith((*banned, "zenoh")), (path.name, n)
                if n.startswith("groundstation.bus"):
                    assert n == "groundstation.bus.api", (path.name, n)  # the contract's models


def test_a_pose_echo_is_no_edit(console: ConsoleApp, live: LiveStation) -> None:
    """An update without a drag start (the browser echoing a pose the console set) and float32
    noise on a γ change nothing: no revision, no formation check."""
    import asyncio

    from viser import _messages as vm
    from viser.infra import ClientId

    _panels(console)
    airborne(live, console)
    console.draw()
    msg = vm.TransformControlsUpdateMessage("/edit/slot2", (1.0, 0, 0, 0), (1.3, 0.8, 0.0))
    handler = console.server._websock_server._handle_incoming_message
    loop = console.server.get_event_loop()
    asyncio.run_coroutine_threadsafe(handler(ClientId(0), msg), loop).result(5)
    assert console.model.edit is None
    rev = console.model.set_gamma(2, (1.3, 0.8, 0.0))
    assert console.model.set_gamma(2, (np.float32(1.3), np.float32(0.8), 0.0)) == rev


def test_a_new_edit_after_an_applied_one_gets_its_verdict() -> None:
    """Revisions go on across edits: the applied edit's verdict (kept for the plots) must not
    shadow the next edit's (it did: the side swap after a widen stayed 'checking…')."""
    from groundstation.console.model import Preview
    from tests.client import decision

    m = ConsoleModel()
    m.connect(1)
    for k in range(5):
        rev = m.set_gamma(2, (1.0 + 0.1 * k, 0.6, 0.0))
    m.set_preview(Preview(rev, decision(id=1)))
    m.applied(decision(id=1, applied=True))
    new = m.set_gamma(2, (1.0, -0.6, 0.0))
    assert new > rev
    m.set_preview(Preview(new, decision(id=2, accepted=False)))
    assert m.preview.rev == new and m.edit_request() is None
