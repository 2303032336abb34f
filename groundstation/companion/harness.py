"""A thin flight harness standing in for the station: commands the companions and plays a plan's
references to them over the bus, collecting their telemetry, events and acks.

``plan`` is anything with ``sample(t) -> Reference`` (rows = the team's drones in ``drone_ids``
order), e.g. ``groundstation.mission.compile_plan(...)``. Setpoints go out at ``rate_hz`` on
absolute deadlines (the asyncio timer's 1 ms granularity is fine at 50 Hz). Commands are
retried, byte for byte, until acked (:meth:`FlightHarness.command`).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import defaultdict
from collections.abc import Sequence
from typing import Any, Protocol

from groundstation.bus import codec as c
from groundstation.bus import keys
from groundstation.bus.session import AsyncBus
from groundstation.core.control.types import Reference


class Plan(Protocol):
    def sample(self, t: float) -> Reference: ...


class FlightHarness:
    def __init__(self, bus: AsyncBus, team: str, drone_ids: Sequence[int]) -> None:
        self.bus, self.team, self.ids = bus, team, list(drone_ids)
        self._sp = {i: c.Stamper(0) for i in self.ids}
        self._cmd = {i: c.Stamper(0) for i in self.ids}
        self.telemetry: dict[int, list[tuple[float, c.Telemetry]]] = defaultdict(list)
        self.events: dict[int, list[c.Event]] = defaultdict(list)
        self._acks: dict[int, dict[int, c.Ack]] = defaultdict(dict)
        self._waiting: dict[tuple[int, int], asyncio.Future[c.Ack]] = {}
        for kind, fn in (
            (keys.Kind.TELEMETRY, self._on_tel),
            (keys.Kind.EVENT, self._on_event),
            (keys.Kind.ACK, self._on_ack),
        ):
            bus.subscribe_callback(keys.team_wildcard(team, kind), fn)

    def _decode(self, key: str, data: bytes) -> tuple[int, Any] | None:
        try:
            return keys.parse_drone_key(key).drone, c.decode(data)[1]
        except (c.CodecError, keys.BusKeyError):
            return None

    def _on_tel(self, key: str, data: bytes) -> None:
        if got := self._decode(key, data):
            self.telemetry[got[0]].append((time.monotonic(), got[1]))

    def _on_event(self, key: str, data: bytes) -> None:
        if got := self._decode(key, data):
            self.events[got[0]].append(got[1])

    def _on_ack(self, key: str, data: bytes) -> None:
        if got := self._decode(key, data):
            drone, ack = got
            self._acks[drone][ack.cmd_seq] = ack
            fut = self._waiting.get((drone, ack.cmd_seq))
            if fut is not None and not fut.done():
                fut.set_result(ack)

    def latest(self, drone: int) -> c.Telemetry | None:
        tel = self.telemetry.get(drone)
        return tel[-1][1] if tel else None

    async def command(
        self,
        drone: int,
        code: c.CommandCode,
        p1: float = 0.0,
        timeout: float = 5.0,
        retry: float = 0.25,
    ) -> c.Ack | None:
        """Send a command and wait for its ack (None on timeout).

        The same message (same seq and stamp, so the companion answers it idempotently) is sent
        again every ``retry`` s until its ack arrives or ``timeout`` passes."""
        st = self._cmd[drone]
        seq = st.seq
        data = st.encode(c.Command(code, p1))
        got = asyncio.get_running_loop().create_future()
        self._waiting[(drone, seq)] = got  # registered before the first copy goes out
        key = keys.command_key(self.team, drone)
        t_end = time.monotonic() + timeout
        try:
            while (left := t_end - time.monotonic()) > 0:
                self.bus.publish(key, data, reliable=True)
                with contextlib.suppress(TimeoutError):
                    return await asyncio.wait_for(asyncio.shield(got), min(retry, left))
            return self._acks[drone].get(seq)
        finally:
            self._waiting.pop((drone, seq), None)

    async def command_all(self, code: c.CommandCode, p1: float = 0.0) -> list[c.Ack | None]:
        return list(await asyncio.gather(*(self.command(i, code, p1) for i in self.ids)))

    async def wait_for(self, pred, timeout: float) -> bool:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if pred():
                return True
            await asyncio.sleep(0.02)
        return bool(pred())

    def publish_reference(self, ref: Reference, t: float) -> None:
        for row, i in enumerate(self.ids):
            sp = c.Setpoint(
                tuple(map(float, ref.pos[row])),
                tuple(map(float, ref.vel[row])),
                tuple(map(float, ref.acc[row])),
                float(ref.yaw[row]),
                float(t),
            )  # type: ignore[arg-type]
            self.bus.publish(keys.setpoint_key(self.team, i), self._sp[i].encode(sp))

    async def play(self, plan: Plan, t_start: float, t_end: float, rate_hz: float = 50.0) -> None:
        """Publish ``plan.sample(t)`` for t in [t_start, t_end] in real time."""
        period = 1.0 / rate_hz
        w0 = time.monotonic()
        k = 0
        while True:
            t = t_start + k * period
            if t > t_end:
                return
            self.publish_reference(plan.sample(t), t)
            k += 1
            delay = w0 + k * period - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            else:  # late: skip the missed samples, keep wall-clock time
                k = max(k, int((time.monotonic() - w0) / period))

    async def takeoff(self, altitude: float, guided_mode: int = 4) -> bool:
        """GUIDED, arm, take off to ``altitude``; True if every step was accepted."""
        for code, p1 in (
            (c.CommandCode.SET_MODE, float(guided_mode)),
            (c.CommandCode.ARM, 0.0),
            (c.CommandCode.TAKEOFF, altitude),
        ):
            acks = await self.command_all(code, p1)
            if any(a is None or a.result != 0 for a in acks):
                return False
        return True
