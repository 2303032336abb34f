"""Piecewise quintics: boundary conditions, C2 joints, limits, merging."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.planning.trajectory import (
    PEAK_ACC,
    PEAK_SPEED,
    PiecewisePoly,
    PlanError,
    SegmentBuilder,
    fit_quintic_1d,
    merge,
    min_jerk_duration,
    quintic_coeffs,
)


def test_quintic_meets_boundary_conditions():
    rng = np.random.default_rng(0)
    p0, v0, a0, p1, v1, a1 = rng.normal(size=(6, 3))
    T = 2.7
    pp = PiecewisePoly([0.0, T], quintic_coeffs(p0, v0, a0, p1, v1, a1, T)[None])
    pos, vel, acc = pp.eval_many([0.0, T])
    np.testing.assert_allclose(pos, [p0, p1], atol=1e-12)
    np.testing.assert_allclose(vel, [v0, v1], atol=1e-12)
    np.testing.assert_allclose(acc, [a0, a1], atol=1e-11)


def test_min_jerk_peaks_match_the_limits():
    d, vmax, amax = 4.0, 0.5, 0.5
    dur = min_jerk_duration(d, vmax, amax)
    assert dur == pytest.approx(max(PEAK_SPEED * d / vmax, np.sqrt(PEAK_ACC * d / amax)))
    b = SegmentBuilder(np.zeros(3))
    b.rest_to([0.0, d, 0.0], dur)
    _, vel, acc = b.build().eval_many(np.linspace(0, dur, 4001))
    assert np.max(np.linalg.norm(vel, axis=1)) == pytest.approx(vmax, rel=1e-4)
    assert np.max(np.linalg.norm(acc, axis=1)) <= amax + 1e-9


def test_fit_quintic_1d_respects_limits_and_is_monotone():
    c, T = fit_quintic_1d(0.0, 0.0, 0.9, 0.1, 0.4, 0.5)
    pp = PiecewisePoly([0.0, T], c[None])
    pos, vel, acc = pp.eval_many(np.linspace(0, T, 2001))
    assert pos[-1, 0] == pytest.approx(0.9) and vel[-1, 0] == pytest.approx(0.1)
    assert vel.min() >= -1e-9 and vel.max() <= 0.4 + 1e-6 and np.abs(acc).max() <= 0.5 + 1e-6
    with pytest.raises(PlanError):
        fit_quintic_1d(0.0, 0.0, 1.0, -0.1, 0.4, 0.5)


def test_builder_joints_are_c2_and_checked():
    b = SegmentBuilder(np.zeros(1))
    b.quintic_to([1.0], [0.3], [0.0], 3.0)
    b.linear([0.3], 2.0)
    b.quintic_to([3.0], [0.0], [0.0], 5.0)
    b.hold(1.0)
    pp = b.build()
    for t in pp.breaks[1:-1]:
        p, v, a = pp.eval_many([t - 1e-9, t + 1e-9])
        assert abs(p[0, 0] - p[1, 0]) < 1e-8
        assert abs(v[0, 0] - v[1, 0]) < 1e-7
        assert abs(a[0, 0] - a[1, 0]) < 1e-6
    with pytest.raises(ValueError, match="end state"):
        b.add(np.ones((6, 1)), 1.0)


def test_merge_reproduces_each_input():
    a = SegmentBuilder(np.zeros(2))
    a.rest_to([1.0, 2.0], 2.0)
    a.hold(3.0)
    b = SegmentBuilder(np.ones(1), 0.0)
    b.hold(1.2)
    b.rest_to([4.0], 2.5)
    pa, pb = a.build(), b.build()
    breaks, coeffs = merge([pa, pb], 0.0, 5.0)
    m = PiecewisePoly(breaks, coeffs)
    ts = np.linspace(0, 5, 777)
    got = m.eval_many(ts)
    want_a, want_b = pa.eval_many(ts), pb.eval_many(ts)
    for g, wa, wb in zip(got, want_a, want_b, strict=True):
        np.testing.assert_allclose(g[:, :2], wa, atol=1e-9)
        np.testing.assert_allclose(g[:, 2:], wb, atol=1e-9)
