"""``groundstation mission``: mission-language utilities."""

from __future__ import annotations

import argparse
import json
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="mission_command", metavar="ACTION")
    sub.add_parser("schema", help="print the JSON Schema of mission files")
    check = sub.add_parser("check", help="parse a mission file and report schema errors")
    check.add_argument("file")
    phases = sub.add_parser("phases", help="print the compiled plan's phases")
    phases.add_argument("file")


def run(args: argparse.Namespace) -> int:
    action = getattr(args, "mission_command", None)
    if action == "schema":
        from groundstation.mission.schema import mission_json_schema

        json.dump(mission_json_schema(), sys.stdout, indent=2, ensure_ascii=False)
        print()
        return 0
    if action in ("check", "phases"):
        from groundstation.mission.loader import MissionError, load_mission

        try:
            mission = load_mission(args.file)
        except MissionError as e:
            print(e, file=sys.stderr)
            return 1
        if action == "check":
            print(f"{args.file}: ok ({len(mission.ids)} drones, {len(mission.plan)} steps)")
            return 0
        from groundstation.core.planning.reference import PlanError, compile_plan

        try:
            plan = compile_plan(mission)
        except PlanError as e:
            print(f"{args.file}: {e}", file=sys.stderr)
            return 1
        for ph in plan.phases:
            still = " stationary" if ph.stationary else ""
            print(f"{ph.start:8.2f} {ph.end:8.2f}  {ph.kind:10s} {ph.name}{still}")
        print(f"duration {plan.duration:.2f} s")
        return 0
    print("usage: groundstation mission {schema,check,phases} ...", file=sys.stderr)
    return 2
