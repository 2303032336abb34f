"""A small rigid-body simulator for the controller tests (not the project's physics world).

Point mass + rigid-body attitude (J ω̇ + ω × J ω = τ, eq. 28, quaternions) + first-order motor
lag on thrust and torques, external force/torque callbacks. Fixed physics step; the force loop
and the attitude loop run every ``force_every`` / ``att_every`` physics steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from groundstation.core import frames
from groundstation.core.control.attitude import cross3
from groundstation.core.control.types import AttitudeCommand, NavState, Reference, TeamController
from groundstation.core.vehicle import TeamParams

Force = Callable[[float], np.ndarray]


@dataclass
class SimResult:
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    euler: np.ndarray
    ref_pos: np.ndarray
    thrust: np.ndarray
    D_hat: np.ndarray
    extra: dict = field(default_factory=dict)


def simulate(
    ctrl: TeamController,
    team: TeamParams,
    ref: Callable[[float], Reference],
    duration: float,
    pos0: np.ndarray | None = None,
    force: Force | None = None,
    torque: Force | None = None,
    dt: float = 1.25e-3,
    force_every: int = 2,
    att_every: int = 4,
    motor_lag: bool = True,
) -> SimResult:
    n = team.n
    m = team.mass[:, None]
    J = team.inertia
    g = frames.GRAVITY
    pos = np.zeros((n, 3)) if pos0 is None else np.array(pos0, dtype=float)
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    w = np.zeros((n, 3))
    f_act = team.mass * g
    tau_act = np.zeros((n, 3))
    a_m = np.exp(-dt / team.motor_tau) if motor_lag else np.zeros(n)
    cmd = AttitudeCommand(thrust=f_act.copy(), euler=np.zeros((n, 3)))
    tau_cmd = np.zeros((n, 3))
    steps = round(duration / dt)
    rec = max(1, force_every)
    ts, P, V, E, RP, F, D = [], [], [], [], [], [], []
    nav = NavState(pos.copy(), vel.copy(), acc.copy(), np.zeros((n, 3)), w.copy())
    ctrl.reset(nav)
    for k in range(steps):
        t = k * dt
        R = frames.quat_to_rot(q)
        eta = frames.rot_to_euler(R)
        nav = NavState(pos.copy(), vel.copy(), acc.copy(), eta, w.copy())
        r = ref(t)
        if k % force_every == 0:
            cmd = ctrl.force_step(dt * force_every, nav, r)
        if k % att_every == 0:
            tau_cmd = ctrl.attitude_step(dt * att_every, nav, cmd)
        if k % rec == 0:
            ts.append(t)
            P.append(pos.copy())
            V.append(vel.copy())
            E.append(eta)
            RP.append(r.pos.copy())
            F.append(cmd.thrust.copy())
            D.append(ctrl.force_disturbance())
        # Motors (exact first-order lag over the step).
        f_act = cmd.thrust + (f_act - cmd.thrust) * a_m
        tau_act = tau_cmd + (tau_act - tau_cmd) * a_m[:, None]
        F_ext = np.zeros((n, 3)) if force is None else force(t)
        acc = (f_act[:, None] * R[:, :, 2] + F_ext) / m
        acc[:, 2] -= g
        vel = vel + acc * dt
        pos = pos + vel * dt
        T_ext = np.zeros((n, 3)) if torque is None else torque(t)
        wdot = (tau_act + T_ext - cross3(w, J * w)) / J
        w = w + wdot * dt
        q = frames.quat_integrate(q, w, dt)
    return SimResult(
        np.array(ts), np.array(P), np.array(V), np.array(E), np.array(RP), np.array(F), np.array(D)
    )


def hold(p: np.ndarray, yaw: float = 0.0) -> Callable[[float], Reference]:
    p = np.atleast_2d(np.asarray(p, dtype=float))
    r = Reference.hold(p, np.full(p.shape[0], yaw))
    return lambda t: r
