"""``groundstation sitl MISSION``: ArduPilot-style simulated vehicles over MAVLink, in real time."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from groundstation.sitl.natnet_stream import NatNetStreamer
    from groundstation.sitl.sim import SitlSim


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
        "--speed",
        type=float,
        default=1.0,
        help="simulated seconds per wall second (with --lockstep: at most; 'inf' for as fast as "
        "the stack answers)",
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="lockstep simulation time: publish the simulated time on gs/<team>/sim/clock and run "
        "each control period only when every companion flying a vehicle has answered its last "
        "state and the station has acknowledged the time (its --lockstep); results then do not "
        "depend on the machine's load",
    )
    parser.add_argument(
        "--lockstep-timeout",
        type=float,
        default=None,
        metavar="S",
        help="wall seconds a participant may take to answer before it is a fault and left out "
        "until it answers again (default 0.5)",
    )
    parser.add_argument(
        "--signing-keys",
        default=None,
        metavar="DIR",
        help="MAVLink 2 signing: each vehicle verifies every frame with its key "
        "DIR/mavlink-<sysid>.key and signs what it sends, as ArduPilot with a key set (unsigned "
        "and badly signed frames refused and counted, except RADIO_STATUS/RADIO; replays refused)",
    )
    parser.add_argument("--teams", type=int, default=1, help="copies of the mission's team")
    parser.add_argument("--params", default=None, help="firmware_params directory")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--model", choices=("core", "rigid"), default="core", help="physics: core world or rigid"
    )
    mocap = parser.add_argument_group(
        "mocap stream",
        "besides the bus poses (which stay on), stream the mocap as an OptiTrack Motive would",
    )
    mocap.add_argument(
        "--mocap",
        type=_mocap_port,
        default=None,
        metavar="natnet[:PORT]",
        help="send every mocap frame as NatNet 4.1 (rigid body ids = MAVLink system ids, payload k "
        "= 100+k; lost bodies sent with tracking-valid cleared) by UDP to 127.0.0.1:PORT "
        "(default 1511), and answer NatNet commands (connect, model definitions) on PORT-1",
    )
    mocap.add_argument(
        "--mocap-up",
        choices=("y", "z"),
        default="y",
        help="up axis of the NatNet stream: y (Motive's default) or z (default: y)",
    )
    bus = parser.add_argument_group(
        "bus",
        "mocap poses are published on Zenoh (gs/<team>/drone/<id>/pose, gs/<team>/payload/1/pose) "
        "unless --mocap-direct is given without any bus option",
    )
    bus.add_argument("--bus", default=None, help="Zenoh JSON5 config file (router, TLS, ...)")
    bus.add_argument(
        "--bus-connect",
        action="append",
        default=None,
        help="Zenoh endpoint to connect to (default tcp/127.0.0.1:7447); repeatable",
    )
    bus.add_argument(
        "--bus-listen",
        action="append",
        default=None,
        help="endpoint to listen on (default tcp/127.0.0.1:0: an ephemeral loopback port, so "
        "that companions reach the SITL directly; a peer-mode hub does not forward between the "
        "peers connected to it)",
    )
    bus.add_argument("--team", default="team1", help="team name in the bus keys")
    bus.add_argument("--no-bus", action="store_true", help="do not publish mocap on the bus")
    bus.add_argument(
        "--no-bus-poses",
        action="store_true",
        help="do not publish the mocap poses on the bus (the station relays them from NatNet); "
        "the bus still carries --debug-truth",
    )
    bus.add_argument(
        "--debug-truth",
        type=float,
        default=0.0,
        metavar="HZ",
        help="TEST/DEBUG ONLY, not for flight: also publish the simulator's ground truth "
        "(positions, velocities, true force disturbance) on gs/<team>/sim/truth at HZ",
    )


def _mocap_port(spec: str) -> int:
    from groundstation.sitl.natnet_stream import parse_mocap_spec

    try:
        return parse_mocap_spec(spec)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def natnet_streamer(sim: SitlSim, port: int, up: str) -> NatNetStreamer:
    """The NatNet stream to 127.0.0.1:``port``, its command port on ``port`` - 1 if free."""
    from groundstation.sitl.natnet_stream import NatNetStreamer

    axis = "yup" if up == "y" else "zup"
    if port > 1:
        try:
            return NatNetStreamer(sim, port, axis=axis, command_port=port - 1)
        except OSError as exc:
            print(f"{exc}; NatNet commands not served", file=sys.stderr)
    return NatNetStreamer(sim, port, axis=axis)


EPHEMERAL = "tcp/127.0.0.1:0"
"""The SITL's default listen endpoint. Zenoh peers connected to the same peer-mode hub learn of each
other by gossip but can only connect directly to a peer that listens; the hub does not forward
between them. Listening on an ephemeral loopback port lets every companion open a direct link to
the SITL for its poses (no traffic leaves the machine)."""


def bus_config(args: argparse.Namespace):
    """The SITL's Zenoh config from the command line, or None when it should not publish."""
    from groundstation.bus.session import DEFAULT_ENDPOINT, BusConfig

    asked = bool(args.bus or args.bus_connect or args.bus_listen or args.debug_truth > 0)
    if args.no_bus or (args.mocap_direct and not asked):
        return None
    if args.bus:
        return BusConfig(
            config_file=args.bus, connect=args.bus_connect or (), listen=args.bus_listen or ()
        )
    return BusConfig(
        connect=args.bus_connect or [DEFAULT_ENDPOINT], listen=args.bus_listen or [EPHEMERAL]
    )


