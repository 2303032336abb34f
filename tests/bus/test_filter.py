from groundstation.bus import codec as c
from groundstation.bus.filter import SequenceFilter


class Clock:
    def __init__(self) -> None:
        self.t = 10_000_000_000

    def __call__(self) -> int:
        return self.t


def H(seq: int, stamp: int, src: int = 1) -> c.Header:
    return c.Header(c.MsgType.SETPOINT, 1, src, seq, stamp)


def test_in_order_accepted_and_losses_counted():
    clk = Clock()
    f = SequenceFilter(clock_ns=clk)
    for s in (0, 1, 2, 5):
        assert f.accept(H(s, clk.t + s))
    assert f.stats.accepted == 4 and f.stats.lost == 2 and f.stats.total_dropped == 0


def test_replayed_reordered_stale_future_counted():
    clk = Clock()
    f = SequenceFilter(max_age=0.5, max_future=0.1, clock_ns=clk)
    t = clk.t
    assert f.accept(H(10, t))
    assert f.accept(H(11, t + 1000))
    assert not f.accept(H(11, t + 1000))  # exact replay
    assert not f.accept(H(10, t))  # replay of an older one
    assert not f.accept(H(9, t - 5))  # reordered: older, never seen
    assert not f.accept(H(12, t + 500))  # newer seq but older stamp
    assert not f.accept(H(13, t - 600_000_000))  # stale
    assert not f.accept(H(14, t + 200_000_000))  # from the future
    d = f.stats.dropped
    assert (d["replayed"], d["reordered"], d["stale"], d["future"]) == (2, 2, 1, 1)
    assert f.last_seq == 11


def test_sender_restart_accepted():
    clk = Clock()
    f = SequenceFilter(clock_ns=clk)
    assert f.accept(H(500, clk.t))
    clk.t += 1_000_000
    assert f.accept(H(0, clk.t))  # new process: seq from 0, newer stamp
    assert f.stats.restarts == 1
    assert f.accept(H(1, clk.t + 1))


def test_malformed_and_wrong_source():
    clk = Clock()
    f = SequenceFilter(clock_ns=clk, expect_src=0)
    good = c.encode(c.Setpoint((0.0, 0.0, 1.0)), src=0, seq=0, stamp_ns=clk.t)
    assert f.feed(good, c.Setpoint) is not None
    assert f.feed(good[:-1]) is None
    assert f.feed(b"\xa7\x02\x09" + good[3:]) is None
    assert (
        f.feed(c.encode(c.Pose((0.0, 0.0, 0.0)), src=0, seq=1, stamp_ns=clk.t), c.Setpoint) is None
    )
    assert f.feed(c.encode(c.Setpoint((0.0, 0.0, 0.0)), src=4, seq=2, stamp_ns=clk.t)) is None
    d = f.stats.dropped
    assert d["malformed:SizeError"] == 1 and d["malformed:VersionError"] == 1
    assert d["malformed:WrongTypeError"] == 1 and d["wrong_source"] == 1
