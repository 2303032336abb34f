"""Acceptance: MAVSDK (the native mavsdk 4.x binding), a MAVLink client that is not ours, flies a
SITL vehicle started with mocap-direct: telemetry, a parameter round trip, arm, take-off, land."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")


async def _first(gen, timeout: float = 10.0, cond=None):
    async def go():
        async for x in gen:
            if cond is None or cond(x):
                return x

    try:
        return await asyncio.wait_for(go(), timeout)
    finally:
        await gen.aclose()


async def _mission(port: int, log: dict) -> None:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    def mode(x) -> str:
        return FlightMode(int(x)).name

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, action, param = TelemetryAsync(system), ActionAsync(system), ParamAsync(system)
        log["autopilot"] = (await system.autopilot_type()).name

        pv = await _first(tel.subscribe_position_velocity_ned())
        log["pos0"] = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
        att = await _first(tel.subscribe_attitude_euler())
        log["att0"] = (att.roll_deg, att.pitch_deg, att.yaw_deg)
        log["mode0"] = mode(await _first(tel.subscribe_flight_mode()))
        log["armed0"] = await _first(tel.subscribe_armed())

        await param.set_param_float("GUID_TIMEOUT", 2.5)
        log["guid_timeout"] = await param.get_param_float("GUID_TIMEOUT")
        await param.set_param_int("FS_EKF_ACTION", 1)
        log["fs_ekf_action"] = await param.get_param_int("FS_EKF_ACTION")

        await action.set_takeoff_altitude(1.0)
        await action.arm()
        log["armed1"] = await _first(tel.subscribe_armed(), 5, lambda a: a)
        await action.takeoff()
        pv = await _first(
            tel.subscribe_position_velocity_ned(), 15, lambda p: p.position.down_m < -0.85
        )
        log["climbed"] = -pv.position.down_m
        log["mode1"] = mode(await _first(tel.subscribe_flight_mode()))
        await action.land()
        t_land = time.monotonic()
        log["mode2"] = mode(
            await _first(tel.subscribe_flight_mode(), 5, lambda f: mode(f) == "LAND")
        )
        log["armed2"] = await _first(tel.subscribe_armed(), 20, lambda a: not a)
        log["land_time"] = time.monotonic() - t_land
        pv = await _first(tel.subscribe_position_velocity_ned())
        log["landed_down"] = pv.position.down_m


def test_mavsdk_connects_reads_sets_arms_takes_off_and_lands(sitl_factory) -> None:
    s = sitl_factory(drones=1, mocap_direct=True)
    log: dict = {}
    asyncio.run(asyncio.wait_for(_mission(s.port(), log), 60))
    print(log)
    assert log["autopilot"] == "ARDUPILOT"
    assert log["mode0"] == "STABILIZED"  # MAVSDK's name for Copter's STABILIZE
    assert all(math.isfinite(v) for v in log["pos0"]) and abs(log["pos0"][2]) < 0.2
    assert all(math.isfinite(v) for v in log["att0"])
    assert log["armed0"] is False and log["armed1"] is True and log["armed2"] is False
    assert log["guid_timeout"] == pytest.approx(2.5)
    assert log["fs_ekf_action"] == 1
    assert log["climbed"] > 0.85
    assert log["mode1"] == "OFFBOARD"  # MAVSDK's name for Copter's GUIDED
    assert log["mode2"] == "LAND"
    assert log["land_time"] > 1.0  # it descended, then the land detector disarmed it
    assert abs(log["landed_down"]) < 0.25
    assert s.sim.fcs[0].armed is False
