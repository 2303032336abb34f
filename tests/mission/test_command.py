"""`groundstation mission` sub-commands."""

from __future__ import annotations

import json
from pathlib import Path

from groundstation.cli import main

EXP1 = Path(__file__).resolve().parents[2] / "mission_files" / "paper_exp1_dynamic_formation.yaml"


def test_schema_prints_json_schema(capsys):
    assert main(["mission", "schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["title"] == "groundstation mission"
    assert {"version", "team", "plan"} <= set(schema["required"])


def test_check_and_phases(capsys, tmp_path):
    assert main(["mission", "check", str(EXP1)]) == 0
    assert "ok (3 drones" in capsys.readouterr().out
    assert main(["mission", "phases", str(EXP1)]) == 0
    out = capsys.readouterr().out
    assert "hover_start stationary" in out and "duration 116" in out
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nteam: {drones: [{id: 1}]}\nplan:\n  - {type: hold, duration: 0}\n")
    assert main(["mission", "check", str(bad)]) == 1
    assert "line 4" in capsys.readouterr().err
