"""Per-body mocap health: rate window boundaries, silence, tracking flag, outliers, dropouts."""

from __future__ import annotations

import itertools
import random

import pytest

from groundstation.mocap.health import (
    BodyHealth,
    HealthConfig,
    HealthEvent,
    HealthMonitor,
    HealthState,
)
from groundstation.mocap.ingest import BodySample

OK, WARN, LOST = HealthState.OK, HealthState.WARN, HealthState.LOST


def sample(
    frame: int,
    t: float,
    pos: tuple[float, float, float] = (0.0, 0.0, 1.0),
    valid: bool = True,
    latency: float = 0.0,
    body: int = 1,
) -> BodySample:
    return BodySample(body, None, pos, (1.0, 0.0, 0.0, 0.0), valid, 0.0, frame, t - latency, t)


def feed(h: BodyHealth, times: list[float], frame0: int = 0) -> int:
    """Constant-pose samples at ``times`` (received at those times), consecutive frames."""
    for k, t in enumerate(times):
        assert h.update(sample(frame0 + k, t), t)
    return frame0 + len(times)


def in_window(now: float, n: int, window: float = 1.0) -> list[float]:
    """n instants evenly spread in (now - window, now], the last one at now."""
    return [now - window + window * (k + 1) / n for k in range(n)]


def test_first_sample_turns_ok_with_an_event() -> None:
    h = BodyHealth(7)
    assert h.state is LOST and h.reason == "no sample yet" and h.check(0.0) == []
    assert h.update(sample(0, 10.0), 10.0)
    assert h.state is OK
    assert h.events == [HealthEvent(7, 10.0, LOST, OK, "ok")]
    assert h.pop_events() and h.events == []


@pytest.mark.parametrize(
    ("n", "state", "reason"),
    [
        (79, WARN, "rate 79.0 Hz < 80% of 100 Hz"),
        (80, OK, "ok"),
        (100, OK, "ok"),
        (120, OK, "ok"),
        (121, WARN, "rate 121.0 Hz > 120% of 100 Hz"),
    ],
)
def test_rate_window_boundaries(n: int, state: HealthState, reason: str) -> None:
    h = BodyHealth(1, HealthConfig(rate_hz=100.0, window=1.0))
    now = 5.0
    frame = feed(h, [now - 1.0])  # exactly at the window's start: seen for a window, not counted
    feed(h, in_window(now, n), frame)
    h.check(now)
    assert (h.state, h.reason) == (state, reason)
    assert h.rate(now) == pytest.approx(n)


def test_rate_is_not_judged_before_a_whole_window() -> None:
    h = BodyHealth(1, HealthConfig(rate_hz=100.0, window=1.0, lost_after=2.0))
    feed(h, [k * 0.025 for k in range(20)])  # 40 Hz, for 0.475 s
    assert h.state is OK
    h.check(0.98)
    assert h.state is OK
    h.check(1.0)  # the first sample is now a whole window old: 40 Hz is judged (and is low)
    assert h.state is WARN and h.reason.startswith("rate 19.0 Hz")


def test_silence_is_lost_after_lost_after() -> None:
    h = BodyHealth(1, HealthConfig(lost_after=0.5))
    feed(h, [0.0])
    assert h.check(0.5) == [] and h.state is OK  # not more than lost_after yet
    (ev,) = h.check(0.51)
    assert (ev.old, ev.new, ev.t) == (OK, LOST, 0.51)
    assert ev.reason == "no valid sample for 0.51 s"
    assert h.counters.lost == 1
    assert h.update(sample(1, 0.6), 0.6) and h.state is OK  # re-acquired


def test_valid_flag_false_is_lost_at_once_and_not_accepted() -> None:
    h = BodyHealth(2)
    feed(h, [0.0, 0.01])
    assert not h.update(sample(2, 0.02, valid=False), 0.02)
    assert h.state is LOST and "tracking lost" in h.reason
    assert not h.update(sample(3, 0.03, pos=(float("nan"), 0.0, 0.0)), 0.03)
    assert h.counters.invalid == 2 and h.last is not None and h.last.frame == 1
    assert h.update(sample(4, 0.04), 0.04) and h.state is OK
    assert [(e.old, e.new) for e in h.events] == [(LOST, OK), (OK, LOST), (LOST, OK)]


def test_outlier_rejected_counted_and_warned_for_a_window() -> None:
    h = BodyHealth(1, HealthConfig(rate_hz=100.0, max_speed=10.0, window=1.0))
    feed(h, [0.0, 0.01])
    assert not h.update(sample(2, 0.02, pos=(1.0, 0.0, 1.0)), 0.02)  # 1 m in 10 ms
    assert h.counters.outliers == 1 and h.state is WARN
    assert h.reason == "1 outliers rejected in 1 s"
    for k in range(3, 102):  # 4.5 m/s from the last accepted one, then still
        assert h.update(sample(k, k * 0.01, pos=(0.09, 0.0, 1.0)), k * 0.01)
    assert h.state is WARN  # at 1.01 the outlier (0.02) is inside (0.01, 1.01]
    assert h.update(sample(102, 1.02, pos=(0.09, 0.0, 1.0)), 1.02)
    assert (h.state, h.reason) == (OK, "ok")  # (0.02, 1.02] no longer holds it


