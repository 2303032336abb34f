import math

import numpy as np
import pytest

from groundstation.bus.codec import Setpoint, SetpointFlags, SupervisorState
from groundstation.companion.control import (
    FcState,
    ForceLoop,
    acc_from_highres_imu,
    attitude_from_mavlink,
    attitude_target_quat,
)
from groundstation.companion.scheduler import Decimator, PeriodStats, RateScheduler, run_loop
from groundstation.companion.supervisor import Limits, SetpointSupervisor
from groundstation.core.frames import GRAVITY, euler_ned_to_enu, quat_to_euler


def test_supervisor_track_hold_descend_land_and_resume():
    s = SetpointSupervisor(stale_after=0.5, land_after=2.0, descent_rate=1.0, land_height=0.3)
    assert s.reference(0.0) is None and s.state is SupervisorState.WAITING
    s.offer(Setpoint((1.0, 0.0, 1.8), (1.0, 0.0, 0.0), t=0.0), 0.0)
    r = s.reference(0.05)
    assert r.pos[0] == pytest.approx(1.05)  # extrapolated with v
    assert s.reference(1.0).pos[0] == pytest.approx(1.1)  # capped at 0.1 s, then HOLD at 0.5 s
    assert s.state is SupervisorState.HOLD and s.reference(1.0).vel == (0.0, 0.0, 0.0)
    s.offer(Setpoint((2.0, 0.0, 1.8), t=1.0), 1.2)
    assert s.state is SupervisorState.TRACKING
    s.update(1.8)
    assert s.state is SupervisorState.HOLD
    s.update(3.75)
    assert s.state is SupervisorState.HOLD
    s.update(3.85)  # no cable felt: straight down to the landing height, then LAND
    assert s.state is SupervisorState.DESCEND
    r = s.reference(4.35)  # half-way up the 1 s ramp: z = 1.8 − ½·1·0.5², vz = −0.5
    assert r.pos == pytest.approx((2.0, 0.0, 1.8 - 0.125)) and r.vel[2] == pytest.approx(-0.5)
    assert s.reference(5.75).pos[2] == pytest.approx(1.8 - 1.4)  # 0.5 + 1.0·0.9 m down
    assert not s.offer(Setpoint((0.0, 0.0, 1.0), t=5.0), 5.0)  # on its own now
    assert s.reference(5.9) is None and s.state is SupervisorState.LAND  # at 0.3 m: LAND
    assert [st for _, st in s.transitions][-4:] == [
        SupervisorState.TRACKING, SupervisorState.HOLD, SupervisorState.DESCEND,
        SupervisorState.LAND,
    ]  # fmt: skip


def test_supervisor_lowers_the_payload_then_moves_clear_of_it():
    """The cable pulls down and towards +x (the payload below and beside): once the pull falls
    slack (the payload on the floor, where the last taut cable ended) the drone goes on down to
    the clearing height, then moves towards −x on a minimum-jerk path, no farther than the cable
    reaches (85 % of its length: it never pulls the payload again), then lands."""
    s = SetpointSupervisor(
        stale_after=0.5, land_after=1.0, descent_rate=0.5, slack_for=0.5, cable_length=1.2
    )
    s.offer(Setpoint((0.0, 0.0, 2.0), t=0.0), 0.0)
    pull = (0.8, 0.0, -1.5)  # |pull| = 1.7 N
    t = 0.0
    while s.state is not SupervisorState.DESCEND:
        s.cable(t, pull)  # taut
        s.reference(t)
        t += 0.01
    assert t == pytest.approx(1.51, abs=0.011)
    t_desc = t
    while t < t_desc + 1.5:  # still taut: keeps descending
        s.cable(t, pull)
        s.reference(t)
        t += 0.01
    z_touch = s.reference(t).pos[2]
    t_slack = t
    while s.payload_est is None:
        s.cable(t, (0.05, 0.0, -0.2))  # slack
        s.reference(t)
        t += 0.01
    assert t - t_slack == pytest.approx(0.5, abs=0.02) and s.state is SupervisorState.DESCEND
    u = np.array(pull) / np.linalg.norm(pull)
    est = np.array([0.0, 0.0, z_touch]) + 1.2 * u
    assert s.payload_est == pytest.approx(tuple(est), abs=0.01)
    while s.state is SupervisorState.DESCEND:  # on down to 0.6 m, cables slack
        s.reference(t)
        t += 0.01
    assert s.state is SupervisorState.CLEAR
    t = s.transitions[-1][0]  # when CLEAR began
    r0 = s.reference(t)
    assert r0.pos[0] == pytest.approx(0.0, abs=1e-6) and r0.pos[2] == pytest.approx(0.6, abs=0.01)
    est = np.array(s.payload_est)
    reach = np.sqrt((0.85 * 1.2) ** 2 - (r0.pos[2] - est[2]) ** 2)
    d = min(0.6, reach - est[0])
    T = 1.875 * d / 0.3
    mid = s.reference(t + T / 2)
    assert mid.pos[0] == pytest.approx(-d / 2) and mid.vel[0] == pytest.approx(-0.3)  # peak
    end = s.reference(t + T)
    assert end.pos[0] == pytest.approx(-d) and end.pos[2] == pytest.approx(r0.pos[2])
    assert np.hypot(end.pos[0] - est[0], end.pos[2] - est[2]) <= 0.85 * 1.2 + 1e-9
    assert s.reference(t + T + 0.6) is None and s.state is SupervisorState.LAND


