"""Bus messages: the codec decodes a fully valid message or raises CodecError; the sequence filter
never raises and its counts add up.

Frames are random bytes, valid frames of every type (encoded from random bodies, or random bodies
of the exact size under a valid header) and those mutated: bits flipped, bytes set, truncated,
extended, another type's header. A decoded message must be fully valid: finite floats, known
enums, a unit quaternion, and encode back to a frame that decodes to the same message.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Any

from hypothesis import strategies as st

from groundstation.bus import codec as c
from groundstation.bus.filter import SequenceFilter
from tests.fuzz.harness import Budget, Tally, budgets, fuzz

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(f32, f32, f32)
u8, u32 = st.integers(0, 255), st.integers(0, 2**32 - 1)


@st.composite
def unit_quat(draw: st.DrawFn) -> tuple[float, float, float, float]:
    q = draw(st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(x * x for x in q) > 0.01))
    n = math.sqrt(sum(x * x for x in q))
    return tuple(x / n for x in q)  # type: ignore[return-value]


BODIES = st.one_of(
    st.builds(c.Pose, vec3, unit_quat()),
    st.builds(c.Setpoint, vec3, vec3, vec3, f32, f32, u8),
    st.builds(
        c.Telemetry,
        vec3,
        vec3,
        vec3,
        vec3,
        vec3,
        f32,
        f32,
        f32,
        f32,
        f32,
        f32,
        f32,
        u32,
        u32,
        u8,
        st.sampled_from(c.SupervisorState),
        st.integers(-128, 127),
    ),
    st.builds(c.Observer, vec3, vec3, f32),
    st.builds(
        c.Event,
        st.integers(0, 7),
        st.sampled_from(c.EventCode),
        st.text(max_size=80),
        st.sampled_from(c.EventSource),
    ),
    st.builds(c.Command, st.sampled_from(c.CommandCode), f32, f32, f32),
    st.builds(c.Ack, u32, st.sampled_from(c.CommandCode), u8),
)
"""Valid bodies of the types this test knows (a newer type is covered by ``sized_frames``)."""


@st.composite
def encoded(draw: st.DrawFn) -> bytes:
    body = draw(BODIES)
    return c.encode(
        body, src=draw(u8), seq=draw(u32), stamp_ns=draw(st.integers(-(2**63), 2**63 - 1))
    )


@st.composite
def sized_frames(draw: st.DrawFn) -> bytes:
    """A valid header of any type (every MsgType) and a random body of the exact size."""
    t = draw(st.sampled_from(list(c.MsgType)))
    head = c.HEADER.pack(c.MAGIC, int(t), 1, draw(u8), draw(u32), draw(st.integers(0, 2**62)))
    body = draw(st.binary(min_size=c.SIZES[t] - c.HEADER_SIZE, max_size=c.SIZES[t] - c.HEADER_SIZE))
    if t is c.MsgType.EVENT:
        text = draw(st.binary(max_size=c.MAX_TEXT + 5))
        body = body[:-1] + bytes([min(len(text), 255)]) + text
    return head + body


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(encoded() | sized_frames()))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["flip", "set", "cut", "extend", "retype"]))
        i = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and data:
            data[i] = draw(u8)
        elif op == "cut":
            del data[i:]
        elif op == "extend":
            data += draw(st.binary(min_size=1, max_size=8))
        elif op == "retype" and len(data) > 1:
            data[1] = draw(st.sampled_from([int(t) for t in c.MsgType] + [0, 9, 255]))
    return bytes(data)


frames = st.one_of(st.binary(max_size=300), encoded(), sized_frames(), mutated(), mutated())


def _values(x: Any) -> list[Any]:
    """Every scalar inside a message (dataclass fields, tuples flattened)."""
    if dataclasses.is_dataclass(x):
        return [v for f in dataclasses.fields(x) for v in _values(getattr(x, f.name))]
    if isinstance(x, tuple):
        return [v for e in x for v in _values(e)]
    return [x]


def check_frame(x: tuple[bytes, type | None], tally: Tally) -> None:
    data, expect = x
    try:
        h, body = c.decode(data, expect)
    except c.CodecError as e:
        tally.refused(type(e).__name__)
        return
    assert expect is None or type(body) is expect
    magic, t, version, src, seq, stamp = c.HEADER.unpack_from(data)
    assert (magic, h.type, h.version, h.src, h.seq, h.stamp_ns) == (
        c.MAGIC,
        t,
        version,
        src,
        seq,
        stamp,
    )
    for v in _values(body):
        assert not isinstance(v, float) or math.isfinite(v), (data, body)
    for f in dataclasses.fields(body):
        tp = f.type if isinstance(f.type, type) else getattr(c, str(f.type), None)
        if isinstance(tp, type) and issubclass(tp, enum.Enum):
            assert isinstance(getattr(body, f.name), tp), (f.name, body)
    if isinstance(body, c.Pose):
        assert abs(math.sqrt(sum(q * q for q in body.quat)) - 1.0) <= 1e-3
    again = c.encode(body, src=h.src, seq=h.seq, stamp_ns=h.stamp_ns)
    assert c.decode(again) == (h, body), (data, again)
    tally.accepted(h.type.name)


TYPES = [None] * 6 + [c.Pose, c.Setpoint, c.Command, c.Event, c.Telemetry]


@budgets(subset=400)
def test_codec_decode(budget: Budget) -> None:
    fuzz(
        "bus codec",
        budget,
        st.tuples(frames, st.sampled_from(TYPES)),
        check_frame,
        deadline_ms=1000,
    )


# --- the sequence filter -------------------------------------------------------------------------


SEQ_STEPS = (1, 1, 1, 0, -1, 7, None)
"""How the next sequence number follows the last: +1 mostly, a repeat, one back, a gap, or any."""
arrivals = st.lists(
    st.tuples(
        st.sampled_from([0, 1_000_000, 20_000_000, 600_000_000]) | st.integers(-(2**40), 2**40),
        st.sampled_from([3, 3, 3, 0, 7]) | u8,
        st.sampled_from(SEQ_STEPS),
        u32,
        st.sampled_from([0, -1_000_000, 400_000_000, -600_000_000]) | st.integers(-(2**62), 2**62),
    ),
    min_size=1,
    max_size=40,
)
"""(clock step ns, src, seq step, a random seq, stamp - now ns): mostly a sane stream, with
restarts, replays, reordering, gaps, clock jumps, foreign sources and absurd values."""


def check_filter(x: tuple[list[tuple], float | None, int | None, bool], tally: Tally) -> None:
    events, max_age, expect_src, as_bytes = x
    now = [1_700_000_000_000_000_000]
    flt = SequenceFilter(max_age=max_age, clock_ns=lambda: now[0], expect_src=expect_src)
    last: tuple[int, int] | None = None
    calls = 0
    seq = events[0][3]
    for step, src, dseq, any_seq, off in events:
        seq = any_seq if dseq is None else (seq + dseq) % 2**32
        now[0] += step
        stamp = max(-(2**63), min(2**63 - 1, now[0] + off))
        h = c.Header(c.MsgType.SETPOINT, 1, src, seq, stamp)
        if as_bytes:
            got = flt.feed(c.encode(c.Setpoint((0.0, 0.0, 1.0)), src=src, seq=seq, stamp_ns=stamp))
            ok = got is not None
        else:
            ok = flt.accept(h)
        calls += 1
        assert isinstance(ok, bool)
        if ok:
            assert expect_src is None or src == expect_src
            assert max_age is None or now[0] - stamp <= max_age * 1e9 + 1
            assert stamp - now[0] <= 0.5e9 + 1
            if last is not None:
                assert stamp >= last[1] and seq != last[0], (last, seq, stamp)
                assert seq > last[0] or stamp > last[1]  # older seq: only a restart, newer stamp
            last = (seq, stamp)
    st_ = flt.stats
    assert st_.accepted + st_.total_dropped == calls, st_
    assert (
        st_.lost >= 0
        and 0 <= st_.restarts <= st_.accepted
        and all(n > 0 for n in st_.dropped.values())
    )
    if st_.accepted:
        tally.accepted()
    else:  # every message of the stream dropped: file it under the commonest reason
        tally.refused(st_.dropped.most_common(1)[0][0])


@budgets(subset=300)
def test_sequence_filter(budget: Budget) -> None:
    inputs = st.tuples(
        arrivals,
        st.sampled_from([0.5, None, 0.0, 5.0]),
        st.sampled_from([None, 3]),
        st.booleans(),
    )
    fuzz("sequence filter", budget, inputs, check_filter, deadline_ms=2000)
