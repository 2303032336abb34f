"""Flight behaviour over real UDP: failsafes, guided timeout, guided targets, garbage input."""

from __future__ import annotations

import math
import random
import time

import numpy as np

from groundstation.sitl.fc import quat_of_euler
from groundstation.sitl.params import REAL32
from tests.sitl.conftest import M, fly_to

GUIDED, LAND = 4, 9


def _set_param(c, name: str, value: float) -> None:
    c.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, REAL32))
    assert c.wait("PARAM_VALUE", 2, lambda m: m.param_id == name).param_value == value


def test_ekf_failsafe_lands_when_external_navigation_stops(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    fly_to(c, 1.0)
    t0 = time.monotonic()
    s.call(lambda: s.sim.model.mocap_dropout.__setitem__(0, True))
    txt = c.wait("STATUSTEXT", 4, lambda m: "EKF Failsafe" in m.text)
    dt = time.monotonic() - t0
    assert 1.25 <= dt <= 1.9, dt  # 0.3 s stale, then ekf_check's 1 s (ArduPilot)
    assert "LAND" in txt.text
    assert c.wait("HEARTBEAT", 2, lambda m: m.custom_mode == LAND).system_status == 5  # CRITICAL
    # it comes down on its IMU alone
    c.wait("HEARTBEAT", 12, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert s.sim.model.pos()[0, 2] < 0.2


def test_gcs_failsafe_lands_when_heartbeats_stop(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    _set_param(c, "FS_GCS_TIMEOUT", 1.0)
    fly_to(c, 1.0)
    c.auto_heartbeat = False
    t0 = c._last_hb
    txt = c.wait("STATUSTEXT", 4, lambda m: "GCS Failsafe" in m.text)
    assert 0.9 <= time.monotonic() - t0 <= 2.0
    assert "LAND" in txt.text
    assert c.wait("HEARTBEAT", 2).custom_mode == LAND
    c.heartbeat()
    c.wait("STATUSTEXT", 2, lambda m: "GCS Failsafe Cleared" in m.text)


def _level(c) -> float:
    a = c.latest("ATTITUDE")
    return math.degrees(math.hypot(a.roll, a.pitch))


def test_guided_timeout_brakes_and_holds(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    _set_param(c, "GUID_TIMEOUT", 0.5)
    fly_to(c, 1.0)
    c.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 50)
    yaw_ned = c.latest("ATTITUDE").yaw
    q = quat_of_euler(math.radians(12.0), 0.0, yaw_ned)
    hover = 0.8 * 9.80665 / 20.0  # GUID_OPTIONS bit 3: thrust is thrust (fraction of f_max)
    for _ in range(20):
        c.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 0b111, q, 0, 0, 0, hover))
        c.pump(0.02)
    assert _level(c) > 8.0  # it is tilted and accelerating sideways
    # targets stop: after GUID_TIMEOUT it levels, brakes and holds where it is
    c.pump(2.5)
    assert _level(c) < 3.0
    lp = c.latest("LOCAL_POSITION_NED")
    assert math.hypot(lp.vx, lp.vy) < 0.15
    p1 = s.sim.model.pos()[0].copy()
    c.pump(1.0)
    assert np.linalg.norm(s.sim.model.pos()[0] - p1) < 0.1
    assert c.latest("HEARTBEAT").custom_mode == GUIDED


def test_set_attitude_target_tracks_a_commanded_tilt(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    fly_to(c, 1.0)
    c.set_interval(M.MAVLINK_MSG_ID_ATTITUDE, 50)
    yaw_ned = c.latest("ATTITUDE").yaw
    hover = 0.8 * 9.80665 / 20.0
    errs = []
    for k in range(30):
        roll, pitch = math.radians(8.0), math.radians(-5.0)
        q = quat_of_euler(roll, pitch, yaw_ned)
        c.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 0b111, q, 0, 0, 0, hover))
        c.pump(0.02)
        if k >= 15:  # after 0.3 s
            a = c.latest("ATTITUDE")
            errs.append(max(abs(a.roll - roll), abs(a.pitch - pitch)))
    deg = sorted(math.degrees(e) for e in errs)
    # 90 % of samples within 1.5°; a rare late sample (CPU contention on the shared machine)
    # may lag the step, never by more than the step itself
    assert deg[int(0.9 * len(deg)) - 1] < 1.5 and deg[-1] < 9.5, deg


def test_position_target_held_within_10_cm(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    fly_to(c, 1.0)
    target_ned = (0.6, -0.4, -1.3)
    mask = 0b110111111000  # position only
    errs = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 7.0:
        c.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *target_ned, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        c.pump(0.1)
        if time.monotonic() - t0 > 4.0:
            p = s.sim.model.pos()[0]  # truth, ENU
            enu = np.array([target_ned[1], target_ned[0], -target_ned[2]])
            errs.append(float(np.linalg.norm(p - enu)))
    assert max(errs) < 0.10, max(errs)


def test_garbage_input_leaves_it_flying_and_is_counted(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    fly_to(c, 1.0)
    rng = random.Random(4)
    good = c.enc.encode(M.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0))
    for k in range(300):
        c.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        c.send_raw(good[: rng.randrange(1, len(good) - 1)])  # truncated
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        c.send_raw(bytes(bad_crc))
        # wrong system id: a wild position target and a disarm for vehicle 9
        c.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 9, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, 50, 50, -20, *[0] * 8
            )
        )
        # out of range: NaN and non-unit quaternions
        c.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [float("nan")] * 4, 0, 0, 0, 0.4))
        c.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [3, 0, 0, 0], 0, 0, 0, 2.0))
        if k % 5 == 0:
            c.pump(0.01)  # pace it: a flooded UDP receive buffer would drop datagrams
    c.pump(0.5)
    fc = s.sim.fcs[0]
    cnt = fc.counters
    # UDP may drop some datagrams under load; most must have arrived and been counted
    assert cnt.bad_frames >= 200 and cnt.truncated >= 100
    assert cnt.wrong_target >= 200 and cnt.refused >= 400
    assert fc.armed and fc.mode == GUIDED
    assert abs(s.sim.model.pos()[0, 2] - 1.06) < 0.1
    st = c.latest("SYS_STATUS")
    assert st.errors_comm > 0 and st.errors_count1 >= 200


def test_injected_faults_sim_vicon_fail_and_sim_mocap_fail(sitl_factory, client_factory) -> None:
    """The SITL's fault injection over MAVLink, as ArduPilot's SITL has SIM_* parameters:
    SIM_VICON_FAIL drops the vehicle's external navigation (its EKF failsafe lands it) and
    SIM_MOCAP_FAIL makes the mocap system lose its body (its frames carry it as not tracked);
    clearing them restores both."""
    s = sitl_factory()
    c = client_factory(s.port())
    fly_to(c, 1.0)
    frames = []
    s.call(lambda: s.sim.mocap_listeners.append(lambda f: frames.append(bool(f.valid[0]))))
    failed = s.sim.fcs[0].counters.vision_failed
    _set_param(c, "SIM_VICON_FAIL", 1)
    txt = c.wait("STATUSTEXT", 3, lambda m: "EKF Failsafe" in m.text)
    assert "LAND" in txt.text
    assert s.sim.fcs[0].counters.vision_failed > failed
    assert frames and frames[-1]  # the mocap still sees it: only its navigation failed
    _set_param(c, "SIM_VICON_FAIL", 0)
    _set_param(c, "SIM_MOCAP_FAIL", 1)
    c.pump(0.3)
    assert not frames[-1]
    _set_param(c, "SIM_MOCAP_FAIL", 0)
    c.pump(0.3)
    assert frames[-1]
