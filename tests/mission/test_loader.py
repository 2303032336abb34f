"""Loader: line numbers for bad fields (YAML and JSON), syntax errors, fuzzing, files on disk."""

from __future__ import annotations

import json
import string
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from groundstation.mission.errors import MissionError
from groundstation.mission.loader import load_mission, parse_mission
from groundstation.mission.schema import Mission

FILES = Path(__file__).resolve().parents[2] / "mission_files"

YAML_TEXT = """\
version: 1
team:
  drones:
    - id: 1
    - id: 2
    - id: 3
  formation:
    2: [1.0, 0.6, 0.0]
    3: [1.0, -0.6, 0.0]
plan:
  - type: takeoff
    altitude: 1.8
  - type: hold
    duration: 4
  - type: formation
    gammas:
      2: [1.6, 0.9, 0.0]
    blend: 3
  - type: land
"""


def _one(text: str, filename: str):
    with pytest.raises(MissionError) as e:
        parse_mission(text, filename)
    return e.value.issues


def test_valid_yaml_parses():
    m = parse_mission(YAML_TEXT, "ok.yaml")
    assert m.ids == [1, 2, 3] and len(m.plan) == 4


def test_yaml_bad_field_line():
    text = YAML_TEXT.replace("duration: 4", "duration: -4")
    (issue,) = _one(text, "bad.yaml")
    assert issue.path == "plan[1].duration"
    assert issue.line == 14 and "greater than 0" in issue.message


def test_yaml_unknown_field_and_bad_vector_lines():
    text = YAML_TEXT.replace("    blend: 3\n", "    blend: 3\n    colour: red\n").replace(
        "2: [1.6, 0.9, 0.0]", "2: [1.6, oops, 0.0]"
    )
    issues = {i.path: i for i in _one(text, "bad.yml")}
    assert issues["plan[2].colour"].line == 19
    assert "unknown field" in issues["plan[2].colour"].message
    assert issues["plan[2].gammas.2[1]"].line == 17


def test_yaml_semantic_error_line():
    text = YAML_TEXT.replace("      2: [1.6, 0.9, 0.0]", "      1: [1.6, 0.9, 0.0]")
    (issue,) = _one(text, "bad.yaml")
    assert issue.path == "plan[2].gammas.1" and "leader" in issue.message
    assert issue.line == 17


def test_yaml_missing_field_points_at_parent():
    text = YAML_TEXT.replace("    altitude: 1.8\n", "")
    (issue,) = _one(text, "bad.yaml")
    assert issue.path == "plan[0].altitude" and "required" in issue.message
    assert issue.line == 11


def test_json_bad_field_line():
    doc = yaml.safe_load(YAML_TEXT)
    doc["plan"][1]["duration"] = "long"
    text = json.dumps(doc, indent=2)
    (issue,) = _one(text, "bad.json")
    assert issue.path == "plan[1].duration"
    want = next(k for k, line in enumerate(text.splitlines(), 1) if '"long"' in line)
    assert issue.line == want


def test_json_semantic_error_line():
    doc = yaml.safe_load(YAML_TEXT)
    doc["team"]["leader"] = 9
    text = json.dumps(doc, indent=1)
    (issue,) = _one(text, "bad.json")
    want = next(k for k, line in enumerate(text.splitlines(), 1) if '"leader"' in line)
    assert issue.path == "team.leader" and issue.line == want


def test_yaml_syntax_error_line_and_column():
    text = "version: 1\nteam:\n  drones: [1, 2\nplan: []\n"
    (issue,) = _one(text, "bad.yaml")
    assert "YAML syntax error" in issue.message
    assert issue.line == 4 and issue.column == 5

    text = "version: 1\nteam:\n  leader: 1\n   drones: []\n"
    (issue,) = _one(text, "bad.yaml")
    assert issue.line == 4 and issue.column is not None


def test_json_syntax_error_line_and_column():
    (issue,) = _one('{\n  "version": 1,\n  "team": {,}\n}', "bad.json")
    assert "JSON syntax error" in issue.message and (issue.line, issue.column) == (3, 12)


def test_non_mapping_document():
    (issue,) = _one("- 1\n- 2\n", "list.yaml")
    assert "mapping" in issue.message
    assert "problem" in str(MissionError([issue], "list.yaml"))


def test_unreadable_file(tmp_path):
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "missing.yaml")


@pytest.mark.parametrize("name", ["paper_exp1_dynamic_formation.yaml", "paper_exp2_wind.yaml"])
def test_mission_files_load(name):
    m = load_mission(FILES / name)
    assert m.ids == [1, 2, 3] and m.team.leader == 1
    assert m.environment().floor_z == 0.0
    wind = m.wind()
    if "wind" in name:
        (b,) = wind.blowers
        assert (b.speed_min, b.speed_max) == (3.0, 7.0)
        assert b.direction[0] > 0.5 and b.direction[1] > 0.5
    else:
        assert wind.blowers == ()


