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
    for sup in ("DESCEND", "CLEAR"):  # a companion lowering the payload on its own
        assert drone_look(ok.model_copy(update={"armed": True, "supervisor": sup})) == "failsafe"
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
    z = f"{pv.decision.payload_pos[2]:.2f} m"
    assert z in console.scene.ghost_label.text and z in p.verdict.content  # one decision drawn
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


# --- the leader's goto -----------------------------------------------------------------------


def _leader_ref(app: ConsoleApp) -> np.ndarray:
    lead = app.model.leader_ref()
    assert lead is not None
    return np.asarray(lead)


def test_goto_and_formation_edits_exclude_each_other() -> None:
    """One edit at a time, revisions from one counter: a formation verdict never answers a
    leader move (nor the other way round), and opening one edit drops the other."""
    from groundstation.bus.api import DroneStates
    from groundstation.console.model import MissionGeometry, Preview
    from tests.client import decision

    m = ConsoleModel()
    m.connect(1)
    geo = MissionGeometry(
        "m", "", (1, 2), 1, None, 0.0, None, (), (), np.zeros((2, 3)), {2: (1.0, 0.0, 0.0)}, 0.8, {}
    )  # type: ignore[arg-type]
    m.set_geometry(geo)
    m.on_drones(
        DroneStates(
            t=0.0, drones=[DroneStatus(id=1, link="ok", telemetry_age=0.1, ref_pos=(0.5, 0.0, 1.8))]
        )
    )
    f = m.set_gamma(2, (1.2, 0.0, 0.0))
    g = m.jog(0, 0.25)
    assert m.edit is None and m.goto is not None and g > f
    assert m.goto.base == (0.5, 0.0, 1.8) and m.goto.target == (0.75, 0.0, 1.8)
    m.set_preview(Preview(f, decision(id=1)))  # the dropped formation edit's verdict: ignored
    assert m.preview is None and m.goto_request() == (g, (0.75, 0.0, 1.8), None)
    m.set_preview(Preview(g, decision(id=2), kind="goto"))
    assert m.snapshot().can_go() and not m.snapshot().can_apply() and not m.pending()
    assert m.set_goto((0.75, 0.0, 1.8)) == g  # the same target is no new revision
    m.set_goto_duration(6.0)
    assert m.goto_request() == (g + 1, (0.75, 0.0, 1.8), 6.0)  # the verdict depends on it
    assert m.set_goto((1.0, 0.3, 2.5), keep_z=True) == g + 2 and m.goto.target[2] == 1.8
    m.set_gamma(2, (1.3, 0.0, 0.0))
    assert m.goto is None and m.edit is not None
    with pytest.raises(ValueError, match="finite"):
        m.set_goto((0.0, float("nan"), 1.0))


