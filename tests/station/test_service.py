"""The station's shell over real sockets, in-process: NatNet datagrams in → ENU poses out on each
drone's bus key (stamped with their measurement time), outliers rejected and counted, health and
its events through the client."""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import pytest

from groundstation.bus import codec as c
from groundstation.bus import keys
from groundstation.bus.session import AsyncBus, hub_config, member_config
from groundstation.client import connect
from groundstation.mocap import natnet
from groundstation.station.model import StationConfig
from groundstation.station.service import MocapMap, ServiceConfig, StationService
from tests.e2e.conftest import free_tcp_port
from tests.sitl.conftest import free_base_port
from tests.station.conftest import MISSION

pytestmark = pytest.mark.timeout(60)
RATE = 100.0


def _frame(k: int, z_up: dict[int, float]) -> bytes:
    """Motive Y-up: drone i at (x=i, y=height, z=0.5) → ENU (i, -0.5, height)."""
    bodies = tuple(
        natnet.RigidBody(i, (float(i), h, 0.5), (0.0, 0.0, 0.0, 1.0), 0.0005, 1)
        for i, h in z_up.items()
    )
    return natnet.encode_frame(natnet.FrameOfData(frame=k, rigid_bodies=bodies, timestamp=k / RATE))


async def _until(t: float) -> None:
    """Sleep to an absolute deadline (the frame rate holds on a busy host)."""
    await asyncio.sleep(max(0.0, t - time.monotonic()))


def test_natnet_in_poses_out_health_and_api() -> None:
    bus_port, natnet_port = free_tcp_port(), free_base_port(1)
    cfg = ServiceConfig(
        station=StationConfig(team="svc"),
        bus=hub_config(bus_port),
        mocap=f"natnet:{natnet_port}",
        mocap_map=MocapMap(payload=None),
        mocap_rate_hz=RATE,
    )
    svc = StationService(cfg, MISSION)

    async def main():
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait_for(svc.ready.wait(), 20)
        member = AsyncBus.open(member_config(bus_port))
        got: dict[int, list[tuple[c.Header, c.Pose, int]]] = {1: [], 2: [], 3: []}

        def on_pose(key: str, data: bytes) -> None:
            h, p = c.decode(data, c.Pose)
            got[keys.parse_drone_key(key).drone].append((h, p, time.time_ns()))

        member.subscribe_callback(keys.team_wildcard("svc", keys.Kind.POSE), on_pose)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            async with connect(f"tcp/127.0.0.1:{bus_port}", "svc") as gs:
                events = gs.events_stream()
                await gs.status()
                t0 = time.monotonic()
                for k in range(150):  # 1.5 s at 100 Hz; drone 2 jumps 3 m at frame 100 (outlier)
                    heights = {1: 0.06, 2: 3.06 if k == 100 else 0.06, 3: 0.06}
                    tx.sendto(_frame(k, heights), ("127.0.0.1", natnet_port))
                    await _until(t0 + (k + 1) / RATE)
                drones = {d.id: d for d in (await gs.drones()).drones}
                for k in range(150, 230):  # drone 3's body disappears: its health goes LOST
                    tx.sendto(_frame(k, {1: 0.06, 2: 0.06}), ("127.0.0.1", natnet_port))
                    await _until(t0 + (k + 1) / RATE)
                later = {d.id: d for d in (await gs.drones()).drones}
                seen = []
                while True:
                    try:
                        seen.append(await events.get(0.2))
                    except TimeoutError:
                        break
            return drones, later, seen, got
        finally:
            tx.close()
            member.close()
            stop.set()
            await asyncio.wait_for(task, 10)

    drones, later, events, got = asyncio.run(asyncio.wait_for(main(), 50))
    # poses relayed in ENU, one per frame and drone, the outlier not relayed
    assert 220 <= len(got[1]) <= 230  # every frame relayed (DROP may lose a rare one)
    h, pose, t_rx = got[1][-1]
    assert pose.pos == pytest.approx((1.0, -0.5, 0.06), abs=1e-6)
    assert pose.quat == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert 0 <= t_rx - h.stamp_ns < 50e6  # stamped with the measurement's wall time
    assert all(abs(p.pos[2] - 0.06) < 1e-6 for _, p, _ in got[2])
    assert drones[2].mocap.outliers == 1 and drones[1].mocap.outliers == 0
    assert drones[1].mocap.state == "OK" and 80 <= drones[1].mocap.rate_hz <= 120
    assert later[3].mocap.state == "LOST" and later[1].mocap.state == "OK"
    assert any(e.code == "mocap" and e.drone == 3 and "LOST" in e.text for e in events), events
    assert svc.stats.relay.poses_rejected == 1
    lat = sorted(svc.stats.relay.pose_latency)
    print(
        f"pose in → out inside the station: p50 {1e6 * lat[len(lat) // 2]:.0f} µs, "
        f"p99 {1e6 * lat[int(0.99 * len(lat))]:.0f} µs over {len(lat)}"
    )


