"""``groundstation relay [MISSION]``: the mocap relay, a process of its own beside the station.

NatNet in; each drone's health-checked pose out on the bus for its companion, and every body's
health for the station (run it with ``--mocap relay``). With the relay apart, the drones keep
their navigation when the station dies (``groundstation/mocap/relay_service.py``). It reads the
same configuration file as the station (its ``team`` and ``mocap`` sections); flags override it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys

from groundstation.commands.station import add_mocap_flags, mocap_overrides

EPHEMERAL = "tcp/127.0.0.1:0"


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", nargs="?", default=None, help="mission file: the team's drone ids")
    p.add_argument(
        "--drones", default=None, metavar="IDS", help="drone ids without a mission, e.g. 1,2,3"
    )
    p.add_argument(
        "--config", default=None, metavar="FILE", help="the station's configuration file (YAML)"
    )
    p.add_argument("--team", default=None, help="team name in the bus keys (default team1)")
    p.add_argument(
        "--bus-connect",
        action="append",
        default=None,
        help="Zenoh endpoint of the station's hub (default tcp/127.0.0.1:7447); repeatable",
    )
    p.add_argument(
        "--bus-listen",
        action="append",
        default=None,
        help=f"endpoint the companions connect to directly (default {EPHEMERAL}: an ephemeral "
        "loopback port they learn by gossip); repeatable",
    )
    p.add_argument("--bus", default=None, help="Zenoh JSON5 config file instead of the endpoints")
    add_mocap_flags(p, "natnet[:PORT]: OptiTrack NatNet, data port default 1511")
    p.add_argument(
        "--realtime-priority",
        type=int,
        default=0,
        metavar="PRIO",
        help="run under SCHED_FIFO at PRIO 1-99 (needs root or CAP_SYS_NICE; refused: normal "
        "priority, said so); on a busy 2-core host it takes the pose p99 from ~2 ms to <1 ms",
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="simulation only: the clock from the lockstep SITL (gs/<team>/sim/clock)",
    )


def _ids(args: argparse.Namespace) -> list[int]:
    if args.drones is not None:
        try:
            ids = [int(x) for x in args.drones.split(",") if x.strip()]
        except ValueError:
            raise SystemExit(f"--drones {args.drones!r}: expected ids like 1,2,3") from None
        if not ids or any(i < 1 for i in ids):
            raise SystemExit(f"--drones {args.drones!r}: expected positive ids like 1,2,3")
        return ids
    if args.mission is None:
        raise SystemExit("relay: give a mission file or --drones 1,2,3")
    from groundstation.mission import MissionError, load_mission

    try:
        return list(load_mission(args.mission).ids)
    except MissionError as e:
        raise SystemExit(f"error: {args.mission} is not a valid mission:\n{e}") from None
    except OSError as e:
        raise SystemExit(f"error: cannot read {args.mission}: {e.strerror or e}") from None


def run(args: argparse.Namespace) -> int:
    from groundstation.bus.session import DEFAULT_ENDPOINT, BusConfig
    from groundstation.mocap.relay_service import RelayService
    from groundstation.station.config import ConfigError, load_config

    ids = _ids(args)
    over: dict = {"mocap": mocap_overrides(args)}
    if args.team is not None:
        over["team"] = args.team
    if args.lockstep:
        over["lockstep"] = True
    over["mocap"].setdefault("source", "natnet")
    try:
        cfg = load_config(args.config, over).service_config()
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.bus:
        bus = BusConfig(
            config_file=args.bus, connect=args.bus_connect or (), listen=args.bus_listen or ()
        )
    else:
        bus = BusConfig(
            connect=args.bus_connect or [DEFAULT_ENDPOINT], listen=args.bus_listen or [EPHEMERAL]
        )
    try:
        svc = RelayService(cfg, ids, bus)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.realtime_priority:
        from groundstation.mocap.relay_service import realtime_priority

        try:  # before the bus opens: Zenoh's threads inherit the policy
            print(f"relay: {realtime_priority(args.realtime_priority)}", flush=True)
        except ValueError as e:
            print(f"error: --realtime-priority: {e}", file=sys.stderr)
            return 2

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        task = asyncio.create_task(svc.run(stop))
        await asyncio.wait(
            {task, asyncio.create_task(svc.ready.wait())}, return_when=asyncio.FIRST_COMPLETED
        )
        if task.done():
            task.result()
        host, port = svc.source.address  # type: ignore[union-attr]
        print(
            f"mocap relay for team {svc.team}, drones {','.join(map(str, svc.ids))}: NatNet on "
            f"{host}:{port} → bus ({', '.join([*bus.connect, *bus.listen]) or bus.config_file})"
            f"{', lockstep' if svc.lockstep else ''}",
            flush=True,
        )
        await task
        rs = svc.relay.stats  # type: ignore[union-attr]
        print(
            f"relay stopped: {rs.poses_relayed} poses relayed, {rs.poses_rejected} rejected, "
            f"{svc.source.stats.stale_skipped} stale frames skipped",  # type: ignore[union-attr]
            flush=True,
        )
        return 0

    try:
        return asyncio.run(main())
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
