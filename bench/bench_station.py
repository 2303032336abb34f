"""Station service under a 30-drone load (issue 10's acceptance), not part of pass/fail.

One process per role, all on loopback, so the station's CPU share is its own process's:

- **station**: a spawned child running :class:`~groundstation.station.service.StationService`
  (what ``groundstation station MISSION --mocap natnet:PORT`` runs) on the bench mission; a
  pipe thread in it only resets and reads ``ServiceStats`` (and cProfile with ``--profile``);
- **mocap**: NatNet 4.1 frames (``natnet.encode_frame``, ``--drones`` rigid bodies each, Y-up as
  Motive) at ``--rate`` Hz on absolute deadlines to the station's NatNet port. Each frame's yaw
  carries its frame number mod 1000 (0.1 mrad steps), so a relayed pose names its frame;
- **fleet**: ``--drones`` fake companions on one Zenoh session: telemetry at ``--telemetry-hz``
  on ``gs/<team>/drone/<id>/telemetry``, commands acknowledged as a companion relaying to
  ArduPilot would (the model of ``tests/station/fake_team.py``: GUIDED, ARM, the flight
  controller's take-off climb, START_CONTROL, then each drone sits on its streamed setpoint,
  taken from a one-slot Zenoh ring per drone), the drones' positions shared with the mocap
  process, so telemetry and mocap agree (preflight);
- **pose subscriber**: ``gs/<team>/drone/*/pose`` for every drone, as the companions subscribe
  (into a Zenoh ring nobody reads: no Python per message), and the poses of the first, middle
  and last body of the frame timed (``--timed all``: every body): NatNet frame sent → bus pose
  received, and end to end, the station's receipt of the frame (the pose's stamp: the bench's
  frames carry no latency, so it is the station's read time in wall-clock ns) → received;
- **this process**: the Zenoh API client (``groundstation.client``) that drives the station:
  preflight until it passes, ``takeoff`` (arm, take-off, force control) → PAUSED. PAUSED streams
  the same 50 Hz setpoints as FLYING (``LiveReference.sample`` of every drone each tick; the plan
  clock's rate is 0); the 30-drone mission is kept short because validating it is costly (below).

Phases: station CPU and pose latency over ``--seconds`` (no API calls); then ``--status-calls``
``status()`` and ``--drones-calls`` ``drones()`` round trips under the same load; then
``--decisions`` ``request_formation`` (γ scaled by 0.98, apply=False) on the big mission; then a
3-drone run on ``tests/e2e/missions/exp1_short.yaml`` flown to FLYING (``start``) for
``--small-decisions`` formation requests (formation 2, apply=False) during its first pass. In
every window a task on the station's loop sleeps 2 ms over and over and records how late it
wakes: the loop's longest stall (decisions are computed on a worker thread).

``--compare A,B,...`` runs only the first window (every drone timed) for each ``--what-if``
variant in turn, ``--repeat`` rounds in alternating order, and prints one table: the pose path's
alternatives measured end to end (see ``WHAT_IFS``).

**The 30-drone mission** is generated in a temp dir: a ring of drones 1.05 m apart (a grid does
not validate: the outer drones' cables run under the inner drones' rotor discs during take-off
and landing), 5.1 m cables, a 0.1 kg payload (the planner lets at most three cables carry it, so
0.3 kg made two drones tilt 44°), take-off to 2 m, a 1 s hold, landing: 10.5 s of plan. It is
validated with ``groundstation validate`` (``--no-validate`` skips it; the station validates it
again when it loads it). The payload equilibrium runs in the numba kernel for every team size
(until 2026-12-18 the numpy path above 8 drones: samples x C(n,3) x n of memory, 2.65 GB and
2.5–30 s for this plan).

Profiling: ``--profile PATH`` (cProfile of the station's loop thread in the first window, wall
time; ``--profile-clock cpu`` costs a syscall per call and slows the station ~3x), ``--py-spy
PATH`` (py-spy's sampled stacks of the station, if py-spy is installed: ``pip install py-spy``).
``--what-if VARIANT`` runs a variant of the station process (``WHAT_IFS``: express puts as
before, a shorter GIL switch interval, ...).

Run: python bench/bench_station.py [--drones 30] [--seconds 20] [--rate 120] [--json PATH]
     [--profile PATH | --py-spy PATH] [--what-if VARIANT] [--timed ends|all]
     [--compare none,express,... [--repeat 2]] [--no-small] [--no-validate]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import multiprocessing as mp
import os
import platform
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
from _probe import speed_probe

ROOT = Path(__file__).resolve().parents[1]
SMALL_MISSION = ROOT / "tests" / "e2e" / "missions" / "exp1_short.yaml"
TEAM = "bench"
TAG_MOD = 1000
"""Frame numbers mod TAG_MOD ride in each frame's yaw, TAG_STEP rad apart."""
TAG_STEP = 1e-4
SENT_SLOTS = 1 << 16
"""Send times kept, by frame number (9 minutes at 120 Hz)."""
SPACING = 1.05
"""m between neighbours on the ring (the mission's separation is 1.0 m)."""
HANG = 1.0
"""m the payload hangs below the drones."""
MOVE_HZ = 100.0
"""The fake drones move (take-off climb, landing, onto their setpoints) at this rate."""
CLIMB = 1.0
"""m/s of the flight controllers' own take-off and landing."""


# --- the mission --------------------------------------------------------------------------------


def ring_mission(n: int) -> str:
    """n drones on a ring SPACING apart around the payload, every cable taut HANG below."""
    r = SPACING / (2 * math.sin(math.pi / n)) if n > 1 else 0.0
    pts = [(r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n)) for k in range(n)]
    cable = math.hypot(r, HANG)
    g = r + 2.0
    form = "\n".join(
        f"    {k + 1}: [{pts[k][0] - pts[0][0]:.4f}, {pts[k][1] - pts[0][1]:.4f}, 0.0]"
        for k in range(1, n)
    )
    return f"""\
# bench/bench_station.py: {n} drones on a ring {SPACING} m apart, {cable:.2f} m cables
version: 1
name: bench_ring{n}
team:
  leader: 1
  defaults: {{cable_length: {cable:.4f}}}
  drones: [{", ".join(f"{{id: {k + 1}}}" for k in range(n))}]
  formation:
{form}
  start: [{pts[0][0]:.4f}, {pts[0][1]:.4f}]
payload: {{mass: 0.1}}
safety:
  separation: 1.0
  geofence: {{lo: [{-g:.2f}, {-g:.2f}, -0.1], hi: [{g:.2f}, {g:.2f}, 4.0]}}
  max_speed: 1.5
  max_acceleration: 2.0
environment:
  floor_z: 0.0
plan:
  - {{type: takeoff, name: takeoff, altitude: {1.0 + HANG}, climb_speed: 1.0, lift_speed: 0.2,
     max_acceleration: 1.5}}
  - {{type: hold, name: hold, duration: 1}}
  - {{type: land, name: land, descent_speed: 1.0, lift_speed: 0.2, max_acceleration: 1.5}}
"""


# --- measuring helpers --------------------------------------------------------------------------


