"""The fast-time loop's "flight computer": sensors, estimator and both control loops of a tick in
one compiled call.

:func:`groundstation.evaluate.runner.run_mission` with ``RunConfig(fast=True)`` (the default) runs
its event loop through :class:`FlightComputer`; ``fast=False`` runs the readable modular path
(``TeamNavigation.update`` → ``controller.force_step`` → ``controller.attitude_step`` →
``World.step``). Both compute the same thing with the same kernels: :func:`_tick` calls the
modules' own compiled kernels (``_imu_ahrs_kernel``, ``_predict_kernel``, ``paper_force_step``,
``attitude_step``, ``cascade_force_step``, ``cascade_attitude_step``) on the modules' own state
arrays, in the order of the modular path, so the results are equal to rounding
(tests/evaluate/test_fastloop.py). What it saves is the Python around them: the wrappers, the
NavState / AttitudeCommand copies and one dispatch per kernel.

The mocap sampling stays the module's own ``Mocap.update`` (queue, latency, dropouts), called
before the tick's kernel (it reads only the world's truth and its own generator, so the order
changes nothing); a delivered sample is fused inside :func:`_tick` after the prediction, as
``NavEstimator.update`` does (:func:`groundstation.core.estimation._update_mocap_kernel`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, prange

from groundstation.core import noise
from groundstation.core.control import kernels as CK  # noqa: N812
from groundstation.core.control.baselines import CascadeController
from groundstation.core.control.paper import PaperController
from groundstation.core.control.types import NavState
from groundstation.core.estimation import _predict_kernel, _update_mocap_kernel
from groundstation.core.noise import fill_normals
from groundstation.core.physics import _kernel as PK  # noqa: N812
from groundstation.core.physics.sensors import _imu_ahrs_kernel
from groundstation.evaluate.estimator import TeamNavigation, _imu_predict

CTL_PAPER, CTL_CASCADE = 0, 1


# Rows of the flat constants-and-buffers array K (see FlightComputer._pack): 1-D or 2-D blocks.
(K_SC, K_FP, K_PA, K_K3, K_K4, K_K5, K_CMASS, K_CFMAX, K_CGF, K_CGA, K_CJ, K_CTMAX, K_CSC,
 K_NPOS, K_NVEL, K_OUTF, K_OUTETA, K_OUTTAU, K_PREV) = range(19)  # fmt: skip


@njit(cache=True, inline="always")
def _k1(K, KL, i):
    o = KL[i, 0]
    return K[o : o + KL[i, 1]]


@njit(cache=True, inline="always")
def _k2(K, KL, i):
    o = KL[i, 0]
    return K[o : o + KL[i, 1] * KL[i, 2]].reshape((KL[i, 1], KL[i, 2]))


@njit(cache=True, inline="always")
def _rows(a, N, d0, d1):
    """Rows d0:d1 of a per-drone (N, ...) array; a shared (1, ...) or empty array as it is."""
    return a[d0:d1] if a.shape[0] == N and N > 1 else a[0 : a.shape[0]]


@njit(cache=True, nogil=True)
def _fs(
    d0, d1, do_predict, do_mocap, mz, myaw, mvalid, mt, do_force, do_att, armed, r, sq, pdt, head,
    t_new, rp, rv, ra, tp, tv, ta, fdt, adt, E, have_prev, steps,
    # static from here on (the modules' state arrays; constants and own buffers in K)
    ctl, K, KL, gb, ab, off, x, P, yaw, acc, euler, omega, bt, bx, bP, byaw, ryaw,
    motor_y, f_cmd, v_prev, b_prev, D_hat, cutoff, exact, observer, obs_x, obs_y, amotor_y,
    tau_cmd, der, prev_eta, prev_omega, trig, vi, ri, F, IB, C, L, gst, zkn, zwn, zfn, etrig, ytrig,
):  # fmt: skip
    """The flight software of drones d0:d1 for one loop tick (see :func:`_tick`): every
    per-drone array is sliced to those rows, so disjoint row ranges may run in parallel. (The
    estimator's prediction also stores the tick's time in the shared ring-buffer slot: every
    range writes the same value.) Returns False when a kernel rejected its inputs."""
    # views: the world's state and commands (its flat buffers), the K blocks
    N = PK._v2(F, L, PK.L_X).shape[0]
    X = PK._v2(F, L, PK.L_X)[d0:d1]
    sc = _k1(K, KL, K_SC)
    npos = _k2(K, KL, K_NPOS)[d0:d1]
    nvel = _k2(K, KL, K_NVEL)[d0:d1]
    FP = _rows(_k2(K, KL, K_FP), N, d0, d1)
    PA = _rows(_k2(K, KL, K_PA), N, d0, d1)
    k3 = _rows(_k2(K, KL, K_K3), N, d0, d1)
    k4 = _rows(_k2(K, KL, K_K4), N, d0, d1)
    k5 = _rows(_k2(K, KL, K_K5), N, d0, d1)
    er_prev = rerr = _k2(K, KL, K_PREV)[d0:d1]
    cmass = _rows(_k1(K, KL, K_CMASS), N, d0, d1)
    cfmax = _rows(_k1(K, KL, K_CFMAX), N, d0, d1)
    cgf = _k2(K, KL, K_CGF)
    cga = _k2(K, KL, K_CGA)
    cJ = _rows(_k2(K, KL, K_CJ), N, d0, d1)
    ctmax = _rows(_k2(K, KL, K_CTMAX), N, d0, d1)
    csc = _k1(K, KL, K_CSC)
    out_f = _k1(K, KL, K_OUTF)[d0:d1]
    out_eta = _k2(K, KL, K_OUTETA)[d0:d1]
    out_tau = _k2(K, KL, K_OUTTAU)[d0:d1]
    n = d1 - d0
    # this range's rows of the per-drone inputs and states (empty arrays stay empty)
    if do_predict:  # this range's IMU/AHRS deviates, from each drone's own stream
        fill_normals(gst, r, d0, d1, 15, zkn, zwn, zfn)
    r = r[15 * d0 : 15 * d1]
    if tp.shape[0] > 0:  # a batched world's references: the team's, tiled (drone i: row i % n1)
        n1 = tp.shape[0]
        for i in range(d0, d1):
            j = i % n1
            for k in range(3):
                rp[i, k] = tp[j, k]
                rv[i, k] = tv[j, k]
                ra[i, k] = ta[j, k]
    rp, rv, ra, ryaw = rp[d0:d1], rv[d0:d1], ra[d0:d1], ryaw[d0:d1]
    gb, ab, off = gb[d0:d1], ab[d0:d1], off[d0:d1]
    x, P, yaw, acc, euler, omega = (
        x[d0:d1],
        P[d0:d1],
        yaw[d0:d1],
        acc[d0:d1],
        euler[d0:d1],
        omega[d0:d1],
    )
    # (the ring buffer bx, bP, byaw stays whole, its rows from d0: a slice of its second axis
    # would be a strided array, which the estimator's kernels index at twice the cost)
    motor_y, f_cmd, v_prev = (
        _rows(motor_y, N, d0, d1),
        _rows(f_cmd, N, d0, d1),
        _rows(v_prev, N, d0, d1),
    )
    b_prev, D_hat = _rows(b_prev, N, d0, d1), D_hat[d0:d1]
    obs_x, obs_y, amotor_y = (
        _rows(obs_x, N, d0, d1),
        _rows(obs_y, N, d0, d1),
        _rows(amotor_y, N, d0, d1),
    )
    tau_cmd, der = _rows(tau_cmd, N, d0, d1), _rows(der, N, d0, d1)
    prev_eta, prev_omega = _rows(prev_eta, N, d0, d1), _rows(prev_omega, N, d0, d1)
    trig, vi, ri = _rows(trig, N, d0, d1), _rows(vi, N, d0, d1), _rows(ri, N, d0, d1)
    etrig, ytrig = etrig[d0:d1], _rows(ytrig, N, d0, d1)
    if do_mocap:
        mz, myaw, mvalid = mz[d0:d1], myaw[d0:d1], mvalid[d0:d1]
    if do_predict:
        gyro = np.empty((n, 3))
        accel = np.empty((n, 3))
        eta = np.empty((n, 3))
        _imu_ahrs_kernel(X, r, sq, sc[0], sc[1], sc[2], sc[3], sc[4], gb, ab, off, gyro, accel, eta)
        _predict_kernel(
            x, P, yaw, eta, gyro, accel, pdt, sc[5], sc[6], acc, euler, bt, bx, bP, byaw, head,
            t_new, etrig, d0,
        )  # fmt: skip
        omega[:] = gyro
    if do_mocap:
        _update_mocap_kernel(
            mz, myaw, mvalid, mt, sc[7], sc[8], sc[9], bt, bx, bP, byaw, head, x, P, yaw, euler, d0
        )
    for i in range(n):
        for k in range(3):
            npos[i, k] = x[i, k, 0]
            nvel[i, k] = x[i, k, 1]
    if do_force:
        if not armed:
            for i in range(n):
                out_f[i] = 0.0
                for k in range(3):
                    out_eta[i, k] = euler[i, k]
        elif ctl == 0:
            ok = CK.paper_force_step(
                fdt, FP, npos, nvel, acc, euler, rp, rv, ra, ryaw, motor_y, f_cmd, v_prev,
                b_prev, D_hat, out_f, out_eta, etrig, ytrig,
            )  # fmt: skip
            if not ok:
                return False
        else:
            ok = CK.cascade_force_step(
                fdt, cmass, npos, nvel, acc, rp, rv, ra, ryaw, cfmax, csc[0], csc[1], cgf,
                csc[2], vi, out_f, out_eta,
            )  # fmt: skip
            if not ok:
                return False
    if do_att:
        if not armed:
            out_tau[:] = 0.0
        elif ctl == 0:
            ok = CK.attitude_step(
                adt, euler, omega, out_eta, PA, k3, k4, k5, cutoff, exact, observer, E, obs_x,
                obs_y, amotor_y, tau_cmd, have_prev, er_prev, der, prev_eta, prev_omega, trig,
                out_tau, etrig,
            )  # fmt: skip
            if not ok:
                return False
        else:
            ok = CK.cascade_attitude_step(
                adt, euler, omega, out_eta, cJ, ctmax, cga, csc[3], ri, have_prev, rerr, out_tau
            )
            if not ok:
                return False
    if steps > 0:
        wcmd = PK._v2(F, L, PK.L_CMD)
        for i in range(n):
            wcmd[d0 + i, 0] = out_f[i]
            for k in range(3):
                wcmd[d0 + i, 1 + k] = out_tau[i, k]
    return True


@njit(cache=True, nogil=True)
def _tick(
    do_predict, do_mocap, mz, myaw, mvalid, mt, do_force, do_att, armed, r, sq, pdt, head, t_new,
    rp, rv, ra, tp, tv, ta, fdt, adt, E, have_prev, steps,
    # static from here on (the modules' state arrays; constants and own buffers in K)
    ctl, K, KL, gb, ab, off, x, P, yaw, acc, euler, omega, bt, bx, bP, byaw, ryaw,
    motor_y, f_cmd, v_prev, b_prev, D_hat, cutoff, exact, observer, obs_x, obs_y, amotor_y,
    tau_cmd, der, prev_eta, prev_omega, trig, vi, ri, F, IB, C, L, gst, zkn, zwn, zfn, etrig, ytrig,
):  # fmt: skip
    """One loop tick: [IMU/AHRS + prediction], [mocap correction], nav read-out, [force loop],
    [attitude loop] (:func:`_fs` on every drone).

    ``sc`` = (gyro noise, accel noise, gyro walk, accel walk, AHRS noise, qa, qb, mocap r², gate,
    yaw gain); the mocap sample (``mz`` positions, ``myaw``, ``mvalid``, taken at ``mt``) is fused
    as NavEstimator.update (:func:`_update_mocap_kernel`); ``csc`` =
    (thrust-direction limit, tilt, vel_i limit, rate_i limit). Disarmed (``armed`` False), the
    force loop commands zero thrust at the estimated attitude and the attitude loop zero torque
    (the runner's behaviour after the plan). Then ``steps`` physics steps with the commands held
    (World.step's kernel on the world's flat buffers F, IB, C, L). The constants and this flight
    computer's own buffers come as blocks of the flat array K (row i of KL = offset, rows, cols;
    cols 0: 1-D), the world's state X and commands from its flat buffers: every argument costs
    the call ~0.15 µs of conversion, the arrays' views nothing. Returns the
    steps done (fewer when the wind's noise block ran out), or −1 when a kernel rejected its
    inputs.
    """
    n = PK._v2(F, L, PK.L_X).shape[0]
    ok = _fs(
        0, n, do_predict, do_mocap, mz, myaw, mvalid, mt, do_force, do_att, armed, r, sq, pdt, head,
        t_new, rp, rv, ra, tp, tv, ta, fdt, adt, E, have_prev, steps, ctl, K, KL, gb, ab, off, x, P,
        yaw, acc, euler, omega, bt, bx, bP, byaw, ryaw, motor_y, f_cmd, v_prev, b_prev, D_hat,
        cutoff, exact, observer, obs_x, obs_y, amotor_y, tau_cmd, der, prev_eta, prev_omega, trig,
        vi, ri, F, IB, C, L, gst, zkn, zwn, zfn, etrig, ytrig,
    )  # fmt: skip
    if not ok:
        return -1
    if steps <= 0:
        return 0
    return PK.run_packed(F, IB, C, L, steps)


@njit(cache=True, nogil=True, parallel=True)
def _tick_parallel(
    do_predict, do_mocap, mz, myaw, mvalid, mt, do_force, do_att, armed, r, sq, pdt, head, t_new,
    rp, rv, ra, tp, tv, ta, fdt, adt, E, have_prev, steps,
    ctl, K, KL, gb, ab, off, x, P, yaw, acc, euler, omega, bt, bx, bP, byaw, ryaw,
    motor_y, f_cmd, v_prev, b_prev, D_hat, cutoff, exact, observer, obs_x, obs_y, amotor_y,
    tau_cmd, der, prev_eta, prev_omega, trig, vi, ri, F, IB, C, L, gst, zkn, zwn, zfn, etrig, ytrig,
):  # fmt: skip
    """:func:`_tick` with the world's islands (its teams) split into nstate[3] contiguous
    ranges, each range's flight software and physics steps on one of numba's threads, in one
    parallel region: the same result bit for bit as :func:`_tick` whatever the number of
    ranges (the wind's shared part runs before, the events are merged after, as in
    :func:`groundstation.core.physics._kernel.run_steps_parallel`)."""
    X = PK._v2(F, L, PK.L_X)
    isl = PK._v2(IB, L, PK.L_ISL)
    nstate = PK._v1(IB, L, PK.L_NSTATE)
    S = PK._v1(F, L, PK.L_S)
    gust = PK._v2(F, L, PK.L_GUST)
    noise = PK._v2(F, L, PK.L_NOISE)
    gp = PK._v1(F, L, PK.L_GP)
    ev_fc, ev_ic, ev_nc = (
        PK._v2(F, L, PK.L_EV_FC),
        PK._v2(IB, L, PK.L_EV_IC),
        PK._v2(IB, L, PK.L_EV_NC),
    )
    if do_predict:
        bt[head] = t_new  # as every range's prediction will
    period = nstate[2]
    nsteps = 0
    row0 = cnt0 = 0
    bseq = np.zeros((1, 1))
    if steps > 0:
        nsteps, row0, cnt0, bseq = PK._wind_prepass(
            noise, nstate, PK._v1(F, L, PK.L_BU), PK._v2(F, L, PK.L_BP),
            PK._v1(F, L, PK.L_BSPEED), gp, gust.shape[0] * 3, steps,
        )  # fmt: skip
    Cn = isl.shape[0]
    T = max(1, min(nstate[3], Cn))
    fail = np.zeros(T, dtype=np.bool_)
    for k in prange(T):
        c0 = k * Cn // T
        c1 = (k + 1) * Cn // T
        d0 = isl[c0, 0]
        d1 = isl[c1 - 1, 1]
        if d1 > d0:
            ok = _fs(
                d0, d1, do_predict, do_mocap, mz, myaw, mvalid, mt, do_force, do_att, armed, r, sq,
                pdt, head, t_new, rp, rv, ra, tp, tv, ta, fdt, adt, E, have_prev, steps, ctl, K, KL,
                gb, ab, off, x, P, yaw, acc, euler, omega, bt, bx, bP, byaw, ryaw, motor_y, f_cmd,
                v_prev, b_prev, D_hat, cutoff, exact, observer, obs_x, obs_y, amotor_y, tau_cmd,
                der, prev_eta, prev_omega, trig, vi, ri, F, IB, C, L, gst, zkn, zwn, zfn, etrig,
                ytrig,
            )  # fmt: skip
            fail[k] = not ok
        if nsteps > 0 and not fail[k]:
            PK._island_steps(
                X, PK._v2(F, L, PK.L_P), PK._v1(IB, L, PK.L_POF), PK._v2(F, L, PK.L_Y),
                PK._v2(F, L, PK.L_Q), PK._v2(F, L, PK.L_CMD), S, PK._v2(F, L, PK.L_BOX_LO),
                PK._v2(F, L, PK.L_BOX_HI), PK._v1(F, L, PK.L_WC), gust, PK._v2(F, L, PK.L_B),
                bseq, gp, noise, row0, cnt0, period, PK._v2(IB, L, PK.L_PAIRS),
                PK._v1(F, L, PK.L_TENSION), PK._v1(C, L, PK.L_TAUT),
                PK._v1(F, L, PK.L_SLACK_SINCE), PK._v2(F, L, PK.L_DFORCE),
                PK._v2(F, L, PK.L_WIND_OUT), PK._v2(C, L, PK.L_COLL), PK._v1(C, L, PK.L_PAIR_COLL),
                ev_fc, ev_ic, ev_nc, isl, c0, c1, nsteps,
            )  # fmt: skip
    if fail.any():
        return -1
    if steps <= 0:
        return 0
    return PK._finish(
        S, nsteps, isl, ev_fc, ev_ic, ev_nc, PK._v2(F, L, PK.L_EV_F), PK._v2(IB, L, PK.L_EV_I),
        PK._v1(IB, L, PK.L_EV_N),
    )  # fmt: skip


_Z1 = np.zeros(0)
_Z2 = np.zeros((0, 3))
_Z3 = np.zeros((0, 3, 2))
_ZE = np.zeros((2, 5))
_ZG = np.zeros((1, 3))
_ZB = np.zeros(0, dtype=np.bool_)
_NO_REF = (_Z2, _Z2, _Z2)


def supports(controller: Any, nav_src: TeamNavigation) -> bool:
    """Whether :class:`FlightComputer` can fly this controller and navigation source."""
    if nav_src.perfect or not nav_src.fused:
        return False
    if type(controller) is CascadeController:
        return controller._fast
    if isinstance(controller, PaperController):
        att = controller.attitude
        fo = controller.force_observer
        gains_ok = all(np.asarray(k).ndim in (1, 2) for k in (att.k3, att.k4, att.k5))
        return controller._fast and att.fast and gains_ok and (fo is None or fo._primed)
    return False


class FlightComputer:
    """Every drone's flight software (sensors → estimator → force loop → attitude loop) for the
    fast-time loop, on the state arrays of ``nav_src`` and ``controller`` (which stay the state of
    record: after any tick they hold what the modular path would hold).

    ``tick(t, do_force, fdt, do_att, adt, armed, ref)`` runs one loop tick at runner time ``t``;
    the commands are then in ``thrust`` (n,), ``euler_cmd`` (n, 3), ``torque`` (n, 3), the
    estimate in ``nav`` (a NavState of buffers, overwritten every tick).
    """

    def __init__(self, controller: Any, nav_src: TeamNavigation) -> None:
        if not supports(controller, nav_src):
            raise ValueError("FlightComputer: unsupported controller or navigation source")
        self.controller, self.nav_src = controller, nav_src
        w = nav_src.world
        su, est = nav_src.sensors, nav_src._estimator
        n = w.n
        ic, ac, c = su.imu.config, su.ahrs.config, est.config
        self._sc = np.array(
            [ic.gyro_noise, ic.accel_noise, ic.gyro_bias_walk, ic.accel_bias_walk, ac.noise,
             c.accel_noise**2, c.bias_walk**2, c.pos_noise**2, c.gate_sigma, c.yaw_gain]
        )  # fmt: skip
        self._nbuf = c.buffer
        self.thrust = np.zeros(n)
        self.euler_cmd = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self._npos = np.zeros((n, 3))
        self._nvel = np.zeros((n, 3))
        self.nav = NavState(
            pos=self._npos, vel=self._nvel, acc=est.acc, euler=est.euler, omega=est.omega
        )
        self._gyro, self._accel, self._eta = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        self._have_prev = False
        self._prev_buf = np.zeros((n, 3))
        self._att: Any = None
        if type(controller) is CascadeController:
            self._ctl = CTL_CASCADE
            g = controller.gains
            tf, ta = controller._gain_table()
            self._cas = (
                controller._mass, controller.team.f_max, tf, controller._vi, ta, controller._ri,
                self._prev_buf, controller._J, controller.team.tau_max,
                np.array([min(controller._tilt, np.pi / 2), controller._tilt,
                          float(g.vel_i_limit), float(controller.rate_i_limit)]),
            )  # fmt: skip
            self._have_prev = controller._rate_err_prev is not None
            if self._have_prev:
                self._prev_buf[:] = controller._rate_err_prev
            self._paper = (0.0, np.zeros((1, CK.PF_COLS)))
            self._fo = (_Z1, _Z1, _Z2, _Z2, _Z2)
            self._patt = (np.zeros((n, 7)), _ZG, _ZG, _ZG, 0.0, False, False)
            self._pst = (_Z3, _Z2, _Z2, _Z2)
            self._pst2 = (self._prev_buf, _Z2, _Z2, _Z2, np.zeros((n, 7)))
        else:
            self._ctl = CTL_PAPER
            fo = controller.force_observer
            att = controller.attitude
            self._att = att
            if fo is not None:
                self._fo = (fo._motor.y, fo._f_cmd, fo._v_prev, fo._b_prev, fo.D_hat)
                controller._D_hat = fo.D_hat  # as _force_step_fast leaves it
            else:
                self._fo = (_Z1, _Z1, _Z2, _Z2, controller._D_hat)
            PA = CK.pack_attitude(att.inertia, att.tau_max, att._motor.tau)
            ks = tuple(np.atleast_2d(np.asarray(k, dtype=float)) for k in (att.k3, att.k4, att.k5))
            obs = att.observer
            self._patt = (PA, *ks, att.cutoff_hz, att.torque_map == "exact", obs is not None)
            self._have_prev = att._er_prev is not None
            if self._have_prev:
                self._prev_buf[:] = att._er_prev
            trig = att._trig[0]
            if trig.shape[0] != n:
                trig = np.full((n, 7), np.nan)
                att._trig = (trig,)
            self._pst = ((obs.x, obs._y_prev) if obs is not None else (_Z3, _Z2)) + (
                att._motor.y,
                att.tau_cmd,
            )
            self._pst2 = (self._prev_buf, att._der, att._prev_eta, att._prev_omega, trig)
            self._cas = (_Z1, _Z1, np.zeros((4, 3)), _Z2, np.zeros((4, 3)), _Z2, _Z2, _Z2, _Z2,
                         np.zeros(4))  # fmt: skip
        self._E_last: tuple = (None, None)
        c = self.controller
        PA, k3, k4, k5, cutoff, exact, observer = self._patt
        obs_x, obs_y, amotor_y, tau_cmd = self._pst
        _, der, prev_eta, prev_omega, trig = self._pst2
        cmass, cfmax, cgf, vi, cga, ri, _, cJ, ctmax, csc = self._cas
        FP = c._fpack if self._ctl == CTL_PAPER else self._paper[1]
        self._pack(
            self._sc, FP, PA, k3, k4, k5, cmass, cfmax, cgf, cga, cJ, ctmax, csc, self._npos,
            self._nvel, self.thrust, self.euler_cmd, self.torque, self._prev_buf,
        )  # fmt: skip
        self._static = (
            self._ctl, self._K, self._KL, su.imu.gyro_bias, su.imu.accel_bias, su.ahrs.offset,
            est.x, est.P, est.yaw, est.acc, est.euler, est.omega, est._bt, est._bx, est._bP,
            est._byaw, None, *self._fo, cutoff, exact, observer, obs_x, obs_y, amotor_y,
            tau_cmd, der, prev_eta, prev_omega, trig, vi, ri, w._F, w._I, w._C, w._L,
            su.noise_state, noise.KN, noise.WN, noise.FN, est.trig,
            controller._ytrig if self._ctl == CTL_PAPER else _Z2,
        )  # fmt: skip
        self._yaw_slot = 16
        # a world that steps its teams in parallel runs their flight software in parallel too
        self._kernel = _tick_parallel if w.parallel else _tick

    def _pack(self, *arrays: np.ndarray) -> None:
        """Copy the K_* blocks (constants and this object's own buffers) into one flat array K
        and rebind the buffers (``thrust``, ``euler_cmd``, ``torque``, the nav read-out, the
        previous-error buffer) as views of it."""
        sizes = [int(np.asarray(a).size) for a in arrays]
        K = np.zeros(max(1, sum(sizes)))
        KL = np.zeros((len(arrays), 3), dtype=np.int64)
        views = []
        off = 0
        for i, a in enumerate(arrays):
            a = np.asarray(a, dtype=float)
            rows = a.shape[0]
            cols = a.shape[1] if a.ndim == 2 else 0
            v = K[off : off + a.size].reshape(a.shape)
            v[...] = a
            KL[i] = (off, rows, cols)
            views.append(v)
            off += a.size
        self._K, self._KL = K, KL
        self._npos, self._nvel = views[K_NPOS], views[K_NVEL]
        self.thrust, self.euler_cmd, self.torque = views[K_OUTF], views[K_OUTETA], views[K_OUTTAU]
        self._prev_buf = views[K_PREV]
        est = self.nav_src._estimator
        self.nav = NavState(
            pos=self._npos, vel=self._nvel, acc=est.acc, euler=est.euler, omega=est.omega
        )

    def _standard(self, mc: Any) -> bool:
        """A sample of the kind Mocap produces ((n, 3) float positions, (n,) yaw and validity),
        which :func:`_tick` fuses as NavEstimator.update does."""
        n = self._npos.shape[0]
        z, yz, v = mc.drone_pos, mc.yaw, mc.drone_valid
        return (
            type(z) is np.ndarray
            and z.shape == (n, 3)
            and z.dtype == np.float64
            and z.flags.c_contiguous
            and type(yz) is np.ndarray
            and yz.shape == (n,)
            and yz.dtype == np.float64
            and type(v) is np.ndarray
            and v.shape == (n,)
            and v.dtype == np.bool_
        )

    def _eso(self, adt: float) -> np.ndarray:
        """AttitudeLoop._step_fast's choice of the ESO discretisation for this dt."""
        att = self._att
        obs = None if att is None else att.observer
        if obs is None or adt <= 0.0:
            return _ZE
        last = self._E_last
        if last[0] == adt:
            return last[1]
        E = obs._discrete(float(adt))
        self._E_last = (adt, E)
        return E

    def tick(
        self,
        t: float,
        do_force: bool,
        fdt: float,
        do_att: bool,
        adt: float,
        armed: bool,
        ref: Any,
        steps: int = 0,
        team_ref: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """One loop tick at runner time ``t`` (see the class docstring), then ``steps`` physics
        steps of the world with the new commands held (as ``World.step``).

        ``team_ref``: (pos, vel, acc) (n1, 3) of one team, for a batched world of n / n1 teams:
        the kernel first writes them, tiled, into ``ref.pos``, ``ref.vel``, ``ref.acc`` (each
        thread its own rows), instead of the caller broadcasting them."""
        ns = self.nav_src
        su, est, w = ns.sensors, ns._estimator, ns.world
        X = w._X
        # --- SensorSuite.poll's bookkeeping (as TeamNavigation._update_fused) ---
        ts = float(w._S[PK.S_T])
        last = su._last_t
        dts = w.dt if last is None else ts - last
        su._last_t = ts
        r = su.normals  # filled inside the kernel (or below, for an unusual mocap sample)
        sq = math.sqrt(max(dts, 0.0))
        # --- NavEstimator.predict's bookkeeping ---
        pdt = max(t - est.t, 0.0)
        head = est._head = (est._head + 1) % self._nbuf
        t_new = est.t = est.t + pdt
        mo = su.mocap
        q = mo._queue
        mocap = ts + 1e-9 >= mo._next or (q and q[0].t_delivered <= ts + 1e-9)
        sc = self._sc
        do_predict = True
        mc = None
        if mocap:
            # Mocap.update reads only the world's truth (and its own generator): sampled before
            # the prediction it changes nothing; the sample is fused after it, in the kernel.
            mc = mo.update(ts, X[:, 0:3], X[:, 6:10], w._Y[:, 0:3])
            if mc is not None and not self._standard(mc):
                # an unusual sample: the prediction (fused navigation kernel), then est.update
                r = su.next_normals()
                _imu_predict(
                    X, r, sq, sc[0], sc[1], sc[2], sc[3], sc[4], su.imu.gyro_bias,
                    su.imu.accel_bias, su.ahrs.offset, self._gyro, self._accel, self._eta,
                    est.x, est.P, est.yaw, pdt, sc[5], sc[6], est.acc, est.euler, est.omega,
                    est._bt, est._bx, est._bP, est._byaw, head, t_new, est.trig,
                )  # fmt: skip
                est.update(mc)
                do_predict = False
                mc = None
        if ref.yaw is not self._static[self._yaw_slot]:
            st = list(self._static)
            st[self._yaw_slot] = ref.yaw
            self._static = tuple(st)
        if mc is None:
            mz, myaw, mvalid, mt = _Z2, _Z1, _ZB, 0.0
        else:
            mz, myaw, mvalid, mt = mc.drone_pos, mc.yaw, mc.drone_valid, float(mc.t)
        rc = self._kernel(
            do_predict, mc is not None, mz, myaw, mvalid, mt, do_force, do_att, armed, r, sq, pdt,
            head, t_new, ref.pos, ref.vel, ref.acc, *(team_ref or _NO_REF), fdt, adt,
            self._eso(adt) if do_att else _ZE, self._have_prev, steps,
            *self._static,
        )  # fmt: skip
        if rc < 0:
            raise RuntimeError("FlightComputer: a control kernel rejected its inputs")
        if do_att and armed and not self._have_prev:
            self._have_prev = True
            c = self.controller
            if self._ctl == CTL_CASCADE:
                c._rate_err_prev = self._prev_buf
            else:
                c.attitude._er_prev = self._prev_buf
        if steps > 0:
            if rc < steps:  # the noise block ran out at a wind update: World.step's refill
                w._noise[:] = w._wind.draw_block(w._noise.shape[0])
                w._nstate[0] = 0
                step_world(w, self.thrust, self.torque, steps - rc)
            elif w._ev_n[0] > w._events_read:
                w._collect_events()


def step_world(world: Any, thrust: np.ndarray, torque: np.ndarray, steps: int) -> None:
    """``World.step`` (same kernel, same bookkeeping) without its argument conversions."""
    cmd = world._cmd
    cmd[:, 0] = thrust
    cmd[:, 1:4] = torque
    left = steps
    F, IB, C, L = world._F, world._I, world._C, world._L
    while left > 0:
        left -= world._run(F, IB, C, L, left)
        if left > 0:  # the noise block ran out at a wind update
            world._noise[:] = world._wind.draw_block(world._noise.shape[0])
            world._nstate[0] = 0
    if world._ev_n[0] > world._events_read:
        world._collect_events()


__all__ = ["FlightComputer", "step_world", "supports"]


def warm_up(team: Any) -> None:
    """Compile (or load) the fast loop's kernels on ``team``: every controller, a mocap tick,
    the physics steps and the log writers. The core's own kernels are
    :func:`groundstation.core.warmup.warm_up`'s (the core must not import this shell)."""
    from types import SimpleNamespace

    from groundstation.core.control import make_controller
    from groundstation.core.control.types import Reference
    from groundstation.core.physics.sensors import MocapConfig, SensorConfig
    from groundstation.core.physics.world import World
    from groundstation.evaluate import runner

    n = team.n
    pos = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.full(n, 0.1)])
    sensors = SensorConfig(
        mocap=MocapConfig(rate_hz=120.0, pos_noise=1e-3, att_noise=1e-3, latency=0.0)
    )
    mission = SimpleNamespace(sensors=SimpleNamespace(seed=0), sensor_config=lambda: sensors)
    ref = Reference.hold(pos)
    for name in ("paper", "cascade"):
        world = World(team)
        world.reset(pos[:, :2])
        nav = TeamNavigation(world, mission)
        ctl = make_controller(name, team)
        ctl.reset(nav.update(0.0))
        fc = FlightComputer(ctl, nav)
        for j in range(3):  # the first is a mocap tick (prediction outside), then plain ticks
            dt = 0.0025 if j else 0.0
            fc.tick(0.0025 * j, True, dt, True, dt, True, ref, 2, (ref.pos, ref.vel, ref.acc))
        step_world(world, fc.thrust, fc.torque, 1)
        rec = runner.LogRecorder(2, n, 1, list(range(n)))
        logw = runner._FastLogWriter(runner._LogWriter(rec, world, ctl, n), fc)
        logw.record_fc(logw.record_world(), 0.0, ref)
