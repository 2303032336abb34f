"""Frame conventions and rotation helpers, vectorised over a leading axis.

Inside the project there is one convention (EQUATIONS.md):

- world frame {e1, e2, e3} with e3 **up**, SI units, gravity −g·e3;
- body frame x forward, y left, z up (thrust along +z_body);
- Euler angles η = (φ roll, θ pitch, ψ yaw), ZYX: R(η) = R_z(ψ) R_y(θ) R_x(φ), body → world;
- quaternions scalar first, q = (w, x, y, z), unit norm, body → world.

MAVLink's LOCAL_NED (north-east-down, body forward-right-down) is converted here and only at the
I/O boundary: world (x, y, z) ↔ NED (y, x, −z) with the world x axis pointing east and y north
(ENU). Every function accepts a single vector/angle set or a stack with a leading axis.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

GRAVITY = 9.80665
"""Standard gravity, m/s²."""

E3 = np.array([0.0, 0.0, 1.0])

Array = NDArray[np.float64]


def euler_to_rot(eta: ArrayLike) -> Array:
    """R(η) = R_z(ψ) R_y(θ) R_x(φ) for η = (φ, θ, ψ); shape (..., 3) → (..., 3, 3)."""
    eta = np.asarray(eta, dtype=float)
    cphi, sphi = np.cos(eta[..., 0]), np.sin(eta[..., 0])
    cth, sth = np.cos(eta[..., 1]), np.sin(eta[..., 1])
    cpsi, spsi = np.cos(eta[..., 2]), np.sin(eta[..., 2])
    R = np.empty((*eta.shape[:-1], 3, 3))
    R[..., 0, 0] = cpsi * cth
    R[..., 0, 1] = cpsi * sth * sphi - spsi * cphi
    R[..., 0, 2] = cpsi * sth * cphi + spsi * sphi
    R[..., 1, 0] = spsi * cth
    R[..., 1, 1] = spsi * sth * sphi + cpsi * cphi
    R[..., 1, 2] = spsi * sth * cphi - cpsi * sphi
    R[..., 2, 0] = -sth
    R[..., 2, 1] = cth * sphi
    R[..., 2, 2] = cth * cphi
    return R


def rot_to_euler(R: ArrayLike) -> Array:
    """Inverse of :func:`euler_to_rot` for θ ∈ (−π/2, π/2); shape (..., 3, 3) → (..., 3)."""
    R = np.asarray(R, dtype=float)
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def quat_to_rot(q: ArrayLike) -> Array:
    """Rotation matrix of a unit quaternion (w, x, y, z); shape (..., 4) → (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def euler_to_quat(eta: ArrayLike) -> Array:
    """Quaternion (w, x, y, z) of ZYX Euler angles; shape (..., 3) → (..., 4)."""
    eta = np.asarray(eta, dtype=float)
    cr, sr = np.cos(eta[..., 0] / 2), np.sin(eta[..., 0] / 2)
    cp, sp = np.cos(eta[..., 1] / 2), np.sin(eta[..., 1] / 2)
    cy, sy = np.cos(eta[..., 2] / 2), np.sin(eta[..., 2] / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def quat_to_euler(q: ArrayLike) -> Array:
    """ZYX Euler angles of a unit quaternion; shape (..., 4) → (..., 3)."""
    return rot_to_euler(quat_to_rot(q))


def quat_mul(p: ArrayLike, q: ArrayLike) -> Array:
    """Hamilton product p ⊗ q, scalar first."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_integrate(q: ArrayLike, omega_body: ArrayLike, dt: float) -> Array:
    """Advance q by a constant body rate ω over dt (exact exponential map), renormalised."""
    q = np.asarray(q, dtype=float)
    w = np.asarray(omega_body, dtype=float)
    angle = np.linalg.norm(w, axis=-1, keepdims=True) * dt
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(angle > 1e-12, w * dt / np.where(angle > 0, angle, 1.0), 0.0)
    dq = np.concatenate([np.cos(half), axis * np.sin(half)], axis=-1)
    out = quat_mul(q, dq)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def euler_rate_matrix(eta: ArrayLike) -> Array:
    """Ψ(η) of eq. (7): ω_body = Ψ(η) η̇; shape (..., 3) → (..., 3, 3)."""
    eta = np.asarray(eta, dtype=float)
    cphi, sphi = np.cos(eta[..., 0]), np.sin(eta[..., 0])
    cth, sth = np.cos(eta[..., 1]), np.sin(eta[..., 1])
    P = np.zeros((*eta.shape[:-1], 3, 3))
    P[..., 0, 0] = 1.0
    P[..., 0, 2] = -sth
    P[..., 1, 1] = cphi
    P[..., 1, 2] = cth * sphi
    P[..., 2, 1] = -sphi
    P[..., 2, 2] = cth * cphi
    return P


def body_rates_to_euler_rates(eta: ArrayLike, omega_body: ArrayLike) -> Array:
    """η̇ = Ψ(η)⁻¹ ω (eq. 7), closed form, valid for |θ| < π/2."""
    eta = np.asarray(eta, dtype=float)
    w = np.asarray(omega_body, dtype=float)
    cphi, sphi = np.cos(eta[..., 0]), np.sin(eta[..., 0])
    cth, tth = np.cos(eta[..., 1]), np.tan(eta[..., 1])
    p, q, r = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(
        [
            p + (q * sphi + r * cphi) * tth,
            q * cphi - r * sphi,
            (q * sphi + r * cphi) / cth,
        ],
        axis=-1,
    )


def thrust_axis(R: ArrayLike) -> Array:
    """R e3, the world direction of thrust; shape (..., 3, 3) → (..., 3)."""
    return np.asarray(R, dtype=float)[..., :, 2]


def wrap_angle(a: ArrayLike) -> Array:
    """Wrap angles to (−π, π]: π − mod(π − a, 2π), and angles already in (−π, π] as they are
    (exactly: the formula would move some by an ulp). The kernels' version is
    :func:`groundstation.core.angles.wrap_pi`."""
    a = np.asarray(a, dtype=float)
    inside = (a > -np.pi) & (a <= np.pi)
    return np.where(inside, a, np.pi - np.mod(np.pi - a, 2 * np.pi))


# --- Boundary conversions: world ENU (z up) <-> MAVLink NED --------------------------------------

_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""The (symmetric, involutive) matrix taking ENU vectors to NED and back."""


def enu_to_ned(v: ArrayLike) -> Array:
    """World (east, north, up) vector → NED (north, east, down)."""
    return np.asarray(v, dtype=float) @ _ENU_NED.T


def ned_to_enu(v: ArrayLike) -> Array:
    """NED (north, east, down) vector → world (east, north, up)."""
    return np.asarray(v, dtype=float) @ _ENU_NED.T


_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def rot_enu_flu_to_ned_frd(R: ArrayLike) -> Array:
    """Body (FLU) → world (ENU) rotation to body (FRD) → NED rotation: R_ned = A R A_b."""
    return _ENU_NED @ np.asarray(R, dtype=float) @ _FLU_FRD


def rot_ned_frd_to_enu_flu(R: ArrayLike) -> Array:
    """Inverse of :func:`rot_enu_flu_to_ned_frd` (both maps are involutions)."""
    return _ENU_NED @ np.asarray(R, dtype=float) @ _FLU_FRD


def euler_enu_to_ned(eta: ArrayLike) -> Array:
    """ZYX Euler angles (roll, pitch, yaw) of body FLU in ENU → MAVLink's body FRD in NED."""
    return rot_to_euler(rot_enu_flu_to_ned_frd(euler_to_rot(eta)))


def euler_ned_to_enu(eta_ned: ArrayLike) -> Array:
    """MAVLink ZYX Euler angles (FRD in NED) → ours (FLU in ENU)."""
    return rot_to_euler(rot_ned_frd_to_enu_flu(euler_to_rot(eta_ned)))


# --- Compiled variants for per-tick use on (n, ·) stacks ------------------------------------------
#
# Same formulas as the numpy functions above (results agree to rounding), one numba call for all n
# rows instead of ~10-40 numpy calls on tiny arrays. Inputs of another shape fall back to the numpy
# version. numba is imported, and the kernels compiled (cache=True), on first use only, so that
# importing this module stays light.


def _k_quat_to_rot(q: Array, R: Array) -> None:
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        R[i, 0, 0] = 1 - 2 * (y * y + z * z)
        R[i, 0, 1] = 2 * (x * y - w * z)
        R[i, 0, 2] = 2 * (x * z + w * y)
        R[i, 1, 0] = 2 * (x * y + w * z)
        R[i, 1, 1] = 1 - 2 * (x * x + z * z)
        R[i, 1, 2] = 2 * (y * z - w * x)
        R[i, 2, 0] = 2 * (x * z - w * y)
        R[i, 2, 1] = 2 * (y * z + w * x)
        R[i, 2, 2] = 1 - 2 * (x * x + y * y)


def _k_quat_to_euler(q: Array, out: Array) -> None:
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        r00 = 1 - 2 * (y * y + z * z)
        r10 = 2 * (x * y + w * z)
        r20 = 2 * (x * z - w * y)
        r21 = 2 * (y * z + w * x)
        r22 = 1 - 2 * (x * x + y * y)
        out[i, 0] = np.arctan2(r21, r22)
        out[i, 1] = -np.arcsin(min(max(r20, -1.0), 1.0))
        out[i, 2] = np.arctan2(r10, r00)


def _k_euler_to_rot(eta: Array, R: Array) -> None:
    for i in range(eta.shape[0]):
        cphi, sphi = np.cos(eta[i, 0]), np.sin(eta[i, 0])
        cth, sth = np.cos(eta[i, 1]), np.sin(eta[i, 1])
        cpsi, spsi = np.cos(eta[i, 2]), np.sin(eta[i, 2])
        R[i, 0, 0] = cpsi * cth
        R[i, 0, 1] = cpsi * sth * sphi - spsi * cphi
        R[i, 0, 2] = cpsi * sth * cphi + spsi * sphi
        R[i, 1, 0] = spsi * cth
        R[i, 1, 1] = spsi * sth * sphi + cpsi * cphi
        R[i, 1, 2] = spsi * sth * cphi - cpsi * sphi
        R[i, 2, 0] = -sth
        R[i, 2, 1] = cth * sphi
        R[i, 2, 2] = cth * cphi


def _k_body_rates_to_euler_rates(eta: Array, w: Array, out: Array) -> None:
    for i in range(eta.shape[0]):
        cphi, sphi = np.cos(eta[i, 0]), np.sin(eta[i, 0])
        cth, tth = np.cos(eta[i, 1]), np.tan(eta[i, 1])
        p, q, r = w[i, 0], w[i, 1], w[i, 2]
        out[i, 0] = p + (q * sphi + r * cphi) * tth
        out[i, 1] = q * cphi - r * sphi
        out[i, 2] = (q * sphi + r * cphi) / cth


_KERNELS: dict[str, object] = {}


def _kernel(name: str):
    k = _KERNELS.get(name)
    if k is None:
        from numba import njit

        k = _KERNELS[name] = njit(cache=True, error_model="numpy")(globals()[name])
    return k


def _rows(a: ArrayLike, width: int) -> Array | None:
    a = np.asarray(a, dtype=float)
    return a if a.ndim == 2 and a.shape[1] == width else None


def quat_to_rot_fast(q: ArrayLike) -> Array:
    """:func:`quat_to_rot` for an (n, 4) stack, compiled; other shapes use the numpy version."""
    qa = _rows(q, 4)
    if qa is None:
        return quat_to_rot(q)
    R = np.empty((qa.shape[0], 3, 3))
    _kernel("_k_quat_to_rot")(qa, R)
    return R


def quat_to_euler_fast(q: ArrayLike) -> Array:
    """:func:`quat_to_euler` for an (n, 4) stack, compiled; other shapes use the numpy version."""
    qa = _rows(q, 4)
    if qa is None:
        return quat_to_euler(q)
    out = np.empty((qa.shape[0], 3))
    _kernel("_k_quat_to_euler")(qa, out)
    return out


def euler_to_rot_fast(eta: ArrayLike) -> Array:
    """:func:`euler_to_rot` for an (n, 3) stack, compiled; other shapes use the numpy version."""
    ea = _rows(eta, 3)
    if ea is None:
        return euler_to_rot(eta)
    R = np.empty((ea.shape[0], 3, 3))
    _kernel("_k_euler_to_rot")(ea, R)
    return R


def body_rates_to_euler_rates_fast(eta: ArrayLike, omega_body: ArrayLike) -> Array:
    """:func:`body_rates_to_euler_rates` for (n, 3) stacks, compiled; other shapes use numpy."""
    ea = _rows(eta, 3)
    wa = _rows(omega_body, 3)
    if ea is None or wa is None or ea.shape != wa.shape:
        return body_rates_to_euler_rates(eta, omega_body)
    out = np.empty_like(ea)
    _kernel("_k_body_rates_to_euler_rates")(ea, wa, out)
    return out
