"""Thrust-direction (attitude) loop: eq. (36) law, eq. (35) torque, ESO eq. (38).

Per Euler axis j ∈ (φ, θ, ψ) the plant is treated as η̈_j = Γ_j τ_j + D̃_j (eqs. 32–34), with
Γ = (1/I_x, 1/(I_y cφ), 1/(I_z cφ cθ)). The law (36) is

    τ0 = k3 e_r + k5 de_r/dt,   e_r = k4 (η_d − η) − η̇      (yaw error wrapped to (−π, π]),

de_r/dt a first-order-filtered difference. The commanded Euler acceleration is α = τ0 − D̂ and the
torque (35) τ = α / Γ. With a perfect D̂ the closed loop per axis is eq. (40).

Torque map (``torque_map``):

- ``"paper"``: τ_j = (τ0_j − D̂_j)/Γ_j, eq. (35) (eq. (39) prints "/ I_x": a typo). The gyroscopic
  and Euler-coupling terms are left to the observer.
- ``"exact"`` (default): the Euler acceleration α is mapped to body torque by inverting eqs. (7),
  (28): τ = J(Ψ α + Ψ̇ η̇) + ω × J ω. The known coupling is then cancelled instead of estimated;
  at level attitude and zero rates both maps agree (Γ = 1/I).

Observer input (anti-windup): the ESO is fed the Euler acceleration that the torque *actually
commanded after the clamp* produces through the same model — optionally through the motors'
first-order lag (``motor_model``) — so a saturated torque never shows up as a disturbance.

Speed: :meth:`AttitudeLoop.step` runs the compiled kernel
:func:`groundstation.core.control.kernels.attitude_step` (all drones in one call, state updated in
place); :meth:`AttitudeLoop.step_reference` is the readable numpy implementation it is tested
against. The functions of this module are the reference maths.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numba.core.errors import NumbaError
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from groundstation.core.control import kernels
from groundstation.core.control.force import MotorLag
from groundstation.core.control.types import Rows, row_index
from groundstation.core.frames import body_rates_to_euler_rates, euler_rate_matrix, wrap_angle

Array = NDArray[np.float64]

_NONE1 = np.zeros(0)
_NONE2 = np.zeros((0, 3))
_NONE3 = np.zeros((0, 3, 2))
_NONE_E = np.zeros((2, 5))
_NO_TRIG = np.zeros((0, 9))  # no estimator trig cache: the kernels compute their sines, cosines
"""Placeholders for the kernels' unused arguments."""


TorqueMap = Literal["paper", "exact"]


