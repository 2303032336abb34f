"""``groundstation log export --csv``: one CSV table per topic, JSON fields flattened to columns.

Nested objects become dotted columns (``pose.position.x``), arrays indexed ones (``pos.0``);
the first columns are ``log_time_ns`` and ``log_time_s`` (seconds since the recording's first
message).
Two passes over the file: the first collects every topic's columns (messages of one topic may
differ, e.g. an optional field), the second writes the rows.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from groundstation.recorder.reader import ReadReport, read_messages


def flatten(value: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{"a": {"b": 1}, "v": [1, 2]}`` → ``{"a.b": 1, "v.0": 1, "v.1": 2}``; a scalar at the
    top is column ``value``; an empty object or list is an empty cell."""
    out = {} if out is None else out
    if isinstance(value, dict) and value:
        for k, v in value.items():
            flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(value, list) and value:
        for k, v in enumerate(value):
            flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    else:
        out[prefix or "value"] = "" if value is None or value in ({}, []) else value
    return out


def csv_name(topic: str) -> str:
    """``/drone/3/pose_in`` → ``drone.3.pose_in.csv``."""
    stem = topic.strip("/").replace("/", ".") or "root"
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in stem) + ".csv"


def _rows(path: str | Path, rep: ReadReport):
    for m in read_messages(path, rep):
        if m.encoding != "json":
            continue
        try:
            yield m, flatten(json.loads(m.data))
        except ValueError:
            yield m, {"value": m.data.decode("utf-8", "replace")}


def export_csv(
    path: str | Path, folder: str | Path
) -> tuple[dict[str, tuple[Path, int]], ReadReport]:
    """Write ``folder/<topic>.csv`` for every JSON topic of ``path``; returns {topic: (file,
    rows)} and the read report (a truncated file exports what it salvages)."""
    cols: dict[str, dict[str, None]] = {}
    t0 = None
    for m, row in _rows(path, ReadReport()):
        c = cols.setdefault(m.topic, {})
        for k in row:
            c.setdefault(k, None)
        t0 = m.log_time_ns if t0 is None else min(t0, m.log_time_ns)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Any] = {}
    writers: dict[str, csv.DictWriter] = {}
    counts: dict[str, int] = dict.fromkeys(cols, 0)
    rep = ReadReport()
    try:
        for topic, c in cols.items():
            files[topic] = open(out / csv_name(topic), "w", newline="", encoding="utf-8")  # noqa: SIM115
            writers[topic] = csv.DictWriter(
                files[topic], ["log_time_ns", "log_time_s", *c], restval=""
            )
            writers[topic].writeheader()
        for m, row in _rows(path, rep):
            w = writers.get(m.topic)
            if w is None:  # a topic past the end the first pass saw (the file grew)
                continue
            w.writerow(
                {"log_time_ns": m.log_time_ns, "log_time_s": (m.log_time_ns - t0) / 1e9, **row}
            )
            counts[m.topic] += 1
    finally:
        for f in files.values():
            f.close()
    return {t: (out / csv_name(t), counts[t]) for t in cols}, rep