def test_leader_jog_previews_the_team_and_apply_flies_it(
    console: ConsoleApp, live: LiveStation
) -> None:
    """Jog buttons move the leader's target; the station checks the move (goto, apply=False),
    the whole team's ghosts stand at the target, green; the leader's button flies it (goto
    again, checked again) and the team's reference moves there, seen through the client."""
    b = _panels(console)
    console.draw()
    leader = b.gizmos.leader
    assert leader is not None and not leader.visible  # the team is on the ground
    airborne(live, console)
    console.draw()
    p = b.panels
    lead = _leader_ref(console)
    assert leader.visible and np.allclose(leader.position, lead, atol=1e-3)
    assert p.go.disabled and "drag the leader's gizmo" in p.goto_verdict.content
    p.jog_step.value = 0.2
    p.jog.value = "+x"
    p.jog.value = "+x"
    p.jog.value = "-y"
    target = lead + np.array((0.4, -0.2, 0.0))
    assert np.allclose(console.model.goto.target, target, atol=1e-6)
    console.draw()
    assert "checking" in p.goto_verdict.content and p.go.disabled
    assert np.allclose(leader.position, target, atol=1e-3)  # the gizmo follows the jogs
    pv = console.actions.check_now()
    assert pv is not None and pv.kind == "goto" and pv.decision is not None
    assert pv.decision.accepted and not pv.decision.applied, pv
    assert live.requests("goto") == 1 and live.requests("request_formation") == 0
    console.draw()
    sc = console.scene
    assert "ACCEPTED" in p.goto_verdict.content and not p.go.disabled
    assert p.apply.disabled  # the formation's Apply does not fly a leader move
    assert tuple(sc.ghosts.batched_colors[0]) == (40, 190, 80)
    ghosts = np.asarray(sc.ghosts.batched_positions) + lead  # the ghosts ride on the leader
    gam = console.model.status.gammas
    want = np.array([target + np.asarray(gam.get(i, (0.0, 0.0, 0.0))) for i in (1, 2, 3)])
    assert np.allclose(ghosts, want, atol=1e-3)
    assert sc.goto_arrow.visible and sc.ghost_payload.visible
    assert np.allclose(sc.ghost_payload.position, pv.decision.payload_pos, atol=1e-4)
    z = f"{pv.decision.payload_pos[2]:.2f} m"
    assert z in sc.ghost_label.text and z in p.goto_verdict.content
    assert np.allclose(np.asarray(p.goto_target.value), target, atol=1e-3)
    click(p.go)
    assert live.requests("goto") == 2
    assert console.model.goto is None
    console.draw()
    assert "flying" in p.goto_verdict.content and p.go.disabled
    assert not sc.ghosts.visible
    body = json.loads([pl for v, pl in live.transport.requests if v == "goto"][-1])
    assert body["apply"] is True and np.allclose(body["target"], target)

    def arrived() -> bool:
        ds = console.station.drones()
        ref = next(d.ref_pos for d in ds.drones if d.id == 1)
        return bool(np.allclose(ref, target, atol=0.01))

    wait_for(arrived, 30, "the leader's reference at the target")
    st = console.station.status()
    assert np.allclose(st.leader_offset, (0.4, -0.2, 0.0), atol=0.01)  # from the plan's x_1d
    follower = next(d for d in console.station.drones().drones if d.id == 2)
    assert np.allclose(follower.ref_pos, target + np.asarray(st.gammas[2]), atol=0.01)
    wait_for(lambda: np.linalg.norm(console.model.status.leader_offset) > 0.4, 5, "the offset")
    console.draw()
    assert "offset from the plan" in p.goto_verdict.content and not p.goto_back.disabled
    click(p.goto_back)  # a move back onto the plan, previewed like any other
    assert np.allclose(console.model.goto.target, lead, atol=0.011)


def test_leader_drag_out_of_the_fence_is_red_and_cannot_fly(
    console: ConsoleApp, live: LiveStation
) -> None:
    """The leader's gizmo dragged through viser's message path: outside the geofence the
    station refuses, the ghosts are red with the reason, the button sends nothing; cancel
    snaps the gizmo back onto the leader."""
    b = _panels(console)
    airborne(live, console)
    console.draw()
    lead = _leader_ref(console)
    far = (lead[0] + 9.0, lead[1], lead[2] + 0.7)
    drag(console, "/edit_leader", far)
    wait_for(lambda: console.model.goto is not None, 5, "the drag's callback")
    assert console.model.goto.target == (round(far[0], 3), round(lead[1], 3), round(lead[2], 3))
    pv = console.actions.check_now()
    assert pv.kind == "goto" and pv.decision is not None and not pv.decision.accepted
    assert any("geofence" in r for r in pv.decision.reasons), pv.decision.reasons
    console.draw()
    p = b.panels
    assert "REFUSED" in p.goto_verdict.content and "geofence" in p.goto_verdict.content
    assert p.go.disabled and tuple(console.scene.ghosts.batched_colors[0]) == (225, 45, 45)
    click(p.go)  # pressed anyway (a stale page): nothing flies
    assert live.requests("goto") == 1
    console.draw()
    assert any("Nothing to fly" in t for t, _, _ in p.shown)
    click(p.goto_cancel)
    console.draw()
    assert console.model.goto is None and not console.scene.ghosts.visible
    assert np.allclose(b.gizmos.leader.position, lead, atol=1e-3)
    assert np.allclose(console.station.status().leader_offset, (0.0, 0.0, 0.0))


