"""The station's team safety in fast time: a member that goes silent in flight triggers the
configured response for the whole team (``StationConfig.member_stale``/``member_response``)."""

from __future__ import annotations

import pytest

from groundstation.bus import api
from groundstation.bus import codec as c
from groundstation.bus.api import TeamState as S
from groundstation.station.model import StationConfig
from tests.station.conftest import T0, make_rig


def _flying(mission, **station):
    rig = make_rig(mission, station=station)
    assert rig.call(api.Verb.PREFLIGHT).ok
    rig.call(api.Verb.START)
    assert rig.until(lambda: rig.state() is S.FLYING, 60), rig.model.machine.cause
    rig.run(2.0)
    return rig


def _sent(rig, code: c.CommandCode) -> dict[int, int]:
    out: dict[int, int] = {}
    for drone, _, cmd in rig.rec.commands:
        if cmd.code is code:
            out[drone] = out.get(drone, 0) + 1
    return out


def test_a_silent_member_brings_the_others_down_together_by_their_own_descent(mission) -> None:
    rig = _flying(mission)
    lost = mission.model.ids[-1]
    others = [i for i in mission.model.ids if i != lost]
    rig.team.silent.add(lost)
    t_lost = rig.now
    assert rig.until(lambda: rig.state() is S.LANDING, 5)
    # the trigger after member_stale (1 s) of silence, not before; named with its response
    assert 1.0 < rig.now - t_lost < 1.3, rig.now - t_lost
    ev = next(e for e in rig.rec.events if e.code == "failsafe")
    assert f"drone {lost}" in ev.text and "member_lost" in ev.text and "descend" in ev.text
    assert ev.severity == 2
    assert rig.model.setpoints(rig.now) is None  # the companions fly their own descent now
    rig.run(0.1)  # the commands delivered
    assert set(_sent(rig, c.CommandCode.DESCEND)) == set(others)  # not the silent one
    assert all(rig.team.drones[i].descending for i in others)
    assert rig.until(lambda: rig.state() is S.LANDED, 60), rig.model.machine.cause
    assert c.CommandCode.LAND not in {cmd.code for _, _, cmd in rig.rec.commands}  # no bare LAND
    assert all(not rig.team.drones[i].armed for i in others)


def test_hold_response_pauses_the_team_on_its_slots(mission) -> None:
    rig = _flying(mission, member_response="hold")
    rig.team.silent.add(mission.model.ids[0])
    assert rig.until(lambda: rig.state() is S.PAUSED, 5)
    assert "member_lost" in rig.model.machine.cause
    rig.run(2.0)
    tau, rate, _ = rig.model.live.clock.at(rig.model.mission_time(rig.now))
    rig.run(1.0)
    assert rate == 0.0 and rig.model.live.clock.at(rig.model.mission_time(rig.now))[0] == tau
    assert rig.model.setpoints(rig.now) is not None  # still streamed: every drone holds its slot
    assert not _sent(rig, c.CommandCode.DESCEND) and not _sent(rig, c.CommandCode.LAND)


def test_land_response_sends_land_to_every_drone(mission) -> None:
    rig = _flying(mission, member_response="land")
    rig.team.silent.add(mission.model.ids[0])
    assert rig.until(lambda: rig.state() is S.LANDING, 5)
    assert set(_sent(rig, c.CommandCode.LAND)) == set(mission.model.ids)


def test_a_refused_descent_falls_back_to_land_for_all(mission) -> None:
    rig = _flying(mission)
    lost, other = mission.model.ids[-1], mission.model.ids[0]
    rig.team.refuse[c.CommandCode.DESCEND] = other
    rig.team.silent.add(lost)
    assert rig.until(lambda: bool(_sent(rig, c.CommandCode.LAND)), 10)
    assert any("coordinated descent failed" in e.text for e in rig.rec.events)


def test_none_response_and_a_grounded_team_do_nothing(mission) -> None:
    rig = _flying(mission, member_response="none")
    rig.team.silent.add(mission.model.ids[0])
    rig.run(3.0)
    assert rig.state() is S.FLYING  # reported (a warning), nothing done
    ev = [e for e in rig.rec.events if e.code == "failsafe"]
    assert len(ev) == 1 and ev[0].severity == 4 and ev[0].text.endswith("→ none"), ev
    assert not _sent(rig, c.CommandCode.DESCEND) and not _sent(rig, c.CommandCode.LAND)
    idle = make_rig(mission)
    idle.team.silent.add(mission.model.ids[0])
    idle.run(3.0)
    assert not any(e.code == "failsafe" for e in idle.rec.events)


