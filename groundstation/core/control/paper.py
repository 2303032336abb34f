"""The paper's two-rate controller: backstepping force loop with force observer (eqs. 12, 22,
25, 27) and thrust-direction loop with torque ESO (eqs. 35, 36, 38). In each loop the
controller acts first, then the observer takes the command just issued (section V.A).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from groundstation.core.control import kernels
from groundstation.core.control.attitude import _NO_TRIG, _NONE1, _NONE2, AttitudeLoop
from groundstation.core.control.force import ForceObserver, force_control
from groundstation.core.control.gains import PaperGains
from groundstation.core.control.thrust_direction import thrust_direction
from groundstation.core.control.types import (
    Array,
    AttitudeCommand,
    NavState,
    Reference,
    row_index,
)
from groundstation.core.frames import GRAVITY, euler_to_rot
from groundstation.core.vehicle import TeamParams


class PaperController:
    """Implements :class:`~groundstation.core.control.types.TeamController` for n drones.

    Force loop (``force_step``, 400 Hz): D̂ ← observer over the last interval; μ = μ0 − D̂
    (eqs. 22, 12); (f_d, η_d) from eq. (27) with clamps; the observer records f_d.
    Attitude loop (``attitude_step``, 200 Hz): ESO over the last interval with the clamped torque
    that acted; τ from eqs. (36), (35) (or the exact Euler map, see ``PaperGains.torque_map``).

    ``use_force_observer=False`` replaces D̂ by the own-weight feed-forward −m g e3;
    ``use_torque_observer=False`` sets D̂_η = 0 (used by the no-observer baseline).

    Speed: both loops run compiled kernels (:mod:`groundstation.core.control.kernels`) that
    update the observers' state arrays in place; ``_fast = False`` (and ``attitude.fast = False``)
    selects the numpy reference implementations, which compute the same to rounding. Every
    returned array is fresh: the caller may keep it.
    """

    name = "paper"
    _fast: bool = True

    def __init__(
        self,
        team: TeamParams,
        gains: PaperGains | None = None,
        *,
        use_force_observer: bool = True,
        use_torque_observer: bool = True,
    ) -> None:
        self.team = team
        self.gains = gains = gains or PaperGains()
        self.force_rate_hz = gains.force_rate_hz
        self.attitude_rate_hz = gains.attitude_rate_hz
        n = team.n
        self._mass = np.asarray(team.mass, dtype=float)
        self._k1 = np.asarray(gains.k1, dtype=float)
        self._k2 = np.asarray(gains.k2, dtype=float)
        self._tilt = np.deg2rad(gains.tilt_max_deg)
        motor_tau = team.motor_tau if gains.motor_model else None
        self.force_observer = (
            ForceObserver(
                self._mass,
                gains.W3,
                mode=gains.force_observer_form,  # type: ignore[arg-type]
                motor_tau=motor_tau,
            )
            if use_force_observer
            else None
        )
        self.attitude = AttitudeLoop(
            team.inertia,
            team.tau_max,
            gains.k3,
            gains.k4,
            gains.k5,
            gains.W0 if use_torque_observer else None,
            gains.derivative_cutoff_hz,
            torque_map=gains.torque_map,  # type: ignore[arg-type]
            motor_tau=motor_tau,
        )
        self._weight = np.zeros((n, 3))
        self._weight[:, 2] = -self._mass * GRAVITY
        self._D_hat = self._weight.copy()
        # The force kernel's constants, packed once: gains, masses and limits are fixed at
        # construction (build a new controller to change them).
        fo = self.force_observer
        self._fpack = kernels.pack_paper_force(
            self._mass, self._k1, self._k2, team.f_max,
            None if fo is None else fo._motor.tau, self._tilt,
            None if fo is None else fo.W3, fo is not None and fo.mode == "acceleration",
        )  # fmt: skip
        # the reference yaw's (ψ_d, cos, sin) per drone: a cache of the kernel's, not state
        self._ytrig = np.full((n, 3), np.nan)

    def reset(
        self,
        nav: NavState,
        force_disturbance: Array | None = None,
        thrust: Array | None = None,
        *,
        rows: ArrayLike | None = None,
    ) -> None:
        """Forget all state and start from ``nav``.

        D̂ starts at ``force_disturbance`` (default −m g e3, the own weight: right in flight,
        wrong while the floor carries the drone — reset at take-off, see ForceObserver); the
        motor-lag models start at ``thrust`` (default m g) and zero torque.

        ``rows`` (indices or a boolean (n,) mask): reset only those drones, from the same rows
        of ``nav`` and the (n, ...) arguments, as a fresh reset would; the state arrays are
        updated in place and the other drones' state is untouched.
        """
        b = euler_to_rot(nav.euler)[..., :, 2]
        D0 = self._weight if force_disturbance is None else force_disturbance
        if rows is not None:
            idx = row_index(rows, self.team.n)
            fo = self.force_observer
            if fo is not None:
                fo.reset(nav.vel, b, D0=D0, thrust=thrust, rows=idx)
                self._D_hat[idx] = fo.D_hat[idx]  # (_D_hat may be fo.D_hat itself)
            else:
                self._D_hat[idx] = self._weight[idx]
            self.attitude.reset(nav.euler, nav.omega, rows=idx)
            return
        if self.force_observer is not None:
            self.force_observer.reset(nav.vel, b, D0=D0, thrust=thrust)
            self._D_hat = self.force_observer.D_hat.copy()
        else:
            self._D_hat = self._weight.copy()
        self.attitude.reset(nav.euler, nav.omega)

    def force_step(self, dt: float, nav: NavState, ref: Reference) -> AttitudeCommand:
        if self._fast:
            cmd = self._force_step_fast(dt, nav, ref)
            if cmd is not None:
                return cmd
        return self.force_step_reference(dt, nav, ref)

    def _force_step_fast(self, dt: float, nav: NavState, ref: Reference) -> AttitudeCommand | None:
        """The kernel; None (nothing changed) when an input has an unexpected shape or type."""
        arrays = (nav.pos, nav.vel, nav.acc, nav.euler, ref.pos, ref.vel, ref.acc)
        for a in arrays:
            if type(a) is not np.ndarray or a.ndim != 2:
                return None
        yaw = ref.yaw
        if type(yaw) is not np.ndarray or yaw.ndim != 1:
            return None
        n = self._fpack.shape[0]
        f = np.empty(n)
        eta = np.empty((n, 3))
        obs = self.force_observer
        if obs is not None:
            if not obs._primed:
                obs.reset(nav.vel, euler_to_rot(nav.euler)[..., :, 2])
            ok = kernels.paper_force_step(
                dt, self._fpack, *arrays, yaw, obs._motor.y, obs._f_cmd, obs._v_prev, obs._b_prev,
                obs.D_hat, f, eta, _NO_TRIG, self._ytrig,
            )  # fmt: skip
            if ok:
                self._D_hat = obs.D_hat
        else:
            ok = kernels.paper_force_step(
                dt, self._fpack, *arrays, yaw, _NONE1, _NONE1, _NONE2, _NONE2, self._D_hat, f, eta,
                _NO_TRIG, self._ytrig,
            )  # fmt: skip
        if not ok:
            return None
        return AttitudeCommand(thrust=f, euler=eta)

    def force_step_reference(self, dt: float, nav: NavState, ref: Reference) -> AttitudeCommand:
        """The numpy reference implementation of :meth:`force_step` (same state, same result)."""
        b = euler_to_rot(nav.euler)[..., :, 2]
        if self.force_observer is not None:
            self._D_hat = self.force_observer.update(dt, nav.vel, b, acc=nav.acc).copy()
        mu = force_control(
            self._mass, self._k1, self._k2, nav.pos, nav.vel, ref.pos, ref.vel, ref.acc, self._D_hat
        )
        f_d, eta_d = thrust_direction(mu, ref.yaw, self.team.f_max, self._tilt)
        if self.force_observer is not None:
            self.force_observer.record_thrust(f_d)
        return AttitudeCommand(thrust=f_d, euler=eta_d)

    def attitude_step(self, dt: float, nav: NavState, cmd: AttitudeCommand) -> Array:
        if self._fast:
            return self.attitude.step(dt, nav.euler, nav.omega, cmd.euler)
        return self.attitude.step_reference(dt, nav.euler, nav.omega, cmd.euler)

    def force_disturbance(self) -> Array:
        if self.force_observer is None:
            return np.zeros_like(self._D_hat)
        return self._D_hat.copy()

    def torque_disturbance(self) -> Array:
        return self.attitude.D_hat
