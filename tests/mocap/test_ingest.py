"""Ingest: axis conversion, NatNetSource (parsing, counting, real loopback UDP unicast and
multicast), BusPoseSource (decoding, counting, a real zenoh session)."""

from __future__ import annotations

import asyncio
import math
import random
import socket
import struct
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from groundstation.bus import codec as c
from groundstation.bus import keys
from groundstation.bus.session import AsyncBus, BusConfig, open_session
from groundstation.mocap import natnet as n
from groundstation.mocap.ingest import (
    BodySample,
    BusPoseSource,
    NatNetSource,
    check_axis,
    pos_from_enu,
    pos_to_enu,
    quat_from_enu,
    quat_to_enu,
)

DATA = Path(__file__).parent / "data"
pytestmark = pytest.mark.timeout(120)  # a hang fails; a busy machine does not

M = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Motive Y-up → ENU, as documented in ingest.py."""


def rot(q_wxyz) -> np.ndarray:
    w, x, y, z = q_wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --- axes ----------------------------------------------------------------------------------------


def test_motive_up_is_enu_z_and_a_turn_about_it_is_a_yaw() -> None:
    assert pos_to_enu("yup", (0.0, 1.0, 0.0)) == (0.0, 0.0, 1.0)
    assert pos_to_enu("yup", (2.0, 0.0, 3.0)) == (2.0, -3.0, 0.0)
    theta = 0.7
    q_m = (0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2))  # about Motive's y, (x, y, z, w)
    q = quat_to_enu("yup", q_m)
    assert q == pytest.approx((math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2)))
    yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    assert yaw == pytest.approx(theta)
    assert quat_to_enu("yup", (0.0, 0.0, 0.0, 1.0)) == (1.0, 0.0, 0.0, 0.0)  # level stays level


def test_yup_mapping_is_a_proper_rotation_of_world_and_body() -> None:
    assert np.linalg.det(M) == pytest.approx(1.0)
    rng = np.random.default_rng(7)
    for _ in range(50):
        qm = rng.normal(size=4)
        qm /= np.linalg.norm(qm)  # (x, y, z, w)
        p = tuple(rng.normal(size=3))
        assert np.allclose(pos_to_enu("yup", p), M @ p)
        r_m = rot((qm[3], qm[0], qm[1], qm[2]))
        r_enu = rot(quat_to_enu("yup", tuple(qm)))
        assert np.allclose(r_enu, M @ r_m @ M.T)  # handedness preserved: det +1
        assert np.linalg.det(r_enu) == pytest.approx(1.0)
        for axis in ("yup", "zup"):
            assert np.allclose(pos_from_enu(axis, pos_to_enu(axis, p)), p)
            assert np.allclose(quat_from_enu(axis, quat_to_enu(axis, tuple(qm))), qm)
    assert pos_to_enu("zup", (1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)
    assert quat_to_enu("zup", (0.1, 0.2, 0.3, 0.9)) == (0.9, 0.1, 0.2, 0.3)
    with pytest.raises(ValueError, match="mocap axis must be one of zup, yup, got 'xup'"):
        check_axis("xup")


# --- NatNetSource: parsing and counting ----------------------------------------------------------


def split(blob: bytes) -> list[bytes]:
    out, off = [], 0
    while off < len(blob):
        (size,) = struct.unpack_from("<H", blob, off + 2)
        out.append(blob[off : off + 4 + size])
        off += 4 + size
    return out


def test_feed_recorded_motive_packets() -> None:
    src = NatNetSource(version=(4, 1), clock=lambda: 42.0)
    assert src.feed((DATA / "motive21_serverinfo_packet_v3.bin").read_bytes()) == []
    assert src.version == (3, 0) and src.server_info is not None
    assert src.feed((DATA / "motive21_modeldef_packet_v3.bin").read_bytes()) == []
    assert src.names == {2: "RaceQuad"}
    frames = split((DATA / "motive21_natnet30_frames_162734-162741.bin").read_bytes())
    (s,) = src.feed(frames[0])
    raw = n.parse_frame(frames[0], (3, 0)).rigid_bodies[0]
    assert (s.body_id, s.name, s.valid, s.frame, s.t_rx) == (2, "RaceQuad", True, 162734, 42.0)
    assert s.pos == (raw.pos[0], -raw.pos[2], raw.pos[1])
    qx, qy, qz, qw = raw.quat
    assert s.quat == pytest.approx((qw, qx, -qz, qy), abs=1e-6)
    assert math.isclose(math.fsum(v * v for v in s.quat), 1.0, rel_tol=1e-12)
    assert s.t_mocap == pytest.approx(1356.117, abs=1e-3)
    assert s.mean_error == pytest.approx(0.0005152203)
    assert src.stats.frames == 1 and src.stats.last_frame == 162734 and src.stats.malformed == {}


def test_feed_counts_malformed_by_reason_and_flags_untracked_bodies() -> None:
    src = NatNetSource(version=(3, 0))
    pkt = (DATA / "natnet_py_frame_v30.bin").read_bytes()
    samples = src.feed(pkt)
    assert [(s.body_id, s.valid) for s in samples] == [(1, True), (2, False), (101, True)]
    assert src.stats.invalid == 1
    assert src.feed(pkt[:-1]) == [] and src.feed(b"\x07") == []
    assert src.feed(n.encode_message(55)) == []
    assert src.feed(n.encode_message(n.NAT_KEEPALIVE)) == []
    assert src.stats.malformed == {"truncated": 2, "unknown_message": 1}
    assert src.stats.ignored == 1 and src.stats.packets == 5
    nan = n.RigidBody(9, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 1)
    zero_q = n.RigidBody(10, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), 0.0, 1)
    got = src.feed(n.encode_frame(n.FrameOfData(1, (nan, zero_q)), (3, 0)))
    assert [(s.valid, s.pos, s.quat) for s in got] == [
        (False, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    ] * 2
    with pytest.raises(ValueError, match=r"'10\.0\.0\.1' is not a multicast group address"):
        NatNetSource(multicast="10.0.0.1")
    with pytest.raises(n.NatNetError, match=r"bitstream 2\.9 not supported"):
        NatNetSource(version=(2, 9))


# --- NatNetSource over real loopback sockets ----------------------------------------------------


def frame_packet(k: int, version=(4, 1)) -> bytes:
    bodies = (
        n.RigidBody(1, (0.5, 1.0, -2.0), (0.0, 0.0, 0.0, 1.0), 0.001, 1),
        n.RigidBody(2, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0),
    )
    return n.encode_frame(n.FrameOfData(k, bodies, 0.01 * k), version)


async def _receive(src: NatNetSource, send: Callable[[bytes], None], count: int) -> list:
    """``count`` frames, each sent once the previous one was delivered (a receiver keeping up:
    every frame is relayed), then a malformed datagram."""
    got: list[list[BodySample]] = []
    await src.start(got.append)
    try:
        for k in range(count):
            send(frame_packet(k))
            deadline = time.monotonic() + 5.0
            while len(got) <= k and time.monotonic() < deadline:
                await asyncio.sleep(0.001)
        send(b"garbage!")
        deadline = time.monotonic() + 5.0
        while src.stats.packets < count + 1 and time.monotonic() < deadline:
            await asyncio.sleep(0.01)
    finally:
        src.close()
    return got


def test_unicast_udp_on_loopback() -> None:
    clock = iter(range(1000, 2000))
    src = NatNetSource("127.0.0.1", 0, clock=lambda: float(next(clock)))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    assert src.address == ("127.0.0.1", 0)  # not bound yet
    try:
        got = asyncio.run(_receive(src, lambda d: tx.sendto(d, src.address), 20))
    finally:
        tx.close()
    assert len(got) == 20 and all(len(b) == 2 for b in got)
    assert [b[0].frame for b in got] == list(range(20))
    assert got[3][0].pos == (0.5, 2.0, 1.0) and got[3][0].valid and not got[3][1].valid
    assert [b[0].t_rx for b in got] == [float(t) for t in range(1000, 1020)]
    assert src.stats.malformed == {"truncated": 1}  # b"garbage!": its header claims 25202 bytes
    assert src.stats.stale_skipped == 0


def test_a_burst_of_queued_frames_relays_only_the_newest() -> None:
    """A receiver that fell behind (the loop starved while the mocap went on sending) finds many
    frames waiting in its socket: it reads them all and relays only the newest, counting the
    others as stale_skipped (not parsed); a model definition in the burst is still taken in, and
    a newest frame that does not parse falls back to the one before it."""
    rng = random.Random(7)
    clock = iter(range(1000, 2000))
    src = NatNetSource("127.0.0.1", 0, clock=lambda: float(next(clock)))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    md = n.encode_modeldef({1: "drone1"}, (4, 1))
    counts = [rng.randrange(5, 60) for _ in range(3)]

    async def main() -> list[list[BodySample]]:
        got: list[list[BodySample]] = []
        await src.start(got.append)
        try:
            k = 0
            for burst, m in enumerate(counts):  # the loop does not run while a burst is sent
                for _ in range(m):
                    tx.sendto(frame_packet(k), src.address)
                    k += 1
                    if burst == 1 and k == counts[0] + 3:
                        tx.sendto(md, src.address)
                if burst == 2:  # the newest is truncated: the one before it is relayed
                    tx.sendto(frame_packet(k)[:-7], src.address)
                deadline = time.monotonic() + 5.0
                while len(got) <= burst and time.monotonic() < deadline:
                    await asyncio.sleep(0.01)
                await asyncio.sleep(0.05)
        finally:
            src.close()
        return got

    try:
        got = asyncio.run(main())
    finally:
        tx.close()
    ends = [sum(counts[: b + 1]) - 1 for b in range(3)]
    assert [b[0].frame for b in got] == ends  # one delivery per burst: its newest frame
    assert src.stats.frames == 3 and src.stats.drains >= 3
    assert src.stats.stale_skipped == sum(counts) - 3
    assert src.stats.malformed == {"truncated": 1}
    assert src.names == {1: "drone1"} and got[1][0].name == "drone1"
    assert src.stats.packets == sum(counts) + 2  # every datagram counted, the model def too


def _multicast_works(group: str, port: int) -> str | None:
    """None if a datagram sent to ``group`` on lo comes back, else why not."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        rx.bind((group, port))
        mreq = socket.inet_aton(group) + socket.inet_aton("127.0.0.1")
        rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        rx.settimeout(1.0)
        _multicast_sender(tx)
        tx.sendto(b"probe", (group, port))
        rx.recv(16)
        return None
    except OSError as exc:
        return f"{type(exc).__name__}: {exc}"
    finally:
        rx.close()
        tx.close()


