"""Mission uploads: every text is a valid mission or refused with line-numbered issues.

Through the loader (:func:`parse_mission_with_positions`: only :class:`MissionError`, each issue
with a message and a line inside the text or none) and, for what it accepts, the validator
(:func:`validate_mission`: a report, never an exception) and a JSON round trip.
"""

from __future__ import annotations

import json

from groundstation.mission.errors import MissionError, MissionIssue
from groundstation.mission.loader import parse_mission, parse_mission_with_positions
from groundstation.mission.schema import Mission
from groundstation.mission.validate import ERROR, WARNING, validate_mission
from tests.fuzz.harness import Budget, Tally, budgets, fuzz
from tests.fuzz.missions import mission_texts

REASONS = [
    ("YAML syntax error", "yaml_syntax"),
    ("YAML error", "yaml_error"),
    ("JSON syntax error", "json_syntax"),
    ("JSON error", "json_error"),
    ("duplicate key", "duplicate_key"),
    ("max_bytes", "max_bytes"),
    ("max_nodes", "max_nodes"),
    ("max_aliases", "max_aliases"),
    ("max_depth", "max_depth"),
    ("recursive alias", "recursive_alias"),
    ("(timeout)", "timeout"),
    ("unknown field", "unknown_field"),
    ("Field required", "missing_field"),
    ("expected a number", "not_a_number"),
    ("expected an integer", "not_an_integer"),
    ("expected true or false", "not_a_bool"),
    ("must be a mapping", "not_a_mapping"),
]
BUG = "cannot validate the mission"
"""The loader's last resort for an exception inside validation: a bug, not a reason."""


def reason(issue: MissionIssue) -> str:
    """A short name for an issue's kind, for the tally."""
    return next((name for text, name in REASONS if text in issue.message), "schema")


def check_issues(issues: list[MissionIssue], text: str) -> None:
    lines = text.count("\n") + 2
    assert issues
    for i in issues:
        assert isinstance(i.message, str) and i.message and BUG not in i.message, i
        assert i.line is None or 1 <= i.line <= lines, i
        assert i.column is None or i.column >= 1, i


def check_upload(x: tuple[str, str], tally: Tally) -> None:
    text, filename = x
    try:
        mission, positions = parse_mission_with_positions(text, filename)
    except MissionError as e:
        check_issues(e.issues, text)
        tally.refused(reason(e.issues[0]))
        return
    assert isinstance(mission, Mission)
    assert parse_mission(json.dumps(mission.to_document()), "again.json") == mission
    rep = validate_mission(mission, filename, text, dt=0.25, positions=positions)
    assert all(p.severity in (ERROR, WARNING) and p.message for p in rep.problems)
    if rep.ok:
        tally.accepted()
    else:
        p = rep.errors[0]
        tally.refused(f"{p.source}:{p.finding.kind if p.finding else 'plan'}")


@budgets(subset=200)
def test_mission_uploads(budget: Budget) -> None:
    fuzz("mission uploads", budget, mission_texts, check_upload, deadline_ms=10_000)
