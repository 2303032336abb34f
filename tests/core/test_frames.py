"""Frame conventions: round trips, the thrust axis of eq. (27), and the NED boundary."""

import numpy as np
import pytest

from groundstation.core import frames as f

RNG = np.random.default_rng(7)
ETAS = np.column_stack(
    [RNG.uniform(-1.2, 1.2, 50), RNG.uniform(-1.4, 1.4, 50), RNG.uniform(-3.1, 3.1, 50)]
)


def test_euler_rot_round_trip() -> None:
    np.testing.assert_allclose(f.rot_to_euler(f.euler_to_rot(ETAS)), ETAS, atol=1e-12)


def test_quaternion_matches_euler() -> None:
    R1 = f.euler_to_rot(ETAS)
    R2 = f.quat_to_rot(f.euler_to_quat(ETAS))
    np.testing.assert_allclose(R1, R2, atol=1e-12)
    np.testing.assert_allclose(f.quat_to_euler(f.euler_to_quat(ETAS)), ETAS, atol=1e-10)


def test_thrust_axis_is_equations_md_form() -> None:
    phi, th, psi = ETAS.T
    expected = np.column_stack(
        [
            np.cos(psi) * np.sin(th) * np.cos(phi) + np.sin(psi) * np.sin(phi),
            np.sin(psi) * np.sin(th) * np.cos(phi) - np.cos(psi) * np.sin(phi),
            np.cos(th) * np.cos(phi),
        ]
    )
    np.testing.assert_allclose(f.thrust_axis(f.euler_to_rot(ETAS)), expected, atol=1e-12)


def test_quat_integrate_constant_rate() -> None:
    q = f.euler_to_quat(np.zeros(3))
    for _ in range(1000):
        q = f.quat_integrate(q, np.array([0.0, 0.0, 0.5]), 1e-3)
    np.testing.assert_allclose(f.quat_to_euler(q), [0.0, 0.0, 0.5], atol=1e-9)


def test_euler_rates_inverse_of_psi() -> None:
    rates = RNG.normal(size=ETAS.shape)
    omega = np.einsum("nij,nj->ni", f.euler_rate_matrix(ETAS), rates)
    np.testing.assert_allclose(f.body_rates_to_euler_rates(ETAS, omega), rates, atol=1e-9)


def test_enu_ned_vectors() -> None:
    np.testing.assert_allclose(f.enu_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    v = RNG.normal(size=(10, 3))
    np.testing.assert_allclose(f.ned_to_enu(f.enu_to_ned(v)), v)


@pytest.mark.parametrize(
    ("eta_enu", "eta_ned"),
    [
        ([0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2]),  # facing east: NED yaw +90°
        ([0.0, 0.0, np.pi / 2], [0.0, 0.0, 0.0]),  # facing north
        ([0.1, 0.0, np.pi / 2], [0.1, 0.0, 0.0]),  # right side down: roll keeps its sign
        ([0.0, 0.2, np.pi / 2], [0.0, -0.2, 0.0]),  # FLU pitch +: nose down; FRD pitch −
    ],
)
def test_euler_enu_ned(eta_enu: list[float], eta_ned: list[float]) -> None:
    np.testing.assert_allclose(f.euler_enu_to_ned(eta_enu), eta_ned, atol=1e-12)
    np.testing.assert_allclose(f.euler_ned_to_enu(eta_ned), eta_enu, atol=1e-12)


def test_wrap_angle() -> None:
    np.testing.assert_allclose(
        f.wrap_angle([3 * np.pi / 2, -3 * np.pi / 2, 0.1]), [-np.pi / 2, np.pi / 2, 0.1]
    )


def test_fast_atan2_matches_math_atan2() -> None:
    """core.angles.atan2 is math.atan2 to 2 ulp everywhere, and exactly at the special values."""
    import math

    from groundstation.core.angles import atan2

    rng = np.random.default_rng(11)
    wide = 10.0 ** rng.uniform(-300, 300, (2, 2000))
    y = np.concatenate([rng.normal(0, 1, 20000), rng.normal(0, 1e-6, 2000), wide[0]])
    x = np.concatenate([rng.normal(0, 1, 20000), rng.normal(0, 1, 2000), -wide[1]])
    worst = 0.0
    for a, b in zip(y, x, strict=True):
        ref = math.atan2(a, b)
        got = atan2(a, b)
        worst = max(worst, abs(got - ref) / math.ulp(ref) if ref != 0.0 else abs(got))
    assert worst <= 2.0, worst
    specials = [0.0, -0.0, 1.0, -1.0, math.inf, -math.inf, 1e-310, -1e-310]
    for a in [*specials, math.nan]:
        for b in [*specials, math.nan]:
            ref, got = math.atan2(a, b), atan2(a, b)
            if math.isnan(ref):
                assert math.isnan(got), (a, b)
            else:
                assert got == ref and math.copysign(1.0, got) == math.copysign(1.0, ref), (a, b)
