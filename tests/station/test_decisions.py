"""Formation and goto decisions: the planner's fast path for big teams, and decisions computed off
the station's loop (a consistent snapshot on the loop, the planner on a worker, the verdict
finished on the loop; a formation changed meanwhile refuses with "ask again")."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import numpy as np
import pytest

from groundstation.bus import api
from groundstation.bus.api import ApiError
from groundstation.bus.api import TeamState as S
from groundstation.station.model import DecisionJob
from tests.station.test_model import WIDEN, _fly_to_pause

SWAP_SAFE = {2: (1.3, 0.8, 0.0), 3: (1.3, -0.8, 0.0)}
"""A narrower formation that the planner accepts after WIDEN."""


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


# --- decisions off the loop, in fast time -------------------------------------------------------


class HeldRunner:
    """A JobRunner whose worker is busy for as long as the test says: jobs wait here until
    :meth:`finish_all`, while the test goes on ticking the model."""

    def __init__(self) -> None:
        self.jobs: list[tuple[DecisionJob, Callable[[DecisionJob, float], None]]] = []

    def submit(self, job: DecisionJob, done: Callable[[DecisionJob, float], None]) -> None:
        self.jobs.append((job, done))

    def finish_all(self, now: float) -> None:
        jobs, self.jobs = self.jobs, []
        for job, done in jobs:
            job.run()
            done(job, now)


@pytest.fixture
def slow_planner(monkeypatch):
    """FormationPlanner.request blocks until ``release`` is set (a 30-drone check that takes as
    long as the test wants) and records the thread it ran on."""
    from groundstation.core.planning.live import FormationPlanner

    started, release = threading.Event(), threading.Event()
    threads: list[str] = []
    real = FormationPlanner.request

    def request(self, *a, **kw):
        threads.append(threading.current_thread().name)
        started.set()
        assert release.wait(10.0), "the planner was never released (it ran on the loop?)"
        return real(self, *a, **kw)

    monkeypatch.setattr(FormationPlanner, "request", request)
    return started, release, threads


def _gammas(rig, t=None):
    st = rig.model.status(rig.now if t is None else t)
    return {i: np.asarray(g) for i, g in st.gammas.items()}


def test_ticks_setpoints_and_poses_go_on_while_a_decision_is_computed(rig, slow_planner) -> None:
    """The model's loop work (tick: commands, sequences, links; setpoints; mocap bookkeeping;
    status) goes on while a slow planner holds the check on a worker thread (0.4 s of station
    time: under DECISION_LATE_S); the verdict is then finished on the loop and flown from when
    it was asked."""
    started, release, threads = slow_planner
    _fly_to_pause(rig)
    req = api.FormationRequest(gammas=WIDEN, blend=5.0, apply=True)
    t_ask = rig.model.mission_time(rig.now)
    job = rig.model.begin(api.Verb.REQUEST_FORMATION, req, rig.now)  # returns: nothing computed
    assert not job.done and threads == []
    worker = threading.Thread(target=job.run, name="decision-worker")
    worker.start()
    try:
        assert started.wait(10.0)
        sps, seen = [], []
        for _ in range(20):  # 0.4 s of 50 Hz ticks while the planner is busy
            rig.step()
            sps.append(rig.model.setpoints(rig.now))
            seen.append(rig.model.registry[2].t_mocap)
        status = rig.model.status(rig.now)
        assert not job.done and worker.is_alive()
    finally:
        release.set()
        worker.join(10.0)
    assert threads == ["decision-worker"]
    assert all(sp is not None for sp in sps) and len({sp[0] for sp in sps}) == 20
    assert seen == sorted(seen) and seen[-1] > seen[0]  # every step's pose was booked
    assert status.state is S.PAUSED
    dec = rig.model.finish(job, rig.now)
    assert dec.accepted and dec.applied, dec.reasons
    assert dec.t_start == pytest.approx(t_ask)
    rig.run(dec.t_end - rig.model.mission_time(rig.now) + 0.1)
    for i, g in WIDEN.items():
        np.testing.assert_allclose(_gammas(rig)[i], g, atol=1e-9)


def test_a_formation_changed_while_checking_is_refused_with_ask_again(rig) -> None:
    _fly_to_pause(rig)
    wider = {2: (1.5, 0.9, 0.0), 3: (1.5, -0.9, 0.0)}
    a = rig.model.begin(
        api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=WIDEN, apply=True), rig.now
    )
    b = rig.model.begin(
        api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=wider, apply=True), rig.now
    )
    preview = rig.model.begin(
        api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=wider), rig.now
    )
    for job in (a, b, preview):
        job.run()
    assert rig.model.finish(a, rig.now).applied
    n_dec = len(rig.rec.decisions)
    for job in (b, preview):  # checked against the formation that a has just replaced
        with pytest.raises(ApiError, match="formation changed while this was checked") as e:
            rig.model.finish(job, rig.now)
        assert e.value.code == "conflict" and "ask again" in str(e.value)
    assert len(rig.rec.decisions) == n_dec  # no verdict recorded for them
    rig.run(6.0)
    for i, g in WIDEN.items():  # b never flew
        np.testing.assert_allclose(_gammas(rig)[i], g, atol=1e-9)
    # a resume changes the reference too (the plan clock)
    c = rig.model.begin(api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=wider), rig.now)
    c.run()
    rig.call(api.Verb.RESUME)
    with pytest.raises(ApiError, match="ask again"):
        rig.model.finish(c, rig.now)
    # and a state that no longer allows it says so in its own words
    rig.call(api.Verb.PAUSE)
    rig.run(1.5)
    lead = rig.model.setpoints(rig.now)[1].pos[0]
    g = rig.model.begin(
        api.Verb.GOTO, api.Goto(target=tuple(lead + np.array([0.3, 0.0, 0.0]))), rig.now
    )
    g.run()
    rig.call(api.Verb.LAND)
    with pytest.raises(ApiError, match="pause first"):
        rig.model.finish(g, rig.now)
    assert rig.model.live.rev == 1  # only a's commit changed the reference


def test_a_check_that_comes_back_too_late_is_not_applied(rig) -> None:
    from groundstation.station.model import DECISION_LATE_S

    _fly_to_pause(rig)
    job = rig.model.begin(
        api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=WIDEN, apply=True), rig.now
    )
    job.run()
    rig.run(DECISION_LATE_S + 0.1)  # a starved worker
    before = _gammas(rig)
    with pytest.raises(ApiError, match="has already begun; ask again"):
        rig.model.finish(job, rig.now)
    rig.run(6.0)
    for i in WIDEN:
        np.testing.assert_allclose(_gammas(rig)[i], before[i], atol=1e-12)


def test_a_scheduled_apply_is_checked_by_the_runner_not_in_tick(rig) -> None:
    """tick() hands a due scheduled apply to the model's runner and goes on; its verdict is
    finished when the runner is done. One whose reference changed meanwhile is reported, not
    applied."""
    _fly_to_pause(rig)
    runner = HeldRunner()
    rig.model.runner = runner
    d = rig.call(api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=WIDEN, blend=5.0))
    t = rig.model.mission_time(rig.now)
    rig.call(api.Verb.APPLY_FORMATION, api.ApplyFormation(decision=d.id, at=t + 0.5))
    before = rig.model.setpoints(rig.now)[1].pos.copy()
    rig.run(1.0)
    assert len(runner.jobs) == 1 and not runner.jobs[0][0].done  # due, handed over, not run
    np.testing.assert_allclose(rig.model.setpoints(rig.now)[1].pos, before, atol=1e-12)
    runner.finish_all(rig.now)
    assert rig.model.decisions[d.id].applied
    assert rig.rec.decisions[-1].applied and rig.rec.decisions[-1].accepted
    # the next one: the team resumes before its check is back
    d2 = rig.call(api.Verb.REQUEST_FORMATION, api.FormationRequest(gammas=SWAP_SAFE, blend=5.0))
    rig.run(5.5)
    t = rig.model.mission_time(rig.now)
    rig.call(api.Verb.APPLY_FORMATION, api.ApplyFormation(decision=d2.id, at=t + 0.1))
    rig.run(0.2)
    assert len(runner.jobs) == 1
    rig.call(api.Verb.RESUME)
    runner.finish_all(rig.now)
    assert not rig.model.decisions[d2.id].applied
    texts = [e.text for e in rig.rec.events if e.code == "decision"]
    assert f"scheduled decision {d2.id} not applied" in texts[-1] and "ask again" in texts[-1]


def test_the_synchronous_path_is_the_three_steps_in_a_row(rig) -> None:
    """model.request() (fast-time tests, the in-memory transport) gives what begin, run and
    finish give."""
    _fly_to_pause(rig)
    req = api.FormationRequest(gammas=WIDEN, blend=5.0)
    one = rig.call(api.Verb.REQUEST_FORMATION, req)
    job = rig.model.begin(api.Verb.REQUEST_FORMATION, req, rig.now)
    job.run()
    two = rig.model.finish(job, rig.now)
    assert two.id == one.id + 1
    skip = {"id", "elapsed_ms"}
    assert one.model_dump(exclude=skip) == two.model_dump(exclude=skip)
    with pytest.raises(RuntimeError, match="before the job ran"):
        rig.model.finish(rig.model.begin(api.Verb.REQUEST_FORMATION, req, rig.now), rig.now)
    with pytest.raises(ValueError, match="not a decision verb"):
        rig.model.begin(api.Verb.STATUS, api.Empty(), rig.now)
