import asyncio
import os
import time

import pytest
import zenoh

from groundstation.bus import codec as c
from groundstation.bus import keys as k
from groundstation.bus.session import AsyncBus, BusConfig, hub_config, member_config


def _port() -> int:
    return 17600 + (os.getpid() % 200)


def test_config_is_loopback_and_multicast_off(tmp_path):
    cfg = hub_config(17001).to_zenoh()
    assert '"tcp/127.0.0.1:17001"' in cfg.get_json("listen/endpoints")
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "client", scouting: { multicast: { enabled: true } } }')
    cfg = BusConfig(config_file=f, connect=["tcp/127.0.0.1:17002"]).to_zenoh()
    assert cfg.get_json("scouting/multicast/enabled") == "false"
    assert cfg.get_json("mode") == '"client"'


def test_two_sessions_pub_sub_loopback():
    async def main() -> list:
        port = _port()
        hub = AsyncBus.open(hub_config(port))
        member = AsyncBus.open(member_config(port))
        try:
            q = member.subscribe(k.team_wildcard("t", k.Kind.SETPOINT))
            st = c.Stamper(0)
            got: list = []
            for _ in range(100):  # until the link and the subscription are up
                hub.publish(k.setpoint_key("t", 2), st.encode(c.Setpoint((0.0, 0.0, 1.0))))
                try:
                    got.append(await asyncio.wait_for(q.get(), 0.05))
                    break
                except TimeoutError:
                    pass
            for i in range(20):
                hub.publish(k.setpoint_key("t", 2), st.encode(c.Setpoint((float(i), 0.0, 1.0))))
                # paced: setpoints go out with zenoh's DROP congestion control ("latest wins"),
                # which may drop puts sent back to back on a busy host (seen in CI)
                await asyncio.sleep(0.005)
            while len(got) < 21:
                got.append(await asyncio.wait_for(q.get(), 2.0))
            return got
        finally:
            member.close()
            hub.close()

    got = asyncio.run(asyncio.wait_for(main(), 20))
    key, data = got[-1]
    assert k.parse_drone_key(key) == k.DroneKey("t", 2, k.Kind.SETPOINT)
    seqs = [c.decode(d)[0].seq for _, d in got]
    assert seqs == sorted(seqs)
    assert c.decode(data, c.Setpoint)[1].pos[0] == pytest.approx(19.0)


def test_publisher_qos_and_cache():
    async def main() -> None:
        bus = AsyncBus.open(hub_config(_port() + 200))
        try:
            fast, safe = bus.publisher("t/a"), bus.publisher("t/a", reliable=True)
            assert fast is bus.publisher("t/a") and safe is bus.publisher("t/a", reliable=True)
            assert fast is not safe
            assert fast.congestion_control == zenoh.CongestionControl.DROP
            assert fast.priority == zenoh.Priority.DATA
            assert safe.congestion_control == zenoh.CongestionControl.BLOCK
            assert safe.priority == zenoh.Priority.INTERACTIVE_HIGH
            assert safe.reliability == zenoh.Reliability.RELIABLE
        finally:
            bus.close()

    asyncio.run(asyncio.wait_for(main(), 10))


def test_reliable_burst_arrives_complete_and_in_order():
    """200 acks put back to back (no pacing) on the reliable publisher: all arrive, in order."""

    async def main() -> list[int]:
        port = _port() + 400
        hub = AsyncBus.open(hub_config(port))
        member = AsyncBus.open(member_config(port))
        try:
            q = member.subscribe(k.team_wildcard("t", k.Kind.ACK), maxsize=4096)
            key = k.ack_key("t", 3)
            probe = c.Stamper(3)
            for _ in range(200):  # until the link and the subscription are up
                hub.publish(key, probe.encode(c.Ack(0, c.CommandCode.ARM, 0)), reliable=True)
                try:
                    await asyncio.wait_for(q.get(), 0.05)
                    break
                except TimeoutError:
                    pass
            else:
                raise AssertionError("no link")
            await asyncio.sleep(0.1)
            while not q.empty():
                q.get_nowait()
            for i in range(200):
                ack = c.Ack(i, c.CommandCode.ARM, 0)
                hub.publish(
                    key, c.encode(ack, src=3, seq=i, stamp_ns=time.time_ns()), reliable=True
                )
            got = []
            while len(got) < 200:
                _, data = await asyncio.wait_for(q.get(), 5.0)
                got.append(c.decode(data, c.Ack)[1].cmd_seq)
            assert member.queue_overflows == 0
            return got
        finally:
            member.close()
            hub.close()

    got = asyncio.run(asyncio.wait_for(main(), 20))
    assert got == list(range(200))
