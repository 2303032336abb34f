"""``groundstation console --replay FILE``: a recorded flight played to the same console.

The console is a client of the station; here the station is a recording. :class:`Timeline` reads
the station's own topics of a flight recording (``/station/status``, ``/station/drones``,
``/station/poses``, ``/station/event``, ``/station/decision`` and ``/mission``) into the API's
models; :class:`Player` keeps the replay's position (play, pause, rate, seek; its clock passed in)
and says what to deliver as it moves; :class:`ReplayStation` is the client transport's handler
(:class:`~groundstation.client.transport.LocalTransport`): it answers ``status``, ``drones``,
``events`` and ``mission`` as the station did at the replay's position and refuses every other
verb (nothing can be flown from a replay), and its pump thread pushes the streams on the
transport's keys. A seek backwards rewinds the console's model first.
"""

from __future__ import annotations

import bisect
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

import groundstation.bus.api as api
from groundstation.recorder import ReadReport, read_messages

RATES = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""Replay speeds offered in the console."""
STREAMS = {
    "/station/status": (api.Stream.STATUS, api.TeamStatus),
    "/station/drones": (api.Stream.DRONES, api.DroneStates),
    "/station/poses": (api.Stream.POSES, api.PoseFrame),
    "/station/event": (api.Stream.EVENTS, api.StationEvent),
    "/station/decision": (api.Stream.DECISIONS, api.Decision),
}


class ReplayError(ValueError):
    """A recording that cannot be replayed (the message says why)."""


@dataclass
class Timeline:
    """A flight's station messages, each stream in time order (s from the recording's start)."""

    path: Path
    t0_ns: int
    duration: float
    streams: dict[api.Stream, tuple[list[float], list[BaseModel]]]
    mission: api.MissionText | None
    team: str = "team1"
    """The recording's team (its metadata), the bus keys the console listens on."""
    report: ReadReport = field(default_factory=ReadReport)
    skipped: int = 0
    """Messages of these topics that did not parse (an older recording's shape)."""

    @classmethod
    def load(cls, path: str | Path) -> Timeline:
        p = Path(path)
        rep = ReadReport()
        rows: dict[api.Stream, list[tuple[int, BaseModel]]] = {s: [] for s, _ in STREAMS.values()}
        mission: api.MissionText | None = None
        skipped, seq = 0, 0
        first = last = None
        for m in read_messages(p, rep):
            first = m.log_time_ns if first is None else min(first, m.log_time_ns)
            last = m.log_time_ns if last is None else max(last, m.log_time_ns)
            if m.topic == "/mission" and mission is None:
                doc = json.loads(m.data)
                info = api.MissionInfo(
                    name=doc.get("name", ""), source=doc.get("name", ""), sha256=doc["sha256"],
                    size=len(doc["text"].encode()), drones=[], leader=1, duration=0.0,
                )  # fmt: skip
                mission = api.MissionText(info=info, text=doc["text"])
                continue
            spec = STREAMS.get(m.topic)
            if spec is None:
                continue
            stream, model = spec
            try:
                if stream is api.Stream.EVENTS:
                    obj: BaseModel = _event(json.loads(m.data), seq)
                    seq += 1
                else:
                    obj = model.model_validate_json(m.data)
            except (ValueError, KeyError, TypeError):
                skipped += 1
                continue
            rows[stream].append((m.log_time_ns, obj))
        if first is None or last is None:
            raise ReplayError(f"{p}: no messages (read: {rep.stopped or 'empty'})")
        if not rows[api.Stream.STATUS]:
            raise ReplayError(
                f"{p}: no /station/status messages: not a station's flight recording "
                "(an evaluation's log has no station to replay)"
            )
        streams = {}
        for s, items in rows.items():
            items.sort(key=lambda r: r[0])
            streams[s] = ([(t - first) * 1e-9 for t, _ in items], [o for _, o in items])
        team = rep.metadata.get("groundstation", {}).get("team", "team1")
        return cls(p, first, (last - first) * 1e-9, streams, mission, team, rep, skipped)

    def latest(self, stream: api.Stream, t: float) -> BaseModel | None:
        """The newest message of ``stream`` at or before ``t``."""
        ts, objs = self.streams[stream]
        k = bisect.bisect_right(ts, t) - 1
        return objs[k] if k >= 0 else None

    def between(self, stream: api.Stream, a: float, b: float) -> list[BaseModel]:
        """The messages of ``stream`` with a < t ≤ b, in order."""
        ts, objs = self.streams[stream]
        return objs[bisect.bisect_right(ts, a) : bisect.bisect_right(ts, b)]


