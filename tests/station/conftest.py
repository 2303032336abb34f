from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from groundstation.bus import api
from groundstation.station.model import Mission, StationConfig, StationModel, accept_mission
from tests.station.fake_team import FakeTeam, Recorder

MISSION = Path(__file__).resolve().parents[1] / "e2e" / "missions" / "exp1_short.yaml"
DT = 0.02
T0 = 1000.0
"""The station clock's reading at start: not 0, so mission time and station time differ."""


@pytest.fixture(scope="session")
def mission() -> Mission:
    return accept_mission(MISSION.read_text(), str(MISSION))


@dataclass
class Rig:
    """The pure model, a fake team behind it and a fast-time clock."""

    model: StationModel
    team: FakeTeam
    rec: Recorder
    now: float = 0.0

    def run(self, seconds: float) -> None:
        end = self.now + seconds
        while self.now < end - 1e-9:
            self.step()

    def step(self) -> None:
        self.team.step(self.model, self.now, DT)
        self.model.tick(self.now)
        self.now += DT

    def until(self, pred, timeout: float) -> bool:
        end = self.now + timeout
        while self.now < end:
            if pred():
                return True
            self.step()
        return bool(pred())

    def state(self) -> api.TeamState:
        return self.model.machine.state

    def call(self, verb: api.Verb, req: api.Request | None = None):
        return self.model.request(verb, req or api.request_model(verb)(), self.now)


def make_rig(
    mission: Mission, loss: float = 0.0, seed: int = 0, station: dict | None = None, **team_kw
) -> Rig:
    rec = Recorder()
    cfg = StationConfig(team="t", **(station or {}))
    model = StationModel(cfg, rec, T0, mission, epoch=7, wall=lambda: 0.0)
    ref0 = mission.plan.sample(0.0)
    starts = {i: ref0.pos[k] for k, i in enumerate(mission.model.ids)}
    team = FakeTeam(starts, rec, loss=loss, seed=seed, **team_kw)
    rig = Rig(model, team, rec, now=T0)
    rig.run(2.5)  # the external navigation agrees with the mocap for 2 s (preflight)
    return rig


@pytest.fixture
def rig(mission: Mission) -> Rig:
    return make_rig(mission)
