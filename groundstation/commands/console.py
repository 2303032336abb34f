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
    p.add_argument(
        "--replay",
        type=Path,
        default=None,
        metavar="FILE",
        help="play a station's flight recording (flights/*.mcap) instead of a live station: the "
        "same scene, panels and plots, with play, pause, rate and a time slider; read-only",
    )


def run(args: argparse.Namespace) -> int:
    from groundstation.client import Station
    from groundstation.console.app import ConsoleApp

    if args.mission is not None and not args.mission.is_file():
        print(f"error: no mission file {args.mission}", file=sys.stderr)
        return 2
    if args.replay is not None:
        return _replay(args)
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


def _replay(args: argparse.Namespace) -> int:
    """The console on a recording: the client's in-memory transport answered by the replay."""
    from groundstation.client import Station
    from groundstation.client.transport import LocalTransport
    from groundstation.console.app import ConsoleApp
    from groundstation.console.replay import ReplayControls, ReplayError, ReplayStation, Timeline
    from groundstation.recorder import NotMcapError

    print(f"reading {args.replay} ...", flush=True)
    try:
        tl = Timeline.load(args.replay)
    except (OSError, NotMcapError, ReplayError) as e:
        print(f"error: cannot replay {args.replay}: {e}", file=sys.stderr)
        return 2
    cut = "" if tl.report.complete else f" (cut short: {tl.report.stopped})"
    print(
        f"{tl.path.name}: team {tl.team}, {tl.duration:.1f} s, "
        f"{sum(len(ts) for ts, _ in tl.streams.values())} station messages{cut}",
        flush=True,
    )
    rs = ReplayStation(tl, tl.team)
    transport = LocalTransport(rs.handle, team=tl.team, endpoint=f"replay of {tl.path.name}")
    station = Station(transport.endpoint, tl.team, timeout=10.0, transport=transport)
    app = ConsoleApp(station, host=args.host, port=args.port, rate=args.rate, read_only=True)
    rs.on_rewind = app.model.rewind
    controls = ReplayControls(app.server.gui, rs)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        app.start()
        rs.start(transport.push)
        rs.seek(0.0)
        print(f"console on {app.url} (replay; Play starts it)", flush=True)
        while not stop.wait(0.25):
            controls.refresh()
    except KeyboardInterrupt:
        pass
    finally:
        rs.stop()
        app.close()
        station.close()
    return 0
