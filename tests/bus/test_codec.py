import math
import random
import struct

import pytest

from groundstation.bus import codec as c
from groundstation.bus import keys as k

SAMPLES = [
    c.Pose((1.0, -2.0, 1.8), (0.7071067811865476, 0.0, 0.0, 0.7071067811865476)),
    c.Setpoint((-0.75, -2.0, 1.8), (0.0, 0.5, 0.0), (0.0, 0.1, 0.0), 0.25, 12.5, 1),
    c.Telemetry(
        (1.0, 2.0, 3.0),
        (0.1, 0.2, 0.3),
        (0.01, -0.02, 1.5),
        (0.5, -0.5, -9.8),
        (1.0, 2.0, 3.1),
        9.3,
        0.465,
        399.8,
        120.0,
        15.9,
        0.02,
        0.003,
        3,
        4,
        11,
        c.SupervisorState.TRACKING,
        87,
    ),
    c.Observer((0.1, -0.2, -1.0), (0.01, 0.02, 0.0), 8.0),
    c.Event(4, c.EventCode.STATUSTEXT, "PreArm: ünïcødé ok", c.EventSource.FLIGHT_CONTROLLER),
    c.Event(6, c.EventCode.FC_LINK_UP),
    c.Command(c.CommandCode.TAKEOFF, 1.8),
    c.Ack(42, c.CommandCode.ARM, 0),
    c.SimTime(12_345_000_000, 7_000_000_000),
    c.SimTime(5_000_000),
    c.PoseFrame(
        (
            c.FrameBody(1, (1.0, -2.0, 1.8), (0.7071067811865476, 0.0, 0.0, 0.7071067811865476)),
            c.FrameBody(30, (0.5, 0.25, 0.0)),
            c.FrameBody(101, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), valid=False),
        ),
        123_456,
    ),
    c.PoseFrame(()),
]


def _close(a, b):
    if hasattr(a, "__slots__") and type(a) is type(b):
        return all(_close(getattr(a, n), getattr(b, n)) for n in a.__slots__)
    if isinstance(a, tuple):
        return all(_close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)
    return a == b


@pytest.mark.parametrize("body", SAMPLES, ids=lambda b: type(b).__name__)
def test_round_trip(body):
    data = c.encode(body, src=3, seq=7, stamp_ns=1_700_000_000_123_456_789)
    h, out = c.decode(data, type(body))
    assert h == c.Header(c._TYPE_OF[type(body)], 1, 3, 7, 1_700_000_000_123_456_789)
    assert type(out) is type(body)
    for name in body.__slots__:
        assert _close(getattr(body, name), getattr(out, name)), name


@pytest.mark.parametrize("body", SAMPLES, ids=lambda b: type(b).__name__)
def test_wrong_version_truncated_oversize(body):
    data = c.encode(body, src=1, seq=0, stamp_ns=0)
    bad = bytearray(data)
    bad[2] = 2
    with pytest.raises(c.VersionError, match="version 2"):
        c.decode(bytes(bad))
    for n in (0, 5, c.HEADER_SIZE, len(data) - 1):
        with pytest.raises(c.SizeError):
            c.decode(data[:n])
    with pytest.raises(c.SizeError, match="oversize"):
        c.decode(data + b"\0")


def test_wrong_type_magic_unknown_type():
    data = c.encode(SAMPLES[0], src=1, seq=0, stamp_ns=0)
    with pytest.raises(c.WrongTypeError, match="POSE"):
        c.decode(data, c.Setpoint)
    with pytest.raises(c.BadMagicError):
        c.decode(b"\x00" + data[1:])
    with pytest.raises(c.UnknownTypeError):
        c.decode(data[:1] + b"\x63" + data[2:])
    # a pose-sized frame relabelled as a setpoint is refused on size, not misread
    with pytest.raises(c.SizeError):
        c.decode(data[:1] + bytes([c.MsgType.SETPOINT]) + data[2:])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_refused_both_ways(bad):
    with pytest.raises(c.NonFiniteError):
        c.encode(c.Setpoint((0.0, bad, 0.0)), src=0, seq=0, stamp_ns=0)
    good = c.encode(c.Setpoint((0.0, 1.0, 0.0)), src=0, seq=0, stamp_ns=0)
    forged = good[: c.HEADER_SIZE + 4] + struct.pack("<f", bad) + good[c.HEADER_SIZE + 8 :]
    with pytest.raises(c.NonFiniteError):
        c.decode(forged)


