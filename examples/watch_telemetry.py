"""Watch the team's telemetry and events, and react: pause the team when a drone's tracking error
or link goes bad. A second script beside the one that flies (or beside the console).

    python examples/watch_telemetry.py --endpoint tcp/127.0.0.1:7447 --max-error 0.15

Prints one line per drone every ``--every`` s and every station event as it arrives; when a flying
drone's |position − reference| exceeds ``--max-error`` m (or its link is lost) it asks the station
to pause (the team holds, plan time frozen) — once — and says so. Ends after ``--duration`` s.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

from groundstation.client import ApiError, connect_sync


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447")
    p.add_argument("--team", default="team1")
    p.add_argument("--max-error", type=float, default=0.15, help="m, tracking error that pauses")
    p.add_argument("--every", type=float, default=2.0, help="s between telemetry lines")
    p.add_argument("--duration", type=float, default=60.0, help="s to watch")
    p.add_argument("--json", default=None, help="write what was seen and done here")
    args = p.parse_args(argv)
    seen = {"telemetry": 0, "events": 0, "reaction": None, "worst_error": {}}
    stop = threading.Event()
    with connect_sync(args.endpoint, args.team) as gs:

        def events() -> None:
            with gs.events_stream() as sub:
                while not stop.is_set():
                    try:
                        ev = sub.get(timeout=0.5)
                    except TimeoutError:
                        continue
                    except StopIteration:
                        return
                    seen["events"] += 1
                    print(f"event  [{ev.source}] {ev.code}: {ev.text}", flush=True)

        t_ev = threading.Thread(target=events, daemon=True)
        t_ev.start()
        end = time.monotonic() + args.duration
        next_line = 0.0
        with gs.telemetry() as sub:
            while time.monotonic() < end:
                try:
                    states = sub.get(timeout=1.0)
                except TimeoutError:
                    print("no telemetry from the station for 1 s", flush=True)
                    continue
                seen["telemetry"] += 1
                status = gs.status() if seen["reaction"] is None else None
                for d in states.drones:
                    err = math.dist(d.pos, d.ref_pos) if d.controlling else 0.0
                    w = seen["worst_error"]
                    w[d.id] = max(w.get(d.id, 0.0), err)
                    bad = (d.controlling and err > args.max_error) or d.link == "lost"
                    if bad and status is not None and status.state.value == "FLYING":
                        why = (
                            f"drone {d.id} link lost"
                            if d.link == "lost"
                            else f"drone {d.id} {100 * err:.1f} cm off its reference"
                        )
                        try:
                            tr = gs.pause(reason=f"watch_telemetry: {why}")
                            seen["reaction"] = f"paused: {why} ({tr.state.value})"
                        except ApiError as e:
                            seen["reaction"] = f"pause refused: {e}"
                        print(f"REACTION {seen['reaction']}", flush=True)
                        status = None
                if time.monotonic() >= next_line:
                    next_line = time.monotonic() + args.every
                    for d in states.drones:
                        print(
                            f"drone {d.id} link {d.link:5s} armed {d.armed!s:5s} "
                            f"pos ({d.pos[0]:+.2f}, {d.pos[1]:+.2f}, {d.pos[2]:+.2f}) "
                            f"D̂z {d.d_hat[2]:+.2f} N loop {d.loop_hz:.0f} Hz "
                            f"mocap {d.mocap.state} battery {d.battery_pct}%",
                            flush=True,
                        )
        stop.set()
        t_ev.join(2.0)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(seen, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
