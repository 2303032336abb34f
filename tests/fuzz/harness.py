"""The fuzz harness: one property per boundary, run twice.

Every boundary's test is parametrized by a budget: ``subset`` (a few hundred derandomized inputs,
part of the default suite, reproducible in CI) and ``long`` (``-m fuzz``: 10 000 inputs, seeded
from ``FUZZ_SEED`` or at random, the seed printed). A property gets a :class:`Tally` and must
file every input under exactly one outcome: ``accepted`` (a valid input, checked as valid) or
``refused:<reason>`` (a documented refusal, named). Anything else (another exception, a time over
the deadline, an input filed twice or not at all) fails the test. The outcomes of every boundary
are printed at the end of the run (``conftest.py``).
"""

from __future__ import annotations

import os
import random
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

LONG = 10_000
"""Inputs per boundary in the long form (issue 13's acceptance)."""
LONG_TIMEOUT = 3600
"""s: pytest-timeout of one long-form test."""


@dataclass
class Tally:
    """Outcomes of one boundary's inputs."""

    name: str
    outcomes: Counter[str] = field(default_factory=Counter)
    seed: int | None = None
    seconds: float = 0.0
    cpu: float = 0.0
    """CPU seconds of this process (the wall time grows with a busy machine, this does not)."""
    slowest: float = 0.0

    @property
    def inputs(self) -> int:
        return sum(self.outcomes.values())

    def accepted(self, kind: str = "") -> None:
        self.outcomes["accepted" + (f":{kind}" if kind else "")] += 1

    def refused(self, reason: str) -> None:
        self.outcomes[f"refused:{reason}"] += 1


TALLIES: list[Tally] = []


@dataclass(frozen=True)
class Budget:
    name: str
    examples: int


def budgets(subset: int) -> pytest.MarkDecorator:
    """Parametrize a test by its two budgets: ``subset`` inputs by default, LONG with -m fuzz."""
    return pytest.mark.parametrize(
        "budget",
        [
            pytest.param(Budget("subset", subset), id="subset"),
            pytest.param(
                Budget("long", LONG),
                id="long",
                marks=[pytest.mark.fuzz, pytest.mark.timeout(LONG_TIMEOUT)],
            ),
        ],
    )


def fuzz(
    name: str,
    budget: Budget,
    strategy: st.SearchStrategy[Any],
    prop: Callable[[Any, Tally], None],
    deadline_ms: float,
) -> Tally:
    """Run ``prop`` over ``budget.examples`` inputs drawn from ``strategy``; each input within
    ``deadline_ms`` (hypothesis' deadline: the per-input bound against hangs, a few times the
    slowest input seen on a loaded 2-core machine, which hypothesis would otherwise report as a
    flaky timing) and filed once."""
    tally = Tally(f"{name} [{budget.name}]")
    TALLIES.append(tally)

    def one(x: Any) -> None:
        before = tally.inputs
        t0 = time.perf_counter()
        prop(x, tally)
        dt = time.perf_counter() - t0
        tally.slowest = max(tally.slowest, dt)
        assert tally.inputs == before + 1, f"input filed {tally.inputs - before} times: {x!r}"

    run = settings(
        max_examples=budget.examples,
        deadline=timedelta(milliseconds=deadline_ms),
        derandomize=budget.name == "subset",
        database=None,
        phases=[Phase.explicit, Phase.generate, Phase.shrink],
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        print_blob=True,
    )(given(strategy)(one))
    if budget.name != "subset":
        tally.seed = int(os.environ.get("FUZZ_SEED", random.randrange(2**32)))
        run = seed(tally.seed)(run)
    t0, c0 = time.perf_counter(), time.process_time()
    run()
    tally.seconds = time.perf_counter() - t0
    tally.cpu = time.process_time() - c0
    assert tally.inputs >= budget.examples, f"only {tally.inputs} inputs: {tally.outcomes}"
    return tally


def summary(write: Callable[[str], None]) -> None:
    """Write every boundary's outcomes (the conftest prints them at the end of the run)."""
    for t in TALLIES:
        extra = f", seed {t.seed} (FUZZ_SEED)" if t.seed is not None else ""
        write(
            f"{t.name}: {t.inputs} inputs in {t.seconds:.1f} s, {t.cpu:.1f} s CPU "
            f"(slowest {t.slowest * 1e3:.0f} ms)"
            f"{extra}"
        )
        for k, n in sorted(t.outcomes.items(), key=lambda kv: (-kv[1], kv[0]))[:24]:
            write(f"    {n:6d}  {k}")
        if len(t.outcomes) > 24:
            write(f"    ... {len(t.outcomes) - 24} more reasons")
