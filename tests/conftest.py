"""Suite-wide hooks.

A failure whose traceback pytest cannot format must fail that test, not the whole run. Seen under
CPU load (2026-12-18): pytest-timeout's signal interrupted a test in a frame without a line number
(``tb_lineno`` is None, which CPython 3.11 allows), pytest's traceback formatter raised TypeError,
and the INTERNALERROR aborted the suite after 115 of 1150 tests. The failure is then reported as
plain text (Python's own formatter, or the exception's repr if that fails too).
"""

from __future__ import annotations

import traceback

import pytest
from _pytest.reports import TestReport


def _plain(exc: BaseException) -> str:
    try:
        return "".join(traceback.format_exception(exc))
    except Exception:  # the same frame may defeat Python's formatter
        return f"{type(exc).__name__}: {exc} (its traceback could not be formatted)"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    if outcome.exception is None or call.excinfo is None:
        return
    text = (
        f"pytest could not format this failure ({type(outcome.exception).__name__}: "
        f"{outcome.exception}); as plain text:\n{_plain(call.excinfo.value)}"
    )
    outcome.force_result(
        TestReport(
            item.nodeid,
            item.location,
            {x: 1 for x in item.keywords},
            "failed",
            text,
            call.when,
            duration=call.duration,
            start=call.start,
            stop=call.stop,
        )
    )
