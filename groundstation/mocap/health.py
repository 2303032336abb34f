"""Per-body mocap health, pure: every time is passed in (``now``, s, on the ingest's clock).

Checks, after Crazyswarm2's mocap monitoring:

- **rate**: samples received in the sliding window ``(now - window, now]`` outside
  ``[rate_min, rate_max] x rate_hz`` (checked once the body has been seen for a whole window);
- **latency**: mean of ``t_rx - t_mocap`` over the window above ``max_latency``, only when the
  mocap stamps and the receive clock are the same clock (``common_clock=True``);
- **dropouts**: gaps in the frame numbers (a body missing from frames); more than
  ``max_dropout`` of the window's frames missing is a warning;
- **tracking lost**: the sample's valid flag is false (or its pose is not finite), or no valid
  sample for ``lost_after`` s;
- **outliers**: a jump from the last accepted pose that implies a speed above ``max_speed`` m/s is
  rejected and counted; ``reacquire_after`` consecutive outliers that agree with each other are
  taken as the body's new position (a real jump, e.g. a body re-identified elsewhere).

:class:`BodyHealth` is LOST until its first valid sample, LOST when tracking is lost, WARN while a
window check fails, else OK. Every change of state appends a :class:`HealthEvent` to
:attr:`BodyHealth.events` (and :meth:`BodyHealth.check` returns the ones it made).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from groundstation.mocap.ingest import BodySample


class HealthState(IntEnum):
    """Ordered: a larger value is worse."""

    OK = 0
    WARN = 1
    LOST = 2


@dataclass(frozen=True)
class HealthConfig:
    rate_hz: float = 100.0
    """Nominal sample rate of one body, Hz (the mocap frame rate)."""
    window: float = 1.0
    """s, sliding window of the rate, dropout, outlier and latency checks."""
    rate_min: float = 0.8
    rate_max: float = 1.2
    max_latency: float | None = 0.05
    """s; None disables the latency check."""
    lost_after: float = 0.5
    """s without a valid sample before the body is LOST."""
    max_speed: float = 10.0
    """m/s; a jump implying more is an outlier."""
    max_dropout: float = 0.1
    """Fraction of the window's frames that may be missing before a warning."""
    reacquire_after: int = 5
    """Consecutive, mutually consistent outliers after which the body is re-anchored there."""
    restart_gap: int = 1000
    """A frame number this far below the last one is a sender restart, not a reordering."""

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and self.window > 0 and self.lost_after > 0):
            raise ValueError(
                f"HealthConfig: rate_hz, window and lost_after must be > 0, got "
                f"{self.rate_hz}, {self.window}, {self.lost_after}"
            )
        if not 0 < self.rate_min <= 1 <= self.rate_max:
            raise ValueError(
                f"HealthConfig: need 0 < rate_min <= 1 <= rate_max, got "
                f"{self.rate_min}, {self.rate_max}"
            )
        if self.max_speed <= 0 or self.reacquire_after < 1:
            raise ValueError(
                f"HealthConfig: max_speed must be > 0 and reacquire_after >= 1, got "
                f"{self.max_speed}, {self.reacquire_after}"
            )


@dataclass(frozen=True, slots=True)
class HealthEvent:
    body: int
    t: float
    old: HealthState
    new: HealthState
    reason: str


@dataclass
class HealthCounters:
    samples: int = 0
    """Samples received (all of them)."""
    accepted: int = 0
    invalid: int = 0
    """Samples with the tracking-valid flag false or a non-finite pose."""
    outliers: int = 0
    dropouts: int = 0
    """Frames missing between received ones."""
    duplicates: int = 0
    """Samples whose frame number was not newer (repeated or reordered): rejected."""
    restarts: int = 0
    reacquired: int = 0
    lost: int = 0
    """Transitions into LOST."""


_EPS = 1e-9