def test_field_domain_errors():
    with pytest.raises(c.FieldError):  # f32 overflow
        c.encode(c.Pose((1e39, 0.0, 0.0)), src=0, seq=0, stamp_ns=0)
    data = bytearray(c.encode(c.Pose((0.0, 0.0, 0.0)), src=0, seq=0, stamp_ns=0))
    struct.pack_into("<f", data, c.HEADER_SIZE + 12, 2.0)  # |q| = 2
    with pytest.raises(c.FieldError, match="norm"):
        c.decode(bytes(data))
    cmd = bytearray(c.encode(c.Command(c.CommandCode.ARM), src=0, seq=0, stamp_ns=0))
    cmd[c.HEADER_SIZE] = 200
    with pytest.raises(c.FieldError, match="unknown code"):
        c.decode(bytes(cmd))
    with pytest.raises(c.FieldError, match="sim time"):
        c.encode(c.SimTime(-1), src=0, seq=0, stamp_ns=0)
    st = bytearray(c.encode(c.SimTime(10), src=0, seq=0, stamp_ns=0))
    struct.pack_into("<q", st, c.HEADER_SIZE + 8, -5)
    with pytest.raises(c.FieldError, match="mission_ns -5"):
        c.decode(bytes(st))
    ev = bytearray(c.encode(c.Event(3, c.EventCode.STATUSTEXT, "ab"), src=0, seq=0, stamp_ns=0))
    ev[-1] = 0xFF
    with pytest.raises(c.FieldError, match="UTF-8"):
        c.decode(bytes(ev))


def test_event_text_limit_never_cuts_code_point():
    data = c.encode(c.Event(6, c.EventCode.STATUSTEXT, "é" * 150), src=0, seq=0, stamp_ns=0)
    _, ev = c.decode(data)
    assert ev.text == "é" * 100 and len(data) == c.SIZES[c.MsgType.EVENT] + 200


def test_random_garbage_never_decodes_to_garbage():
    rng = random.Random(5)
    valid = [c.encode(b, src=1, seq=1, stamp_ns=1) for b in SAMPLES]
    for _ in range(5000):
        if rng.random() < 0.5:
            blob = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 130)))
        else:
            blob = bytearray(rng.choice(valid))
            for _ in range(rng.randrange(1, 4)):
                blob[rng.randrange(len(blob))] = rng.getrandbits(8)
            blob = bytes(blob)
        try:
            h, body = c.decode(blob)
        except c.CodecError:
            continue
        # anything accepted is a valid message: it re-encodes (finite, in range) to itself
        again = c.encode(body, src=h.src, seq=h.seq, stamp_ns=h.stamp_ns)
        assert c.decode(again) == (h, body)
        assert len(again) == len(blob)


def test_stamper_counts():
    s = c.Stamper(2, clock_ns=lambda: 99)
    a, b = s.encode(SAMPLES[0]), s.encode(SAMPLES[0])
    assert c.decode(a)[0].seq == 0 and c.decode(b)[0].seq == 1 and c.decode(b)[0].stamp_ns == 99


def test_keys_build_and_parse():
    assert k.pose_key("alpha", 2) == "gs/alpha/drone/2/pose"
    assert k.team_wildcard("alpha", "telemetry") == "gs/alpha/drone/*/telemetry"
    assert k.parse_drone_key("gs/alpha/drone/2/setpoint") == k.DroneKey("alpha", 2, k.Kind.SETPOINT)
    for fn in (k.pose_key, k.setpoint_key, k.telemetry_key, k.observer_key, k.event_key,
               k.command_key, k.ack_key):  # fmt: skip
        key = fn("t-1", 255)
        assert k.parse_drone_key(key).drone == 255
    for bad_team in ("", "a/b", "*", "a b", "$x"):
        with pytest.raises(k.BusKeyError):
            k.pose_key(bad_team, 1)
    for bad_id in (0, 256, -1, True, 1.0):
        with pytest.raises(k.BusKeyError):
            k.pose_key("t", bad_id)
    for bad in ("gs/t/drone/01/pose", "gs/t/drone/1/nope", "x/t/drone/1/pose", "gs/t/drone/1"):
        with pytest.raises(k.BusKeyError):
            k.parse_drone_key(bad)


def test_pose_frame_limits_and_a_valid_body_needs_a_unit_quaternion():
    many = c.PoseFrame(tuple(c.FrameBody(i, (0.0, 0.0, 0.0)) for i in range(1001)))
    with pytest.raises(c.FieldError, match="1001 bodies > 1000"):
        c.encode(many, src=0, seq=0, stamp_ns=0)
    with pytest.raises(c.NonFiniteError, match="body 4"):
        c.encode(c.PoseFrame((c.FrameBody(4, (math.nan, 0.0, 0.0)),)), src=0, seq=0, stamp_ns=0)
    bad_q = c.PoseFrame((c.FrameBody(2, (0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0)),))
    with pytest.raises(c.FieldError, match="quaternion norm"):
        c.decode(c.encode(bad_q, src=0, seq=0, stamp_ns=0))
    one = c.PoseFrame((c.FrameBody(2, (0.0, 0.0, 0.0)),))
    data = bytearray(c.encode(one, src=0, seq=0, stamp_ns=0))
    data[c.HEADER_SIZE + 4 : c.HEADER_SIZE + 6] = (1001).to_bytes(2, "little")
    with pytest.raises(c.FieldError, match="1001 bodies"):
        c.decode(bytes(data))
    data[c.HEADER_SIZE + 4 : c.HEADER_SIZE + 6] = (2).to_bytes(2, "little")
    with pytest.raises(c.SizeError, match="truncated"):
        c.decode(bytes(data))
