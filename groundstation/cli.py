"""The ``groundstation`` command: one entry point whose sub-commands only parse and delegate.

Each sub-command lives in ``groundstation/commands/<name>.py`` and defines
``configure(parser: argparse.ArgumentParser) -> None`` and ``run(args: argparse.Namespace) -> int``.
Modules are imported lazily so ``groundstation --help`` stays fast and one broken shell cannot
break the others.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from types import ModuleType

COMMANDS: dict[str, tuple[str, str]] = {
    "sim": (
        "sim",
        "run the whole simulated stack: station, SITL vehicles (NatNet mocap), companions",
    ),
    "station": ("station", "run the ground-station service: mocap in, companions, missions, API"),
    "relay": (
        "relay",
        "run the mocap relay: NatNet in, each drone's pose out (apart from the station)",
    ),
    "console": ("console", "serve the operator's browser console (a client of the station)"),
    "stack": ("stack", "alias of `sim MISSION --fly`: the simulated stack flies the mission once"),
    "evaluate": ("evaluate", "fly a mission in fast time and report tracking metrics"),
    "gains": ("gains", "print the poles of every control loop and warn about bad ones"),
    "validate": ("validate", "check a mission file: schema, feasibility and safety"),
    "mission": ("mission", "mission-language utilities (schema for editors)"),
    "sitl": ("sitl", "run ArduPilot-style simulated vehicles over MAVLink, paced to the clock"),
    "companion": ("companion", "run one drone's companion-computer controller process"),
    "fly": ("fly", "fly a mission once through a running station (upload, preflight, start)"),
    "log": ("log", "read flight recordings (MCAP): info, export to CSV, check and repair"),
    "secure": ("secure", "bus security: a CA, per-role certificates and access-controlled configs"),
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Ground station for quadcopters carrying one cable-suspended payload.",
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = None
    if argv:
        wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        # Only import the module whose parser is needed (or all, for `--help` listings of one).
        if wanted == name:
            _load(module).configure(p)
        p.set_defaults(_module=module)
    return parser


def _load(module: str) -> ModuleType:
    return importlib.import_module(f"groundstation.commands.{module}")


def _version() -> str:
    from groundstation import __version__

    return f"groundstation {__version__}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    try:
        return int(_load(args._module).run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `groundstation ... | head`: the reader left; exit quietly as Unix tools do.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