def test_a_short_gap_in_telemetry_is_not_a_lost_member(mission) -> None:
    rig = _flying(mission)
    rig.team.silent.add(mission.model.ids[0])
    rig.run(0.8)
    rig.team.silent.clear()
    rig.run(3.0)
    assert rig.state() is S.FLYING


def test_station_config_refuses_an_unknown_response() -> None:
    with pytest.raises(
        ValueError, match="member_response must be one of none, hold, descend, land"
    ):
        StationConfig(member_response="panic")
    with pytest.raises(ValueError, match="member_stale must be > 0"):
        StationConfig(member_stale=0.0)
    assert T0 >= 0


# --- the other triggers (groundstation.station.safety) --------------------------------------------


def _failsafe_events(rig) -> list[api.StationEvent]:
    return [e for e in rig.rec.events if e.code == "failsafe"]


def test_battery_critical_lands_the_team_and_battery_low_descends(mission) -> None:
    rig = _flying(mission)
    low = mission.model.ids[1]
    rig.team.battery_pct[low] = 20  # low (≤ 25 %), not critical
    t0 = rig.now
    assert rig.until(lambda: rig.state() is S.LANDING, 5)
    assert 2.0 <= rig.now - t0 < 2.3, rig.now - t0  # held for `after` (2 s) first
    ev = _failsafe_events(rig)[0]
    assert "battery_low" in ev.text and "20 %" in ev.text and ev.text.endswith("→ descend")
    assert ev.drone == low
    rig.run(0.1)
    assert set(_sent(rig, c.CommandCode.DESCEND)) == set(mission.model.ids)  # it can follow


def test_battery_critical_is_land_all(mission) -> None:
    rig = _flying(mission)
    rig.team.battery_pct[mission.model.ids[0]] = 10
    assert rig.until(lambda: rig.state() is S.LANDING, 5)
    ev = _failsafe_events(rig)
    assert [e.text.split(":")[0] for e in ev] == ["battery_critical"], ev
    assert set(_sent(rig, c.CommandCode.LAND)) == set(mission.model.ids)


def test_a_flight_controller_landing_on_its_own_takes_the_others_down_with_it(mission) -> None:
    """Drone 3's flight controller switches to LAND (its own failsafe): the others descend with
    it (DESCEND to them, not to drone 3, whose autopilot is landing already)."""
    rig = _flying(mission)
    own = mission.model.ids[-1]
    rig.team.drones[own].mode = 9  # LAND
    assert rig.until(lambda: rig.state() is S.LANDING, 2)
    ev = _failsafe_events(rig)[0]
    assert "fc_failsafe" in ev.text and "mode 9" in ev.text and ev.drone == own
    rig.run(0.1)
    assert set(_sent(rig, c.CommandCode.DESCEND)) == set(mission.model.ids) - {own}


def test_tracking_error_holds_then_a_stronger_trigger_escalates(mission) -> None:
    """A drone 0.8 m off its reference for 1 s: TEAM HOLD (paused, still streaming); then the
    flight controller's link is lost on another drone: the hold becomes a descent."""
    rig = _flying(mission)
    a, b = mission.model.ids[0], mission.model.ids[1]
    rig.team.track_offset[a] = (0.8, 0.0, 0.0)
    assert rig.until(lambda: rig.state() is S.PAUSED, 3)
    assert "tracking_error" in rig.model.machine.cause and "0.80 m off" in rig.model.machine.cause
    assert rig.model.setpoints(rig.now) is not None
    rig.run(1.0)
    assert rig.state() is S.PAUSED  # fired once: no second hold, nothing else
    rig.team.fc_age[b] = 2.5
    assert rig.until(lambda: rig.state() is S.LANDING, 2)
    assert "fc_link_lost" in rig.model.machine.cause
    rig.run(0.1)
    assert b not in _sent(rig, c.CommandCode.DESCEND) and a in _sent(rig, c.CommandCode.DESCEND)


def test_a_cable_pulling_harder_than_the_plan_allows_holds(mission) -> None:
    rig = _flying(mission)
    i = mission.model.ids[0]
    planned = rig.model._planned_tension  # the mission's largest static tension (2.44 N)
    assert 2.0 < planned < 3.0, planned
    rig.team.d_hat[i] = (0.0, 0.0, -(0.8 * 9.80665 + 1.8 * planned))  # within 2x: nothing
    rig.run(1.5)
    assert rig.state() is S.FLYING
    rig.team.d_hat[i] = (0.0, 0.0, -(0.8 * 9.80665 + 3.0 * planned))
    assert rig.until(lambda: rig.state() is S.PAUSED, 2)
    assert "cable_pull" in rig.model.machine.cause
    assert "3.0× the plan's 2.4 N" in rig.model.machine.cause, rig.model.machine.cause


