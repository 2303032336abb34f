"""Where a recording goes: one file per mission flown, named by its start time and mission."""

from __future__ import annotations

import re
from datetime import datetime
from pathlib import Path

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(mission_name: str) -> str:
    """A mission name as a file-name part: its extension dropped (``exp1.yaml`` → ``exp1``),
    anything but letters, digits, ``.``, ``_`` and ``-`` replaced by ``_``; ``mission`` if empty."""
    stem = Path(mission_name).name
    for ext in (".yaml", ".yml", ".json"):
        if stem.lower().endswith(ext):
            stem = stem[: -len(ext)]
    stem = _UNSAFE.sub("_", stem).strip("._-")
    return stem[:80] or "mission"


def recording_path(folder: str | Path, mission_name: str, now: datetime) -> Path:
    """``folder/2026-12-18T15-20-03_<mission>.mcap`` for a mission started at ``now`` (pass
    the time in: nothing here reads a clock; colons are avoided, as Windows forbids them)."""
    return Path(folder) / f"{now:%Y-%m-%dT%H-%M-%S}_{safe_name(mission_name)}.mcap"
