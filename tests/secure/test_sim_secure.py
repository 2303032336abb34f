"""``groundstation sim MISSION --secure [DIR]``: its checks of DIR against the run (fast), and the
whole simulated stack flying a mission on the secure bus (slow)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation import secure
from groundstation.cli import main
from tests.e2e.conftest import free_tcp_port
from tests.sitl.conftest import free_base_port

MISSION = Path(__file__).resolve().parents[1] / "e2e" / "missions" / "exp1_short.yaml"
EXE = str(Path(sys.executable).parent / "groundstation")


@pytest.mark.parametrize(
    ("init", "extra", "message"),
    [
        ({"team": "other"}, [], "give --team other"),
        ({"drones": [1, 2]}, [], "groundstation secure add"),
        ({"sitl": False}, [], "no sitl role"),
        ({"auth": "usrpwd"}, [], "the console and --fly"),
        ({"auth": "usrpwd"}, ["--fly"], "the console and --fly"),
    ],
)
def test_sim_secure_refuses_a_directory_that_does_not_fit(tmp_path, capsys, init, extra, message):
    d = tmp_path / "bus"
    secure.init(d, **{"drones": [1, 2, 3], **init})
    no_console = ["--no-console"] if "--fly" in extra else []
    argv = ["sim", str(MISSION), "--secure", str(d), *extra, *no_console]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_sim_secure_refuses_a_missing_directory(tmp_path, capsys) -> None:
    assert main(["sim", str(MISSION), "--secure", str(tmp_path / "nope")]) == 2
    assert "groundstation secure init" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_sim_secure_flies_a_mission_on_the_secure_bus(tmp_path) -> None:
    """The whole stack (station, SITL, three companions) in lockstep on a fresh secure directory
    (``--secure`` without DIR) flies the short experiment 1 from preflight to LANDED and removes
    its directory; nothing is refused on the way (every allowed flow is allowed)."""
    argv = [
        EXE,
        "sim",
        str(MISSION),
        "--secure",
        "--fly",
        "--lockstep",
        "--no-console",
        "--record",
        str(tmp_path / "flights"),
        "--bus-port",
        str(free_tcp_port()),
        "--base-port",
        str(free_base_port(3)),
        "--natnet-port",
        str(free_base_port(1) + 1),
    ]
    env_tmp = tmp_path / "tmp"
    env_tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(env_tmp)}
    p = subprocess.run(argv, capture_output=True, text=True, timeout=220, env=env)
    log = p.stdout + p.stderr
    (tmp_path / "sim.log").write_text(log)
    assert p.returncode == 0, log[-4000:]
    assert "secure bus:" in log and "(tls, access control on" in log
    assert "LANDED" in log
    assert list(env_tmp.iterdir()) == []  # the temporary secure directory is gone
