"""``groundstation sitl MISSION``: ArduPilot-style simulated vehicles over MAVLink, in real time."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission file (team, payload, environment, wind)")
    parser.add_argument(
        "--mocap-direct",
        action="store_true",
        help="feed each flight controller its own mocap pose as external navigation "
        "(fly from any ground-control program with no station or companion)",
    )
    parser.add_argument(
        "--base-port", type=int, default=14550, help="UDP port of vehicle 1's GCS link"
    )
    parser.add_argument("--port-stride", type=int, default=10, help="port step between vehicles")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument(
        "--speed", type=float, default=1.0, help="simulated seconds per wall second"
    )
    parser.add_argument("--teams", type=int, default=1, help="copies of the mission's team")
    parser.add_argument("--params", default=None, help="firmware_params directory")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--model", choices=("core", "rigid"), default="core", help="physics: core world or rigid"
    )


def run(args: argparse.Namespace) -> int:
    from groundstation.sitl.build import build_sim
    from groundstation.sitl.params import FIRMWARE_DIR
    from groundstation.sitl.runner import LinkConfig, SitlRunner

    if args.speed <= 0:
        print("--speed must be positive", file=sys.stderr)
        return 2
    sim = build_sim(
        args.mission,
        teams=args.teams,
        mocap_direct=args.mocap_direct,
        model=args.model,
        param_dir=args.params or FIRMWARE_DIR,
        seed=args.seed,
    )
    links = LinkConfig(host=args.host, base_port=args.base_port, stride=args.port_stride)
    runner = SitlRunner(sim, links, speed=args.speed)

    async def main() -> int:
        await runner.open()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, runner.stop)
        for i in range(sim.n):
            print(
                f"vehicle {i + 1}: sysid {sim.fcs[i].sysid}"
                f"  GCS udp:{links.host}:{links.port(i, 0)}"
                f"  companion udp:{links.host}:{links.port(i, 1)}",
                flush=True,
            )
        mode = "mocap-direct" if args.mocap_direct else "external navigation from the companion"
        print(f"SITL running ({mode}, speed {args.speed:g}); Ctrl-C stops", flush=True)
        try:
            st = await runner.run(args.duration)
        finally:
            runner.close()
        print(
            f"stopped after {st.wall:.1f} s: {st.periods} control periods, {st.overruns} overruns, "
            f"CPU {100 * st.cpu_fraction:.0f}% of a core",
            flush=True,
        )
        return 0

    try:
        return asyncio.run(main())
    except KeyboardInterrupt:
        return 130