def test_supervisor_waiting_times_out_and_limits_refuse_setpoints():
    s = SetpointSupervisor(
        wait_after=3.0, limits=Limits((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), max_speed=1.0)
    )
    s.start(10.0)
    assert s.update(12.9) is SupervisorState.WAITING
    assert s.update(13.1) is SupervisorState.LAND  # control started, no station ever spoke
    s.start(20.0)
    assert not s.offer(Setpoint((1.5, 0.0, 1.0), t=1.0), 20.1)  # outside the fence (+0.1 m)
    assert not s.offer(Setpoint((0.0, 0.0, 1.0), (2.0, 0.0, 0.0), t=1.0), 20.1)  # too fast
    assert s.offer(Setpoint((1.05, 0.0, 1.0), (1.1, 0.0, 0.0), t=1.0), 20.2)  # within margins
    assert s.refused == {"geofence": 1, "speed": 1}
    assert s.update(30.0) is not SupervisorState.WAITING


def test_supervisor_refuses_older_mission_time_and_explicit_hold():
    s = SetpointSupervisor()
    s.offer(Setpoint((1.0, 0.0, 1.0), t=2.0), 0.0)
    assert not s.offer(Setpoint((0.0, 0.0, 1.0), t=1.0), 0.01)
    assert s.reference(0.02).pos[0] == pytest.approx(1.0) and s.refused_older == 1
    s.offer(Setpoint((3.0, 0.0, 1.0), t=3.0, flags=SetpointFlags.HOLD), 0.03)
    s.update(100.0)
    assert s.state is SupervisorState.HOLD and s.reference(100.0).pos[0] == 3.0


def test_scheduler_absolute_deadlines_no_drift():
    # simulated clock: every sleep overshoots by 0.3 ms and every step costs 0.5 ms
    t = [0.0]
    sch = RateScheduler(400.0, start=0.0)
    ticks = []
    for _ in range(4000):
        w = sch.wait_time(t[0])
        if w > 0:
            t[0] += w + 0.0003
        sch.tick(t[0])
        ticks.append(t[0])
        t[0] += 0.0005
    # 4000 ticks of 2.5 ms: the end time is exact to the constant lateness, no accumulated drift
    assert ticks[-1] == pytest.approx(4000 * 0.0025 + 0.0003, abs=1e-9)
    assert sch.overruns == 0


def test_scheduler_overrun_skips_and_keeps_phase():
    sch = RateScheduler(100.0, start=0.0)
    sch.tick(0.01)
    late = sch.tick(0.055)  # due 0.02, 35 ms late
    assert late == pytest.approx(0.035)
    assert sch.overruns == 1 and sch.skipped == 3
    assert sch.next_deadline == pytest.approx(0.06)


def test_period_stats():
    p = PeriodStats(0.0025)
    for k in range(101):
        p.add(k * 0.0025 + (0.0001 if k == 50 else 0.0))
    assert p.rate_hz() == pytest.approx(400.0, rel=1e-3)
    assert p.err_p99_us() == pytest.approx(100.0, rel=0.05)


def test_decimator_at_most_50hz():
    rng = np.random.default_rng(3)
    d = Decimator(50.0)
    times = np.cumsum(rng.uniform(0.004, 0.012, 3000))  # ~125 Hz with jitter
    passed = [t for t in times if d.offer(float(t))]
    gaps = np.diff(passed)
    assert gaps.min() >= 0.018 - 1e-9
    rate = len(passed) / (passed[-1] - passed[0])
    assert 40.0 <= rate <= 50.0  # input granularity ~8 ms limits how close to 50 Hz it gets


