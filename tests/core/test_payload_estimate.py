"""Payload position and cable tensions from the force observers, against static equilibria."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.frames import GRAVITY
from groundstation.core.payload_estimate import (
    FORCE_SIGMA,
    _gauss_newton,
    cable_pulls,
    estimate_payload,
    estimate_payload_many,
)
from groundstation.core.planning.equilibrium import (
    cable_directions,
    hanging_equilibrium,
    hanging_equilibrium_many,
)

E3 = np.array([0.0, 0.0, 1.0])
F1 = np.array([[-0.75, 0.0, 1.8], [0.25, 0.6, 1.8], [0.25, -0.6, 1.8]])  # paper formation 1
F2 = np.array([[-0.75, 0.0, 1.8], [0.9, 0.95, 1.8], [0.9, -0.95, 1.8]])  # formation 2


def observer_reading(x: np.ndarray, pos: np.ndarray, tensions: np.ndarray, mass: np.ndarray):
    """What a perfect observer reads at rest (eq. 11): D̂_i = −m_i g e3 + T_i q_i."""
    q = cable_directions(x, pos)
    return tensions[..., None] * q - (mass * GRAVITY)[..., None] * E3


def configurations() -> list[tuple[np.ndarray, np.ndarray, float, np.ndarray | None]]:
    rng = np.random.default_rng(7)
    out: list[tuple[np.ndarray, np.ndarray, float, np.ndarray | None]] = [
        (F1, np.full(3, 1.2), 0.3, None),
        (F2, np.full(3, 1.2), 0.3, None),
        (F1, np.array([1.0, 1.3, 1.2]), 0.5, None),
        (F1, np.full(3, 1.2), 0.3, np.array([0.4, -0.2, 0.0])),  # wind on the payload
        (F1[:2], np.full(2, 1.2), 0.3, None),  # two drones: a pair of active cables
    ]
    for n in (4, 6):  # irregular teams; some of their cables are slack at equilibrium
        ang = np.sort(rng.uniform(0.0, 2 * np.pi, n))
        r = rng.uniform(0.5, 0.9, n)
        x = np.stack([r * np.cos(ang), r * np.sin(ang), 2.0 + rng.uniform(-0.2, 0.2, n)], 1)
        out.append((x, rng.uniform(1.0, 1.4, n), 0.3 * n / 3, None))
    return out


@pytest.mark.parametrize("wind_sigma", [0.0, 0.5, 5.0])
@pytest.mark.parametrize("k", range(7))
def test_recovers_static_equilibrium_exactly(k: int, wind_sigma: float) -> None:
    x, L, m0, extra = configurations()[k]
    eq = hanging_equilibrium(x, L, m0, extra_force=extra)
    assert eq.ok
    mass = np.full(len(x), 0.8)
    est = estimate_payload(
        x, observer_reading(x, eq.pos, eq.tensions, mass), mass, L, wind_sigma=wind_sigma
    )
    assert est.ok and est.reason is None
    np.testing.assert_allclose(est.pos, eq.pos, atol=1e-9)
    np.testing.assert_allclose(est.tensions, eq.tensions, atol=1e-9 * m0 * GRAVITY)
    np.testing.assert_array_equal(est.taut, eq.tensions > 1e-6)
    assert est.residual < 1e-9
    assert est.length_residual < 1e-9
    # the payload's balance (eq. 4): its weight along e3, any extra force left over
    assert est.payload_mass == pytest.approx(m0, abs=1e-9)
    left = 0.0 if extra is None else float(np.linalg.norm(extra))
    assert est.balance_residual == pytest.approx(left, abs=1e-9)


def test_some_configurations_have_slack_cables() -> None:
    """The irregular teams above do exercise slack cables (else the test above proves less)."""
    slack = 0
    for x, L, m0, extra in configurations():
        slack += int(np.sum(hanging_equilibrium(x, L, m0, extra_force=extra).tensions == 0.0))
    assert slack >= 3


def test_slack_cable_excluded_even_when_its_drone_is_blown() -> None:
    """A slack cable's drone in a wind reads a horizontal pull above the threshold: the fit
    finds no tension along its cable, leaves it out and solves again without it."""
    x = np.vstack([F1, [[-0.2, 0.0, 1.5]]])  # a fourth drone close above the payload
    L = np.full(4, 1.2)
    eq = hanging_equilibrium(x, L, 0.3)
    assert eq.tensions[3] == 0.0 and np.all(eq.tensions[:3] > 0.5)
    mass = np.full(4, 0.8)
    d = observer_reading(x, eq.pos, eq.tensions, mass)
    plain = estimate_payload(x, d, mass, L)
    assert not plain.taut[3] and plain.tensions[3] == 0.0  # |f| = 0 < slack_below
    d[3, :2] += [0.6, 0.3]  # 0.67 N of drag on the slack drone
    est = estimate_payload(x, d, mass, L, wind_sigma=1.0)
    assert not est.taut[3] and est.tensions[3] == 0.0
    np.testing.assert_allclose(est.pos, eq.pos, atol=1e-9)
    np.testing.assert_allclose(est.tensions, eq.tensions, atol=1e-9)


def test_taut_cable_kept_when_a_wind_hides_its_tension() -> None:
    """A drag against a taut cable's horizontal direction brings f · û below the threshold; its
    pull's vertical part still shows the tension, so the cable is not taken for slack."""
    L = np.full(3, 1.2)
    mass = np.full(3, 0.8)
    eq = hanging_equilibrium(F1, L, 0.3)
    q = cable_directions(F1, eq.pos)
    d = observer_reading(F1, eq.pos, eq.tensions, mass)
    uh = q[1] * [1.0, 1.0, 0.0]
    d[1] -= (eq.tensions[1] - 0.1) / (uh @ uh) * uh  # f_2 · q_2 = 0.1 N
    est = estimate_payload(F1, d, mass, L, wind_sigma=0.0)
    assert est.taut.all()
    assert np.linalg.norm(est.pos - eq.pos) < 0.05
    wind = estimate_payload(F1, d, mass, L, wind_sigma=3.0)
    assert wind.taut.all() and abs(wind.tensions[1] / eq.tensions[1] - 1.0) < 0.05


