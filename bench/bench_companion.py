"""Companion benchmarks against the test's fake flight controller (loopback UDP + Zenoh).

Layout (as in flight, one process per role): this process runs the fake flight controller
(LOCAL_POSITION_NED, ATTITUDE, HIGHRES_IMU at 400 Hz) and a Zenoh hub standing in for the station
(setpoints at 50 Hz, START_CONTROL); a spawned child process runs only the companion. Measured
while the companion is controlling, for ``seconds``:

- the force loop's period error |period − 2.5 ms| (p50/p99/max) and its rate, event vs fallback
  steps, scheduler overruns;
- CPU share: the child's process CPU time / wall time (all its threads: force loop, asyncio, Zenoh),
  with a per-thread split from /proc;
- latency state → SET_ATTITUDE_TARGET, two ways: inside the companion (datagram received → target
  sent) and end to end as the flight controller sees it (LOCAL_POSITION_NED sent → the target
  echoing its time_boot_ms received, same monotonic clock);
- per-message costs: bus codec encode/decode, MAVLink parse/encode, the force step.

Run: python bench/bench_companion.py [seconds]
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
import statistics
import sys
import time

import numpy as np

PERIOD = 0.0025


def _thread_cpu() -> dict[str, float]:
    """CPU seconds per thread of this process (Linux /proc), summed by thread name."""
    import threading

    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    py = {str(t.native_id): t.name for t in threading.enumerate()}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                stat = f.read()
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        name = py.get(tid, "zenoh/rust" if not name.startswith("python") else name)
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


def _child(fc_port: int, bus_port: int, seconds: float, conn) -> None:
    from groundstation.bus.session import member_config
    from groundstation.companion.process import Companion, CompanionConfig

    async def main() -> dict:
        comp = Companion(CompanionConfig(drone_id=1, fc_port=fc_port, bus=member_config(bus_port)))
        stop = asyncio.Event()
        task = asyncio.create_task(comp.run(stop))
        while not comp.controlling:
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.5)  # settle
        comp.loop_stats = type(comp.loop_stats)(comp.loop_stats.period, window=10**6)
        comp.counters.latency = type(comp.counters.latency)(maxlen=10**6)
        ev0, fb0 = comp.counters.steps_event, comp.counters.steps_fallback
        ov0 = comp.sched.overruns if comp.sched else 0
        th0 = _thread_cpu()
        cpu0, w0 = time.process_time(), time.monotonic()
        await asyncio.sleep(seconds)
        wall = time.monotonic() - w0
        cpu = (time.process_time() - cpu0) / wall
        th1 = _thread_cpu()
        r = {
            "cpu": cpu,
            "threads": {k: (v - th0.get(k, 0.0)) / wall for k, v in th1.items()},
            "periods": comp.loop_stats.periods(),
            "lat": np.array(comp.counters.latency),
            "event": comp.counters.steps_event - ev0,
            "fallback": comp.counters.steps_fallback - fb0,
            "overruns": (comp.sched.overruns if comp.sched else 0) - ov0,
            "controlling": comp.controlling,
        }
        stop.set()
        await task
        return r

    conn.send(asyncio.run(main()))


def _per_call_us(fn, n: int = 5000, repeats: int = 5) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(out)


def _costs() -> list[tuple[str, float]]:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from groundstation.bus import codec as c
    from groundstation.companion.control import (
        FcState,
        ForceLoop,
        attitude_from_mavlink_f,
        thrust_axis_f,
    )

    rows = []
    bodies = [
        c.Pose((1.0, -2.0, 1.8), (1.0, 0.0, 0.0, 0.0)),
        c.Setpoint((-0.75, -2.0, 1.8), (0.0, 0.5, 0.0), (0.0, 0.1, 0.0), 0.0, 12.5),
        c.Observer((0.1, -0.2, -1.0), (0.01, 0.02, 0.0), 8.0),
    ]
    for body in bodies:
        data = c.encode(body, src=1, seq=1, stamp_ns=time.time_ns())
        name = type(body).__name__
        rows.append(
            (
                f"bus {name} encode",
                _per_call_us(lambda b=body: c.encode(b, src=1, seq=1, stamp_ns=0)),
            )
        )
        rows.append((f"bus {name} decode", _per_call_us(lambda d=data: c.decode(d))))
    fc = mavlink.MAVLink(None, 1, 1)
    parser = mavlink.MAVLink(None, 1, 191)
    parser.robust_parsing = True
    for name, msg in (
        ("LOCAL_POSITION_NED", fc.local_position_ned_encode(1, 1.0, 2.0, -1.8, 0.1, 0.2, 0.3)),
        ("ATTITUDE", fc.attitude_encode(1, 0.01, 0.02, 1.5, 0.0, 0.0, 0.0)),
    ):
        data = msg.pack(fc)
        rows.append((f"MAVLink {name} parse", _per_call_us(lambda d=data: parser.parse_buffer(d))))
    mav = mavlink.MAVLink(None, 1, 191)
    rows.append(
        (
            "MAVLink SET_ATTITUDE_TARGET encode+pack",
            _per_call_us(
                lambda: mav.set_attitude_target_encode(
                    1, 1, 1, 7, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.4
                ).pack(mav)
            ),
        )
    )
    rows.append(
        (
            "ATTITUDE → η, ω (floats)",
            _per_call_us(lambda: attitude_from_mavlink_f(0.01, 0.02, 1.5, 0.0, 0.0, 0.0)),
        )
    )
    loop = ForceLoop()
    st = FcState(
        (0.0, 0.0, 1.8), (0.0, 0.0, 0.0), (0.01, 0.02, 0.3), (0.0,) * 3, (0.0,) * 3, 0.0, 0.0
    )
    t = [0.0]

    def step() -> None:
        t[0] += PERIOD
        st.t_fc = t[0]
        loop.step(st, (0.0, 0.0, 1.8), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.2)

    rows.append(("force step (observer + eq. 22/12/27 + quaternion)", _per_call_us(step)))
    rows.append(
        ("  of which thrust axis R e3", _per_call_us(lambda: thrust_axis_f((0.01, 0.02, 0.3))))
    )
    return rows


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
    from groundstation.bus import codec as c
    from groundstation.bus import keys
    from groundstation.bus.session import AsyncBus, hub_config
    from tests.companion.fake_fc import FakeFC

    class TimedFC(FakeFC):
        """Records when each LOCAL_POSITION_NED left and when the target echoing it arrived."""

        def __init__(self, *a, **kw) -> None:
            super().__init__(*a, **kw)
            self.sent: dict[int, float] = {}
            self.e2e: list[float] = []
            self.tx: list[float] = []

        def _send(self, msg) -> None:
            if msg.get_type() == "LOCAL_POSITION_NED":
                self.sent[msg.time_boot_ms] = t = time.monotonic()
                self.tx.append(t)
                if len(self.sent) > 4000:
                    self.sent.pop(next(iter(self.sent)))
            super()._send(msg)

        def _handle(self, m) -> None:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                t = self.sent.pop(m.time_boot_ms, None)
                if t is not None:
                    self.e2e.append(self.rx_time - t)
            super()._handle(m)

    base = 21000 + os.getpid() % 500 * 4
    fc = TimedFC(base, sysid=1).start()
    parent, child = mp.Pipe()
    p = mp.get_context("spawn").Process(target=_child, args=(base, base + 1, seconds, child))

    async def station() -> tuple[dict, np.ndarray]:
        """Setpoints at 50 Hz, START_CONTROL until acknowledged, until the child reports."""
        hub = AsyncBus.open(hub_config(base + 1))
        p.start()
        st, cst = c.Stamper(0), c.Stamper(0)
        acks: list = []
        hub.subscribe_callback(keys.ack_key("team1", 1), lambda _, d: acks.append(c.decode(d)[1]))
        i, i_ack = 0, None
        while not parent.poll():
            sp = c.Setpoint((0.0, 0.0, 1.8), t=i * 0.02)
            hub.publish(keys.setpoint_key("team1", 1), st.encode(sp))
            if not acks and i % 10 == 5:
                cmd = c.Command(c.CommandCode.START_CONTROL)
                hub.publish(keys.command_key("team1", 1), cst.encode(cmd))
            if acks and i_ack is None:
                i_ack = i
            if i_ack is not None and i == i_ack + 25:  # the child's settle time
                fc.e2e.clear()
                fc.tx.clear()
            i += 1
            await asyncio.sleep(0.02)
        r = parent.recv()
        e2e = np.array(fc.e2e)
        r["fc_periods"] = np.diff(fc.tx)
        hub.close()
        return r, e2e

    r, e2e = asyncio.run(station())
    p.join()
    fc.stop()
    costs = _costs()

    err = np.abs(r["periods"] - PERIOD) * 1e6
    lat = r["lat"] * 1e3
    e2e_ms = e2e * 1e3
    fc_err = np.abs(r["fc_periods"] - PERIOD) * 1e6
    rows = [
        ("fake FC stream period error p50", f"{np.percentile(fc_err, 50):.0f} µs", ""),
        ("fake FC stream period error p99", f"{np.percentile(fc_err, 99):.0f} µs", ""),
        ("loop rate", f"{1 / r['periods'].mean():.1f} Hz", "400 Hz"),
        ("loop period error p50", f"{np.percentile(err, 50):.0f} µs", ""),
        ("loop period error p99", f"{np.percentile(err, 99):.0f} µs", "< 1000 µs"),
        ("loop period error max", f"{err.max():.0f} µs", ""),
        ("steps on input / fallback", f"{r['event']} / {r['fallback']}", ""),
        ("scheduler overruns", f"{r['overruns']}", ""),
        ("CPU share of one core", f"{100 * r['cpu']:.1f} %", "< 15 %"),
        ("latency in companion p50", f"{np.percentile(lat, 50):.3f} ms", ""),
        ("latency in companion p99", f"{np.percentile(lat, 99):.3f} ms", "< 2 ms"),
        ("latency FC→companion→FC p50", f"{np.percentile(e2e_ms, 50):.3f} ms", ""),
        ("latency FC→companion→FC p99", f"{np.percentile(e2e_ms, 99):.3f} ms", "< 2 ms"),
    ]
    print(f"companion vs fake FC, {seconds:.0f} s controlling, {len(err)} periods, "
          f"{len(e2e)} end-to-end samples; controlling at end: {r['controlling']}")  # fmt: skip
    print(f"{'measure':<34} {'value':>16} {'goal':>10}")
    for name, val, goal in rows:
        print(f"{name:<34} {val:>16} {goal:>10}")
    print("CPU share by thread:")
    for name, v in sorted(r["threads"].items(), key=lambda kv: -kv[1]):
        if v > 0.0005:
            print(f"  {name:<32} {100 * v:>15.1f} %")
    print(f"{'per-message cost':<52} {'µs':>8}")
    for name, us in costs:
        print(f"{name:<52} {us:>8.2f}")


if __name__ == "__main__":
    main()
