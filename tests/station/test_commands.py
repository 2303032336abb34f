"""Commands are retried with the same sequence number until acked or past their deadline."""

from __future__ import annotations

from groundstation.bus import codec as c
from groundstation.station.commands import CommandTracker


def test_retries_with_the_same_seq_until_the_ack() -> None:
    tr = CommandTracker(retry=0.25, deadline=5.0)
    p = tr.submit(2, c.Command(c.CommandCode.ARM), 0.0)
    sends = []
    for k in range(5):
        send, expired = tr.due(k * 0.25)
        assert not expired
        sends += [(s.drone, s.seq) for s in send]
    assert sends == [(2, p.seq)] * 5
    out = tr.on_ack(2, c.Ack(p.seq, c.CommandCode.ARM, 0), 1.1)
    assert out is not None and out.ok and out.copies == 5
    assert abs(out.latency - 1.1) < 1e-12
    assert tr.due(2.0) == ([], [])
    # a duplicate ack (the companion answers each copy) is not a second outcome
    assert tr.on_ack(2, c.Ack(p.seq, c.CommandCode.ARM, 0), 1.2) is None
    assert tr.stats.acked == 1 and tr.stats.unmatched_acks == 1


def test_deadline_gives_a_timeout_outcome() -> None:
    tr = CommandTracker(retry=0.25, deadline=1.0)
    tr.submit(1, c.Command(c.CommandCode.LAND), 0.0)
    t, expired = 0.0, []
    while not expired:
        _, expired = tr.due(t)
        t += 0.05
    assert expired[0].result is None and not expired[0].ok
    assert "not acknowledged (4 copies)" in expired[0].describe()
    assert tr.stats.timeouts == 1 and not tr.pending


def test_sequence_numbers_per_drone_and_ack_must_match_code() -> None:
    tr = CommandTracker()
    a = tr.submit(1, c.Command(c.CommandCode.ARM), 0.0)
    b = tr.submit(1, c.Command(c.CommandCode.TAKEOFF, 0.5), 0.0)
    d = tr.submit(2, c.Command(c.CommandCode.ARM), 0.0)
    assert (a.seq, b.seq, d.seq) == (0, 1, 0)
    assert tr.on_ack(1, c.Ack(b.seq, c.CommandCode.ARM, 0), 0.1) is None  # wrong code
    out = tr.on_ack(1, c.Ack(b.seq, c.CommandCode.TAKEOFF, 4), 0.1)
    assert out is not None and not out.ok and "refused (MAV_RESULT 4)" in out.describe()