def test_consistent_jumps_reacquire_the_body() -> None:
    h = BodyHealth(1, HealthConfig(max_speed=10.0, reacquire_after=5))
    frame = feed(h, [0.0, 0.01])
    accepted = [
        h.update(sample(frame + k, 0.02 + 0.01 * k, pos=(5.0, 0.0, 1.0)), 0.02 + 0.01 * k)
        for k in range(6)
    ]
    assert accepted == [False, False, False, False, True, True]
    assert (h.counters.outliers, h.counters.reacquired) == (5, 1)
    assert h.last is not None and h.last.pos == (5.0, 0.0, 1.0)


def test_seeded_dropouts_and_outliers_are_counted_exactly() -> None:
    rng = random.Random(20240607)
    h = BodyHealth(3, HealthConfig(rate_hz=100.0, max_speed=5.0))
    received: list[int] = []
    outliers = 0
    for k in range(3000):
        if rng.random() < 0.05:
            continue  # dropped
        t = k * 0.01
        pos = (1.0 * t, 0.0, 1.0)  # 1 m/s
        bad = rng.random() < 0.01
        if bad:
            pos = (pos[0] + 1.0, pos[1], pos[2])
        assert h.update(sample(k, t, pos=pos), t) is not bad, k
        outliers += bad
        received.append(k)
    gaps = sum(b - a - 1 for a, b in itertools.pairwise(received))
    c = h.counters
    assert (c.samples, c.outliers, c.accepted) == (
        len(received),
        outliers,
        len(received) - outliers,
    )
    assert c.dropouts == gaps
    assert outliers > 10 and gaps > 100 and c.invalid == c.duplicates == 0


def test_dropout_fraction_warns() -> None:
    h = BodyHealth(1, HealthConfig(rate_hz=100.0, max_dropout=0.1))
    frames = list(range(0, 60)) + list(range(75, 100))  # 15 of 100 frames missing
    for f in frames:
        h.update(sample(f, f * 0.01), f * 0.01)
    assert h.counters.dropouts == 15
    assert h.state is WARN and "15 of 100 frames missing in 1 s" in h.reason


def test_duplicates_rejected_and_restart_accepted() -> None:
    h = BodyHealth(1)
    feed(h, [0.0, 0.01], frame0=5000)
    assert not h.update(sample(5001, 0.02), 0.02)
    assert not h.update(sample(4990, 0.03), 0.03)
    assert h.counters.duplicates == 2
    assert h.update(sample(3, 0.04, pos=(9.0, 9.0, 9.0)), 0.04)  # sender restarted: new anchor
    assert h.counters.restarts == 1 and h.counters.outliers == 0


def test_latency_only_with_a_common_clock() -> None:
    cfg = HealthConfig(max_latency=0.05)
    for common, state in ((True, WARN), (False, OK)):
        h = BodyHealth(1, cfg, common_clock=common)
        for k in range(10):
            h.update(sample(k, k * 0.01, latency=0.08), k * 0.01)
        assert h.state is state
    assert h.latency(0.1) is None
    h = BodyHealth(1, cfg, common_clock=True)
    h.update(sample(0, 1.0, latency=0.08), 1.0)
    assert h.reason == "latency 80.0 ms > 50.0 ms" and h.latency(1.0) == pytest.approx(0.08)


def test_config_errors_name_the_fields() -> None:
    with pytest.raises(ValueError, match="rate_hz, window and lost_after must be > 0"):
        HealthConfig(rate_hz=0)
    with pytest.raises(ValueError, match="rate_min <= 1 <= rate_max"):
        HealthConfig(rate_min=1.1)
    with pytest.raises(ValueError, match="reacquire_after >= 1"):
        HealthConfig(reacquire_after=0)


def test_monitor_keeps_one_health_per_body_and_sorts_events() -> None:
    m = HealthMonitor(HealthConfig(lost_after=0.2))
    ok = m.update([sample(0, 0.0, body=2), sample(0, 0.0, body=1, valid=False)], 0.0)
    assert [s.body_id for s in ok] == [2]
    assert sorted(m.bodies) == [1, 2]
    events = m.check(1.0)
    assert [(e.body, e.new) for e in events] == [(2, LOST)]
    assert [(e.t, e.body) for e in m.pop_events()] == [(0.0, 2), (1.0, 2)]


def test_speed_uses_the_mocap_timestamps_not_the_arrival_times() -> None:
    """Two frames 0.1 s apart (a gap) that arrive 10 ms apart: 5 m/s, not 50 m/s."""
    h = BodyHealth(1, HealthConfig(max_speed=10.0))
    a = BodySample(1, None, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), True, 0.0, 0, 3.0, 10.0)
    b = BodySample(1, None, (0.5, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), True, 0.0, 10, 3.1, 10.01)
    assert h.update(a, 10.0) and h.update(b, 10.01)
    assert h.counters.outliers == 0 and h.counters.dropouts == 9
