"""MAVLink into the SITL flight controller: no exception escapes, nothing unsendable comes out.

Messages are built with pymavlink's ``ardupilotmega`` dialect from each message's own field
table (floats with NaN, infinities and float32's extremes; integers biased to the values the
flight controller acts on: its commands, modes, parameter names, its system id), sent through the
wire (packed and decoded, as the SITL receives them) to :meth:`FlightController.handle` in one of
a few states (just booted, navigating, armed in GUIDED, taking off), after a few random messages.
``handle`` is called directly (the SITL runner catches around it), then ``tick``: neither may
raise, every message they return must pack, and the setpoint stays finite. The SITL's decoder
takes random and mutated datagrams without raising, its counts adding up.
"""

from __future__ import annotations

import copy
import functools
import math
from typing import Any

from hypothesis import strategies as st

from groundstation.sitl.codec import Decoder, Encoder, mavlink
from groundstation.sitl.estimator import NavBank
from groundstation.sitl.fc import FlightController
from groundstation.sitl.params import load_vehicle_params
from tests.fuzz.harness import Budget, Tally, budgets, fuzz

M = mavlink
SYSID = 1
HANDLED = sorted(FlightController._handlers)
"""Message ids the flight controller acts on; any other id is counted as unhandled."""
COMMANDS = [
    M.MAV_CMD_COMPONENT_ARM_DISARM,
    M.MAV_CMD_DO_SET_MODE,
    M.MAV_CMD_NAV_TAKEOFF,
    M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_SET_MESSAGE_INTERVAL,
    M.MAV_CMD_GET_MESSAGE_INTERVAL,
    M.MAV_CMD_REQUEST_MESSAGE,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    M.MAV_CMD_SET_EKF_SOURCE_SET,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
]
SPECIAL = [0.0, 1.0, -1.0, 0.5, 2.0, 4.0, 9.0, 21196.0, 100.0, 101.0, 33.0, 245.0, 1e4, -1e4]
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
F32_MAX = 3.4028234663852886e38


@functools.cache
def param_names() -> list[str]:
    p = load_vehicle_params(1)
    return [p.by_index(i).name for i in range(len(p))]  # type: ignore[union-attr]


f32 = st.floats(width=32, allow_nan=True, allow_infinity=True) | st.sampled_from(
    [*SPECIAL, F32_MAX, -F32_MAX, 1e38, math.nan, math.inf, -math.inf]
)


unit_quat = (
    st.tuples(*[st.floats(-1, 1)] * 4)
    .filter(lambda q: sum(x * x for x in q) > 0.01)
    .map(lambda q: [x / math.sqrt(sum(y * y for y in q)) for x in q])
)


def _int(name: str, lo: int, hi: int) -> st.SearchStrategy[int]:
    """An integer field: biased to the values the flight controller compares it with."""
    special = {
        "target_system": [0, SYSID, SYSID, SYSID, 2],
        "target_component": [0, *[M.MAV_COMP_ID_AUTOPILOT1] * 3, 191],
        "command": COMMANDS,
        "custom_mode": [0, 2, 4, 5, 9, 17, 20, 99],
        "base_mode": [0, 1, 81, 209, 255],
        "coordinate_frame": [1, 1, 7, 8, 0],
        "type_mask": [0, 7, 0b111111000, 0b111000111, 0b110111111000, 1 << 7, 255],
        "start_stop": [0, 1, 2],
        "req_stream_id": list(range(13)),
        "param_index": [-1, 0, 5, 72, 73, 1000],
        "child_frame_id": [8, 12, 20, 0],
    }.get(name, [0, 1])
    special = [v for v in special if lo <= v <= hi]
    return (
        _mostly(st.sampled_from(special), st.integers(lo, hi)) if special else st.integers(lo, hi)
    )