_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_of(pid: int) -> tuple[float, dict[str, float]]:
    """CPU seconds of process ``pid`` (all threads) and per thread name (Linux /proc)."""
    threads: dict[str, float] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                stat = f.read()
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                name = f.read().strip()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        name = "python (asyncio loop)" if tid == str(pid) else name
        threads[name] = threads.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / _TICK
    with open(f"/proc/{pid}/stat") as f:
        stat = f.read()
    fields = stat[stat.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / _TICK, threads


def _machine_busy() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine (/proc/stat), for the load over a window."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + v[4]
    return float(sum(v) - idle), float(sum(v))


def _pct(xs, q: float) -> float:
    return float(np.percentile(np.asarray(xs, dtype=float), q)) if len(xs) else float("nan")


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _time_frames(svc, frame_times: deque[tuple[float, float]]) -> None:
    """Wrap ``svc._on_samples`` (the station's or the relay's pose path): each frame's (wall,
    CPU) s appended to ``frame_times``."""
    inner = svc._on_samples

    def timed(samples) -> None:
        w, c = time.perf_counter(), time.thread_time()
        inner(samples)
        frame_times.append((time.perf_counter() - w, time.thread_time() - c))

    svc._on_samples = timed


def _serve_pipe(conn, loop: asyncio.AbstractEventLoop, handle, stop: asyncio.Event) -> None:
    """A thread: every (cmd, arg) from the parent runs ``handle`` on the loop; "stop" ends it."""

    def run() -> None:
        while True:
            try:
                cmd, arg = conn.recv()
            except EOFError:
                cmd, arg = "stop", None
            if cmd == "stop":
                loop.call_soon_threadsafe(stop.set)
                return

            async def call(cmd=cmd, arg=arg):
                return handle(cmd, arg)

            conn.send(asyncio.run_coroutine_threadsafe(call(), loop).result())

    threading.Thread(target=run, name="bench-pipe", daemon=True).start()


# --- station process ----------------------------------------------------------------------------


WHAT_IFS = ("none", "express", "switch", "express+switch", "batched-all", "relay-process")
"""``--what-if`` / ``--compare`` variants of the station process (bench only):

- ``none``: the station as shipped (poses and setpoints batched by Zenoh's tx thread);
- ``express``: poses and setpoints as express puts (``ServiceConfig.express_streams``, the
  station before the change);
- ``switch``: ``ServiceConfig.switch_interval`` 0.5 ms (Python's GIL handed to a waiting
  thread after 0.5 ms instead of 5: the mocap thread waits less for the loop's);
- ``express+switch``: both;
- ``batched-all``: also the JSON state streams (status, drones, poses) without express;
- ``relay-process``: ``groundstation sim``'s layout: the relay in a process of its own
  (:func:`_relay_child`, :class:`~groundstation.mocap.relay_service.RelayService`: NatNet in,
  body health, poses out, batched, listening on its own Zenoh port), the station taking the
  poses and health from it (``--mocap relay``): no GIL shared with the station's loop. Its CPU
  is counted with the station's; "in station" is then in the relay."""


def _batched_json_streams() -> None:
    """What-if ``batched-all``: the station's other best-effort publishers (the JSON state
    streams, through ``AsyncBus.publish``) declared without express as well."""
    import zenoh

    from groundstation.bus import session

    express = session.AsyncBus.publisher

    def publisher(self, key: str, reliable: bool = False):
        pub = self._publishers.get((key, reliable))
        if pub is None and not reliable:
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA,
                express=False,
            )
            self._publishers[(key, reliable)] = pub
        return pub if pub is not None else express(self, key, reliable)

    session.AsyncBus.publisher = publisher


class _LagProbe:
    """How late the station's loop wakes a 2 ms sleeper: its longest stall in a window."""

    PERIOD = 0.002

    def __init__(self) -> None:
        self.lags: deque[float] = deque(maxlen=200_000)

    def reset(self) -> None:
        self.lags = deque(maxlen=200_000)

    async def run(self) -> None:
        while True:
            t = time.perf_counter()
            await asyncio.sleep(self.PERIOD)
            self.lags.append(time.perf_counter() - t - self.PERIOD)


def _station_child(
    mission: str,
    bus_port: int,
    natnet_port: int,
    rate: float,
    what_if: str,
    conn,
    relay_port: int | None = None,
) -> None:
    import logging

    logging.getLogger("groundstation.station.events").setLevel(logging.ERROR)  # counted instead
    tokens = set(what_if.split("+"))
    if "batched-all" in tokens:
        _batched_json_streams()
    from groundstation.bus.session import hub_config
    from groundstation.station.model import StationConfig
    from groundstation.station.service import MocapMap, ServiceConfig, StationService

    bus = hub_config(bus_port)  # the relay process (if any) connects to it
    cfg = ServiceConfig(
        station=StationConfig(team=TEAM),
        bus=bus,
        mocap=f"natnet:{natnet_port}" if relay_port is None else "relay",
        mocap_axis="yup",
        mocap_map=MocapMap(payload=None),
        mocap_rate_hz=rate,
        express_streams="express" in tokens,
        switch_interval=0.0005 if "switch" in tokens else None,
    )
    t0 = time.perf_counter()
    svc = StationService(cfg, mission)  # accepts (validates) the mission, as the command does
    accept_s = time.perf_counter() - t0
    prof: dict = {"p": None, "path": None, "c0": {}}
    probe = _LagProbe()
    frame_times: deque[tuple[float, float]] = deque(maxlen=100_000)
    """(wall, CPU) s of the mocap thread's work on each frame (relay and hand-over to the loop):
    wall far above CPU is time spent waiting for the GIL or a core."""
    _time_frames(svc, frame_times)

    def counters() -> dict[str, int]:
        st, src = svc.stats, svc._mocap_source.stats
        return {
            "relayed": st.relay.poses_relayed,
            "rejected": st.relay.poses_rejected,
            "unmapped": st.relay.unmapped_bodies,
            "sp_ticks": st.setpoint_ticks,
            "sp_skipped": st.setpoint_skipped,
            "packets": src.packets,
            "frames": src.frames,
            "stale_skipped": src.stale_skipped,
            "drains": src.drains,
            "malformed": sum(src.malformed.values()),
            "api_calls": svc.api.calls,
            "events": svc.model._event_seq,
        }

    def handle(cmd: str, arg):
        st = svc.stats
        if cmd == "mark":  # a window starts: empty the samples, zero the counters
            st.relay.pose_latency = deque(maxlen=2_000_000)
            st.api_time = deque(maxlen=100_000)
            st.decision_time = deque(maxlen=100_000)
            st.setpoint_late_max = 0.0
            probe.reset()
            frame_times.clear()
            prof["c0"] = counters()
            if arg:
                import cProfile

                path, clock = arg
                timer = time.thread_time if clock == "cpu" else time.perf_counter
                prof["p"], prof["path"] = cProfile.Profile(timer), path
                prof["p"].enable()
            return {"ok": True}
        if cmd == "collect":
            if prof["p"] is not None:
                prof["p"].disable()
                prof["p"].dump_stats(prof["path"])
                prof["p"] = None
            seq0 = prof["c0"]["events"]
            kinds: dict[str, int] = {}
            for ev in svc.model.events:
                if ev.seq > seq0:
                    k = f"{ev.code} ({'severity ' + str(ev.severity)})"
                    kinds[k] = kinds.get(k, 0) + 1
            return {
                "event_kinds": kinds,
                "pose_latency": np.asarray(st.relay.pose_latency),
                "api_time": np.asarray(st.api_time),
                "decision_time": np.asarray(st.decision_time),
                "loop_lag": np.asarray(probe.lags),
                "frame_times": np.asarray(frame_times).reshape(-1, 2),
                "setpoint_late_max": st.setpoint_late_max,
                "state": svc.model.machine.state.value,
                **{k: v - prof["c0"][k] for k, v in counters().items()},
            }
        raise ValueError(cmd)

    async def main() -> None:
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait(
            {task, asyncio.create_task(svc.ready.wait())}, return_when=asyncio.FIRST_COMPLETED
        )
        if task.done():
            task.result()
        conn.send({"ready": True, "accept_s": accept_s})
        _serve_pipe(conn, asyncio.get_running_loop(), handle, stop)
        lag = asyncio.create_task(probe.run())
        await task
        lag.cancel()

    asyncio.run(main())


# --- mocap process ------------------------------------------------------------------------------


