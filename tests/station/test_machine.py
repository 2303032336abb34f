"""The flight state machine: every (state, event) pair either follows the table or is refused."""

from __future__ import annotations

import pytest

from groundstation.bus.api import TeamState as S
from groundstation.station.machine import TABLE, Ev, Machine


@pytest.mark.parametrize("state", list(S))
@pytest.mark.parametrize("ev", list(Ev))
def test_every_pair_follows_the_table(state: S, ev: Ev) -> None:
    m = Machine(state=state, cause="before", since=1.0)
    step = m.fire(ev, 2.0, "why")
    want = TABLE.get((state, ev))
    if want is None:
        assert not step.ok
        assert m.state is state and m.cause == "before" and m.since == 1.0
        assert step.reason.startswith(f"cannot {ev.value} while {state.value}")
    else:
        assert step.ok and m.state is want and step.previous is state
        assert m.cause == "why"


def test_the_nominal_flight_and_its_causes() -> None:
    m = Machine()
    path = [
        (Ev.PREFLIGHT, S.PREFLIGHT), (Ev.PREFLIGHT_PASSED, S.READY), (Ev.ARMED, S.ARMED),
        (Ev.START, S.TAKING_OFF), (Ev.TAKEOFF_DONE, S.FLYING), (Ev.PAUSE, S.PAUSED),
        (Ev.RESUME, S.FLYING), (Ev.PLAN_LANDING, S.LANDING), (Ev.LANDED, S.LANDED),
        (Ev.RESET, S.IDLE),
    ]  # fmt: skip
    for k, (ev, to) in enumerate(path):
        assert m.fire(ev, float(k), f"cause {k}").ok, (ev, m.state)
        assert m.state is to
    assert [h[3] for h in m.history] == [f"cause {k}" for k in range(len(path))]


def test_refusals_say_what_to_do() -> None:
    m = Machine()
    assert "run preflight" in m.fire(Ev.ARM, 0.0).reason
    m.state = S.FLYING
    assert "land first" in m.fire(Ev.LOAD, 0.0).reason
    assert "land first" in m.fire(Ev.RESET, 0.0).reason
    m.state = S.LANDING  # airborne, coming down: not "nothing is airborne"
    assert m.fire(Ev.LAND, 0.0).reason == (
        "cannot land while LANDING: the team is landing already (LAND is retried until every "
        "drone disarms)"
    )
    m.state = S.IDLE
    assert m.fire(Ev.LAND, 0.0).reason == "cannot land while IDLE: nothing is airborne"


def test_emergency_stop_is_allowed_everywhere_and_abort_lands_only_airborne() -> None:
    for s in S:
        assert TABLE[(s, Ev.EMERGENCY_STOP)] is S.ABORTED
    assert TABLE[(S.FLYING, Ev.ABORT)] is S.ABORTED
    assert TABLE[(S.READY, Ev.ABORT)] is S.IDLE
    assert (S.IDLE, Ev.ABORT) not in TABLE
