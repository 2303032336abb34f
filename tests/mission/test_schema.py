"""Mission schema: defaults, conversions, round trip and every cross-field rule's message."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from groundstation.core.control.gains import CascadeGains, PaperGains
from groundstation.core.vehicle import DroneParams
from groundstation.mission.errors import MissionError
from groundstation.mission.loader import parse_mission
from groundstation.mission.schema import Mission, mission_json_schema


def test_defaults_and_conversions(doc):
    m = Mission.model_validate(doc)
    team = m.team_params()
    assert team.n == 3
    assert team.mass.tolist() == [DroneParams().mass, 0.85, DroneParams().mass]
    assert np.allclose(team.cable_length, DroneParams().cable_length)
    assert m.paper_gains() == PaperGains()
    assert m.cascade_gains() == CascadeGains()
    assert np.allclose(m.initial_gammas(), [[0, 0, 0], [1, 0.6, 0], [1, -0.6, 0]])


def test_gain_and_default_overrides(doc):
    doc["gains"] = {"paper": {"W3": 4.0, "k1": [2, 2, 2]}, "cascade": {"tilt_max_deg": 20}}
    doc["team"]["defaults"] = {"cable_length": 1.0}
    doc["team"]["drones"][2]["cable_length"] = 1.5
    m = Mission.model_validate(doc)
    assert m.paper_gains().W3 == 4.0 and m.paper_gains().k1 == (2.0, 2.0, 2.0)
    assert m.paper_gains().k3 == PaperGains().k3
    assert m.cascade_gains().tilt_max_deg == 20
    assert m.team_params().cable_length.tolist() == [1.0, 1.0, 1.5]


def test_round_trip_yaml_and_json(doc):
    m = Mission.model_validate(doc)
    again = m.to_document()
    assert parse_mission(yaml.safe_dump(again), "x.yaml") == m
    assert parse_mission(json.dumps(again), "x.json") == m
    assert Mission.model_validate(again).to_document() == again


def test_json_schema_is_json():
    s = mission_json_schema()
    text = json.dumps(s)
    assert '"takeoff"' in text and '"additionalProperties": false' in text
    assert "environment" in s["properties"] and "wind" in s["properties"]


def _issues(doc) -> list[tuple[str, str]]:
    with pytest.raises(MissionError) as e:
        Mission.model_validate(doc)
    return [(i.path, i.message) for i in e.value.issues]


@pytest.mark.parametrize(
    "edit, path, words",
    [
        (lambda d: d["team"].update(leader=7), "team.leader", "leader 7 is not one of"),
        (
            lambda d: d["team"]["drones"].append({"id": 3}),
            "team.drones[3].id",
            "duplicate drone id 3",
        ),
        (
            lambda d: d["team"]["drones"][2].update(id=5),
            "team.drones",
            "drone ids must be 1..3",
        ),
        (
            lambda d: d["team"]["formation"].pop(3),
            "team.formation",
            "lacks γ for follower 3",
        ),
        (
            lambda d: d["team"]["formation"].update({1: [1, 1, 0]}),
            "team.formation.1",
            "γ given for the leader 1",
        ),
        (
            lambda d: d["team"]["formation"].update({9: [1, 1, 0]}),
            "team.formation.9",
            "drone 9, which is not in the team",
        ),
        (
            lambda d: d["team"]["formation"].update({2: [1, 1, 0.5]}),
            "team.formation.2",
            "z = 0",
        ),
        (
            lambda d: d["plan"][3]["gammas"].update({1: [0, 1, 0]}),
            "plan[3].gammas.1",
            "γ given for the leader 1",
        ),
        (
            lambda d: d["plan"][3]["gammas"].update({4: [0, 1, 0]}),
            "plan[3].gammas.4",
            "drone 4, which is not in the team",
        ),
        (lambda d: d["plan"].pop(0), "plan[0].type", "must start with takeoff"),
        (lambda d: d["plan"].pop(), "plan[6].type", "must end with land"),
        (
            lambda d: d["plan"].insert(2, {"type": "takeoff", "altitude": 1}),
            "plan[2].type",
            "takeoff is only allowed as the first step",
        ),
        (
            lambda d: d["plan"].insert(2, {"type": "land"}),
            "plan[2].type",
            "land is only allowed as the last step",
        ),
        (
            lambda d: d["plan"].insert(
                7, {"type": "formation", "gammas": {3: [1, -1, 0]}, "with_next": True}
            ),
            "plan[7].with_next",
            "with_next needs a following goto or hold step",
        ),
        (
            lambda d: d["plan"][0].update(altitude=-1),
            "plan[0].altitude",
            "not above floor_z",
        ),
        (
            lambda d: d.update(environment={"ceiling_z": 1.5}),
            "plan[0].altitude",
            "not below ceiling_z",
        ),
        (
            lambda d: d["plan"][2].update(target=[0, 0, -0.5]),
            "plan[2].target",
            "not above floor_z",
        ),
        (
            lambda d: d["plan"][5]["gammas"].update({3: [1, -0.6, 0.3]}),
            "plan[7]",
            "landing needs γ with z = 0",
        ),
    ],
)
def test_semantic_messages(doc, edit, path, words):
    edit(doc)
    issues = _issues(doc)
    assert any(p == path and words in msg for p, msg in issues), issues


@pytest.mark.parametrize(
    "edit, loc, words",
    [
        (lambda d: d.update(version=2), ("version",), "1"),
        (lambda d: d["plan"][1].update(duration=0), ("plan", 1, "hold", "duration"), "greater"),
        (lambda d: d["plan"][1].update(duration=-2), ("plan", 1, "hold", "duration"), "greater"),
        (lambda d: d["plan"][1].update(type="jump"), ("plan", 1), "does not match"),
        (lambda d: d["team"].update(color="red"), ("team", "color"), "Extra"),
        (
            lambda d: d["safety"].update() if "safety" in d else d.update(safety={"separation": 0}),
            ("safety", "separation"),
            "greater",
        ),
        (
            lambda d: d.update(environment={"boxes": [{"lo": [0, 0, 0], "hi": [1, -1, 1]}]}),
            ("environment", "boxes", 0),
            "lo < hi",
        ),
        (
            lambda d: d.update(environment={"floor_z": 1, "ceiling_z": 0.5}),
            ("environment",),
            "above floor_z",
        ),
        (
            lambda d: d["plan"][2].update(target=[0, 1]),
            ("plan", 2, "goto", "target", 2),
            "required",
        ),
        (
            lambda d: d["plan"][2].update(target=[0, 1, float("nan")]),
            ("plan", 2, "goto", "target", 2),
            "finite",
        ),
    ],
)
def test_field_messages(doc, edit, loc, words):
    edit(doc)
    with pytest.raises(ValidationError) as e:
        Mission.model_validate(doc)
    errs = e.value.errors()
    assert any(tuple(x["loc"]) == loc and words in x["msg"] for x in errs), errs


def test_minimal_file_gives_only_ids():
    text = """
version: 1
team:
  drones: [{id: 1}, {id: 2}]
  formation: {2: [1.0, 0.0, 0.0]}
plan:
  - {type: takeoff, altitude: 1.5}
  - {type: land}
"""
    m = parse_mission(text, "min.yaml")
    assert m.ids == [1, 2] and m.leader_index == 0
    assert m.team_params().f_max.tolist() == [DroneParams().f_max] * 2
