"""Angle wrapping for compiled kernels (the numpy version is :func:`frames.wrap_angle`)."""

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


__all__ = ["wrap_pi"]
