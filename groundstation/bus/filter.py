"""Receiver-side filtering: drop malformed, stale, replayed and reordered messages, counting why.

Pure logic on an injected clock. One :class:`SequenceFilter` per subscribed key (per sender): it
remembers the last accepted ``(seq, stamp_ns)`` and a window of recently seen sequence numbers.

Rules for a message with header (seq, stamp) against the last accepted (s0, t0):

- ``now − stamp > max_age`` → *stale*; ``stamp − now > max_future`` → *future* (clock trouble);
- seq seen recently (in the window, or == s0) → *replayed*;
- stamp < t0, or seq < s0 with stamp <= t0 → *reordered* (older than what we already used);
- seq < s0 with stamp > t0 → the sender restarted (its seq began again at 0): accepted, counted;
- otherwise accepted; a gap in seq counts the missing messages as *lost*.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field

from groundstation.bus.codec import Body, CodecError, Header, decode


@dataclass
class FilterStats:
    accepted: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    """Reasons: stale, future, replayed, reordered, malformed:<ErrorClass>, wrong_source."""
    restarts: int = 0
    lost: int = 0

    @property
    def total_dropped(self) -> int:
        return sum(self.dropped.values())


class SequenceFilter:
    """Accepts only fresh, new, in-order messages of one sender."""

    def __init__(
        self,
        max_age: float | None = 0.5,
        max_future: float = 0.5,
        window: int = 64,
        clock_ns: Callable[[], int] = time.time_ns,
        expect_src: int | None = None,
    ) -> None:
        self.max_age_ns = None if max_age is None else int(max_age * 1e9)
        self.max_future_ns = int(max_future * 1e9)
        self.expect_src = expect_src
        self._clock = clock_ns
        self._seen: deque[int] = deque(maxlen=window)
        self._seen_set: set[int] = set()
        self.last_seq: int | None = None
        self.last_stamp: int | None = None
        self.stats = FilterStats()

    def _drop(self, reason: str) -> bool:
        self.stats.dropped[reason] += 1
        return False

    def _remember(self, seq: int) -> None:
        if len(self._seen) == self._seen.maxlen:
            self._seen_set.discard(self._seen[0])
        self._seen.append(seq)
        self._seen_set.add(seq)

    def fresh(self, h: Header) -> bool:
        """Source and age checks only (drops counted as in :meth:`accept`), leaving the sequence
        state alone: for a receiver that answers a known message's repeat idempotently."""
        if self.expect_src is not None and h.src != self.expect_src:
            return self._drop("wrong_source")
        now = self._clock()
        if self.max_age_ns is not None and now - h.stamp_ns > self.max_age_ns:
            return self._drop("stale")
        if h.stamp_ns - now > self.max_future_ns:
            return self._drop("future")
        return True

    def accept(self, h: Header) -> bool:
        """True if the message should be used; otherwise the reason is counted."""
        if not self.fresh(h):
            return False
        s0, t0 = self.last_seq, self.last_stamp
        if s0 is not None and t0 is not None:
            if h.seq == s0 or (h.seq in self._seen_set and h.stamp_ns <= t0):
                return self._drop("replayed")
            if h.stamp_ns < t0:
                return self._drop("reordered")
            if h.seq < s0:
                if h.stamp_ns <= t0:
                    return self._drop("reordered")
                self.stats.restarts += 1
                self._seen.clear()
                self._seen_set.clear()
            elif h.seq > s0 + 1:
                self.stats.lost += h.seq - s0 - 1
        self.last_seq, self.last_stamp = h.seq, h.stamp_ns
        self._remember(h.seq)
        self.stats.accepted += 1
        return True

    def feed(self, data: bytes, expect: type | None = None) -> tuple[Header, Body] | None:
        """Decode and filter raw bytes: the message, or None (reason counted)."""
        try:
            h, body = decode(data, expect)
        except CodecError as exc:
            self._drop(f"malformed:{type(exc).__name__}")
            return None
        return (h, body) if self.accept(h) else None
