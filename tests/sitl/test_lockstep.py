"""Lockstep simulation time: the barrier's rules (pure), the flight controller's stamped vision,
and the runner waiting for a companion over real UDP."""

from __future__ import annotations

import asyncio
import math
import socket
import time

import numpy as np
import pytest

from groundstation.sitl.build import build_sim
from groundstation.sitl.codec import Decoder, Encoder, mavlink
from groundstation.sitl.lockstep import Barrier, pose_name, vehicle_name
from groundstation.sitl.runner import LinkConfig, SitlRunner
from tests.sitl.conftest import free_base_port

M = mavlink
OFF = [False, False]


def test_a_driven_vehicle_is_waited_for_until_it_answers_its_state():
    b = Barrier(2)
    b.sent_state(0, 1000)
    b.sent_state(1, 1000)
    assert b.waiting(1.0, [True, False]) == ["companion 1"]
    b.got_target(0, 990)  # an answer to an older state is not enough
    assert b.waiting(1.0, [True, False]) == ["companion 1"]
    b.got_target(0, 1000)
    assert b.waiting(1.0, [True, False]) == []
    assert b.waiting(1.0, [True, True]) == ["companion 2"]


def test_the_station_is_waited_for_once_it_has_joined_within_its_slack():
    b = Barrier(1, station_slack=0.02)
    assert b.waiting(5.0, [False]) == []  # not joined yet: the world does not wait
    b.got_ack(4.97)
    assert b.waiting(5.0, [False]) == ["station"]
    b.got_ack(4.98)  # exactly one setpoint period behind: enough
    assert b.waiting(5.0, [False]) == []
    b.got_ack(4.0)  # an older ack never moves it back
    assert b.station_t == pytest.approx(4.98)


def test_the_pose_path_must_catch_up_with_the_newest_visible_frame():
    b = Barrier(2, pose_slack=0.04)
    b.mocap_frame(1.00, [True, True])
    b.got_vision(0, 0.95)
    b.got_vision(1, 0.97)
    assert b.waiting(1.0, OFF, [True, True]) == ["pose path 1"]
    assert b.waiting(1.0, OFF, [False, True]) == []  # not on external navigation: no wait
    b.mocap_frame(1.05, [False, True])  # body 1 hidden in this frame: nothing more is due
    assert b.waiting(1.0, OFF, [True, True]) == ["pose path 1", "pose path 2"]
    b.got_vision(0, 0.96)
    b.got_vision(1, 1.01)
    assert b.waiting(1.0, OFF, [True, True]) == []


def test_a_silent_participant_is_a_fault_left_out_until_it_answers():
    b = Barrier(2)
    b.sent_state(1, 500)
    b.got_ack(0.4)
    who = b.waiting(0.5, [False, True])
    assert who == ["companion 2", "station"]
    assert "last target for state -1 ms, state 500 ms" in b.detail("companion 2")
    assert b.detail("station") == "station: last acknowledged t = 0.4 s"
    b.fault(who)
    assert b.waiting(0.5, [False, True]) == []
    assert b.stats.faults == {"companion 2": 1, "station": 1}
    b.got_target(1, 400)  # still behind: stays out
    assert "companion 2" in b.dropped
    b.got_target(1, 500)
    b.got_ack(0.5)
    assert b.dropped == set() and b.stats.rejoined == {"companion 2": 1, "station": 1}
    b.sent_state(1, 510)
    assert b.waiting(0.51, [False, True]) == ["companion 2"]
    b.mocap_frame(0.5, [True, True])
    b.got_vision(0, 0.3)
    b.fault([pose_name(0)])
    assert "200 ms older" in b.detail(pose_name(0))
    b.got_vision(0, 0.47)
    assert pose_name(0) not in b.dropped
    assert vehicle_name(0) == "companion 1"