def _multicast_sender(tx: socket.socket) -> None:
    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)  # never leaves the host
    tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)


def test_multicast_udp_on_loopback() -> None:
    group = "239.255.42.99"
    port = random.Random().randrange(30000, 60000)
    why = _multicast_works(group, port)
    if why is not None:
        pytest.skip(f"multicast to {group} on lo does not work in this sandbox ({why})")
    src = NatNetSource(port=port, multicast=group, interface="127.0.0.1")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    _multicast_sender(tx)
    try:
        got = asyncio.run(_receive(src, lambda d: tx.sendto(d, (group, port)), 10))
    finally:
        tx.close()
    assert [b[0].frame for b in got] == list(range(10))
    assert src.stats.packets == 11


def test_bind_error_names_the_address() -> None:
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]

    async def main() -> None:
        await NatNetSource("127.0.0.1", port).start(lambda s: None)

    try:
        with pytest.raises(OSError, match=f"NatNetSource: cannot receive on 127.0.0.1:{port}"):
            asyncio.run(main())
    finally:
        busy.close()


def test_callback_errors_are_counted_not_raised() -> None:
    src = NatNetSource()

    def boom(samples: list[BodySample]) -> None:
        raise RuntimeError("consumer bug")

    src._on_samples = boom
    src._received(frame_packet(1))
    assert src.stats.callback_errors == 1 and src.stats.frames == 1


