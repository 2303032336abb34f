"""``groundstation log info|export|check`` as a user runs them (through the CLI's main)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.cli import main
from groundstation.recorder import Recorder
from tests.recorder.conftest import SETPOINT, T0, write_every_topic

S = 1_000_000_000


@pytest.fixture
def flight(tmp_path: Path) -> Path:
    """10 s of poses at 10 Hz for two drones with a 2.5 s hole in drone 2's, and one of each."""
    path = tmp_path / "flight.mcap"
    with Recorder(path, chunk_size=2048) as rec:
        write_every_topic(rec)
        for k in range(100):
            t = T0 + k * S // 10
            rec.pose_in(1, t, (0.1 * k, 0.0, 1.0))
            if not 30 <= k < 55:
                rec.pose_in(2, t, (0.1 * k, 1.0, 1.0))
    return path


def test_info_lists_topics_counts_duration_and_gaps(flight: Path, capsys) -> None:
    assert main(["log", "info", str(flight)]) == 0
    out = capsys.readouterr().out
    assert "complete" in out and "9.900 s" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("/drone/2/pose_in"))
    count, _rate, span, gaps = line.split()[1:5]
    assert (count, span, gaps) == ("75", "9.900", "1")
    assert "gap on /drone/2/pose_in: 2.600 s at +2.900 s" in out
    assert "metadata" not in out
    assert main(["log", "info", str(flight), "--json", "--gap", "0.05"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["complete"] and doc["messages"] == 17 + 100 + 75
    t1 = doc["topics"]["/drone/1/pose_in"]
    # drone 1: 100 at 10 Hz and the one of write_every_topic (at T0 too)
    assert t1["count"] == 101 and t1["rate_hz"] == pytest.approx(100 / 9.9)
    assert len(t1["gaps"]) == 99
    # --gap 0.05 s: every 0.1 s step of drone 2's is a gap now
    assert len(doc["topics"]["/drone/2/pose_in"]["gaps"]) == 74
    assert doc["topics"]["/scene"]["schema"] == "foxglove.SceneUpdate"


def test_export_writes_one_flat_table_per_topic(flight: Path, tmp_path: Path, capsys) -> None:
    out_dir = tmp_path / "csv"
    assert main(["log", "export", str(flight), "--csv", str(out_dir)]) == 0
    assert "18 tables" in capsys.readouterr().out
    names = sorted(p.name for p in out_dir.iterdir())
    assert "drone.1.pose_in.csv" in names and "station.api.csv" in names and len(names) == 18
    with open(out_dir / "drone.2.pose_in.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 75
    cols = list(rows[0])
    assert cols[:2] == ["log_time_ns", "log_time_s"]
    assert "pose.position.x" in cols and "pose.orientation.w" in cols
    last = rows[-1]
    assert float(last["pose.position.x"]) == pytest.approx(9.9)
    assert float(last["log_time_s"]) == pytest.approx(9.9, abs=1e-6)
    with open(out_dir / "drone.1.setpoint.csv", newline="") as f:
        (sp,) = list(csv.DictReader(f))
    assert [float(sp[f"pos.{i}"]) for i in range(3)] == list(SETPOINT.pos)
    assert math.isclose(float(sp["t"]), SETPOINT.t, rel_tol=1e-15)  # the message's own t


def test_check_salvages_a_truncated_file_and_repairs_it(flight: Path, tmp_path: Path, capsys):
    assert main(["log", "check", str(flight)]) == 0
    assert "complete, 192 messages" in capsys.readouterr().out
    cut = tmp_path / "cut.mcap"
    data = flight.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    fixed = tmp_path / "fixed.mcap"
    assert main(["log", "check", str(cut), "--out", str(fixed)]) == 1
    out = capsys.readouterr().out
    assert "TRUNCATED" in out and "stopped:" in out
    n = int(out.split("TRUNCATED, ")[1].split()[0])
    assert 0 < n < 192
    with open(fixed, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == n
    assert main(["log", "check", str(fixed)]) == 0
    assert f"complete, {n} messages" in capsys.readouterr().out
    assert main(["log", "info", str(cut)]) == 0  # info reads a truncated file too
    assert "TRUNCATED" in capsys.readouterr().out


@pytest.mark.parametrize("action", [["info"], ["check"], ["export", "--csv", "x"]])
def test_missing_and_foreign_files_exit_2(action: list[str], tmp_path: Path, capsys) -> None:
    assert main(["log", action[0], str(tmp_path / "none.mcap"), *action[1:]]) == 2
    assert "no such file" in capsys.readouterr().err
    text = tmp_path / "notes.txt"
    text.write_text("not a recording\n")
    assert main(["log", action[0], str(text), *action[1:]]) == 2
    assert "is not an MCAP file" in capsys.readouterr().err


def test_usage_errors(flight: Path, capsys) -> None:
    assert main(["log"]) == 2
    assert "usage" in capsys.readouterr().err
    assert main(["log", "check", str(flight), "--out", str(flight)]) == 2
    assert main(["log", "info", str(flight), "--gap", "0"]) == 2
    with pytest.raises(SystemExit):
        main(["log", "export", str(flight)])  # --csv is required
    with pytest.raises(SystemExit) as e:
        main(["log", "info", "--help"])
    assert e.value.code == 0 and "gaps between consecutive messages" in capsys.readouterr().out