def _event(doc: dict[str, Any], seq: int) -> api.StationEvent:
    """A recorded station event (a foxglove.Log body with the event's fields) as the API's."""
    ts = doc.get("timestamp", {})
    return api.StationEvent(
        seq=int(doc.get("seq", seq)),
        t=float(doc.get("t", 0.0)),
        wall=float(ts.get("sec", 0)) + 1e-9 * float(ts.get("nsec", 0)),
        severity=int(doc.get("severity", 6)),
        source=str(doc.get("source", "station")),
        code=str(doc.get("code", "")),
        text=str(doc.get("message", "")),
        drone=doc.get("drone"),
    )


class Player:
    """Where the replay is (s from the recording's start): play, pause, rate, seek. Pure: the
    wall clock is passed to every call."""

    def __init__(self, duration: float, now: float, rate: float = 1.0) -> None:
        self.duration = float(duration)
        self.rate = float(rate)
        self.playing = False
        self._t = 0.0
        self._since = now
        self.delivered = -1.0
        """The position up to which everything has been delivered (−1: nothing yet)."""

    def position(self, now: float) -> float:
        if not self.playing:
            return self._t
        return min(self._t + (now - self._since) * self.rate, self.duration)

    def play(self, now: float) -> None:
        if self.position(now) >= self.duration:
            self._t = 0.0
            self.delivered = -1.0
        else:
            self._t = self.position(now)
        self._since, self.playing = now, True

    def pause(self, now: float) -> None:
        self._t, self.playing = self.position(now), False

    def set_rate(self, rate: float, now: float) -> None:
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self._t, self._since, self.rate = self.position(now), now, float(rate)

    def seek(self, t: float, now: float) -> bool:
        """Jump to ``t`` (clamped); True when it goes backwards (the console rewinds)."""
        t = min(max(float(t), 0.0), self.duration)
        back = t < self.delivered
        self._t, self._since = t, now
        if back:
            self.delivered = -1.0
        return back

    def step(self, now: float) -> tuple[float, float]:
        """(from, to]: the span to deliver now; ``from`` is −1 after a rewind (then deliver the
        state at ``to``, not every message before it)."""
        a, b = self.delivered, self.position(now)
        if b > a:
            self.delivered = b
        if self.playing and b >= self.duration:
            self._t, self.playing = self.duration, False
        return a, b