# --- BusPoseSource ------------------------------------------------------------------------------


def pose_bytes(src: int, seq: int, stamp_ns: int, pos=(1.0, 2.0, 3.0)) -> bytes:
    return c.encode(c.Pose(pos, (1.0, 0.0, 0.0, 0.0)), src=src, seq=seq, stamp_ns=stamp_ns)


def test_bus_pose_feed_and_errors() -> None:
    src = BusPoseSource(cfg=BusConfig(), team="t1", clock=lambda: 99.0)
    s = src.feed(keys.pose_key("t1", 2), pose_bytes(2, 17, 5_000_000_000))
    assert s == BodySample(
        2, "drone2", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), True, -1.0, 17, 5.0, 99.0
    )
    p = src.feed(keys.payload_pose_key("t1", 1), pose_bytes(0, 3, 1_000_000_000))
    assert p is not None and (p.body_id, p.name, p.frame) == (101, "payload1", 3)
    assert src.feed("gs/t1/drone/x/pose", pose_bytes(2, 1, 0)) is None
    assert src.feed("gs/t1/payload/01/pose", pose_bytes(0, 1, 0)) is None
    assert src.feed(keys.pose_key("t1", 2), b"\x00" * 44) is None
    assert src.feed(keys.pose_key("t1", 2), pose_bytes(3, 1, 0)) is None
    sp = c.encode(
        c.Setpoint((0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.0, 0.0), src=0, seq=0, stamp_ns=0
    )
    assert src.feed(keys.pose_key("t1", 2), sp) is None
    assert src.stats.malformed == {
        "bad_key": 2,
        "BadMagicError": 1,
        "wrong_source": 1,
        "WrongTypeError": 1,
    }
    assert src.stats.samples == 2
    with pytest.raises(ValueError, match=r"exactly one of bus= \(AsyncBus\) or cfg="):
        BusPoseSource()


def test_bus_pose_source_on_a_zenoh_session() -> None:
    """Poses put on a local zenoh session reach the source's subscription on the loop."""

    async def main() -> list[BodySample]:
        session = open_session(BusConfig())  # no endpoints: a private peer
        bus = AsyncBus(session)
        src = BusPoseSource(bus, team="t1")
        got: list[BodySample] = []
        await src.start(got.extend)
        try:
            for k in range(5):
                bus.publish(keys.pose_key("t1", 1), pose_bytes(1, k, time.time_ns()))
                bus.publish(keys.payload_pose_key("t1", 1), pose_bytes(0, k, time.time_ns()))
                bus.publish(keys.setpoint_key("t1", 1), b"not for us")
                await asyncio.sleep(0.01)
            deadline = time.monotonic() + 5.0
            while len(got) < 10 and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
        finally:
            src.close()
            bus.close()
        return got

    got = asyncio.run(main())
    assert sorted((s.body_id, s.frame) for s in got) == [(b, k) for b in (1, 101) for k in range(5)]
    assert all(0 <= s.t_rx - s.t_mocap < 1.0 for s in got)  # one clock: a latency


def test_natnet_latency_from_the_hi_res_stamps() -> None:
    """(transmit − mid-exposure) / the server's clock frequency, once the server has said it."""
    from groundstation.mocap import natnet
    from groundstation.mocap.ingest import NatNetSource

    src = NatNetSource(clock=lambda: 5.0)
    frame = natnet.FrameOfData(
        frame=7,
        rigid_bodies=(natnet.RigidBody(1, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.001, 1),),
        stamp_mid_exposure=1_000_000,
        stamp_data_received=1_000_000,
        stamp_transmit=1_120_000,
    )
    data = natnet.encode_frame(frame, version=(4, 1))
    assert src.feed(data)[0].latency == -1.0  # no clock frequency yet
    src.server_info = natnet.ServerInfo("Motive", (3, 0, 0, 0), (4, 1, 0, 0), 10_000_000)
    s = src.feed(data)[0]
    assert s.latency == pytest.approx(0.012)
    assert s.pos == pytest.approx((0.0, 0.0, 1.0))
