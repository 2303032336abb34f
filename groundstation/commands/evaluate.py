"""``groundstation evaluate MISSION``: take-off, mission and landing in fast time, then a report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from groundstation.core.control import CONTROLLER_NAMES


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", type=Path, help="mission file (YAML or JSON)")
    p.add_argument(
        "--controller",
        choices=CONTROLLER_NAMES,
        default="paper",
        help="paper: force/torque observers (default); no-observer: own-weight feed-forward "
        "only; cascade: a stock-autopilot PID cascade",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of wind gusts and sensor noise")
    p.add_argument("--out", type=Path, help="write metrics.json and PNG plots to this folder")
    p.add_argument(
        "--perfect-navigation",
        action="store_true",
        help="feed the controllers the true state (isolates control from estimation error)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print metrics as JSON instead of a table")
    p.add_argument(
        "--mcap",
        type=Path,
        metavar="PATH",
        help="write the flight log as an MCAP recording (read it with `groundstation log`)",
    )


def _warm_up(mission: object, cfg: object) -> None:
    """Compile (or load from cache) every numba kernel the run uses before the timed loop, so
    ``wall_seconds`` measures simulation, not compilation (10–30 s on a fresh install)."""
    from dataclasses import replace

    from groundstation.core.planning.reference import compile_plan
    from groundstation.evaluate.runner import run_mission

    short = compile_plan(mission).takeoff_end + 0.5
    run_mission(mission, replace(cfg, stop_after_s=short))


def run(args: argparse.Namespace) -> int:
    from groundstation.evaluate.metrics import format_table
    from groundstation.evaluate.runner import RunConfig, run_mission
    from groundstation.mission import MissionError, load_mission

    try:
        mission = load_mission(args.mission)
    except MissionError as e:
        print(f"error: {args.mission} is not a valid mission:", file=sys.stderr)
        print(str(e), file=sys.stderr)
        print(f"hint: groundstation validate {args.mission}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: cannot read {args.mission}: {e.strerror or e}", file=sys.stderr)
        return 2

    cfg = RunConfig(
        controller=args.controller, seed=args.seed, perfect_navigation=args.perfect_navigation
    )
    show = not args.no_progress and sys.stderr.isatty()
    if show:
        print("preparing kernels (compiled once, then cached)...", file=sys.stderr, flush=True)
    _warm_up(mission, cfg)
    if show:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        with Progress(
            TextColumn("[bold]simulating[/] {task.description}"),
            BarColumn(),
            TextColumn("{task.completed:>6.1f}/{task.total:.1f} s sim"),
            TimeRemainingColumn(),
            transient=True,
        ) as bar:
            task = bar.add_task(args.mission.name, total=1.0)

            def progress(t: float, total: float) -> None:
                bar.update(task, completed=t, total=total)

            result = run_mission(mission, cfg, progress=progress, mission_name=args.mission.name)
    else:
        result = run_mission(mission, cfg, mission_name=args.mission.name)

    metrics = result.metrics
    if args.json:
        print(json.dumps(metrics.to_json(), indent=2))
    else:
        print(format_table(metrics))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "metrics.json").write_text(json.dumps(metrics.to_json(), indent=2) + "\n")
        from groundstation.evaluate.plots import write_plots

        title = f"{args.mission.name}: {args.controller}, seed {args.seed}"
        paths = write_plots(result.log, args.out, result.window, title)
        if not args.json:
            print(f"\nwrote {args.out / 'metrics.json'} and {', '.join(p.name for p in paths)}")
    if args.mcap:
        from groundstation.recorder import write_flight_log

        meta = {"controller": args.controller, "seed": str(args.seed)}
        text = args.mission.read_text(encoding="utf-8")
        n = write_flight_log(
            args.mcap, result.log, mission_name=args.mission.name, mission_text=text, metadata=meta
        )
        if not args.json:
            print(f"wrote {args.mcap}: {n} messages")
    return 1 if metrics.collisions else 0
