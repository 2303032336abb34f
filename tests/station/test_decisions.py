"""Formation and goto decisions: the planner's fast path for big teams, and decisions computed off
the station's loop (a consistent snapshot on the loop, the planner on a worker, the verdict
finished on the loop; a formation changed meanwhile refuses with "ask again")."""

from __future__ import annotations

import math

import numpy as np
import pytest


def _ring(n: int, spacing: float = 1.05, z: float = 2.0) -> np.ndarray:
    r = spacing / (2 * math.sin(math.pi / n))
    return np.array(
        [
            [r * math.cos(2 * math.pi * k / n), r * math.sin(2 * math.pi * k / n), z]
            for k in range(n)
        ]
    )


@pytest.mark.parametrize("n", [9, 12, 30])
def test_the_compiled_kernel_matches_numpy_for_big_teams(n: int) -> None:
    """The planner now uses the kernel for every team size (it used numpy above 8 drones): the
    two paths agree on rings (the bench's formation: many near-equal candidates), perturbed
    rings whose winning cables change from one configuration to the next (the kernel scores the
    previous winner first), random clouds, wind, and unreachable configurations."""
    from groundstation.core.planning import equilibrium as eqm

    rng = np.random.default_rng(1000 + n)
    ring = _ring(n)
    reach = math.hypot(np.linalg.norm(ring[0, :2]), 1.0)
    B = 12
    cases = []
    X = ring[None] + rng.normal(0.0, 0.02, size=(B, n, 3))  # a perturbed ring
    cases.append((X, np.full((B, n), reach), np.array([0.0, 0.0, -0.98])))
    X = ring[None] + rng.normal(0.0, 0.3, size=(B, n, 3))  # winners change between samples
    L = reach * rng.uniform(0.95, 1.3, size=(B, n))
    F = np.column_stack([rng.normal(0, 0.3, size=(B, 2)), np.full(B, -0.98)])
    cases.append((X, L, F))
    X = rng.normal(size=(B, n, 3)) * 1.5  # a random cloud, some unreachable
    cases.append((X, rng.uniform(1.0, 4.0, size=(B, n)), rng.normal(size=(B, 3))))
    X = ring[None].repeat(B, 0)
    L = np.full((B, n), reach)
    L[: B // 2] *= 0.5  # opposite drones' cables cannot meet: unreachable, with a cause
    cases.append((X, L, np.array([0.0, 0.0, -0.98])))
    oks = 0
    for X, L, F in cases:
        L = np.ascontiguousarray(np.broadcast_to(L, (B, n)))
        F = np.ascontiguousarray(np.broadcast_to(F, (B, 3)))
        a, b = eqm._many_kernel(X, L, F), eqm._many_numpy(X, L, F)
        np.testing.assert_array_equal(a.ok, b.ok)
        np.testing.assert_array_equal(a.cause, b.cause)
        np.testing.assert_array_equal(a.taut, b.taut)
        np.testing.assert_allclose(a.pos, b.pos, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(a.tensions, b.tensions, rtol=1e-6, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(a.slack, b.slack, atol=1e-9, equal_nan=True)
        oks += int(a.ok.sum())
    assert 0 < oks < 4 * B  # both outcomes were exercised
    # and the public entry point takes the kernel for this size
    calls = []
    real = eqm._many_kernel
    try:
        eqm._many_kernel = lambda *a: calls.append(1) or real(*a)
        eqm.hanging_equilibrium_many(ring[None], np.full(n, reach), 0.1)
    finally:
        eqm._many_kernel = real
    assert calls == [1]
