"""Payload equilibrium against analytic results and a numerical minimiser."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from groundstation.core.frames import GRAVITY
from groundstation.core.planning.equilibrium import (
    cable_directions,
    hanging_equilibrium,
    hanging_equilibrium_many,
)


def triangle(s: float, z: float = 2.0) -> np.ndarray:
    R = s / np.sqrt(3.0)
    ang = np.deg2rad([90.0, 210.0, 330.0])
    return np.stack([R * np.cos(ang), R * np.sin(ang), np.full(3, z)], axis=1)


@pytest.mark.parametrize(("s", "length", "m0"), [(1.0, 1.2, 0.3), (1.5, 1.0, 2.0), (0.3, 2.0, 0.1)])
def test_equilateral_triangle_analytic(s: float, length: float, m0: float) -> None:
    X = triangle(s)
    eq = hanging_equilibrium(X, [length] * 3, m0)
    h = np.sqrt(length**2 - s * s / 3.0)
    assert eq.ok
    np.testing.assert_allclose(eq.pos, [0.0, 0.0, 2.0 - h], atol=1e-9)
    np.testing.assert_allclose(eq.tensions, m0 * GRAVITY * length / (3.0 * h), rtol=1e-9)
    assert eq.taut.all()


def test_paper_formations_worked_numbers() -> None:
    x1 = np.array([0.0, 0.0, 1.8])
    f1 = x1 + np.array([[0, 0, 0], [1, 0.6, 0], [1, -0.6, 0]])
    f2 = x1 + np.array([[0, 0, 0], [1.65, 0.95, 0], [1.65, -0.95, 0]])
    e1 = hanging_equilibrium(f1, [1.2] * 3, 0.3)
    e2 = hanging_equilibrium(f2, [1.2] * 3, 0.3)
    assert 1.8 - e1.pos[2] == pytest.approx(0.99, abs=0.01)
    assert 1.8 - e2.pos[2] == pytest.approx(0.48, abs=0.01)
    # the vertical tension components carry the weight
    for X, e in ((f1, e1), (f2, e2)):
        q = cable_directions(X, e.pos)
        np.testing.assert_allclose(e.tensions @ q, [0, 0, -0.3 * GRAVITY], atol=1e-9)


def _numeric(X: np.ndarray, L: np.ndarray, F: np.ndarray) -> np.ndarray:
    cons = [
        {
            "type": "ineq",
            "fun": (lambda p, i=i: L[i] ** 2 - np.sum((p - X[i]) ** 2)),
            "jac": (lambda p, i=i: -2.0 * (p - X[i])),
        }
        for i in range(len(L))
    ]
    d = F / np.linalg.norm(F)
    res = minimize(
        lambda p: -d @ p,
        X.mean(axis=0),
        jac=lambda p: -d,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 500},
    )
    assert res.success
    return res.x


@pytest.mark.parametrize("seed", range(6))
def test_asymmetric_against_minimiser_and_force_balance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    X = rng.uniform([-1, -1, 1.5], [1, 1, 2.5], size=(3, 3))
    L = rng.uniform(1.0, 1.8, size=3)
    m0 = 0.4
    wind = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0]) if seed % 2 else None
    eq = hanging_equilibrium(X, L, m0, extra_force=wind)
    assert eq.ok
    F = np.array([0, 0, -m0 * GRAVITY]) + (0 if wind is None else wind)
    np.testing.assert_allclose(eq.pos, _numeric(X, L, F), atol=1e-3)
    # force balance on the payload: Σ T_i q_i = F, T >= 0, slack cables carry nothing
    q = cable_directions(X, eq.pos)
    np.testing.assert_allclose(eq.tensions @ q, F, atol=1e-9)
    assert np.all(eq.tensions >= 0)
    assert np.all(np.linalg.norm(eq.pos - X, axis=1) <= L + 1e-7)
    assert np.all(eq.tensions[eq.slack > 1e-6] == 0)


def test_one_cable_slack() -> None:
    # drone 3 far above the others' hanging point with a long cable: its cable goes slack
    X = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.5, 0.2, 2.0]])
    L = np.array([1.2, 1.2, 2.5])
    eq = hanging_equilibrium(X, L, 0.3)
    assert eq.ok
    np.testing.assert_array_equal(eq.taut, [True, True, False])
    assert eq.tensions[2] == 0.0
    assert eq.slack[2] > 0.1
    h = np.sqrt(1.2**2 - 0.5**2)
    np.testing.assert_allclose(eq.pos, [0.5, 0.0, 2.0 - h], atol=1e-9)
    np.testing.assert_allclose(eq.tensions[:2], 0.3 * GRAVITY * 1.2 / (2 * h), rtol=1e-9)


def test_single_cable_carries_everything() -> None:
    X = np.array([[0.0, 0.0, 3.0], [0.3, 0.0, 3.5], [0.0, 0.3, 3.5]])
    eq = hanging_equilibrium(X, [1.0, 0.4, 0.4], 0.5)
    # drone 1's own lowest point (0, 0, 2) lies outside the short cables' balls -> not single
    assert eq.ok and eq.pos[2] > 2.0
    eq2 = hanging_equilibrium(X, [1.0, 2.0, 2.0], 0.5)
    np.testing.assert_allclose(eq2.pos, [0, 0, 2.0], atol=1e-12)
    np.testing.assert_allclose(eq2.tensions, [0.5 * GRAVITY, 0, 0], atol=1e-12)


def test_unreachable_reported() -> None:
    X = np.array([[0.0, 0.0, 2.0], [3.0, 0.0, 2.0], [1.5, 0.5, 2.0]])
    eq = hanging_equilibrium(X, [1.2] * 3, 0.3)
    assert not eq.ok
    assert eq.reason is not None and "drones 1 and 2" in eq.reason
    assert np.isnan(eq.pos).all()
    # pairwise-intersecting balls with no common point
    X = triangle(2.0 * 1.2 * 0.95, z=2.0)  # side 2.28 < 2.4, circumradius 1.316 > 1.2
    eq = hanging_equilibrium(X, [1.2] * 3, 0.3)
    assert not eq.ok and "no common point" in eq.reason


def test_batch_matches_single_and_wind_swings_payload() -> None:
    rng = np.random.default_rng(7)
    XB = triangle(1.2)[None] + rng.normal(0, 0.05, size=(20, 3, 3))
    wind = rng.normal(0, 0.5, size=(20, 3))
    wind[:, 2] = 0
    many = hanging_equilibrium_many(XB, [1.2] * 3, 0.3, extra_force=wind)
    for b in range(20):
        one = hanging_equilibrium(XB[b], [1.2] * 3, 0.3, extra_force=wind[b])
        np.testing.assert_allclose(many.pos[b], one.pos, atol=1e-12)
        np.testing.assert_allclose(many.tensions[b], one.tensions, atol=1e-12)
    # a steady force along +x moves the payload toward +x relative to no wind
    calm = hanging_equilibrium(triangle(1.2), [1.2] * 3, 0.3)
    # three taut cables form a rigid tripod: a small side force does not move the payload ...
    nudged = hanging_equilibrium(triangle(1.2), [1.2] * 3, 0.3, extra_force=[0.3, 0, 0])
    np.testing.assert_allclose(nudged.pos, calm.pos, atol=1e-12)
    # ... a strong one swings it out toward +x, slackening the cable of the drone downwind
    windy = hanging_equilibrium(triangle(1.2), [1.2] * 3, 0.3, extra_force=[3.0, 0, 0])
    assert windy.pos[0] > calm.pos[0] + 0.05
    assert windy.tensions[2] == 0.0 and windy.taut.sum() == 2  # drone 3 sits at +x


def test_degenerate_coincident_drones() -> None:
    X = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 2.0], [0.5, 0.0, 2.0]])
    eq = hanging_equilibrium(X, [1.0, 1.0, 1.0], 0.3)
    assert eq.ok
    np.testing.assert_allclose(eq.pos, [0.25, 0, 2 - np.sqrt(1 - 0.25**2)], atol=1e-9)
    q = cable_directions(X, eq.pos)
    np.testing.assert_allclose(eq.tensions @ q, [0, 0, -0.3 * GRAVITY], atol=1e-9)


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_one_configuration_matches_the_batch(n: int) -> None:
    """Alone or in a batch (where the solver starts from the previous configuration's answer),
    every configuration gets the same equilibrium."""
    rng = np.random.default_rng(100 + n)
    B = 200
    XB = rng.uniform([-1, -1, 1.0], [1, 1, 2.0], size=(B, n, 3))
    L = rng.uniform(0.6, 2.0, size=n)
    wind = np.zeros((B, 3))
    wind[:, :2] = rng.normal(0, 1.0, size=(B, 2))
    many = hanging_equilibrium_many(XB, L, 0.3, extra_force=wind)
    assert many.ok.any() and (~many.ok).any() if n > 2 else many.ok.any()
    for b in range(B):
        one = hanging_equilibrium(XB[b], L, 0.3, extra_force=wind[b])
        assert one.ok == many.ok[b]
        if one.ok:
            np.testing.assert_allclose(one.pos, many.pos[b], atol=1e-9)
            np.testing.assert_allclose(one.tensions, many.tensions[b], atol=1e-7)
            np.testing.assert_array_equal(one.taut, many.taut[b])
        else:
            assert one.reason == many.reason(b)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_compiled_kernel_matches_numpy_path(n: int) -> None:
    """The numba kernel behind hanging_equilibrium_many against the vectorised numpy path, on
    random, level, coincident, unreachable and force-free configurations."""
    from groundstation.core.planning import equilibrium as eqm

    rng = np.random.default_rng(n)
    for trial in range(12):
        B = 40
        X = rng.normal(size=(B, n, 3)) * rng.uniform(0.2, 2.0)
        if trial % 4 == 0:
            X[:, :, 2] = 1.8
        if trial % 5 == 0 and n > 1:
            X[:, 1] = X[:, 0]
        L = rng.uniform(0.5, 2.0, size=(B, n))
        F = rng.normal(size=(B, 3))
        F[:, 2] -= 3.0
        if trial % 6 == 0:
            F[:4] = 0.0
        a, b = eqm._many_kernel(X, L, F), eqm._many_numpy(X, L, F)
        np.testing.assert_array_equal(a.ok, b.ok)
        np.testing.assert_array_equal(a.cause, b.cause)
        np.testing.assert_array_equal(a.taut, b.taut)
        np.testing.assert_allclose(a.pos, b.pos, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(a.tensions, b.tensions, rtol=1e-6, atol=1e-9, equal_nan=True)
        np.testing.assert_allclose(a.slack, b.slack, atol=1e-9, equal_nan=True)


def test_huge_coordinates_are_refused_not_a_crash_or_nan() -> None:
    """The validator's fuzz test found γ = 1.56e154: the three-sphere intersection divided by a
    zero from rounding, and an overflowed point came back as ok with a NaN position."""
    from groundstation.core.planning.equilibrium import hanging_equilibrium

    x = np.array([[0.0, 0.0, 1.8], [1.0, 1.5636056610964128e154, 1.8], [1.0, -0.6, 1.8]])
    eq = hanging_equilibrium(x, [1.2, 1.2, 1.2], 0.3)
    assert not eq.ok and eq.reason


def ring(n: int, radius: float, z: float = 2.0) -> np.ndarray:
    ang = 2 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(n, z)], axis=1)


@pytest.mark.parametrize(("n", "decimals"), [(4, None), (6, None), (30, None), (30, 4)])
def test_symmetric_ring_shares_the_load_evenly(n: int, decimals: int | None) -> None:
    """n equal cables on a ring (statically indeterminate beyond three): every cable taut, each
    T = m0 g / (n cos θ) with cos θ = hang / l, the payload under the centre. Also with the
    positions rounded to 0.1 mm as a mission file writes them (cables within 1 mm of taut)."""
    R, hang, m0 = 1.5, 1.0, 0.4
    X = ring(n, R)
    if decimals is not None:
        X = np.round(X + np.array([0.123456, -0.654321, 0.0]), decimals)
    length = float(np.hypot(R, hang))
    eq = hanging_equilibrium(X, [length] * n, m0)
    assert eq.ok and eq.taut.all(), eq.tensions
    np.testing.assert_allclose(eq.pos[2], 2.0 - hang, atol=2e-4)
    want = m0 * GRAVITY / (n * hang / length)
    np.testing.assert_allclose(eq.tensions, want, rtol=2e-3 if decimals else 1e-9)
    q = cable_directions(X, eq.pos)
    np.testing.assert_allclose(eq.tensions @ q, [0, 0, -m0 * GRAVITY], atol=1e-9)


def test_two_diagonals_of_a_square_are_not_made_to_carry_it_alone() -> None:
    """A square's diagonal pair alone could hold the payload (the old enumeration put it all on
    them, twice the real tension); every corner carries a quarter."""
    X = ring(4, 1.0)
    eq = hanging_equilibrium(X, [1.5] * 4, 0.4)
    np.testing.assert_allclose(eq.tensions, eq.tensions[0], rtol=1e-9)
    assert eq.taut.all()


@pytest.mark.parametrize("n", [3, 6, 12, 30])
def test_incremental_search_finds_the_enumerations_point(n: int) -> None:
    """The kernel's LP-type search and the full enumeration of every active set agree on random
    configurations (both kernel functions, called directly)."""
    from groundstation.core.planning import _eq_kernel as k

    rng = np.random.default_rng(7 * n)
    found = 0
    for _ in range(60):
        L = rng.uniform(0.8, 3.0, size=n)
        up = rng.normal(size=(n, 3))
        up[:, 2] = np.abs(up[:, 2]) + 0.5
        up /= np.linalg.norm(up, axis=1, keepdims=True)
        X = up * (L * rng.uniform(0.6, 1.0, size=n))[:, None]  # every ball holds the origin
        d = rng.normal(size=3)
        d[2] -= 3.0
        d /= np.linalg.norm(d)
        W = np.zeros(k.WMAX, dtype=np.int64)
        W[0] = int(np.argmin(X @ d + L))
        p1, p2 = np.empty(3), np.empty(3)
        b1, b2 = np.full(3, -1), np.full(3, -1)
        inc = k._incremental(X, L, d, n, W, 1, p1, b1)
        full = k._enumerate(X, L, d, n, p2, b2)
        if inc:
            assert full
            np.testing.assert_allclose(p1, p2, atol=1e-9)
            found += 1
        # inc False: a working set over WMAX or round-off; the enumeration decides
    assert found >= 55
