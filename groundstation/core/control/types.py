"""The contract between estimators, references, controllers and the physics world.

Every array has drones on its leading axis (n). World frame z up, SI units, body FLU
(see :mod:`groundstation.core.frames`). Controllers are stateful objects holding only arrays;
they never read a clock: the caller passes ``dt`` (the time since that loop last ran).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
Rows = NDArray[np.intp]
"""Indices of drones (rows of the (n, ...) arrays)."""


def row_index(rows: ArrayLike, n: int) -> Rows:
    """``rows`` (indices, or a boolean mask of shape (n,)) as an index array into n drones."""
    r = np.asarray(rows)
    if r.dtype == np.bool_:
        if r.shape != (n,):
            raise ValueError(f"a row mask must have shape ({n},), got {r.shape}")
        return np.flatnonzero(r)
    if r.size == 0:
        return np.zeros(0, dtype=np.intp)
    if r.ndim != 1 or not np.issubdtype(r.dtype, np.integer):
        raise ValueError(f"rows must be a 1-D integer index array or a boolean mask, got {r!r}")
    if r.min() < -n or r.max() >= n:
        raise IndexError(f"rows {r.tolist()} out of range for {n} drones")
    return np.where(r < 0, r + n, r).astype(np.intp)


@dataclass
class NavState:
    """What a drone knows of itself (estimates, not truth)."""

    pos: Array
    """(n, 3) m, world."""
    vel: Array
    """(n, 3) m/s, world."""
    acc: Array
    """(n, 3) m/s², world kinematic acceleration ẍ (IMU specific force rotated, plus −g e3)."""
    euler: Array
    """(n, 3) rad, η = (φ, θ, ψ) ZYX."""
    omega: Array
    """(n, 3) rad/s, body rates (gyro)."""


@dataclass
class Reference:
    """Per-drone target x_id(t) = x_1d(t) + γ_i(t) (eq. 8) and its derivatives."""

    pos: Array
    """(n, 3)"""
    vel: Array
    """(n, 3)"""
    acc: Array
    """(n, 3)"""
    yaw: Array
    """(n,) rad"""

    @staticmethod
    def hold(pos: Array, yaw: Array | None = None) -> Reference:
        pos = np.asarray(pos, dtype=float)
        n = pos.shape[0]
        return Reference(
            pos=pos.copy(),
            vel=np.zeros((n, 3)),
            acc=np.zeros((n, 3)),
            yaw=np.zeros(n) if yaw is None else np.asarray(yaw, dtype=float),
        )


@dataclass
class AttitudeCommand:
    """Output of the force (outer) loop, input of the thrust-direction (inner) loop."""

    thrust: Array
    """(n,) N, collective thrust f_d, already within [0, f_max]."""
    euler: Array
    """(n, 3) rad, desired η_d = (φ_d, θ_d, ψ_d), within the tilt limit."""


class TeamController(Protocol):
    """A two-rate controller for n drones: the force loop and the thrust-direction loop.

    Implemented by the paper's controller and by the baselines so that one run can compare them.
    In each loop the controller acts first, then its observer updates (paper, section V.A).
    """

    name: str
    force_rate_hz: float
    attitude_rate_hz: float

    def reset(self, nav: NavState, *, rows: ArrayLike | None = None) -> None:
        """Forget all internal state (observers, integrators, filters) and start from ``nav``.

        With ``rows`` (indices or a boolean mask over the n drones) only those drones are reset,
        as a fresh controller would be from ``nav``; the other drones' state is left untouched.
        State arrays are then updated in place (their identity is kept).
        """

    def force_step(self, dt: float, nav: NavState, ref: Reference) -> AttitudeCommand:
        """Run the force loop once; ``dt`` is the time since its previous run."""

    def attitude_step(self, dt: float, nav: NavState, cmd: AttitudeCommand) -> Array:
        """Run the thrust-direction loop once; return body torques τ, (n, 3) N·m."""

    def force_disturbance(self) -> Array:
        """Current estimated force disturbance D̂, (n, 3) N (zeros when the controller has none)."""

    def torque_disturbance(self) -> Array:
        """Current estimated torque disturbance D̂_η, (n, 3) rad/s² (zeros when none)."""