def _natnet_child(port: int, rate: float, n: int, pos, sent, stop) -> None:
    """NatNet 4.1 frames of n bodies at ``rate`` Hz; sent[k % SENT_SLOTS] = wall ns of frame k."""
    from groundstation.mocap import natnet
    from groundstation.mocap.ingest import pos_from_enu, quat_from_enu

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    dest = ("127.0.0.1", port)
    period = 1.0 / rate
    t0 = time.monotonic() + 0.05
    k = 0
    while not stop.is_set():
        tag = k % TAG_MOD
        half = 0.5 * tag * TAG_STEP
        q = quat_from_enu("yup", (math.cos(half), 0.0, 0.0, math.sin(half)))
        bodies = tuple(
            natnet.RigidBody(
                i + 1, pos_from_enu("yup", (pos[3 * i], pos[3 * i + 1], pos[3 * i + 2])), q, 2e-4, 1
            )
            for i in range(n)
        )
        data = natnet.encode_frame(natnet.FrameOfData(k, bodies, timestamp=k * period), (4, 1))
        sent[k % SENT_SLOTS] = time.time_ns()
        with contextlib.suppress(OSError):  # the station not listening yet
            sock.sendto(data, dest)
        k += 1
        wait = t0 + k * period - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        else:
            k += int(-wait / period)  # late: skip the frames' slots (numbers stay contiguous)


# --- relay process (--what-if relay-process) ---------------------------------------------------


def _relay_child(natnet_port: int, relay_port: int, bus_port: int, rate: float, conn) -> None:
    """``groundstation relay`` in its process (:class:`RelayService`): NatNet in, each body's
    health, its pose out on its key (batched), the health to the station; it listens on
    ``relay_port`` for the pose subscriber and connects to the station's hub. "collect" returns
    the in-relay pose latency (received → put) and each frame's (wall, CPU) time."""
    from groundstation.bus.session import BusConfig, loopback
    from groundstation.mocap.relay import MocapMap
    from groundstation.mocap.relay_service import RelayService
    from groundstation.station.model import StationConfig
    from groundstation.station.service import ServiceConfig

    cfg = ServiceConfig(
        station=StationConfig(team=TEAM),
        mocap=f"natnet:{natnet_port}",
        mocap_axis="yup",
        mocap_map=MocapMap(payload=None),
        mocap_rate_hz=rate,
    )
    bus = BusConfig(listen=[loopback(relay_port)], connect=[loopback(bus_port)])
    n, rt = conn.recv()
    if rt:
        from groundstation.mocap.relay_service import realtime_priority

        print(f"[relay] {realtime_priority(rt)}", flush=True)
    svc = RelayService(cfg, range(1, n + 1), bus)
    frame_times: deque[tuple[float, float]] = deque(maxlen=100_000)
    _time_frames(svc, frame_times)

    def handle(cmd: str, arg):
        st = svc.relay.stats
        if cmd == "mark":
            st.pose_latency = deque(maxlen=2_000_000)
            frame_times.clear()
            return {"ok": True}
        if cmd == "collect":
            return {
                "pose_latency": np.asarray(st.pose_latency),
                "frame_times": np.asarray(frame_times).reshape(-1, 2),
                "stale_skipped": svc.source.stats.stale_skipped,
                "frames": svc.source.stats.frames,
            }
        raise ValueError(cmd)

    async def main() -> None:
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait(
            {task, asyncio.create_task(svc.ready.wait())}, return_when=asyncio.FIRST_COMPLETED
        )
        if task.done():
            task.result()
        conn.send({"ready": True})
        _serve_pipe(conn, asyncio.get_running_loop(), handle, stop)
        await task

    asyncio.run(main())


# --- pose subscriber ----------------------------------------------------------------------------


def _subscriber_child(
    bus_port: int, timed: list[int], sent, conn, relay_port: int | None = None
) -> None:
    """Subscribes to every drone's pose, as the companions do (in Zenoh's Rust side: a ring
    channel nobody reads), and times the poses of the ``timed`` drones: receive time (wall ns)
    and bytes, decoded at collect, so this process takes little of the 2 cores."""
    import zenoh

    from groundstation.bus import codec as c
    from groundstation.bus import keys
    from groundstation.bus.session import member_config

    box: dict[str, list] = {"rx": []}

    def on_sample(sample) -> None:
        box["rx"].append((time.time_ns(), sample.payload.to_bytes()))

    cfg = member_config(bus_port)
    if relay_port is not None:
        cfg.connect = [*cfg.connect, *member_config(relay_port).connect]
    session = zenoh.open(cfg.to_zenoh())
    subs = [
        session.declare_subscriber(
            keys.team_wildcard(TEAM, keys.Kind.POSE), zenoh.handlers.RingChannel(1)
        )
    ]
    subs += [session.declare_subscriber(keys.pose_key(TEAM, i), on_sample) for i in timed]
    conn.send("ready")
    while True:
        cmd = conn.recv()
        if cmd == "mark":
            box["rx"] = []
            conn.send(True)
        elif cmd == "collect":
            rx, box["rx"] = box["rx"], []
            sent_ns = np.frombuffer(sent, dtype=np.int64).copy()
            ks = np.flatnonzero(sent_ns)  # frame numbers sent (late slots skipped)
            ts = sent_ns[ks]
            tot, out, src = [], [], []
            for t, data in rx:
                h, pose = c.decode(data, c.Pose)
                tag = round(2.0 * math.asin(max(-1.0, min(1.0, pose.quat[3]))) / TAG_STEP)
                last = int(ks[np.searchsorted(ts, t, "right") - 1])  # newest frame sent before
                k = last - (last - tag) % TAG_MOD  # the newest frame before t with this tag
                tot.append(t - int(sent_ns[k]))
                out.append(t - h.stamp_ns)
                src.append(h.src)
            conn.send(
                {
                    "total_ns": np.asarray(tot, dtype=np.int64),
                    "out_ns": np.asarray(out, dtype=np.int64),
                    "src": np.asarray(src, dtype=np.int64),
                }
            )
        else:
            break
    for sub in subs:
        sub.undeclare()
    session.close()


# --- fake companions ----------------------------------------------------------------------------