def test_stamped_vision_is_fused_at_its_measurement_time():
    sim = build_sim(None, drones=1, model="rigid")
    fc = sim.fcs[0]
    fc.stamped_nav = True
    seen: list[float] = []
    fc.nav.correct = lambda row, now, p, yaw, vel, delay: seen.append(delay)  # type: ignore
    now = 2.0

    def vision(t_meas: float):
        return M.MAVLink_vision_position_estimate_message(
            round(t_meas * 1e6), 1.0, 2.0, -1.0, 0, 0, 0
        )

    fc.handle(1, vision(1.985), now)
    assert seen == [pytest.approx(0.015, abs=1e-6)] and fc.vision_meas == pytest.approx(1.985)
    refused = fc.counters.refused
    fc.handle(1, vision(2.5), now)  # from the future
    fc.handle(1, vision(1.5), now)  # older than the estimator's history
    assert fc.counters.refused == refused + 2 and len(seen) == 1
    assert fc.vision_rx == now
    fc.stamped_nav = False  # real time: the fixed VISO_DELAY_MS
    fc.handle(1, vision(0.0), now)
    assert seen[-1] == pytest.approx(fc.params["VISO_DELAY_MS"] * 1e-3)


def test_runner_waits_for_the_companion_then_faults_when_it_goes_silent():
    """Over real UDP: a fake companion flies vehicle 1 on SET_ATTITUDE_TARGET answering each
    state with its time_boot_ms; the clock advances only as it answers. When it stops, the
    runner waits one timeout, reports a fault and goes on."""
    sim = build_sim(None, drones=1, model="rigid")
    links = LinkConfig(base_port=free_base_port(1))
    barrier = Barrier(1)
    ticks: list[float] = []
    faults: list[tuple[list[str], float]] = []
    answered: list[int] = []

    async def main():
        runner = SitlRunner(sim, links, speed=math.inf, barrier=barrier, lockstep_timeout=0.3)
        runner.publish_clock = ticks.append
        runner.on_fault = lambda who, t: faults.append((who, t))
        await runner.open()
        fc = sim.fcs[0]
        for _ in range(100):  # 0.5 s: the mocap (fed directly) makes the navigation healthy
            sim.step()
        fc.params.set("ARMING_CHECK", 0)
        assert fc.set_mode(4, sim.t)  # GUIDED
        fc._arm(sim.t, force=True)
        assert fc.armed
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        sock.bind(("127.0.0.1", 0))
        sock.connect(("127.0.0.1", links.port(0, 1)))
        enc, dec = Encoder(1, 191), Decoder()
        loop = asyncio.get_running_loop()
        hover = fc.hover_thrust / fc.spec.f_max  # normalised (GUID_OPTIONS bit 3)

        def target(tb: int) -> bytes:
            q = (1.0, 0.0, 0.0, 0.0)
            return enc.encode(M.MAVLink_set_attitude_target_message(tb, 1, 1, 7, q, 0, 0, 0, hover))

        sock.send(target(0))  # an attitude target: the vehicle is now companion-driven
        sock.send(
            enc.encode(M.MAVLink_command_long_message(1, 1, 511, 0, 32, 10_000, 0, 0, 0, 0, 0))
        )
        run = asyncio.create_task(runner.run(duration=3.0))
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:  # answer ~1 s of states
            await asyncio.sleep(0)
            try:
                data = sock.recv(4096)
            except BlockingIOError:
                await asyncio.sleep(0.0005)
                continue
            for m in dec.feed(data):
                if m.get_type() == "LOCAL_POSITION_NED":
                    answered.append(m.time_boot_ms)
                    sock.send(target(m.time_boot_ms))
        silent_at = sim.t
        await asyncio.sleep(0.6)
        runner.stop()
        await run
        runner.close()
        sock.close()
        return silent_at, loop

    silent_at, _ = asyncio.run(main())
    assert len(answered) > 20
    # every tick of the clock is on the flight controllers' 100 Hz grid, none skipped
    dt = np.diff(ticks)
    assert np.allclose(dt, sim.period * sim.fc_divider, atol=1e-9), dt[:10]
    assert barrier.stats.faults.get("companion 1") == 1, barrier.stats
    who, t = faults[0]
    assert who == ["companion 1"] and t == pytest.approx(silent_at, abs=0.03)
    assert barrier.stats.waits > len(answered) / 2  # it really waited for the answers
