"""The station's pure model in fast time: flight procedures, retries, refusals, decisions."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.bus import api
from groundstation.bus import codec as c
from groundstation.bus.api import ApiError
from groundstation.bus.api import TeamState as S
from tests.station.conftest import T0, make_rig

WIDEN = {2: (1.65, 0.95, 0.0), 3: (1.65, -0.95, 0.0)}
SWAP = {2: (1.0, -0.6, 0.0), 3: (1.0, 0.6, 0.0)}


def _fly_to_pause(rig) -> None:
    assert rig.call(api.Verb.PREFLIGHT).ok
    rig.call(api.Verb.TAKEOFF)
    assert rig.until(lambda: rig.state() is S.PAUSED, 60), rig.model.machine.cause
    rig.run(1.5)  # the pause ramp is over


def test_start_flies_the_whole_plan_through_lossy_links(mission) -> None:
    rig = make_rig(mission, loss=0.4, seed=3)
    assert rig.call(api.Verb.PREFLIGHT).ok
    seen = [rig.state()]
    rig.call(api.Verb.START)
    while rig.now < T0 + 200 and rig.state() not in (S.LANDED, S.ABORTED):
        rig.step()
        if rig.state() is not seen[-1]:
            seen.append(rig.state())
    assert seen == [S.READY, S.TAKING_OFF, S.FLYING, S.LANDING, S.LANDED], rig.model.machine.cause
    st = rig.model.tracker.stats
    assert rig.team.lost_copies > 5  # the link really lost copies ...
    assert st.timeouts == 0 and st.refused == 0 and st.acked == st.sent  # ... and no command
    assert all(not d.armed and d.pos[2] == 0.0 for d in rig.team.drones.values())
    # each command acted on once per drone, however many copies arrived
    assert all(d.acted == len(d.acks) for d in rig.team.drones.values())


def test_mission_time_is_monotone_and_plan_time_freezes_while_paused(rig) -> None:
    _fly_to_pause(rig)
    st0 = rig.model.status(rig.now)
    sp0 = rig.model.setpoints(rig.now)
    rig.run(3.0)
    st1 = rig.model.status(rig.now)
    sp1 = rig.model.setpoints(rig.now)
    assert st1.mission_time == pytest.approx(st0.mission_time + 3.0)
    assert st1.plan_time == pytest.approx(st0.plan_time) and st1.plan_rate == 0.0
    np.testing.assert_allclose(sp0[1].pos, sp1[1].pos, atol=1e-12)
    assert np.abs(sp1[1].vel).max() == 0.0


def test_sequence_failure_aborts_and_lands(mission) -> None:
    rig = make_rig(mission, refuse={c.CommandCode.START_CONTROL: 2})
    assert rig.call(api.Verb.PREFLIGHT).ok
    rig.call(api.Verb.START)
    assert rig.until(lambda: rig.state() is S.ABORTED, 60)
    assert "drone 2: START_CONTROL refused" in rig.model.machine.cause
    assert rig.until(lambda: all(not d.armed for d in rig.team.drones.values()), 60)
    lands = {d for d, _, cmd in rig.rec.commands if cmd.code is c.CommandCode.LAND}
    assert lands == {1, 2, 3}


def test_a_silent_drone_times_out_and_the_team_is_landed(mission) -> None:
    rig = make_rig(mission)
    assert rig.call(api.Verb.PREFLIGHT).ok
    rig.call(api.Verb.ARM)
    assert rig.until(lambda: rig.state() is S.ARMED, 10)
    rig.team.silent.add(3)  # drone 3's companion stops answering
    rig.call(api.Verb.TAKEOFF)
    assert rig.until(lambda: rig.state() is S.ABORTED, 30)
    assert "drone 3: TAKEOFF not acknowledged" in rig.model.machine.cause


def test_refusals_carry_reasons(rig) -> None:
    with pytest.raises(ApiError, match="cannot arm while IDLE: run preflight"):
        rig.call(api.Verb.ARM)
    with pytest.raises(ApiError, match="cannot pause while IDLE"):
        rig.call(api.Verb.PAUSE)
    with pytest.raises(ApiError, match="needs confirm=True"):
        rig.call(api.Verb.EMERGENCY_STOP)
    with pytest.raises(ApiError, match="FLYING or PAUSED"):
        rig.call(api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=WIDEN))
    assert rig.state() is S.IDLE


def test_preflight_failure_keeps_the_team_on_the_ground(mission) -> None:
    rig = make_rig(mission)
    rig.team.drones[2].pos[:2] += 1.0  # not where the mission starts it
    rig.run(2.5)
    rep = rig.call(api.Verb.PREFLIGHT)
    assert not rep.ok and rig.state() is S.PREFLIGHT
    bad = [(i.drone, i.name) for i in rep.failures()]
    assert bad == [(2, "start_position")]
    assert "drone 2 start_position" in rig.model.machine.cause
    with pytest.raises(ApiError, match="cannot arm while PREFLIGHT"):
        rig.call(api.Verb.ARM)


def test_widen_is_accepted_and_flown_with_its_prediction(rig) -> None:
    _fly_to_pause(rig)
    dec = rig.call(api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=WIDEN, blend=5.0))
    assert dec.accepted and not dec.applied, dec.reasons
    assert dec.payload_lift > 0.3  # the wider formation raises the payload (paper exp. 1)
    assert dec.elapsed_ms < 50
    before = rig.model.setpoints(rig.now)[1].pos.copy()
    rig.run(1.0)
    np.testing.assert_allclose(rig.model.setpoints(rig.now)[1].pos, before, atol=1e-9)  # not flown
    applied = rig.call(api.Verb.APPLY_FORMATION, api.ApplyFormation(decision=dec.id))
    assert applied.applied and applied.accepted
    rig.run(6.5)
    st = rig.model.status(rig.now)
    for i, g in WIDEN.items():
        np.testing.assert_allclose(st.gammas[i], g, atol=1e-9)
    pos = rig.model.setpoints(rig.now)[1].pos
    np.testing.assert_allclose(pos[1] - pos[0], WIDEN[2], atol=1e-9)


def test_side_swap_is_refused_for_separation_and_never_flown(rig) -> None:
    _fly_to_pause(rig)
    before = rig.model.setpoints(rig.now)[1].pos.copy()
    dec = rig.call(api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=SWAP, apply=True))
    assert not dec.accepted and not dec.applied
    assert any("separation" in r or "apart" in r for r in dec.reasons), dec.reasons
    with pytest.raises(ApiError, match="was refused"):
        rig.call(api.Verb.APPLY_FORMATION, api.ApplyFormation(decision=dec.id))
    rig.run(5.0)
    np.testing.assert_allclose(rig.model.setpoints(rig.now)[1].pos, before, atol=1e-12)
    assert rig.rec.decisions[-1].id == dec.id


def test_goto_needs_a_pause_and_is_checked(rig) -> None:
    _fly_to_pause(rig)
    lead = np.array(rig.model.setpoints(rig.now)[1].pos[0])
    target = tuple(lead + np.array([0.5, 0.0, 0.0]))
    dec = rig.call(api.Verb.GOTO, api.Goto(target=target))
    assert dec.accepted and dec.applied, dec.reasons
    rig.run(dec.t_end - dec.t_start + 0.5)
    np.testing.assert_allclose(rig.model.setpoints(rig.now)[1].pos[0], target, atol=1e-9)
    far = api.Goto(target=(50.0, 0.0, 1.8))
    dec = rig.call(api.Verb.GOTO, far)
    assert not dec.accepted and any("geofence" in r for r in dec.reasons), dec.reasons
    rig.call(api.Verb.RESUME)
    with pytest.raises(ApiError, match="pause first"):
        rig.call(api.Verb.GOTO, far)


def test_emergency_stop_force_disarms_everyone(rig) -> None:
    _fly_to_pause(rig)
    tr = rig.call(api.Verb.EMERGENCY_STOP, api.EmergencyStop(confirm=True))
    assert tr.state is S.ABORTED and rig.model.setpoints(rig.now) is None
    rig.run(0.5)
    disarms = [cmd for _, _, cmd in rig.rec.commands if cmd.code is c.CommandCode.DISARM]
    assert disarms and all(cmd.p2 == 21196.0 for cmd in disarms)
    assert all(not d.armed for d in rig.team.drones.values())


def test_upload_refuses_an_invalid_mission_with_line_numbers(rig, mission) -> None:
    bad = mission.text.replace("max_speed: 1.5", "max_speed: -1")
    with pytest.raises(ApiError) as e:
        rig.call(api.Verb.UPLOAD_MISSION, api.UploadMission(text=bad, filename="bad.yaml"))
    assert e.value.code == "invalid_mission"
    assert any(r.startswith("line ") and "max_speed" in r for r in e.value.reasons), e.value
    info = rig.call(
        api.Verb.UPLOAD_MISSION, api.UploadMission(text=mission.text, filename="a.yaml")
    )
    assert info.sha256 == mission.sha256 and info.drones == [1, 2, 3]


def test_link_states_and_events(mission) -> None:
    rig = make_rig(mission)
    assert rig.model.registry[1].link == "ok"
    rig.team.silent.add(1)
    rig.run(1.2)
    assert rig.model.registry[1].link == "warn"
    rig.run(3.0)
    assert rig.model.registry[1].link == "lost"
    texts = [e.text for e in rig.rec.events if e.code == "link"]
    assert texts[-2:] == ["drone 1 link ok → warn", "drone 1 link warn → lost"]


def test_payload_estimate_from_the_observers(rig) -> None:
    """D̂_i = −m_i g e3 + T_i u_i at a static equilibrium: the station recovers the payload's
    position and the tensions from the observers alone."""
    from groundstation.core.frames import GRAVITY
    from groundstation.core.planning.equilibrium import hanging_equilibrium

    _fly_to_pause(rig)
    team = rig.model.mission.model.team_params()
    ids = rig.model.ids
    x = np.array([rig.team.drones[i].pos for i in ids])
    eq = hanging_equilibrium(x, team.cable_length, float(team.payload_mass[0]))
    assert eq.ok and eq.taut.all()
    for k, i in enumerate(ids):
        u = (eq.pos - x[k]) / np.linalg.norm(eq.pos - x[k])
        d = -team.mass[k] * GRAVITY * np.array([0.0, 0.0, 1.0]) + eq.tensions[k] * u
        rig.team.d_hat[i] = tuple(map(float, d))
    rig.run(0.1)
    est = rig.model.drone_states(rig.now).payload_estimate
    assert est is not None and est.ok and est.taut == ids
    np.testing.assert_allclose(est.pos, eq.pos, atol=1e-4)  # float32 on the bus
    np.testing.assert_allclose([est.tensions[i] for i in ids], eq.tensions, rtol=1e-3)
    assert est.payload_mass == pytest.approx(float(team.payload_mass[0]), rel=1e-3)
    # computed at most once a telemetry period: the same estimate within 50 ms, a new one after
    rig.team.d_hat.clear()  # the observers change (back to hover-only D̂)
    rig.run(0.02)
    assert rig.model.payload_estimate(rig.now) is rig.model.payload_estimate(rig.now + 0.01)
    rig.run(0.06)
    again = rig.model.payload_estimate(rig.now)
    assert again is not est and again.pos != est.pos


def test_a_drone_that_never_disarms_is_landed_again_and_named(mission) -> None:
    rig = make_rig(mission)
    rig.model.cfg.land_timeout = 5.0
    _fly_to_pause(rig)
    rig.team.stuck.add(2)
    rig.call(api.Verb.LAND)
    rig.run(12.0)
    assert rig.state() is S.LANDING
    lands = [d for d, _, cmd in rig.rec.commands if cmd.code is c.CommandCode.LAND]
    assert lands.count(2) >= 3 and lands.count(1) >= 2  # LAND again, to every drone
    texts = [e.text for e in rig.rec.events if e.code == "land"]
    assert texts and "still armed: [2]; LAND again" in texts[-1], texts
    rig.team.stuck.clear()
    assert rig.until(lambda: rig.state() is S.LANDED, 30)


def test_slow_verbs_are_prepared_off_the_loop(rig, mission, monkeypatch) -> None:
    """StationApi.prepare (a worker thread in the service) does the mission's parsing and checks;
    the request on the loop then finds the result and does not do it again."""
    import groundstation.station.model as model_mod
    from groundstation.station.handler import StationApi

    calls = []
    real = model_mod.accept_mission
    monkeypatch.setattr(model_mod, "accept_mission", lambda t, s: calls.append(s) or real(t, s))
    h = StationApi(rig.model, lambda: rig.now)
    body = api.UploadMission(text=mission.text, filename="up.yaml").model_dump_json().encode()
    h.prepare("upload_mission", body)
    assert calls == ["up.yaml"]
    rep = api.Reply.model_validate_json(h.handle("upload_mission", body))
    assert rep.ok and calls == ["up.yaml"]
    bad = api.UploadMission(text="version: 1\n", filename="bad.yaml").model_dump_json().encode()
    h.prepare("upload_mission", bad)  # a refusal is kept too, and reported by handle()
    rep = api.Reply.model_validate_json(h.handle("upload_mission", bad))
    assert not rep.ok and rep.error.code == "invalid_mission" and calls.count("bad.yaml") == 1


def test_a_team_landed_by_its_failsafes_is_aborted_not_left_paused(rig) -> None:
    _fly_to_pause(rig)
    for d in rig.team.drones.values():  # every flight controller landed and disarmed on its own
        d.armed, d.controlling = False, False
    rig.run(1.0)
    assert rig.state() is S.PAUSED  # not at once: 2 s of every drone disarmed
    rig.run(1.5)
    assert rig.state() is S.ABORTED and "flight-controller failsafes" in rig.model.machine.cause
    assert rig.model.setpoints(rig.now) is None
