import asyncio
import os

import numpy as np

from groundstation.bus import codec as c
from groundstation.bus.session import AsyncBus, hub_config, member_config
from groundstation.companion.harness import FlightHarness
from groundstation.companion.process import Companion, CompanionConfig
from groundstation.core.control.types import Reference
from tests.companion.fake_fc import FakeFC

BASE = 20000 + (os.getpid() % 500) * 4


class Line:
    """x moves at 0.2 m/s, smooth enough for the 50 Hz stream."""

    def sample(self, t: float) -> Reference:
        r = Reference.hold(np.array([[0.2 * t, 0.0, 1.8]]))
        r.vel[0, 0] = 0.2
        return r


async def _fly() -> tuple[list, list]:
    fc = FakeFC(BASE, sysid=1, f_ext=(0.3, 0.0, -1.0)).start()
    hub = AsyncBus.open(hub_config(BASE + 1))
    comp = Companion(CompanionConfig(drone_id=1, fc_port=BASE, bus=member_config(BASE + 1)))
    stop = asyncio.Event()
    task = asyncio.create_task(comp.run(stop))
    h = FlightHarness(hub, "team1", [1])
    try:
        assert await h.wait_for(lambda: h.latest(1) is not None and comp.state is not None, 10)
        assert await h.takeoff(1.8)
        play = asyncio.create_task(h.play(Line(), 0.0, 3.0))
        await asyncio.sleep(0.1)
        ack = await h.command(1, c.CommandCode.START_CONTROL)
        assert ack is not None and ack.result == 0
        await play
        return [t for _, t in h.telemetry[1][-10:]], fc.commands
    finally:
        stop.set()
        await asyncio.wait_for(task, 5)
        hub.close()
        fc.stop()


def test_harness_plays_plan_and_relays_commands():
    tel, cmds = asyncio.run(asyncio.wait_for(_fly(), 30))
    for t in tel:
        assert np.linalg.norm(np.subtract(t.pos, t.ref_pos)) < 0.1
    assert tel[-1].ref_pos[0] > 0.4
    got = [cmd for cmd, *_ in cmds]
    assert 176 in got and 400 in got and 22 in got  # DO_SET_MODE, ARM_DISARM, NAV_TAKEOFF


class EchoBus:
    """A bus that answers the ``answer_at``-th copy of each command with an ack (never if 0)."""

    def __init__(self, answer_at: int) -> None:
        self.answer_at, self.copies, self.subs = answer_at, [], {}

    def subscribe_callback(self, key_expr: str, fn) -> None:
        self.subs[key_expr.rsplit("/", 1)[-1]] = fn

    def publish(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        assert reliable and key == "gs/team1/drone/1/command"
        self.copies.append(payload)
        if len(self.copies) == self.answer_at:
            h, cmd = c.decode(payload)
            ack = c.encode(c.Ack(h.seq, cmd.code, 0), src=1, seq=0, stamp_ns=h.stamp_ns)
            asyncio.get_running_loop().call_soon(self.subs["ack"], "gs/team1/drone/1/ack", ack)


def test_command_retries_the_same_message_until_acked():
    async def main(answer_at: int, timeout: float) -> tuple[c.Ack | None, float, list[bytes]]:
        bus = EchoBus(answer_at)
        h = FlightHarness(bus, "team1", [1])  # type: ignore[arg-type]
        t0 = asyncio.get_running_loop().time()
        ack = await h.command(1, c.CommandCode.ARM, timeout=timeout, retry=0.05)
        return ack, asyncio.get_running_loop().time() - t0, bus.copies

    ack, dt, copies = asyncio.run(main(3, 2.0))
    assert ack == c.Ack(0, c.CommandCode.ARM, 0) and 0.09 < dt < 0.5
    assert len(copies) == 3 and len(set(copies)) == 1  # byte for byte: same seq and stamp
    ack, dt, copies = asyncio.run(main(0, 0.3))
    assert ack is None and 0.29 < dt < 0.5 and 5 <= len(copies) <= 7
