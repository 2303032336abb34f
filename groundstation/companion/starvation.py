"""The companion's own timing check (issue 12, "a starved machine is a fault too").

A companion computer shares its CPU. When other work starves it, the force loop (eq. 22 with the
observer, eq. 25) runs late and on old state, and flying on like that once ended with a drone two
metres off its reference. :class:`StarvationWatch` measures, over a sliding window, the force
loop's rate and the age of the flight-controller state each step used; past the limits for
``after`` s the companion is **starved**: it says so (an event, a telemetry flag) and the station
holds the team (trigger ``companion_starved``); without a station its setpoints go stale and it
holds on its own. Pure: the caller passes ``now`` (monotonic s) into both methods.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class StarvationLimits:
    min_rate_fraction: float = 0.75
    """Starved below this fraction of the nominal force-loop rate."""
    max_state_age: float = 0.030
    """s: starved when the 90th percentile of the state's age at use is above this (the flight
    controller streams its state at 400 Hz: a fresh one is < 3 ms old)."""
    window: float = 0.5
    """s of steps the rate and the ages are measured over."""
    after: float = 0.5
    """s the limits must be exceeded before the companion reports itself starved (and as long
    within them before it reports recovery)."""


class StarvationWatch:
    """Sliding-window force-loop rate and state age → starved or not, with hysteresis in time."""

    def __init__(self, rate_hz: float, limits: StarvationLimits | None = None) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.limits = limits or StarvationLimits()
        self._steps: deque[tuple[float, float]] = deque(
            maxlen=int(4 * self.rate_hz * self.limits.window) + 16
        )  # room for bursts of event-driven steps above the nominal rate
        self.starved = False
        self.reason = ""
        self._since: float | None = None
        """Since when the measurement has disagreed with :attr:`starved`."""
        self.episodes = 0

    def step(self, now: float, state_age: float) -> None:
        """One force-loop step at ``now`` that used a state ``state_age`` s old (any thread)."""
        self._steps.append((now, state_age))

    def measure(self, now: float) -> tuple[float, float]:
        """(rate Hz, 90th-percentile state age s) over the last window (rate 0: no step)."""
        lo = now - self.limits.window
        recent = [a for t, a in list(self._steps) if lo < t <= now]
        if not recent:
            return 0.0, float("inf")
        recent.sort()
        return len(recent) / self.limits.window, recent[int(0.9 * (len(recent) - 1))]

    def check(self, now: float, active: bool = True) -> str | None:
        """Evaluate at ``now``; returns a sentence when the verdict changes, else None.
        ``active``: the loop is meant to be running (controlling); otherwise nothing is judged
        and a starved verdict clears."""
        lim = self.limits
        if not active:
            self._since = None
            if self.starved:
                self.starved, self.reason = False, ""
                return "not controlling: timing no longer judged"
            return None
        rate, age = self.measure(now)
        why = []
        if rate < lim.min_rate_fraction * self.rate_hz:
            why.append(
                f"force loop {rate:.0f} Hz < {lim.min_rate_fraction:.0%} of {self.rate_hz:g}"
            )
        if age > lim.max_state_age:
            age_txt = "no state" if age == float("inf") else f"{1e3 * age:.0f} ms"
            why.append(f"state {age_txt} old at use (p90) > {1e3 * lim.max_state_age:.0f} ms")
        bad = bool(why)
        if bad == self.starved:
            self._since = None
            if bad:
                self.reason = "; ".join(why)
            return None
        if self._since is None:
            self._since = now
        if now - self._since < lim.after:
            return None
        self._since = None
        self.starved = bad
        if bad:
            self.episodes += 1
            self.reason = "; ".join(why)
            return f"starved: {self.reason}"
        self.reason = ""
        return f"timing recovered: force loop {rate:.0f} Hz, state {1e3 * age:.1f} ms old (p90)"
