"""Encode/decode/filter cost per bus message type, µs (median). Run: python bench/bench_bus.py"""

from __future__ import annotations

import statistics
import time

from groundstation.bus import codec as c
from groundstation.bus.filter import SequenceFilter

BODIES: list[c.Body] = [
    c.Pose((1.0, -2.0, 1.8), (1.0, 0.0, 0.0, 0.0)),
    c.Setpoint((-0.75, -2.0, 1.8), (0.0, 0.5, 0.0), (0.0, 0.1, 0.0), 0.0, 12.5),
    c.Telemetry(
        (1.0, 2.0, 3.0),
        (0.1, 0.2, 0.3),
        (0.01, -0.02, 1.5),
        (0.5, -0.5, -9.8),
        (1.0, 2.0, 3.1),
        9.3,
        0.465,
        399.8,
        120.0,
        15.9,
        0.02,
        0.003,
        3,
        4,
        11,
        c.SupervisorState.TRACKING,
        87,
    ),
    c.Observer((0.1, -0.2, -1.0), (0.01, 0.02, 0.0), 8.0),
    c.Event(4, c.EventCode.STATUSTEXT, "EKF3 IMU0 is using external nav data"),
    c.Command(c.CommandCode.TAKEOFF, 1.8),
    c.Ack(42, c.CommandCode.ARM, 0),
]


def _per_call_us(fn, n: int = 20000, repeats: int = 5) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        out.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(out)


def main() -> None:
    print(f"{'type':<10} {'bytes':>5} {'encode µs':>10} {'decode µs':>10} {'filter µs':>10}")
    for body in BODIES:
        data = c.encode(body, src=1, seq=1, stamp_ns=time.time_ns())
        enc = _per_call_us(lambda body=body: c.encode(body, src=1, seq=1, stamp_ns=0))
        dec = _per_call_us(lambda data=data: c.decode(data))
        f = SequenceFilter(max_age=None)
        h = c.decode(data)[0]
        seq = iter(range(10**9))
        filt = _per_call_us(
            lambda f=f, h=h, seq=seq: f.accept(c.Header(h.type, 1, 1, next(seq), h.stamp_ns))
        )
        print(f"{type(body).__name__:<10} {len(data):>5} {enc:>10.2f} {dec:>10.2f} {filt:>10.2f}")


if __name__ == "__main__":
    main()
