"""SITL benchmarks: real-time load of 3 vehicles, most vehicles kept in real time, and the
COMMAND_LONG → COMMAND_ACK round trip on loopback.

    .venv/bin/python bench/bench_sitl.py [--quick]

Prints one JSON object (and a readable summary) for BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from groundstation.sitl.build import build_sim
from groundstation.sitl.runner import LinkConfig, SitlRunner

MISSION = os.path.join(
    os.path.dirname(__file__), "..", "mission_files", "paper_exp1_dynamic_formation.yaml"
)


def realtime(teams: int, seconds: float, base_port: int) -> dict:
    """Run ``teams`` copies of the paper's team (3 vehicles each) in real time, nobody connected
    except the mocap-direct feed; report CPU use and timing."""
    sim = build_sim(MISSION, teams=teams, mocap_direct=True)

    async def go():
        r = SitlRunner(sim, LinkConfig(base_port=base_port))
        await r.open()
        try:
            return await r.run(seconds)
        finally:
            r.close()

    st = asyncio.run(go())
    lat = np.array(st.lateness) if st.lateness else np.zeros(1)
    expected = seconds / sim.period
    return {
        "vehicles": sim.n,
        "physics_hz": round(1.0 / sim.model.dt),
        "control_hz": round(1.0 / sim.period),
        "cpu_fraction": round(st.cpu_fraction, 3),
        "periods": st.periods,
        "expected_periods": int(expected),
        "overruns": st.overruns,
        "lateness_p99_ms": round(float(np.percentile(lat, 99)) * 1e3, 2),
        "lateness_max_ms": round(st.late_max * 1e3, 2),
        "real_time": st.overruns == 0 and st.periods >= 0.98 * expected,
    }


def round_trip(n: int, base_port: int) -> dict:
    """COMMAND_LONG → COMMAND_ACK round trips to vehicle 1 of a running 3-vehicle SITL."""
    from tests.sitl.conftest import Client, SitlThread

    s = SitlThread(build_sim(MISSION, mocap_direct=True))
    s.links = LinkConfig(base_port=base_port)
    s.start()
    c = Client(s.port())
    c.heartbeat()
    c.pump(0.3)
    rtt = []
    try:
        from groundstation.sitl.codec import mavlink as M  # noqa: N812

        c.sock.settimeout(1.0)
        frame = c.enc.encode(M.MAVLink_command_long_message(1, 1, 510, 0, 30, 0, 0, 0, 0, 0, 0))
        for _ in range(n):
            t0 = time.perf_counter()
            c.send_raw(frame)  # GET_MESSAGE_INTERVAL(ATTITUDE): ACK + MESSAGE_INTERVAL
            done = False
            while not done:
                data, _ = c.sock.recvfrom(65536)
                done = any(
                    m.get_type() == "COMMAND_ACK" and m.command == 510 for m in c.dec.feed(data)
                )
            rtt.append(time.perf_counter() - t0)
    finally:
        c.close()
        s.stop()
    a = np.array(rtt) * 1e3
    return {
        "samples": n,
        "p50_ms": round(float(np.percentile(a, 50)), 3),
        "p99_ms": round(float(np.percentile(a, 99)), 3),
        "max_ms": round(float(a.max()), 3),
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--base-port", type=int, default=35550)
    a = ap.parse_args()
    secs = 5.0 if a.quick else 20.0
    out: dict = {"cores": os.cpu_count(), "load_avg_before": os.getloadavg()[0]}
    realtime(1, 1.0, a.base_port)  # warm-up: numba compilation, imports
    out["three_vehicles"] = realtime(1, secs, a.base_port)
    print("3 vehicles:", out["three_vehicles"], flush=True)
    best = 0
    scan = []
    for teams in (2, 4, 6, 8, 10, 12):
        r = realtime(teams, 5.0 if a.quick else 10.0, a.base_port)
        scan.append(r)
        print(f"{r['vehicles']} vehicles:", r, flush=True)
        if r["real_time"]:
            best = r["vehicles"]
        else:
            break
    out["scan"] = scan
    out["max_vehicles_real_time"] = best
    out["round_trip"] = round_trip(300 if a.quick else 2000, a.base_port + 1000)
    print("round trip:", out["round_trip"], flush=True)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
