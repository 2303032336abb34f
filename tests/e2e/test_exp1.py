"""Issue 5 acceptance: experiment 1 flown end to end over real sockets in real time.

``groundstation sitl`` (with the test-only ``--debug-truth`` topic) and three
``groundstation companion`` processes; the test is the bus hub and the flight harness. Every drone
must stay within 10 cm of its setpoint after take-off (true position from the SITL's truth topic
against the setpoints as published, interpolated to the truth's wall-clock stamps), and each
companion's force-observer estimate D̂ must match the world's true total disturbance within 20%
once converged (against the truth low-passed at the observer's bandwidth W3 = 8 rad/s; the
1 s block means of the raw truth are reported too).
"""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.bus import codec as c
from tests.e2e.conftest import MISSIONS, ROOT, run_async
from tests.e2e.flight import IDS, fly

TRACK_BAR = 0.10
OBS_BAR = 0.20


def _health(st) -> str:
    """The companions' control-period overruns (from their telemetry): a failure on a starved
    host (every drone's error spiking at once, overruns counted) reads differently from a
    control regression (no overruns)."""
    runs = {i: (st.latest(i).overruns if st.latest(i) is not None else None) for i in IDS}
    return f"companion overruns {runs}"


def _check(res, st) -> None:
    print(res.summary())
    print(_health(st))
    for i in IDS:
        assert res.track_err[i].size > 100, i
        assert res.track_err[i].max() < TRACK_BAR, (i, res.summary(), _health(st))
        assert res.obs_rel_err[i].size > 20, i
        assert res.obs_rel_err[i].max() < OBS_BAR, (i, res.summary(), _health(st))
        assert res.landed_z[i] < 0.15, (i, res.landed_z)
        assert not (st.latest(i).flags & c.TEL_ARMED), f"drone {i} still armed"
        assert all(np.isfinite(res.obs_abs_err[i]))


@pytest.mark.slow
def test_exp1_short_end_to_end(procs, ports):
    """Shortened experiment 1 (take-off, 1 m pass, formation change 1 → 2, land): ~50 s, in real
    time with the test as a bare harness (no station). Slow: tests/e2e/test_station.py flies the
    same through the station in lockstep (tracking and observer checked there) in the default
    suite; this one fails on a starved machine (a 2 m excursion with 4 busy processes on 2
    cores), which the team-safety issue is about."""
    res, st = run_async(fly(procs, ports, MISSIONS / "exp1_short.yaml"), 150)
    _check(res, st)


@pytest.mark.slow
def test_exp1_full_end_to_end(procs, ports):
    """The paper's experiment 1 as written (both passes, both formation changes): ~2.5 min."""
    res, st = run_async(
        fly(procs, ports, ROOT / "mission_files/paper_exp1_dynamic_formation.yaml"), 400
    )
    _check(res, st)
