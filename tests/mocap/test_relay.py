"""The pose path (:class:`PoseRelay`) in fast time, and the relay as a process of its own over real
sockets: NatNet in → each drone's pose to a companion, the health to the station, and the poses
still flowing after the station is gone."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest

from groundstation.bus import api, keys
from groundstation.bus import codec as c
from groundstation.bus.session import BusConfig, hub_config, loopback, member_config, open_session
from groundstation.client import connect
from groundstation.mocap import natnet
from groundstation.mocap.health import HealthConfig
from groundstation.mocap.ingest import BodySample
from groundstation.mocap.relay import MocapMap, PoseRelay
from groundstation.mocap.relay_service import RelayService
from groundstation.station.model import StationConfig
from groundstation.station.service import ServiceConfig, StationService
from tests.e2e.conftest import free_tcp_port
from tests.sitl.conftest import free_base_port
from tests.station.conftest import MISSION

RATE = 100.0


def _sample(body: int, k: int, z: float = 0.06, *, t_rx: float | None = None, **kw) -> BodySample:
    t = k / RATE
    return BodySample(
        kw.pop("body_id", body),
        kw.pop("name", None),
        (float(body), 0.0, z),
        (1.0, 0.0, 0.0, 0.0),
        kw.pop("valid", True),
        0.0005,
        k,
        t,
        t if t_rx is None else t_rx,
        kw.pop("latency", -1.0),
    )


class _Sent:
    def __init__(self) -> None:
        self.out: list[tuple[str, bytes]] = []
        self.built: list[str] = []

    def __call__(self, key: str):
        self.built.append(key)
        return lambda data: self.out.append((key, data))

    def decoded(self, key: str) -> list[tuple[c.Header, c.Pose]]:
        return [c.decode(d, c.Pose) for k, d in self.out if k == key]  # type: ignore[misc]


def _relay(sent: _Sent, **kw) -> PoseRelay:
    kw.setdefault("health", HealthConfig(rate_hz=RATE, max_speed=5.0))
    return PoseRelay("rt", (1, 2), sent, **kw)


def test_each_accepted_pose_goes_to_its_drone_stamped_with_its_measurement_time() -> None:
    sent = _Sent()
    relay = _relay(sent, mocap_map=MocapMap(payload=101))
    wall = 1_000_000_000_000
    for k in range(20):
        now = k / RATE + 0.002  # received 2 ms before it is relayed
        frame = [_sample(1, k), _sample(2, k, latency=0.004), _sample(7, k)]
        frame.append(_sample(101, k, z=0.0, body_id=101))
        book, payload = relay.process(frame, now, wall)
        assert [d for d, _ in book] == [1, 2] and payload == (101.0, 0.0, 0.0)
    p1, p2 = sent.decoded(keys.pose_key("rt", 1)), sent.decoded(keys.pose_key("rt", 2))
    assert len(p1) == len(p2) == 20
    assert [h.seq for h, _ in p1] == list(range(20)) and {h.src for h, _ in p1} == {1}
    assert p1[-1][0].stamp_ns == wall - 2_000_000  # its age in the receiver
    assert p2[-1][0].stamp_ns == wall - 6_000_000  # ... plus the mocap's own latency
    assert p1[-1][1].pos == pytest.approx((1.0, 0.0, 0.06))  # float32 on the wire
    assert len(sent.decoded(keys.payload_pose_key("rt"))) == 20
    assert relay.stats.unmapped_bodies == 20 and relay.stats.poses_relayed == 40
    assert len(relay.stats.pose_latency) == 40


def test_an_outlier_is_refused_counted_and_never_relayed() -> None:
    sent = _Sent()
    relay = _relay(sent)
    for k in range(30):
        z = 3.06 if k == 20 else 0.06  # 3 m in 10 ms: 300 m/s against 5 m/s allowed
        relay.process([_sample(1, k, z), _sample(2, k)], k / RATE, 0)
    poses = sent.decoded(keys.pose_key("rt", 1))
    assert len(poses) == 29 and all(abs(p.pos[2] - 0.06) < 1e-6 for _, p in poses)
    assert relay.stats.poses_rejected == 1
    health = dict(relay.check(30 / RATE))
    assert health[1].outliers == 1 and health[2].outliers == 0
    assert health[1].state == "WARN" and "outlier" in health[1].reason


def test_lockstep_stamps_with_the_simulated_mocap_time_and_relay_false_puts_nothing() -> None:
    sent = _Sent()
    relay = _relay(sent, lockstep=True)
    relay.process([_sample(1, 7)], 123.0, 5)
    ((h, _),) = sent.decoded(keys.pose_key("rt", 1))
    assert h.stamp_ns == 70_000_000  # t_mocap = 7 / 100 s, not the wall clock
    quiet = _Sent()
    book, _ = _relay(quiet, relay=False).process([_sample(1, 0), _sample(2, 0)], 0.0, 0)
    assert len(book) == 2 and quiet.out == [] and quiet.built == []


def test_a_body_that_stops_goes_lost_in_the_report() -> None:
    relay = _relay(_Sent())
    for k in range(100):  # drone 2 gone after 0.2 s; LOST after HealthConfig.lost_after
        relay.process([_sample(1, k), _sample(2, k)] if k < 20 else [_sample(1, k)], k / RATE, 0)
    health = dict(relay.check(100 / RATE))
    assert health[1].state == "OK" and health[2].state == "LOST"


# --- the process over real sockets ---------------------------------------------------------------


def _frame(k: int, heights: dict[int, float]) -> bytes:
    """Motive Y-up: drone i at (x=i, y=height, z=0.5) → ENU (i, -0.5, height)."""
    bodies = tuple(
        natnet.RigidBody(i, (float(i), h, 0.5), (0.0, 0.0, 0.0, 1.0), 0.0005, 1)
        for i, h in heights.items()
    )
    return natnet.encode_frame(natnet.FrameOfData(frame=k, rigid_bodies=bodies, timestamp=k / RATE))


@pytest.mark.timeout(90)
def test_relay_process_feeds_the_companions_and_the_station_and_outlives_it() -> None:
    """The relay receives NatNet, a companion-like member (connected to the hub only) gets each
    drone's pose, the station (``mocap="relay"``) shows the relay's health (the outlier it
    refused); the station is stopped and the member still gets every pose (its direct link to
    the relay, learnt by gossip); the relay is stopped and a new station reports every drone
    LOST, naming the relay."""
    bus_port, natnet_port = free_tcp_port(), free_base_port(1)
    scfg = ServiceConfig(
        station=StationConfig(team="rly"),
        bus=hub_config(bus_port),
        mocap="relay",
        mocap_rate_hz=RATE,
    )
    rcfg = ServiceConfig(
        station=StationConfig(team="rly"),
        mocap=f"natnet:{natnet_port}",
        mocap_map=MocapMap(payload=None),
        mocap_rate_hz=RATE,
    )
    relay_bus = BusConfig(connect=[loopback(bus_port)], listen=["tcp/127.0.0.1:0"])

    async def main():
        stop_station, stop_relay = asyncio.Event(), asyncio.Event()
        station = StationService(scfg, MISSION)
        st_task = asyncio.create_task(station.run(stop_station))
        await asyncio.wait_for(station.ready.wait(), 20)
        relay = RelayService(rcfg, (1, 2, 3), relay_bus)
        rl_task = asyncio.create_task(relay.run(stop_relay))
        await asyncio.wait_for(relay.ready.wait(), 20)
        member = open_session(member_config(bus_port))
        got: dict[int, list[c.Pose]] = {1: [], 2: [], 3: []}

        def on_pose(sample) -> None:
            _, p = c.decode(sample.payload.to_bytes(), c.Pose)
            got[keys.parse_drone_key(str(sample.key_expr)).drone].append(p)  # type: ignore[arg-type]

        member.declare_subscriber(keys.team_wildcard("rly", keys.Kind.POSE), on_pose)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        k = 0

        async def send(n: int) -> None:
            nonlocal k
            t0 = time.monotonic()
            for j in range(n):
                heights = {1: 0.06, 2: 3.06 if k == 100 else 0.06, 3: 0.06}
                tx.sendto(_frame(k, heights), ("127.0.0.1", natnet_port))
                k += 1
                await asyncio.sleep(max(0.0, t0 + (j + 1) / RATE - time.monotonic()))

        try:
            await asyncio.sleep(1.0)  # the member's direct link to the relay (gossip)
            async with connect(f"tcp/127.0.0.1:{bus_port}", "rly") as gs:
                sending = asyncio.create_task(send(150))
                await asyncio.sleep(1.3)  # while the frames come: the rate is the stream's
                drones = {d.id: d for d in (await gs.drones()).drones}
                booked = {i: station.model.registry[i].mocap_pos for i in (1, 2, 3)}
                await sending
            before = {i: len(v) for i, v in got.items()}
            stop_station.set()
            await asyncio.wait_for(st_task, 10)
            await asyncio.sleep(0.5)
            mark = {i: len(v) for i, v in got.items()}
            await send(100)
            await asyncio.sleep(0.3)
            after = {i: len(got[i]) - mark[i] for i in got}
            stop_relay.set()
            await asyncio.wait_for(rl_task, 10)
            # a station again, the relay gone: every drone LOST, the relay named
            stop2 = asyncio.Event()
            station2 = StationService(scfg, MISSION)
            st2 = asyncio.create_task(station2.run(stop2))
            await asyncio.wait_for(station2.ready.wait(), 20)
            await asyncio.sleep(1.5)
            lost = {r.id: r.mocap for r in station2.model.drone_states(station2.clock()).drones}
            stop2.set()
            await asyncio.wait_for(st2, 10)
            return drones, before, after, lost, relay, got, booked
        finally:
            tx.close()
            member.close()
            stop_station.set()
            stop_relay.set()

    drones, before, after, lost, relay, got, booked = asyncio.run(asyncio.wait_for(main(), 80))
    assert before[1] >= 140 and before[3] >= 140 and before[2] >= 139  # the outlier not relayed
    assert all(abs(p.pos[2] - 0.06) < 1e-6 for p in got[2])  # ENU z, the outlier refused
    assert drones[2].mocap.outliers == 1 and drones[1].mocap.outliers == 0, drones
    assert drones[1].mocap.state == "OK" and 80 <= drones[1].mocap.rate_hz <= 120
    assert relay.relay.stats.poses_rejected == 1
    for i in (1, 2, 3):  # the station's poses: from the relay's frames (one message a frame)
        assert booked[i] == pytest.approx((i, -0.5, 0.06), abs=1e-6), booked
    assert all(n >= 95 for n in after.values()), f"poses after the station stopped: {after}"
    assert all(m.state == "LOST" and "mocap relay" in m.reason for m in lost.values()), lost


def test_relay_refuses_a_source_that_is_not_natnet() -> None:
    cfg = ServiceConfig(station=StationConfig(team="x"), mocap="bus")
    with pytest.raises(ValueError, match="expected natnet"):
        RelayService(cfg, (1,), BusConfig())
    with pytest.raises(ValueError, match="no drones"):
        RelayService(ServiceConfig(mocap="natnet:1"), (), BusConfig())


def test_mocap_report_round_trips_as_the_station_reads_it() -> None:
    rep = api.MocapReport(
        t=1.5, bodies=[api.BodyHealthReport(id=2, health=api.MocapHealth(state="OK", rate_hz=99))]
    )
    back = api.MocapReport.model_validate_json(rep.model_dump_json())
    assert back.bodies[0].id == 2 and back.bodies[0].health.rate_hz == 99


def test_a_relay_frame_becomes_the_samples_the_station_books() -> None:
    from groundstation.mocap.ingest import RelayFrameSource

    src = RelayFrameSource(None, team="rf", clock=lambda: 9.0)  # type: ignore[arg-type]
    frame = c.PoseFrame(
        (c.FrameBody(2, (1.0, 2.0, 0.5)), c.FrameBody(101, (0.0, 0.0, 0.1), valid=False)), 77
    )
    out = src.feed(c.encode(frame, src=0, seq=0, stamp_ns=1_500_000_000))
    assert [(s.body_id, s.name, s.valid, s.frame) for s in out] == [
        (2, "drone2", True, 77),
        (101, "payload1", False, 77),
    ]
    assert out[0].pos == (1.0, 2.0, 0.5) and out[0].t_mocap == 1.5 and out[0].t_rx == 9.0
    assert src.feed(b"garbage") == [] and src.stats.malformed == {"SizeError": 1}
    assert src.stats.invalid == 1 and src.stats.frames == 1


def test_realtime_priority_checks_its_range_and_reports_a_refusal(monkeypatch) -> None:
    import os

    from groundstation.mocap.relay_service import realtime_priority

    with pytest.raises(ValueError, match=r"1\.\.99"):
        realtime_priority(0)

    def refuse(pid, policy, param):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert "refused" in realtime_priority(10) and "normal priority" in realtime_priority(10)