def _mostly(usual: st.SearchStrategy[Any], rare: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """``usual`` four times in five, else ``rare``."""
    return st.integers(0, 4).flatmap(lambda k: rare if k == 0 else usual)


def _field(name: str, ftype: str, length: int) -> st.SearchStrategy[Any]:
    if ftype == "char":
        names = st.sampled_from(param_names()).map(str.encode)
        return (names | st.binary(max_size=length or 1)).map(lambda b: b[: length or 1])
    if name == "q" and length == 4:
        return _mostly(unit_quat, st.lists(f32, min_size=4, max_size=4))
    if ftype in ("float", "double"):
        usual = (
            st.floats(0, 1) if name == "thrust" else st.floats(-20, 20) | st.sampled_from(SPECIAL)
        )
        one: st.SearchStrategy[Any] = _mostly(usual, f32)  # one in five extreme
    else:
        one = _int(name, *INT_RANGES[ftype])
    return st.lists(one, min_size=length, max_size=length) if length else one


@functools.cache
def message_strategy(msgid: int) -> st.SearchStrategy[Any]:
    """A message of type ``msgid`` with every field drawn by its type."""
    cls = M.mavlink_map[msgid]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = [_field(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    return st.tuples(*fields).map(lambda args: cls(*args))


OTHER = sorted(set(M.mavlink_map) - set(HANDLED))
messages = st.one_of(
    st.sampled_from(HANDLED).flatmap(message_strategy),
    st.sampled_from(HANDLED).flatmap(message_strategy),
    st.sampled_from(OTHER).flatmap(message_strategy),
)


@functools.cache
def base_fc(state: str) -> tuple[FlightController, float]:
    """A flight controller driven by valid messages to ``state``, and the time there."""
    fc = FlightController(load_vehicle_params(1), NavBank(1), 0, now=0.0)
    now = 0.0
    if state == "boot":
        return fc, now
    for _ in range(25):  # external navigation at 50 Hz: the EKF is healthy
        now += 0.02
        fc.handle(1, M.MAVLink_vision_position_estimate_message(0, 0, 0, -0.06, 0, 0, 1.57), now)
        fc.tick(now)
    if state in ("guided", "takeoff"):
        fc.set_mode(4, now)
        fc.handle(1, M.MAVLink_command_long_message(SYSID, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), now)
        assert fc.armed and fc.mode == 4
    if state == "takeoff":
        fc.handle(1, M.MAVLink_command_long_message(SYSID, 1, 22, 0, 0, 0, 0, 0, 0, 0, 1.5), now)
        assert not fc.landed
    return fc, now


STATES = ("boot", "nav", "guided", "takeoff")


class Wire:
    """A sender's encoder and the SITL's decoder: what ``handle`` gets is what came off the wire."""

    def __init__(self) -> None:
        self.enc = Encoder(255, 190)
        self.dec = Decoder()

    def through(self, msg: Any) -> list[Any]:
        return self.dec.feed(self.enc.encode(msg))


def _check_out(fc: FlightController, out: list[Any], enc: Encoder) -> None:
    assert isinstance(out, list)
    for o in out:
        try:
            enc.encode(o.msg)
        except Exception as e:  # the SITL could not send what it built
            raise AssertionError(f"unsendable {o.msg.get_type()}: {e}") from e
    sp = fc.sp
    vals = [*sp.pos, *sp.vel, *sp.acc, *sp.euler, sp.yaw, sp.thrust, sp.climb]
    assert all(math.isfinite(float(v)) for v in vals), sp


def outcome(before: Any, after: Any, msg: Any) -> str:
    """How the flight controller filed one message (its counters are its reasons)."""
    for name in ("wrong_target", "refused", "unhandled"):
        if getattr(after, name) > getattr(before, name):
            return f"refused:{name}"
    return f"accepted:{msg.get_type()}"


def check_messages(x: tuple[str, list[tuple[Any, int, float]]], tally: Tally) -> None:
    state, sends = x
    fc0, now = base_fc(state)
    fc = copy.deepcopy(fc0)
    wire, enc = Wire(), Encoder(fc.sysid)
    last = "refused:undecodable"
    for msg, link, dt in sends:
        for m in wire.through(msg):
            before = copy.copy(fc.counters)
            out = fc.handle(link, m, now)  # an exception here is a bug
            last = outcome(before, fc.counters, m)
            _check_out(fc, out, enc)
        now += dt
        _check_out(fc, fc.tick(now), enc)
    tally.outcomes[last] += 1


sends = st.lists(
    st.tuples(messages, st.sampled_from([0, 1, 1, 5]), st.sampled_from([0.0, 0.005, 0.02, 0.5])),
    min_size=1,
    max_size=4,
)


@budgets(subset=200)
def test_flight_controller(budget: Budget) -> None:
    for s in STATES:
        base_fc(s)
    fuzz(
        "SITL flight controller",
        budget,
        st.tuples(st.sampled_from(STATES), sends),
        check_messages,
        deadline_ms=10_000,
    )


# --- the SITL's MAVLink decoder ------------------------------------------------------------------


@st.composite
def datagrams(draw: st.DrawFn) -> bytes:
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(st.binary(max_size=300))
    frames = b"".join(
        Encoder(draw(st.integers(1, 255))).encode(m)
        for m in draw(st.lists(messages, min_size=1, max_size=3))
    )
    data = bytearray(frames)
    for _ in range(draw(st.integers(0 if kind == 1 else 1, 4))):
        i = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["flip", "cut", "insert"]))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "cut":
            del data[i:]
            if not data:
                break
        else:
            data[i:i] = draw(st.binary(min_size=1, max_size=4))
    return bytes(data)


def check_datagram(data: bytes, tally: Tally) -> None:
    dec = Decoder()
    msgs = dec.feed(data)
    s = dec.stats
    assert s.frames == len(msgs) and s.bad >= 0 and s.truncated in (0, 1)
    fc, now = base_fc("nav")
    fc = copy.deepcopy(fc)
    for m in msgs:
        _check_out(fc, fc.handle(1, m, now), Encoder(fc.sysid))
    if msgs:
        tally.accepted(f"{min(len(msgs), 3)}_frames")
    else:
        tally.refused("bad" if s.bad else "truncated" if s.truncated else "empty")


@budgets(subset=200)
def test_sitl_decoder(budget: Budget) -> None:
    base_fc("nav")
    fuzz("SITL decoder", budget, datagrams(), check_datagram, deadline_ms=10_000)


# --- what the fuzzer found (fixed in fc.py) ------------------------------------------------------


def test_absurd_navigation_and_origin_leave_the_streams_sendable() -> None:
    """Found by the fuzzer: one VISION_POSITION_ESTIMATE with z = 2 147 484 m (or x = 1e38, or
    an ATT_POS_MOCAP alike) made every later GLOBAL_POSITION_INT unpackable (int32 millimetres),
    one ODOMETRY with vx = vy = 3.4e38 (float32's largest) every VFR_HUD (the ground speed
    overflows float32), and SET_GPS_GLOBAL_ORIGIN took a latitude of 214.7°. Now external
    navigation beyond 10 km (or 10 km/s) and an origin off the globe are refused, and the packed
    integer fields are clamped."""
    vision = M.MAVLink_vision_position_estimate_message
    odometry = M.MAVLink_odometry_message(
        0, 0, 0, 0, 0, 0, [0, 0, 0, 1], F32_MAX, F32_MAX, 0, 0, 0, 0, [0] * 21, [0] * 21, 0, 0, 0
    )
    for state, msg in [
        ("nav", vision(0, 0, 0, 2147484.0, 0, 0, 0)),
        ("nav", vision(0, 1e38, 0, 0, 0, 0, 0)),
        ("boot", odometry),
    ]:
        check_messages((state, [(msg, 1, 0.5)]), Tally("regression"))
    fc = copy.deepcopy(base_fc("boot")[0])
    assert fc.handle(1, odometry, 1.0) == [] and fc.counters.refused == 1
    fc = copy.deepcopy(base_fc("nav")[0])
    origin = M.MAVLink_set_gps_global_origin_message(SYSID, 2**31 - 1, 2**31 - 1, 0)
    assert fc.handle(1, origin, 1.0) == [] and fc.counters.refused == 1
    check_messages(("nav", [(origin, 1, 0.5)]), Tally("regression"))
