"""``groundstation sim MISSION``: the whole simulated stack on loopback, driven through the station.

Starts, as separate processes, exactly what would run in the lab:

- ``groundstation station --mocap relay`` — the ground-station service, the bus hub;
- ``groundstation relay`` — the mocap relay: NatNet in, each drone's pose out to its companion
  and every body's health to the station (apart from it: a station that dies leaves the drones
  their navigation, and the companions' fallback lowers the payload and lands);
- ``groundstation sitl MISSION --mocap natnet:PORT`` — ArduPilot-style flight controllers on the
  physics world, streaming the world's rigid bodies as NatNet frames (noise, latency, dropouts);
- ``groundstation companion --id i`` per drone — the paper's force loop and observer.

Then it prints the client endpoint and waits: drive the team from a script
(``examples/fly_mission.py``), a notebook (``groundstation.client.connect_sync``) or, with
``--fly``, let this command fly the mission once (preflight, start, the plan, landing) and exit.
Every process's lines are prefixed with its name; Ctrl-C lands an airborne team, then stops all.

``--secure DIR`` runs the same stack on the secure bus of ``groundstation secure init DIR``: each
process gets its role's Zenoh config (mutual TLS or usrpwd, access control) as ``--bus`` (the secure
bus has no relay role yet: there the station receives NatNet and relays the poses itself), the
station listens on the directory's endpoint (its port, not ``--bus-port``), and the team and drones
must be the directory's. ``--secure`` without DIR makes a fresh TLS directory for this mission in a
temporary folder, removed at exit. The console and ``--fly`` take an endpoint, not a config file, so
they get the TLS files in the endpoint's ``#`` metadata (their role, without its own access
control); a usrpwd directory cannot be used with them (``--no-console``, no ``--fly``).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import shutil
import signal
import subprocess
import sys
import tempfile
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
    rec = p.add_mutually_exclusive_group()
    rec.add_argument(
        "--record",
        metavar="DIR",
        default="flights",
        help="the station's flight recordings' folder (one MCAP file per mission flown; "
        "default ./flights; read them with `groundstation log info`)",
    )
    rec.add_argument("--no-record", action="store_true", help="record nothing")
    p.add_argument(
        "--console-port", type=int, default=8080, help="browser console's port on 127.0.0.1"
    )
    p.add_argument(
        "--secure",
        nargs="?",
        const="",
        default=None,
        metavar="DIR",
        help="run on the secure bus of `groundstation secure init DIR` (each process with its "
        "role's Zenoh config: mutual TLS, access control; the station's port is DIR's); "
        "without DIR, a fresh TLS one for this mission in a temporary folder, removed at exit "
        "(give --secure after MISSION, or as --secure=DIR)",
    )


def _exe() -> list[str]:
    exe = Path(sys.executable).parent / "groundstation"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "groundstation.cli"]


def _bus_args(flag: str, hub: str, bus: Path | str | None) -> list[str]:
    """``flag hub`` on the open bus, or ``--bus FILE`` (the file has the endpoints)."""
    return ["--bus", str(bus)] if bus is not None else [flag, hub]


def _natnet_args(natnet_port: int) -> list[str]:
    return ["--mocap", f"natnet:{natnet_port}", "--mocap-server", f"127.0.0.1:{natnet_port - 1}"]


def station_argv(
    mission: Path | str,
    team: str,
    hub: str,
    natnet_port: int,
    lockstep: bool = False,
    *,
    bus: Path | str | None = None,
    relay: bool = True,
    record: Path | str | None = None,
) -> list[str]:
    """``groundstation station`` as the simulated stack runs it: the mocap from the relay
    process (``relay``), or NatNet from the SITL received and relayed by the station itself;
    ``bus``: its Zenoh config file (the secure stack) instead of listening on ``hub``;
    ``record``: the recordings' folder (None: none)."""
    return [
        "station",
        str(mission),
        "--team",
        team,
        *_bus_args("--bus-listen", hub, bus),
        *(["--mocap", "relay"] if relay else _natnet_args(natnet_port)),
        *(["--lockstep"] if lockstep else []),
        *(["--record", str(record)] if record is not None else ["--no-record"]),
    ]


def relay_argv(
    mission: Path | str, team: str, hub: str, natnet_port: int, lockstep: bool = False
) -> list[str]:
    """``groundstation relay``: NatNet from the SITL in, the poses to the companions."""
    return [
        "relay",
        str(mission),
        "--team",
        team,
        "--bus-connect",
        hub,
        *_natnet_args(natnet_port),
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
    bus: Path | str | None = None,
) -> list[str]:
    """``groundstation sitl``: NatNet out, no bus poses (the station relays them); ``bus``: its
    Zenoh config file instead of connecting to ``hub``."""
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
        *_bus_args("--bus-connect", hub, bus),
        "--team",
        team,
        *extra,
    ]


def companion_argv(
    mission: Path | str,
    team: str,
    hub: str,
    drone: int,
    fc_port: int,
    lockstep: bool = False,
    *,
    bus: Path | str | None = None,
) -> list[str]:
    """``groundstation companion --id drone``; ``bus``: its Zenoh config file instead of
    connecting to ``hub``."""
    fc = f"udpout:127.0.0.1:{fc_port}"
    return [
        "companion",
        "--id",
        str(drone),
        "--mission",
        str(mission),
        "--fc",
        fc,
        *_bus_args("--bus-connect", hub, bus),
        "--team",
        team,
        *(["--lockstep"] if lockstep else []),
    ]