def test_one_taut_cable_hangs_along_its_pull() -> None:
    x = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, 1.0, 2.0]])
    L = np.array([1.1, 1.2, 1.2])
    u = np.array([0.3, -0.1, -1.0]) / np.linalg.norm([0.3, -0.1, -1.0])
    mass = np.array([0.8, 0.9, 1.0])
    f = np.zeros((3, 3))
    f[0] = 2.0 * u
    f[1] = [0.1, 0.05, 0.0]  # 0.11 N: below slack_below
    d = f - (mass * GRAVITY)[:, None] * E3
    est = estimate_payload(x, d, mass, L)
    assert est.ok
    np.testing.assert_array_equal(est.taut, [True, False, False])
    np.testing.assert_allclose(est.pos, x[0] + L[0] * u, atol=1e-12)
    np.testing.assert_allclose(est.tensions, [2.0, 0.0, 0.0], atol=1e-12)
    # one cable balances only the payload's weight along it: the rest is the unexplained force
    assert est.payload_mass == pytest.approx(2.0 * -u[2] / GRAVITY, rel=1e-12)
    assert est.balance_residual == pytest.approx(2.0 * np.hypot(u[0], u[1]), rel=1e-12)


def test_all_slack_gives_no_estimate() -> None:
    mass = np.full(3, 0.8)
    d = np.zeros((3, 3))
    d[:, 2] = -mass * GRAVITY  # drones carry nothing: the pulls are zero
    d[0, 0] = 0.2  # a little drag, below the threshold
    est = estimate_payload(F1, d, mass, np.full(3, 1.2))
    assert not est.ok
    assert "no taut cable" in (est.reason or "")
    assert np.all(np.isnan(est.pos))
    np.testing.assert_array_equal(est.tensions, 0.0)  # slack: a tension of zero, known
    assert not est.taut.any()
    assert np.isnan(est.payload_mass) and np.isnan(est.residual)


def test_non_finite_drone_left_out() -> None:
    L = np.full(3, 1.2)
    mass = np.full(3, 0.8)
    eq = hanging_equilibrium(F1, L, 0.3)
    d = observer_reading(F1, eq.pos, eq.tensions, mass)
    d[2] = np.nan  # no observer message from drone 3 yet
    est = estimate_payload(F1, d, mass, L)
    assert est.ok and not est.taut[2] and np.isnan(est.tensions[2])
    np.testing.assert_allclose(est.pos, eq.pos, atol=1e-9)  # two exact pulls still fix it
    np.testing.assert_allclose(est.tensions[:2], eq.tensions[:2], atol=1e-9)
    d[:] = np.nan
    est = estimate_payload(F1, d, mass, L)
    assert not est.ok and "finite" in (est.reason or "")
    assert np.all(np.isnan(est.tensions))


