"""Per-body Gaussian noise streams for compiled kernels: one independent stream per drone.

The IMU/AHRS noise of every drone (15 deviates per control tick) is drawn inside the compiled
flight-software kernels, on whichever thread steps that drone, so a stream must not depend on
which thread draws it or on how the drones are split between threads: each drone owns a
SplitMix64 counter (its 64-bit state advances by the golden-ratio increment per word; the word
is the state passed through SplitMix64's finaliser, Steele, Lea & Flood 2014), and the words
become standard normal deviates by the ziggurat method (Marsaglia & Tsang 2000, 128 layers;
the layer index and the 32-bit magnitude come from disjoint bits of one word). Deterministic
for a seed: the initial states come from ``np.random.SeedSequence(seed)``.

About 5 ns per deviate on one core (numpy's ``Generator.standard_normal``: ~15 ns), and
parallel (tests/core/test_noise.py checks the distribution).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S32, _S11 = (np.uint64(k) for k in (30, 27, 31, 32, 11))
_LOW7 = np.uint64(127)
_R = 3.442619855899


def _tables() -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """Marsaglia & Tsang's 128-layer ziggurat tables (kn, wn, fn) for 32-bit magnitudes."""
    m1 = 2147483648.0
    dn = tn = _R
    vn = 9.91256303526217e-3
    kn = np.zeros(128, dtype=np.int64)
    wn = np.zeros(128)
    fn = np.zeros(128)
    q = vn / math.exp(-0.5 * dn * dn)
    kn[0] = int((dn / q) * m1)
    kn[1] = 0
    wn[0] = q / m1
    wn[127] = dn / m1
    fn[0] = 1.0
    fn[127] = math.exp(-0.5 * dn * dn)
    for i in range(126, 0, -1):
        dn = math.sqrt(-2.0 * math.log(vn / dn + math.exp(-0.5 * dn * dn)))
        kn[i + 1] = int((dn / tn) * m1)
        tn = dn
        fn[i] = math.exp(-0.5 * dn * dn)
        wn[i] = dn / m1
    return kn, wn, fn


KN, WN, FN = _tables()


def stream_states(seed: int, n: int) -> NDArray[np.uint64]:
    """Initial states of ``n`` independent streams for ``seed``."""
    return np.random.SeedSequence(int(seed)).generate_state(n, dtype=np.uint64)


@njit(cache=True)
def _word(state, i):
    s = state[i] + _GOLDEN
    state[i] = s
    z = (s ^ (s >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True)
def _uniform(state, i):
    """A uniform deviate in (0, 1)."""
    return (float(_word(state, i) >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _tail(state, i, w, kn, wn, fn):
    """The ziggurat's slow path (about 2.5% of draws) for the word ``w``."""
    while True:
        iz = int(w & _LOW7)
        hz = float(int(w >> _S32) - 2147483648)
        x = hz * wn[iz]
        if iz == 0:
            while True:
                x = -math.log(_uniform(state, i)) / _R
                y = -math.log(_uniform(state, i))
                if y + y >= x * x:
                    break
            return _R + x if hz > 0.0 else -_R - x
        if fn[iz] + _uniform(state, i) * (fn[iz - 1] - fn[iz]) < math.exp(-0.5 * x * x):
            return x
        w = _word(state, i)
        iz = int(w & _LOW7)
        hz = float(int(w >> _S32) - 2147483648)
        if abs(hz) < kn[iz]:
            return hz * wn[iz]


@njit(cache=True, nogil=True)
def fill_normals(state, out, d0, d1, per, kn, wn, fn):
    """``out[per * i : per * (i + 1)]`` ← ``per`` deviates of stream i, for i in d0:d1.

    (The ziggurat's fast path is written out in the loop: a helper called per deviate with array
    arguments cost numba's reference counting ~15x the deviate itself.)"""
    for i in range(d0, d1):
        b = per * i
        s = state[i]
        for k in range(per):
            s = s + _GOLDEN
            z = (s ^ (s >> _S30)) * _M1
            z = (z ^ (z >> _S27)) * _M2
            w = z ^ (z >> _S31)
            iz = int(w & _LOW7)
            hz = float(int(w >> _S32) - 2147483648)
            if abs(hz) < kn[iz]:
                out[b + k] = hz * wn[iz]
            else:
                state[i] = s
                out[b + k] = _tail(state, i, w, kn, wn, fn)
                s = state[i]
        state[i] = s


def standard_normal(state: NDArray[np.uint64], per: int) -> NDArray[np.float64]:
    """``per`` deviates from every stream, as one (n * per,) array (stream-major)."""
    out = np.empty(state.shape[0] * per)
    fill_normals(state, out, 0, state.shape[0], per, KN, WN, FN)
    return out


__all__ = ["FN", "KN", "WN", "fill_normals", "standard_normal", "stream_states"]
