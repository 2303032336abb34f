"""Per-drone Gaussian streams (groundstation.core.noise): the distribution, and streams that do
not depend on how the drones are split between threads."""

import math

import numpy as np

from groundstation.core import noise as gn


def _cdf(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


def test_deviates_are_standard_normal():
    x = gn.standard_normal(gn.stream_states(7, 400), 2500)  # 1e6 deviates
    assert abs(x.mean()) < 5 * 1e-3  # 5 σ of the mean of 1e6 deviates
    assert abs(x.std() - 1.0) < 5 * 0.71e-3
    kurt = ((x - x.mean()) ** 4).mean() / x.var() ** 2
    assert abs(kurt - 3.0) < 0.025
    # Kolmogorov–Smirnov distance to Φ, on a 1-in-50 subsample (p = 0.001 bound)
    xs = np.sort(x)[::50]
    emp = (np.arange(xs.size) + 0.5) / xs.size
    assert np.abs(_cdf(xs) - emp).max() < 1.95 / math.sqrt(xs.size)
    # the tails (drawn by the ziggurat's slow path beyond r = 3.44) at their expected rates
    for a in (2.0, 3.0, 3.44, 4.0):
        expect = 2.0 * (1.0 - _cdf(np.array([a]))[0]) * x.size
        got = np.count_nonzero(np.abs(x) > a)
        assert abs(got - expect) < 5 * math.sqrt(expect) + 2, (a, got, expect)


def test_streams_are_independent_of_the_split_between_ranges():
    whole = gn.stream_states(3, 10)
    split = whole.copy()
    a = np.empty(10 * 15)
    b = np.empty(10 * 15)
    gn.fill_normals(whole, a, 0, 10, 15, gn.KN, gn.WN, gn.FN)
    for d0, d1 in ((6, 10), (0, 2), (2, 6)):  # any order, any ranges
        gn.fill_normals(split, b, d0, d1, 15, gn.KN, gn.WN, gn.FN)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(whole, split)


def test_deterministic_for_a_seed_and_different_across_seeds_and_drones():
    a = gn.standard_normal(gn.stream_states(1, 4), 50).reshape(4, 50)
    b = gn.standard_normal(gn.stream_states(1, 4), 50).reshape(4, 50)
    c = gn.standard_normal(gn.stream_states(2, 4), 50).reshape(4, 50)
    np.testing.assert_array_equal(a, b)
    assert not np.any(a == c)
    corr = np.corrcoef(a)  # drones' streams uncorrelated
    assert np.abs(corr[np.triu_indices(4, 1)]).max() < 0.5


def test_successive_draws_continue_the_stream():
    s1 = gn.stream_states(5, 2)
    s2 = s1.copy()
    once = gn.standard_normal(s1, 40)
    twice = np.concatenate(
        [gn.standard_normal(s2, 20).reshape(2, 20), gn.standard_normal(s2, 20).reshape(2, 20)],
        axis=1,
    )
    np.testing.assert_array_equal(once.reshape(2, 40), twice)