def test_noisy_pulls_bounded_error() -> None:
    """Seeded observer noise σ = 0.1 N an axis: the geometry keeps the position to millimetres;
    with wind_sigma = 0 the tension error is the noise's component along the cable (σ)."""
    L = np.full(3, 1.2)
    mass = np.full(3, 0.8)
    eq = hanging_equilibrium(F1, L, 0.3)
    d0 = observer_reading(F1, eq.pos, eq.tensions, mass)
    rng = np.random.default_rng(2024)
    N = 2000
    d = d0 + rng.normal(0.0, FORCE_SIGMA, (N, 3, 3))
    est = estimate_payload_many(np.broadcast_to(F1, (N, 3, 3)), d, mass, L, wind_sigma=0.0)
    assert est.ok.all() and est.taut.all()
    err = np.linalg.norm(est.pos - eq.pos, axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.003
    assert err.max() < 0.01
    dT = est.tensions - eq.tensions
    assert np.abs(dT.mean()) < 0.01  # unbiased
    assert 0.08 < dT.std() < 0.12  # σ, neither more nor (suspiciously) less
    assert np.mean(est.payload_mass) == pytest.approx(0.3, abs=0.003)
    assert np.std(est.payload_mass) < 0.02


def test_wind_bias_on_drones() -> None:
    """A horizontal 0.8 N drag on every drone: wind_sigma reads the tension off the pull's
    vertical part, the projection f · û does not; either way the spheres hold the position."""
    L = np.full(3, 1.2)
    mass = np.full(3, 0.8)
    eq = hanging_equilibrium(F1, L, 0.3)
    d = observer_reading(F1, eq.pos, eq.tensions, mass) + np.array([0.8 * 0.6, 0.8 * 0.8, 0.0])
    proj = estimate_payload(F1, d, mass, L, wind_sigma=0.0)
    wind = estimate_payload(F1, d, mass, L, wind_sigma=3.0)
    rel_proj = np.abs(proj.tensions / eq.tensions - 1.0).max()
    rel_wind = np.abs(wind.tensions / eq.tensions - 1.0).max()
    assert rel_proj > 0.2
    assert rel_wind < 0.01
    assert np.linalg.norm(wind.pos - eq.pos) < 1e-4
    assert np.linalg.norm(proj.pos - eq.pos) < 0.02  # an 8σ bias the model does not expect
    # the naive answer, the pull-weighted mean of x_i + L_i f̂_i, is off by decimetres
    f = cable_pulls(d, mass)
    fn = np.linalg.norm(f, axis=1)
    naive = np.sum(fn[:, None] * (F1 + L[:, None] * f / fn[:, None]), 0) / fn.sum()
    assert np.linalg.norm(naive - eq.pos) > 0.15


def test_geometry_wins_over_bad_directions() -> None:
    """Every pull turned 30° about e3 and tilted: three taut cables' spheres still place the
    payload (Gauss–Newton from a start ~0.4 m off lands on the lower intersection point)."""
    L = np.full(3, 1.2)
    mass = np.full(3, 0.8)
    eq = hanging_equilibrium(F2, L, 0.3)
    f = eq.tensions[:, None] * cable_directions(F2, eq.pos)
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    f = f @ (Rx @ Rz).T
    est = estimate_payload(F2, f - (mass * GRAVITY)[:, None] * E3, mass, L, wind_sigma=0.0)
    assert est.ok
    assert np.linalg.norm(est.pos - eq.pos) < 0.01
    assert est.residual > 0.3  # and says the pulls do not fit their cables


def test_gauss_newton_step_is_the_full_normal_equations_step() -> None:
    """One step with the tensions eliminated (Schur complement) equals the least-squares step
    on the full Jacobian of (p, T), here by central differences of the weighted residuals."""
    rng = np.random.default_rng(3)
    n = 4
    X = rng.normal(0.0, 0.3, (1, n, 3)) + 2.0 * E3
    F = rng.normal(0.0, 1.0, (1, n, 3)) - 2.0 * E3
    L = rng.uniform(1.0, 1.4, (1, n))
    p0, T0 = np.array([[0.0, 0.0, 0.9]]), rng.uniform(0.5, 2.0, (1, n))
    Wd, wl = np.array([2.0, 2.0, 50.0]), 300.0
    p1, T1, _ = _gauss_newton(X, F, L, np.ones((1, n), bool), p0, T0, Wd, wl, 1)

    def residuals(th: np.ndarray) -> np.ndarray:
        v = th[:3] - X[0]
        d = np.linalg.norm(v, axis=1)
        e = np.sqrt(Wd) * (F[0] - th[3:, None] * v / d[:, None])
        return np.concatenate([e.ravel(), np.sqrt(wl) * (d - L[0])])

    th = np.concatenate([p0[0], T0[0]])
    h = 1e-6
    J = np.stack([(residuals(th + h * e) - residuals(th - h * e)) / (2 * h) for e in np.eye(7)], 1)
    step = np.linalg.lstsq(J, -residuals(th), rcond=None)[0]
    assert np.linalg.norm(p1[0] - p0[0]) > 0.1  # a real step, not capped (|Δp| < L/2)
    np.testing.assert_allclose(p1[0] - p0[0], step[:3], atol=1e-7)
    np.testing.assert_allclose(T1[0] - T0[0], step[3:], atol=1e-6)


def test_batch_equals_single() -> None:
    rng = np.random.default_rng(5)
    L = np.array([1.2, 1.1, 1.3])
    X = F1 + rng.normal(0.0, 0.1, (8, 3, 3))
    eqs = hanging_equilibrium_many(X, L, 0.3)
    mass = np.array([0.8, 0.85, 0.9])
    d = observer_reading(X, eqs.pos, eqs.tensions, mass) + rng.normal(0.0, 0.1, (8, 3, 3))
    d[3] = np.zeros(3) - (mass * GRAVITY)[:, None] * E3  # one configuration all slack
    batch = estimate_payload_many(X, d, mass, L)
    assert not batch.ok[3] and batch.ok.sum() == 7
    for b in range(8):
        one = estimate_payload(X[b], d[b], mass, L)
        assert one.ok == batch.ok[b]
        np.testing.assert_allclose(one.pos, batch.pos[b], atol=1e-10, equal_nan=True)
        np.testing.assert_allclose(one.tensions, batch.tensions[b], atol=1e-10)


def test_payload_acceleration_in_the_mass_check() -> None:
    """Payload accelerating at a0: Σ T q = −m0 (g e3 + a0) (eq. 4); given a0, m̂0 = m0."""
    L = np.full(3, 1.2)
    mass = np.full(3, 0.8)
    a0 = np.array([0.5, -0.3, 0.4])
    eq = hanging_equilibrium(F1, L, 0.3, extra_force=-0.3 * a0)  # d'Alembert: quasi-static
    d = observer_reading(F1, eq.pos, eq.tensions, mass)
    est = estimate_payload(F1, d, mass, L, payload_acc=a0)
    assert est.payload_mass == pytest.approx(0.3, abs=1e-9)
    assert est.balance_residual < 1e-9
    quasi = estimate_payload(F1, d, mass, L)  # a0 not given: mass off, a residual left
    assert abs(quasi.payload_mass - 0.3) > 0.005 and quasi.balance_residual > 0.1


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"x": np.zeros((3, 2))}, "x"),
        ({"d_hat": np.zeros((4, 3))}, "d_hat"),
        ({"mass": np.full(4, 0.8)}, "mass"),
        ({"cable_length": np.full(2, 1.2)}, "cable_length"),
        ({"cable_length": np.array([1.2, -1.0, 1.2])}, "cable_length"),
        ({"payload_acc": np.zeros(2)}, "payload_acc"),
        ({"force_sigma": 0.0}, "force_sigma"),
        ({"length_sigma": -1.0}, "length_sigma"),
        ({"wind_sigma": -1.0}, "wind_sigma"),
        ({"max_iter": 0}, "max_iter"),
    ],
)
def test_bad_inputs_name_the_argument(kwargs: dict, name: str) -> None:
    args = {
        "x": F1,
        "d_hat": np.zeros((3, 3)),
        "mass": np.full(3, 0.8),
        "cable_length": np.full(3, 1.2),
    }
    extra = {k: v for k, v in kwargs.items() if k not in args}
    args.update({k: v for k, v in kwargs.items() if k in args})
    with pytest.raises(ValueError, match=name):
        estimate_payload(args["x"], args["d_hat"], args["mass"], args["cable_length"], **extra)


def test_batch_shapes_checked() -> None:
    X = np.broadcast_to(F1, (4, 3, 3))
    with pytest.raises(ValueError, match="x"):
        estimate_payload_many(F1, np.zeros((3, 3)), np.full(3, 0.8), np.full(3, 1.2))
    with pytest.raises(ValueError, match="d_hat"):
        estimate_payload_many(X, np.zeros((4, 3, 2)), np.full(3, 0.8), np.full(3, 1.2))
    with pytest.raises(ValueError, match="mass"):
        estimate_payload_many(X, np.zeros((4, 3, 3)), np.full((2, 3), 0.8), np.full(3, 1.2))
    with pytest.raises(ValueError, match="payload_acc"):
        estimate_payload_many(
            X, np.zeros((4, 3, 3)), np.full(3, 0.8), np.full(3, 1.2), payload_acc=np.zeros((2, 3))
        )