def _fleet_child(mission: str, bus_port: int, tel_hz: float, pos, conn) -> None:
    """Fake companions of every drone of the mission on one Zenoh session (module docstring)."""
    import zenoh

    from groundstation.bus import codec as c
    from groundstation.bus import keys
    from groundstation.bus.session import AsyncBus, member_config
    from groundstation.core.planning.reference import compile_plan
    from groundstation.mission import parse_mission

    m = parse_mission(Path(mission).read_text(), mission)
    ref0 = compile_plan(m).sample(0.0)
    ids = list(m.ids)
    row = {i: k for k, i in enumerate(ids)}
    team = m.team_params()
    g = 9.80665
    # D̂ = −m g e3 + T q of a hovering drone whose cable carries its share of the payload
    d_hat = {
        i: (0.0, 0.0, -(float(team.mass[k]) * g + float(team.payload_mass[0]) * g / len(ids)))
        for k, i in enumerate(ids)
    }
    st = {
        i: {
            "pos": [float(v) for v in ref0.pos[k]],
            "armed": False,
            "mode": 0,
            "ctl": False,
            "target_z": None,
            "landing": False,
            "acks": {},
        }
        for k, i in enumerate(ids)
    }
    count: dict = {"n": {}, "cmd": 0}

    def put(i: int) -> None:
        k, p = row[i], st[i]["pos"]
        pos[3 * k], pos[3 * k + 1], pos[3 * k + 2] = p

    for i in ids:
        put(i)

    def handle(cmd: str, arg):
        if cmd == "mark":
            count["n"] = {}
            return True
        if cmd == "collect":
            sp = {keys.parse_drone_key(k).drone: v for k, v in count["n"].items()}
            return {"setpoints": sp, "commands": count["cmd"]}
        raise ValueError(cmd)

    async def main() -> None:
        bus = AsyncBus.open(member_config(bus_port))
        stampers = {i: c.Stamper(i) for i in ids}
        ack_st = {i: c.Stamper(i) for i in ids}

        def on_command(key: str, data: bytes) -> None:
            i = keys.parse_drone_key(key).drone
            if i not in st:
                return
            h, cmd = c.decode(data, c.Command)
            d = st[i]
            count["cmd"] += 1
            ack = d["acks"].get(h.seq)
            if ack is None:
                result, code = 0, cmd.code
                if code is c.CommandCode.SET_MODE:
                    d["mode"] = int(cmd.p1)
                elif code is c.CommandCode.ARM:
                    result = 0 if d["mode"] == 4 else 4
                    d["armed"] = result == 0
                elif code is c.CommandCode.DISARM:
                    d["armed"] = d["ctl"] = False
                elif code is c.CommandCode.TAKEOFF:
                    result = 0 if d["armed"] else 4
                    d["target_z"] = cmd.p1
                elif code is c.CommandCode.START_CONTROL:
                    d["ctl"] = True
                elif code is c.CommandCode.LAND:
                    d["mode"], d["ctl"], d["landing"] = 9, False, True
                ack = d["acks"][h.seq] = c.Ack(h.seq, code, result)
            bus.publish(keys.ack_key(TEAM, i), ack_st[i].encode(ack), reliable=True)

        def count_setpoint(sample) -> None:  # Zenoh's thread, two drones only
            key = str(sample.key_expr)
            count["n"][key] = count["n"].get(key, 0) + 1

        # every drone's setpoints land in a ring of one in Zenoh (no Python per message); the
        # move tick takes the newest
        rings = {
            i: bus.session.declare_subscriber(
                keys.setpoint_key(TEAM, i), zenoh.handlers.RingChannel(1)
            )
            for i in ids
        }
        counted = [
            bus.session.declare_subscriber(keys.setpoint_key(TEAM, i), count_setpoint)
            for i in (ids[0], ids[-1])
        ]

        def follow() -> None:
            for i, ring in rings.items():
                sample = ring.try_recv()
                if sample is not None and st[i]["ctl"]:
                    st[i]["pos"] = list(c.decode(sample.payload.to_bytes(), c.Setpoint)[1].pos)

        bus.subscribe_callback(keys.team_wildcard(TEAM, keys.Kind.COMMAND), on_command)
        stop = asyncio.Event()
        conn.send("ready")
        _serve_pipe(conn, asyncio.get_running_loop(), handle, stop)
        period = 1.0 / MOVE_HZ
        every = max(1, round(MOVE_HZ / tel_hz))
        t0 = time.monotonic()
        k = 0
        while not stop.is_set():
            follow()
            for i in ids:
                d = st[i]
                p = d["pos"]
                if d["landing"]:
                    p[2] = max(p[2] - CLIMB * period, 0.0)
                    if p[2] <= 0.0:
                        d["armed"] = d["landing"] = False
                elif d["armed"] and d["target_z"] is not None and not d["ctl"]:
                    p[2] = min(p[2] + CLIMB * period, d["target_z"])
                put(i)
                if k % every:
                    continue
                flags = (
                    (c.TEL_ARMED if d["armed"] else 0)
                    | c.TEL_FC_LINK
                    | c.TEL_STATE_FRESH
                    | (c.TEL_CONTROLLING if d["ctl"] else 0)
                )
                pt = (p[0], p[1], p[2])
                tel = c.Telemetry(
                    pt, (0.0,) * 3, (0.0,) * 3, d_hat[i], pt, 0.0, 0.0, 400.0, 50.0,
                    12.4, 0.01, 0.003, 0, d["mode"], flags, c.SupervisorState.TRACKING, 90,
                )  # fmt: skip
                bus.publish(keys.telemetry_key(TEAM, i), stampers[i].encode(tel))
            k += 1
            await asyncio.sleep(max(0.0, t0 + k * period - time.monotonic()))
        for sub in [*rings.values(), *counted]:
            sub.undeclare()
        bus.close()

    asyncio.run(main())


# --- the run ------------------------------------------------------------------------------------


