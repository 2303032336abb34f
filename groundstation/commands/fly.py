"""``groundstation fly [MISSION]``: fly a mission once through a running station, from the shell.

A thin script over :mod:`groundstation.client`: upload ``MISSION`` (if given; else the station's
loaded mission), run preflight until it passes, start, print the station's events until the
team has LANDED (or ABORTED). Ctrl-C asks the station to land the team.

    groundstation station MISSION --mocap natnet      # beside the mocap system
    groundstation fly MISSION --endpoint tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", nargs="?", default=None, help="mission file to upload first")
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the station's endpoint")
    p.add_argument("--team", default="team1", help="team name in the bus keys")
    p.add_argument(
        "--preflight-timeout",
        type=float,
        default=90.0,
        help="s to wait for the preflight checklist to pass",
    )
    p.add_argument(
        "--takeoff-only",
        action="store_true",
        help="take off and hold at the plan's hover instead of flying the plan",
    )


def say(msg: str) -> None:
    print(f"[fly {time.strftime('%H:%M:%S')}] {msg}", flush=True)


async def fly_once(
    endpoint: str, team: str, timeout: float, mission: str | None = None, takeoff_only: bool = False
) -> int:
    """Upload (optional), preflight until it passes, start, wait for LANDED; print the events."""
    from groundstation.bus.api import ApiError, TeamState
    from groundstation.client import StationTimeout, connect

    async with connect(endpoint, team) as gs:
        t_up = time.monotonic() + timeout
        while True:
            try:
                await gs.status()
                break
            except StationTimeout:
                if time.monotonic() > t_up:
                    say(f"no station for team {team} at {endpoint} after {timeout:g} s")
                    return 1
                say(f"waiting for the station of team {team} at {endpoint}")
        try:
            if mission is not None:
                info = await gs.upload_mission(mission)
                say(f"mission {info.name} uploaded (sha256 {info.sha256[:12]})")
            t_end = time.monotonic() + timeout
            while not (rep := await gs.preflight()).ok:
                if time.monotonic() > t_end:
                    say("preflight never passed:")
                    for i in rep.failures():
                        say(
                            f"  {'drone ' + str(i.drone) if i.drone else 'team'} {i.name}: "
                            f"{i.detail}"
                        )
                    return 1
                await asyncio.sleep(1.0)
        except ApiError as e:
            say(f"refused: {e}")
            return 1
        say(
            f"preflight passed ({len(rep.warnings())} warnings); "
            f"{'taking off' if takeoff_only else 'starting'}"
        )

        async def show_events() -> None:
            async for ev in gs.events_stream():
                say(f"[{ev.source}] {ev.code}: {ev.text}")

        shown = asyncio.create_task(show_events())
        try:
            if takeoff_only:
                await gs.takeoff()
                st = await gs.wait_for_state("PAUSED", timeout=300)
            else:
                await gs.start()
                st = await gs.wait_for_state("LANDED", timeout=24 * 3600)
        except (KeyboardInterrupt, asyncio.CancelledError):
            say("interrupted: asking the station to land the team")
            await gs.land(reason="fly interrupted")
            st = await gs.wait_for_state("LANDED", timeout=120)
        finally:
            await asyncio.sleep(0.2)
            shown.cancel()
        say(f"{st.state.value}: {st.cause}")
        return 0 if st.state in (TeamState.LANDED, TeamState.PAUSED) else 1


def run(args: argparse.Namespace) -> int:
    try:
        return asyncio.run(
            fly_once(
                args.endpoint, args.team, args.preflight_timeout, args.mission, args.takeoff_only
            )
        )
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
