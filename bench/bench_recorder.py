"""The flight recorder under 30 drones at full rates (issue 12's goal: < 10 % of a core).

Two producer threads call the :class:`~groundstation.recorder.Recorder` as the station would:

- **mocap**: ``--pose-hz`` frames on absolute deadlines; per frame and drone one
  ``pose_relayed`` call, i.e. a ``pose_in`` and a ``pose_out`` message (the station's mocap
  thread);
- **loop**: 50 Hz ticks; per tick and drone a ``setpoint`` (the station's control loop), a
  ``telemetry`` and an ``observer`` message (the bus callbacks), all with the bus codec's
  dataclasses; a ``scene`` every fifth tick (10 Hz).

Measured over ``--seconds``: the writer thread's CPU time (``time.thread_time`` in it), the
callers' own CPU time inside the recorder's calls, both as a fraction of one core of wall time;
bytes written a second; drops; the per-call cost (p50/p99 of wall time per call, which includes
waiting for the GIL); and the mocap frames' lateness (p99) with and without the recorder, i.e.
what the writer thread's GIL share does to a producer's timing. The file is read back at the end
and every message counted.

Run: python bench/bench_recorder.py [--drones 30] [--seconds 20] [--pose-hz 120] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from _probe import speed_probe

from groundstation.bus import codec as c
from groundstation.recorder import Recorder, SceneFrame, read_messages

_POOL = 64
"""Distinct messages per drone and kind, made before the run and cycled."""


def _telemetry(i: int, k: int) -> c.Telemetry:
    x = 0.001 * k
    return c.Telemetry(
        (i + x, 0.5 * i, 1.5 + x),
        (0.1, -0.2, 0.01),
        (0.01, -0.02, 0.3),
        (0.1, 0.2, -9.3),
        (i, 0.5 * i, 1.5),
        10.2,
        0.41,
        399.7,
        35.0,
        16.1,
        0.012,
        0.0025,
        3,
        4,
        15,
        c.SupervisorState.TRACKING,
        87,
    )


def _setpoint(i: int, k: int) -> c.Setpoint:
    return c.Setpoint((i, 0.5 * i, 1.5), (0.1, 0, 0), (0, 0, 0), 0.0, k / 50)


class _Producer(threading.Thread):
    """Calls ``work(k)`` at ``hz`` on absolute deadlines for ``seconds``; times each call."""

    def __init__(self, name: str, hz: float, seconds: float, work) -> None:
        super().__init__(name=name, daemon=True)
        self.hz, self.seconds, self.work = hz, seconds, work
        self.cpu = 0.0
        self.late: list[float] = []
        self.calls: list[float] = []

    def run(self) -> None:
        period = 1.0 / self.hz
        t0 = time.perf_counter()
        n = int(self.seconds * self.hz)
        for k in range(n):
            deadline = t0 + k * period
            now = time.perf_counter()
            if deadline > now:
                time.sleep(deadline - now)
            start = time.perf_counter()
            self.late.append(start - deadline)
            c0 = time.thread_time()
            calls = self.work(k)
            self.cpu += time.thread_time() - c0
            self.calls.append((time.perf_counter() - start) / max(calls, 1))


def run(
    drones: int, seconds: float, pose_hz: float, record: bool, folder: Path, **opts: float
) -> dict:
    rec = Recorder(folder / "bench.mcap", **opts) if record else None  # type: ignore[arg-type]
    ids = list(range(1, drones + 1))
    quat = (0.999, 0.01, 0.02, 0.03)
    # the messages are made before the run: the callers' CPU is the recorder's calls only
    poses = [[(float(i), 0.5 * i, 1.5 + 1e-4 * k) for i in ids] for k in range(_POOL)]
    sps = [[_setpoint(i, k) for i in ids] for k in range(_POOL)]
    tels = [[_telemetry(i, k) for i in ids] for k in range(_POOL)]
    obs = [c.Observer((0.1, 0.2, -9.3 + 1e-3 * i), (0.01, 0.02, 0.0), 12.0) for i in ids]
    frame = SceneFrame({i: (i, 0.5 * i, 1.5) for i in ids}, (drones / 2, 0, 0.5))

    def mocap(k: int) -> int:
        if rec is None:
            return drones
        wall = time.time_ns()
        for i, pos in zip(ids, poses[k % _POOL], strict=True):
            rec.pose_relayed(i, wall, pos, quat, wall - 4_000_000, k)
        return drones

    def loop(k: int) -> int:
        if rec is None:
            return 3 * drones
        wall = time.time_ns()
        j = k % _POOL
        for i, sp, tel, ob in zip(ids, sps[j], tels[j], obs, strict=True):
            rec.setpoint(i, wall, sp)
            rec.telemetry(i, wall, tel)
            rec.observer(i, wall, ob)
        if k % 5 == 0:
            rec.scene(wall, frame)
        return 3 * drones

    prods = [_Producer("mocap", pose_hz, seconds, mocap), _Producer("loop", 50.0, seconds, loop)]
    t0 = time.perf_counter()
    for p in prods:
        p.start()
    for p in prods:
        p.join()
    wall = time.perf_counter() - t0
    out = {
        "mocap_late_p99_ms": 1e3 * float(np.percentile(prods[0].late, 99)),
        "loop_late_p99_ms": 1e3 * float(np.percentile(prods[1].late, 99)),
    }
    if rec is None:
        return out
    t_close = time.perf_counter()
    st = rec.close()
    close_s = time.perf_counter() - t_close
    calls = np.concatenate([np.asarray(p.calls) for p in prods])
    caller_cpu = sum(p.cpu for p in prods)
    read = sum(1 for _ in read_messages(st.path))
    out.update(
        seconds=wall,
        messages=st.written,
        messages_per_s=st.written / wall,
        read_back=read,
        dropped=st.dropped,
        bytes=st.bytes,
        bytes_per_s=st.bytes / wall,
        writer_cpu_fraction=st.writer_cpu_s / wall,
        caller_cpu_fraction=caller_cpu / wall,
        recorder_cpu_fraction=(st.writer_cpu_s + caller_cpu) / wall,
        call_us_p50=1e6 * float(np.percentile(calls, 50)),
        call_us_p99=1e6 * float(np.percentile(calls, 99)),
        close_s=close_s,
        flushes=st.flushes,
    )
    return out


def _best(fn, n: int = 20_000, reps: int = 5) -> float:
    """Best of ``reps`` timings of ``fn()`` n times, µs a call (thread CPU time)."""
    best = float("inf")
    for _ in range(reps):
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        best = min(best, time.thread_time() - t0)
    return best / n * 1e6


def costs() -> dict[str, float]:
    """Load-independent costs of the pieces, µs a message (this process, best of 5)."""
    import io

    from groundstation.recorder import encode
    from groundstation.recorder.mcapfile import McapWriter

    wall = time.time_ns()
    pose = ((1.0, 0.5, 1.5001), (0.999, 0.01, 0.02, 0.03))
    tel, sp = _telemetry(3, 7), _setpoint(3, 7)
    ob = c.Observer((0.1, 0.2, -9.3), (0.01, 0.02, 0.0), 12.0)
    w = McapWriter(io.BytesIO())
    w.start()
    sid = w.register_schema("x", "jsonschema", b"{}")
    chs = [w.register_channel(f"/d/{i}", "json", sid) for i in range(190)]
    data = encode.pose(pose, wall)
    k = iter(range(10**9))
    rec = Recorder(io.BytesIO(), queue_max=10**7, flush_s=1000, poll_s=1000)
    out = {
        "encode pose_in": _best(lambda: encode.pose(pose, wall)),
        "encode pose_out": _best(lambda: encode.pose_out((*pose, wall, 5), wall)),
        "encode pose_in + pose_out (pose_relayed)": _best(
            lambda: encode.pose_pair(("/d/3/pose_out", *pose, wall, 5), wall)
        ),
        "encode setpoint": _best(lambda: encode.setpoint(sp, wall)),
        "encode telemetry": _best(lambda: encode.telemetry(tel, wall)),
        "encode observer": _best(lambda: encode.observer(ob, wall)),
        "McapWriter.add_message, 190 channels, 64 kB LZ4 chunks": _best(
            lambda: w.add_message(chs[next(k) % 190], wall, data, wall)
        ),
        "Recorder.pose_relayed (the caller's side)": _best(
            lambda: rec.pose_relayed(3, wall, *pose, wall, 5)
        ),
    }
    rec._q.clear()  # the 100 000 queued poses are not written (they would load the main run)
    rec.close()
    return out


def replayed(drones: int, pose_hz: float, chunk: int) -> tuple[float, float]:
    """One second of the same traffic queued, then written, on this thread alone (no producers,
    no GIL hand-offs; best of 5): (callers', writer's) CPU seconds for that second."""
    import io

    ids = list(range(1, drones + 1))
    quat = (0.999, 0.01, 0.02, 0.03)
    sps = [_setpoint(i, 1) for i in ids]
    tels = [_telemetry(i, 1) for i in ids]
    ob = c.Observer((0.1, 0.2, -9.3), (0.01, 0.02, 0.0), 12.0)
    frame = SceneFrame({i: (i, 0.5 * i, 1.5) for i in ids}, (drones / 2, 0, 0.5))
    best = (float("inf"), float("inf"))
    for _ in range(5):
        rec = Recorder(io.BytesIO(), chunk_size=chunk, flush_s=1000, poll_s=1000)
        time.sleep(0.05)  # the writer thread waits in its poll
        wall = time.time_ns()
        c0 = time.thread_time()
        for k in range(int(pose_hz)):
            for i in ids:
                rec.pose_relayed(i, wall, (float(i), 0.5 * i, 1.5 + 1e-4 * k), quat, wall, k)
        for k in range(50):
            for i, sp, tel in zip(ids, sps, tels, strict=True):
                rec.setpoint(i, wall, sp)
                rec.telemetry(i, wall, tel)
                rec.observer(i, wall, ob)
            if k % 5 == 0:
                rec.scene(wall, frame)
        c1 = time.thread_time()
        rec._drain()  # the writer's work, here (bench only: a private method)
        rec._writer.flush()  # type: ignore[union-attr]
        c2 = time.thread_time()
        rec.close()
        best = (min(best[0], c1 - c0), min(best[1], c2 - c1))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--drones", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--pose-hz", type=float, default=120.0)
    ap.add_argument("--poll", type=float, default=0.05, help="Recorder poll_s")
    ap.add_argument("--chunk", type=int, default=64 * 1024, help="Recorder chunk_size")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    probe = speed_probe()
    parts = costs()
    with tempfile.TemporaryDirectory() as d:
        base = run(a.drones, a.seconds, a.pose_hz, False, Path(d))
        opts = {"poll_s": a.poll, "chunk_size": a.chunk}
        got = run(a.drones, a.seconds, a.pose_hz, True, Path(d), **opts)
    # the same work from the pieces' best-of-5 costs (no loop, queue or GIL overhead): what a
    # quiet core would spend
    add = parts["McapWriter.add_message, 190 channels, 64 kB LZ4 chunks"]
    call = parts["Recorder.pose_relayed (the caller's side)"]
    per_s = a.drones * (
        a.pose_hz * (parts["encode pose_in + pose_out (pose_relayed)"] + 2 * add + call)
        + 50.0 * (parts["encode setpoint"] + parts["encode telemetry"] + parts["encode observer"])
        + 50.0 * 3 * (add + call)
    )
    parts_fraction = per_s * 1e-6
    rep_callers, rep_writer = replayed(a.drones, a.pose_hz, a.chunk)
    res = {
        "drones": a.drones,
        "pose_hz": a.pose_hz,
        "cpu_probe_ms": probe,
        "cpus": os.cpu_count(),
        "loadavg": os.getloadavg()[0],
        "baseline": base,
        "costs_us": parts,
        "pieces_cpu_fraction": parts_fraction,
        "replayed_writer_cpu_fraction": rep_writer,
        "replayed_caller_cpu_fraction": rep_callers,
        **got,
    }
    print(
        f"recorder, {a.drones} drones: {got['messages_per_s']:.0f} msg/s for {got['seconds']:.1f} s"
        f" (read back {got['read_back']}/{got['messages']}), {got['bytes_per_s'] / 1e3:.0f} kB/s,"
        f" {got['dropped']} dropped\n"
        f"  CPU: {100 * got['recorder_cpu_fraction']:.1f} % of a core (writer"
        f" {100 * got['writer_cpu_fraction']:.1f} %,"
        f" callers {100 * got['caller_cpu_fraction']:.1f} %)"
        f"; per call p50 {got['call_us_p50']:.2f} µs, p99 {got['call_us_p99']:.2f} µs\n"
        f"  mocap frame lateness p99 {got['mocap_late_p99_ms']:.2f} ms (without the recorder"
        f" {base['mocap_late_p99_ms']:.2f}); close {got['close_s'] * 1e3:.0f} ms;"
        f" probe {probe:.2f} ms, load {res['loadavg']:.1f}"
    )
    for what, us in parts.items():
        print(f"  {what}: {us:.2f} µs")
    print(f"  the pieces at these rates: {100 * parts_fraction:.1f} % of a core")
    print(
        f"  one second of this traffic replayed on one thread: writer {100 * rep_writer:.1f} %,"
        f" callers {100 * rep_callers:.1f} % of a core"
    )
    if a.json:
        a.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
