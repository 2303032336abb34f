"""Print every fuzzed boundary's outcomes at the end of the run (see :mod:`tests.fuzz.harness`)."""

from __future__ import annotations

from typing import Any

from tests.fuzz.harness import TALLIES, summary


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if TALLIES:
        terminalreporter.section("fuzz: every input accepted or refused with a reason")
        summary(terminalreporter.write_line)
