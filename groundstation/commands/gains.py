"""``groundstation gains [MISSION] [--paper-published]``: print every loop's poles and warnings.

Exit status 1 if any loop is unstable, else 0.
"""

from __future__ import annotations

import argparse

from groundstation.core.control.gains import PAPER_PUBLISHED, PaperGains
from groundstation.core.control.poles import LoopPoles, any_unstable, loop_report


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "mission",
        nargs="?",
        metavar="MISSION",
        help="mission file whose controller gains to check (default: the shipped gains)",
    )
    parser.add_argument(
        "--paper-published",
        action="store_true",
        help="show the paper's own published gains (section V.B) instead",
    )


def _mission_gains(path: str) -> PaperGains | None:
    """The mission's PaperGains if the mission module can provide them, else None."""
    try:
        from groundstation.mission.loader import load_mission
    except ImportError:
        try:
            from groundstation.mission import load_mission  # type: ignore[attr-defined,no-redef]
        except ImportError:
            print(f"{path}: mission-gain loading arrives with the mission module; showing defaults")
            return None
    mission = load_mission(path)
    if hasattr(mission, "paper_gains"):
        return mission.paper_gains()
    gains = getattr(mission, "gains", None)
    if isinstance(gains, PaperGains):
        return gains
    print(f"{path}: no controller gains found in this mission; showing defaults")
    return None


def _fmt_pole(p: complex) -> str:
    if abs(p.imag) < 1e-9:
        return f"{p.real:.2f}"
    return f"{p.real:.2f}{'+' if p.imag >= 0 else '-'}{abs(p.imag):.2f}j"


def format_table(rows: list[LoopPoles], title: str) -> str:
    lines = [title, ""]
    header = (
        f"{'loop':<16} {'axis':<6} {'rate':>6} {'poles (rad/s)':<30} {'slowest tau':>11}  notes"
    )
    lines += [header, "-" * len(header)]
    for r in rows:
        poles = ", ".join(_fmt_pole(p) for p in r.poles)
        tc = "inf" if r.time_constant == float("inf") else f"{r.time_constant:.3f} s"
        notes = "; ".join(r.warnings) if r.warnings else "ok"
        lines.append(f"{r.loop:<16} {r.axis:<6} {1 / r.dt:>4.0f}Hz {poles:<30} {tc:>11}  {notes}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.paper_published:
        gains, title = PAPER_PUBLISHED, "Paper's published gains (section V.B), SI units"
    else:
        gains, title = PaperGains(), "Shipped default gains (SI units)"
        if getattr(args, "mission", None):
            try:
                mg = _mission_gains(args.mission)
            except Exception as exc:  # the mission module reports its own errors
                print(f"{args.mission}: {exc}")
                return 2
            if mg is not None:
                gains, title = mg, f"Gains of mission {args.mission}"
    rows = loop_report(gains)
    print(format_table(rows, title))
    if any_unstable(rows):
        print("\nUNSTABLE: at least one loop has a pole with Re >= 0")
        return 1
    n_warn = sum(len(r.warnings) for r in rows)
    print(f"\n{n_warn} warning(s)" if n_warn else "\nall loops ok")
    return 0