def test_the_loop_streams_and_books_poses_while_a_decision_is_checked(monkeypatch) -> None:
    """A formation check that takes 0.8 s (a slow planner, injected) runs on the decisions'
    worker: meanwhile the loop ticks at 50 Hz, books every NatNet frame's poses and answers
    status() at once; the decision then arrives with its verdict."""
    from groundstation.core.planning.live import FormationPlanner
    from groundstation.station.model import StationModel

    slow = 0.8
    threads: list[str] = []
    real = FormationPlanner.request

    def request(self, *a, **kw):
        threads.append(threading.current_thread().name)
        time.sleep(slow)
        return real(self, *a, **kw)

    monkeypatch.setattr(FormationPlanner, "request", request)
    # the team on the ground, taken for flying: the decision verbs are served
    monkeypatch.setattr(StationModel, "_flying_check", lambda self, what, now: now - self.t0)
    bus_port, natnet_port = free_tcp_port(), free_base_port(1)
    cfg = ServiceConfig(
        station=StationConfig(team="dec"),
        bus=hub_config(bus_port),
        mocap=f"natnet:{natnet_port}",
        mocap_map=MocapMap(payload=None),
        mocap_rate_hz=RATE,
    )
    svc = StationService(cfg, MISSION)

    async def frames(stop: asyncio.Event) -> None:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0, k = time.monotonic(), 0
        try:
            while not stop.is_set():
                tx.sendto(_frame(k, {1: 0.06, 2: 0.06, 3: 0.06}), ("127.0.0.1", natnet_port))
                k += 1
                await _until(t0 + k / RATE)
        finally:
            tx.close()

    async def lag(stop: asyncio.Event, out: list[float]) -> None:
        """How late the loop wakes a 5 ms sleeper."""
        while not stop.is_set():
            t = time.monotonic()
            await asyncio.sleep(0.005)
            out.append(time.monotonic() - t - 0.005)

    async def main():
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait_for(svc.ready.wait(), 20)
        halt = asyncio.Event()
        feeder = asyncio.create_task(frames(halt))
        try:
            async with connect(f"tcp/127.0.0.1:{bus_port}", "dec") as gs:
                await gs.status()
                await asyncio.sleep(0.5)
                lags: list[float] = []
                probe = asyncio.create_task(lag(halt, lags))
                ticks0, mocap0 = svc.stats.setpoint_ticks, svc.model.registry[2].t_mocap
                t0 = time.monotonic()
                ask = asyncio.create_task(
                    gs.request_formation({2: (1.65, 0.95, 0.0)}, blend=5.0, apply=False)
                )
                rtts, booked = [], []
                while not ask.done():
                    t1 = time.monotonic()
                    await gs.status()
                    rtts.append(time.monotonic() - t1)
                    booked.append(svc.model.registry[2].t_mocap)
                    await asyncio.sleep(0.05)
                wall = time.monotonic() - t0
                dec = ask.result()
                ticks = svc.stats.setpoint_ticks - ticks0
                halt.set()
                await probe
                return dec, wall, ticks, rtts, [mocap0, *booked], lags
        finally:
            halt.set()
            await feeder
            stop.set()
            await asyncio.wait_for(task, 10)

    dec, wall, ticks, rtts, booked, lags = asyncio.run(asyncio.wait_for(main(), 50))
    assert threads and all(n.startswith("decisions") for n in threads), threads
    assert dec.elapsed_ms >= 1e3 * slow and wall >= slow
    assert ticks >= 0.7 * 50 * wall, (ticks, wall)  # the 50 Hz ticks went on
    assert len(rtts) >= 5 and max(rtts) < slow / 2, rtts  # status answered meanwhile
    assert len(set(booked)) >= 5, booked  # poses booked meanwhile
    assert max(lags) < slow / 2, max(lags)
    print(
        f"during a {1e3 * slow:.0f} ms check: {ticks} ticks in {wall:.2f} s, status() max "
        f"{1e3 * max(rtts):.1f} ms, loop lag max {1e3 * max(lags):.1f} ms"
    )