def test_environment_conversion(doc):
    doc["environment"] = {
        "ceiling_z": 2.0,
        "boxes": [
            {"name": "wall", "lo": [0, -1, 0], "hi": [0.3, 1, 0.8]},
            {"lo": [1, 1, 0], "hi": [2, 2, 1]},
        ],
    }
    env = Mission.model_validate(doc).environment()
    assert env.ceiling_z == 2.0 and [b.name for b in env.boxes] == ["wall", "environment.boxes[1]"]
    assert env.boxes[0].hi == (0.3, 1.0, 0.8)


# --- fuzzing: anything in, a Mission or a MissionError out ---------------------------------------

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.sampled_from(["takeoff", "goto", "hold", "formation", "land", "1", "2"]),
)
_keys = st.one_of(
    st.sampled_from(
        [
            "version",
            "team",
            "plan",
            "drones",
            "id",
            "leader",
            "formation",
            "type",
            "altitude",
            "target",
            "duration",
            "gammas",
            "blend",
            "with_next",
            "wind",
            "environment",
            "boxes",
        ]
    ),
    st.integers(0, 4),
    st.text(max_size=5),
)
_docs = st.recursive(
    _scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(_keys, inner, max_size=5)),
    max_leaves=25,
)


def _mutate(data, path, value):
    node = data
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            yield from _paths(v, (*prefix, k))


_BASE = yaml.safe_load(YAML_TEXT)
_BASE_PATHS = [p for p in _paths(_BASE) if p]


def _check(text: str, filename: str) -> None:
    try:
        m = parse_mission(text, filename)
    except MissionError as e:
        assert e.issues and all(isinstance(i.message, str) for i in e.issues)
        for i in e.issues:
            assert i.line is None or i.line >= 1
    else:
        assert isinstance(m, Mission)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet=string.printable + "äγ\t", max_size=200))
def test_fuzz_random_text(text):
    _check(text, "fuzz.yaml")
    _check(text, "fuzz.json")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_docs)
def test_fuzz_random_documents(data):
    _check(yaml.safe_dump(data), "fuzz.yaml")
    _check(json.dumps(data, allow_nan=True), "fuzz.json")


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_BASE_PATHS), _docs, st.booleans())
def test_fuzz_mutated_valid_mission(path, value, as_json):
    import copy

    data = copy.deepcopy(_BASE)
    _mutate(data, path, value)
    if as_json:
        _check(json.dumps(data, allow_nan=True, default=str), "fuzz.json")
    else:
        _check(yaml.safe_dump(data), "fuzz.yaml")


@settings(max_examples=80, deadline=None)
@given(st.integers(0, len(YAML_TEXT) - 1), st.integers(1, 20))
def test_fuzz_truncated_and_spliced_text(cut, width):
    _check(YAML_TEXT[:cut] + YAML_TEXT[cut + width :], "fuzz.yaml")
    _check(YAML_TEXT[:cut], "fuzz.yml")


# --- source map: field paths -> (line, column) ---------------------------------------------------


def test_source_map_yaml_and_json():
    from groundstation.mission.loader import parse_mission_with_positions, source_map

    m, pos = parse_mission_with_positions(YAML_TEXT, "m.yaml")
    assert isinstance(m, Mission)
    lines = YAML_TEXT.splitlines()
    assert pos.get(("plan", 2)) == (15, 5)  # the item starts at its first key
    assert lines[15 - 1].strip() == "- type: formation"
    assert pos.get(("plan", 2, "gammas")) == (16, 5)
    assert pos.get(("plan", 2, "gammas", 2)) == (17, 7)  # YAML int key found by its text
    assert pos.get(("team", "formation")) == (7, 3)
    assert pos.get(("plan", 2, "colour")) is None and ("plan", 9) not in pos
    assert pos.locate(("plan", 2, "colour")) == (15, 5)  # a missing field points at its parent
    text = json.dumps(yaml.safe_load(YAML_TEXT), indent=1)
    jl = text.splitlines()
    _, jpos = parse_mission_with_positions(text, "m.json")
    line, col = jpos.get(("plan", 2, "gammas", "2"))
    assert jl[line - 1][col - 1 :].startswith('"2"')
    line, col = jpos.get(("plan", 1))
    assert jl[line - 1][col - 1] == "{"
    # no validation needed for a map, and a broken file gives an empty one
    assert source_map("version: 1\nplan: [{type: goto}]\n").get(("plan", 0, "type")) == (2, 9)
    assert not source_map("version: [1\n") and source_map("x: [1\n").locate(("x",)) == (None, None)


def test_load_mission_with_positions(tmp_path):
    from groundstation.mission.loader import load_mission_with_positions

    p = tmp_path / "m.yaml"
    p.write_text(YAML_TEXT)
    m, pos = load_mission_with_positions(p)
    assert len(m.plan) == 4 and pos.get(("plan", 3)) == (19, 5)
    with pytest.raises(MissionError):
        load_mission_with_positions(tmp_path / "missing.yaml")