def test_a_leader_move_while_flying_is_refused_by_the_station(
    console: ConsoleApp, live: LiveStation
) -> None:
    """The station checks a goto only while the plan holds: flying, the leader's gizmo is
    hidden and a typed target shows the station's refusal, not a verdict."""
    b = _panels(console)
    airborne(live, console)
    console.station.start()
    wait_for(lambda: console.model.status.state is TeamState.FLYING, 10, "FLYING")
    console.draw()
    assert not b.gizmos.leader.visible and b.panels.goto_target.disabled
    assert "pause the team" in b.panels.goto_verdict.content
    assert console.actions.edit_goto(1, (0.0, 0.0, 1.8), by_input=True)
    pv = console.actions.check_now()
    assert pv.decision is None and "pause first" in pv.error
    console.draw()
    assert "cannot check" in b.panels.goto_verdict.content and b.panels.go.disabled


# --- who may do what ---------------------------------------------------------------------------


def test_land_all_is_for_every_browser_the_rest_for_the_controller(
    console: ConsoleApp, live: LiveStation
) -> None:
    """LAND ALL from an observer and with nobody in control; abort, emergency stop, apply and
    the leader's move only from the browser in control, even called past the disabled buttons,
    and a first action does not survive control moving to another browser."""
    ctl = _panels(console, 1)
    obs = _panels(console, 2)
    airborne(live, console)
    console.draw()
    a = console.actions
    assert not a.abort_request(2) and not a.abort_confirm(2)
    assert not a.estop_request(2) and not a.estop_confirm(2)
    assert a.apply(2) is None and a.apply_goto(2) is None
    assert not a.jog(2, "+x", 0.2) and not a.edit_goto(2, (0.0, 0.0, 1.8))
    assert console.model.goto is None
    for verb in ("abort", "emergency_stop", "apply_formation", "goto"):
        assert live.requests(verb) == 0, verb
    click(ctl.panels.estop)  # the controller's first action opens the confirmation ...
    assert console.model.estop.pending(console.clock())
    click(obs.panels.take)  # ... the observer takes control ...
    assert console.model.controller == 2 and not console.model.estop.pending(console.clock())
    ok, _ = ctl.panels.modal_buttons
    click(ok)  # ... and the old controller's MOTORS OFF sends nothing
    assert live.requests("emergency_stop") == 0
    console.model.release_control(2)
    assert console.model.controller is None
    click(obs.panels.land_all)  # nobody in control: LAND ALL still lands
    assert live.requests("land") == 1
    wait_for(lambda: live.state() in (TeamState.LANDING, TeamState.LANDED), 10, "landing")
    console.draw()
    assert not ctl.panels.land_all.disabled and not obs.panels.land_all.disabled


def test_a_preview_the_station_says_to_ask_again_is_asked_again(
    console: ConsoleApp, live: LiveStation
) -> None:
    """The station refuses a check with code conflict (its reference changed meanwhile) or busy
    (too many queued): the verdict stays 'checking…' and the next check asks again."""
    from groundstation.bus.api import ApiError, ErrorInfo

    b = _panels(console)
    airborne(live, console)
    console.draw()
    real = console.station.request_formation
    calls = []

    def once_conflict(*a, **kw):
        calls.append(a)
        if len(calls) == 1:
            raise ApiError(ErrorInfo(code="conflict", message="the formation changed: ask again"))
        return real(*a, **kw)

    console.station.request_formation = once_conflict  # type: ignore[method-assign]
    b.panels.gammas[2].value = WIDEN
    pv = console.actions.check_now()
    assert pv.retry and console.model.pending()
    console.draw()
    assert "checking" in b.panels.verdict.content and "ask again" in b.panels.verdict.content
    pv = console.actions.check_now()
    assert pv.decision is not None and pv.decision.accepted and not console.model.pending()
    assert len(calls) == 2
