"""The station's shell over real sockets, in-process: NatNet datagrams in → ENU poses out on each
drone's bus key (stamped with their measurement time), outliers rejected and counted, health and
its events through the client."""

from __future__ import annotations

import asyncio
import socket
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
    assert svc.stats.poses_rejected == 1
    lat = sorted(svc.stats.pose_latency)
    print(
        f"pose in → out inside the station: p50 {1e6 * lat[len(lat) // 2]:.0f} µs, "
        f"p99 {1e6 * lat[int(0.99 * len(lat))]:.0f} µs over {len(lat)}"
    )
