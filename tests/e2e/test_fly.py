"""``groundstation fly`` as a process: the whole chain with no Python test code in the loop."""

from __future__ import annotations

import time

import pytest

from tests.e2e.conftest import MISSIONS, start_companion, start_sitl


@pytest.mark.slow
def test_fly_command_flies_the_short_mission(procs, ports):
    mission = MISSIONS / "exp1_short.yaml"
    fly = procs.start(
        "fly", "fly", str(mission), "--bus-listen", ports.hub, "--team", "flycmd", "--wait", "90"
    )
    time.sleep(1.0)
    start_sitl(procs, ports, mission, "flycmd")
    for i in (1, 2, 3):
        start_companion(procs, ports, i, "flycmd", mission)
    try:
        rc = fly.popen.wait(150)
    except Exception:
        pytest.fail("fly did not finish\n" + procs.report())
    out = fly.log.read_text()
    print(out)
    assert rc == 0, procs.report()
    assert "force control on" in out and "landed" in out
