"""COMMAND_LONG → COMMAND_ACK results, pre-arm checks and streams over real UDP."""

from __future__ import annotations

from tests.sitl.conftest import M, fly_to

OK, FAILED, DENIED, UNSUPPORTED = (
    M.MAV_RESULT_ACCEPTED,
    M.MAV_RESULT_FAILED,
    M.MAV_RESULT_DENIED,
    M.MAV_RESULT_UNSUPPORTED,
)


def test_prearm_refuses_without_external_navigation(sitl_factory, client_factory) -> None:
    s = sitl_factory(mocap_direct=False)  # nobody sends ATT_POS_MOCAP / VISION_POSITION_ESTIMATE
    c = client_factory(s.port())
    ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == FAILED and ack.target_system == 255
    txt = c.wait("STATUSTEXT", 2, lambda m: m.text.startswith("PreArm"))
    assert "VisOdom" in txt.text
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == FAILED  # GUIDED needs a position
    # external navigation over MAVLink (the companion's job) makes it armable
    for _ in range(20):
        c.send(M.MAVLink_vision_position_estimate_message(0, 0.0, 0.0, -0.06, 0.0, 0.0, 1.57))
        c.pump(0.02)
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == OK
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == OK
    assert s.sim.fcs[0].armed
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == OK


def test_each_command_ack(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    c.pump(0.3)
    # set mode: known, unknown, without the custom-mode flag
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 2).result == OK
    assert c.latest("HEARTBEAT").custom_mode == 2
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 99).result == FAILED
    assert c.command(M.MAV_CMD_DO_SET_MODE, 0, 4).result == DENIED
    # take-off needs GUIDED and armed
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, 4).result == OK
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0).result == FAILED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 2).result == DENIED
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == OK
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == OK  # already armed
    hb = c.latest("HEARTBEAT")
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.autopilot == 3 and hb.type == 2
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, float("nan")).result == DENIED
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0).result == OK
    assert c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0).result == FAILED  # flying
    c.wait("LOCAL_POSITION_NED", 5, lambda m: -m.z > 0.5)
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == FAILED  # flying
    # message interval, get interval, request message, capabilities
    assert c.set_interval(M.MAVLINK_MSG_ID_HIGHRES_IMU, 50) == OK
    c.inbox.clear()
    c.pump(0.5)
    n_imu = sum(m.get_type() == "HIGHRES_IMU" for m in c.inbox)
    assert 15 <= n_imu <= 35, n_imu
    ack = c.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU)
    assert ack.result == OK
    assert c.wait("MESSAGE_INTERVAL", 1).interval_us == 20000
    assert c.set_interval(4242, 10) == FAILED
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HIGHRES_IMU, -1).result == OK
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == OK
    av = c.wait("AUTOPILOT_VERSION", 1)
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_BATTERY_STATUS).result == OK
    assert c.wait("BATTERY_STATUS", 1).current_battery > 100  # hover draws amps
    assert c.command(M.MAV_CMD_REQUEST_MESSAGE, 4242).result == FAILED
    assert c.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == OK
    assert c.command(31010, 1).result == UNSUPPORTED  # unknown command
    # REQUEST_DATA_STREAM (the older way): EXTRA1 at 20 Hz
    c.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_EXTRA1, 20, 1))
    c.inbox.clear()
    c.pump(0.5)
    n_att = sum(m.get_type() == "ATTITUDE_QUATERNION" for m in c.inbox)
    assert n_att >= 6, n_att
    ess = c.latest("EXTENDED_SYS_STATE")
    assert ess.landed_state == M.MAV_LANDED_STATE_IN_AIR
    # land: accepted, then it lands and disarms itself
    assert c.command(M.MAV_CMD_NAV_LAND).result == OK
    assert c.latest("HEARTBEAT").custom_mode == 9
    c.wait("STATUSTEXT", 8, lambda m: "Land complete" in m.text)
    c.wait("HEARTBEAT", 3, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    # commands for another system are not answered, and counted
    wt = s.sim.fcs[0].counters.wrong_target
    c.send(
        M.MAVLink_command_long_message(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    )
    c.pump(0.3)
    assert not [m for m in c.inbox if m.get_type() == "COMMAND_ACK"]
    assert s.sim.fcs[0].counters.wrong_target == wt + 1


def test_fly_helper_and_set_mode_message(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    fly_to(c, 0.8)
    c.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 17))  # BRAKE
    assert c.wait("COMMAND_ACK", 1, lambda m: m.command == 11).result == OK
    assert c.latest("HEARTBEAT").custom_mode == 17
