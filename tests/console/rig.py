"""A station for the console's tests: the real :class:`StationApi` and model over a fake team,
stepped by a thread (faster than real time), behind the client's :class:`LocalTransport`.

The console only sees the client: requests go through ``StationApi.handle`` as bytes, the
streams (status, drones, poses, events, decisions) are pushed to the transport as JSON, as the
station's service publishes them. The payload hangs below the drones' centroid (the fake team
has no physics); a test can set ``payload_lift`` to move it.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from groundstation.bus import api
from groundstation.client import LocalTransport, Station
from groundstation.station.handler import StationApi
from groundstation.station.model import StationConfig, StationModel, accept_mission
from tests.station.conftest import DT, MISSION, T0
from tests.station.fake_team import FakeTeam, Recorder

HANG = 0.99
"""m the payload hangs below the drones' centroid in the initial formation (validator's figure)."""


class PushingRecorder(Recorder):
    """The model's outbox, also publishing events and decisions on the transport."""

    def __init__(self) -> None:
        super().__init__()
        self.push: Callable[[api.Stream, object], None] = lambda s, b: None

    def emit(self, event: api.StationEvent) -> None:
        super().emit(event)
        self.push(api.Stream.EVENTS, event)

    def decision(self, decision: api.Decision) -> None:
        super().decision(decision)
        self.push(api.Stream.DECISIONS, decision)


class LiveStation:
    """The station model, stepped ``speed`` × real time on a thread (module docstring)."""

    def __init__(self, mission_path: Path = MISSION, speed: float = 4.0, team: str = "t") -> None:
        self.text = mission_path.read_text()
        self.mission = accept_mission(self.text, mission_path.name)
        self.rec = PushingRecorder()
        self.now = T0
        self.model = StationModel(
            StationConfig(team=team), self.rec, T0, self.mission, epoch=3, wall=lambda: 0.0
        )
        ref0 = self.mission.plan.sample(0.0)
        starts = {i: ref0.pos[k] for k, i in enumerate(self.mission.model.ids)}
        self.team = FakeTeam(starts, self.rec)
        self.lock = threading.RLock()
        self.api = StationApi(self.model, lambda: self.now)
        self.transport = LocalTransport(self.handle, team=team)
        self.rec.push = self._push
        self.speed = speed
        self.team_name = team
        self.payload_drop = HANG
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.steps = 0

    def handle(self, verb: str, payload: bytes) -> bytes:
        with self.lock:
            return self.api.handle(verb, payload)

    def _push(self, stream: api.Stream, body: object) -> None:
        data = body.model_dump_json().encode()  # type: ignore[attr-defined]
        self.transport.push(api.stream_key(self.team_name, stream), data)

    def step(self) -> None:
        with self.lock:
            self.team.step(self.model, self.now, DT)
            pos = np.array([d.pos for d in self.team.drones.values()])
            if pos[:, 2].min() > 0.3:
                self.model.on_payload_pose(pos.mean(axis=0) - [0, 0, self.payload_drop], self.now)
            self.model.tick(self.now)
            self.now += DT
            self.steps += 1
            n = self.steps
            self._push(api.Stream.POSES, self._poses())
            if n % 3 == 0:
                ds = api.DroneStates(
                    t=self.model.mission_time(self.now),
                    drones=self.model.registry.statuses(self.now),
                )
                self._push(api.Stream.DRONES, ds)
            if n % 10 == 0:
                self._push(api.Stream.STATUS, self.model.status(self.now))

    def _poses(self) -> api.PoseFrame:
        m = self.model
        drones = [
            api.BodyPose(id=i, pos=m.registry[i].mocap_pos, quat=m.registry[i].mocap_quat)
            for i in m.ids
            if m.registry[i].mocap_pos is not None
        ]
        pay = m.payload_pos
        return api.PoseFrame(
            t=m.mission_time(self.now),
            drones=drones,
            payload=None if pay is None else api.BodyPose(id=0, pos=tuple(map(float, pay))),
        )

    def run(self, seconds: float) -> None:
        """Step ``seconds`` of station time at once (the thread must not be running)."""
        for _ in range(round(seconds / DT)):
            self.step()

    def _loop(self) -> None:
        period = DT / self.speed
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            self.step()
            k += 1
            self._stop.wait(max(0.0, t0 + k * period - time.monotonic()))

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="live-station", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)

    def state(self) -> api.TeamState:
        with self.lock:
            return self.model.machine.state

    def requests(self, verb: str) -> int:
        return sum(1 for v, _ in self.transport.requests if v == verb)

    @contextlib.contextmanager
    def station(self) -> Iterator[Station]:
        with Station(transport=self.transport, team=self.team_name, timeout=5.0) as st:
            yield st


def wait_for(pred: Callable[[], object], timeout: float = 10.0, what: str = "condition") -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")
