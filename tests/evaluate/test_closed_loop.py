"""Closed-loop acceptance on the paper's experiments 1 and 2 (issue 2).

Each flight is simulated once per session and shared by the tests that read it (about 10 s of
wall time per flight). Three seeds: the seed drives wind gusts, the blower's fluctuation and every
sensor's noise, latency jitter and dropouts.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from groundstation.core.frames import GRAVITY
from groundstation.core.planning.equilibrium import hanging_equilibrium
from groundstation.evaluate.runner import RunConfig, RunResult, run_mission
from groundstation.mission import load_mission

ROOT = Path(__file__).resolve().parents[2] / "mission_files"
EXP1 = ROOT / "paper_exp1_dynamic_formation.yaml"
EXP2 = ROOT / "paper_exp2_wind.yaml"

SEEDS = [0, 1, 2]


@cache
def flight(path: Path, controller: str, seed: int) -> RunResult:
    return run_mission(load_mission(path), RunConfig(controller=controller, seed=seed))


def _hold(result: RunResult, name: str) -> tuple[float, float]:
    phase = next(p for p in result.plan.phases if p.name == name)
    return phase.start, phase.end


def _late_mean(result: RunResult, arr: np.ndarray, hold: tuple[float, float]) -> np.ndarray:
    t = result.log.t
    m = (t >= 0.5 * (hold[0] + hold[1])) & (t <= hold[1])
    return arr[m].mean(axis=0)


@pytest.mark.parametrize("seed", SEEDS)
def test_exp1_paper_tracks_within_paper_bar(seed: int) -> None:
    r = flight(EXP1, "paper", seed)
    assert r.metrics.collisions == []
    for did, d in r.metrics.drones.items():
        assert d.max_error_m < 0.10, f"drone {did}: max error {d.max_error_m:.3f} m"
        assert abs(d.steady_state_alt_error_m) < 0.01, f"drone {did}: {d.steady_state_alt_error_m}"


@pytest.mark.parametrize("seed", SEEDS)
def test_exp1_formation2_lifts_payload_as_static_equilibrium_predicts(seed: int) -> None:
    r = flight(EXP1, "paper", seed)
    mission = load_mission(EXP1)
    team = mission.team_params()
    z = {}
    predicted = {}
    for name in ("hover_origin_f1", "hover_origin_f2"):
        hold = _hold(r, name)
        z[name] = float(_late_mean(r, r.log.payload_pos[:, 0, 2], hold))
        ref = r.plan.sample(hold[1])
        eq = hanging_equilibrium(ref.pos, team.cable_length, float(team.payload_mass[0]))
        assert eq.ok
        predicted[name] = float(eq.pos[2])
    lift = z["hover_origin_f2"] - z["hover_origin_f1"]
    lift_pred = predicted["hover_origin_f2"] - predicted["hover_origin_f1"]
    assert lift_pred == pytest.approx(0.506, abs=0.01)  # EQUATIONS.md worked numbers
    assert abs(lift - lift_pred) < 0.05, f"lift {lift:.3f} m, static equilibrium {lift_pred:.3f} m"


@pytest.mark.parametrize("seed", SEEDS)
def test_exp2_paper_rejects_the_blower(seed: int) -> None:
    paper = flight(EXP2, "paper", seed)
    assert paper.metrics.collisions == []
    for did, d in paper.metrics.drones.items():
        assert d.max_error_m < 0.10, f"drone {did}: max error {d.max_error_m:.3f} m"
        assert abs(d.steady_state_alt_error_m) < 0.01
    # the wind actually blew on the team
    assert paper.log.wind_speed.max() > 3.0


@pytest.mark.parametrize("seed", SEEDS)
def test_exp2_paper_rms_at_least_3x_better_than_no_observer(seed: int) -> None:
    paper = flight(EXP2, "paper", seed)
    base = flight(EXP2, "no-observer", seed)
    for did in paper.metrics.drones:
        p, b = paper.metrics.drones[did].rms_error_m, base.metrics.drones[did].rms_error_m
        assert b >= 3 * p, f"drone {did}: paper RMS {p:.4f} m, no-observer {b:.4f} m"


def test_exp2_no_observer_sags_as_the_closed_form_predicts() -> None:
    """Without the observer a constant unmodelled force F leaves e = F / (m (1 + k1 k2)).

    F is each cable's static vertical pull (payload equilibrium at the reference). Outside the
    blower every drone must match; inside it the wind on the payload redistributes the tensions
    among the drones (the equilibrium here ignores drag), so there the team's total sag is checked,
    which the wind, blowing horizontally, does not change.
    """
    r = flight(EXP2, "no-observer", 0)
    mission = load_mission(EXP2)
    team = mission.team_params()
    g = mission.paper_gains()
    stiff = np.array(team.mass) * (1 + g.k1[2] * g.k2[2])
    holds = {
        "hover_start": False,
        "hover_pass1_end": False,
        "hover_pass2_start": False,
        "hover_pass2_end": False,
        "hover_origin_f1": True,
        "hover_origin_f2": True,
        "hover_final": True,
    }
    for name, in_wind in holds.items():
        hold = _hold(r, name)
        ref = r.plan.sample(hold[1])
        eq = hanging_equilibrium(ref.pos, team.cable_length, float(team.payload_mass[0]))
        q = (eq.pos - ref.pos) / np.linalg.norm(eq.pos - ref.pos, axis=1, keepdims=True)
        tz = eq.tensions * q[:, 2]  # vertical pull of each cable on its drone (< 0)
        assert -np.sum(tz) == pytest.approx(float(team.payload_mass[0]) * GRAVITY, rel=1e-3)
        predicted = tz / stiff
        assert np.all(predicted < -0.05)  # a real sag: several centimetres
        measured = _late_mean(r, r.log.pos[:, :, 2] - r.log.ref_pos[:, :, 2], hold)
        if in_wind:
            assert np.sum(measured) == pytest.approx(np.sum(predicted), rel=0.05), name
        else:
            np.testing.assert_allclose(measured, predicted, rtol=0.10, err_msg=name)


@pytest.mark.parametrize("seed", SEEDS)
def test_exp2_paper_meets_the_twice_as_good_goal(seed: int) -> None:
    """The project's goal, twice the paper's bar: max < 5 cm and RMS < 2 cm in the wind."""
    m = flight(EXP2, "paper", seed).metrics
    assert m.worst_max_error_m < 0.05, m.worst_max_error_m
    assert m.worst_rms_error_m < 0.02, m.worst_rms_error_m


def test_cascade_reported_beside_the_others() -> None:
    """The stock-autopilot cascade flies the same mission; it sits between the two (reported)."""
    cascade = flight(EXP2, "cascade", 0).metrics
    paper = flight(EXP2, "paper", 0).metrics
    base = flight(EXP2, "no-observer", 0).metrics
    assert cascade.collisions == []
    assert paper.worst_rms_error_m < cascade.worst_rms_error_m < base.worst_rms_error_m


@pytest.mark.parametrize(
    "name", ["paper_exp3a_vertical_slit.yaml", "paper_exp3b_ceiling_wall.yaml"]
)
def test_obstacle_missions_fly_clear(name: str) -> None:
    """Issue 3: every shipped mission flies in evaluate with no collision; exp3b's formation 2
    carries the payload over the wall (the validator rejects formation 1 there)."""
    r = flight(ROOT / name, "paper", 0)
    assert r.metrics.collisions == []
    assert r.metrics.payload.min_clearance_m is not None
    assert r.metrics.payload.min_clearance_m > 0.2
    assert r.metrics.worst_max_error_m < 0.05
