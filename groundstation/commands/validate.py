"""``groundstation validate MISSION [--json] [--dt S]``: schema, feasibility, safety of a mission.

Exit status 0 when the mission is valid (warnings allowed), 1 when it has errors. Every error names
its field path and line; feasibility findings say what, where and when. ``--json`` prints the whole
report (errors, warnings, summary) as one JSON document.
"""

from __future__ import annotations

import argparse
import json
import sys


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mission", metavar="MISSION", help="mission file (.yaml, .yml or .json)")
    parser.add_argument("--json", action="store_true", help="print a machine-readable report")
    parser.add_argument(
        "--dt", type=float, default=0.05, help="sampling step of the plan check, s (default 0.05)"
    )


def run(args: argparse.Namespace) -> int:
    from groundstation.mission.validate import validate_file

    if not args.dt > 0:
        print("--dt must be positive", file=sys.stderr)
        return 2
    report = validate_file(args.mission, dt=args.dt)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2, default=_jsonable))
    else:
        print(report.format_text())
    return 0 if report.ok else 1


def _jsonable(x: object) -> object:
    try:
        return float(x)  # numpy scalars
    except (TypeError, ValueError):
        return str(x)
