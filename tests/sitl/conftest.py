"""Fixtures: a SITL served over real UDP on 127.0.0.1 from a background thread, and a client."""

from __future__ import annotations

import asyncio
import random
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from groundstation.sitl.build import build_sim
from groundstation.sitl.codec import Decoder, Encoder, mavlink
from groundstation.sitl.runner import LinkConfig, SitlRunner
from groundstation.sitl.sim import SitlSim

M = mavlink


def free_base_port(vehicles: int, stride: int = 10) -> int:
    """A base port whose 2 ports per vehicle are all free on 127.0.0.1."""
    for _ in range(200):
        base = random.randrange(20000, 60000 - stride * vehicles, 2)
        socks = []
        try:
            for i in range(vehicles):
                for off in (0, 1):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + stride * i + off))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP ports")


class SitlThread:
    """A :class:`SitlRunner` on its own event loop in a daemon thread."""

    def __init__(self, sim: SitlSim, speed: float = 1.0) -> None:
        self.sim = sim
        self.links = LinkConfig(base_port=free_base_port(sim.n))
        self.runner: SitlRunner | None = None
        self.speed = speed
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._main, daemon=True)
        self.error: BaseException | None = None

    def _main(self) -> None:
        async def go() -> None:
            self.runner = SitlRunner(self.sim, self.links, speed=self.speed)
            await self.runner.open()
            self._loop = asyncio.get_running_loop()
            self._ready.set()
            try:
                await self.runner.run()
            finally:
                self.runner.close()

        try:
            asyncio.run(go())
        except BaseException as e:  # surfaced by stop()
            self.error = e
            self._ready.set()

    def start(self) -> SitlThread:
        self._thread.start()
        assert self._ready.wait(10), "SITL did not start"
        if self.error:
            raise self.error
        return self

    def stop(self) -> None:
        if self.runner is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self.runner.stop)
        self._thread.join(5)
        assert not self._thread.is_alive(), "SITL did not stop"
        if self.error:
            raise self.error

    def call(self, fn: Callable[[], object]) -> object:
        """Run ``fn`` on the SITL's loop (between control periods) and return its result."""
        fut = asyncio.run_coroutine_threadsafe(_as_coro(fn), self._loop)
        return fut.result(5)

    def port(self, vehicle: int = 0, link: int = 0) -> int:
        return self.links.port(vehicle, link)


async def _as_coro(fn: Callable[[], object]) -> object:
    return fn()


class Client:
    """A blocking MAVLink 2 client over UDP (a GCS with system id ``sysid``)."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.addr = ("127.0.0.1", port)
        self.enc = Encoder(sysid, compid)
        self.dec = Decoder()
        self.inbox: list = []
        self.auto_heartbeat = True
        self._last_hb = 0.0

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> None:
        self.sock.sendto(self.enc.encode(msg), self.addr)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        self._last_hb = time.monotonic()
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def pump(self, duration: float = 0.0) -> list:
        """Receive for ``duration`` s (at least one poll); return and keep what arrived."""
        end = time.monotonic() + duration
        got = []
        while True:
            if self.auto_heartbeat and time.monotonic() - self._last_hb > 0.5:
                self.heartbeat()
            try:
                data, _ = self.sock.recvfrom(65536)
                got += self.dec.feed(data)
            except (TimeoutError, BlockingIOError):
                pass
            if time.monotonic() >= end:
                break
        self.inbox += got
        return got

    def wait(self, mtype: str, timeout: float = 3.0, cond: Callable | None = None):
        """The first message of type ``mtype`` (in the inbox or arriving) satisfying ``cond``."""
        end = time.monotonic() + timeout
        while True:
            for i, m in enumerate(self.inbox):
                if m.get_type() == mtype and (cond is None or cond(m)):
                    del self.inbox[: i + 1]
                    return m
            self.inbox = [m for m in self.inbox if m.get_type() != mtype]
            if time.monotonic() > end:
                raise TimeoutError(f"no {mtype} within {timeout} s")
            self.pump(0.02)

    def command(self, cmd: int, *params: float, target: int = 1, timeout: float = 1.5):
        """COMMAND_LONG; returns the COMMAND_ACK."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.inbox = [m for m in self.inbox if m.get_type() != "COMMAND_ACK"]
        for attempt in range(3):  # like a GCS: resend with the confirmation field counting up
            self.send(M.MAVLink_command_long_message(target, 1, cmd, attempt, *p))
            try:
                return self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd)
            except TimeoutError:
                if attempt == 2:
                    raise
        raise AssertionError("unreachable")

    def set_interval(self, msgid: int, hz: float, target: int = 1) -> int:
        ack = self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz, target=target)
        return ack.result

    def latest(self, mtype: str, timeout: float = 2.0):
        """The newest message of a type after pumping briefly."""
        self.pump(0.05)
        found = [m for m in self.inbox if m.get_type() == mtype]
        if found:
            self.inbox = [m for m in self.inbox if m.get_type() != mtype]
            return found[-1]
        return self.wait(mtype, timeout)


@pytest.fixture
def sitl_factory() -> Iterator[Callable[..., SitlThread]]:
    started: list[SitlThread] = []

    def make(speed: float = 1.0, **kw) -> SitlThread:
        kw.setdefault("drones", 1)
        kw.setdefault("mocap_direct", True)
        s = SitlThread(build_sim(**kw), speed=speed).start()
        started.append(s)
        return s

    yield make
    for s in started:
        s.stop()


@pytest.fixture
def client_factory() -> Iterator[Callable[..., Client]]:
    clients: list[Client] = []

    def make(port: int, **kw) -> Client:
        c = Client(port, **kw)
        clients.append(c)
        c.heartbeat()
        return c

    yield make
    for c in clients:
        c.close()


def fly_to(client: Client, alt: float = 1.0, target: int = 1) -> None:
    """GUIDED, arm, take off to ``alt`` m and wait until there."""
    client.pump(0.3)  # let external navigation converge
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 4, target=target).result == 0
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=target).result == 0
    assert client.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt, target=target).result == 0
    client.set_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20, target=target)
    client.wait("LOCAL_POSITION_NED", 15, lambda m: -m.z > alt - 0.05)