class _FakeBus:
    """What StationService.open() and the lockstep clock use of the bus."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []

        class _Session:
            def declare_queryable(self, *a, **kw):
                return type("Q", (), {"undeclare": lambda self: None})()

        self.session = _Session()

    def publish(self, key: str, data: bytes, *, reliable: bool = False) -> None:
        self.sent.append((key, data))

    def subscribe_callback(self, *a) -> None:
        pass


def test_lockstep_holds_the_clock_while_a_decision_is_checked() -> None:
    """In lockstep a decision takes no simulated time, as when it ran on the loop: the clock
    ticks that arrive while it is checked are neither run nor acknowledged until it is done."""
    from groundstation.bus import api
    from groundstation.station.model import DecisionJob

    svc = StationService(
        ServiceConfig(station=StationConfig(team="ls"), mocap="none", lockstep=True), MISSION
    )
    bus = _FakeBus()

    def acks() -> list[float]:
        out = []
        for key, data in bus.sent:
            if key == keys.sim_ack_key("ls"):
                out.append(round(c.decode(data, c.SimTime)[1].t_ns * 1e-9, 6))
        return out

    async def main():
        svc._loop, svc.bus = asyncio.get_running_loop(), bus
        svc._sim_t = svc._next_tick = 1.0
        svc.open()
        svc._on_clock(1.0)
        assert acks() == [1.0]
        release, finished = threading.Event(), []
        job = DecisionJob(
            api.Verb.GOTO, 1.0, svc.model.live, (), lambda: release.wait(10), None, None
        )
        svc._compute(job, lambda job, now: finished.append(now))
        for t in (1.02, 1.04):  # the SITL's next ticks arrive while the check runs
            svc._sim_t = t
            svc._on_clock(t)
        await asyncio.sleep(0.1)
        held = (acks(), svc._next_tick, svc.stats.setpoint_ticks)
        release.set()
        for _ in range(200):
            if finished:
                break
            await asyncio.sleep(0.01)
        return held, finished

    (held_acks, held_next, held_ticks), finished = asyncio.run(asyncio.wait_for(main(), 20))
    assert held_acks == [1.0] and held_next == pytest.approx(1.02) and held_ticks == 1
    assert finished == [pytest.approx(1.04)]
    assert acks() == [1.0, 1.04] and svc._next_tick == pytest.approx(1.06)
    assert svc.stats.setpoint_ticks == 3 and svc.stats.clock_ticks == 3


def test_drones_is_answered_from_the_streams_snapshot_and_a_new_mission_replaces_it() -> None:
    """``drones()`` answered on Zenoh's thread from the 10 Hz snapshot, never older than
    SNAPSHOT_MAX_AGE; a mission with other drones is seen by the very next call."""
    from groundstation.station.service import SNAPSHOT_MAX_AGE

    bus_port = free_tcp_port()
    cfg = ServiceConfig(station=StationConfig(team="snap"), bus=hub_config(bus_port), mocap="none")
    svc = StationService(cfg, MISSION)
    two = (  # the same mission flown by drones 1 and 2
        MISSION.read_text()
        .replace("drones: [{id: 1}, {id: 2}, {id: 3}]", "drones: [{id: 1}, {id: 2}]")
        .replace("    3: [1.0, -0.6, 0.0]\n", "")
        .replace(", 3: [1.65, -0.95, 0.0]}", "}")
    )
    assert two.count("3: [") == 0

    async def main():
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait_for(svc.ready.wait(), 20)
        try:
            async with connect(f"tcp/127.0.0.1:{bus_port}", "snap") as gs:
                ages = []
                for _ in range(12):
                    got = await gs.drones()
                    ages.append(svc.model.mission_time(svc.clock()) - got.t)
                    await asyncio.sleep(0.037)
                before = [d.id for d in (await gs.drones()).drones]
                await gs.upload_mission(two, "two.yaml")
                after = [d.id for d in (await gs.drones()).drones]
            return ages, before, after
        finally:
            stop.set()
            await asyncio.wait_for(task, 10)

    ages, before, after = asyncio.run(asyncio.wait_for(main(), 50))
    assert svc.stats.snapshot_answers >= 6, svc.stats.snapshot_answers
    assert max(ages) <= SNAPSHOT_MAX_AGE + 0.05, ages
    assert before == [1, 2, 3] and after == [1, 2], (before, after)
