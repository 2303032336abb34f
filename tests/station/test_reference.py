"""The live reference: plan clock ramps (closed forms), time warping, γ override, goto offset."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.station.reference import Blend3, LiveReference, PlanClock


def test_plan_clock_ramp_closed_form() -> None:
    clk = PlanClock()
    clk.jump(10.0, 3.0, 1.0)
    assert clk.at(12.0) == pytest.approx((5.0, 1.0, 0.0))
    clk.set_rate(12.0, 0.0, 2.0)  # a smoothstep ramp 1 → 0 over 2 s advances τ by T/2 = 1 s
    _, s, ds = clk.at(13.0)
    assert s == pytest.approx(0.5) and ds == pytest.approx(-0.75)
    assert clk.at(14.0)[0] == pytest.approx(6.0)
    assert clk.at(100.0) == pytest.approx((6.0, 0.0, 0.0))
    # s is the derivative of τ: compare with a central difference
    clk.set_rate(100.0, 1.0, 1.0)
    for t in np.linspace(100.05, 100.95, 7):
        num = (clk.at(t + 1e-6)[0] - clk.at(t - 1e-6)[0]) / 2e-6
        assert num == pytest.approx(clk.at(t)[1], abs=1e-6)
        dnum = (clk.at(t + 1e-6)[1] - clk.at(t - 1e-6)[1]) / 2e-6
        assert dnum == pytest.approx(clk.at(t)[2], abs=1e-5)


def test_live_reference_equals_the_plan_at_rate_one(mission) -> None:
    live = LiveReference(mission.plan)
    live.clock.jump(0.0, 0.0, 1.0)
    for t in (0.0, 3.3, 9.1, 17.0):
        a, b = live.sample(t), mission.plan.sample(t)
        np.testing.assert_allclose(a.pos, b.pos, atol=1e-12)
        np.testing.assert_allclose(a.vel, b.vel, atol=1e-12)
        np.testing.assert_allclose(a.acc, b.acc, atol=1e-12)


def test_time_warp_scales_velocity_and_adds_the_rate_term(mission) -> None:
    live = LiveReference(mission.plan)
    live.clock.jump(0.0, 5.0, 1.0)
    live.clock.set_rate(1.0, 0.0, 1.0)
    t = 1.4
    tau, s, ds = live.clock.at(t)
    ref = live.sample(t)
    P = mission.plan.sample(tau)
    np.testing.assert_allclose(ref.pos, P.pos, atol=1e-12)
    np.testing.assert_allclose(ref.vel, s * P.vel, atol=1e-12)
    np.testing.assert_allclose(ref.acc, s * s * P.acc + ds * P.vel, atol=1e-12)
    # the reference's velocity is the derivative of its position in mission time
    h = 1e-6
    num = (live.sample(t + h).pos - live.sample(t - h).pos) / (2 * h)
    np.testing.assert_allclose(num, ref.vel, atol=1e-6)


def test_gamma_override_and_offset_blend(mission) -> None:
    live = LiveReference(mission.plan)
    live.clock.jump(0.0, 8.0, 0.0)  # paused at τ = 8
    n = mission.plan.n
    target = np.arange(3 * n, dtype=float).reshape(n, 3)
    live.override_gammas(
        lambda ts: (
            np.broadcast_to(target, (len(ts), n, 3)),
            np.zeros((len(ts), n, 3)),
            np.zeros((len(ts), n, 3)),
        )
    )
    lead = mission.plan.leader_many([8.0])[0][0]
    np.testing.assert_allclose(live.sample(3.0).pos, lead + target, atol=1e-12)
    blend = live.offset_blend(3.0, np.array([0.5, 0.0, 0.0]), 2.0)
    live.set_offset(blend)
    np.testing.assert_allclose(live.sample(3.0).pos, lead + target, atol=1e-12)
    np.testing.assert_allclose(live.sample(5.0).pos, lead + target + [0.5, 0, 0], atol=1e-12)
    mid = live.sample(4.0)
    assert mid.vel[0, 0] == pytest.approx(0.5 * 15 / 8 / 2.0)  # min-jerk peak speed 1.875 d/T
    assert isinstance(blend, Blend3)
