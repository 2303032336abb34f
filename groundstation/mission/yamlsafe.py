"""YAML for mission files: a bounded composer and duplicate keys refused.

PyYAML's safe loader is safe from code execution, not from cost: aliases share one node, so a
few hundred bytes of ``&a [*a, *a, ...]`` make a graph whose tree (what the loader's line-number
walk and pydantic traverse) has hundreds of millions of nodes, and ``&a [*a]`` is a cycle. It also
keeps the last of two equal keys without a word. :func:`compose` parses with libyaml's event
parser (PyYAML's own when libyaml is missing) and PyYAML's composer, counting every node with its
aliases expanded against :class:`~groundstation.mission.limits.Limits`, and records each
duplicate key with both of its lines; the constructor is PyYAML's safe one.
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent
from yaml.nodes import MappingNode, Node, ScalarNode
from yaml.resolver import Resolver

from groundstation.mission.errors import MissionIssue, format_loc
from groundstation.mission.limits import Budget, Limits

MERGE_TAG = "tag:yaml.org,2002:merge"

if getattr(yaml, "__with_libyaml__", False):
    from yaml.cyaml import CParser

    class _Parser(CParser):
        """libyaml's event parser (several times faster than PyYAML's)."""

        def __init__(self, stream: str) -> None:
            CParser.__init__(self, stream)

else:  # pragma: no cover - PyYAML built without libyaml
    from yaml.parser import Parser
    from yaml.reader import Reader
    from yaml.scanner import Scanner

    class _Parser(Reader, Scanner, Parser):  # type: ignore[no-redef]
        def __init__(self, stream: str) -> None:
            Reader.__init__(self, stream)
            Scanner.__init__(self)
            Parser.__init__(self)


def _where(node_or_event: Any) -> tuple[int, int]:
    m = node_or_event.start_mark
    return m.line + 1, m.column + 1


class _Composer(Composer):
    """PyYAML's composer with a :class:`Budget`: aliases, expanded nodes, depth and time."""

    budget: Budget
    duplicates: list[MissionIssue]

    def _init_limits(self, budget: Budget) -> None:
        self.budget = budget
        self.duplicates = []
        self._depth = 0
        self._reach = 0
        self._open: set[str] = set()
        """Anchors whose node is being composed (an alias to one of them is a cycle)."""
        self._expansion: dict[str, tuple[int, int]] = {}
        """Anchor → (nodes, height) of its node with every alias in it expanded."""
        self._path: list[Any] = []

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        event = self.peek_event()
        b = self.budget
        if isinstance(event, AliasEvent):
            line, col = _where(event)
            b.check_time(line)
            b.add_alias(line, col)
            if event.anchor in self._open:
                raise b.refuse(
                    f"alias *{event.anchor} is inside the node it names (a recursive alias)",
                    line,
                    col,
                )
            nodes, height = self._expansion.get(event.anchor, (1, 1))
            self._reach = max(self._reach, self._depth + height)
            b.check_depth(self._depth + height, line, col)
            b.add_nodes(nodes, line, col)
            return super().compose_node(parent, index)  # PyYAML refuses an undefined alias
        self._depth += 1
        b.nodes += 1
        lim = b.limits
        if b.nodes > lim.max_nodes or self._depth > lim.max_depth or b.nodes & 255 == 1:
            line, col = _where(event)  # the checks again, now with the position
            b.check_depth(self._depth, line, col)
            b.add_nodes(0, line, col)
            b.check_time(line)
        anchor, first = event.anchor, b.nodes
        if anchor is not None:
            self._open.add(anchor)
        reach, self._reach = self._reach, self._depth
        pushed = isinstance(index, int | Node)
        if pushed:
            self._path.append(index.value if isinstance(index, Node) else index)
        node = super().compose_node(parent, index)
        if pushed:
            self._path.pop()
        if anchor is not None:
            self._open.discard(anchor)
            self._expansion[anchor] = (b.nodes - first + 1, self._reach - self._depth + 1)
        self._reach = max(reach, self._reach)
        self._depth -= 1
        return node

    def compose_mapping_node(self, anchor: str | None) -> MappingNode:
        node = super().compose_mapping_node(anchor)
        self._check_keys(node)
        return node

    def _key(self, node: ScalarNode) -> tuple:
        """What the constructed mapping would compare (so ``1`` and ``1.0`` are one key)."""
        try:
            value = self.construct_object(node, deep=True)  # type: ignore[attr-defined]
            hash(value)
        except Exception:
            return ("text", node.tag, node.value)
        return ("value", value)

    def _check_keys(self, node: MappingNode) -> None:
        seen: dict[tuple, ScalarNode] = {}
        for k, _ in node.value:
            if not isinstance(k, ScalarNode) or k.tag == MERGE_TAG:
                continue
            first = seen.setdefault(self._key(k), k)
            if first is k:
                continue
            (l1, _), (l2, c2) = _where(first), _where(k)
            self.duplicates.append(
                MissionIssue(
                    format_loc((*self._path, k.value)),
                    f"duplicate key {k.value!r}: first at line {l1}, again at line {l2} "
                    "(a key may appear once in a mapping)",
                    l2,
                    c2,
                )
            )


class _Loader(_Composer, _Parser, SafeConstructor, Resolver):
    def __init__(self, text: str, budget: Budget) -> None:
        _Parser.__init__(self, text)
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self._init_limits(budget)


def compose(text: str, limits: Limits) -> tuple[Node | None, Any, list[MissionIssue]]:
    """(root node, constructed data, duplicate-key issues) of one YAML document.

    Raises :class:`~groundstation.mission.limits.RefusedError` when a limit is crossed and PyYAML's
    errors (``yaml.YAMLError``) for bad syntax.
    """
    loader = _Loader(text, Budget(limits))
    try:
        node = loader.get_single_node()
        if loader.duplicates:
            return node, None, loader.duplicates
        loader.budget.check_time()
        data = loader.construct_document(node) if node is not None else None
        return node, data, []
    finally:
        loader.dispose()
