"""`groundstation evaluate`: the report, metrics.json, plots and errors a user sees."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.cli import main

EXP3A = Path(__file__).resolve().parents[2] / "mission_files" / "paper_exp3a_vertical_slit.yaml"


def test_evaluate_writes_metrics_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    rc = main(["evaluate", str(EXP3A), "--seed", "3", "--out", str(out), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "controller paper" in text and "payload: min clearance" in text
    m = json.loads((out / "metrics.json").read_text())
    for key in ("sim_seconds", "wall_seconds", "controller", "seed", "collisions", "drones"):
        assert key in m
    assert m["seed"] == 3 and m["controller"] == "paper" and m["collisions"] == []
    assert set(m["drones"]) == {"1", "2", "3"}
    for d in m["drones"].values():
        assert {"rms_error_m", "max_error_m", "steady_state_alt_error_m"} <= set(d)
        assert 0 < d["rms_error_m"] <= d["max_error_m"] < 0.1
    assert 0 < m["wall_seconds"] < m["sim_seconds"]
    for name in ("tracking.png", "errors.png", "disturbances.png", "payload.png"):
        assert (out / name).stat().st_size > 10_000


def test_evaluate_refuses_a_bad_mission(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nteam: {leader: 7}\nplan: []\nsurprise: 1\n")
    assert main(["evaluate", str(bad), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "not a valid mission" in err and "surprise" in err and "line 4" in err


def test_evaluate_missing_file(capsys: pytest.CaptureFixture) -> None:
    assert main(["evaluate", "/nonexistent/mission.yaml", "--no-progress"]) == 2
    assert "cannot read" in capsys.readouterr().err