def cross3(a: Array, b: Array) -> Array:
    """a × b over the last axis (np.cross is slow for small stacks)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def gamma(inertia: ArrayLike, euler: ArrayLike) -> Array:
    """Γ of eqs. (32)–(34): (1/I_x, 1/(I_y cφ), 1/(I_z cφ cθ)); (n, 3), (n, 3) → (n, 3)."""
    inertia = np.asarray(inertia, dtype=float)
    eta = np.asarray(euler, dtype=float)
    cphi, cth = np.cos(eta[..., 0]), np.cos(eta[..., 1])
    return np.stack(
        [
            1.0 / inertia[..., 0],
            1.0 / (inertia[..., 1] * cphi),
            1.0 / (inertia[..., 2] * cphi * cth),
        ],
        axis=-1,
    )


def euler_rate_matrix_dot(euler: ArrayLike, euler_rate: ArrayLike) -> Array:
    """Ψ̇(η, η̇) = dΨ/dt of eq. (7); (n, 3), (n, 3) → (n, 3, 3)."""
    eta = np.asarray(euler, dtype=float)
    deta = np.asarray(euler_rate, dtype=float)
    cphi, sphi = np.cos(eta[..., 0]), np.sin(eta[..., 0])
    cth, sth = np.cos(eta[..., 1]), np.sin(eta[..., 1])
    dphi, dth = deta[..., 0], deta[..., 1]
    P = np.zeros((*eta.shape[:-1], 3, 3))
    P[..., 0, 2] = -cth * dth
    P[..., 1, 1] = -sphi * dphi
    P[..., 1, 2] = -sth * sphi * dth + cth * cphi * dphi
    P[..., 2, 1] = -cphi * dphi
    P[..., 2, 2] = -sth * cphi * dth - cth * sphi * dphi
    return P


def euler_accel_to_torque(
    alpha: ArrayLike, euler: ArrayLike, omega: ArrayLike, inertia: ArrayLike
) -> Array:
    """Body torque that produces Euler acceleration α: τ = J(Ψ α + Ψ̇ η̇) + ω × J ω (eqs. 7, 28)."""
    eta = np.asarray(euler, dtype=float)
    w = np.asarray(omega, dtype=float)
    J = np.asarray(inertia, dtype=float)
    deta = body_rates_to_euler_rates(eta, w)
    wdot = np.einsum("...ij,...j->...i", euler_rate_matrix(eta), np.asarray(alpha, dtype=float))
    wdot = wdot + np.einsum("...ij,...j->...i", euler_rate_matrix_dot(eta, deta), deta)
    return J * wdot + cross3(w, J * w)


def torque_to_euler_accel(
    tau: ArrayLike, euler: ArrayLike, omega: ArrayLike, inertia: ArrayLike
) -> Array:
    """Inverse of :func:`euler_accel_to_torque`: η̈ = Ψ⁻¹(J⁻¹(τ − ω × J ω) − Ψ̇ η̇)."""
    eta = np.asarray(euler, dtype=float)
    w = np.asarray(omega, dtype=float)
    J = np.asarray(inertia, dtype=float)
    deta = body_rates_to_euler_rates(eta, w)
    wdot = (np.asarray(tau, dtype=float) - cross3(w, J * w)) / J
    wdot = wdot - np.einsum("...ij,...j->...i", euler_rate_matrix_dot(eta, deta), deta)
    return body_rates_to_euler_rates(eta, wdot)


class TorqueObserver:
    """Extended state observer of eq. (38), per Euler axis, (n, 3) arrays.

    States ζ̂2 (Euler rate) and ζ̂3 = D̂ (rad/s²); output the measured Euler rate η̇; input
    u = Γ τ (the Euler acceleration of the applied torque). W5 = 2 W0, W6 = W0²: both error poles
    at −W0. (ζ̂1, the angle, feeds nothing and is not kept.)

    Discretisation: :meth:`update` integrates the interval that just ended exactly, with u held
    (zero-order hold) and the measured rate linear in between (first-order hold), via the
    matrix exponential of the augmented system (cached per dt). Stable for any dt.
    """

    def __init__(self, W0: float, n: int) -> None:
        if W0 <= 0.0:
            raise ValueError(f"W0 must be positive, got {W0}")
        self.W0 = float(W0)
        self.W5 = 2.0 * self.W0
        self.W6 = self.W0**2
        self.x = np.zeros((n, 3, 2))
        self._y_prev = np.zeros((n, 3))
        self._cache: dict[int, Array] = {}

    @property
    def error_matrix(self) -> Array:
        """A − L C of the (ζ2, ζ3) error dynamics; eigenvalues (−W5 ± √(W5² − 4 W6))/2."""
        return np.array([[-self.W5, 1.0], [-self.W6, 0.0]])

    @property
    def D_hat(self) -> Array:
        return self.x[..., 1]

    def reset(
        self, euler_rate: ArrayLike, D0: ArrayLike | None = None, *, rows: ArrayLike | None = None
    ) -> None:
        """Start at ζ̂2 = ``euler_rate`` (n, 3), D̂ = ``D0`` (default 0).

        ``rows`` (indices or a boolean (n,) mask): only those drones, from the same rows of the
        arguments, in place; the other drones' state is untouched.
        """
        y = np.asarray(euler_rate, dtype=float)
        if rows is not None:
            idx = row_index(rows, self.x.shape[0])
            self.x[idx] = 0.0
            self.x[idx, :, 0] = y[idx]
            if D0 is not None:
                self.x[idx, :, 1] = np.broadcast_to(np.asarray(D0, dtype=float), y.shape)[idx]
            self._y_prev[idx] = y[idx]
            return
        self.x = np.zeros((*y.shape, 2))
        self.x[..., 0] = y
        if D0 is not None:
            self.x[..., 1] = D0
        self._y_prev = y.copy()

    def _discrete(self, dt: float) -> Array:
        # Loop periods repeat (to float noise): key the exact discretisation on dt in ns.
        key = round(dt * 1e9)
        E = self._cache.get(key)
        if E is not None:
            return E
        M = np.zeros((5, 5))
        M[:2, :2] = self.error_matrix
        M[0, 2] = 1.0  # input u
        M[0, 3], M[1, 3] = self.W5, self.W6  # measured rate y
        M[3, 4] = 1.0  # y' = constant slope
        E = expm(M * dt)[:2, :]
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = E
        return E

    def update(self, dt: float, euler_rate: ArrayLike, u: ArrayLike) -> Array:
        """Integrate the last interval (length dt) with input u (n, 3) held; ``euler_rate`` (n, 3)
        the rate measured now. Returns D̂ (n, 3) rad/s²."""
        y1 = np.asarray(euler_rate, dtype=float)
        if dt > 0.0:
            E = self._discrete(float(dt))
            y0 = self._y_prev
            slope = (y1 - y0) / dt
            x0 = self.x
            x1 = (
                np.einsum("ij,...j->...i", E[:, :2], x0)
                + E[:, 2] * np.asarray(u, dtype=float)[..., None]
                + E[:, 3] * y0[..., None]
                + E[:, 4] * slope[..., None]
            )
            self.x = x1
        self._y_prev = y1.copy()
        return self.D_hat


class AttitudeLoop:
    """Eq. (36) law + torque map + clamp + optional ESO, vectorised over n drones.

    ``k3``, ``k4``, ``k5`` (3,) per Euler axis or (n, 3) per drone; ``inertia``, ``tau_max``
    (n, 3); ``motor_tau`` (n,). ``W0`` None disables the observer (D̂ = 0).

    State arrays (``tau_cmd``, the observer's, the motor model's, ...) are updated in place by the
    compiled :meth:`step`; set ``fast = False`` to run :meth:`step_reference` instead.

    The derivative filter has no memory after a :meth:`reset` (``_er_prev`` None): its first run
    only stores e_r. After a per-row reset, ``_er_unset`` lists the rows whose memory is unset
    until the next run (the other rows keep theirs).
    """

    fast: bool = True

    def __init__(
        self,
        inertia: ArrayLike,
        tau_max: ArrayLike,
        k3: ArrayLike,
        k4: ArrayLike,
        k5: ArrayLike,
        W0: float | None,
        derivative_cutoff_hz: float,
        torque_map: TorqueMap = "exact",
        motor_tau: ArrayLike | None = None,
    ) -> None:
        if torque_map not in ("paper", "exact"):
            raise ValueError(f"torque_map must be 'paper' or 'exact', got {torque_map!r}")
        self.inertia = np.asarray(inertia, dtype=float)
        n = self.inertia.shape[0]
        self.tau_max = np.asarray(tau_max, dtype=float)
        self.k3 = np.asarray(k3, dtype=float)
        self.k4 = np.asarray(k4, dtype=float)
        self.k5 = np.asarray(k5, dtype=float)
        self.cutoff_hz = float(derivative_cutoff_hz)
        self.torque_map: TorqueMap = torque_map
        self.observer = TorqueObserver(W0, n) if W0 else None
        self._motor = MotorLag(np.zeros(n) if motor_tau is None else motor_tau, (n, 3))
        self.tau_cmd = np.zeros((n, 3))
        self._er_prev: Array | None = None
        self._der = np.zeros((n, 3))
        self._prev_eta = np.zeros((n, 3))
        self._prev_omega = np.zeros((n, 3))
        self._er_unset: Rows | None = None
        """Rows whose e_r memory is unset while ``_er_prev`` holds the others' (see reset)."""
        # Kernel caches.
        self._packed: tuple = (None, None, None, None)
        self._eso_last: tuple = (None, None, None)
        self._trig: tuple = (np.full((n, 7), np.nan),)

    @property
    def D_hat(self) -> Array:
        if self.observer is None:
            return np.zeros_like(self.tau_cmd)
        return self.observer.D_hat.copy()

    def reset(
        self,
        euler: ArrayLike,
        omega: ArrayLike,
        tau: ArrayLike | None = None,
        *,
        rows: ArrayLike | None = None,
    ) -> None:
        """Forget the loop's state (observer, derivative filter, motor model) and start from the
        attitude ``euler`` and body rates ``omega`` (n, 3), with torque ``tau`` acting (default 0).

        ``rows`` (indices or a boolean (n,) mask): reset only those drones, from the same rows of
        the arguments, exactly as a fresh reset would (their next run has no derivative memory);
        the state arrays are updated in place and the other drones' state is untouched.
        """
        eta = np.asarray(euler, dtype=float)
        w = np.asarray(omega, dtype=float)
        if rows is not None:
            self._reset_rows(row_index(rows, self.tau_cmd.shape[0]), eta, w, tau)
            return
        self._er_unset = None
        self.tau_cmd = (
            np.zeros_like(eta)
            if tau is None
            else np.array(np.broadcast_to(np.asarray(tau, dtype=float), eta.shape))
        )
        self._motor.reset(self.tau_cmd)
        self._er_prev = None
        self._der = np.zeros_like(eta)
        self._prev_eta = eta.copy()
        self._prev_omega = w.copy()
        if self.observer is not None:
            self.observer.reset(body_rates_to_euler_rates(eta, w))

    def _reset_rows(self, idx: Rows, eta: Array, w: Array, tau: ArrayLike | None) -> None:
        """:meth:`reset` of rows ``idx``, in place."""
        shape = self.tau_cmd.shape
        tau0 = np.zeros(shape) if tau is None else np.broadcast_to(np.asarray(tau, float), shape)
        self.tau_cmd[idx] = tau0[idx]
        self._motor.reset(tau0, rows=idx)
        self._der[idx] = 0.0
        self._prev_eta[idx] = eta[idx]
        self._prev_omega[idx] = w[idx]
        deta = body_rates_to_euler_rates(eta, w)
        if self._er_prev is not None:
            # The rows' memory is unset (_er_unset); the value is the zero-angle-error e_r, so a
            # reader that ignores the mask gets no derivative kick at zero error.
            self._er_prev[idx] = -deta[idx]
            old = self._er_unset
            self._er_unset = np.unique(idx if old is None else np.concatenate([old, idx]))
        if self.observer is not None:
            self.observer.reset(deta, rows=idx)

    def _applied_accel(self, tau: Array, eta: Array, omega: Array) -> Array:
        """Euler acceleration the model attributes to body torque τ (the ESO input u)."""
        if self.torque_map == "paper":
            return gamma(self.inertia, eta) * tau
        return torque_to_euler_accel(tau, eta, omega, self.inertia)

    def step(self, dt: float, euler: ArrayLike, omega: ArrayLike, euler_d: ArrayLike) -> Array:
        """One run of the loop (dt since the previous run); returns clamped body torques (n, 3),
        a fresh array the caller may keep."""
        if self.fast:
            tau = self._step_fast(dt, euler, omega, euler_d)
            if tau is not None:
                return tau
        return self.step_reference(dt, euler, omega, euler_d)

    def _step_fast(
        self, dt: float, euler: ArrayLike, omega: ArrayLike, euler_d: ArrayLike
    ) -> Array | None:
        """The kernel; None (nothing changed) when an input has an unexpected shape or type."""
        if not (
            type(euler) is np.ndarray
            and type(omega) is np.ndarray
            and type(euler_d) is np.ndarray
            and euler.ndim == 2
            and omega.ndim == 2
            and euler_d.ndim == 2
        ):
            return None
        motor = self._motor
        packed = self._packed
        if (
            packed[0] is not self.inertia
            or packed[1] is not self.tau_max
            or packed[2] is not motor.tau
        ):
            PA = kernels.pack_attitude(self.inertia, self.tau_max, motor.tau)
            self._packed = packed = (self.inertia, self.tau_max, motor.tau, PA)
        tau_cmd = self.tau_cmd
        out = np.empty_like(tau_cmd)
        trig = self._trig[0]
        if trig.shape[0] != tau_cmd.shape[0]:
            trig = np.full((tau_cmd.shape[0], 7), np.nan)
            self._trig = (trig,)
        er_prev = self._er_prev
        have_prev = er_prev is not None
        if not have_prev:
            er_prev = np.empty_like(tau_cmd)
        unset = self._er_unset if have_prev else None
        obs = self.observer
        if obs is not None:
            E = _NONE_E
            if dt > 0.0:
                last = self._eso_last
                if last[0] is obs and last[1] == dt:
                    E = last[2]
                else:
                    E = obs._discrete(float(dt))
                    self._eso_last = (obs, dt, E)
            x, y_prev = obs.x, obs._y_prev
        else:
            E, x, y_prev = _NONE_E, _NONE3, _NONE2
        state = (x, y_prev, motor.y, tau_cmd, self._der, self._prev_eta, self._prev_omega, trig)
        args = (dt, euler, omega, euler_d, packed[3], E, obs is not None)
        try:
            if unset is not None:
                # Rows without derivative memory: the same kernel without memory, on copies.
                alt = tuple(a.copy() for a in state)
                alt_er, alt_out = np.empty_like(tau_cmd), np.empty_like(out)
                if not self._kernel(*args, alt, False, alt_er, alt_out):
                    return None
            if not self._kernel(*args, state, have_prev, er_prev, out):
                return None
        except (TypeError, NumbaError):  # gains of an unusual type: the reference handles them
            return None
        if unset is not None:
            for a, b in zip((*state, er_prev, out), (*alt, alt_er, alt_out), strict=True):
                if a.shape[0] == out.shape[0]:  # not an unused placeholder
                    a[unset] = b[unset]
        self._er_unset = None
        self._er_prev = er_prev
        return out

    def _kernel(
        self,
        dt: float,
        euler: Array,
        omega: Array,
        euler_d: Array,
        PA: Array,
        E: Array,
        observer: bool,
        state: tuple[Array, ...],
        have_prev: bool,
        er_prev: Array,
        out: Array,
    ) -> bool:
        """One kernel call; ``state`` = (x, y_prev, motor y, tau_cmd, der, prev η, prev ω, trig)."""
        x, y_prev, motor_y, tau_cmd, der, prev_eta, prev_omega, trig = state
        ok = kernels.attitude_step(
            dt, euler, omega, euler_d, PA, self.k3, self.k4, self.k5,
            self.cutoff_hz, self.torque_map == "exact", observer,
            E, x, y_prev, motor_y, tau_cmd, have_prev, er_prev, der,
            prev_eta, prev_omega, trig, out, _NO_TRIG,
        )  # fmt: skip
        return bool(ok)

    def step_reference(
        self, dt: float, euler: ArrayLike, omega: ArrayLike, euler_d: ArrayLike
    ) -> Array:
        """The numpy reference implementation of :meth:`step` (same state, same result)."""
        eta = np.asarray(euler, dtype=float)
        w = np.asarray(omega, dtype=float)
        deta = body_rates_to_euler_rates(eta, w)
        # Observer: integrate the interval that ended now with the torque that acted over it.
        if self.observer is not None and dt > 0.0:
            tau_mean = self._motor.advance(dt, self.tau_cmd)
            u = self._applied_accel(tau_mean, self._prev_eta, self._prev_omega)
            self.observer.update(dt, deta, u)
        D_hat = self.D_hat
        # Law (36).
        e_r = self.k4 * wrap_angle(np.asarray(euler_d, dtype=float) - eta) - deta
        if self._er_prev is not None and dt > 0.0:
            raw = (e_r - self._er_prev) / dt
            a = 1.0 - np.exp(-2.0 * np.pi * self.cutoff_hz * dt)
            der = self._der + a * (raw - self._der)
            if self._er_unset is not None:  # rows without memory keep their (zero) derivative
                der[self._er_unset] = self._der[self._er_unset]
            self._der = der
        self._er_prev = e_r
        self._er_unset = None
        alpha = self.k3 * e_r + self.k5 * self._der - D_hat
        # Torque (35) or the exact inverse map; clamp; remember what was commanded.
        if self.torque_map == "paper":
            tau = alpha / gamma(self.inertia, eta)
        else:
            tau = euler_accel_to_torque(alpha, eta, w, self.inertia)
        tau = np.clip(tau, -self.tau_max, self.tau_max)
        self.tau_cmd = tau
        self._prev_eta = eta.copy()
        self._prev_omega = w.copy()
        return tau.copy()
