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
    assert rig.state() is S.FLYING and not any(e.code == "failsafe" for e in rig.rec.events)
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
    with pytest.raises(ValueError, match="member_response must be one of descend, hold"):
        StationConfig(member_response="panic")
    with pytest.raises(ValueError, match="member_stale must be > 0"):
        StationConfig(member_stale=0.0)
    assert T0 >= 0
