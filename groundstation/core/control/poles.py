"""Closed-loop poles of every loop of the paper's controller, with warnings.

- position error, per axis (eq. 22 with a perfect D̂): s² + (k1 + k2) s + (1 + k1 k2);
- attitude, per Euler axis (eq. 40): (k5 + 1) s² + (k3 + k4 k5) s + k3 k4;
- force observer (eq. 26): s = −W3;
- torque observer (eq. 41): s = (−W5 ± √(W5² − 4 W6))/2 with W5 = 2 W0, W6 = W0².
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.core.control.gains import PaperGains

SLOW_S = {"position": 5.0, "attitude": 2.0, "force observer": 5.0, "torque observer": 2.0}
"""Time constants (s) above which a loop is reported as slow."""
FAST_LIMIT = 0.5
"""|pole|·dt above which a pole is too fast for its loop's sampling rate."""
OBSERVER_MARGIN = 1.5
"""An observer's slowest pole should be at least this many times faster than the fastest real
part of the loop it serves; otherwise it is reported as "not faster than the loop"."""


@dataclass(frozen=True)
class LoopPoles:
    loop: str
    axis: str
    poles: tuple[complex, ...]
    time_constant: float
    """Slowest time constant 1/min|Re p|, s (inf for a pole on the imaginary axis)."""
    dt: float
    """Sample period of the loop, s."""
    warnings: tuple[str, ...]

    @property
    def stable(self) -> bool:
        return all(p.real < 0.0 for p in self.poles)


def position_poles(k1: float, k2: float) -> tuple[complex, ...]:
    """Roots of s² + (k1 + k2) s + (1 + k1 k2) (eq. 22 error dynamics)."""
    return _roots([1.0, k1 + k2, 1.0 + k1 * k2])


def attitude_poles(k3: float, k4: float, k5: float) -> tuple[complex, ...]:
    """Roots of the denominator of eq. (40): (k5 + 1) s² + (k3 + k4 k5) s + k3 k4."""
    return _roots([k5 + 1.0, k3 + k4 * k5, k3 * k4])


def force_observer_poles(W3: float) -> tuple[complex, ...]:
    """Eq. (26): a single pole at −W3."""
    return (complex(-W3),)


def torque_observer_poles(W0: float) -> tuple[complex, ...]:
    """Eq. (41): (−W5 ± √(W5² − 4 W6))/2 with W5 = 2 W0, W6 = W0² (a double pole at −W0)."""
    W5, W6 = 2.0 * W0, W0**2
    return _roots([1.0, W5, W6])


def _roots(coeffs: list[float]) -> tuple[complex, ...]:
    r = np.roots(coeffs)
    return tuple(sorted((complex(x) for x in r), key=lambda p: (p.real, p.imag)))


def _time_constant(poles: tuple[complex, ...]) -> float:
    slowest = min(abs(p.real) for p in poles)
    return float("inf") if slowest == 0.0 else 1.0 / slowest


def _make(loop: str, axis: str, poles: tuple[complex, ...], dt: float) -> LoopPoles:
    warnings: list[str] = []
    if any(p.real >= 0.0 for p in poles):
        warnings.append("unstable (Re >= 0)")
    tc = _time_constant(poles)
    if np.isfinite(tc) and tc > SLOW_S[loop] and all(p.real < 0 for p in poles):
        warnings.append(f"slow (time constant {tc:.2f} s > {SLOW_S[loop]:.0f} s)")
    fastest = max(abs(p) for p in poles)
    if fastest * dt > FAST_LIMIT:
        warnings.append(f"too fast for {1 / dt:.0f} Hz (|p|·dt = {fastest * dt:.2f})")
    return LoopPoles(loop, axis, poles, tc, dt, tuple(warnings))


def loop_report(gains: PaperGains) -> list[LoopPoles]:
    """Poles of all loops with warnings: unstable, slow, too fast for the loop rate, and an
    observer not faster than the loop it serves (its slowest pole vs the loop's fastest real
    part)."""
    dt_f = 1.0 / gains.force_rate_hz
    dt_a = 1.0 / gains.attitude_rate_hz
    pos = [
        _make("position", ax, position_poles(gains.k1[i], gains.k2[i]), dt_f)
        for i, ax in enumerate("xyz")
    ]
    att = [
        _make("attitude", ax, attitude_poles(gains.k3[i], gains.k4[i], gains.k5[i]), dt_a)
        for i, ax in enumerate(("roll", "pitch", "yaw"))
    ]
    fobs = _make("force observer", "xyz", force_observer_poles(gains.W3), dt_f)
    tobs = _make("torque observer", "rpy", torque_observer_poles(gains.W0), dt_a)
    out = [*pos, fobs, *att, tobs]
    result: list[LoopPoles] = []
    for row in out:
        if row.loop in ("force observer", "torque observer"):
            served = pos if row.loop == "force observer" else att
            obs_rate = min(abs(p.real) for p in row.poles)
            loop_rate = max(max(abs(p.real) for p in r.poles) for r in served)
            if obs_rate < OBSERVER_MARGIN * loop_rate:
                row = LoopPoles(
                    row.loop,
                    row.axis,
                    row.poles,
                    row.time_constant,
                    row.dt,
                    (
                        *row.warnings,
                        f"observer not faster than the loop it serves "
                        f"({obs_rate:.1f} < {OBSERVER_MARGIN} x {loop_rate:.1f} rad/s)",
                    ),
                )
        result.append(row)
    return result


def any_unstable(rows: list[LoopPoles]) -> bool:
    return any(not r.stable for r in rows)


__all__ = [
    "LoopPoles",
    "any_unstable",
    "attitude_poles",
    "force_observer_poles",
    "loop_report",
    "position_poles",
    "torque_observer_poles",
]
