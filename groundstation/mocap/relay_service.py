"""``groundstation relay``: the mocap relay as a process of its own (the thin shell of
:class:`~groundstation.mocap.relay.PoseRelay`).

It receives the mocap (NatNet), checks each body's health and puts each drone's pose on
``gs/<team>/drone/<id>/pose`` for its companion, and the payload's; then the whole frame as one
message on ``gs/<team>/mocap/frame`` (codec ``PoseFrame``), and every 0.1 s the health of every
body on ``gs/<team>/mocap/health`` (:class:`~groundstation.bus.api.MocapReport`), both for the
station (``--mocap relay``), which books the frames and the reports and no longer sits on
the drones' navigation path: a station that dies leaves the team its mocap, and the companions'
own fallback (hold, lower the payload, land) flies on it.

The relay listens on a loopback port of its own (ephemeral by default) besides connecting to
the station's hub: a Zenoh peer-mode hub does not forward between its peers, so each companion
opens a direct link to the relay (it learns of it by gossip) and its poses do not pass through
the station.

In lockstep (``--lockstep``) its clock is the simulation's (``gs/<team>/sim/clock``), the poses
are stamped with the simulated mocap's own time and put reliably.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Iterable
from typing import Any

from groundstation.bus import api, keys
from groundstation.bus import codec as c
from groundstation.bus.session import AsyncBus, BusConfig
from groundstation.mocap.health import HealthConfig
from groundstation.mocap.ingest import PAYLOAD_ID_BASE, NatNetSource
from groundstation.mocap.relay import PoseRelay

log = logging.getLogger("groundstation.relay")

REPORT_HZ = 10.0


def realtime_priority(priority: int) -> str:
    """Ask Linux to run this process (and the threads it starts from now on, Zenoh's among them)
    under SCHED_FIFO at ``priority`` (1–99), as a real-time pose path should run; needs root or
    CAP_SYS_NICE (``setcap cap_sys_nice+ep``, or ``chrt -f``). Returns what happened, for the log;
    never raises for a refusal (the relay then runs at normal priority)."""
    import os

    if not 1 <= priority <= 99:
        raise ValueError(f"real-time priority must be 1..99, got {priority}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError) as e:
        return f"SCHED_FIFO {priority} refused ({e}); running at normal priority"
    return f"SCHED_FIFO priority {priority}"


class RelayService:
    """``await RelayService(cfg, ids, bus).run(stop)``: ``cfg`` is a station
    :class:`~groundstation.station.service.ServiceConfig` (its team, ``mocap`` = ``natnet[:PORT]``
    and the other ``mocap_*`` fields, ``max_speed``, ``lockstep``); ``bus`` the relay's own
    Zenoh config (connect to the hub, listen for the companions)."""

    def __init__(
        self,
        cfg: Any,
        ids: Iterable[int],
        bus: BusConfig,
        clock: Callable[[], float] = time.monotonic,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        kind, _, port = cfg.mocap.partition(":")
        if kind != "natnet":
            raise ValueError(f"relay: mocap source {cfg.mocap!r}: expected natnet[:PORT]")
        self.cfg = cfg
        self.team = cfg.station.team
        self.ids = tuple(sorted(ids))
        if not self.ids:
            raise ValueError("relay: no drones to relay (give a mission or --drones)")
        self.bus_cfg = bus
        self.port = int(port or 1511)
        self.lockstep = bool(cfg.lockstep)
        self.clock = self._sim_clock if self.lockstep else clock
        self.wall_ns = wall_ns
        self._sim_t = 0.0
        self.bus: AsyncBus | None = None
        self.source: NatNetSource | None = None
        self.relay: PoseRelay | None = None
        self.reports = 0
        self._frame_seq = 0
        self._send_frame: Callable[[bytes], None] = lambda data: None
        self.ready = asyncio.Event()

    def _sim_clock(self) -> float:
        return self._sim_t

    def _on_clock(self, key: str, data: bytes) -> None:
        """Zenoh's thread: the simulation's time (one float, read by the loop as its clock)."""
        with contextlib.suppress(c.CodecError):
            _, body = c.decode(data, c.SimTime)
            self._sim_t = max(self._sim_t, body.t_ns * 1e-9)  # type: ignore[union-attr]

    def _on_samples(self, samples: list) -> None:
        """One NatNet frame: each drone's pose out at once (the companions' path), then the
        frame of every accepted body for the station (one message)."""
        assert self.relay is not None
        now, wall = self.clock(), self.wall_ns()
        book, payload = self.relay.process(samples, now, wall)
        if not samples:
            return
        s0 = samples[0]
        bodies = [c.FrameBody(d, s.pos, s.quat, s.valid) for d, s in book]
        if payload is not None:
            bodies.append(c.FrameBody(PAYLOAD_ID_BASE + 1, payload))
        stamp = self.relay.stamp(s0, now, wall)
        frame = c.PoseFrame(tuple(bodies), s0.frame & 0xFFFFFFFF)
        data = c.encode(frame, src=0, seq=self._frame_seq, stamp_ns=stamp)
        self._frame_seq = (self._frame_seq + 1) & 0xFFFFFFFF
        self._send_frame(data)

    def report(self) -> api.MocapReport:
        """Every body's health now (also advances the time-based health transitions)."""
        assert self.relay is not None and self.source is not None
        now = self.clock()
        st, rs = self.source.stats, self.relay.stats
        return api.MocapReport(
            t=now,
            bodies=[api.BodyHealthReport(id=d, health=h) for d, h in self.relay.check(now)],
            relayed=rs.poses_relayed,
            rejected=rs.poses_rejected,
            unmapped=rs.unmapped_bodies,
            frames=st.frames,
            stale_skipped=st.stale_skipped,
            malformed=dict(st.malformed),
        )

    async def run(self, stop: asyncio.Event) -> None:
        cfg = self.cfg
        self.bus = AsyncBus.open(self.bus_cfg)
        try:
            if self.lockstep:
                self.bus.subscribe_thread(keys.sim_clock_key(self.team), self._on_clock)
            self.relay = PoseRelay(
                self.team,
                self.ids,
                lambda key: self.bus.stream_sender(key, reliable=self.lockstep),  # type: ignore[union-attr]
                mocap_map=cfg.mocap_map,
                health=HealthConfig(rate_hz=cfg.mocap_rate_hz, max_speed=cfg.max_speed),
                lockstep=self.lockstep,
                clock=self.clock,
            )
            self.source = NatNetSource(
                host=cfg.mocap_host,
                port=self.port,
                multicast=cfg.mocap_multicast,
                axis=cfg.mocap_axis,
                server=cfg.mocap_server,
                clock=self.clock,
            )
            self._send_frame = self.bus.stream_sender(
                keys.mocap_frame_key(self.team), reliable=self.lockstep
            )
            await self.source.start(self._on_samples)
            self.ready.set()
            key = keys.mocap_health_key(self.team)
            while not stop.is_set():
                self.bus.publish(key, self.report().model_dump_json().encode())
                self.reports += 1
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), 1.0 / REPORT_HZ)
        finally:
            if self.source is not None:
                self.source.close()
            self.bus.close()