def test_run_loop_real_time_short():
    import threading

    ticks = []
    stop = threading.Event()

    def step(now, dt):
        ticks.append(now)
        if len(ticks) >= 200:
            stop.set()

    run_loop(400.0, step, stop)
    period = np.diff(ticks)
    assert abs(np.mean(period) - 0.0025) < 0.0002  # no drift on average


def test_boundary_conversions():
    # level, facing north in NED (yaw 0) = facing +y in ENU: yaw +90°
    eta, omega = attitude_from_mavlink(0.0, 0.0, 0.0, 0.1, 0.2, 0.3)
    assert eta[2] == pytest.approx(math.pi / 2)
    assert omega == pytest.approx([0.1, -0.2, -0.3])
    # at rest the accelerometer reads −g on FRD z: kinematic acceleration zero
    assert acc_from_highres_imu(0.0, 0.0, -GRAVITY, eta) == pytest.approx([0, 0, 0], abs=1e-12)
    q = attitude_target_quat(np.array([0.1, -0.2, 0.3]))
    assert euler_ned_to_enu(quat_to_euler(q)) == pytest.approx([0.1, -0.2, 0.3])


def test_force_loop_hover_and_thrust_normalisation():
    st = FcState(np.array([0, 0, 1.8]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), 0, 0)
    fl = ForceLoop()
    tgt = fl.step(st, [0, 0, 1.8], [0, 0, 0], [0, 0, 0], 0.0)
    assert tgt.thrust == pytest.approx(0.8 * GRAVITY)
    assert tgt.thrust_norm == pytest.approx(0.8 * GRAVITY / 20.0)
    tgt = fl.step(st, [1.0, 0, 1.8], [0, 0, 0], [0, 0, 0], 0.0)
    assert tgt.euler[1] > 0.0  # +x (east) error pitches the thrust towards east


def test_scheduler_sync_reanchors_on_event_ticks():
    sch = RateScheduler(400.0, start=0.0)
    sch.sync(0.0031)  # an input arrived: the next deadline is one period after it
    assert sch.next_deadline == pytest.approx(0.0056)
    sch.tick(0.0056 + 0.00125)  # fallback tick (grace 0.5 T): no overrun, absolute deadlines
    sch.tick(0.0081 + 0.00125)
    assert sch.next_deadline == pytest.approx(0.0031 + 3 * 0.0025) and sch.overruns == 0


def test_supervisor_new_epoch_forgets_mission_time():
    s = SetpointSupervisor()
    s.offer(Setpoint((1.0, 0.0, 1.0), t=1e6), 0.0)  # one far-future mission time ...
    assert not s.offer(Setpoint((2.0, 0.0, 1.0), t=3.0), 0.02)  # ... refuses every later one
    s.new_epoch()  # the station restarted
    assert s.epochs == 1 and s.reference(0.03).pos[0] == pytest.approx(1.0)  # reference kept
    assert s.offer(Setpoint((2.0, 0.0, 1.0), t=0.0), 0.04)
    assert not s.offer(Setpoint((3.0, 0.0, 1.0), t=-0.1), 0.05)  # and the new clock is guarded
    assert s.reference(0.05).pos[0] == pytest.approx(2.0) and s.refused_older == 2
    s.reset()
    assert s.epochs == 1


def test_supervisor_refuses_a_mission_time_running_ahead_of_the_clock():
    """The lockout attack: one forged setpoint with mission time 3e38 would make every real one
    "older" (and fly the forged target). It is refused as ``time_ahead``; a real station's clock,
    even after a gap in its stream, is not."""
    s = SetpointSupervisor()
    assert s.offer(Setpoint((1.0, 0.0, 1.0), t=10.0), 0.0)
    assert not s.offer(Setpoint((9.0, 9.0, 9.0), t=3e38), 0.02)
    assert not s.offer(Setpoint((9.0, 9.0, 9.0), t=12.5), 0.04)  # 2.46 s ahead of 0.04 s
    assert s.offer(Setpoint((1.1, 0.0, 1.0), t=10.06), 0.06)  # the real stream goes on
    assert s.refused == {"time_ahead": 2} and s.refused_older == 0
    assert s.offer(Setpoint((1.2, 0.0, 1.0), t=40.0), 30.0)  # 30 s without setpoints, then more
    assert s.reference(30.0).pos[0] == pytest.approx(1.2)