class ReplayStation:
    """The replay's station for :class:`~groundstation.client.transport.LocalTransport`: the
    handler answers as the recording's station did at the player's position; :meth:`start`
    pumps the streams through ``push(key, payload)``."""

    PERIOD = 1.0 / 30.0

    def __init__(
        self,
        timeline: Timeline,
        team: str,
        clock: Callable[[], float] = time.monotonic,
        rate: float = 1.0,
    ) -> None:
        self.tl = timeline
        self.team = team
        self.clock = clock
        self.player = Player(timeline.duration, clock(), rate)
        self.on_rewind: Callable[[], None] = lambda: None
        """Called before a backwards seek is delivered (the console's model rewinds)."""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.push: Callable[[str, bytes], int] = lambda key, data: 0

    # --- the API as the recording's station answered ----------------------------------------------

    def handle(self, verb: str, payload: bytes) -> bytes:
        t = self.player.position(self.clock())
        if verb == api.Verb.STATUS.value:
            got = self.tl.latest(api.Stream.STATUS, t)
        elif verb == api.Verb.DRONES.value:
            got = self.tl.latest(api.Stream.DRONES, t) or api.DroneStates(t=0.0, drones=[])
        elif verb == api.Verb.EVENTS.value:
            evs = self.tl.between(api.Stream.EVENTS, -1.0, t)[-500:]
            return (
                api.ok({"events": [e.model_dump(mode="json") for e in evs]})
                .model_dump_json()
                .encode()
            )
        elif verb == api.Verb.MISSION.value and self.tl.mission is not None:
            got = self._mission_text(t)
        else:
            got = None
        if got is None:
            rep = api.error(
                "replay",
                f"this console replays {self.tl.path.name}: {verb} is not available "
                "(nothing can be flown from a recording)",
            )
            return rep.model_dump_json().encode()
        return api.ok(got).model_dump_json().encode()

    def _mission_text(self, t: float) -> api.MissionText | None:
        mt = self.tl.mission
        st = self.tl.latest(api.Stream.STATUS, t)
        info = getattr(st, "mission", None)
        if mt is None:
            return None
        return mt if info is None else api.MissionText(info=info, text=mt.text)

    # --- the controls ---------------------------------------------------------------------------

    def play(self) -> None:
        with self._lock:
            self.player.play(self.clock())

    def pause(self) -> None:
        with self._lock:
            self.player.pause(self.clock())

    def set_rate(self, rate: float) -> None:
        with self._lock:
            self.player.set_rate(rate, self.clock())

    def seek(self, t: float) -> None:
        with self._lock:
            back = self.player.seek(t, self.clock())
        if back:
            self.on_rewind()
        self.pump_once()

    # --- the streams ------------------------------------------------------------------------------

    def pump_once(self) -> tuple[float, float]:
        """Deliver what the replay passed since the last call (the state at the position after a
        rewind or the first call, then every event and decision in between)."""
        with self._lock:
            a, b = self.player.step(self.clock())
        if b <= a:
            return a, b
        tl, push = self.tl, self.push
        for stream in (api.Stream.STATUS, api.Stream.DRONES, api.Stream.POSES):
            obj = tl.latest(stream, b)
            if obj is not None and (a < 0 or tl.between(stream, a, b)):
                push(api.stream_key(self.team, stream), obj.model_dump_json().encode())
        for stream in (api.Stream.EVENTS, api.Stream.DECISIONS):
            for obj in tl.between(stream, a, b):
                push(api.stream_key(self.team, stream), obj.model_dump_json().encode())
        return a, b

    def start(self, push: Callable[[str, bytes], int]) -> None:
        self.push = push
        self._thread = threading.Thread(target=self._run, name="replay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.PERIOD):
            self.pump_once()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)


class ReplayControls:
    """The replay's panel, shared by every browser (``server.gui``): play, pause, rate and a
    time slider (dragging it seeks; the replay moves it while playing)."""

    def __init__(self, gui: Any, station: ReplayStation) -> None:
        self.station = station
        tl = station.tl
        with gui.add_folder("Replay", order=-100):
            self.label = gui.add_markdown(f"**{tl.path.name}** · {tl.duration:.1f} s")
            self.play = gui.add_button("Play")
            self.pause = gui.add_button("Pause")
            self.rate = gui.add_dropdown(
                "Rate", tuple(f"{r:g}x" for r in RATES), initial_value="1x"
            )
            self.time = gui.add_slider(
                "Time (s)", min=0.0, max=max(tl.duration, 0.1), step=0.1, initial_value=0.0
            )
        self.play.on_click(lambda _: station.play())
        self.pause.on_click(lambda _: station.pause())
        self.rate.on_update(lambda _: station.set_rate(float(self.rate.value.rstrip("x"))))

        def moved(event: Any) -> None:
            if event.client is not None:  # the operator's drag, not the replay's own update
                station.seek(float(self.time.value))

        self.time.on_update(moved)

    def refresh(self) -> None:
        """Move the slider to the replay's position (call a few times a second)."""
        p = self.station.player
        t = round(p.position(self.station.clock()), 1)
        self.time.value = t
        state = "playing" if p.playing else "paused"
        self.label.content = (
            f"**{self.station.tl.path.name}** · {t:.1f} / {self.station.tl.duration:.1f} s · "
            f"{state} at {p.rate:g}x"
        )