@dataclass
class BodyHealth:
    """Health of one body. Feed every sample to :meth:`update`, call :meth:`check` periodically."""

    body: int
    config: HealthConfig = field(default_factory=HealthConfig)
    common_clock: bool = False
    """True when ``t_rx - t_mocap`` is a latency (both stamps on one clock)."""
    state: HealthState = HealthState.LOST
    reason: str = "no sample yet"
    counters: HealthCounters = field(default_factory=HealthCounters)
    events: list[HealthEvent] = field(default_factory=list)
    last: BodySample | None = None
    """The last accepted sample."""

    def __post_init__(self) -> None:
        self._rx: deque[float] = deque()
        self._drops: deque[tuple[float, int]] = deque()
        self._outl: deque[float] = deque()
        self._lat: deque[tuple[float, float]] = deque()
        self._first_rx: float | None = None
        self._last_frame: int | None = None
        self._last_ok_rx = -math.inf
        self._invalid = False
        self._cand: BodySample | None = None
        self._cand_n = 0

    # --- input -----------------------------------------------------------------------------------

    def update(self, sample: BodySample, now: float, evaluate: bool = True) -> bool:
        """One sample received at ``now``; True if accepted as the body's pose. With
        ``evaluate=False`` the state is not re-evaluated: call :meth:`evaluate` with the same
        ``now`` afterwards (the relay puts a frame's poses first, then books their health)."""
        c = self.counters
        cfg = self.config
        c.samples += 1
        if self._first_rx is None:
            self._first_rx = now
        if self._last_frame is not None:
            gap = sample.frame - self._last_frame
            if gap <= 0:
                if -gap > cfg.restart_gap:
                    c.restarts += 1
                    self.last = None
                else:
                    c.duplicates += 1
                    if evaluate:
                        self._evaluate(now)
                    return False
            elif gap > 1:
                c.dropouts += gap - 1
                self._drops.append((now, gap - 1))
        self._last_frame = sample.frame
        self._rx.append(now)
        if self.common_clock:
            self._lat.append((now, sample.t_rx - sample.t_mocap))
        x, y, z = sample.pos
        if not (sample.valid and math.isfinite(x + y + z)):
            c.invalid += 1
            self._invalid = True
            if evaluate:
                self._evaluate(now)
            return False
        if self._is_outlier(sample, now):
            if evaluate:
                self._evaluate(now)
            return False
        self.last = sample
        self._last_ok_rx = now
        self._invalid = False
        self._cand, self._cand_n = None, 0
        c.accepted += 1
        if evaluate:
            self._evaluate(now)
        return True

    def _jump(self, a: BodySample, b: BodySample) -> bool:
        dt = b.t_mocap - a.t_mocap
        if dt <= 0:
            dt = b.t_rx - a.t_rx
        if dt <= 0:
            return False
        return math.dist(a.pos, b.pos) > self.config.max_speed * dt

    def _is_outlier(self, sample: BodySample, now: float) -> bool:
        ref = self.last
        if ref is None or now - self._last_ok_rx > self.config.lost_after:
            return False  # nothing recent to compare with: (re)acquire
        if not self._jump(ref, sample):
            return False
        self.counters.outliers += 1
        self._outl.append(now)
        if self._cand is not None and not self._jump(self._cand, sample):
            self._cand_n += 1
        else:
            self._cand_n = 1
        self._cand = sample
        if self._cand_n >= self.config.reacquire_after:
            self.counters.reacquired += 1
            return False
        return True

    # --- state -----------------------------------------------------------------------------------

    def evaluate(self, now: float) -> None:
        """The state at ``now`` from what has been received (after ``update(..., False)``)."""
        self._evaluate(now)

    def check(self, now: float) -> list[HealthEvent]:
        """Time-based transitions (rate, silence); returns the events this call made."""
        n = len(self.events)
        self._evaluate(now)
        return self.events[n:]

    def pop_events(self) -> list[HealthEvent]:
        """All events so far, clearing the list."""
        out, self.events = self.events, []
        return out

    def _evict(self, now: float) -> None:
        start = now - self.config.window
        for q in (self._rx, self._outl):
            while q and q[0] <= start:
                q.popleft()
        for qt in (self._drops, self._lat):
            while qt and qt[0][0] <= start:
                qt.popleft()

    def rate(self, now: float) -> float:
        """Samples per second over ``(now - window, now]``."""
        self._evict(now)
        return len(self._rx) / self.config.window

    def latency(self, now: float) -> float | None:
        """Mean latency over the window (s), or None without a common clock or samples."""
        self._evict(now)
        if not self._lat:
            return None
        return sum(v for _, v in self._lat) / len(self._lat)

    def _warnings(self, now: float) -> list[str]:
        cfg = self.config
        self._evict(now)
        out = []
        n = len(self._rx)
        assert self._first_rx is not None
        if now - self._first_rx >= cfg.window - _EPS:
            lo, hi = cfg.rate_min * cfg.rate_hz, cfg.rate_max * cfg.rate_hz
            rate = n / cfg.window
            if n < lo * cfg.window - _EPS:
                out.append(f"rate {rate:.1f} Hz < {cfg.rate_min:.0%} of {cfg.rate_hz:g} Hz")
            elif n > hi * cfg.window + _EPS:
                out.append(f"rate {rate:.1f} Hz > {cfg.rate_max:.0%} of {cfg.rate_hz:g} Hz")
        missing = sum(m for _, m in self._drops)
        if missing and missing > cfg.max_dropout * (missing + n):
            out.append(f"{missing} of {missing + n} frames missing in {cfg.window:g} s")
        if self._outl:
            out.append(f"{len(self._outl)} outliers rejected in {cfg.window:g} s")
        if self.common_clock and cfg.max_latency is not None and self._lat:
            lat = sum(v for _, v in self._lat) / len(self._lat)
            if lat > cfg.max_latency:
                out.append(f"latency {lat * 1e3:.1f} ms > {cfg.max_latency * 1e3:.1f} ms")
        return out

    def _evaluate(self, now: float) -> None:
        if self._first_rx is None:
            return
        self._evict(now)
        age = now - self._last_ok_rx
        if self._invalid:
            new, reason = HealthState.LOST, "tracking lost (valid flag false or pose not finite)"
        elif age > self.config.lost_after:
            what = (
                "no valid sample yet" if self.last is None else f"no valid sample for {age:.2f} s"
            )
            new, reason = HealthState.LOST, what
        else:
            warn = self._warnings(now)
            new, reason = (HealthState.WARN, "; ".join(warn)) if warn else (HealthState.OK, "ok")
        self.reason = reason
        if new is not self.state:
            if new is HealthState.LOST:
                self.counters.lost += 1
            self.events.append(HealthEvent(self.body, now, self.state, new, reason))
            self.state = new


class HealthMonitor:
    """A :class:`BodyHealth` per body id, created on first sight; events gathered in one list."""

    def __init__(self, config: HealthConfig | None = None, common_clock: bool = False) -> None:
        self.config = config or HealthConfig()
        self.common_clock = common_clock
        self.bodies: dict[int, BodyHealth] = {}

    def body(self, body_id: int) -> BodyHealth:
        h = self.bodies.get(body_id)
        if h is None:
            h = self.bodies[body_id] = BodyHealth(body_id, self.config, self.common_clock)
        return h

    def update(self, samples: Iterable[BodySample], now: float) -> list[BodySample]:
        """The accepted ones of ``samples``."""
        return [s for s in samples if self.body(s.body_id).update(s, now)]

    def check(self, now: float) -> list[HealthEvent]:
        out: list[HealthEvent] = []
        for h in self.bodies.values():
            out += h.check(now)
        return out

    def pop_events(self) -> list[HealthEvent]:
        out: list[HealthEvent] = []
        for h in self.bodies.values():
            out += h.pop_events()
        return sorted(out, key=lambda e: (e.t, e.body))
