"""The SITL streams its mocap as NatNet into a NatNetSource over real loopback UDP."""

from __future__ import annotations

import asyncio
import math
import socket
from collections.abc import Iterator

import numpy as np
import pytest

from groundstation.cli import build_parser
from groundstation.mocap import natnet
from groundstation.mocap.health import BodyHealth, HealthConfig, HealthState
from groundstation.mocap.ingest import BodySample, NatNetSource
from groundstation.sitl.build import build_sim
from groundstation.sitl.natnet_stream import CLOCK_HZ, NatNetStreamer, parse_mocap_spec
from groundstation.sitl.sim import SitlSim

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def sim() -> Iterator[SitlSim]:
    s = build_sim(drones=3, mocap_direct=False)
    yield s
    s.model.mocap_dropout[:] = False


async def _fly(sim: SitlSim, steps: int, got: list[BodySample]) -> None:
    """Step the simulation in-process, letting the loop take the datagrams in as they come."""
    for _ in range(steps):
        sim.step()
        # paced a little (the source relays only the newest frame waiting: let it read each)
        await asyncio.sleep(0.001)
    n = -1
    for _ in range(100):  # until nothing more arrives (bounded: 100 x 10 ms)
        await asyncio.sleep(0.01)
        if len(got) == n:
            break
        n = len(got)


def test_sitl_natnet_into_natnet_source(sim: SitlSim) -> None:
    rate = sim.model.sensors.mocap.config.rate_hz

    async def main() -> tuple[NatNetSource, list[BodySample], NatNetStreamer]:
        got: list[BodySample] = []
        src = NatNetSource("127.0.0.1", 0, version=(3, 0))  # learns 4.1 from the server
        await src.start(got.extend)
        streamer = NatNetStreamer(sim, src.address[1], command_port=0)
        try:
            await src.connect(streamer.command_address)
            await _fly(sim, 10, got)  # the command replies are polled once a mocap frame
            assert src.version == (4, 1) and src.names, "no reply from the command port"
            early.update(src.stats.malformed)  # 4.1 frames read as 3.0 before the reply
            got.clear()
            skipped0 = src.stats.stale_skipped
            await _fly(sim, 400, got)  # 2 s of simulated time
            skipped.append(src.stats.stale_skipped - skipped0)
        finally:
            streamer.close()
            src.close()
        return src, got, streamer

    early: dict[str, int] = {}
    skipped: list[int] = []
    src, got, streamer = asyncio.run(main())
    assert src.server_info is not None and src.server_info.app_name == "groundstation-sitl"
    assert src.server_info.clock_frequency == CLOCK_HZ
    assert src.names == {1: "drone1", 2: "drone2", 3: "drone3", 101: "payload1"}
    assert src.stats.malformed == early and streamer.stats.send_errors == 0
    by_id: dict[int, list[BodySample]] = {}
    for s in got:
        by_id.setdefault(s.body_id, []).append(s)
    assert sorted(by_id) == [1, 2, 3, 101]
    frames = [s.frame for s in by_id[1]]
    # in order, none twice; every frame relayed or, when several waited, passed over and counted
    assert frames == sorted(set(frames)), frames
    assert abs(len(frames) + skipped[0] - 2.0 * rate) <= 2, (len(frames), skipped)
    assert len(frames) > 1.0 * rate, (len(frames), skipped)  # most read (the burst is in-process)
    t = np.array([s.t_mocap for s in by_id[1]])
    assert np.diff(t).min() > 0
    period = (t[-1] - t[0]) / (frames[-1] - frames[0])  # stamps on the 1 ms physics grid
    assert abs(period - 1.0 / rate) < 0.02 / rate, period
    true_pos = sim.model.pos()  # resting on the floor: constant
    for r, i in enumerate((1, 2, 3)):
        ss = by_id[i]
        assert all(s.valid and s.name == f"drone{i}" for s in ss)
        pos = np.array([s.pos for s in ss])
        err = np.abs(pos - true_pos[r]).max()
        assert err < 6 * 0.0005 + 1e-4, (i, err)  # σ = 0.5 mm, float32: Y-up and back to ENU
        q = np.array([s.quat for s in ss])
        assert np.all(np.abs(np.linalg.norm(q, axis=1) - 1) < 1e-6)
        assert np.all(q[:, 0] > 0.99)  # level, yaw 0
    pay = np.array([s.pos for s in by_id[101]])
    assert np.all(pay[:, 2] > 0) and np.all(np.isfinite(pay))  # the payload rests above ENU z=0
    assert streamer.stats.hidden == 0


