"""Baselines with the same interface as the paper's controller.

- :class:`NoObserverController`: the paper's laws with D̂ replaced by the own-weight feed-forward
  (μ = μ0 + m g e3) and no torque observer. A constant unmodelled force F then leaves a steady
  error F / (m (1 + k1 k2)) on its axis.
- :class:`CascadeController`: a stock-autopilot-like PID cascade. Position P → velocity PID →
  acceleration (+ reference feed-forward + own weight) → thrust and attitude via eq. (27);
  attitude P (on Euler errors, turned into body rates through Ψ) → rate PID → τ = J α + ω × J ω.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from groundstation.core.control import kernels
from groundstation.core.control.attitude import cross3
from groundstation.core.control.gains import CascadeGains, PaperGains
from groundstation.core.control.paper import PaperController
from groundstation.core.control.thrust_direction import thrust_direction
from groundstation.core.control.types import (
    Array,
    AttitudeCommand,
    NavState,
    Reference,
    Rows,
    row_index,
)
from groundstation.core.frames import GRAVITY, euler_rate_matrix, wrap_angle
from groundstation.core.vehicle import TeamParams


class NoObserverController(PaperController):
    """Eqs. (22), (27), (36), (35) without either observer: μ = μ0 + m g e3, D̂_η = 0."""

    name = "no-observer"

    def __init__(self, team: TeamParams, gains: PaperGains | None = None) -> None:
        super().__init__(team, gains, use_force_observer=False, use_torque_observer=False)


class CascadeController:
    """PID cascade (see module docstring); gains in :class:`CascadeGains`.

    The velocity integrator (acceleration units) is clamped to ``vel_i_limit`` and frozen on an
    axis while the thrust or tilt is saturated; the rate integrator (rad/s²) is clamped to
    ±``rate_i_limit``. Velocity D acts on the measured acceleration (no derivative kick).

    Both loops run compiled kernels (:mod:`groundstation.core.control.kernels`) that update the
    integrators in place; ``_fast = False`` selects the numpy reference implementations
    (``force_step_reference``, ``attitude_step_reference``). Returned arrays are fresh.

    The rate D term has no memory after a :meth:`reset` (``_rate_err_prev`` None): its first run
    is D-free. After a per-row reset, ``_rate_err_unset`` lists the rows without memory until
    the next attitude run.
    """

    name = "cascade"
    rate_i_limit = 20.0
    _fast: bool = True

    def __init__(self, team: TeamParams, gains: CascadeGains | None = None) -> None:
        self.team = team
        self.gains = g = gains or CascadeGains()
        self.force_rate_hz = g.force_rate_hz
        self.attitude_rate_hz = g.attitude_rate_hz
        n = team.n
        self._mass = np.asarray(team.mass, dtype=float)
        self._J = np.asarray(team.inertia, dtype=float)
        self._tilt = np.deg2rad(g.tilt_max_deg)
        self._vi = np.zeros((n, 3))
        self._ri = np.zeros((n, 3))
        self._rate_err_prev: Array | None = None
        self._rate_err_unset: Rows | None = None
        self._tables: tuple[Array, Array] = (np.zeros((4, 3)), np.zeros((4, 3)))
        self._tables_of: CascadeGains | None = None

    def reset(self, nav: NavState, *, rows: ArrayLike | None = None) -> None:
        """Zero the integrators and forget the rate-error memory.

        ``rows`` (indices or a boolean (n,) mask): only those drones, as a fresh reset would (their
        next attitude run is D-free); in place, the other drones' state untouched.
        """
        n = self.team.n
        if rows is not None:
            idx = row_index(rows, n)
            self._vi[idx] = 0.0
            self._ri[idx] = 0.0
            if self._rate_err_prev is not None:
                # Unset rows (_rate_err_unset); the value is e_ω at zero attitude error.
                self._rate_err_prev[idx] = -np.asarray(nav.omega, dtype=float)[idx]
                old = self._rate_err_unset
                self._rate_err_unset = np.unique(idx if old is None else np.concatenate([old, idx]))
            return
        self._vi = np.zeros((n, 3))
        self._ri = np.zeros((n, 3))
        self._rate_err_prev = None
        self._rate_err_unset = None

    def _gain_table(self) -> tuple[Array, Array]:
        """(4, 3) gain tables of the two loops for the kernels, rebuilt if ``gains`` changes."""
        g = self.gains
        if self._tables_of is not g:
            force = np.array([g.pos_p, g.vel_p, g.vel_i, g.vel_d], dtype=float)
            att = np.array([g.att_p, g.rate_p, g.rate_i, g.rate_d], dtype=float)
            self._tables = (force, att)
            self._tables_of = g
        return self._tables

    def force_step(self, dt: float, nav: NavState, ref: Reference) -> AttitudeCommand:
        if self._fast:
            arrays = (nav.pos, nav.vel, nav.acc, ref.pos, ref.vel, ref.acc)
            yaw = ref.yaw
            if (
                all(type(a) is np.ndarray and a.ndim == 2 for a in arrays)
                and type(yaw) is np.ndarray
                and yaw.ndim == 1
                and type(self._vi) is np.ndarray
            ):
                n = self._mass.shape[0]
                f = np.empty(n)
                eta = np.empty((n, 3))
                g = self.gains
                ok = kernels.cascade_force_step(
                    dt, self._mass, *arrays, yaw, self.team.f_max, min(self._tilt, np.pi / 2),
                    self._tilt, self._gain_table()[0], float(g.vel_i_limit), self._vi, f, eta,
                )  # fmt: skip
                if ok:
                    return AttitudeCommand(thrust=f, euler=eta)
        return self.force_step_reference(dt, nav, ref)

    def force_step_reference(self, dt: float, nav: NavState, ref: Reference) -> AttitudeCommand:
        """The numpy reference implementation of :meth:`force_step`."""
        g = self.gains
        v_sp = np.asarray(g.pos_p) * (ref.pos - nav.pos) + ref.vel
        ev = v_sp - nav.vel
        acc = (
            np.asarray(g.vel_p) * ev
            + self._vi
            - np.asarray(g.vel_d) * (nav.acc - ref.acc)
            + ref.acc
        )
        mu = self._mass[:, None] * (acc + np.array([0.0, 0.0, GRAVITY]))
        f_d, eta_d = thrust_direction(mu, ref.yaw, self.team.f_max, self._tilt)
        # Anti-windup: integrate only while the command is achievable.
        saturated = (f_d >= self.team.f_max - 1e-9) | (f_d <= 0.0)
        tilt = np.arctan2(np.hypot(mu[:, 0], mu[:, 1]), mu[:, 2])
        saturated = saturated | (tilt > self._tilt)
        if dt > 0.0:
            step = np.where(saturated[:, None], 0.0, np.asarray(g.vel_i) * ev * dt)
            self._vi = np.clip(self._vi + step, -g.vel_i_limit, g.vel_i_limit)
        return AttitudeCommand(thrust=f_d, euler=eta_d)

    def attitude_step(self, dt: float, nav: NavState, cmd: AttitudeCommand) -> Array:
        if self._fast:
            eta, w, eta_d = nav.euler, nav.omega, cmd.euler
            if (
                type(eta) is np.ndarray
                and type(w) is np.ndarray
                and type(eta_d) is np.ndarray
                and eta.ndim == 2
                and w.ndim == 2
                and eta_d.ndim == 2
                and type(self._ri) is np.ndarray
            ):
                prev = self._rate_err_prev
                have_prev = prev is not None
                if not have_prev:
                    prev = np.empty_like(self._ri)
                unset = self._rate_err_unset if have_prev else None
                out = np.empty_like(self._ri)
                gains, limit = self._gain_table()[1], float(self.rate_i_limit)
                args = (dt, eta, w, eta_d, self._J, self.team.tau_max, gains, limit)
                ok = True
                if unset is not None:
                    # Rows without memory: the same kernel without memory, on copies.
                    alt = (self._ri.copy(), np.empty_like(prev), np.empty_like(out))
                    ok = kernels.cascade_attitude_step(*args, alt[0], False, alt[1], alt[2])
                ok = ok and kernels.cascade_attitude_step(*args, self._ri, have_prev, prev, out)
                if ok:
                    if unset is not None:
                        for a, b in zip((self._ri, prev, out), alt, strict=True):
                            a[unset] = b[unset]
                    self._rate_err_prev = prev
                    self._rate_err_unset = None
                    return out
        return self.attitude_step_reference(dt, nav, cmd)

    def attitude_step_reference(self, dt: float, nav: NavState, cmd: AttitudeCommand) -> Array:
        """The numpy reference implementation of :meth:`attitude_step`."""
        g = self.gains
        eta = nav.euler
        e_eta = wrap_angle(cmd.euler - eta)
        rate_sp = np.einsum("nij,nj->ni", euler_rate_matrix(eta), np.asarray(g.att_p) * e_eta)
        e_w = rate_sp - nav.omega
        if self._rate_err_prev is None or dt <= 0.0:
            d = np.zeros_like(e_w)
        else:
            d = (e_w - self._rate_err_prev) / dt
            if self._rate_err_unset is not None:
                d[self._rate_err_unset] = 0.0
        self._rate_err_prev = e_w
        self._rate_err_unset = None
        alpha = np.asarray(g.rate_p) * e_w + self._ri + np.asarray(g.rate_d) * d
        w = nav.omega
        tau = self._J * alpha + cross3(w, self._J * w)
        tau_c = np.clip(tau, -self.team.tau_max, self.team.tau_max)
        if dt > 0.0:
            free = np.abs(tau_c - tau) < 1e-12
            step = np.where(free, np.asarray(g.rate_i) * e_w * dt, 0.0)
            self._ri = np.clip(self._ri + step, -self.rate_i_limit, self.rate_i_limit)
        return tau_c

    def force_disturbance(self) -> Array:
        return np.zeros((self.team.n, 3))

    def torque_disturbance(self) -> Array:
        return np.zeros((self.team.n, 3))
