"""Strategies for mission texts: real mission files mutated, random YAML and JSON, hostile text."""

from __future__ import annotations

import json
import re
from pathlib import Path

import yaml
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]
FILES = sorted((ROOT / "mission_files").glob("*.yaml")) + sorted(ROOT.glob("tests/**/missions/*"))
TEXTS = [p.read_text() for p in FILES]
DOCS = [yaml.safe_load(t) for t in TEXTS]
JSON_TEXTS = [json.dumps(d, indent=1) for d in DOCS]

ANCHORS = ["&a ", "*a", "<<: *a", "!!python/object:os.system", "!!binary", "? ", "%YAML 1.1\n"]
SYNTAX = ["- ", ": ", "{", "}", "[", "]", ",", "#", "'", '"', "\t", "\n", "  ", "---\n", "\\"]
ODD_SCALARS = ["true", "no", "~", "null", ".nan", ".inf", "-.inf", "1e400", "0x2", "0o7"]
ODD_SCALARS += ["1_000", "2.0", "99999999999999999999", "-0", "'1.5'"]
CHARS = ["γ", "\ufeff", "\x00", "\x85", "\u2028", "\ud800"]
KEYS = ["max_speed: 40", "mass: true", "type: land", "type: takeoff", "gammas: {1: [0, 0, 0]}"]
SNIPPETS = ANCHORS + SYNTAX + ODD_SCALARS + CHARS + KEYS
"""YAML and JSON syntax, aliases, tags, odd scalars and mission keys to splice into text."""

NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?")

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["1.5", "true", "", "2", "land", "goto", "takeoff"]),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.one_of(st.text(max_size=8), st.integers(-3, 5)), inner, max_size=4)
    ),
    max_leaves=12,
)
"""YAML/JSON-able values: what a field could be set to."""


def _paths(node: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            out += _paths(v, (*prefix, k))
    return out


PATHS = [(k, p) for k, d in enumerate(DOCS) for p in _paths(d)]


@st.composite
def mutated_text(draw: st.DrawFn) -> tuple[str, str]:
    """(text, filename): a real mission's YAML or JSON with a few text edits."""
    k = draw(st.integers(0, len(TEXTS) - 1))
    as_json = draw(st.booleans())
    text = JSON_TEXTS[k] if as_json else TEXTS[k]
    for _ in range(draw(st.integers(1, 4))):
        n = len(text)
        at = draw(st.integers(0, n))
        op = draw(st.sampled_from(["delete", "insert", "duplicate", "number", "line", "cut"]))
        if op == "delete":
            text = text[:at] + text[at + draw(st.integers(1, 40)) :]
        elif op == "insert":
            piece = draw(st.sampled_from(SNIPPETS) | st.text(max_size=6))
            text = text[:at] + piece + text[at:]
        elif op == "duplicate":
            lines = text.splitlines(keepends=True)
            i = draw(st.integers(0, max(len(lines) - 1, 0)))
            text = "".join(
                [*lines[: i + 1], *lines[i : i + draw(st.integers(1, 3))], *lines[i + 1 :]]
            )
        elif op == "number":
            nums = list(NUMBER.finditer(text))
            if nums:
                m = nums[draw(st.integers(0, len(nums) - 1))]
                new = draw(st.sampled_from(ODD_SCALARS) | st.integers().map(str))
                text = text[: m.start()] + new + text[m.end() :]
        elif op == "line":
            lines = text.splitlines(keepends=True)
            if len(lines) > 1:
                i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
                lines[i], lines[j] = lines[j], lines[i]
                text = "".join(lines)
        else:
            text = text[:at]
    return text, "mutated.json" if as_json else "mutated.yaml"


@st.composite
def mutated_document(draw: st.DrawFn) -> tuple[str, str]:
    """(text, filename): a real mission with one field set to a random value, dumped again."""
    k, path = draw(st.sampled_from(PATHS))
    doc = json.loads(json.dumps(DOCS[k]))  # a deep copy with JSON's string keys
    node = doc
    for p in path[:-1]:
        node = node[p if isinstance(node, list) else str(p)]
    last = path[-1] if isinstance(node, list) else str(path[-1])
    node[last] = draw(values)
    if draw(st.booleans()):
        return json.dumps(doc, allow_nan=True, default=str), "field.json"
    return yaml.safe_dump(doc, allow_unicode=True), "field.yaml"


@st.composite
def bombs(draw: st.DrawFn) -> tuple[str, str]:
    """Alias bombs, recursive aliases, deep nesting and many aliases, small or large."""
    kind = draw(st.sampled_from(["laughs", "recursive", "deep", "aliases", "wide", "huge"]))
    n = draw(st.integers(1, 12))
    if kind == "laughs":
        text = "l0: &l0 [x" + ",x" * n + "]\n"
        for i in range(1, draw(st.integers(1, 10))):
            text += f"l{i}: &l{i} [" + ",".join([f"*l{i - 1}"] * n) + "]\n"
    elif kind == "recursive":
        text = "a: &a [" + ", ".join(["*a"] * n) + "]\n"
    elif kind == "deep":
        text = "x: " + "[" * (n * 8) + "]" * (n * 8) + "\n"
    elif kind == "aliases":
        text = "v: &v 1\nxs: [" + ", ".join(["*v"] * (n * 10)) + "]\n"
    elif kind == "wide":
        items = draw(st.sampled_from([10, 1_000, 20_000, 110_000]))  # the last over max_nodes
        text = "xs: [" + ",".join(["0"] * items) + "]\n"
    else:
        text = "# " + "γ" * (n << 17) + "\n"  # over 1 MiB from n = 5 (UTF-8 bytes, not characters)
    return draw(st.sampled_from(["", "version: 1\n"])) + text, "bomb.yaml"


random_text = st.tuples(
    st.text(max_size=300) | st.binary(max_size=300).map(lambda b: b.decode("utf-8", "replace")),
    st.sampled_from(["random.yaml", "random.json", "random.txt"]),
)
random_document = st.tuples(values, st.booleans()).map(
    lambda vb: (
        (json.dumps(vb[0], allow_nan=True), "doc.json")
        if vb[1]
        else (yaml.safe_dump(vb[0]), "doc.yaml")
    )
)

mission_texts = st.one_of(
    mutated_text(),
    mutated_text(),
    mutated_text(),
    mutated_document(),
    mutated_document(),
    bombs(),
    random_text,
    random_document,
)
"""Every kind of upload: mostly real missions mutated, some random and hostile text."""
