"""Errors of the mission language: one exception carrying every issue found in a file."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class MissionIssue:
    """One problem in a mission file.

    ``path`` is a field path like ``plan[3].gammas.2`` ("" for the whole document); ``line`` and
    ``column`` are 1-based positions in the file when known.
    """

    path: str
    message: str
    line: int | None = None
    column: int | None = None
    loc: tuple = field(default=(), repr=False, compare=False)
    """Raw location (keys and indices) used to find the line; internal."""

    def __str__(self) -> str:
        where = ""
        if self.line is not None:
            where = f"line {self.line}" + (f", column {self.column}" if self.column else "") + ": "
        return f"{where}{self.path or '<document>'}: {self.message}"


class MissionError(Exception):
    """A mission file (or mission object) is invalid; ``issues`` lists every problem found."""

    def __init__(self, issues: list[MissionIssue], filename: str | None = None):
        self.issues = list(issues)
        self.filename = filename
        super().__init__(self._text())

    def _text(self) -> str:
        head = f"{self.filename}: " if self.filename else ""
        n = len(self.issues)
        lines = [f"{head}{n} problem{'s' if n != 1 else ''} in mission"]
        lines += [f"  {issue}" for issue in self.issues]
        return "\n".join(lines)


def format_loc(loc: tuple, data: object = None) -> str:
    """``('plan', 3, 'gammas', 2)`` → ``plan[3].gammas.2``; list indices are bracketed.

    With ``data`` (the raw document) loc entries that are not in the document (pydantic's union
    tags such as ``goto``) are dropped, and ints are bracketed only when they index a list.
    """
    out = ""
    node = data
    for part in loc:
        if isinstance(node, list | tuple) and isinstance(part, int):
            out += f"[{part}]"
            node = node[part] if 0 <= part < len(node) else None
            continue
        if isinstance(node, dict):
            key = find_key(node, part)
            if key is not MISSING:
                out += f".{part}" if out else str(part)
                node = node[key]
                continue
        if data is not None and isinstance(part, str) and is_tag(part):
            continue
        if isinstance(part, int) and data is None:
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
        node = None
    return out


MISSING = object()


def describe_value(v: object, number: bool = True) -> str:
    """How a type error names the value it found: ``the bool true (a bool is not a number)``,
    ``the string '1.5' (write a number without quotes)`` (hints only when ``number`` is wanted)."""
    if isinstance(v, bool):
        return f"the bool {str(v).lower()}" + (" (a bool is not a number)" if number else "")
    if isinstance(v, str):
        return f"the string {v[:40]!r}" + (" (write a number without quotes)" if number else "")
    if v is None:
        return "null"
    if isinstance(v, int | float):
        return f"the {type(v).__name__} {v!r}"
    return "a list" if isinstance(v, list | tuple) else f"a {type(v).__name__}"


def find_key(d: dict, part: object) -> object:
    """The key of ``d`` equal to ``part`` or with the same text (JSON keys are strings)."""
    try:
        if part in d:
            return part
    except TypeError:
        pass
    s = str(part)
    for k in d:
        if str(k) == s:
            return k
    return MISSING


TAGS = frozenset({"takeoff", "goto", "hold", "formation", "land"})


def is_tag(part: str) -> bool:
    """Whether a pydantic loc entry names a union member rather than a field."""
    return part in TAGS or "[" in part or part.startswith("function-")