def console_argv(mission: Path | str, team: str, hub: str, port: int) -> list[str]:
    """``groundstation console`` on 127.0.0.1:``port``, drawing ``mission``."""
    return ["console", "--endpoint", hub, "--team", team, "--port", str(port),
            "--mission", str(mission)]  # fmt: skip


def start_processes(args: argparse.Namespace, ids: list[int], layout=None) -> list:
    """Station, SITL, companions (in that order: the hub first), then the console; with
    ``layout`` (a :class:`groundstation.secure.Layout`) each on its role's secure config."""
    from groundstation.commands._procs import Proc

    exe = _exe()
    hub = f"tcp/127.0.0.1:{args.bus_port}"
    m, t = args.mission, args.team
    ls = bool(getattr(args, "lockstep", False))

    def bus(role: str) -> Path | None:
        return None if layout is None else layout.config(role)

    # the mocap relay apart from the station (its death must not take the drones' navigation);
    # the secure bus has no relay role yet, so there the station relays the mocap itself
    relay = layout is None
    record = None if getattr(args, "no_record", True) else getattr(args, "record", None)
    station = station_argv(
        m, t, hub, args.natnet_port, ls, bus=bus("station"), relay=relay, record=record
    )
    procs = [Proc("station", [*exe, *station])]
    time.sleep(0.3)
    if relay:
        procs.append(Proc("relay", [*exe, *relay_argv(m, t, hub, args.natnet_port, ls)]))
    sitl = sitl_argv(
        m,
        t,
        hub,
        args.base_port,
        args.natnet_port,
        args.seed,
        *(["--lockstep"] if ls else []),
        *(["--signing-keys", str(layout.mavlink_dir)] if layout is not None else []),
        bus=bus("sitl"),
    )
    procs.append(Proc("sitl", [*exe, *sitl]))
    for k, did in enumerate(ids):
        fc = args.base_port + 1 + 10 * k
        comp = companion_argv(m, t, hub, did, fc, ls, bus=bus(f"companion-{did}"))
        if layout is not None:  # MAVLink 2 signing between the companion and its vehicle
            comp += ["--signing-key", str(layout.mavlink_key(did))]
        procs.append(Proc(f"companion {did}", [*exe, *comp]))
    if not getattr(args, "no_console", True):
        port = getattr(args, "console_port", 8080)
        endpoint = hub if layout is None else layout.tls_endpoint("console")
        procs.append(Proc("console", [*exe, *console_argv(m, t, endpoint, port)]))
    return procs


def secure_layout(args: argparse.Namespace, ids: list[int], scratch: Path | None):
    """The secure directory ``--secure`` asks for, checked against this run (team, drones,
    roles); without DIR a fresh TLS one under ``scratch``. Raises SecureError with the fix."""
    from groundstation import secure

    if not args.secure:
        assert scratch is not None
        return secure.init(scratch / "bus", team=args.team, drones=ids, port=args.bus_port)
    lay = secure.open_layout(args.secure)
    if lay.team != args.team:
        raise secure.SecureError(f"{args.secure} is for team {lay.team}: give --team {lay.team}")
    missing = [i for i in ids if f"companion-{i}" not in lay.roles]
    if missing:
        add = ",".join(map(str, missing))
        raise secure.SecureError(
            f"{args.secure} has no companion for drone {add}: "
            f"groundstation secure add {args.secure} {add}"
        )
    if secure.SITL not in lay.roles:
        raise secure.SecureError(f"{args.secure} has no sitl role (made with --no-sitl)")
    if lay.auth != "tls" and (args.fly or not args.no_console):
        raise secure.SecureError(
            f"{args.secure} is usrpwd: the console and --fly take only an endpoint, which can "
            "carry TLS files but no password; use a TLS directory, or --no-console without --fly"
        )
    return lay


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
    scratch: Path | None = None
    layout = None
    if args.secure is not None:
        from groundstation.secure import SecureError

        if not args.secure:
            scratch = Path(tempfile.mkdtemp(prefix="gs-secure-"))
        try:
            layout = secure_layout(args, list(mission.ids), scratch)
        except SecureError as e:
            print(f"error: --secure: {e}", file=sys.stderr)
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
            return 2
        args.bus_port = layout.port
        print(
            f"[sim] secure bus: {layout.directory} ({layout.auth}, access control on, "
            f"the station on {layout.endpoint})",
            flush=True,
        )
    endpoint = f"tcp/127.0.0.1:{args.bus_port}" if layout is None else layout.endpoint
    procs = start_processes(args, list(mission.ids), layout)
    rc = 0
    try:
        if layout is None:
            print(
                f"[sim] station on {endpoint}, team {args.team}; drive it with\n"
                f"[sim]   python examples/fly_mission.py --endpoint {endpoint} --team {args.team}\n"
                f"[sim]   or: from groundstation.client import connect_sync; "
                f"gs = connect_sync({endpoint!r}, {args.team!r})",
                flush=True,
            )
        else:
            client = str(layout.config("client"))
            print(
                f"[sim] station on {endpoint}, team {args.team}; drive it with\n"
                f"[sim]   from groundstation.client import connect_sync; "
                f"gs = connect_sync(None, {args.team!r}, config_file={client!r})",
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

            fly_endpoint = endpoint if layout is None else layout.tls_endpoint("client")
            rc = asyncio.run(fly_once(fly_endpoint, args.team, args.startup_timeout))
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
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return rc
