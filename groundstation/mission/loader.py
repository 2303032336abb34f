"""Load mission files (YAML or JSON) into :class:`~groundstation.mission.schema.Mission`.

Every problem becomes a :class:`MissionIssue` with its field path and, where the file shows it,
its line and column: YAML positions come from ``yaml.compose`` node marks, JSON positions from a
small position-recording scan of the (already validated) JSON text. Bad input never escapes as
anything but :class:`MissionError`.

Hostile or broken text is refused before validation (:mod:`groundstation.mission.limits`): more
than ``max_bytes`` (1 MiB by default), a YAML alias bomb or recursive alias, a document of more
than 100 000 nodes or nested more than 32 deep, a parse over its time bound, and a mapping with
the same key twice (YAML and JSON would silently keep the last: both lines are reported).
"""

from __future__ import annotations

import bisect
import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from groundstation.mission.errors import (
    MISSING,
    MissionError,
    MissionIssue,
    describe_value,
    find_key,
    format_loc,
    is_tag,
)
from groundstation.mission.limits import (
    DEFAULT_LIMITS,
    Budget,
    Limits,
    RefusedError,
    check_size,
    size_issue,
)
from groundstation.mission.schema import Mission
from groundstation.mission.yamlsafe import compose

__all__ = [
    "DEFAULT_LIMITS",
    "Limits",
    "MissionError",
    "MissionIssue",
    "SourceMap",
    "load_mission",
    "load_mission_with_positions",
    "parse_mission",
    "parse_mission_with_positions",
    "read_text",
    "source_map",
]


def load_mission(
    path: str | Path, *, max_bytes: int | None = None, limits: Limits = DEFAULT_LIMITS
) -> Mission:
    """Read and validate a mission file (.yaml, .yml or .json) of at most ``max_bytes`` bytes
    (default ``limits.max_bytes``, 1 MiB)."""
    return load_mission_with_positions(path, max_bytes=max_bytes, limits=limits)[0]


