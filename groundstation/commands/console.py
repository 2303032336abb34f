"""``groundstation console``: the operator's browser console, a client of a running station.

Serves on 127.0.0.1 (``--host`` to change it) and prints its URL. The station may start later:
the console waits for it. Everything it does goes through ``groundstation.client``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the station's Zenoh endpoint")
    p.add_argument("--team", default="team1", help="team name in the bus keys")
    p.add_argument("--host", default="127.0.0.1", help="address the web server binds")
    p.add_argument("--port", type=int, default=8080, help="web server port (0: any free one)")
    p.add_argument(
        "--mission",
        type=Path,
        default=None,
        help="mission file to draw when the station flies it (else the station's or an upload)",
    )
    p.add_argument("--rate", type=float, default=30.0, help="scene updates per second")
    p.add_argument(
        "--preview-hz",
        type=float,
        default=8.0,
        help="most formation checks a second while a gizmo is dragged (the station's load)",
    )
    p.add_argument("--stats", type=Path, default=None, help="write timing statistics here (JSON)")


def run(args: argparse.Namespace) -> int:
    from groundstation.client import Station
    from groundstation.console.app import ConsoleApp

    if args.mission is not None and not args.mission.is_file():
        print(f"error: no mission file {args.mission}", file=sys.stderr)
        return 2
    station = Station(args.endpoint, args.team, timeout=10.0)
    app = ConsoleApp(
        station,
        host=args.host,
        port=args.port,
        rate=args.rate,
        mission_file=args.mission,
        stats_file=args.stats,
        preview_interval=1.0 / max(args.preview_hz, 0.1),
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):  # after the Zenoh session took its own SIGINT
        signal.signal(sig, lambda *_: stop.set())
    try:
        app.start()
        print(f"console on {app.url} (station {args.endpoint}, team {args.team})", flush=True)
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        station.close()
    return 0
