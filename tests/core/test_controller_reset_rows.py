"""Per-drone reset of the vectorised controllers (``reset(nav, rows=...)``).

The reset drones must then fly exactly as a freshly reset controller's, the others exactly as if
nothing had happened (bit for bit), and the state arrays must keep their identity (the fast
evaluation loop holds references to them).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from groundstation.core.control import CascadeController, PaperController, make_controller
from groundstation.core.control.types import AttitudeCommand, NavState, Reference, row_index
from groundstation.core.vehicle import paper_team

N = 6
ROWS = [1, 4]
DT_F = 1.0 / 400.0
DT_A = 1.0 / 200.0


def _team():
    team = paper_team(3).tiled(2)
    assert team.n == N
    return team


def _nav(rng: np.random.Generator) -> NavState:
    return NavState(
        pos=rng.normal(0.0, 0.3, (N, 3)) + np.array([0.0, 0.0, 1.0]),
        vel=rng.normal(0.0, 0.3, (N, 3)),
        acc=rng.normal(0.0, 0.5, (N, 3)),
        euler=rng.normal(0.0, 0.1, (N, 3)),
        omega=rng.normal(0.0, 0.5, (N, 3)),
    )


def _ref(rng: np.random.Generator) -> Reference:
    return Reference(
        pos=rng.normal(0.0, 0.5, (N, 3)) + np.array([0.0, 0.0, 1.2]),
        vel=rng.normal(0.0, 0.2, (N, 3)),
        acc=rng.normal(0.0, 0.2, (N, 3)),
        yaw=rng.normal(0.0, 0.2, N),
    )


def _inputs(seed: int, k: int) -> list[tuple[NavState, Reference]]:
    rng = np.random.default_rng(seed)
    return [(_nav(rng), _ref(rng)) for _ in range(k)]


def _fly(ctrl, inputs) -> list[np.ndarray]:
    """Force loop at 400 Hz, attitude loop at 200 Hz; every output, in order."""
    outs = []
    for k, (nav, ref) in enumerate(inputs):
        cmd = ctrl.force_step(DT_F, nav, ref)
        outs += [cmd.thrust, cmd.euler]
        if k % 2 == 0:
            outs.append(ctrl.attitude_step(DT_A, nav, cmd))
    return outs


def _make(name: str, fast: bool):
    ctrl = make_controller(name, _team())
    ctrl._fast = fast
    if isinstance(ctrl, PaperController):
        ctrl.attitude.fast = fast
    return ctrl


def _state_arrays(ctrl) -> dict[str, np.ndarray]:
    if isinstance(ctrl, CascadeController):
        return {"vi": ctrl._vi, "ri": ctrl._ri, "rate_err_prev": ctrl._rate_err_prev}
    att = ctrl.attitude
    out = {
        "tau_cmd": att.tau_cmd,
        "er_prev": att._er_prev,
        "der": att._der,
        "prev_eta": att._prev_eta,
        "prev_omega": att._prev_omega,
        "att_motor": att._motor.y,
        "D_hat": ctrl._D_hat,
    }
    if att.observer is not None:
        out |= {"eso_x": att.observer.x, "eso_y": att.observer._y_prev}
    fo = ctrl.force_observer
    if fo is not None:
        out |= {
            "fo_D": fo.D_hat,
            "fo_f": fo._f_cmd,
            "fo_motor": fo._motor.y,
            "fo_v": fo._v_prev,
            "fo_b": fo._b_prev,
        }
    return out


ROW_SETS = {
    "indices": (ROWS, ROWS),
    "mask": (np.isin(np.arange(N), ROWS), ROWS),
    "all": (np.arange(N), list(range(N))),
}


@pytest.mark.parametrize("fast", [True, False], ids=["kernels", "reference"])
@pytest.mark.parametrize("rows_kind", list(ROW_SETS))
@pytest.mark.parametrize("name", ["paper", "no-observer", "cascade"])
def test_reset_rows_is_a_fresh_reset_for_those_rows_only(
    name: str, rows_kind: str, fast: bool
) -> None:
    rows, reset = ROW_SETS[rows_kind]
    kept = [i for i in range(N) if i not in reset]
    before = _inputs(1, 7)
    nav_r, _ = _inputs(2, 1)[0]
    after = _inputs(3, 6)

    ctrl = _make(name, fast)
    ctrl.reset(before[0][0])
    _fly(ctrl, before)  # integrators, observers, filters and memories now hold state
    untouched = copy.deepcopy(ctrl)
    fresh = _make(name, fast)
    fresh.reset(nav_r)
    arrays = _state_arrays(ctrl)
    assert all(a is not None for a in arrays.values())

    ctrl.reset(nav_r, rows=rows)

    for key, a in _state_arrays(ctrl).items():  # updated in place
        assert a is arrays[key], key
    for estimate in ("force_disturbance", "torque_disturbance"):
        g, f, u = (getattr(c, estimate)() for c in (ctrl, fresh, untouched))
        np.testing.assert_array_equal(g[reset], f[reset])
        np.testing.assert_array_equal(g[kept], u[kept])
    got, want_fresh, want_kept = (_fly(c, after) for c in (ctrl, fresh, untouched))
    differs = False
    for g, f, u in zip(got, want_fresh, want_kept, strict=True):
        np.testing.assert_array_equal(g[reset], f[reset])
        np.testing.assert_array_equal(g[kept], u[kept])
        differs |= not np.array_equal(f[reset], u[reset])
    assert differs  # the reset drones' old state did matter


@pytest.mark.parametrize("name", ["paper", "no-observer", "cascade"])
def test_reset_rows_before_any_step_and_empty_rows(name: str) -> None:
    """Memories still None (nothing flown yet) stay the fresh state; no rows changes nothing."""
    inputs = _inputs(4, 5)
    ctrl, fresh = _make(name, True), _make(name, True)
    ctrl.reset(inputs[0][0])
    fresh.reset(inputs[0][0])
    ctrl.reset(inputs[0][0], rows=ROWS)
    ctrl.reset(inputs[0][0], rows=[])
    for g, f in zip(_fly(ctrl, inputs), _fly(fresh, inputs), strict=True):
        np.testing.assert_array_equal(g, f)


def test_attitude_loop_reset_rows_with_torque() -> None:
    """AttitudeLoop.reset(euler, omega, tau, rows=...): the rows start with ``tau`` acting."""
    inputs = _inputs(5, 8)
    tau0 = np.linspace(-0.1, 0.1, N * 3).reshape(N, 3)
    ctrl, fresh = _make("paper", True), _make("paper", True)
    ctrl.reset(inputs[0][0])
    _fly(ctrl, inputs)
    nav = inputs[-1][0]
    untouched = copy.deepcopy(ctrl.attitude)
    fresh.attitude.reset(nav.euler, nav.omega, tau0)
    ctrl.attitude.reset(nav.euler, nav.omega, tau0, rows=ROWS)
    kept = [i for i in range(N) if i not in ROWS]
    for nav, _ in inputs:
        cmd = AttitudeCommand(thrust=np.full(N, 8.0), euler=nav.euler + 0.05)
        g, f, u = (
            c.step(DT_A, nav.euler, nav.omega, cmd.euler)
            for c in (ctrl.attitude, fresh.attitude, untouched)
        )
        np.testing.assert_array_equal(g[ROWS], f[ROWS])
        np.testing.assert_array_equal(g[kept], u[kept])


def test_row_index() -> None:
    np.testing.assert_array_equal(row_index([1, -2], N), [1, 4])
    np.testing.assert_array_equal(row_index(np.isin(np.arange(N), ROWS), N), ROWS)
    assert row_index([], N).size == 0
    with pytest.raises(ValueError):
        row_index(np.ones(N - 1, dtype=bool), N)
    with pytest.raises(IndexError):
        row_index([N], N)