def parse_mission(
    text: str,
    filename: str = "<mission>.yaml",
    *,
    max_bytes: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> Mission:
    """Validate mission ``text``; the format follows ``filename``'s suffix (YAML by default).
    Text over ``max_bytes`` UTF-8 bytes (default ``limits.max_bytes``, 1 MiB) is refused."""
    return parse_mission_with_positions(text, filename, max_bytes=max_bytes, limits=limits)[0]


def load_mission_with_positions(
    path: str | Path, *, max_bytes: int | None = None, limits: Limits = DEFAULT_LIMITS
) -> tuple[Mission, SourceMap]:
    """Like :func:`load_mission`, also returning where every field is in the file."""
    limits = _with_max_bytes(limits, max_bytes)
    text = read_text(path, limits.max_bytes)
    return parse_mission_with_positions(text, str(path), limits=limits)


def parse_mission_with_positions(
    text: str,
    filename: str = "<mission>.yaml",
    *,
    max_bytes: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> tuple[Mission, SourceMap]:
    """Like :func:`parse_mission`, also returning the :class:`SourceMap` of ``text`` (one parse)."""
    limits = _with_max_bytes(limits, max_bytes)
    fmt = _format_of(filename, text)
    data, positions = _parse(text, fmt, filename, limits)
    return _validate(data, positions, filename), SourceMap(positions)


def source_map(
    text: str,
    filename: str = "<mission>.yaml",
    *,
    max_bytes: int | None = None,
    limits: Limits = DEFAULT_LIMITS,
) -> SourceMap:
    """Positions of the fields of mission ``text`` (YAML or JSON by ``filename``), without
    validating it; empty when the text does not parse or is refused."""
    limits = _with_max_bytes(limits, max_bytes)
    try:
        _, positions = _parse(text, _format_of(filename, text), filename, limits)
    except MissionError:
        positions = None
    return SourceMap(positions)


def read_text(path: str | Path, max_bytes: int) -> str:
    """A mission file's text; never reads more than ``max_bytes`` + 1 bytes (a device or a
    huge file is refused, not read to the end)."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            raw = f.read(max_bytes + 1)
        if len(raw) > max_bytes:
            size = path.stat().st_size if path.is_file() else len(raw)
            raise MissionError([size_issue(max(size, len(raw)), max_bytes)], str(path))
        text = raw.decode("utf-8")
    except (OSError, ValueError) as e:  # UnicodeDecodeError; a NUL in the path
        raise MissionError([MissionIssue("", f"cannot read the file: {e}")], str(path)) from None
    return text.replace("\r\n", "\n").replace("\r", "\n")  # as Path.read_text's newlines


def _with_max_bytes(limits: Limits, max_bytes: int | None) -> Limits:
    if max_bytes is None or max_bytes == limits.max_bytes:
        return limits
    return dataclasses.replace(limits, max_bytes=max_bytes)


def _validate(data: Any, positions: _Pos | None, filename: str) -> Mission:
    if not isinstance(data, dict):
        raise MissionError(
            [MissionIssue("", f"a mission must be a mapping, got {type(data).__name__}", 1, 1)],
            filename,
        )
    try:
        return Mission.model_validate(data)
    except ValidationError as e:
        issues = [_issue(err["loc"], _message(err), data, positions) for err in _errors(e)]
    except MissionError as e:
        issues = [_issue(i.loc, i.message, data, positions) for i in e.issues]
    except (RecursionError, MemoryError, ValueError, TypeError, AttributeError) as e:
        issues = [MissionIssue("", f"cannot validate the mission: {type(e).__name__}: {e}")]
    raise MissionError(issues, filename)


# --- parsing -------------------------------------------------------------------------------------


@dataclass
class _Pos:
    """Where a value starts (1-based) and, for containers, where its children are."""

    line: int
    column: int
    keys: dict[str, tuple[int, int, _Pos]] = field(default_factory=dict)
    items: list[_Pos] = field(default_factory=list)


class SourceMap:
    """Where the fields of a mission file are: field paths → 1-based (line, column).

    A path is a tuple of keys and list indices as in the document, e.g. ``("plan", 3)`` (where the
    fourth plan step starts) or ``("plan", 3, "gammas")`` (where its ``gammas`` key is); keys match
    by their text, so ``("team", "formation", 2)`` finds the YAML key ``2`` and the JSON key
    ``"2"``. A mapping key's position is that of the key; a list item's is that of the item.
    Built by the loader for YAML (node marks) and JSON (a position-recording scan).
    """

    def __init__(self, root: _Pos | None = None):
        self._root = root

    def __bool__(self) -> bool:
        return self._root is not None

    def _walk(self, path: tuple) -> tuple[int, tuple[int, int] | None]:
        """(how many parts of ``path`` were found, position of the deepest found part)."""
        pos = self._root
        if pos is None:
            return 0, None
        best = (pos.line, pos.column)
        for depth, part in enumerate(path):
            if isinstance(part, int) and not isinstance(part, bool) and pos.items:
                if not 0 <= part < len(pos.items):
                    return depth, best
                pos = pos.items[part]
                best = (pos.line, pos.column)
                continue
            key = str(part)
            if key not in pos.keys:
                return depth, best
            kl, kc, pos = pos.keys[key]
            best = (kl, kc)
        return len(path), best

    def get(self, path: tuple) -> tuple[int, int] | None:
        """Position of ``path`` when every part of it is in the file, else None."""
        found, best = self._walk(tuple(path))
        return best if found == len(path) else None

    def locate(self, path: tuple) -> tuple[int | None, int | None]:
        """Position of the deepest part of ``path`` present in the file ((None, None) when the
        map is empty): a missing field points at its parent."""
        _, best = self._walk(tuple(path))
        return best if best is not None else (None, None)

    def __contains__(self, path: object) -> bool:
        return isinstance(path, tuple) and self.get(path) is not None


def _format_of(filename: str, text: str) -> str:
    suffix = Path(filename).suffix.lower()
    if suffix == ".json":
        return "json"
    if suffix in (".yaml", ".yml"):
        return "yaml"
    return "json" if text.lstrip().startswith(("{", "[")) else "yaml"


def _parse(text: str, fmt: str, filename: str, limits: Limits) -> tuple[Any, _Pos | None]:
    try:
        check_size(text, limits.max_bytes)
        if fmt == "json":
            return _parse_json(text, filename, limits)
        return _parse_yaml(text, filename, limits)
    except RefusedError as e:
        raise MissionError(e.issues, filename) from None


def _parse_json(text: str, filename: str, limits: Limits) -> tuple[Any, _Pos | None]:
    budget = Budget(limits)
    _json_depth(text, budget)  # before json.loads and the scanner recurse
    repeated: list[str] = []
    try:
        data = json.loads(text, object_pairs_hook=lambda pairs: _json_object(pairs, repeated))
    except json.JSONDecodeError as e:
        issue = MissionIssue("", f"JSON syntax error: {e.msg}", e.lineno, e.colno)
        raise MissionError([issue], filename) from None
    except (RecursionError, ValueError) as e:
        raise MissionError([MissionIssue("", f"JSON error: {e}")], filename) from None
    scanner = _JsonScanner(text, budget)
    try:
        positions: _Pos | None = scanner.scan()
    except RefusedError:
        raise
    except Exception:  # positions are a convenience; never fail because of them
        positions = None
    if repeated:
        issues = scanner.duplicates or [
            MissionIssue("", f"duplicate key {k!r} (a key may appear once in an object)")
            for k in repeated
        ]
        raise MissionError(issues, filename)
    return data, positions


def _json_object(pairs: list[tuple[str, Any]], repeated: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            repeated.append(k)
        out[k] = v
    return out


_JSON_TOKEN = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"|[\[\]{}]')


def _json_depth(text: str, budget: Budget) -> None:
    """Refuse JSON nested deeper than the limit (brackets outside strings), with its line."""
    depth = 0
    for m in _JSON_TOKEN.finditer(text):
        c = text[m.start()]
        if c in "[{":
            depth += 1
            if depth > budget.limits.max_depth:
                line = text.count("\n", 0, m.start()) + 1
                budget.check_depth(depth, line, m.start() - text.rfind("\n", 0, m.start()))
        elif c in "]}":
            depth -= 1


def _parse_yaml(text: str, filename: str, limits: Limits) -> tuple[Any, _Pos | None]:
    try:
        # one parse: compose the node tree (marks give positions), then construct the data
        node, data, duplicates = compose(text, limits)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        what = " ".join(x for x in (e.context, e.problem) if x)
        issue = MissionIssue(
            "",
            f"YAML syntax error: {what}",
            mark.line + 1 if mark else None,
            mark.column + 1 if mark else None,
        )
        raise MissionError([issue], filename) from None
    except (yaml.YAMLError, RecursionError, ValueError, TypeError) as e:
        raise MissionError([MissionIssue("", f"YAML error: {e}")], filename) from None
    if duplicates:
        raise MissionError(duplicates, filename)
    try:
        positions = _yaml_positions(node, 0) if node is not None else None
    except Exception:
        positions = None
    return data, positions


def _yaml_positions(node: yaml.Node, depth: int) -> _Pos:
    pos = _Pos(node.start_mark.line + 1, node.start_mark.column + 1)
    if depth > 200:
        return pos
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            if isinstance(k, yaml.ScalarNode):
                pos.keys[str(k.value)] = (
                    k.start_mark.line + 1,
                    k.start_mark.column + 1,
                    _yaml_positions(v, depth + 1),
                )
    elif isinstance(node, yaml.SequenceNode):
        pos.items = [_yaml_positions(v, depth + 1) for v in node.value]
    return pos


class _JsonScanner:
    """Records the position of every value and key of a JSON text already known to be valid,
    counts its values against the :class:`Budget` and notes every repeated key."""

    _WS = re.compile(r"[ \t\n\r]*")

    def __init__(self, text: str, budget: Budget | None = None):
        self.text = text
        self.decoder = json.JSONDecoder()
        self.line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
        self.budget = budget or Budget(DEFAULT_LIMITS)
        self.duplicates: list[MissionIssue] = []

    def _lc(self, i: int) -> tuple[int, int]:
        k = bisect.bisect_right(self.line_starts, i) - 1
        return k + 1, i - self.line_starts[k] + 1

    def _ws(self, i: int) -> int:
        return self._WS.match(self.text, i).end()  # type: ignore[union-attr]

    def scan(self) -> _Pos:
        return self._value(self._ws(0), ())[0]

    def _value(self, i: int, path: tuple) -> tuple[_Pos, int]:
        t = self.text
        pos = _Pos(*self._lc(i))
        self.budget.add_nodes(1, pos.line, pos.column)
        if self.budget.nodes & 255 == 1:
            self.budget.check_time(pos.line)
        if t[i] == "{":
            i = self._ws(i + 1)
            if t[i] == "}":
                return pos, i + 1
            while True:
                key_lc = self._lc(i)
                key, i = json.decoder.scanstring(t, i + 1)
                i = self._ws(i)
                i = self._ws(i + 1)  # the colon
                child, i = self._value(i, (*path, key))
                if key in pos.keys:
                    self._duplicate(path, key, pos.keys[key][0], key_lc)
                pos.keys[key] = (*key_lc, child)
                i = self._ws(i)
                if t[i] == "}":
                    return pos, i + 1
                i = self._ws(i + 1)  # the comma
        if t[i] == "[":
            i = self._ws(i + 1)
            if t[i] == "]":
                return pos, i + 1
            while True:
                child, i = self._value(i, (*path, len(pos.items)))
                pos.items.append(child)
                i = self._ws(i)
                if t[i] == "]":
                    return pos, i + 1
                i = self._ws(i + 1)
        _, end = self.decoder.raw_decode(t, i)
        return pos, end

    def _duplicate(self, path: tuple, key: str, first: int, at: tuple[int, int]) -> None:
        self.duplicates.append(
            MissionIssue(
                format_loc((*path, key)),
                f"duplicate key {key!r}: first at line {first}, again at line {at[0]} "
                "(a key may appear once in an object)",
                *at,
            )
        )


# --- errors --------------------------------------------------------------------------------------


def _errors(e: ValidationError) -> list[dict[str, Any]]:
    try:
        return list(e.errors(include_url=False))
    except Exception:  # pragma: no cover - defensive
        return [{"loc": (), "msg": str(e)}]


def _message(err: dict[str, Any]) -> str:
    msg = str(err.get("msg", "invalid"))
    for prefix in ("Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
    if err.get("type") == "extra_forbidden":
        msg = "unknown field (not part of the mission language)"
    want = _WANT.get(str(err.get("type")))
    if want is not None and "input" in err:
        msg = f"expected {want}, got {describe_value(err['input'], want != 'true or false')}"
    return msg


_WANT = {"float_type": "a number", "int_type": "an integer", "bool_type": "true or false"}
"""Strict types' errors, reworded to say what was found (a bool is not a number, nor a string)."""


def _issue(loc: tuple, message: str, data: Any, positions: _Pos | None) -> MissionIssue:
    line, column = _locate(loc, data, positions)
    return MissionIssue(format_loc(tuple(loc), data), message, line, column, loc=tuple(loc))


def _locate(loc: tuple, data: Any, pos: _Pos | None) -> tuple[int | None, int | None]:
    """The line and column of the deepest part of ``loc`` present in the file."""
    if pos is None:
        return None, None
    best = (pos.line, pos.column)
    node = data
    for part in loc:
        if isinstance(node, list) and isinstance(part, int):
            if not 0 <= part < len(pos.items) or part >= len(node):
                break
            pos, node = pos.items[part], node[part]
            best = (pos.line, pos.column)
            continue
        if isinstance(node, dict):
            key = find_key(node, part)
            if key is not MISSING and str(key) in pos.keys:
                kl, kc, pos = pos.keys[str(key)]
                node = node[key]
                best = (kl, kc)
                continue
        if isinstance(part, str) and is_tag(part):
            continue
        break
    return best
