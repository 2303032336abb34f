"""End-to-end fixtures: the real processes (``groundstation sitl``, ``groundstation companion``)
over real loopback sockets, with the test as the bus hub, and bounded clean-up.

Every process is started in its own session (process group) with its output in a log file under
the test's tmp dir; the fixture always stops them (SIGINT, then SIGKILL after a grace period),
whatever the test did. Ports: one free TCP port for the Zenoh hub and a block of free UDP ports for
the SITL's MAVLink links, probed by binding.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from groundstation.bus import codec as c
from groundstation.bus import keys
from groundstation.bus.session import AsyncBus
from groundstation.companion.harness import FlightHarness
from groundstation.sitl.publish import Truth, decode_truth, truth_key
from tests.sitl.conftest import free_base_port

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = Path(__file__).resolve().parent / "missions"
EXE = str(Path(sys.executable).parent / "groundstation")


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path

    def alive(self) -> bool:
        return self.popen.poll() is None

    def tail(self, n: int = 30) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def stop(self, grace: float = 5.0) -> int | None:
        """SIGINT the process group, then SIGKILL it after ``grace`` s."""
        p = self.popen
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGINT)
            try:
                p.wait(grace)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        return p.returncode

    def kill(self) -> None:
        """SIGKILL, no clean-up in the process (a crash)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, signal.SIGKILL)
        self.popen.wait(5)


class Procs:
    def __init__(self, logdir: Path) -> None:
        self.logdir = logdir
        self.procs: list[Proc] = []

    def start(self, name: str, *args: str) -> Proc:
        log = self.logdir / f"{name}.log"
        fh = open(log, "ab")  # noqa: SIM115 - closed with the process
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen(
            [EXE, *args],
            cwd=ROOT,
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=env,
        )
        fh.close()
        proc = Proc(name, p, log)
        self.procs.append(proc)
        return proc

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            p.stop()

    def report(self) -> str:
        return "\n".join(f"--- {p.name} (rc {p.popen.poll()}):\n{p.tail()}" for p in self.procs)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    if call.when == "call":
        item.stash[_CALL_FAILED] = outcome.get_result().failed


_CALL_FAILED = pytest.StashKey[bool]()


@pytest.fixture
def procs(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Procs]:
    """The test's processes, stopped at its end; when the test failed, each one's closing log
    lines are printed (shown with the failure as the teardown's output)."""
    ps = Procs(tmp_path)
    try:
        yield ps
    finally:
        ps.stop_all()
        if request.node.stash.get(_CALL_FAILED, False):
            print(ps.report())


@dataclass
class Ports:
    bus: int
    mav_base: int

    @property
    def hub(self) -> str:
        return f"tcp/127.0.0.1:{self.bus}"

    def companion_port(self, drone: int) -> int:
        return self.mav_base + 10 * (drone - 1) + 1


@pytest.fixture
def ports() -> Ports:
    return Ports(free_tcp_port(), free_base_port(3))


def start_sitl(procs: Procs, ports: Ports, mission: Path, team: str, *extra: str) -> Proc:
    return procs.start(
        "sitl", "sitl", str(mission), "--base-port", str(ports.mav_base),
        "--bus-connect", ports.hub, "--team", team, *extra,
    )  # fmt: skip


def start_companion(
    procs: Procs, ports: Ports, drone: int, team: str, mission: Path | None, *extra: str
) -> Proc:
    more = ("--mission", str(mission)) if mission is not None else ()
    return procs.start(
        f"companion{drone}", "companion", "--id", str(drone),
        "--fc", f"udpout:127.0.0.1:{ports.companion_port(drone)}",
        "--bus-connect", ports.hub, "--team", team, *more, *extra,
    )  # fmt: skip


@dataclass
class Record:
    """What the test (as the hub) saw on the bus, stamped with the wall clock (ns)."""

    truth: list[tuple[int, Truth]] = field(default_factory=list)
    setpoints: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(wall ns, (n, 3) positions published)"""
    observer: dict[int, list[tuple[int, np.ndarray]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    """drone → (sender stamp ns, D̂)"""
    poses: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    plan_t: list[float] = field(default_factory=list)
    """mission time of each published setpoint"""


class Station(FlightHarness):
    """The harness plus recording of truth, setpoints and observer estimates."""

    def __init__(self, bus: AsyncBus, team: str, ids) -> None:
        super().__init__(bus, team, ids)
        self.rec = Record()
        bus.subscribe_callback(truth_key(team), self._on_truth)
        bus.subscribe_callback(keys.team_wildcard(team, keys.Kind.OBSERVER), self._on_obs)
        bus.subscribe_callback(keys.team_wildcard(team, keys.Kind.POSE), self._on_pose)

    def _on_truth(self, key: str, data: bytes) -> None:
        with contextlib.suppress(ValueError):
            t = decode_truth(data)
            self.rec.truth.append((t.stamp_ns, t))

    def _on_obs(self, key: str, data: bytes) -> None:
        try:
            h, body = c.decode(data, c.Observer)
            drone = keys.parse_drone_key(key).drone
        except (c.CodecError, keys.BusKeyError):
            return
        self.rec.observer[drone].append((h.stamp_ns, np.array(body.force)))

    def _on_pose(self, key: str, data: bytes) -> None:
        with contextlib.suppress(keys.BusKeyError):
            self.rec.poses[keys.parse_drone_key(key).drone] += 1

    def publish_reference(self, ref, t: float) -> None:
        super().publish_reference(ref, t)
        self.rec.setpoints.append((time.time_ns(), np.array(ref.pos, dtype=float)))
        self.rec.plan_t.append(t)

    def ready(self, drone: int) -> bool:
        tel = self.latest(drone)
        return (
            tel is not None
            and bool(tel.flags & c.TEL_FC_LINK)
            and bool(tel.flags & c.TEL_STATE_FRESH)
        )

    async def wait_ready(self, timeout: float) -> bool:
        return await self.wait_for(lambda: all(self.ready(i) for i in self.ids), timeout)

    def z(self, drone: int) -> float:
        tel = self.latest(drone)
        return float("nan") if tel is None else float(tel.pos[2])

    def truth_pos(self, drone: int) -> np.ndarray | None:
        if not self.rec.truth:
            return None
        for row in self.rec.truth[-1][1].rows:
            if row.drone == drone:
                return np.array(row.pos)
        return None


def run_async(coro, timeout: float):
    return asyncio.run(asyncio.wait_for(coro, timeout))
