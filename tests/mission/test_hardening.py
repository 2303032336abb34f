"""Hostile mission files (issue 13): alias bombs, duplicate keys, loose types, oversize text.

Each attack was reproduced against the loader before the fix: the alias bomb hung the line-number
walk, duplicate keys and ``mass: true`` were accepted silently. Now each is refused with a
line-numbered issue that names the limit, the key or the type.
"""

from __future__ import annotations

import json
import textwrap
import time
from pathlib import Path

import pytest

from groundstation.mission.errors import MissionError, MissionIssue
from groundstation.mission.limits import Limits
from groundstation.mission.loader import load_mission, parse_mission, source_map

ROOT = Path(__file__).resolve().parents[2]
MISSION = (ROOT / "tests" / "e2e" / "missions" / "exp1_short.yaml").read_text()


def _issues(text: str, filename: str = "m.yaml", **kw) -> list[MissionIssue]:
    with pytest.raises(MissionError) as e:
        parse_mission(text, filename, **kw)
    return e.value.issues


def _line_of(text: str, needle: str, start: int = 1) -> int:
    lines = text.splitlines()
    return next(k for k in range(start, len(lines) + 1) if needle in lines[k - 1])


# --- alias bombs and other limits ----------------------------------------------------------------


def billion_laughs(levels: int = 9, width: int = 9) -> str:
    """The classic: every level repeats the previous one ``width`` times (9^9 nodes)."""
    text = "a: &a [" + ",".join(["lol"] * width) + "]\n"
    for k in range(1, levels):
        prev, name = chr(ord("a") + k - 1), chr(ord("a") + k)
        text += f"{name}: &{name} [" + ",".join([f"*{prev}"] * width) + "]\n"
    return text


@pytest.mark.timeout(20)
def test_alias_bomb_is_refused_at_once() -> None:
    bomb = billion_laughs()
    assert len(bomb.encode()) < 340  # the issue's 332-byte attack
    t0 = time.perf_counter()
    (issue,) = _issues(bomb)
    assert time.perf_counter() - t0 < 0.5  # it hung the loader before the fix
    assert "max_nodes" in issue.message and "100000" in issue.message
    assert issue.line == 6  # f: the first level beyond 100 000 expanded nodes
    # the same bomb as the value of a real field, and through the validator's source map
    nested = "name: x\ndescription:\n" + textwrap.indent(billion_laughs(6), "  ")
    (issue,) = _issues(MISSION.replace("name: exp1_short\n", nested))
    assert "max_nodes" in issue.message and issue.line == _line_of(MISSION, "name:") + 7
    assert not source_map(bomb)


def test_alias_count_limit() -> None:
    text = "v: &v 1.0\nxs: [" + ", ".join(["*v"] * 70) + "]\n"
    (issue,) = _issues(text)
    assert "more than 64 YAML aliases (max_aliases)" in issue.message
    assert issue.line == 2 and issue.column == text.splitlines()[1].index("*v") + 1 + 64 * 4
    parse_ok = MISSION.replace("payload: {mass: 0.3}", "payload: &p {mass: 0.3}\nx: *p")
    assert "unknown field" in str(_issues(parse_ok))  # a few aliases are fine, x is not a field


def test_recursive_alias() -> None:
    (issue,) = _issues("a: &a [1, *a]\n")
    assert "recursive alias" in issue.message and issue.line == 1 and issue.column == 11


def test_depth_limit_yaml_and_json() -> None:
    deep = "x: " + "[" * 40 + "]" * 40 + "\n"
    (issue,) = _issues(deep)
    assert "max_depth" in issue.message and issue.line == 1
    # an alias that lands a deep node deeper counts its expansion
    nested = "a: &a " + "[" * 20 + "]" * 20 + "\nb: " + "[" * 15 + "*a" + "]" * 15 + "\n"
    (issue,) = _issues(nested)
    assert "max_depth" in issue.message and issue.line == 2
    (issue,) = _issues('{\n "x":\n ' + "[" * 5000 + "]" * 5000 + "}", "m.json")
    assert "max_depth" in issue.message and issue.line == 3


def test_node_limit_json() -> None:
    text = '{"x": [' + ",".join(["0"] * 200) + "]}"
    (issue,) = _issues(text, "m.json", limits=Limits(max_nodes=100))
    assert "max_nodes" in issue.message and issue.line == 1


def test_time_limit() -> None:
    (issue,) = _issues(MISSION, limits=Limits(timeout=-1.0))
    assert "timeout" in issue.message and issue.line == _line_of(MISSION, "version: 1")


# --- duplicate keys ------------------------------------------------------------------------------


def test_duplicate_key_names_both_lines() -> None:
    text = MISSION.replace("  max_speed: 1.5\n", "  max_speed: 1.5\n  max_speed: 40\n")
    first = _line_of(text, "max_speed: 1.5")
    (issue,) = _issues(text)
    assert issue.path == "safety.max_speed" and issue.line == first + 1
    assert f"duplicate key 'max_speed': first at line {first}, again at line {first + 1}" in str(
        issue
    )