def test_leaving_the_geofence_descends_and_mocap_lost_descends(mission) -> None:
    rig = _flying(mission)
    hi = mission.model.safety.geofence.hi
    i = mission.model.ids[0]
    rig.team.track_offset[i] = (0.0, 0.0, float(hi[2]))  # well above the ceiling of the fence
    assert rig.until(lambda: rig.state() is S.LANDING, 2)
    kinds = {e.text.split(":")[0] for e in _failsafe_events(rig)}
    assert "geofence" in kinds, kinds
    rig2 = _flying(mission)
    rig2.team.mocap_state[mission.model.ids[2]] = "LOST"
    assert rig2.until(lambda: rig2.state() is S.LANDING, 3)
    assert "mocap_lost" in rig2.model.machine.cause


def test_a_trigger_set_to_none_only_reports(mission) -> None:
    rig = _flying(mission, triggers={"battery_low": {"response": "none"}})
    rig.team.battery_pct[mission.model.ids[0]] = 22
    rig.run(3.0)
    assert rig.state() is S.FLYING
    ev = _failsafe_events(rig)
    assert len(ev) == 1 and ev[0].text.endswith("→ none"), ev


def test_trigger_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="unknown trigger 'batery_low'"):
        StationConfig(triggers={"batery_low": {"threshold": 20}})
    with pytest.raises(ValueError, match="response must be one of"):
        StationConfig(triggers={"battery_low": {"response": "panic"}})
    with pytest.raises(TypeError):
        StationConfig(triggers={"battery_low": {"treshold": 20}})


def test_a_descent_is_not_sent_to_a_drone_already_landing_on_its_own(mission) -> None:
    """Drone 3's mocap is lost and its flight controller's EKF failsafe lands it; ``mocap_lost``
    fires first (here fc_failsafe waits 5 s): DESCEND goes to the drones still in GUIDED only
    (drone 3's companion would refuse it, and a refusal used to turn the descent into LAND for
    all), and the team is LANDED once drone 3, heard from, has disarmed too."""
    rig = _flying(mission, triggers={"fc_failsafe": {"after": 5.0}})
    own = mission.model.ids[-1]
    d = rig.team.drones[own]
    rig.team.mocap_state[own] = "LOST"
    d.mode, d.controlling, d.landing = 9, False, True
    assert rig.until(lambda: rig.state() is S.LANDING, 3)
    assert "mocap_lost" in rig.model.machine.cause
    rig.run(0.2)
    assert set(_sent(rig, c.CommandCode.DESCEND)) == set(mission.model.ids) - {own}
    assert not _sent(rig, c.CommandCode.LAND)  # no fallback
    assert rig.until(lambda: rig.state() is S.LANDED, 60), rig.model.machine.cause
    assert not any("unknown" in e.text for e in _failsafe_events(rig))  # drone 3 was heard


def test_cable_pull_reads_the_observer_only_while_the_companion_controls(mission) -> None:
    """A drone whose companion is not flying it (its flight controller on its own) reports a D̂
    that is no cable's pull: it does not trip ``cable_pull``."""
    rig = _flying(mission)
    i = mission.model.ids[0]
    rig.team.drones[i].controlling = False
    rig.team.d_hat[i] = (0.0, 0.0, -(0.8 * 9.80665 + 5.0 * rig.model._planned_tension))
    rig.run(2.0)
    assert rig.state() is S.FLYING
    assert not _failsafe_events(rig)


def test_a_starved_companion_holds_the_team(mission) -> None:
    """A companion reports its force loop starved of CPU (TEL_STARVED, after its own 0.5 s):
    TEAM HOLD at once, the plan frozen, every drone on its slot; nothing else fires."""
    rig = _flying(mission)
    i = mission.model.ids[1]
    rig.team.starved.add(i)
    assert rig.until(lambda: rig.state() is S.PAUSED, 1.0)
    assert "companion_starved" in rig.model.machine.cause, rig.model.machine.cause
    ev = _failsafe_events(rig)
    assert len(ev) == 1 and ev[0].drone == i and ev[0].text.endswith("→ hold"), ev
    rig.run(2.0)
    assert rig.state() is S.PAUSED and rig.model.setpoints(rig.now) is not None
