"""γ_i(t) blends: C2, exact end points, schedule bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.planning.formation import Blend, FormationSchedule

F1 = np.array([[0, 0, 0], [1, 0.6, 0], [1, -0.6, 0]], dtype=float)
F2 = np.array([[0, 0, 0], [1.65, 0.95, 0], [1.65, -0.95, 0]], dtype=float)


def test_blend_is_c2_and_reaches_targets():
    s = FormationSchedule(F1, [Blend(2.0, 4.0, F2), Blend(10.0, 3.0, F1)])
    dt = 1e-4
    ts = np.arange(0.0, 15.0, dt)
    g, gv, ga = s.gamma(ts)
    np.testing.assert_allclose(g[0], F1)
    np.testing.assert_allclose(g[np.searchsorted(ts, 7.0)], F2)
    np.testing.assert_allclose(g[-1], F1)
    # derivatives are consistent with finite differences and have no steps anywhere
    np.testing.assert_allclose(np.gradient(g, dt, axis=0)[1:-1], gv[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(gv, dt, axis=0)[1:-1], ga[1:-1], atol=1e-4)
    assert np.abs(np.diff(g, axis=0)).max() < 1e-3
    assert np.abs(np.diff(gv, axis=0)).max() < 1e-3
    assert np.abs(np.diff(ga, axis=0)).max() < 1e-3
    # peak γ speed of a smoothstep blend: 1.875 |Δ| / T
    assert np.linalg.norm(gv, axis=2).max() == pytest.approx(
        1.875 * np.linalg.norm(F2 - F1, axis=1).max() / 3.0, rel=1e-3
    )


def test_poly_matches_closed_form_and_formation_index():
    s = FormationSchedule(F1, [Blend(2.0, 4.0, F2)])
    pp = s.poly(0.0, 10.0)
    ts = np.linspace(0, 10, 501)
    g, gv, ga = s.gamma(ts)
    p, v, a = pp.eval_many(ts)
    np.testing.assert_allclose(p.reshape(-1, 3, 3), g, atol=1e-12)
    np.testing.assert_allclose(v.reshape(-1, 3, 3), gv, atol=1e-12)
    np.testing.assert_allclose(a.reshape(-1, 3, 3), ga, atol=1e-10)
    assert [s.formation_at(t) for t in (0.0, 1.99, 3.0, 8.0)] == [0, 0, 1, 1]
    assert s.blending(3.0) and not s.blending(6.5) and not s.blending(1.0)


def test_overlapping_blends_rejected():
    with pytest.raises(ValueError, match="overlap"):
        FormationSchedule(F1, [Blend(2.0, 4.0, F2), Blend(5.0, 3.0, F1)])
