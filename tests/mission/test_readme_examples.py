"""Every YAML snippet of mission_files/README.md is valid: complete missions (first line
``# example: complete``) load with the loader and compile, fragments are YAML mappings, and the
README's claims about its examples hold."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from groundstation.core.planning.reference import compile_plan
from groundstation.mission.loader import parse_mission
from groundstation.mission.schema import Mission
from groundstation.mission.validate import validate_text

README = Path(__file__).resolve().parents[2] / "mission_files" / "README.md"
BLOCKS = re.findall(r"```yaml\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)
COMPLETE = [b for b in BLOCKS if b.startswith("# example: complete")]
FRAGMENTS = [b for b in BLOCKS if not b.startswith("# example: complete")]


def test_readme_covers_every_section_and_step() -> None:
    assert len(COMPLETE) >= 3
    sections = set().union(*(yaml.safe_load(b).keys() for b in BLOCKS))
    assert set(Mission.model_json_schema()["properties"]) <= sections
    text = "".join(BLOCKS)
    for word in ("defaults", "boxes", "gusts", "blowers", "mocap", "with_next", "blend"):
        assert word in text
    for step in ("takeoff", "goto", "hold", "formation", "land"):
        assert f"type: {step}" in text


@pytest.mark.parametrize("k", range(len(COMPLETE)))
def test_complete_examples_load_and_compile(k: int) -> None:
    mission = parse_mission(COMPLETE[k], f"readme_{k}.yaml")
    assert isinstance(mission, Mission)
    assert compile_plan(mission).duration > 0


@pytest.mark.parametrize("k", range(len(FRAGMENTS)))
def test_fragments_are_yaml_mappings(k: int) -> None:
    data = yaml.safe_load(FRAGMENTS[k])
    assert isinstance(data, dict) and data


def test_fragments_are_valid_sections() -> None:
    """Each fragment naming top-level sections, merged into the shortest mission, still loads."""
    base = yaml.safe_load(COMPLETE[0])
    for frag in FRAGMENTS:
        data = yaml.safe_load(frag)
        doc = {**base, **data}
        parse_mission(yaml.safe_dump(doc), "merged.yaml")


def test_validator_verdicts_on_the_examples() -> None:
    assert validate_text(COMPLETE[0], "shortest.yaml").ok
    tour = validate_text(COMPLETE[1], "tour.yaml")
    assert tour.ok, [str(p) for p in tour.errors]
    swap = validate_text(COMPLETE[2], "swap.yaml")
    sep = [p for p in swap.errors if p.finding and p.finding.kind == "separation"]
    assert sep and sep[0].path == "plan[2]" and sep[0].line is not None
    assert "formation change 'swap' (plan[2])" in sep[0].message
    assert "drones 2 and 3 come 0.00 m apart (limit 0.80 m)" in sep[0].message
