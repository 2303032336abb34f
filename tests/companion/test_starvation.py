"""The companion's timing check in fast time (companion.starvation): a steady 400 Hz loop on
fresh state is fine; too slow a loop, or old state, for longer than ``after`` is starved, said
once; recovery is said once after as long within the limits; nothing is judged while the loop is
not meant to run."""

from __future__ import annotations

import pytest

from groundstation.companion.starvation import StarvationLimits, StarvationWatch

RATE = 400.0


def _run(w: StarvationWatch, t0: float, seconds: float, hz: float, age: float) -> list[str]:
    """Steps at ``hz`` on state ``age`` s old, the check at 20 Hz; what it said."""
    said, t, next_check = [], t0, t0
    while t < t0 + seconds - 1e-12:
        w.step(t, age)
        if t >= next_check:
            msg = w.check(t)
            if msg is not None:
                said.append(msg)
            next_check += 0.05
        t += 1.0 / hz
    return said


def test_a_steady_loop_on_fresh_state_is_not_starved() -> None:
    w = StarvationWatch(RATE)
    assert _run(w, 0.0, 3.0, RATE, 0.002) == []
    rate, age = w.measure(2.99)
    assert rate == pytest.approx(RATE, rel=0.01) and age == pytest.approx(0.002)
    assert not w.starved


def test_a_slow_loop_is_starved_after_the_hold_time_and_recovers_once() -> None:
    w = StarvationWatch(RATE)
    _run(w, 0.0, 1.0, RATE, 0.002)
    # 62 % of nominal from t = 1: the window's rate is below 300 Hz from t = 1.33, plus 0.5 s
    said = _run(w, 1.0, 0.8, 250.0, 0.002)
    assert not w.starved and said == []
    said = _run(w, 1.8, 1.0, 250.0, 0.002)
    assert w.starved and len(said) == 1 and said[0].startswith("starved: force loop 25")
    assert w.episodes == 1
    said = _run(w, 2.9, 2.0, RATE, 0.002)
    assert not w.starved and len(said) == 1 and said[0].startswith("timing recovered")


def test_old_state_is_starved_at_full_rate() -> None:
    w = StarvationWatch(RATE, StarvationLimits(max_state_age=0.030))
    said = _run(w, 0.0, 2.0, RATE, 0.045)
    assert w.starved and "state 45 ms old at use (p90) > 30 ms" in said[0]


def test_a_blip_shorter_than_the_hold_time_is_not_starvation() -> None:
    w = StarvationWatch(RATE)
    _run(w, 0.0, 1.0, RATE, 0.002)
    said = _run(w, 1.0, 0.15, RATE, 0.080)  # 150 ms of old state: the p90 rises for a moment
    said += _run(w, 1.15, 2.0, RATE, 0.002)
    assert said == [] and not w.starved


def test_a_stopped_loop_is_starved_and_an_inactive_one_is_not_judged() -> None:
    w = StarvationWatch(RATE)
    _run(w, 0.0, 1.0, RATE, 0.002)
    assert w.check(1.2) is None and w.check(1.8) == (
        "starved: force loop 0 Hz < 75% of 400; state no state old at use (p90) > 30 ms"
    )
    assert w.check(1.9, active=False) == "not controlling: timing no longer judged"
    assert not w.starved and w.check(5.0, active=False) is None


def test_the_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="rate_hz must be positive"):
        StarvationWatch(0.0)
