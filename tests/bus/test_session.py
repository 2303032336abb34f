import asyncio
import os

import pytest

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
