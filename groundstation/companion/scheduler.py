"""Fixed-rate loop timing on a monotonic clock with drift compensation, and its statistics.

:class:`RateScheduler` keeps **absolute** deadlines t_k = t_0 + k·T: each wait is computed from
the deadline, not from "now + T", so the time a tick's work takes and the sleep's own lateness
never accumulate (no drift). A tick later than ``max_late_periods`` is an overrun: the missed
deadlines are skipped (counted) and the phase is kept, rather than firing a burst of catch-up ticks.

:class:`PeriodStats` keeps a window of measured periods for p99 |period − T| and the rate.
:class:`Decimator` rate-limits a stream (pose forwarding <= 50 Hz) on the same principle.
All take ``now`` from the caller; :func:`run_loop` is the thin real-time shell (thread + sleep).
The companion's force loop is event-driven instead (steps when the flight controller's input
arrives, :meth:`RateScheduler.sync`), with these deadlines as pacing and fallback
(``groundstation.companion.process``).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np


class RateScheduler:
    def __init__(self, rate_hz: float, start: float, max_late_periods: float = 1.0) -> None:
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        self.period = 1.0 / rate_hz
        self.t0 = start
        self.k = 0
        self.max_late = max_late_periods * self.period
        self.overruns = 0
        self.skipped = 0

    @property
    def next_deadline(self) -> float:
        return self.t0 + (self.k + 1) * self.period

    def wait_time(self, now: float) -> float:
        """Seconds to sleep before the next tick (<= 0: due)."""
        return self.next_deadline - now

    def sync(self, now: float) -> None:
        """An event-driven tick ran at ``now`` (an input arrived): re-anchor the deadlines on it,
        t_0 = now, so the next deadline is one period later. Fallback ticks (:meth:`tick`) keep
        absolute deadlines from there."""
        self.t0 = now
        self.k = 0

    def tick(self, now: float) -> float:
        """Mark the tick due at :attr:`next_deadline` as run at ``now``; return its lateness (s)."""
        deadline = self.next_deadline
        late = now - deadline
        self.k += 1
        if late > self.max_late:
            missed = math.floor(late / self.period)
            self.overruns += 1
            self.skipped += missed
            self.k += missed
        return late


class PeriodStats:
    """Window of tick times → rate and p99 |period − T| (µs)."""

    def __init__(self, period: float, window: int = 2000) -> None:
        self.period = period
        self._periods: deque[float] = deque(maxlen=window)
        self._last: float | None = None

    def add(self, now: float) -> None:
        if self._last is not None:
            self._periods.append(now - self._last)
        self._last = now

    def rate_hz(self) -> float:
        return len(self._periods) / sum(self._periods) if self._periods else 0.0

    def err_p99_us(self) -> float:
        if not self._periods:
            return 0.0
        err = np.abs(np.asarray(self._periods) - self.period)
        return float(np.percentile(err, 99) * 1e6)

    def periods(self) -> np.ndarray:
        return np.asarray(self._periods)


class Decimator:
    """Pass at most ``rate_hz`` on average, never two closer than ``(1 − slack)`` periods."""

    def __init__(self, rate_hz: float, slack: float = 0.1) -> None:
        self.period = 1.0 / rate_hz
        self.min_gap = (1.0 - slack) * self.period
        self._due: float | None = None
        self._last: float = -math.inf
        self.passed = 0
        self.dropped = 0

    def offer(self, now: float) -> bool:
        if self._due is None or now - self._due > self.period:
            self._due = now  # first sample, or after a gap: re-anchor
        if now >= self._due - (self.period - self.min_gap) and now - self._last >= self.min_gap:
            self._due += self.period
            self._last = now
            self.passed += 1
            return True
        self.dropped += 1
        return False


def run_loop(
    rate_hz: float,
    step: Callable[[float, float], None],
    stop: threading.Event,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    spin: float = 0.0,
    on_start: Callable[[RateScheduler], None] | None = None,
) -> RateScheduler:
    """Call ``step(now, dt)`` at absolute deadlines until ``stop`` is set (blocking; use a thread).

    ``spin`` s before each deadline are busy-waited (0: none; costs CPU, trims wake-up jitter).
    """
    sched = RateScheduler(rate_hz, clock())
    if on_start is not None:
        on_start(sched)
    last = sched.t0
    while not stop.is_set():
        wait = sched.wait_time(clock())
        if wait > spin:
            sleep(wait - spin)
        while sched.wait_time(clock()) > 0:
            pass
        now = clock()
        sched.tick(now)
        step(now, now - last)
        last = now
    return sched