class Rig:
    """The child processes of one station run."""

    def __init__(self, mission: Path, n: int, args: argparse.Namespace) -> None:
        ctx = mp.get_context("spawn")
        self.bus_port = _free_port()
        self.natnet_port = _free_port(socket.SOCK_DGRAM)
        self.endpoint = f"tcp/127.0.0.1:{self.bus_port}"
        self.pos = ctx.RawArray("d", 3 * n)
        self.sent = ctx.RawArray("q", SENT_SLOTS)
        self.stop_mocap = ctx.Event()
        self.station_conn, c1 = ctx.Pipe()
        self.fleet_conn, c2 = ctx.Pipe()
        self.sub_conn, c3 = ctx.Pipe()
        m = str(mission)
        relay = args.what_if == "relay-process"
        self.relay_port = _free_port() if relay else None
        self.station = ctx.Process(
            target=_station_child,
            args=(
                m, self.bus_port, self.natnet_port, args.rate, args.what_if, c1, self.relay_port,
            ),
        )  # fmt: skip
        self.fleet = ctx.Process(
            target=_fleet_child, args=(m, self.bus_port, args.telemetry_hz, self.pos, c2)
        )
        self.mocap = ctx.Process(
            target=_natnet_child,
            args=(self.natnet_port, args.rate, n, self.pos, self.sent, self.stop_mocap),
        )
        # first, middle and last body of each frame, or every body
        timed = list(range(1, n + 1)) if args.timed == "all" else sorted({1, (n + 1) // 2, n})
        self.sub = ctx.Process(
            target=_subscriber_child, args=(self.bus_port, timed, self.sent, c3, self.relay_port)
        )
        self.procs = [self.station, self.fleet, self.mocap, self.sub]
        self.relay = None
        self.relay_conn = None
        if relay:
            self.relay_conn, c4 = ctx.Pipe()
            self.relay = ctx.Process(
                target=_relay_child,
                args=(self.natnet_port, self.relay_port, self.bus_port, args.rate, c4),
            )
            self.relay_conn.send((n, args.relay_realtime))
            self.procs.append(self.relay)

    def start(self, timeout: float = 150.0) -> float:
        """Start every process; the station's mission acceptance time, s."""
        for p in self.procs:
            p.start()
        if not self.station_conn.poll(timeout):
            raise RuntimeError(f"the station did not come up in {timeout:.0f} s")
        ready = self.station_conn.recv()
        waits = [(self.fleet_conn, "fleet"), (self.sub_conn, "pose subscriber")]
        if self.relay_conn is not None:
            waits.append((self.relay_conn, "relay"))
        for conn, what in waits:
            if not conn.poll(30.0):
                raise RuntimeError(f"the {what} did not come up")
            conn.recv()
        return float(ready["accept_s"])

    def ask(self, conn, cmd, arg=None, timeout: float = 60.0):
        conn.send((cmd, arg) if conn is not self.sub_conn else cmd)
        if not conn.poll(timeout):
            raise RuntimeError(f"no answer to {cmd}")
        return conn.recv()

    def close(self) -> None:
        self.stop_mocap.set()
        conns = [
            (self.station_conn, ("stop", None)),
            (self.fleet_conn, ("stop", None)),
            (self.sub_conn, "stop"),
        ]
        if self.relay_conn is not None:
            conns.append((self.relay_conn, ("stop", None)))
        for conn, msg in conns:
            with contextlib.suppress(OSError, BrokenPipeError):
                conn.send(msg)
        for p in self.procs:
            p.join(10.0)
            if p.is_alive():
                p.terminate()
                p.join(5.0)


async def _preflight(gs, timeout: float = 60.0):
    end = time.monotonic() + timeout
    while True:
        rep = await gs.preflight()
        if rep.ok or time.monotonic() > end:
            return rep
        await asyncio.sleep(0.5)


async def _fly(gs, how: str, state: str) -> None:
    rep = await _preflight(gs)
    if not rep.ok:
        fails = [f"{i.drone} {i.name}: {i.detail}" for i in rep.failures()]
        raise RuntimeError(f"preflight does not pass: {fails[:5]}")
    await getattr(gs, how)(reason="bench")
    await gs.wait_for_state(state, timeout=90)


async def _round_trips(fn, count: int) -> np.ndarray:
    out = np.empty(count)
    for k in range(count):
        t0 = time.perf_counter()
        await fn()
        out[k] = time.perf_counter() - t0
    return out


async def _decisions(gs, gammas, count: int, blend: float, timeout: float) -> dict:
    """``count`` request_formation(apply=False) calls: round trips, the planner's elapsed_ms."""
    from groundstation.client import ApiError

    rtt, el, acc, refused = [], [], 0, []
    saved, gs.timeout = gs.timeout, timeout
    try:
        for _ in range(count):
            t0 = time.perf_counter()
            try:
                d = await gs.request_formation(gammas, blend=blend, apply=False)
            except ApiError as e:
                refused.append(str(e))
                continue
            rtt.append(time.perf_counter() - t0)
            el.append(d.elapsed_ms * 1e-3)
            acc += bool(d.accepted)
            if not d.accepted and len(refused) < 3:
                refused.append("; ".join(d.reasons[:2]))
    finally:
        gs.timeout = saved
    return {"rtt": np.array(rtt), "elapsed": np.array(el), "accepted": acc, "refused": refused}


def _cpu_window(rig: Rig) -> dict:
    return {
        "t": time.monotonic(),
        "station": _cpu_of(rig.station.pid),
        "relay": _cpu_of(rig.relay.pid)[0] if rig.relay is not None else 0.0,
        "others": {
            name: _cpu_of(p.pid)[0]
            for name, p in (("fleet", rig.fleet), ("mocap", rig.mocap), ("subscriber", rig.sub))
        },
        "me": time.process_time(),
        "machine": _machine_busy(),
        "load": os.getloadavg()[0],
    }


def _cpu_diff(a: dict, b: dict) -> dict:
    wall = b["t"] - a["t"]
    th = {k: (v - a["station"][1].get(k, 0.0)) / wall for k, v in b["station"][1].items()}
    busy = (b["machine"][0] - a["machine"][0]) / max(b["machine"][1] - a["machine"][1], 1.0)
    return {
        "wall": wall,
        "station": (b["station"][0] - a["station"][0]) / wall,
        "relay": (b["relay"] - a["relay"]) / wall,
        "threads": th,
        "others": {k: (v - a["others"][k]) / wall for k, v in b["others"].items()},
        "client": (b["me"] - a["me"]) / wall,
        "machine_busy": busy * os.cpu_count(),
        "load": (a["load"], b["load"]),
    }


async def _big_run(rig: Rig, n: int, args: argparse.Namespace, out: dict) -> None:
    from groundstation.client import connect

    async with connect(rig.endpoint, TEAM, timeout=10.0) as gs:
        t0 = time.monotonic()
        await _fly(gs, "takeoff", "PAUSED")
        out["fly_s"] = time.monotonic() - t0
        await asyncio.sleep(1.0)
        # window 1: CPU and pose latency, no API traffic
        rig.ask(
            rig.station_conn, "mark", (args.profile, args.profile_clock) if args.profile else None
        )
        rig.ask(rig.fleet_conn, "mark")
        rig.ask(rig.sub_conn, "mark")
        if rig.relay_conn is not None:
            rig.ask(rig.relay_conn, "mark")
        spy = None
        if args.py_spy:
            spy = subprocess.Popen(
                [args.py_spy_bin, "record", "--pid", str(rig.station.pid), "--duration",
                 str(max(1, int(args.seconds))), "--rate", "200", "--nonblocking", "--threads",
                 "--format", "raw", "--output", args.py_spy],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
        a = _cpu_window(rig)
        await asyncio.sleep(args.seconds)
        b = _cpu_window(rig)
        if spy is not None:
            spy.wait(30)
        out["cpu"] = _cpu_diff(a, b)
        out["station"] = rig.ask(rig.station_conn, "collect")
        out["fleet"] = rig.ask(rig.fleet_conn, "collect")
        out["poses"] = rig.ask(rig.sub_conn, "collect")
        if rig.relay_conn is not None:
            out["relay"] = rig.ask(rig.relay_conn, "collect")
        if args.compare:
            return
        # window 2: API round trips under the same load
        rig.ask(rig.station_conn, "mark")
        a = _cpu_window(rig)
        out["status_rtt"] = await _round_trips(gs.status, args.status_calls)
        out["drones_rtt"] = await _round_trips(gs.drones, args.drones_calls)
        b = _cpu_window(rig)
        out["api_cpu"] = _cpu_diff(a, b)
        out["api_station"] = rig.ask(rig.station_conn, "collect")
        # window 3: formation decisions on this mission
        if args.decisions > 0 and n > 1:
            st = await gs.status()
            gam = {i: tuple(0.98 * v for v in g) for i, g in st.gammas.items() if any(g)}
            rig.ask(rig.station_conn, "mark")
            a = _cpu_window(rig)
            out["decisions"] = await _decisions(gs, gam, args.decisions, 4.0, 120.0)
            b = _cpu_window(rig)
            out["decisions_cpu"] = _cpu_diff(a, b)
            out["decisions_station"] = rig.ask(rig.station_conn, "collect")


async def _small_run(rig: Rig, args: argparse.Namespace, out: dict) -> None:
    from groundstation.client import connect

    async with connect(rig.endpoint, TEAM, timeout=10.0) as gs:
        await _fly(gs, "start", "FLYING")
        gam = {2: (1.65, 0.95, 0.0), 3: (1.65, -0.95, 0.0)}
        rig.ask(rig.station_conn, "mark")
        out["decisions"] = await _decisions(gs, gam, args.small_decisions, 5.0, 10.0)
        out["station"] = rig.ask(rig.station_conn, "collect")
        out["state"] = (await gs.status()).state.value


def _run(mission: Path, n: int, args: argparse.Namespace, small: bool) -> dict:
    rig = Rig(mission, n, args)
    out: dict = {}
    try:
        out["accept_s"] = rig.start()
        coro = _small_run(rig, args, out) if small else _big_run(rig, n, args, out)
        asyncio.run(asyncio.wait_for(coro, 600))
    finally:
        rig.close()
    return out


def _compare(mission: Path, args: argparse.Namespace) -> list[dict]:
    """Window 1 for each ``--compare`` variant, ``--repeat`` rounds, the order alternating."""
    modes = [m.strip() for m in args.compare.split(",") if m.strip()]
    bad = [m for m in modes if m not in WHAT_IFS]
    if bad:
        raise SystemExit(f"--compare: unknown variants {bad}; choose from {', '.join(WHAT_IFS)}")
    out = []
    for r in range(args.repeat):
        for mode in modes if r % 2 == 0 else modes[::-1]:
            args.what_if = mode
            t0 = time.strftime("%H:%M:%S", time.gmtime())
            big = _run(mission, args.drones, args, small=False)
            cpu, stn, poses = big["cpu"], big["station"], big["poses"]
            e2e, src = poses["out_ns"] * 1e-6, poses["src"]
            path = big.get("relay", stn)  # the pose path's own process: relay or station
            lat = path["pose_latency"] * 1e3
            th = cpu["threads"]
            row = {
                "round": r,
                "mode": mode,
                "start_utc": t0,
                "cpu": 100 * (cpu["station"] + cpu["relay"]),
                "relay": 100 * cpu["relay"],
                "loop": 100 * th.get("python (asyncio loop)", 0.0),
                "tx": 100 * sum(v for k, v in th.items() if "tx" in k),
                "mocap": 100 * th.get("gs-mocap", 0.0),
                "in_p50": _pct(lat, 50),
                "in_p99": _pct(lat, 99),
                "e2e_p50": _pct(e2e, 50),
                "e2e_p90": _pct(e2e, 90),
                "e2e_under_1ms": 100 * float(np.mean(e2e < 1.0)) if len(e2e) else float("nan"),
                "e2e_p99": _pct(e2e, 99),
                "e2e_max": _pct(e2e, 100),
                "first_p99": _pct(e2e[src == 1], 99),
                "last_p99": _pct(e2e[src == args.drones], 99),
                "received": len(e2e),
                "expected": args.drones * stn["frames"],
                "stale": path["stale_skipped"],
                "lag_max": 1e3 * _pct(stn["loop_lag"], 100),
                "relay_wall_p50": 1e3 * _pct(path["frame_times"][:, 0], 50),
                "relay_wall_p99": 1e3 * _pct(path["frame_times"][:, 0], 99),
                "relay_cpu_p50": 1e3 * _pct(path["frame_times"][:, 1], 50),
                "relay_cpu_p99": 1e3 * _pct(path["frame_times"][:, 1], 99),
                "machine": cpu["machine_busy"],
                "load": cpu["load"][0],
            }
            out.append(row)
            print(
                f"[{t0}] {mode:<15} cpu {row['cpu']:.1f} % (loop {row['loop']:.1f}, tx "
                f"{row['tx']:.1f}), end to end p50/p99 {row['e2e_p50']:.3f}/"
                f"{row['e2e_p99']:.3f} ms, machine {row['machine']:.2f} cores",
                flush=True,
            )
    return out


def _compare_table(rows: list[dict]) -> None:
    cols = (
        ("mode", "mode", "{}"),
        ("round", "round", "{}"),
        ("UTC", "start_utc", "{}"),
        ("CPU %", "cpu", "{:.1f}"),
        ("loop %", "loop", "{:.1f}"),
        ("Zenoh tx %", "tx", "{:.1f}"),
        ("mocap %", "mocap", "{:.1f}"),
        ("relay process %", "relay", "{:.1f}"),
        ("in station p50/p99 ms", None, ""),
        ("end to end p50/p90/p99/max ms", None, ""),
        ("end to end < 1 ms", "e2e_under_1ms", "{:.0f} %"),
        ("first/last body p99 ms", None, ""),
        ("poses received/sent", None, ""),
        ("relay a frame, wall / CPU p50 (p99) ms", None, ""),
        ("stale skipped", "stale", "{}"),
        ("loop lag max ms", "lag_max", "{:.1f}"),
        ("machine busy (cores)", "machine", "{:.2f}"),
        ("load", "load", "{:.2f}"),
    )
    print("| " + " | ".join(c[0] for c in cols) + " |")
    print("|" + "---|" * len(cols))
    for r in rows:
        cells = []
        for name, key, fmt in cols:
            if key is not None:
                cells.append(fmt.format(r[key]))
            elif name.startswith("in station"):
                cells.append(f"{r['in_p50']:.3f} / {r['in_p99']:.3f}")
            elif name.startswith("end to end"):
                cells.append(
                    f"{r['e2e_p50']:.2f} / {r['e2e_p90']:.2f} / {r['e2e_p99']:.2f} / "
                    f"{r['e2e_max']:.1f}"
                )
            elif name.startswith("relay a frame"):
                cells.append(
                    f"{r['relay_wall_p50']:.2f} ({r['relay_wall_p99']:.2f}) / "
                    f"{r['relay_cpu_p50']:.2f} ({r['relay_cpu_p99']:.2f})"
                )
            elif name.startswith("first"):
                cells.append(f"{r['first_p99']:.3f} / {r['last_p99']:.3f}")
            else:
                cells.append(f"{r['received']} / {r['expected']}")
        print("| " + " | ".join(cells) + " |")


# --- per-operation costs -----------------------------------------------------------------------


def _per_call_us(fn, n: int = 2000, repeats: int = 5) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def _costs(n: int, rate: float) -> list[tuple[str, float, float]]:
    """(what, µs a call, calls a second at this load) for the pieces of the station's pose and
    setpoint paths, timed in this process on synthetic data (best of 5): the Python work per
    message without the loop, the GIL or the machine's other load. Zenoh puts go to a
    subscriber in a child process, paced as the station's frames."""
    import zenoh

    from groundstation.bus import codec as c
    from groundstation.bus import keys
    from groundstation.bus.session import AsyncBus, hub_config
    from groundstation.mocap import natnet
    from groundstation.mocap.health import BodyHealth, HealthConfig
    from groundstation.mocap.ingest import NatNetSource

    bodies = tuple(
        natnet.RigidBody(i + 1, (0.1 * i, 1.8, -0.2 * i), (0.0, 0.0, 0.0, 1.0), 2e-4, 1)
        for i in range(n)
    )
    frames = [natnet.encode_frame(natnet.FrameOfData(k, bodies), (4, 1)) for k in range(3000)]
    src = NatNetSource(port=0)  # feed() only: no socket
    it = iter(range(10**9))
    feed_us = _per_call_us(lambda: src.feed(frames[next(it) % 3000]), 200)
    per_frame = [src.feed(f) for f in frames]  # increasing frame numbers, as received
    hs = [BodyHealth(i, HealthConfig(rate_hz=rate, max_speed=5.0)) for i in range(n)]
    k = iter(range(10**9))

    def health() -> None:
        j = next(k)
        now = j / rate
        for h, smp in zip(hs, per_frame[j], strict=True):
            h.update(smp, now)

    health_us = _per_call_us(health, 500, 5) / n
    pose = c.Pose(per_frame[0][0].pos, per_frame[0][0].quat)
    stamper = c.Stamper(0)
    rows = [
        ("NatNet datagram → samples (feed), a frame", feed_us, rate),
        ("BodyHealth.update, a body", health_us, n * rate),
        ("Pose encode", _per_call_us(lambda: c.encode(pose, src=1, seq=1, stamp_ns=1)), n * rate),
        ("pose_key(team, id)", _per_call_us(lambda: keys.pose_key(TEAM, 17)), n * rate),
        (
            "Setpoint built and encoded",
            _per_call_us(
                lambda: stamper.encode(
                    c.Setpoint((1.0, 2.0, 1.8), (0.1, 0.0, 0.0), (0.0, 0.0, 0.1), 0.0, 12.0)
                )
            ),
            n * 50.0,
        ),
    ]
    port = _free_port()
    ctx = mp.get_context("spawn")
    ev = ctx.Event()
    sink = ctx.Process(target=_sink_child, args=(port, ev))

    async def puts() -> None:
        bus = AsyncBus.open(hub_config(port))
        sink.start()
        await asyncio.sleep(2.0)  # the subscriber has joined
        data = c.encode(pose, src=1, seq=1, stamp_ns=1)
        frames_n = int(2 * rate)
        for express in (True, False):
            pubs = [
                bus.session.declare_publisher(
                    keys.pose_key(TEAM, i + 1),
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.DATA,
                    express=express,
                )
                for i in range(n)
            ]
            c0, p0, w0 = time.thread_time(), time.process_time(), time.monotonic()
            for j in range(frames_n):
                for pub in pubs:
                    pub.put(data)
                await asyncio.sleep(max(0.0, w0 + (j + 1) / rate - time.monotonic()))
            us = (time.thread_time() - c0) / (frames_n * n) * 1e6
            share = 100 * (time.process_time() - p0) / (time.monotonic() - w0)
            rows.append(
                (
                    f"Zenoh put, express={express} (whole process {share:.1f} % of a core)",
                    us,
                    n * rate,
                )
            )
            for pub in pubs:
                pub.undeclare()
        bus.close()

    try:
        asyncio.run(puts())
    finally:
        ev.set()
        sink.join(10)
    return rows


def _sink_child(port: int, ev) -> None:
    import zenoh

    from groundstation.bus import keys
    from groundstation.bus.session import member_config

    s = zenoh.open(member_config(port).to_zenoh())
    sub = s.declare_subscriber(
        keys.team_wildcard(TEAM, keys.Kind.POSE), zenoh.handlers.RingChannel(1)
    )
    ev.wait()
    sub.undeclare()
    s.close()


# --- report -------------------------------------------------------------------------------------


def _ms(xs, q: float, scale: float = 1e3) -> str:
    return f"{scale * _pct(xs, q):.3f}"


def _report(big: dict, small: dict | None, meta: dict, args: argparse.Namespace) -> list[tuple]:
    rows: list[tuple[str, str, str]] = []
    cpu, stn, poses = big["cpu"], big["station"], big["poses"]
    w = cpu["wall"]
    n = args.drones
    rows.append(
        (
            f"station CPU, % of one core ({w:.1f} s window)",
            f"{100 * cpu['station']:.1f} %",
            "< 50 % (25 %)",
        )
    )
    for name, v in sorted(cpu["threads"].items(), key=lambda kv: -kv[1]):
        if v >= 0.003:
            rows.append((f"  thread {name}", f"{100 * v:.1f} %", ""))
    rows.append(
        (
            "NatNet frames in / datagrams / malformed",
            f"{stn['frames']} / {stn['packets']} / {stn['malformed']}",
            f"{args.rate * w:.0f} sent",
        )
    )
    rows.append(
        (
            "poses relayed / rejected / unmapped",
            f"{stn['relayed']} / {stn['rejected']} / {stn['unmapped']}",
            f"{n * args.rate:.0f}/s",
        )
    )
    relay = big.get("relay")
    if relay is not None:  # the relay process carries the pose path
        rows.append(("relay process CPU, % of one core", f"{100 * cpu['relay']:.1f} %", ""))
    lat = stn["pose_latency"] if relay is None else relay["pose_latency"]
    rows.append(
        (
            f"pose in→out inside {'station' if relay is None else 'relay'} p50/p99/max ms",
            f"{_ms(lat, 50)} / {_ms(lat, 99)} / {_ms(lat, 100)}",
            "p99 < 1 ms",
        )
    )
    if stn["rejected"] == 0 and len(lat) % n == 0 and len(lat):
        by_body = lat.reshape(-1, n)  # every frame relays its n bodies in order
        rows.append(
            (
                "  first / last body of a frame, p50 (p99) ms",
                f"{_ms(by_body[:, 0], 50)} ({_ms(by_body[:, 0], 99)}) / "
                f"{_ms(by_body[:, -1], 50)} ({_ms(by_body[:, -1], 99)})",
                "",
            )
        )
    tot, outp, src = poses["total_ns"], poses["out_ns"], poses["src"]
    timed = sorted(set(src.tolist()))
    rows.append(
        (
            "NatNet sent → bus pose received p50/p99/max ms",
            f"{_ms(tot, 50, 1e-6)} / {_ms(tot, 99, 1e-6)} / {_ms(tot, 100, 1e-6)}",
            f"drones {', '.join(map(str, timed))}",
        )
    )
    for i in timed if len(timed) <= 3 else (timed[0], timed[len(timed) // 2], timed[-1]):
        x = tot[src == i]
        rows.append(
            (
                f"  drone {i}: p50/p99 ms, poses/s",
                f"{_ms(x, 50, 1e-6)} / {_ms(x, 99, 1e-6)}, {len(x) / w:.1f}",
                "",
            )
        )
    rows.append(
        (
            "pose end to end: station rx → subscriber p50/p99/max ms",
            f"{_ms(outp, 50, 1e-6)} / {_ms(outp, 99, 1e-6)} / {_ms(outp, 100, 1e-6)}",
            f"{len(timed)} drones timed",
        )
    )
    if len(timed) > 1:
        first, last = outp[src == timed[0]], outp[src == timed[-1]]
        rows.append(
            (
                f"  drone {timed[0]} / drone {timed[-1]} (first / last of a frame) p99 ms",
                f"{_ms(first, 99, 1e-6)} / {_ms(last, 99, 1e-6)}",
                "",
            )
        )
    rows.append(
        (
            "stale frames skipped / socket drains",
            f"{stn['stale_skipped']} / {stn['drains']}",
            "",
        )
    )
    lag = stn["loop_lag"]
    rows.append(
        (
            "station loop lag (2 ms sleeper) p99 / max ms",
            f"{_ms(lag, 99)} / {_ms(lag, 100)}",
            "window 1",
        )
    )
    sp = big["fleet"]["setpoints"]
    rows.append(
        (
            "setpoint ticks / skipped / latest ms",
            f"{stn['sp_ticks']} / {stn['sp_skipped']} / {1e3 * stn['setpoint_late_max']:.2f}",
            f"{50 * w:.0f} due",
        )
    )
    rows.append(
        (
            "  setpoints received, drones " + " and ".join(map(str, sorted(sp))),
            " / ".join(f"{sp[i] / w:.1f}" for i in sorted(sp)) + " Hz",
            "",
        )
    )
    for name, key in (("status()", "status_rtt"), ("drones()", "drones_rtt")):
        x = big[key]
        rows.append(
            (
                f"API {name} round trip p50/p99/max ms",
                f"{_ms(x, 50)} / {_ms(x, 99)} / {_ms(x, 100)}",
                f"p99 < 5 ms (n={len(x)})",
            )
        )
    at = big["api_station"]["api_time"]
    k = len(big["status_rtt"])
    if len(at) == k + len(big["drones_rtt"]):
        for name, x in (("status", at[:k]), ("drones", at[k:])):
            rows.append(
                (
                    f"  of which answering {name} in the station p50/p99 ms",
                    f"{_ms(x, 50)} / {_ms(x, 99)}",
                    "",
                )
            )
    rows.append(
        (
            "  CPU during the API calls: station / client",
            f"{100 * big['api_cpu']['station']:.1f} / {100 * big['api_cpu']['client']:.1f} %",
            "",
        )
    )
    for label, d, goal in (
        (f"{n} drones", big.get("decisions"), "< 5 ms"),
        ("3 drones", None if small is None else small.get("decisions"), "< 5 ms"),
    ):
        if not d:
            continue
        k = len(d["rtt"])
        rows.append(
            (
                f"formation decision, {label}: elapsed p50/p99 ms",
                f"{_ms(d['elapsed'], 50)} / {_ms(d['elapsed'], 99)}",
                f"{goal} ({d['accepted']}/{k} accepted)",
            )
        )
        rows.append(
            (
                f"  round trip p50/p99/max ms ({label})",
                f"{_ms(d['rtt'], 50)} / {_ms(d['rtt'], 99)} / {_ms(d['rtt'], 100)}",
                "",
            )
        )
    if big.get("decisions_station"):
        ds = big["decisions_station"]
        rows.append(
            (
                f"  setpoint ticks skipped during the {n}-drone decisions",
                f"{ds['sp_skipped']} (latest {1e3 * ds['setpoint_late_max']:.1f} ms)",
                f"of {ds['sp_ticks'] + ds['sp_skipped']}",
            )
        )
        rows.append(
            (
                f"  station loop lag during the {n}-drone decisions p99 / max ms",
                f"{_ms(ds['loop_lag'], 99)} / {_ms(ds['loop_lag'], 100)}",
                f"window {big['decisions_cpu']['wall']:.1f} s",
            )
        )
        rows.append(
            (
                "  poses relayed in that window / expected",
                f"{ds['relayed']} / {n * args.rate * big['decisions_cpu']['wall']:.0f}",
                "",
            )
        )
    for label, key in (
        ("window 1", "station"),
        ("API calls", "api_station"),
        (f"{n}-drone decisions", "decisions_station"),
    ):
        kinds = (big.get(key) or {}).get("event_kinds")
        if kinds is not None:
            text = ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())) or "none"
            rows.append((f"station events during the {label}", text, ""))
    rows.append((f"mission accepted by the station ({n} drones)", f"{big['accept_s']:.2f} s", ""))
    o = cpu["others"]
    rows.append(
        (
            "bench's own CPU: fleet / mocap / pose sub / client",
            f"{100 * o['fleet']:.0f} / {100 * o['mocap']:.0f} / {100 * o['subscriber']:.0f}"
            f" / {100 * cpu['client']:.0f} %",
            "",
        )
    )
    rows.append(
        (
            "machine busy during the window (all processes)",
            f"{cpu['machine_busy']:.2f} of {os.cpu_count()} cores",
            f"load {cpu['load'][0]:.2f}→{cpu['load'][1]:.2f}",
        )
    )
    return rows


def _spy_summary(path: Path, top: int = 22) -> None:
    """Self and inclusive shares of the station's samples by function, from py-spy's raw
    (collapsed) stacks: ``thread;frame;frame... count`` per line."""
    if not path.exists():
        print(f"py-spy wrote nothing to {path} (is py-spy installed? --py-spy-bin)")
        return
    self_n: dict[str, int] = {}
    incl: dict[str, int] = {}
    threads: dict[str, int] = {}
    total = 0
    for line in path.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or not n.isdigit():
            continue
        k = int(n)
        frames = stack.split(";")
        total += k
        threads[frames[0]] = threads.get(frames[0], 0) + k
        leaf = frames[-1]
        self_n[leaf] = self_n.get(leaf, 0) + k
        for f in set(frames[1:]):
            incl[f] = incl.get(f, 0) + k
    print(f"py-spy: {total} samples of the station's running threads → {path}")
    for name, k in sorted(threads.items(), key=lambda kv: -kv[1]):
        print(f"  {100 * k / total:5.1f} %  {name}")
    print("  self (leaf) share, top functions:")
    for name, k in sorted(self_n.items(), key=lambda kv: -kv[1])[:top]:
        print(f"  {100 * k / total:5.1f} %  {name}")
    print("  inclusive share, top functions:")
    for name, k in sorted(incl.items(), key=lambda kv: -kv[1])[:top]:
        print(f"  {100 * k / total:5.1f} %  {name}")


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--drones", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=20.0, help="CPU/latency window, s")
    ap.add_argument("--rate", type=float, default=120.0, help="mocap frame rate, Hz")
    ap.add_argument("--telemetry-hz", type=float, default=20.0)
    ap.add_argument("--status-calls", type=int, default=500)
    ap.add_argument("--drones-calls", type=int, default=200)
    ap.add_argument("--decisions", type=int, default=30, help="formation requests, big mission")
    ap.add_argument("--small-decisions", type=int, default=50, help="… on the 3-drone mission")
    ap.add_argument("--no-small", action="store_true", help="skip the 3-drone run")
    ap.add_argument("--no-validate", action="store_true", help="skip `groundstation validate`")
    ap.add_argument("--profile", metavar="PATH", help="cProfile the station's loop in window 1")
    ap.add_argument(
        "--profile-clock",
        choices=("cpu", "wall"),
        default="wall",
        help="cProfile's timer: wall time (default) or the loop thread's CPU time (a syscall "
        "per call event: the station then runs ~3x slower and falls behind)",
    )
    ap.add_argument(
        "--py-spy",
        metavar="PATH",
        help="py-spy record the station in window 1 (collapsed stacks to PATH, summary printed)",
    )
    ap.add_argument("--py-spy-bin", default=shutil.which("py-spy") or "py-spy")
    ap.add_argument("--json", metavar="PATH", help="write every figure and sample here")
    ap.add_argument("--keep", action="store_true", help="keep the temp dir with the mission")
    ap.add_argument(
        "--no-costs", action="store_true", help="skip the per-operation cost table (~10 s)"
    )
    ap.add_argument(
        "--what-if",
        choices=WHAT_IFS,
        default="none",
        help="a variant of the station process (WHAT_IFS in the source): express = poses and "
        "setpoints as express puts (as before), switch = a 0.5 ms GIL switch interval, "
        "batched-all = the JSON streams batched too",
    )
    ap.add_argument(
        "--timed",
        choices=("ends", "all"),
        default="ends",
        help="drones whose poses the subscriber times: the first, middle and last body of a "
        "frame, or all of them",
    )
    ap.add_argument(
        "--compare",
        metavar="A,B,...",
        help="only window 1 (pose path and CPU, every drone timed), for each of these "
        "--what-if variants in turn, --repeat times (alternating); a table at the end",
    )
    ap.add_argument("--repeat", type=int, default=2, help="rounds of --compare")
    ap.add_argument(
        "--relay-realtime",
        type=int,
        default=0,
        metavar="PRIO",
        help="relay-process: run the relay under SCHED_FIFO at PRIO (needs root/CAP_SYS_NICE)",
    )
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    t_start = time.monotonic()
    import groundstation

    git = ["git", "-C", str(ROOT)]
    commit = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    if commit.returncode != 0:
        commit = f"(not a git checkout: {ROOT})"
    else:
        dirty = subprocess.run(
            [*git, "status", "--porcelain", "--", "groundstation"], capture_output=True, text=True
        ).stdout.strip()
        commit = commit.stdout.strip() + (" + uncommitted changes in groundstation/" * bool(dirty))
    if Path(groundstation.__file__).resolve().parents[1] != ROOT:
        raise SystemExit(f"groundstation is imported from {groundstation.__file__}, not {ROOT}")
    probe0 = speed_probe()
    meta = {
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "commit": commit,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
        "load_start": os.getloadavg(),
        "probe_start_ms": probe0,
    }
    print(
        f"{meta['date']}, commit {commit}, {meta['machine']}, load "
        f"{meta['load_start'][0]:.2f}, speed probe {probe0:.2f} ms"
    )
    tmp = Path(tempfile.mkdtemp(prefix="bench_station_"))
    mission = tmp / f"ring{args.drones}.yaml"
    mission.write_text(ring_mission(args.drones))
    if not args.no_validate:
        t0 = time.monotonic()
        r = subprocess.run(
            [sys.executable, "-m", "groundstation.cli", "validate", str(mission)],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        meta["validate_s"] = time.monotonic() - t0
        first = r.stdout.splitlines()[0] if r.stdout else r.stderr[-500:]
        print(f"groundstation validate {mission.name}: {first} ({meta['validate_s']:.1f} s)")
        if r.returncode != 0:
            raise SystemExit(r.stdout[-3000:] + r.stderr[-3000:])
    if args.compare:
        args.timed = "all"
        rows = _compare(mission, args)
        meta["probe_end_ms"] = speed_probe()
        meta["load_end"] = os.getloadavg()
        print(
            f"--compare: {args.drones} drones, NatNet {args.rate:.0f} Hz, {args.seconds:.0f} s "
            f"windows; speed probe {probe0:.2f} → {meta['probe_end_ms']:.2f} ms"
        )
        _compare_table(rows)
        if args.json:
            Path(args.json).write_text(json.dumps(_jsonable({"meta": meta, "compare": rows})))
        if not args.keep:
            mission.unlink()
            tmp.rmdir()
        return
    big = _run(mission, args.drones, args, small=False)
    small = None if args.no_small else _run(SMALL_MISSION, 3, args, small=True)
    meta["probe_end_ms"] = speed_probe()
    meta["load_end"] = os.getloadavg()
    meta["run_s"] = time.monotonic() - t_start
    rows = _report(big, small, meta, args)
    print(
        f"station with {args.drones} drones: NatNet {args.rate:.0f} Hz, telemetry "
        f"{args.telemetry_hz:.0f} Hz, setpoints 50 Hz, what-if {args.what_if} (team PAUSED "
        f"after take-off; 3-drone run "
        f"{'skipped' if small is None else small.get('state', '?')}); speed probe "
        f"{probe0:.2f} → {meta['probe_end_ms']:.2f} ms, load {meta['load_start'][0]:.2f} → "
        f"{meta['load_end'][0]:.2f}, run {meta['run_s']:.0f} s"
    )
    width = max(len(r[0]) for r in rows)
    for name, val, goal in rows:
        print(f"{name:<{width}}  {val:>26}  {goal}")
    for d in (big.get("decisions"), small and small.get("decisions")):
        if d and d["refused"]:
            print("decision refusals (first):", d["refused"][:3])
    if not args.no_costs:
        costs = _costs(args.drones, args.rate)
        meta["costs"] = costs
        print(f"per-operation costs, this process ({args.drones} bodies at {args.rate:.0f} Hz)")
        print(f"{'what':<62} {'µs a call':>10} {'% of a core':>12}")
        for what, us, per_s in costs:
            print(f"{what:<62} {us:>10.2f} {us * per_s * 1e-4:>11.1f}%")
    if args.profile:
        import pstats

        print(
            f"cProfile ({args.profile_clock} time) of the station's loop thread (window 1) → "
            f"{args.profile}"
        )
        pstats.Stats(args.profile).sort_stats("tottime").print_stats(25)
    if args.py_spy:
        _spy_summary(Path(args.py_spy))
    if args.json:
        Path(args.json).write_text(
            json.dumps(_jsonable({"meta": meta, "big": big, "small": small}), indent=1)
        )
    if not args.keep:
        mission.unlink()
        tmp.rmdir()
    else:
        print(f"mission kept in {mission}")


if __name__ == "__main__":
    main()
