"""Load mission files (YAML or JSON) into :class:`~groundstation.mission.schema.Mission`.

Every problem becomes a :class:`MissionIssue` with its field path and, where the file shows it,
its line and column: YAML positions come from ``yaml.compose`` node marks, JSON positions from a
small position-recording scan of the (already validated) JSON text. Bad input never escapes as
anything but :class:`MissionError`.
"""

from __future__ import annotations

import bisect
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
    find_key,
    format_loc,
    is_tag,
)
from groundstation.mission.schema import Mission

__all__ = [
    "MissionError",
    "MissionIssue",
    "SourceMap",
    "load_mission",
    "load_mission_with_positions",
    "parse_mission",
    "parse_mission_with_positions",
    "source_map",
]


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file (.yaml, .yml or .json)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise MissionError([MissionIssue("", f"cannot read the file: {e}")], str(path)) from None
    return parse_mission(text, str(path))


def parse_mission(text: str, filename: str = "<mission>.yaml") -> Mission:
    """Validate mission ``text``; the format follows ``filename``'s suffix (YAML by default)."""
    return parse_mission_with_positions(text, filename)[0]


def load_mission_with_positions(path: str | Path) -> tuple[Mission, SourceMap]:
    """Like :func:`load_mission`, also returning where every field is in the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise MissionError([MissionIssue("", f"cannot read the file: {e}")], str(path)) from None
    return parse_mission_with_positions(text, str(path))


def parse_mission_with_positions(
    text: str, filename: str = "<mission>.yaml"
) -> tuple[Mission, SourceMap]:
    """Like :func:`parse_mission`, also returning the :class:`SourceMap` of ``text`` (one parse)."""
    fmt = _format_of(filename, text)
    data, positions = _parse(text, fmt, filename)
    return _validate(data, positions, filename), SourceMap(positions)


def source_map(text: str, filename: str = "<mission>.yaml") -> SourceMap:
    """Positions of the fields of mission ``text`` (YAML or JSON by ``filename``), without
    validating it; empty when the text does not parse."""
    try:
        _, positions = _parse(text, _format_of(filename, text), filename)
    except MissionError:
        positions = None
    return SourceMap(positions)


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


def _parse(text: str, fmt: str, filename: str) -> tuple[Any, _Pos | None]:
    if fmt == "json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            issue = MissionIssue("", f"JSON syntax error: {e.msg}", e.lineno, e.colno)
            raise MissionError([issue], filename) from None
        except (RecursionError, ValueError) as e:
            raise MissionError([MissionIssue("", f"JSON error: {e}")], filename) from None
        try:
            positions: _Pos | None = _JsonScanner(text).scan()
        except Exception:  # positions are a convenience; never fail because of them
            positions = None
        return data, positions
    try:
        # one parse: compose the node tree (marks give positions), then construct the data
        loader = _YamlLoader(text)
        try:
            node = loader.get_single_node()
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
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
    try:
        positions = _yaml_positions(node, 0) if node is not None else None
    except Exception:
        positions = None
    return data, positions


_YamlLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader when PyYAML was built with it (several times faster), else PyYAML's."""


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
    """Records the position of every value and key of a JSON text already known to be valid."""

    _WS = re.compile(r"[ \t\n\r]*")

    def __init__(self, text: str):
        self.text = text
        self.decoder = json.JSONDecoder()
        self.line_starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def _lc(self, i: int) -> tuple[int, int]:
        k = bisect.bisect_right(self.line_starts, i) - 1
        return k + 1, i - self.line_starts[k] + 1

    def _ws(self, i: int) -> int:
        return self._WS.match(self.text, i).end()  # type: ignore[union-attr]

    def scan(self) -> _Pos:
        return self._value(self._ws(0))[0]

    def _value(self, i: int) -> tuple[_Pos, int]:
        t = self.text
        pos = _Pos(*self._lc(i))
        if t[i] == "{":
            i = self._ws(i + 1)
            if t[i] == "}":
                return pos, i + 1
            while True:
                key_lc = self._lc(i)
                key, i = json.decoder.scanstring(t, i + 1)
                i = self._ws(i)
                i = self._ws(i + 1)  # the colon
                child, i = self._value(i)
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
                child, i = self._value(i)
                pos.items.append(child)
                i = self._ws(i)
                if t[i] == "]":
                    return pos, i + 1
                i = self._ws(i + 1)
        _, end = self.decoder.raw_decode(t, i)
        return pos, end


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
    return msg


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
