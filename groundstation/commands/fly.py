"""``groundstation fly MISSION``: fly a mission through running companions, standing in for the
station (the flight harness as a command).

It is the bus hub (listens on ``--bus-listen``, default tcp/127.0.0.1:7447, where the companions
and the SITL connect), waits for every drone's companion to report a live flight-controller link,
then: GUIDED, arm, the flight controllers' own take-off to ``--handover`` m (cables slack), the
force loops on (START_CONTROL) tracking the mission's references from that height, the plan played
in real time at 50 Hz to the landing phase (+2 s), and LAND. Ctrl-C at any point sends LAND.

Typical run, four terminals (or ``&``)::

    groundstation sitl MISSION
    groundstation companion --id 1 --mission MISSION    # likewise 2, 3
    groundstation fly MISSION
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", help="mission file")
    parser.add_argument(
        "--bus-listen",
        action="append",
        default=None,
        help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447); repeatable",
    )
    parser.add_argument("--bus", default=None, help="Zenoh JSON5 config file (router, TLS, ...)")
    parser.add_argument("--team", default="team1", help="team name in the bus keys")
    parser.add_argument(
        "--handover", type=float, default=0.5, help="m: FC take-off height, then force control"
    )
    parser.add_argument("--rate", type=float, default=50.0, help="setpoint rate, Hz")
    parser.add_argument("--wait", type=float, default=60.0, help="s to wait for the companions")
    parser.add_argument(
        "--until", type=float, default=None, help="plan time to stop at (default: landing + 2 s)"
    )


def run(args: argparse.Namespace) -> int:
    from groundstation.bus import codec as c
    from groundstation.bus.session import DEFAULT_ENDPOINT, AsyncBus, BusConfig
    from groundstation.companion.harness import FlightHarness, handover_time
    from groundstation.core.planning.reference import compile_plan
    from groundstation.mission import load_mission

    mission = load_mission(args.mission)
    plan = compile_plan(mission)
    ids = list(plan.ids) or list(mission.ids)
    listen = args.bus_listen or ([] if args.bus else [DEFAULT_ENDPOINT])
    cfg = BusConfig(listen=listen, config_file=args.bus)

    def say(msg: str) -> None:
        print(f"[fly {time.strftime('%H:%M:%S')}] {msg}", flush=True)

    async def main() -> int:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        bus = AsyncBus.open(cfg)
        h = FlightHarness(bus, args.team, ids)
        airborne = False

        def ready(i: int) -> bool:
            t = h.latest(i)
            return (
                t is not None
                and bool(t.flags & c.TEL_FC_LINK)
                and bool(t.flags & c.TEL_STATE_FRESH)
            )

        async def step(aw):
            """Await ``aw`` unless Ctrl-C comes first; None if interrupted."""
            task = asyncio.ensure_future(aw)
            stopper = asyncio.ensure_future(stop.wait())
            done, _ = await asyncio.wait({task, stopper}, return_when=asyncio.FIRST_COMPLETED)
            stopper.cancel()
            if task in done:
                return task.result()
            task.cancel()
            return None

        try:
            say(f"waiting for companions {ids} of team {args.team} on {', '.join(listen)}")
            if not await step(h.wait_for(lambda: all(ready(i) for i in ids), args.wait)):
                missing = [i for i in ids if not ready(i)]
                say(f"no live flight-controller link from drones {missing}: giving up")
                return 1
            await asyncio.sleep(1.0)  # external navigation fused for a while
            for code, p1 in (
                (c.CommandCode.SET_MODE, 4.0),
                (c.CommandCode.ARM, 0.0),
                (c.CommandCode.TAKEOFF, args.handover),
            ):
                acks = await h.command_all(code, p1)
                if any(a is None or a.result != 0 for a in acks):
                    say(f"{code.name} refused or unanswered: {acks}")
                    return 1
                airborne = airborne or code is c.CommandCode.TAKEOFF
            say(f"taking off to {args.handover} m")

            def up() -> bool:
                return all((t := h.latest(i)) and t.pos[2] > args.handover - 0.05 for i in ids)

            if not await step(h.wait_for(up, 20.0)):
                say("take-off not reached (or interrupted): landing")
                return 1
            await asyncio.sleep(1.0)
            t0 = handover_time(plan, args.handover)
            t1 = plan.landing_start + 2.0 if args.until is None else args.until
            play = asyncio.ensure_future(h.play(plan, t0, t1, rate_hz=args.rate))
            await asyncio.sleep(0.15)
            acks = await h.command_all(c.CommandCode.START_CONTROL)
            if any(a is None or a.result != 0 for a in acks):
                play.cancel()
                say(f"START_CONTROL refused: {acks}; landing")
                return 1
            say(f"force control on: playing the plan from t={t0:.1f} s to {t1:.1f} s")
            last = time.monotonic()
            while not play.done():
                if stop.is_set():
                    play.cancel()
                    say("interrupted: landing")
                    return 130
                if time.monotonic() - last > 5.0:
                    last = time.monotonic()
                    err = []
                    for i in ids:
                        t = h.latest(i)
                        if t is not None:
                            d = sum((a - b) ** 2 for a, b in zip(t.pos, t.ref_pos, strict=True))
                            err.append(f"{i}: {100 * d**0.5:.1f} cm")
                    say("tracking " + ", ".join(err))
                await asyncio.sleep(0.1)
            return 0
        finally:
            if airborne:
                acks = await h.command_all(c.CommandCode.LAND)
                say(f"LAND sent: {['ok' if a and a.result == 0 else a for a in acks]}")
                await h.wait_for(
                    lambda: all((t := h.latest(i)) and not t.flags & c.TEL_ARMED for i in ids),
                    20.0,
                )
                say("landed" if all(not h.latest(i).flags & c.TEL_ARMED for i in ids) else "!")
            bus.close()

    try:
        return asyncio.run(main())
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