def test_duplicate_sections_drone_ids_and_flow_keys() -> None:
    text = MISSION + "safety: {max_speed: 40}\n"
    (issue,) = _issues(text)
    assert issue.path == "safety" and f"first at line {_line_of(text, 'safety:')}" in issue.message
    text = MISSION.replace("    3: [1.0, -0.6, 0.0]\n", "    2: [1.0, -0.6, 0.0]\n")
    (issue,) = _issues(text)
    assert issue.path == "team.formation.2" and issue.line == _line_of(text, "2: [1.0, -0.6")
    text = MISSION.replace("{mass: 0.3}", "{mass: 0.3, mass: 3}")
    (issue,) = _issues(text)
    assert (
        issue.path == "payload.mass" and issue.column == text.splitlines()[16].index("mass: 3") + 1
    )
    # keys equal as values are one key (the mapping would keep the last)
    text = MISSION.replace("    3: [1.0, -0.6, 0.0]\n", "    0x2: [1.0, -0.6, 0.0]\n")
    assert "duplicate key '0x2'" in str(_issues(text))


def test_merge_keys_may_be_overridden() -> None:
    text = MISSION.replace(
        "payload: {mass: 0.3}", "_p: &p {mass: 0.5}\npayload: {<<: *p, mass: 0.3}"
    ).replace("_p:", "description2:")
    (issue,) = _issues(text)  # only the unknown field: the merged key's override is no duplicate
    assert issue.path == "description2" and "unknown field" in issue.message


def test_duplicate_key_json() -> None:
    doc = json.dumps(__import__("yaml").safe_load(MISSION), indent=1)
    text = doc.replace('"max_speed": 1.5,', '"max_speed": 1.5,\n  "max_speed": 40,')
    first = _line_of(text, '"max_speed": 1.5')
    (issue,) = _issues(text, "m.json")
    assert issue.path == "safety.max_speed" and issue.line == first + 1
    assert f"first at line {first}, again at line {first + 1}" in issue.message


# --- strict types --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "path", "message"),
    [
        (
            "{mass: 0.3}",
            "{mass: true}",
            "payload.mass",
            "got the bool true (a bool is not a number)",
        ),
        ("{mass: 0.3}", "{mass: '0.3'}", "payload.mass", "got the string '0.3'"),
        ("{id: 2}", "{id: true}", "team.drones[1].id", "expected an integer, got the bool true"),
        ("{id: 2}", "{id: 2.0}", "team.drones[1].id", "expected an integer, got the float 2.0"),
        ("version: 1", "version: true", "version", "expected an integer, got the bool true"),
        ("start: [-0.75, -1.0]", "start: [-0.75, no]", "team.start[1]", "got the bool false"),
        ("blend: 5", "blend: 5\n    with_next: 1", "plan[4].with_next", "expected true or false"),
        ("altitude: 1.8", "altitude: '1.8'", "plan[0].altitude", "expected a number"),
    ],
)
def test_strict_types(old: str, new: str, path: str, message: str) -> None:
    text = MISSION.replace(old, new, 1)
    (issue,) = _issues(text)
    assert issue.path == path and message in issue.message
    assert issue.line == _line_of(text, new.split("\n")[-1].strip())


def test_ints_are_numbers_and_json_keys_are_ids() -> None:
    m = parse_mission(MISSION.replace("{mass: 0.3}", "{mass: 2}"), "m.yaml")
    assert m.payload.mass == 2.0 and isinstance(m.payload.mass, float)
    doc = __import__("yaml").safe_load(MISSION)
    m = parse_mission(json.dumps(doc), "m.json")  # "2": [...] keys are drone ids in JSON
    assert set(m.team.formation) == {2, 3}


# --- size ----------------------------------------------------------------------------------------


def test_size_limit_text(tmp_path: Path) -> None:
    (issue,) = _issues(MISSION + "#" * (1 << 20))
    assert f"is {len(MISSION) + (1 << 20)} bytes; the limit is 1048576 bytes" in issue.message
    (issue,) = _issues(MISSION, max_bytes=100)
    assert "max_bytes" in issue.message
    (issue,) = _issues("# " + "γ" * 60 + "\n", max_bytes=100)  # UTF-8 bytes, not characters
    assert "is 123 bytes" in issue.message
    assert parse_mission(MISSION, "m.yaml", max_bytes=len(MISSION)).name == "exp1_short"


def test_size_limit_file(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    p.write_text(MISSION + "#" * 5000)
    with pytest.raises(
        MissionError, match=r"(?s)big.yaml: 1 problem.*bytes; the limit is 4096"
    ) as e:
        load_mission(p, max_bytes=4096)
    assert f"is {p.stat().st_size} bytes" in str(e.value)
    with pytest.raises(MissionError, match="the limit is 4096"):
        load_mission("/dev/zero", max_bytes=4096)  # never read to the end
    with pytest.raises(MissionError, match="cannot read the file: embedded null byte"):
        load_mission("m\x00.yaml")  # a ValueError escaped before


# --- every mission in the repository still loads -------------------------------------------------


@pytest.mark.parametrize(
    "path",
    sorted((ROOT / "mission_files").glob("*.yaml")) + sorted(ROOT.glob("tests/**/missions/*")),
    ids=lambda p: p.name,
)
def test_repository_missions_load(path: Path) -> None:
    assert load_mission(path).plan


def test_validator_applies_the_limits(tmp_path: Path) -> None:
    from groundstation.mission.validate import validate_file, validate_text

    p = tmp_path / "big.yaml"
    p.write_text(MISSION + "#" * 5000)
    (err,) = validate_file(p, max_bytes=4096).errors
    assert err.source == "schema" and "max_bytes" in err.message
    (err,) = validate_text(billion_laughs()).errors
    assert "max_nodes" in err.message and err.line == 6
    (issue,) = _issues(json.dumps({"version": 1}), "m.json", limits=Limits(timeout=-1.0))
    assert "timeout" in issue.message and issue.line == 1
