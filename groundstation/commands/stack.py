"""``groundstation stack MISSION``: the whole simulated flight stack in one command.

Starts, as separate processes on loopback, exactly what would run in the lab:

- ``groundstation sitl MISSION`` — the ArduPilot-style flight controllers on the physics world,
  publishing mocap poses on the bus;
- ``groundstation companion --id i`` for every drone — the paper's force loop and observer,
  talking MAVLink to its flight controller;
- ``groundstation fly MISSION`` — the bus hub standing in for the ground station: take-off,
  the mission's references in real time, landing.

Every line a process prints is prefixed with its name. The stack ends when ``fly`` ends (or on
Ctrl-C, which makes ``fly`` land the team first); then the companions and the SITL are stopped.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", type=Path, help="mission file (YAML or JSON)")
    p.add_argument("--hub", default="tcp/127.0.0.1:7447", help="Zenoh endpoint of the hub (fly)")
    p.add_argument("--team", default="team1", help="team name in the bus keys")
    p.add_argument("--base-port", type=int, default=14550, help="UDP port of vehicle 1's GCS link")
    p.add_argument(
        "--startup-timeout", type=float, default=90.0, help="s to wait for every process to start"
    )


class _Proc:
    def __init__(self, name: str, argv: list[str]) -> None:
        self.name = name
        self.popen = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,  # Ctrl-C reaches only us; we stop children in order
        )
        self._pump = threading.Thread(target=self._relay, daemon=True)
        self._pump.start()

    def _relay(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            sys.stdout.write(f"[{self.name}] {line}")
            sys.stdout.flush()

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.popen.pid, sig)

    def stop(self, timeout: float = 5.0) -> None:
        self.signal(signal.SIGINT)
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            self.popen.wait(timeout)
        self._pump.join(1.0)


def run(args: argparse.Namespace) -> int:
    from groundstation.mission import MissionError, load_mission

    try:
        mission = load_mission(args.mission)
    except MissionError as e:
        print(f"error: {args.mission} is not a valid mission:\n{e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: cannot read {args.mission}: {e.strerror or e}", file=sys.stderr)
        return 2
    exe = Path(sys.executable).parent / "groundstation"
    exe_argv = [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.cli"]
    bus = ["--bus-connect", args.hub, "--team", args.team]
    procs: list[_Proc] = []
    try:
        # The hub first, so that the others find it; it waits for the companions.
        fly = _Proc(
            "fly",
            [*exe_argv, "fly", str(args.mission), "--bus-listen", args.hub, "--team", args.team,
             "--wait", str(args.startup_timeout)],
        )  # fmt: skip
        procs.append(fly)
        time.sleep(0.5)
        procs.append(
            _Proc(
                "sitl",
                [*exe_argv, "sitl", str(args.mission), "--base-port", str(args.base_port), *bus],
            )
        )
        for i, did in enumerate(mission.ids):
            fc = f"udpout:127.0.0.1:{args.base_port + 1 + 10 * i}"
            argv = [*exe_argv, "companion", "--id", str(did), "--mission", str(args.mission)]
            procs.append(_Proc(f"companion {did}", [*argv, "--fc", fc, *bus]))
        try:
            rc = fly.popen.wait()
        except KeyboardInterrupt:
            print("[stack] Ctrl-C: landing the team", flush=True)
            fly.signal(signal.SIGINT)
            rc = fly.popen.wait(60)
        return rc
    finally:
        for p in reversed(procs):
            p.stop()
