"""`groundstation stack`: the README's main job, one command starting every process."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

MISSION = Path(__file__).parent / "missions" / "exp1_short.yaml"
EXE = str(Path(sys.executable).parent / "groundstation")


@pytest.mark.slow
def test_stack_flies_a_mission_and_stops_every_process() -> None:
    out = subprocess.run(
        [EXE, "stack", str(MISSION), "--hub", "tcp/127.0.0.1:17447", "--base-port", "24550"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    assert "[fly]" in log and "landed" in log, log[-3000:]
    assert "[sitl] stopped after" in log and " 0 overruns" in log, log[-3000:]
    assert "force control on" in log  # every companion came up and took over its drone
