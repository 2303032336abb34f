"""Companion benchmarks against the test's fake flight controller (loopback UDP + Zenoh).

Reports the 400 Hz loop's period error (p50/p99/max), the companion process's CPU share of one
core, and the latency from a state sample's arrival to the SET_ATTITUDE_TARGET that used it.
Run: python bench/bench_companion.py [seconds]
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
import sys
import time

import numpy as np


def _child(fc_port: int, bus_port: int, seconds: float, conn) -> None:
    from groundstation.bus import codec as c
    from groundstation.bus import keys
    from groundstation.bus.session import AsyncBus, hub_config, member_config
    from groundstation.companion.process import Companion, CompanionConfig

    async def main() -> dict:
        hub = AsyncBus.open(hub_config(bus_port))
        comp = Companion(CompanionConfig(drone_id=1, fc_port=fc_port, bus=member_config(bus_port)))
        stop = asyncio.Event()
        task = asyncio.create_task(comp.run(stop))
        st, cst = c.Stamper(0), c.Stamper(0)
        while comp.state is None:
            await asyncio.sleep(0.05)
        key = keys.command_key("team1", 1)
        hub.publish(keys.setpoint_key("team1", 1), st.encode(c.Setpoint((0.0, 0.0, 1.8))))
        await asyncio.sleep(0.2)
        hub.publish(key, cst.encode(c.Command(c.CommandCode.START_CONTROL)))
        cpu0, w0 = time.process_time(), time.monotonic()
        comp.loop_stats = type(comp.loop_stats)(comp.loop_stats.period, window=10**6)
        i = 0
        while time.monotonic() - w0 < seconds:
            sp = c.Setpoint((0.0, 0.0, 1.8), t=i * 0.02)
            hub.publish(keys.setpoint_key("team1", 1), st.encode(sp))
            i += 1
            await asyncio.sleep(0.02)
        cpu = (time.process_time() - cpu0) / (time.monotonic() - w0)
        periods = comp.loop_stats.periods()
        lat = np.array(comp.counters.latency)
        stop.set()
        await task
        hub.close()
        return {"cpu": cpu, "periods": periods, "lat": lat, "sent": comp.counters.targets_sent}

    conn.send(asyncio.run(main()))


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
    from tests.companion.fake_fc import FakeFC

    base = 21000 + os.getpid() % 500 * 4
    fc = FakeFC(base, sysid=1).start()
    parent, child = mp.Pipe()
    p = mp.get_context("spawn").Process(target=_child, args=(base, base + 1, seconds, child))
    p.start()
    r = parent.recv()
    p.join()
    fc.stop()
    err = np.abs(r["periods"] - 0.0025) * 1e6
    print(f"400 Hz loop over {seconds:.0f} s: {len(r['periods'])} periods, "
          f"rate {1 / r['periods'].mean():.1f} Hz")  # fmt: skip
    print(f"period error µs: p50 {np.percentile(err, 50):.0f}  p99 {np.percentile(err, 99):.0f}"
          f"  max {err.max():.0f}")  # fmt: skip
    print(f"companion CPU share of one core: {100 * r['cpu']:.1f} %")
    lat = r["lat"] * 1e3
    print(f"state → SET_ATTITUDE_TARGET latency ms: p50 {np.percentile(lat, 50):.2f}"
          f"  p99 {np.percentile(lat, 99):.2f}  (n={len(lat)})")  # fmt: skip


if __name__ == "__main__":
    main()
