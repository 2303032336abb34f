"""The pose path: a mocap frame's samples → each drone's health check and its pose on the bus.

One implementation for both places it runs: inside the station (``groundstation station --mocap
natnet``: one process) and in the mocap relay process of its own (``groundstation relay``:
the layout ``groundstation sim`` runs, so the drones keep their navigation when the station
dies). :class:`PoseRelay` holds no socket and no clock: the caller passes ``now`` (the health
clock) and the bus stamps' clock, and an injected ``sender(key)`` returns the put of a key.

A relayed pose is stamped with its measurement time: in real time the wall clock minus its age
in the receiver (``now - t_rx``) and the latency the mocap system reports; in lockstep the
simulated mocap's own stamp (``t_mocap``, simulated time).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from groundstation.bus import api, keys
from groundstation.bus import codec as c
from groundstation.bus.codec import encode_pose
from groundstation.mocap.health import BodyHealth, HealthConfig
from groundstation.mocap.ingest import BodySample

_IDENTITY = (1.0, 0.0, 0.0, 0.0)
Sender = Callable[[str], Callable[[bytes], None]]
"""``sender(key)`` → the function that puts bytes on ``key`` (built once per key)."""


@dataclass
class MocapMap:
    """Which mocap body is which drone (and the payload)."""

    bodies: dict[int | str, int] = field(default_factory=dict)
    """Rigid-body id or name → drone id; empty: body id = drone id."""
    payload: int | str | None = None
    """Rigid-body id or name of the payload, if it is tracked (default: id 100 + team index)."""

    def drone_of(self, body_id: int, name: str | None) -> int | None:
        if not self.bodies:
            return body_id
        if name is not None and name in self.bodies:
            return self.bodies[name]
        return self.bodies.get(body_id)

    def is_payload(self, body_id: int, name: str | None) -> bool:
        p = self.payload
        return p is not None and (p == body_id or (name is not None and p == name))


@dataclass
class RelayStats:
    pose_latency: deque[float] = field(default_factory=lambda: deque(maxlen=20000))
    """s, sample received → its pose put (on the caller's ``now`` clock)."""
    poses_relayed: int = 0
    poses_rejected: int = 0
    """Refused by the body's health (outliers, stale or repeated frames)."""
    unmapped_bodies: int = 0


def health_model(h: BodyHealth, now: float) -> api.MocapHealth:
    """A :class:`~groundstation.mocap.health.BodyHealth` as the API shows it."""
    lat = h.latency(now)
    return api.MocapHealth(
        state=h.state.name,
        rate_hz=h.rate(now),
        latency_ms=-1.0 if lat is None else 1e3 * lat,
        dropouts=h.counters.dropouts,
        outliers=h.counters.outliers,
        reason="" if h.state.name == "OK" else h.reason,
    )


class PoseRelay:
    """Samples in, health-checked poses out on ``gs/<team>/drone/<id>/pose`` (and the payload's).

    ``ids``: the team's drones (other bodies are counted as unmapped). ``relay=False`` checks
    and books without putting anything (the poses already reach the companions).
    ``lockstep``: stamp with the sample's ``t_mocap`` (simulated time) instead of the wall clock.
    A :class:`~groundstation.mocap.health.BodyHealth` per drone sees every sample of it.
    """

    def __init__(
        self,
        team: str,
        ids: Iterable[int],
        sender: Sender,
        *,
        mocap_map: MocapMap | None = None,
        health: HealthConfig | None = None,
        relay: bool = True,
        lockstep: bool = False,
        clock: Callable[[], float] | None = None,
        stats: RelayStats | None = None,
        on_relayed: Callable[[int, BodySample, int, int], None] | None = None,
    ) -> None:
        self.team = team
        self.ids = frozenset(ids)
        self.sender = sender
        self.map = mocap_map if mocap_map is not None else MocapMap(payload=None)
        self.health_config = health if health is not None else HealthConfig()
        self.relay = relay
        self.lockstep = lockstep
        self.clock = clock
        """Reads the time after each put, for ``stats.pose_latency`` only (None: ``now``)."""
        self.health: dict[int, BodyHealth] = {}
        self.stats = stats if stats is not None else RelayStats()
        self.on_relayed = on_relayed
        """Called with (drone, sample, stamp_ns, seq) after each pose is put (a recorder)."""
        self._ctx: dict[int, tuple[BodyHealth, c.Stamper, Callable[[bytes], None]]] = {}
        self._payload_send: Callable[[bytes], None] | None = None
        self._payload_stamper = c.Stamper(0)

    def health_of(self, drone: int) -> BodyHealth:
        h = self.health.get(drone)
        if h is None:
            h = self.health[drone] = BodyHealth(drone, self.health_config)
        return h

    def _context(self, drone: int) -> tuple[BodyHealth, c.Stamper, Callable[[bytes], None]]:
        ctx = self._ctx.get(drone)
        if ctx is None:
            send = self.sender(keys.pose_key(self.team, drone)) if self.relay else _nothing
            ctx = self._ctx[drone] = (self.health_of(drone), c.Stamper(drone), send)
        return ctx

    def process(
        self, samples: list[BodySample], now: float, wall_ns: int
    ) -> tuple[list[tuple[int, BodySample]], Any]:
        """One frame: each mapped drone's sample through its health check and, accepted and
        valid, onto its pose key at once. Returns the accepted ``(drone, sample)`` pairs and the
        payload's position (None when it is not in the frame or not tracked)."""
        stats, ids, mmap, relay = self.stats, self.ids, self.map, self.relay
        clock = self.clock
        book: list[tuple[int, BodySample]] = []
        seen: list[BodyHealth] = []
        payload = None
        for s in samples:
            if mmap.is_payload(s.body_id, s.name):
                if s.valid:
                    payload = s.pos
                    if relay:
                        self._put_payload(s, now, wall_ns)
                continue
            drone = mmap.drone_of(s.body_id, s.name)
            if drone is None or drone not in ids:
                stats.unmapped_bodies += 1
                continue
            health, st, send = self._context(drone)
            seen.append(health)
            if not health.update(s, now, evaluate=False):
                stats.poses_rejected += 1
                continue
            if relay and s.valid:
                stamp = self.stamp(s, now, wall_ns)
                send(encode_pose(s.pos, s.quat, src=drone, seq=st.seq, stamp_ns=stamp))
                if self.on_relayed is not None:
                    self.on_relayed(drone, s, stamp, st.seq)
                st.seq = (st.seq + 1) & 0xFFFFFFFF
                stats.poses_relayed += 1
                stats.pose_latency.append((now if clock is None else clock()) - s.t_rx)
            book.append((drone, s))
        for health in seen:  # the health bookkeeping after every pose is out
            health.evaluate(now)
        return book, payload

    def stamp(self, s: BodySample, now: float, wall_ns: int) -> int:
        """The bus stamp of sample ``s`` (ns): its measurement time (module docstring)."""
        if self.lockstep:  # the simulated mocap's stamp is the measurement's time
            return round(s.t_mocap * 1e9)
        age = max(now - s.t_rx, 0.0) + max(s.latency, 0.0)
        return wall_ns - int(age * 1e9)

    def _put_payload(self, s: BodySample, now: float, wall_ns: int) -> None:
        if self._payload_send is None:
            self._payload_send = self.sender(keys.payload_pose_key(self.team))
        st = self._payload_stamper
        data = encode_pose(
            s.pos, _IDENTITY, src=0, seq=st.seq, stamp_ns=self.stamp(s, now, wall_ns)
        )
        st.seq = (st.seq + 1) & 0xFFFFFFFF
        self._payload_send(data)

    def check(self, now: float) -> list[tuple[int, api.MocapHealth]]:
        """Time-based health transitions (call at ~10 Hz); every known body's health."""
        out = []
        for drone, h in list(self.health.items()):
            h.check(now)
            h.pop_events()  # the consumers report changes of state; keep the list from growing
            out.append((drone, health_model(h, now)))
        return out


def _nothing(data: bytes) -> None:
    return None