def test_sitl_natnet_dropouts_are_sent_untracked_and_health_sees_them(sim: SitlSim) -> None:
    async def main() -> list[BodySample]:
        got: list[BodySample] = []
        src = NatNetSource("127.0.0.1", 0)
        await src.start(got.extend)
        streamer = NatNetStreamer(sim, src.address[1])
        try:
            await _fly(sim, 100, got)
            sim.model.mocap_dropout[1] = True
            await _fly(sim, 200, got)
        finally:
            sim.model.mocap_dropout[1] = False
            streamer.close()
            src.close()
        return got

    got = asyncio.run(main())
    rate = sim.model.sensors.mocap.config.rate_hz
    health = {i: BodyHealth(i, HealthConfig(rate_hz=rate)) for i in (1, 2, 3, 101)}
    for s in got:
        health[s.body_id].update(s, s.t_mocap)
    t_end = got[-1].t_mocap
    two = [s for s in got if s.body_id == 2]
    assert two[0].valid and not two[-1].valid
    lost = next(k for k, s in enumerate(two) if not s.valid)
    assert not any(s.valid for s in two[lost:])  # 200 steps of 5 ms: 120 frames hidden
    assert len(two) - lost >= 60, len(two) - lost  # (some are passed over as stale)
    assert all(s.valid for s in got if s.body_id != 2)
    assert health[2].state is HealthState.LOST and "tracking lost" in health[2].reason
    assert health[2].counters.invalid >= 60
    assert [e.new for e in health[2].events][-1] is HealthState.LOST
    for i in (1, 3):  # tracked throughout (a rate warning is possible if frames were passed over)
        health[i].check(t_end)
        assert health[i].state is not HealthState.LOST and health[i].counters.invalid == 0


def test_sitl_natnet_y_up_on_the_wire(sim: SitlSim) -> None:
    """What a Motive client reads: Y up, x_m = x, z_m = -y (drone 2 is at ENU y = +0.6)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    streamer = NatNetStreamer(sim, rx.getsockname()[1])
    try:
        for _ in range(3):
            sim.step()
        pkt = rx.recv(65536)
    finally:
        streamer.close()
        rx.close()
    f = natnet.parse_frame(pkt, (4, 1))
    true_pos = sim.model.pos()
    for r, b in enumerate(f.rigid_bodies[:3]):
        x, y, z = true_pos[r]
        assert b.id == r + 1 and b.tracking_valid
        assert b.pos == pytest.approx((x, z, -y), abs=0.004)
        assert b.quat[3] > 0.99  # w last, level
    assert f.rigid_bodies[3].id == 101
    # the sensor's latency is in the hi-res stamps (delivery on the control period's grid)
    latency = sim.model.sensors.mocap.config.latency
    age = (f.stamp_transmit - f.stamp_mid_exposure) / CLOCK_HZ
    assert latency - 1e-6 <= age <= latency + sim.period + 1e-6, age


def test_sitl_mocap_option() -> None:
    assert parse_mocap_spec("natnet") == 1511
    assert parse_mocap_spec("natnet:1600") == 1600
    for bad, msg in [
        ("vicon", "unknown stream 'vicon'"),
        ("natnet:0", "1..65535"),
        ("natnet:x", "'x'"),
    ]:
        with pytest.raises(ValueError, match=msg):
            parse_mocap_spec(bad)
    args = build_parser(["sitl", "m.yaml"]).parse_args(["sitl", "m.yaml"])
    assert args.mocap is None and args.no_bus is False  # default unchanged: bus poses, no NatNet
    argv = ["sitl", "m.yaml", "--mocap", "natnet:1600", "--mocap-up", "z"]
    args = build_parser(argv).parse_args(argv)
    assert (args.mocap, args.mocap_up) == (1600, "z")
    with pytest.raises(SystemExit):
        build_parser(["sitl"]).parse_args(["sitl", "m.yaml", "--mocap", "natnet:99999"])


def test_command_port_answers_a_plain_natnet_client(sim: SitlSim) -> None:
    """NAT_CONNECT → NAT_SERVERINFO, NAT_REQUEST_MODELDEF → NAT_MODELDEF, else unrecognized."""
    streamer = NatNetStreamer(sim, 9, command_port=0)  # data to the discard port
    cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cli.settimeout(0.01)
    try:
        addr = streamer.command_address
        replies = []
        for msg in (natnet.NAT_CONNECT, natnet.NAT_REQUEST_MODELDEF, natnet.NAT_REQUEST):
            cli.sendto(natnet.encode_message(msg), addr)
            for _ in range(50):
                sim.step()
                try:
                    replies.append(cli.recv(65536))
                    break
                except TimeoutError:
                    continue
    finally:
        streamer.close()
        cli.close()
    info = natnet.parse_server_info(replies[0])
    assert info.version == (4, 1) and info.data_port == 9
    md = natnet.parse_modeldef(replies[1], info.version)
    assert md.rigid_body_names() == {"drone1": 1, "drone2": 2, "drone3": 3, "payload1": 101}
    assert natnet.parse_packet(replies[2], (4, 1)) == natnet.OtherMessage(100, b"")
    assert math.isfinite(sim.t)
