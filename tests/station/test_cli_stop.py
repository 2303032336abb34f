"""``groundstation station`` stopped by Ctrl-C before it is ready: a clean exit, no traceback."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ctrl_c_while_waiting_for_the_simulation_clock(tmp_path: Path) -> None:
    log = tmp_path / "station.log"
    cmd = [
        str(Path(sys.executable).with_name("groundstation")),
        "station",
        "--lockstep",
        "--team",
        "q",
    ]
    cmd += ["--bus-listen", f"tcp/127.0.0.1:{_free_port()}", "--mocap", "none"]
    with log.open("w") as out:
        p = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while "waiting for the simulation clock" not in log.read_text():
            assert p.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        os.killpg(p.pid, signal.SIGINT)
        rc = p.wait(30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    text = log.read_text()
    assert rc == 0 and "Traceback" not in text, text
