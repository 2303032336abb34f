"""``groundstation relay``: the mocap relay as a process of its own (the thin shell of
:class:`~groundstation.mocap.relay.PoseRelay`).

It receives the mocap (NatNet), checks each body's health and puts each drone's pose on
``gs/<team>/drone/<id>/pose`` for its companion, and the payload's; every 0.1 s it publishes the
health of every body on ``gs/<team>/mocap/health`` (:class:`~groundstation.bus.api.MocapReport`)
for the station (``--mocap relay``), which books the poses and the reports and no longer sits on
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
from groundstation.mocap.ingest import NatNetSource
from groundstation.mocap.relay import PoseRelay

log = logging.getLogger("groundstation.relay")

REPORT_HZ = 10.0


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
        self.ready = asyncio.Event()

    def _sim_clock(self) -> float:
        return self._sim_t

    def _on_clock(self, key: str, data: bytes) -> None:
        """Zenoh's thread: the simulation's time (one float, read by the loop as its clock)."""
        with contextlib.suppress(c.CodecError):
            _, body = c.decode(data, c.SimTime)
            self._sim_t = max(self._sim_t, body.t_ns * 1e-9)  # type: ignore[union-attr]

    def _on_samples(self, samples: list) -> None:
        assert self.relay is not None
        self.relay.process(samples, self.clock(), self.wall_ns())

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
