"""The compiled fast paths (core/control/kernels.py) against the numpy reference implementations:
random inputs (including saturation, μ pointing down, yaw wrap, variable and zero dt), per-drone
gains, and closed-loop runs on the test simulator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from groundstation.core import frames
from groundstation.core.control import (
    CascadeController,
    NoObserverController,
    PaperController,
    PaperGains,
    thrust_direction,
)
from groundstation.core.control.attitude import AttitudeLoop
from groundstation.core.control.kernels import _thrust_direction
from groundstation.core.control.types import AttitudeCommand, NavState, Reference
from groundstation.core.vehicle import paper_team

from .sim import hold, simulate

TOL = dict(rtol=1e-10, atol=1e-10)


def _reference(ctrl):
    ctrl._fast = False
    return ctrl


def _nav(rng: np.random.Generator, n: int, big: bool) -> NavState:
    s = 3.0 if big else 0.05
    return NavState(
        pos=np.array([0.0, 0.0, 1.5]) + rng.normal(0.0, s, (n, 3)),
        vel=rng.normal(0.0, s, (n, 3)),
        acc=rng.normal(0.0, 2 * s, (n, 3)),
        euler=rng.uniform(-1.0, 1.0, (n, 3)) * np.array([0.6, 0.6, np.pi]) * (1.0 if big else 0.1),
        omega=rng.normal(0.0, 10 * s, (n, 3)),
    )


def _ref(rng: np.random.Generator, n: int) -> Reference:
    return Reference(
        pos=np.array([0.0, 0.0, 1.5]) + rng.normal(0.0, 0.5, (n, 3)),
        vel=rng.normal(0.0, 0.5, (n, 3)),
        acc=rng.normal(0.0, 3.0, (n, 3)),
        yaw=rng.uniform(-4.0, 4.0, n),
    )


def _no_fallback(*args, **kwargs):
    raise AssertionError("the fast path fell back to the reference")


def _compare_run(fast, ref_ctrl, n: int, steps: int, seed: int) -> None:
    # The fast controller must never take its reference path here.
    fast.force_step_reference = _no_fallback
    if hasattr(fast, "attitude"):
        fast.attitude.step_reference = _no_fallback
    else:
        fast.attitude_step_reference = _no_fallback
    rng = np.random.default_rng(seed)
    nav0 = _nav(rng, n, False)
    fast.reset(nav0)
    ref_ctrl.reset(nav0)
    for k in range(steps):
        big = k % 7 == 3
        nav = _nav(rng, n, big)
        r = _ref(rng, n)
        dt = 0.0 if k == 0 else float(rng.choice([2.5e-3, 2.5e-3, 5e-3, 1e-3]))
        c1 = fast.force_step(dt, nav, r)
        c2 = ref_ctrl.force_step(dt, nav, r)
        np.testing.assert_allclose(c1.thrust, c2.thrust, **TOL)
        np.testing.assert_allclose(c1.euler, c2.euler, **TOL)
        np.testing.assert_allclose(fast.force_disturbance(), ref_ctrl.force_disturbance(), **TOL)
        if k % 2 == 0:
            dta = 0.0 if k == 0 else 2 * dt
            # Also a command from elsewhere (yaw errors beyond ±π, large tilts).
            cmd = c1 if k % 4 else AttitudeCommand(c1.thrust, rng.uniform(-4, 4, (n, 3)))
            t1 = fast.attitude_step(dta, nav, cmd)
            t2 = ref_ctrl.attitude_step(dta, nav, cmd)
            np.testing.assert_allclose(t1, t2, **TOL)
            np.testing.assert_allclose(
                fast.torque_disturbance(), ref_ctrl.torque_disturbance(), **TOL
            )


@pytest.mark.parametrize(
    "gains",
    [
        {},
        {"torque_map": "paper"},
        {"force_observer_form": "acceleration", "motor_model": False},
        {"tilt_max_deg": 100.0},
    ],
)
def test_paper_fast_matches_reference(gains: dict) -> None:
    team = paper_team(4)
    g = dataclasses.replace(PaperGains(), **gains)
    _compare_run(PaperController(team, g), _reference(PaperController(team, g)), 4, 120, 1)


def test_no_observer_and_cascade_fast_match_reference() -> None:
    team = paper_team(3)
    _compare_run(NoObserverController(team), _reference(NoObserverController(team)), 3, 120, 2)
    _compare_run(CascadeController(team), _reference(CascadeController(team)), 3, 120, 3)


def test_thrust_direction_scalar_kernel() -> None:
    rng = np.random.default_rng(4)
    mu = rng.normal(0.0, 10.0, (400, 3))
    mu[:40, :2] = 0.0  # vertical, up or down
    mu[40:60, 2] = 0.0  # horizontal
    mu[60:70] = 0.0
    mu[70:80, 2] = np.abs(mu[70:80, 2]) + 40.0  # beyond f_max
    yaw = rng.uniform(-4.0, 4.0, 400)
    for tilt in (np.deg2rad(35.0), np.pi / 2):
        # just inside and just outside the tilt limit (the kernel tests it by a cosine)
        ang = tilt * np.where(np.arange(20) % 2 == 0, 1.0 - 1e-7, 1.0 + 1e-7)
        az = rng.uniform(-np.pi, np.pi, 20)
        mu[80:100] = 12.0 * np.column_stack(
            [np.sin(ang) * np.cos(az), np.sin(ang) * np.sin(az), np.cos(ang)]
        )
        f, eta = thrust_direction(mu, yaw, 20.0, tilt)
        limit = min(tilt, np.pi / 2)
        for i in range(len(mu)):
            fi, phi, theta = _thrust_direction(
                *mu[i], np.cos(yaw[i]), np.sin(yaw[i]), 20.0, limit, np.cos(limit)
            )
            np.testing.assert_allclose([fi, phi, theta], [f[i], *eta[i, :2]], **TOL)


def test_attitude_loop_per_drone_gains_and_fresh_outputs() -> None:
    n = 3
    team = paper_team(n)
    rng = np.random.default_rng(5)
    loops = [
        AttitudeLoop(
            team.inertia,
            team.tau_max,
            (40, 40, 20),
            (10, 10, 5),
            (0.02, 0.02, 0),
            50.0,
            30.0,
            motor_tau=team.motor_tau,
        )
        for _ in range(2)
    ]
    loops[1].fast = False
    eta0 = rng.normal(0.0, 0.1, (n, 3))
    outs = []
    for loop in loops:
        loop.reset(eta0, np.zeros((n, 3)))
        loop.k3 = np.array([[40.0, 40.0, 20.0], [30.0, 35.0, 10.0], [20.0, 20.0, 20.0]])
        loop.k4 = np.array([[8.0, 9.0, 4.0]])
    taus = [[], []]
    for k in range(30):
        eta = rng.normal(0.0, 0.2, (n, 3))
        w = rng.normal(0.0, 1.0, (n, 3))
        eta_d = rng.normal(0.0, 0.3, (n, 3))
        for j, loop in enumerate(loops):
            taus[j].append(loop.step(5e-3 if k else 0.0, eta, w, eta_d))
        np.testing.assert_allclose(taus[0][-1], taus[1][-1], **TOL)
        np.testing.assert_allclose(loops[0].D_hat, loops[1].D_hat, **TOL)
        np.testing.assert_allclose(loops[0].tau_cmd, loops[1].tau_cmd, **TOL)
    outs = np.array(taus[0])
    assert len({id(t) for t in taus[0]}) == len(taus[0])  # fresh arrays...
    assert np.abs(np.diff(outs, axis=0)).min(axis=(1, 2)).max() > 0  # ...not overwritten
    # A 1-D input falls back to the reference (which broadcasts) instead of failing.
    t1 = loops[0].step(5e-3, eta, w, eta_d[0])
    t2 = loops[1].step(5e-3, eta, w, eta_d[0])
    np.testing.assert_allclose(t1, t2, **TOL)


@pytest.mark.parametrize("name", ["paper", "cascade"])
def test_closed_loop_fast_matches_reference(name: str) -> None:
    team = paper_team(3)
    p0 = np.array([[0.0, 0.0, 1.5], [1.0, 0.6, 1.5], [1.0, -0.6, 1.5]])
    f_ext = np.array([[0.0, 0.0, -1.0], [0.6, 0.0, -0.8], [0.0, -0.5, 0.4]])
    target = hold(p0 + np.array([0.3, -0.2, 0.4]), yaw=0.5)
    runs = []
    for fast in (True, False):
        ctrl = PaperController(team) if name == "paper" else CascadeController(team)
        ctrl._fast = fast
        runs.append(simulate(ctrl, team, target, 1.5, p0, lambda t: f_ext))
    a, b = runs
    np.testing.assert_allclose(a.pos, b.pos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.euler, b.euler, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.thrust, b.thrust, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.D_hat, b.D_hat, rtol=0, atol=1e-8)
    assert np.abs(a.pos[-1] - (p0 + np.array([0.3, -0.2, 0.4]))).max() < 0.05  # it flew there
    assert np.isfinite(a.thrust).all() and a.thrust.max() <= team.f_max[0] + 1e-12


def test_frames_fast_variants_match_numpy() -> None:
    rng = np.random.default_rng(6)
    eta = rng.uniform(-1.5, 1.5, (50, 3)) * np.array([2.0, 1.0, 2.0])
    w = rng.normal(0.0, 2.0, (50, 3))
    q = frames.euler_to_quat(eta)
    q_strided = np.concatenate([rng.normal(size=(50, 2)), q], axis=1)[:, 2:]  # not contiguous
    np.testing.assert_allclose(frames.quat_to_rot_fast(q), frames.quat_to_rot(q), **TOL)
    np.testing.assert_allclose(frames.quat_to_euler_fast(q), frames.quat_to_euler(q), **TOL)
    np.testing.assert_allclose(frames.quat_to_euler_fast(q_strided), frames.quat_to_euler(q), **TOL)
    np.testing.assert_allclose(frames.euler_to_rot_fast(eta), frames.euler_to_rot(eta), **TOL)
    np.testing.assert_allclose(
        frames.body_rates_to_euler_rates_fast(eta, w),
        frames.body_rates_to_euler_rates(eta, w),
        **TOL,
    )
    # Other shapes: the numpy version.
    np.testing.assert_allclose(frames.quat_to_euler_fast(q[0]), frames.quat_to_euler(q[0]), **TOL)
    np.testing.assert_allclose(frames.euler_to_rot_fast(eta[0]), frames.euler_to_rot(eta[0]), **TOL)
