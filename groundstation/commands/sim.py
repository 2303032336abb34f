"""``groundstation sim MISSION``: the whole simulated stack on loopback, driven through the station.

Starts, as separate processes, exactly what would run in the lab:

- ``groundstation station`` — the ground-station service, the bus hub, with mocap over NatNet;
- ``groundstation sitl MISSION --mocap natnet:PORT`` — ArduPilot-style flight controllers on the
  physics world, streaming the world's rigid bodies as NatNet frames (noise, latency, dropouts);
- ``groundstation companion --id i`` per drone — the paper's force loop and observer.

Then it prints the client endpoint and waits: drive the team from a script
(``examples/fly_mission.py``), a notebook (``groundstation.client.connect_sync``) or, with
``--fly``, let this command fly the mission once (preflight, start, the plan, landing) and exit.
Every process's lines are prefixed with its name; Ctrl-C lands an airborne team, then stops all.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", type=Path, help="mission file (YAML or JSON)")
    p.add_argument("--team", default="team1", help="team name in the bus keys")
    p.add_argument("--bus-port", type=int, default=7447, help="station's Zenoh port on loopback")
    p.add_argument("--base-port", type=int, default=14550, help="UDP port of vehicle 1's GCS link")
    p.add_argument("--natnet-port", type=int, default=1511, help="NatNet data port on loopback")
    p.add_argument(
        "--fly",
        action="store_true",
        help="fly the mission once through the client (preflight, start, land), "
        "then stop everything",
    )
    p.add_argument(
        "--startup-timeout", type=float, default=90.0, help="s to wait for every process to start"
    )
    p.add_argument("--seed", type=int, default=0, help="simulation seed (wind, sensors)")
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="lockstep simulation time: the SITL advances only when the station and every "
        "companion have answered (results independent of the machine's load; runs at most in "
        "real time, slower when the machine is)",
    )
    p.add_argument("--no-console", action="store_true", help="do not start the browser console")
    p.add_argument(
        "--console-port", type=int, default=8080, help="browser console's port on 127.0.0.1"
    )


def _exe() -> list[str]:
    exe = Path(sys.executable).parent / "groundstation"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.cli"]


def station_argv(
    mission: Path | str, team: str, hub: str, natnet_port: int, lockstep: bool = False
) -> list[str]:
    """``groundstation station`` as the simulated stack runs it (NatNet from the SITL)."""
    return [
        "station",
        str(mission),
        "--team",
        team,
        "--bus-listen",
        hub,
        "--mocap",
        f"natnet:{natnet_port}",
        "--mocap-server",
        f"127.0.0.1:{natnet_port - 1}",
        *(["--lockstep"] if lockstep else []),
    ]


def sitl_argv(
    mission: Path | str,
    team: str,
    hub: str,
    base_port: int,
    natnet_port: int,
    seed: int = 0,
    *extra: str,
) -> list[str]:
    """``groundstation sitl``: NatNet out, no bus poses (the station relays them)."""
    return [
        "sitl",
        str(mission),
        "--base-port",
        str(base_port),
        "--mocap",
        f"natnet:{natnet_port}",
        "--no-bus-poses",
        "--seed",
        str(seed),
        "--bus-connect",
        hub,
        "--team",
        team,
        *extra,
    ]


def companion_argv(
    mission: Path | str, team: str, hub: str, drone: int, fc_port: int, lockstep: bool = False
) -> list[str]:
    fc = f"udpout:127.0.0.1:{fc_port}"
    return [
        "companion",
        "--id",
        str(drone),
        "--mission",
        str(mission),
        "--fc",
        fc,
        "--bus-connect",
        hub,
        "--team",
        team,
        *(["--lockstep"] if lockstep else []),
    ]


def console_argv(mission: Path | str, team: str, hub: str, port: int) -> list[str]:
    """``groundstation console`` on 127.0.0.1:``port``, drawing ``mission``."""
    return ["console", "--endpoint", hub, "--team", team, "--port", str(port),
            "--mission", str(mission)]  # fmt: skip


def start_processes(args: argparse.Namespace, ids: list[int]) -> list:
    """Station, SITL, companions (in that order: the hub first), then the console."""
    from groundstation.commands._procs import Proc

    exe = _exe()
    hub = f"tcp/127.0.0.1:{args.bus_port}"
    m, t = args.mission, args.team
    ls = bool(getattr(args, "lockstep", False))
    procs = [Proc("station", [*exe, *station_argv(m, t, hub, args.natnet_port, ls)])]
    time.sleep(0.3)
    sitl = sitl_argv(
        m, t, hub, args.base_port, args.natnet_port, args.seed, *(["--lockstep"] if ls else [])
    )
    procs.append(Proc("sitl", [*exe, *sitl]))
    for k, did in enumerate(ids):
        fc = args.base_port + 1 + 10 * k
        procs.append(Proc(f"companion {did}", [*exe, *companion_argv(m, t, hub, did, fc, ls)]))
    if not getattr(args, "no_console", True):
        port = getattr(args, "console_port", 8080)
        procs.append(Proc("console", [*exe, *console_argv(m, t, hub, port)]))
    return procs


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
    endpoint = f"tcp/127.0.0.1:{args.bus_port}"
    procs = start_processes(args, list(mission.ids))
    rc = 0
    try:
        print(
            f"[sim] station on {endpoint}, team {args.team}; drive it with\n"
            f"[sim]   python examples/fly_mission.py --endpoint {endpoint} --team {args.team}\n"
            f"[sim]   or: from groundstation.client import connect_sync; "
            f"gs = connect_sync({endpoint!r}, {args.team!r})",
            flush=True,
        )
        if not args.no_console:
            print(
                f"[sim] browser console: http://127.0.0.1:{args.console_port} (the [console] "
                "line says where it is if that port was taken)",
                flush=True,
            )
        if args.fly:
            from groundstation.commands.fly import fly_once

            rc = asyncio.run(fly_once(endpoint, args.team, args.startup_timeout))
        else:
            print("[sim] Ctrl-C lands an airborne team and stops everything", flush=True)
            station = procs[0]
            while station.popen.poll() is None:
                time.sleep(0.5)
            rc = station.popen.returncode or 0
    except KeyboardInterrupt:
        print("[sim] Ctrl-C: the station lands the team, then everything stops", flush=True)
        procs[0].signal(signal.SIGINT)
        with contextlib.suppress(subprocess.TimeoutExpired, KeyboardInterrupt):
            procs[0].popen.wait(90)
        rc = 130
    finally:
        for p in reversed(procs):
            p.stop()
    return rc
