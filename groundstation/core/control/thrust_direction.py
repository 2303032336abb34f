"""Thrust direction, eq. (27): the force command μ → collective thrust f_d and attitude η_d.

Convention (frames.py, ZYX, z up): R(η) e3 = [cψ sθ cφ + sψ sφ, sψ sθ cφ − cψ sφ, cθ cφ]. With
μ' = R_z(−ψ_d) μ: f_d = ‖μ‖, θ_d = atan2(μ'_x, μ'_z), φ_d = atan2(−μ'_y, √(μ'_x² + μ'_z²)).

Limits, applied in this order:

1. Tilt: if the angle between μ and e3 exceeds ``tilt_max`` (always so when μ_z ≤ 0), the
   direction keeps μ's horizontal heading and is tilted exactly ``tilt_max`` from vertical;
   when μ has no horizontal part it is e3 (level).
2. Thrust: f_d is the projection of μ on the chosen direction b, f_d = μ·b (the f ≥ 0 that
   minimises ‖f b − μ‖), clamped to [0, f_max]. Within the tilt limit b = μ/‖μ‖ and f_d = ‖μ‖.
   So a μ pointing down (μ_z ≤ 0, no horizontal part) gives a level attitude and f_d = 0; past
   the tilt limit the vertical thrust is never less than asked for.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core.frames import euler_to_rot

Array = NDArray[np.float64]


def thrust_direction(
    mu: ArrayLike,
    yaw: ArrayLike,
    f_max: ArrayLike | None = None,
    tilt_max: float | None = None,
) -> tuple[Array, Array]:
    """Eq. (27) with limits. ``mu`` (n, 3) N, ``yaw`` (n,) rad → (f_d (n,), η_d (n, 3)).

    ``tilt_max`` in rad (None: no limit, but μ_z ≤ 0 still gets the level/zero answer);
    ``f_max`` (n,) or scalar N (None: no upper clamp).
    """
    mu = np.asarray(mu, dtype=float)
    yaw = np.broadcast_to(np.asarray(yaw, dtype=float), mu.shape[:-1])
    horiz = np.hypot(mu[..., 0], mu[..., 1])
    norm = np.linalg.norm(mu, axis=-1)
    tilt = np.arctan2(horiz, mu[..., 2])  # in [0, π]
    limit = np.pi / 2 if tilt_max is None else min(float(tilt_max), np.pi / 2)
    limited = (tilt > limit) | (mu[..., 2] <= 0.0)
    # Direction b: μ/‖μ‖ inside the limit, else the heading of μ tilted by the limit.
    safe_norm = np.where(norm > 0.0, norm, 1.0)
    safe_h = np.where(horiz > 0.0, horiz, 1.0)
    t_lim = np.where(horiz > 0.0, min(limit, np.pi / 2 - 1e-9), 0.0)
    b_lim = np.stack(
        [
            np.sin(t_lim) * mu[..., 0] / safe_h,
            np.sin(t_lim) * mu[..., 1] / safe_h,
            np.cos(t_lim),
        ],
        axis=-1,
    )
    b = np.where(limited[..., None] | (norm[..., None] == 0.0), b_lim, mu / safe_norm[..., None])
    f = np.maximum(np.sum(mu * b, axis=-1), 0.0)
    if f_max is not None:
        f = np.minimum(f, np.asarray(f_max, dtype=float))
    # Angles of b in the yaw-rotated frame.
    c, s = np.cos(yaw), np.sin(yaw)
    bx = c * b[..., 0] + s * b[..., 1]
    by = -s * b[..., 0] + c * b[..., 1]
    bz = b[..., 2]
    theta = np.arctan2(bx, bz)
    phi = np.arctan2(-by, np.hypot(bx, bz))
    return f, np.stack([phi, theta, yaw], axis=-1)


def thrust_vector(thrust: ArrayLike, euler: ArrayLike) -> Array:
    """Inverse of eq. (27): μ = f R(η) e3; ``thrust`` (n,), ``euler`` (n, 3) → (n, 3)."""
    R = euler_to_rot(euler)
    return np.asarray(thrust, dtype=float)[..., None] * R[..., :, 2]
