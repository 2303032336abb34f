"""``groundstation companion --id N --fc udpout:HOST:PORT [--bus ZENOH-CONFIG] [--team NAME]``."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys


def _fc_endpoint(text: str) -> tuple[str, int]:
    """``udpout:HOST:PORT`` (also ``udpout://HOST:PORT`` or ``HOST:PORT``) → (host, port)."""
    t = text
    for prefix in ("udpout://", "udpout:", "udp://"):
        if t.startswith(prefix):
            t = t[len(prefix) :]
            break
    host, sep, port = t.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise argparse.ArgumentTypeError(f"expected udpout:HOST:PORT, got {text!r}")
    return host, int(port)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", type=int, required=True, help="drone id = MAVLink system id")
    parser.add_argument(
        "--fc",
        type=_fc_endpoint,
        default=None,
        help="flight controller link, udpout:HOST:PORT (default udpout:127.0.0.1:14551+10(id-1))",
    )
    parser.add_argument("--bus", default=None, help="Zenoh JSON5 config file (router, TLS, ...)")
    parser.add_argument(
        "--bus-connect",
        action="append",
        default=None,
        help="Zenoh endpoint to connect to (default tcp/127.0.0.1:7447); repeatable",
    )
    parser.add_argument("--bus-listen", action="append", default=None, help="endpoint to listen on")
    parser.add_argument("--team", default="team1", help="team name in the bus keys")
    parser.add_argument("--mission", default=None, help="mission file (vehicle parameters)")
    parser.add_argument("--stale-after", type=float, default=0.5, help="s without setpoints → hold")
    parser.add_argument(
        "--land-after",
        type=float,
        default=5.0,
        help="s of hold → lower the payload at --descent-rate, move clear of it, land",
    )
    parser.add_argument("--descent-rate", type=float, default=0.3, help="m/s of that descent (0.3)")
    parser.add_argument(
        "--wait-after",
        type=float,
        default=5.0,
        help="s after a control start with no setpoint before landing (0: never)",
    )
    parser.add_argument(
        "--max-pose-age",
        type=float,
        default=0.04,
        help="s: in real time a mocap pose older than this (wall clock − its measurement stamp) is "
        "not forwarded to the flight controller, which fuses it as VISO_DELAY_MS old; 0: no "
        "limit (default 0.04)",
    )
    parser.add_argument("--ext-nav", choices=("vision", "mocap"), default="vision")
    parser.add_argument("--state-rate", type=float, default=400.0, help="Hz asked of the FC")
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="simulation (groundstation sitl --lockstep): the flight controller's time_boot is "
        "the clock of every timer, and the force loop steps once per state, never on a deadline",
    )
    parser.add_argument(
        "--signing-key",
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing with the vehicle's 32-byte key (the flight controller's): sign "
        "everything sent to it and take only correctly signed frames from it",
    )
    parser.add_argument("-v", "--verbose", action="store_true")


def run(args: argparse.Namespace) -> int:
    from groundstation.bus.session import DEFAULT_ENDPOINT, BusConfig
    from groundstation.companion.process import Companion, CompanionConfig

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    key = None
    if args.signing_key:
        from groundstation.secure.signing import SigningKeyError, load_key

        try:
            key = load_key(args.signing_key)
        except SigningKeyError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    host, port = args.fc or ("127.0.0.1", 14551 + 10 * (args.id - 1))
    if args.bus:
        bus = BusConfig(
            config_file=args.bus,
            connect=args.bus_connect or (),
            listen=args.bus_listen or (),
        )
    else:
        bus = BusConfig(
            connect=args.bus_connect or [DEFAULT_ENDPOINT], listen=args.bus_listen or ()
        )
    cfg = CompanionConfig(
        drone_id=args.id,
        fc_host=host,
        fc_port=port,
        team=args.team,
        bus=bus,
        stale_after=args.stale_after,
        land_after=args.land_after,
        ext_nav=args.ext_nav,
        state_rate_hz=args.state_rate,
        lockstep=args.lockstep,
        descent_rate=args.descent_rate,
        wait_after=args.wait_after or None,
        signing_key=key,
        max_pose_age=args.max_pose_age or None,
    )
    if args.mission:
        from groundstation.mission import MissionError

        try:
            cfg.drone, cfg.limits = _from_mission(args.mission, args.id)
        except (MissionError, OSError) as e:
            print(f"error: mission {args.mission}: {e}", file=sys.stderr)
            return 2

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, stop.set)
        companion = Companion(cfg)
        try:
            await companion.run(stop)
        finally:
            print(companion.summary(), flush=True)

    asyncio.run(main())
    return 0


def _from_mission(path: str, drone_id: int):
    """Drone ``drone_id``'s parameters (its overrides on the team's defaults; the defaults when it
    is not in the mission, said in a warning) and the mission's geofence and speed limit."""
    from groundstation.companion.supervisor import Limits
    from groundstation.core.vehicle import DroneParams
    from groundstation.mission import load_mission

    mission = load_mission(path)
    team = mission.team
    drone = next((d.params(team.defaults) for d in team.drones if d.id == drone_id), None)
    if drone is None:
        logging.getLogger("groundstation.companion").warning(
            "drone %d is not in %s: default vehicle parameters", drone_id, path
        )
        drone = DroneParams()
    fence = mission.safety.geofence
    return drone, Limits(tuple(fence.lo), tuple(fence.hi), float(mission.safety.max_speed))
