"""``groundstation log info|export|check FILE``: read flight recordings (MCAP).

Recordings are what the station writes while it flies a mission (one file per mission, in
``recordings/``) and what ``groundstation evaluate --mcap`` writes for a fast-time run. Every
action reads a file cut short by a crash as well as a complete one. Exit status: 0 done, 1 the
file was truncated or damaged (``check``), 2 the file is missing or not MCAP.
"""

from __future__ import annotations

import argparse
import errno
import json
import sys
from pathlib import Path

_EPILOG = """examples:
  groundstation log info recordings/2026-12-18T15-20-03_exp1.mcap
  groundstation log export run.mcap --csv out/run_csv
  groundstation log check crashed.mcap --out repaired.mcap"""


def configure(p: argparse.ArgumentParser) -> None:
    p.epilog = _EPILOG
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    sub = p.add_subparsers(dest="log_command", metavar="ACTION")
    info = sub.add_parser(
        "info",
        help="topics, message counts, rates, duration and gaps of a recording",
        description="Read the whole recording (a truncated one too) and print per topic its "
        "message count, rate, time span and gaps between consecutive messages.",
    )
    info.add_argument("file", type=Path, metavar="FILE", help="an MCAP recording")
    info.add_argument(
        "--gap", type=float, default=1.0, metavar="S", help="report gaps longer than S (1 s)"
    )
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    export = sub.add_parser(
        "export",
        help="one CSV table per topic (JSON fields flattened to columns)",
        description="Write DIR/<topic>.csv for every topic (/drone/3/pose_in -> "
        "drone.3.pose_in.csv): columns log_time_ns, log_time_s (since the first message), then "
        "the message's fields flattened (pose.position.x, pos.0 ...).",
    )
    export.add_argument("file", type=Path, metavar="FILE", help="an MCAP recording")
    export.add_argument("--csv", type=Path, required=True, metavar="DIR", help="output folder")
    check = sub.add_parser(
        "check",
        help="salvage a truncated recording: count what is readable, optionally repair it",
        description="Read the recording record by record up to its last complete chunk (a file "
        "whose writer was killed has no summary or footer) and report how many messages were "
        "salvaged. With --out, write them to a complete, indexed MCAP file. Exit 0 when the "
        "file was complete, 1 when it was truncated or damaged.",
    )
    check.add_argument("file", type=Path, metavar="FILE", help="an MCAP recording")
    check.add_argument("--out", type=Path, metavar="FIXED.mcap", help="write a complete copy")


def run(args: argparse.Namespace) -> int:
    from groundstation.recorder import NotMcapError

    action = getattr(args, "log_command", None)
    if action is None:
        print("usage: groundstation log {info,export,check} FILE ...", file=sys.stderr)
        return 2
    try:
        if not args.file.is_file():
            raise FileNotFoundError(errno.ENOENT, "no such file", str(args.file))
        return {"info": _info, "export": _export, "check": _check}[action](args)
    except BrokenPipeError:
        raise  # the CLI's own handling (`... | head`)
    except NotMcapError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {e.strerror or e}: {e.filename or args.file}", file=sys.stderr)
        return 2


def _info(args: argparse.Namespace) -> int:
    from groundstation.recorder.summary import format_summary, summarize

    if not args.gap > 0:
        print("error: --gap must be > 0", file=sys.stderr)
        return 2
    s = summarize(args.file, args.gap)
    print(json.dumps(s.to_json(), indent=2) if args.json else format_summary(s))
    return 0


def _export(args: argparse.Namespace) -> int:
    from groundstation.recorder.export import export_csv

    files, rep = export_csv(args.file, args.csv)
    for topic, (path, rows) in files.items():
        print(f"{path}  {rows} rows  ({topic})")
    if not rep.complete:
        print(f"note: {args.file} is truncated ({rep.stopped}); exported what it holds")
    print(f"{len(files)} tables in {args.csv}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from groundstation.recorder import ReadReport, copy_messages, read_messages

    if args.out is not None:
        if args.out.resolve() == args.file.resolve():
            print("error: --out must be another file than FILE", file=sys.stderr)
            return 2
        rep = copy_messages(args.file, args.out)
    else:
        rep = ReadReport()
        for _ in read_messages(args.file, rep):
            pass
    state = "complete" if rep.complete else "TRUNCATED"
    print(
        f"{args.file}: {state}, {rep.messages} messages salvaged from {rep.chunks} chunks "
        f"({rep.good_bytes} of {rep.size} bytes readable)"
    )
    if rep.stopped:
        print(f"  stopped: {rep.stopped}")
    if args.out is not None:
        print(f"wrote {args.out}: {rep.messages} messages, complete and indexed")
    return 0 if rep.complete else 1