def run(args: argparse.Namespace) -> int:
    from groundstation.sitl.build import build_sim
    from groundstation.sitl.lockstep import DEFAULT_TIMEOUT, Barrier, LockstepBus
    from groundstation.sitl.params import FIRMWARE_DIR
    from groundstation.sitl.runner import LinkConfig, SitlRunner

    if not args.speed > 0:
        print("--speed must be positive", file=sys.stderr)
        return 2
    timeout = DEFAULT_TIMEOUT if args.lockstep_timeout is None else args.lockstep_timeout
    if not timeout > 0:
        print("--lockstep-timeout must be positive", file=sys.stderr)
        return 2
    if args.lockstep and bus_config(args) is None:
        print(
            "--lockstep needs the bus for its clock: drop --no-bus (with --mocap-direct, "
            "give --bus-connect)",
            file=sys.stderr,
        )
        return 2
    sim = build_sim(
        args.mission,
        teams=args.teams,
        mocap_direct=args.mocap_direct,
        model=args.model,
        param_dir=args.params or FIRMWARE_DIR,
        seed=args.seed,
    )
    keys = None
    if args.signing_keys:
        from groundstation.secure.signing import SigningKeyError, load_keys

        try:
            keys = load_keys(args.signing_keys, sorted({fc.sysid for fc in sim.fcs}))
        except SigningKeyError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    links = LinkConfig(host=args.host, base_port=args.base_port, stride=args.port_stride)
    barrier = Barrier(sim.n) if args.lockstep else None
    runner = SitlRunner(
        sim,
        links,
        speed=args.speed,
        barrier=barrier,
        lockstep_timeout=timeout,
        signing_keys=keys,
    )
    cfg = bus_config(args)
    if args.lockstep and cfg is None:
        cfg = bus_config(
            argparse.Namespace(**{**vars(args), "bus_connect": None, "debug_truth": 1})
        )
    publisher = None
    if cfg is not None:
        from groundstation.sitl.publish import MocapPublisher

        publisher = MocapPublisher(
            sim,
            cfg,
            team=args.team,
            speed=args.speed,
            truth_hz=args.debug_truth,
            poses=not args.no_bus_poses,
            lockstep=args.lockstep,
        )

    streamer = natnet_streamer(sim, args.mocap, args.mocap_up) if args.mocap else None
    lockstep = None
    if barrier is not None and publisher is not None:
        lockstep = LockstepBus(publisher.session, args.team, runner.ack_threadsafe)
        runner.publish_clock = lockstep.publish

        def on_fault(who: list[str], t: float) -> None:
            print(
                f"lockstep fault at t={t:.3f} s: no answer in {timeout:g} s from "
                f"{'; '.join(barrier.detail(w) for w in who)}; going on without it until it "
                "answers",
                file=sys.stderr,
                flush=True,
            )

        runner.on_fault = on_fault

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
        if keys:
            print(f"MAVLink signing on every link (keys in {args.signing_keys})", flush=True)
        mode = "mocap-direct" if args.mocap_direct else "external navigation from the companion"
        if publisher is not None:
            where = ", ".join([*cfg.connect, *cfg.listen]) or str(cfg.config_file)
            what = "truth only" if args.no_bus_poses else f"mocap gs/{args.team}/drone/<id>/pose"
            print(f"bus: {what} via {where}", flush=True)
            if args.debug_truth > 0:
                print(f"DEBUG truth on gs/{args.team}/sim/truth (not for flight)", flush=True)
        if streamer is not None:
            cmd = streamer.command_address
            served = f", commands udp:{cmd[0]}:{cmd[1]}" if cmd else ""
            print(
                f"mocap as NatNet {streamer.version[0]}.{streamer.version[1]} "
                f"({args.mocap_up.upper()}-up): frames to udp:127.0.0.1:{args.mocap}{served}",
                flush=True,
            )
        pace = (
            f"lockstep on gs/{args.team}/sim/clock, at most {args.speed:g}x"
            if lockstep
            else (f"speed {args.speed:g}")
        )
        print(f"SITL running ({mode}, {pace}); Ctrl-C stops", flush=True)
        try:
            st = await runner.run(args.duration)
        finally:
            runner.close()
            if lockstep is not None:
                lockstep.close()
            if publisher is not None:
                publisher.close()
            if streamer is not None:
                streamer.close()
        print(
            f"stopped after {st.wall:.1f} s: {st.periods} control periods, {st.overruns} overruns, "
            f"CPU {100 * st.cpu_fraction:.0f}% of a core",
            flush=True,
        )
        if barrier is not None:
            b = barrier.stats
            print(
                f"lockstep: {b.barriers} barriers, {b.waits} waited (total {b.wait_total:.1f} s, "
                f"max {1e3 * b.wait_max:.1f} ms), faults {dict(b.faults) or 'none'}",
                flush=True,
            )
        if streamer is not None:
            s = streamer.stats
            print(
                f"NatNet: {s.frames} frames sent, {s.send_errors} not sent, {s.errors} errors",
                flush=True,
            )
        from groundstation.secure.signing import REASONS

        for i, v in enumerate(runner.signing):
            if v is not None and v.stats.refused:
                refused = {k: n for k, n in v.stats.as_dict().items() if n and k in REASONS}
                print(f"vehicle {i + 1}: signing refused {refused}", flush=True)
        return 0

    try:
        return asyncio.run(main())
    except KeyboardInterrupt:
        return 130
