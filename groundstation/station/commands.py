"""Commands that are never silently lost: numbered, re-sent with the same sequence number until
acknowledged or past their deadline. Pure: time passed in; the shell encodes and publishes.

As skybrush's MAVLink driver does, the pending entry exists *before* the first copy goes out, so
an ack can never arrive unmatched. The companion treats a repeated sequence number as the same
command (it answers again with the same ack and does not act twice), so re-sending is safe.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from groundstation.bus import codec as c

RETRY_S = 0.25
"""s between copies of an unacknowledged command."""
DEADLINE_S = 5.0
"""s after which an unacknowledged command is given up (reported as a timeout)."""
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5


@dataclass
class Pending:
    drone: int
    seq: int
    command: c.Command
    t_first: float
    deadline: float
    next_send: float
    copies: int = 0
    tag: str = ""
    """What the command is for (a sequence step), for logs."""


@dataclass(frozen=True)
class Outcome:
    """A command's end: acked (``result`` = MAV_RESULT) or timed out (``result`` None)."""

    drone: int
    seq: int
    code: c.CommandCode
    result: int | None
    copies: int
    latency: float
    tag: str = ""

    @property
    def ok(self) -> bool:
        return self.result == MAV_RESULT_ACCEPTED

    def describe(self) -> str:
        if self.result is None:
            return f"drone {self.drone}: {self.code.name} not acknowledged ({self.copies} copies)"
        if self.ok:
            return f"drone {self.drone}: {self.code.name} accepted"
        return f"drone {self.drone}: {self.code.name} refused (MAV_RESULT {self.result})"


@dataclass
class CommandStats:
    sent: int = 0
    copies: int = 0
    acked: int = 0
    refused: int = 0
    timeouts: int = 0
    unmatched_acks: int = 0


@dataclass
class CommandTracker:
    """Sequence numbers per drone, the pending commands and their retries."""

    retry: float = RETRY_S
    deadline: float = DEADLINE_S
    pending: dict[tuple[int, int], Pending] = field(default_factory=dict)
    stats: CommandStats = field(default_factory=CommandStats)
    per_drone_retries: dict[int, int] = field(default_factory=dict)
    _seq: dict[int, int] = field(default_factory=dict)

    def submit(
        self,
        drone: int,
        command: c.Command,
        now: float,
        deadline: float | None = None,
        tag: str = "",
    ) -> Pending:
        """Register a command (sent by the next :meth:`due` call, at once)."""
        seq = self._seq.get(drone, 0)
        self._seq[drone] = (seq + 1) & 0xFFFFFFFF
        p = Pending(drone, seq, command, now, now + (deadline or self.deadline), now, tag=tag)
        self.pending[(drone, seq)] = p
        self.stats.sent += 1
        return p

    def due(self, now: float) -> tuple[list[Pending], list[Outcome]]:
        """Copies to send now, and the commands that passed their deadline (dropped)."""
        send, expired = [], []
        for key, p in list(self.pending.items()):
            if now >= p.deadline:
                del self.pending[key]
                self.stats.timeouts += 1
                expired.append(
                    Outcome(p.drone, p.seq, p.command.code, None, p.copies, now - p.t_first, p.tag)
                )
            elif now >= p.next_send:
                p.copies += 1
                p.next_send = now + self.retry
                self.stats.copies += 1
                if p.copies > 1:
                    self.per_drone_retries[p.drone] = self.per_drone_retries.get(p.drone, 0) + 1
                send.append(p)
        return send, expired

    def on_ack(self, drone: int, ack: c.Ack, now: float) -> Outcome | None:
        """An ack from ``drone``: the outcome of its command, or None (unknown or duplicate)."""
        p = self.pending.get((drone, ack.cmd_seq))
        if p is None or p.command.code != ack.code:
            self.stats.unmatched_acks += 1
            return None
        if ack.result == MAV_RESULT_IN_PROGRESS:
            return None
        del self.pending[(drone, ack.cmd_seq)]
        if ack.result == MAV_RESULT_ACCEPTED:
            self.stats.acked += 1
        else:
            self.stats.refused += 1
        return Outcome(drone, ack.cmd_seq, ack.code, ack.result, p.copies, now - p.t_first, p.tag)

    def cancel(self, pred: Callable[[Pending], bool] = lambda p: True) -> int:
        """Drop pending commands (e.g. a superseded sequence); returns how many."""
        keys = [k for k, p in self.pending.items() if pred(p)]
        for k in keys:
            del self.pending[k]
        return len(keys)


@dataclass
class Batch:
    """One command sent to several drones; done when every drone's outcome is in."""

    code: c.CommandCode
    drones: tuple[int, ...]
    outcomes: dict[int, Outcome] = field(default_factory=dict)

    @property
    def done(self) -> bool:
        return len(self.outcomes) == len(self.drones)

    @property
    def ok(self) -> bool:
        return self.done and all(o.ok for o in self.outcomes.values())

    def failures(self) -> list[str]:
        return [o.describe() for o in self.outcomes.values() if not o.ok]
