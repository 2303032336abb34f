"""``groundstation fly`` and ``groundstation stack`` as processes: the whole chain with no Python
test code in the loop."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.e2e.conftest import MISSIONS
from tests.e2e.stack import start_stack
from tests.sitl.conftest import free_base_port

EXE = str(__import__("pathlib").Path(sys.executable).parent / "groundstation")


@pytest.mark.slow
def test_fly_command_flies_the_short_mission_through_the_station(procs, ports):
    mission = MISSIONS / "exp1_short.yaml"
    stack = start_stack(procs, ports, mission, "flycmd")
    fly = procs.start("fly", "fly", str(mission), "--endpoint", stack.endpoint, "--team", "flycmd")
    try:
        rc = fly.popen.wait(180)
    except subprocess.TimeoutExpired:
        pytest.fail("fly did not finish\n" + procs.report())
    out = fly.log.read_text()
    print(out)
    assert rc == 0, procs.report()
    assert "force control on" in out and "LANDED: every drone disarmed" in out


@pytest.mark.slow
def test_stack_alias_flies_a_mission_and_stops_every_process(ports) -> None:
    natnet = free_base_port(1) + 1
    out = subprocess.run(
        [
            EXE,
            "stack",
            str(MISSIONS / "exp1_short.yaml"),
            "--bus-port",
            str(ports.bus),
            "--base-port",
            str(ports.mav_base),
            "--natnet-port",
            str(natnet),
            "--no-console",
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    assert "LANDED: every drone disarmed" in log, log[-3000:]
    assert "[sitl] stopped after" in log and " 0 overruns" in log, log[-3000:]
