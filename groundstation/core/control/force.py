"""Force (position) loop: backstepping law eq. (22), eq. (12), and the force observer eq. (25).

Everything is vectorised over drones (leading axis n), world frame z up, SI units. The observer
works in **force** units (N): D̂ estimates D̃ = −m g e3 + T q + D1 of eq. (11), so a hovering drone
with no payload has D̂ ≈ −m g e3 and the command μ = μ0 − D̂ carries its weight.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.control.types import row_index
from groundstation.core.frames import GRAVITY

Array = NDArray[np.float64]


def force_control(
    mass: ArrayLike,
    k1: ArrayLike,
    k2: ArrayLike,
    pos: ArrayLike,
    vel: ArrayLike,
    pos_d: ArrayLike,
    vel_d: ArrayLike,
    acc_d: ArrayLike,
    D_hat: ArrayLike | None = None,
) -> Array:
    """μ = μ0 − D̂ with μ0 = m[(1 + k1k2)(x_d − x) + (k1 + k2)(ẋ_d − ẋ) + ẍ_d], eqs. (22), (12).

    ``mass`` (n,); ``k1``, ``k2`` the diagonals, (3,) or (n, 3); the states (n, 3). Without
    ``D_hat`` the result is μ0. With a perfect D̂ each axis of e = x_d − x obeys
    ë + (k1 + k2) ė + (1 + k1k2) e = 0.
    """
    m = np.asarray(mass, dtype=float)[..., None]
    k1 = np.asarray(k1, dtype=float)
    k2 = np.asarray(k2, dtype=float)
    e = np.asarray(pos_d, dtype=float) - np.asarray(pos, dtype=float)
    de = np.asarray(vel_d, dtype=float) - np.asarray(vel, dtype=float)
    mu0 = m * ((1.0 + k1 * k2) * e + (k1 + k2) * de + np.asarray(acc_d, dtype=float))
    if D_hat is None:
        return mu0
    return mu0 - np.asarray(D_hat, dtype=float)


class MotorLag:
    """First-order lag y' = (u − y)/τ_m per channel, integrated exactly for a held input u.

    Used by the observers to know the thrust/torque that actually acted over the last interval
    (the command passes through the motors' lag). ``tau`` (n,) s; τ_m = 0 means no lag.
    """

    def __init__(self, tau: ArrayLike, shape: tuple[int, ...]) -> None:
        self.tau = np.asarray(tau, dtype=float)
        self.y = np.zeros(shape)

    def reset(self, y0: ArrayLike, *, rows: ArrayLike | None = None) -> None:
        """Output y = ``y0`` (shaped as y); with ``rows`` only those rows, in place."""
        if rows is None:
            self.y = np.array(y0, dtype=float, copy=True).reshape(self.y.shape)
            return
        idx = row_index(rows, self.y.shape[0])
        self.y[idx] = np.asarray(y0, dtype=float).reshape(self.y.shape)[idx]

    def advance(self, dt: float, u: ArrayLike) -> Array:
        """Advance over dt with the command u held; return the *mean* output over the interval."""
        u = np.asarray(u, dtype=float)
        tau = self.tau.reshape(self.tau.shape + (1,) * (self.y.ndim - self.tau.ndim))
        if dt <= 0.0:
            return self.y.copy()
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(tau > 0.0, np.exp(-dt / np.where(tau > 0, tau, 1.0)), 0.0)
            mean_frac = np.where(tau > 0.0, tau / dt * (1.0 - a), 0.0)
        y0 = self.y
        mean = u + (y0 - u) * mean_frac
        self.y = u + (y0 - u) * a
        return mean


class ForceObserver:
    """Force disturbance observer, eq. (25), in force units: dD̂/dt = W3 (m a − f R e3 − D̂).

    Default form ``"velocity"`` needs no accelerometer: z = D̂ − W3 m v,
    dz/dt = −W3 (z + W3 m v + f R e3), D̂ = z + W3 m v. Its error dynamics are ė = −W3 e (eq. 26):
    a constant force is followed with time constant 1/W3.

    Discretisation (exact, stable for any dt): each :meth:`update` integrates the interval that
    just ended, [t_{k−1}, t_k], once its end-point velocity v_k is known, with v linear in between
    (first-order hold) and the thrust vector held (its mean over the interval). This is exact for
    a piecewise-constant force and piecewise-linear velocity, so no O(dt) bias appears while the
    drone accelerates. The acceleration form ``"acceleration"`` uses a zero-order hold of m a_k.

    Thrust used: the thrust that acted over the interval, i.e. the (clamped) collective thrust
    commanded at t_{k−1} — optionally passed through the motor lag — along the mean of the
    measured thrust axes R e3 at t_{k−1} and t_k. Record it with :meth:`record_thrust` right after
    the controller has run (controller first, then observer, as in the paper).

    Initialisation: :meth:`reset` sets D̂ = D0 (default −m g e3, the drone's own weight, which is
    what hover needs). While the floor carries the drone, m a − f R e3 ≈ −f R e3, so the observer
    would attribute the floor's reaction to the disturbance and D̂ would drift towards −f R e3:
    reset the observer when the drone leaves the ground (take-off), not while it sits on it.
    """

    def __init__(
        self,
        mass: ArrayLike,
        W3: float,
        mode: Literal["velocity", "acceleration"] = "velocity",
        motor_tau: ArrayLike | None = None,
    ) -> None:
        if W3 <= 0.0:
            raise ValueError(f"W3 must be positive, got {W3}")
        if mode not in ("velocity", "acceleration"):
            raise ValueError(f"mode must be 'velocity' or 'acceleration', got {mode!r}")
        self.mass = np.asarray(mass, dtype=float)
        self.W3 = float(W3)
        self.mode = mode
        n = self.mass.shape[0]
        self._motor = MotorLag(np.zeros(n) if motor_tau is None else motor_tau, (n,))
        self.D_hat = np.zeros((n, 3))
        self._v_prev = np.zeros((n, 3))
        self._b_prev = np.tile([0.0, 0.0, 1.0], (n, 1))
        self._f_cmd = np.zeros(n)
        self._primed = False

    @property
    def n(self) -> int:
        return int(self.mass.shape[0])

    def reset(
        self,
        vel: ArrayLike,
        thrust_axis: ArrayLike,
        D0: ArrayLike | None = None,
        thrust: ArrayLike | None = None,
        *,
        rows: ArrayLike | None = None,
    ) -> None:
        """Start at D̂ = D0 (default −m g e3), velocity ``vel`` (n, 3), thrust axis R e3 (n, 3).

        ``thrust`` (n,) is the thrust acting now (default m g, i.e. hover), which also seeds the
        motor-lag model.

        ``rows`` (indices or a boolean (n,) mask): reset only those drones, from the same rows
        of the (n, ...) arguments, in place; the other drones' state is untouched. An observer
        that was never reset stays unprimed (its first :meth:`update` still resets every drone).
        """
        n = self.n
        if rows is not None:
            idx = row_index(rows, n)
            if D0 is None:
                self.D_hat[idx] = 0.0
                self.D_hat[idx, 2] = -self.mass[idx] * GRAVITY
            else:
                self.D_hat[idx] = np.broadcast_to(np.asarray(D0, dtype=float), (n, 3))[idx]
            f0 = self.mass * GRAVITY if thrust is None else np.asarray(thrust, dtype=float)
            f0 = np.broadcast_to(f0, (n,))
            self._f_cmd[idx] = f0[idx]
            self._motor.reset(f0, rows=idx)
            self._v_prev[idx] = np.asarray(vel, dtype=float).reshape(n, 3)[idx]
            self._b_prev[idx] = np.asarray(thrust_axis, dtype=float).reshape(n, 3)[idx]
            return
        if D0 is None:
            self.D_hat = np.zeros((n, 3))
            self.D_hat[:, 2] = -self.mass * GRAVITY
        else:
            self.D_hat = np.array(np.broadcast_to(np.asarray(D0, dtype=float), (n, 3)))
        f0 = self.mass * GRAVITY if thrust is None else np.asarray(thrust, dtype=float)
        self._f_cmd = np.array(np.broadcast_to(f0, (n,)), dtype=float)
        self._motor.reset(self._f_cmd)
        self._v_prev = np.array(vel, dtype=float, copy=True).reshape(n, 3)
        self._b_prev = np.array(thrust_axis, dtype=float, copy=True).reshape(n, 3)
        self._primed = True

    def update(
        self,
        dt: float,
        vel: ArrayLike,
        thrust_axis: ArrayLike,
        acc: ArrayLike | None = None,
    ) -> Array:
        """Integrate the interval of length dt that ended now; return D̂ (n, 3), N.

        ``vel`` (n, 3) the velocity now, ``thrust_axis`` R e3 now; ``acc`` (n, 3) only for the
        acceleration form.
        """
        vel = np.asarray(vel, dtype=float)
        b = np.asarray(thrust_axis, dtype=float)
        if not self._primed:
            self.reset(vel, b)
        if dt > 0.0:
            f_mean = self._motor.advance(dt, self._f_cmd)
            F = f_mean[:, None] * 0.5 * (self._b_prev + b)
            m = self.mass[:, None]
            a = np.exp(-self.W3 * dt)
            if self.mode == "velocity":
                # Exact solution of the z-form over the interval for v linear in time and F
                # held: it reduces to D̂ ← a D̂ + (1 − a)(m Δv/Δt − F̄), a = exp(−W3 Δt).
                target = m * (vel - self._v_prev) / dt - F
            else:
                if acc is None:
                    raise ValueError("the acceleration form needs acc")
                target = m * np.asarray(acc, dtype=float) - F
            self.D_hat = a * self.D_hat + (1.0 - a) * target
        self._v_prev = vel.copy()
        self._b_prev = b.copy()
        return self.D_hat

    def record_thrust(self, thrust: ArrayLike) -> None:
        """The collective thrust (n,) N just commanded (after clamping); it acts until the next
        :meth:`update`."""
        self._f_cmd = np.array(np.broadcast_to(np.asarray(thrust, dtype=float), (self.n,)))
