"""``groundstation station [MISSION]``: the ground-station service (mocap in, companions managed,
missions flown, the API for the console and scripts).

It is the bus hub (listens on ``--bus-listen``, default tcp/127.0.0.1:7447) unless a Zenoh config
file says otherwise. Drive it with ``groundstation.client`` (``connect("tcp/127.0.0.1:7447",
team)``) or the console. Ctrl-C lands an airborne team first (a second Ctrl-C stops at once).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
from typing import Any

MOCAP_HELP = (
    "natnet[:PORT] (OptiTrack NatNet received here, data port default 1511, and relayed to the "
    "companions), relay (poses and health from `groundstation relay`, a process of its own), "
    "bus (the SITL's bus poses; default) or none"
)


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", nargs="?", default=None, help="mission file to load at start")
    p.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="station configuration (YAML; see groundstation/station/config.py); flags override it",
    )
    p.add_argument("--team", default=None, help="team name in the bus keys (default team1)")
    p.add_argument(
        "--bus-listen",
        action="append",
        default=None,
        help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447); repeatable",
    )
    p.add_argument(
        "--bus-connect",
        action="append",
        default=None,
        help="Zenoh endpoint to connect to (e.g. a router); repeatable",
    )
    p.add_argument("--bus", default=None, help="Zenoh JSON5 config file (router, TLS, ...)")
    add_mocap_flags(p)
    p.add_argument(
        "--handover",
        type=float,
        default=None,
        help="m: the flight controllers' own take-off height before force control (0.5)",
    )
    p.add_argument(
        "--no-mocap-check",
        action="store_true",
        help="preflight: a missing mocap health is a warning, not a failure",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="simulation only: take the clock from the lockstep SITL (groundstation sitl "
        "--lockstep) on gs/<team>/sim/clock and acknowledge every tick",
    )
    rec = p.add_mutually_exclusive_group()
    rec.add_argument(
        "--record",
        metavar="DIR",
        default=None,
        help="folder of the flight recordings: one MCAP file per mission flown, read by "
        "`groundstation log` (default ./flights)",
    )
    rec.add_argument("--no-record", action="store_true", help="record nothing")
    p.add_argument("-v", "--verbose", action="store_true", help="log every event")


def add_mocap_flags(p: argparse.ArgumentParser, mocap_help: str = MOCAP_HELP) -> None:
    """The mocap flags the station and the relay share (the configuration file's ``mocap``)."""
    p.add_argument(
        "--mocap",
        default=None,
        metavar="SOURCE",
        help=mocap_help,
    )
    p.add_argument("--mocap-host", default=None, help="address to receive NatNet on (127.0.0.1)")
    p.add_argument(
        "--mocap-multicast",
        default=None,
        metavar="GROUP",
        help="NatNet multicast group to join (e.g. 239.255.42.99)",
    )
    p.add_argument(
        "--mocap-axis",
        choices=("yup", "zup"),
        default=None,
        help="the mocap's up axis: yup (Motive's default) or zup",
    )
    p.add_argument(
        "--mocap-server",
        default=None,
        metavar="HOST:PORT",
        help="NatNet command port to ask for the version and body names (Motive: HOST:1510)",
    )
    p.add_argument("--mocap-rate", type=float, default=None, help="nominal mocap rate, Hz (120)")
    p.add_argument(
        "--body",
        action="append",
        default=[],
        metavar="BODY=DRONE",
        help="map a rigid body (id or name) to a drone id (adds to the config file's map); "
        "default: body id = drone id",
    )
    p.add_argument(
        "--payload-body",
        default=None,
        help="rigid body (id or name) of the payload, or 'none' (default 101)",
    )


def _body(s: str) -> int | str:
    return int(s) if s.isdigit() else s


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The flags the user gave, shaped as the configuration file."""
    out: dict[str, Any] = {}
    bus = {"listen": args.bus_listen, "connect": args.bus_connect, "config_file": args.bus}
    bus = {k: v for k, v in bus.items() if v is not None}
    if bus:
        out["bus"] = bus
    mocap = mocap_overrides(args)
    if mocap:
        out["mocap"] = mocap
    if args.team is not None:
        out["team"] = args.team
    if args.handover is not None:
        out["handover"] = args.handover
    if args.no_mocap_check:
        out["preflight"] = {"mocap_required": False}
    if args.lockstep:
        out["lockstep"] = True
    if args.no_record:
        out["record"] = None
    elif args.record is not None:
        out["record"] = args.record
    return out


def mocap_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The mocap flags given, shaped as the configuration file's ``mocap`` section."""
    mocap = {
        "source": args.mocap,
        "host": args.mocap_host,
        "multicast": args.mocap_multicast,
        "server": args.mocap_server,
        "axis": args.mocap_axis,
        "rate_hz": args.mocap_rate,
    }
    mocap = {k: v for k, v in mocap.items() if v is not None}
    if args.body:
        bodies: dict[int | str, int] = {}
        for item in args.body:
            body, sep, drone = item.partition("=")
            if not sep or not drone.isdigit():
                raise SystemExit(f"--body {item!r}: expected BODY=DRONE, e.g. --body drone1=1")
            bodies[_body(body)] = int(drone)
        mocap["bodies"] = bodies
    if args.payload_body is not None:
        mocap["payload"] = None if args.payload_body == "none" else _body(args.payload_body)
    return mocap


def run(args: argparse.Namespace) -> int:
    from groundstation.bus import api
    from groundstation.station.machine import AIRBORNE
    from groundstation.station.service import StationService

    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(message)s",
        stream=sys.stdout,
    )
    # the station's events: state changes, refusals, failures (everything with -v)
    logging.getLogger("groundstation.station.events").setLevel(
        logging.DEBUG if args.verbose else logging.INFO
    )
    from groundstation.station.config import ConfigError, load_config

    try:
        cfg = load_config(args.config, overrides(args)).service_config()
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        svc = StationService(cfg, args.mission)
    except api.ApiError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: cannot read {args.mission}: {e.strerror or e}", file=sys.stderr)
        return 2

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        interrupts = [0]
        tasks: list[asyncio.Task] = []

        def on_signal() -> None:
            interrupts[0] += 1
            m = svc.model
            if interrupts[0] == 1 and m is not None and m.machine.state in AIRBORNE:
                print("Ctrl-C: landing the team (Ctrl-C again stops at once)", flush=True)
                with contextlib.suppress(api.ApiError):
                    m.request(api.Verb.LAND, api.CommandRequest(reason="Ctrl-C"), svc.clock())
                tasks.append(loop.create_task(_stop_when_landed(svc, stop)))
            else:
                stop.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, on_signal)
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait(
            {task, asyncio.create_task(svc.ready.wait())}, return_when=asyncio.FIRST_COMPLETED
        )
        if task.done():  # failed, or stopped before it was ready (Ctrl-C while it waited)
            task.result()
            return 0
        where = ", ".join([*cfg.bus.listen, *cfg.bus.connect]) or str(cfg.bus.config_file)
        mission = svc.model.mission
        print(
            f"station for team {cfg.station.team} on {where}; mocap {cfg.mocap}; "
            f"mission {mission.model.name if mission else '(none: upload one)'}\n"
            f"  drive it: {_client_hint(cfg)}",
            flush=True,
        )
        await task
        return 0

    try:
        return asyncio.run(main())
    except KeyboardInterrupt:
        return 130


def _client_hint(cfg: Any) -> str:
    """How a script reaches this station: its endpoint, or with a config file (whose endpoints
    and credentials are the station's own, not a client's) a client's config for the same bus."""
    team = cfg.station.team
    if cfg.bus.config_file is None:
        first = [*cfg.bus.listen, *cfg.bus.connect][0]
        return (
            f"from groundstation.client import connect_sync; gs = connect_sync({first!r}, {team!r})"
        )
    return (
        f"from groundstation.client import connect_sync; gs = connect_sync(None, {team!r}, "
        "config_file='CLIENT.json5') with a client's Zenoh config for this bus (a secure "
        "directory's: groundstation secure show DIR)"
    )


async def _stop_when_landed(svc, stop: asyncio.Event, timeout: float = 90.0) -> None:
    from groundstation.station.machine import AIRBORNE

    t_end = svc.clock() + timeout
    while svc.model.machine.state in AIRBORNE and svc.clock() < t_end:
        await asyncio.sleep(0.2)
    await asyncio.sleep(0.5)  # the last events out
    stop.set()
