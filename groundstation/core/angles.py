"""Angle helpers for compiled kernels: wrapping (the numpy version is :func:`frames.wrap_angle`),
a faster ``atan2``, and cos/sinc of small angles."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def wrap_pi(a: float) -> float:
    """``a`` wrapped to (−π, π]: π − mod(π − a, 2π), and an angle already in range as it is
    (the formula would move some by an ulp, and its fmod is a library call per angle)."""
    if -math.pi < a <= math.pi:
        return a
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@njit(cache=True)
def atan2(y: float, x: float) -> float:
    """``math.atan2(y, x)`` to within 2 ulp, at half its cost (glibc 2.36: ~15 against ~30 ns).

    For finite x ≠ 0 it is atan(y / x), moved by ±π (the sign of y, so ±0 keep math.atan2's
    answer) when x < 0: the quotient's rounding (½ ulp) reaches the angle attenuated by
    |z| / ((1 + z²) atan|z|) ≤ 1. Zeros, infinities and NaNs of x take ``math.atan2`` itself.
    The kernels call it per drone and tick (AHRS angles, thrust direction, mocap yaw)."""
    if x > 0.0 and x < math.inf:
        return math.atan(y / x)
    if x < 0.0 and x > -math.inf:
        return math.atan(y / x) + math.copysign(math.pi, y)
    return math.atan2(y, x)


_I6, _I12, _I20, _I30, _I42 = 1.0 / 6.0, 1.0 / 12.0, 1.0 / 20.0, 1.0 / 30.0, 1.0 / 42.0


@njit(cache=True)
def cos_sinc_small(h: float) -> tuple[float, float]:
    """(cos h, sin h / h) by their Taylor series to h⁶, with no libm call: equal to math's to
    rounding for |h| < 0.02 (the next terms are below 1e-18). For the half-angle of a small
    rotation (the physics' quaternion step, the mocap's attitude noise)."""
    h2 = h * h
    c = 1.0 - h2 * 0.5 * (1.0 - h2 * _I12 * (1.0 - h2 * _I30))
    sc = 1.0 - h2 * _I6 * (1.0 - h2 * _I20 * (1.0 - h2 * _I42))
    return c, sc


__all__ = ["atan2", "cos_sinc_small", "wrap_pi"]
