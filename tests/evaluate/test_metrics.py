"""Metrics on synthetic logs with known answers."""

import numpy as np
import pytest

from groundstation.evaluate.log import LogRecorder
from groundstation.evaluate.metrics import compute_metrics, format_table, steady_state_error


def _log(err: np.ndarray, t: np.ndarray):
    T, n = err.shape[0], err.shape[1]
    rec = LogRecorder(T, n, 1, list(range(1, n + 1)))
    for k in range(T):
        ref = np.zeros((n, 3))
        rec.record(
            t=t[k],
            ref_pos=ref,
            pos=ref + err[k],
            thrust_cmd=np.full(n, 5.0),
            payload_pos=np.array([[0.0, 0.0, -1.0]]),
            tension=np.full(n, 1.0),
        )
    return rec.finish()


def test_rms_and_max_over_flight_window_only() -> None:
    t = np.arange(0, 10, 0.01)
    err = np.zeros((t.size, 2, 3))
    err[:, 0, 0] = 0.03 * np.sin(2 * np.pi * t)  # RMS 0.03/√2, max 0.03
    err[t < 2, :, :] = 5.0  # take-off: outside the window, must not count
    log = _log(err, t)
    m = compute_metrics(
        log,
        controller="paper",
        seed=0,
        window=(2.0, 9.0),
        holds=[],
        f_max=np.array([20.0, 20.0]),
        wall_seconds=1.0,
        collisions=[],
        slack_events=0,
        payload_min_clearance=0.5,
    )
    d1 = m.drones["1"]
    assert d1.max_error_m == pytest.approx(0.03, rel=1e-3)
    assert d1.rms_error_m == pytest.approx(0.03 / np.sqrt(2), rel=1e-2)
    assert m.drones["2"].max_error_m == 0.0
    assert d1.max_thrust_fraction == pytest.approx(0.25)
    # centroid moves 0.015 m off the payload 1 m below: swing atan(0.015)
    assert m.payload.max_swing_deg == pytest.approx(np.degrees(np.arctan(0.015)), rel=1e-2)
    assert "collisions 0" in format_table(m)


def test_steady_state_uses_second_half_of_each_hold() -> None:
    t = np.arange(0, 20, 0.01)
    ez = np.where(t < 7.5, 0.5, 0.004)  # transient in the first half of the hold 5..10
    ez[(t > 15)] = -0.002
    assert steady_state_error(t, ez, [(5.0, 10.0), (12.0, 20.0)]) == pytest.approx(0.004)
    assert steady_state_error(t, ez, [(5.0, 6.0)]) == 0.0  # too short to count


def test_empty_window_is_an_error() -> None:
    t = np.arange(0, 1, 0.01)
    log = _log(np.zeros((t.size, 1, 3)), t)
    with pytest.raises(ValueError, match="flight window"):
        compute_metrics(
            log, controller="paper", seed=0, window=(5.0, 6.0), holds=[], f_max=np.ones(1),
            wall_seconds=0.0, collisions=[], slack_events=0, payload_min_clearance=None,
        )  # fmt: skip
