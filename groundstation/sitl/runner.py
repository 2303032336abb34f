"""The SITL's I/O: UDP endpoints per vehicle and link, and the real-time pacing loop.

Vehicle i (1-based) serves link 0 (ground control) on ``base_port + stride·(i−1)`` and link 1
(companion) one port above, on 127.0.0.1 unless told otherwise. Like ArduPilot's ``udpin`` ports
each endpoint answers whoever sends to it: every peer heard from in the last ``PEER_TIMEOUT`` s
receives that link's traffic. Datagrams are decoded one by one; bad ones are counted on the
vehicle's flight controller.

The peer table cannot be starved: an address becomes a peer only by sending a datagram that
authenticates it (a decodable message of a known type; with signing, a correctly signed one), and
only that refreshes it. A newcomer takes a free slot of the ``MAX_PEERS``, or the slot of the peer
silent longest if that one has been silent ``PEER_SILENT`` s; otherwise it is refused. Refusals
are counted per endpoint (``peers_refused``: ``invalid`` datagrams from addresses that are not
peers, ``full`` table) and in the flight controller's ``peers_refused``. Garbage is decoded and
counted as before, but it never displaces a peer, and nothing is sent to its sender. A refused
newcomer's authentic messages are still handled (as every datagram's were); it is only not
answered until it finds a slot.

Signing (``signing_keys``, or :meth:`SitlRunner.set_signing`; ``groundstation sitl
--signing-keys DIR``): each vehicle with a key verifies every frame on all its links as ArduPilot
does once a key is set, with one :class:`~groundstation.secure.signing.Verifier` per vehicle
(streams shared by its links), and signs everything it sends (link id = link index). Refused
frames never reach the flight controller; they are counted by reason in the verifier's stats and
in total in the flight controller's ``unauthenticated`` (SYS_STATUS errors_count4).

:class:`SitlRunner` paces :meth:`SitlSim.step` to the monotonic clock (times ``speed``) against
absolute deadlines, so timing errors do not accumulate; when it falls more than ``max_lag`` behind
it drops the backlog and counts an overrun. With a lockstep barrier
(:class:`~groundstation.sitl.lockstep.Barrier`) it instead publishes the simulated time after every
flight-controller tick and runs the next period only when the participants have answered (never
faster than ``speed``; when they are slower, simulated time runs slower: no period is dropped).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from groundstation.bus.udp import roomy_receive_buffer
from groundstation.sitl.codec import Decoder, Encoder
from groundstation.sitl.fc import Outgoing
from groundstation.sitl.lockstep import DEFAULT_TIMEOUT, Barrier
from groundstation.sitl.sim import SitlSim

if TYPE_CHECKING:
    from groundstation.secure.signing import Verifier

PEER_TIMEOUT = 30.0
"""s: a peer silent this long receives nothing more (and leaves the table)."""
PEER_SILENT = 10.0
"""s: a peer silent this long gives its slot to a newcomer when the table is full."""
MAX_PEERS = 8
MAX_BURST = 8
"""Control periods run back to back before the loop yields to I/O."""
COMPANION_LINK = 1
MSG_LOCAL_POSITION_NED = 32
MSG_SET_ATTITUDE_TARGET = 82
MSG_VISION_POSITION_ESTIMATE = 102
FED_WITHIN = 1.0
"""Simulated s: a vehicle that received vision this recently is on external navigation..."""
FED_AFTER = 1.0
"""... once the stream has run this long without a gap (the pose path is being set up before:
a companion that has no flight-controller time yet drops the first poses as from the future)."""


@dataclass
class LinkConfig:
    host: str = "127.0.0.1"
    base_port: int = 14550
    stride: int = 10
    offsets: tuple[int, ...] = (0, 1)
    """Port offsets of the links: 0 ground control, 1 companion."""

    def port(self, vehicle: int, link: int) -> int:
        """UDP port of link ``link`` of vehicle ``vehicle`` (0-based)."""
        return self.base_port + self.stride * vehicle + self.offsets[link]


class Endpoint(asyncio.DatagramProtocol):
    """One MAVLink link of one vehicle over UDP."""

    def __init__(self, runner: SitlRunner, vehicle: int, link: int) -> None:
        self.runner = runner
        self.vehicle = vehicle
        self.link = link
        signing = runner.signing[vehicle]
        self.decoder = Decoder(signing)
        self.encoder = Encoder(runner.sim.fcs[vehicle].sysid, signing=signing, link_id=link)
        self.transport: asyncio.DatagramTransport | None = None
        self.peers: dict[tuple, float] = {}
        """Address → when it last sent an authenticating datagram (monotonic s)."""
        self.peers_refused: Counter[str] = Counter()
        """Datagrams from non-peers not admitted: ``invalid`` (nothing authentic), ``full``."""
        self.rx_datagrams = 0
        self.tx_frames = 0
        self.encode_errors = 0

    def set_signing(self, signing: Verifier | None) -> None:
        """Verify and sign with ``signing`` from now on (None: neither); peers must then
        authenticate again."""
        self.decoder.verifier = signing
        self.encoder.set_signing(signing, self.link)
        self.peers.clear()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        sock = transport.get_extra_info("socket")
        if sock is not None:
            roomy_receive_buffer(sock)

    def _admit(self, addr: tuple, now: float) -> bool:
        """A newcomer that authenticated: a free slot, or the slot of a long-silent peer."""
        peers = self.peers
        if len(peers) >= MAX_PEERS:
            oldest = min(peers, key=peers.__getitem__)
            if now - peers[oldest] < PEER_SILENT:
                self.peers_refused["full"] += 1
                self.runner.sim.fcs[self.vehicle].counters.peers_refused += 1
                return False
            del peers[oldest]
        peers[addr] = now
        return True

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.rx_datagrams += 1
        now = time.monotonic()
        fc = self.runner.sim.fcs[self.vehicle]
        dec = self.decoder
        st = dec.stats
        bad0, tr0, un0 = st.bad, st.truncated, st.unauthenticated
        msgs = dec.feed(data)
        fc.counters.bad_frames += st.bad - bad0
        fc.counters.truncated += st.truncated - tr0
        fc.counters.unauthenticated += st.unauthenticated - un0
        if dec.authentic:
            if addr in self.peers:
                self.peers[addr] = now
            else:
                self._admit(addr, now)
        elif addr not in self.peers:
            self.peers_refused["invalid"] += 1
            fc.counters.peers_refused += 1
        for msg in msgs:
            if msg.get_srcSystem() == fc.sysid and msg.get_srcComponent() == fc.compid:
                continue  # our own echo
            try:
                out = self.runner.sim.handle(self.vehicle, self.link, msg)
            except Exception:  # never let one message take the vehicle down
                fc.counters.refused += 1
                continue
            self.runner.dispatch(self.vehicle, out)
            if self.runner.barrier is not None:
                mid = msg.get_msgId()
                if mid == MSG_SET_ATTITUDE_TARGET:
                    self.runner.got_target(self.vehicle, msg.time_boot_ms)
                elif mid == MSG_VISION_POSITION_ESTIMATE:
                    self.runner.got_vision(self.vehicle, fc.vision_meas)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable
        pass

    def send(self, o: Outgoing) -> None:
        if self.transport is None or not self.peers:
            return
        try:
            data = self.encoder.encode(o.msg)
        except Exception:  # a message we built badly must not stop the vehicle
            self.encode_errors += 1
            return
        now = time.monotonic()
        stale = [a for a, t in self.peers.items() if now - t > PEER_TIMEOUT]
        for a in stale:
            del self.peers[a]
        for addr in self.peers:
            self.transport.sendto(data, addr)
            self.tx_frames += 1


@dataclass
class RunStats:
    periods: int = 0
    overruns: int = 0
    wall: float = 0.0
    cpu: float = 0.0
    late_max: float = 0.0
    """Largest lateness of a period against its deadline, s."""
    lateness: list[float] = field(default_factory=list)

    @property
    def cpu_fraction(self) -> float:
        return self.cpu / self.wall if self.wall > 0 else 0.0


class SitlRunner:
    """Serves every vehicle of ``sim`` over UDP and paces it to the wall clock."""

    def __init__(
        self,
        sim: SitlSim,
        links: LinkConfig | None = None,
        speed: float = 1.0,
        max_lag: float = 0.25,
        barrier: Barrier | None = None,
        lockstep_timeout: float = DEFAULT_TIMEOUT,
        signing_keys: Mapping[int, bytes] | None = None,
    ) -> None:
        self.sim = sim
        self.signing: list[Verifier | None] = [None] * sim.n
        """Per vehicle: its verifier and signer (None: no key, nothing signed or checked)."""
        self.links = links or LinkConfig()
        self.speed = float(speed)
        self.max_lag = max_lag
        self.endpoints: list[list[Endpoint]] = []
        self.stats = RunStats()
        self._stop = asyncio.Event()
        self.barrier = barrier
        self.lockstep_timeout = lockstep_timeout
        self.publish_clock: Callable[[float], None] | None = None
        """Lockstep: called with each flight-controller tick's time (the bus clock)."""
        self.on_fault: Callable[[list[str], float], None] | None = None
        """Lockstep: called with the participants that timed out, and the simulated time."""
        self._wake: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._vision_rx = [-float("inf")] * sim.n
        self._fed_since = [float("inf")] * sim.n
        if barrier is not None:
            for fc in sim.fcs:
                fc.stamped_nav = True
            sim.mocap_listeners.append(lambda f: barrier.mocap_frame(f.t, f.valid))
        if signing_keys:
            self.set_signing(signing_keys)

    def set_signing(self, keys: Mapping[int, bytes] | None) -> None:
        """MAVLink 2 signing with one key per vehicle, by system id (every vehicle must have
        one: ``ValueError`` names the missing); None or empty: off. On a running runner, call it
        on the loop's thread; every link's peers must then authenticate again."""
        if keys:
            from groundstation.secure.signing import Verifier

            missing = sorted({fc.sysid for fc in self.sim.fcs} - set(keys))
            if missing:
                raise ValueError(f"no signing key for system id(s) {missing}")
            self.signing = [Verifier(keys[fc.sysid]) for fc in self.sim.fcs]
        else:
            self.signing = [None] * self.sim.n
        for i, row in enumerate(self.endpoints):
            for ep in row:
                ep.set_signing(self.signing[i])

    async def open(self) -> None:
        """Bind every endpoint."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._wake = asyncio.Event()
        for i in range(self.sim.n):
            row = []
            for link in range(len(self.links.offsets)):
                ep = Endpoint(self, i, link)
                await loop.create_datagram_endpoint(
                    lambda ep=ep: ep, local_addr=(self.links.host, self.links.port(i, link))
                )
                row.append(ep)
            self.endpoints.append(row)

    def close(self) -> None:
        for row in self.endpoints:
            for ep in row:
                if ep.transport is not None:
                    ep.transport.close()
        self.endpoints = []

    # --- lockstep ---------------------------------------------------------------------------

    def got_target(self, vehicle: int, tb_ms: int) -> None:
        """A SET_ATTITUDE_TARGET for ``vehicle`` carried ``tb_ms`` (the loop's thread)."""
        assert self.barrier is not None
        self.barrier.got_target(vehicle, tb_ms)
        if self._wake is not None:
            self._wake.set()

    def got_vision(self, vehicle: int, t_meas: float) -> None:
        assert self.barrier is not None
        now = self.sim.t
        if now - self._vision_rx[vehicle] > FED_WITHIN:
            self._fed_since[vehicle] = now
        self._vision_rx[vehicle] = now
        self.barrier.got_vision(vehicle, t_meas)
        if self._wake is not None:
            self._wake.set()

    def ack_threadsafe(self, t: float) -> None:
        """The station acknowledged simulated time ``t`` (any thread)."""
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # loop closed
                loop.call_soon_threadsafe(self._got_ack, t)

    def _got_ack(self, t: float) -> None:
        assert self.barrier is not None
        self.barrier.got_ack(t)
        if self._wake is not None:
            self._wake.set()

    async def _await_barrier(self, t: float) -> None:
        """Until every participant has answered simulated time ``t``, or the timeout (fault)."""
        b, sim, wake = self.barrier, self.sim, self._wake
        assert b is not None and wake is not None
        b.stats.barriers += 1
        start = None
        while True:
            now_sim = sim.t
            who = b.waiting(
                t,
                [fc.attitude_driven(now_sim) for fc in sim.fcs],
                [
                    now_sim - self._vision_rx[i] < FED_WITHIN
                    and now_sim - self._fed_since[i] >= FED_AFTER
                    for i in range(sim.n)
                ],
            )
            if not who:
                break
            clock = time.monotonic()
            if start is None:
                start = clock
                b.stats.waits += 1
            left = start + self.lockstep_timeout - clock
            if left <= 0:
                b.fault(who)
                if self.on_fault is not None:
                    with contextlib.suppress(Exception):  # a report must never stop the world
                        self.on_fault(who, t)
                break
            wake.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), left)
        if start is not None:
            waited = time.monotonic() - start
            b.stats.wait_total += waited
            b.stats.wait_max = max(b.stats.wait_max, waited)

    def dispatch(self, vehicle: int, out: list[Outgoing]) -> None:
        eps = self.endpoints[vehicle] if vehicle < len(self.endpoints) else []
        if self.barrier is not None:
            for o in out:
                if o.link == COMPANION_LINK and o.msg.get_msgId() == MSG_LOCAL_POSITION_NED:
                    self.barrier.sent_state(vehicle, o.msg.time_boot_ms)
        for o in out:
            if o.link is None:
                for ep in eps:
                    ep.send(o)
            elif 0 <= o.link < len(eps):
                eps[o.link].send(o)

    def stop(self) -> None:
        self._stop.set()

    async def run(self, duration: float | None = None) -> RunStats:
        """Run until :meth:`stop` (or for ``duration`` wall seconds)."""
        if self.barrier is not None:
            return await self._run_lockstep(duration)
        sim = self.sim
        period_wall = sim.period / self.speed
        t0 = time.monotonic()
        c0 = time.process_time()
        k = 0
        st = self.stats
        while not self._stop.is_set():
            now = time.monotonic()
            if duration is not None and now - t0 >= duration:
                break
            due = t0 + k * period_wall
            if now - due > self.max_lag:
                # hopelessly behind: drop the backlog and carry on from now
                st.overruns += 1
                skipped = int((now - due) / period_wall)
                k += skipped
                continue
            burst = 0
            while due <= now and burst < MAX_BURST:
                burst += 1
                late = now - due
                st.late_max = max(st.late_max, late)
                if len(st.lateness) < 200_000:
                    st.lateness.append(late)
                for i, o in sim.step():
                    self.dispatch(i, [o])
                k += 1
                st.periods += 1
                due = t0 + k * period_wall
                now = time.monotonic()
            await asyncio.sleep(max(0.0, due - time.monotonic()))
        st.wall = time.monotonic() - t0
        st.cpu = time.process_time() - c0
        return st

    async def _run_lockstep(self, duration: float | None) -> RunStats:
        """Lockstep: a period, the clock after each flight-controller tick, the barrier; paced to
        at most ``speed`` (a slower stack slows simulated time; a faster one waits)."""
        sim = self.sim
        period_wall = sim.period / self.speed  # 0 for speed = inf: as fast as answered
        t0 = start = time.monotonic()
        c0 = time.process_time()
        k = 0
        st = self.stats
        while not self._stop.is_set():
            now = time.monotonic()
            if duration is not None and now - start >= duration:
                break
            t_tick = sim.t
            fc_ticks = (sim.ticks + 1) % sim.fc_divider == 0
            for i, o in sim.step():
                self.dispatch(i, [o])
            k += 1
            st.periods += 1
            if fc_ticks:
                if self.publish_clock is not None:
                    self.publish_clock(t_tick)
                await self._await_barrier(t_tick)
            now = time.monotonic()
            due = t0 + k * period_wall
            if now - due > self.max_lag:  # behind the pace: re-anchor, never catch up in a burst
                st.overruns += 1
                t0 = now - k * period_wall
            elif due > now:
                await asyncio.sleep(due - now)
            elif k % MAX_BURST == 0:
                await asyncio.sleep(0)  # let the sockets in
        st.wall = time.monotonic() - start
        st.cpu = time.process_time() - c0
        return st
