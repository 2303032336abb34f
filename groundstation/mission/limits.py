"""Bounds on what the mission loader will parse: size, aliases, nodes, nesting depth and time.

A mission file is a few kilobytes and a few hundred nodes. Anything far beyond that is a mistake
or an attack (a YAML "billion laughs" alias bomb of 300 bytes expands to hundreds of millions of
nodes), so the loader refuses it early with a :class:`~groundstation.mission.errors.MissionIssue`
that names the limit and, where the file shows it, the line that crossed it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from groundstation.mission.errors import MissionIssue

MAX_BYTES = 1 << 20
"""Default largest mission text (UTF-8 bytes): 1 MiB, some 300 times the largest real mission."""


@dataclass(frozen=True)
class Limits:
    """What one parse may cost. The defaults are far above any real mission file."""

    max_bytes: int = MAX_BYTES
    """UTF-8 bytes of the text (of the file, for :func:`~groundstation.mission.load_mission`)."""
    max_aliases: int = 64
    """YAML aliases (``*name``, merge keys included) in the whole document."""
    max_nodes: int = 100_000
    """Nodes (scalars, sequences, mappings and keys) with every alias expanded."""
    max_depth: int = 32
    """Nesting of sequences and mappings, aliases expanded (a mission needs about 6)."""
    timeout: float = 2.0
    """Seconds of wall time for parsing (checked while composing, not a hard interrupt)."""


DEFAULT_LIMITS = Limits()


class RefusedError(Exception):
    """Internal: the text is refused before validation; carries the issues to report."""

    def __init__(self, issues: list[MissionIssue]) -> None:
        super().__init__("; ".join(str(i) for i in issues))
        self.issues = issues


def size_issue(size: int, limit: int) -> MissionIssue:
    """The issue of a text of ``size`` bytes over ``limit``."""
    return MissionIssue(
        "",
        f"the mission is {size} bytes; the limit is {limit} bytes (max_bytes): "
        "a mission file is a few kilobytes",
    )


def check_size(text: str, limit: int) -> None:
    """Refuse ``text`` when its UTF-8 encoding is longer than ``limit`` bytes."""
    if len(text) <= limit // 4:  # at most 4 bytes per code point: no need to encode
        return
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > limit:
        raise RefusedError([size_issue(size, limit)])


class Budget:
    """Counts what a parse has built against :class:`Limits` and watches the clock."""

    def __init__(self, limits: Limits, clock=time.monotonic) -> None:
        self.limits = limits
        self.nodes = 0
        self.aliases = 0
        self._clock = clock
        self._deadline = clock() + limits.timeout

    def refuse(self, message: str, line: int | None, column: int | None = None) -> RefusedError:
        return RefusedError([MissionIssue("", message, line, column)])

    def add_nodes(self, n: int, line: int | None, column: int | None = None) -> None:
        """Count ``n`` more nodes (an alias counts its anchor's whole expansion)."""
        self.nodes += n
        if self.nodes > self.limits.max_nodes:
            raise self.refuse(
                f"the document expands to more than {self.limits.max_nodes} nodes (max_nodes; "
                "aliases count every node they repeat): a mission has a few hundred",
                line,
                column,
            )

    def add_alias(self, line: int | None, column: int | None = None) -> None:
        self.aliases += 1
        if self.aliases > self.limits.max_aliases:
            raise self.refuse(
                f"more than {self.limits.max_aliases} YAML aliases (max_aliases)", line, column
            )

    def check_depth(self, depth: int, line: int | None, column: int | None = None) -> None:
        if depth > self.limits.max_depth:
            raise self.refuse(
                f"nested more than {self.limits.max_depth} levels deep (max_depth; aliases "
                "expanded): a mission needs about 6",
                line,
                column,
            )

    def check_time(self, line: int | None = None) -> None:
        if self._clock() > self._deadline:
            raise self.refuse(
                f"parsing took longer than {self.limits.timeout:g} s (timeout)", line, None
            )
