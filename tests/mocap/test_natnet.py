"""NatNet parser and encoder: packets recorded from Motive and made by other implementations,
round trips for 3.0/3.1/4.0/4.1, every error path, and a cross-check with the `natnet` package."""

from __future__ import annotations

import contextlib
import random
import re
import struct
from dataclasses import replace
from pathlib import Path

import pytest

from groundstation.mocap import natnet as n

DATA = Path(__file__).parent / "data"
VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1)]


def read(name: str) -> bytes:
    return (DATA / name).read_bytes()


def split_packets(blob: bytes) -> list[bytes]:
    """Concatenated packets → packets (each header gives its payload length)."""
    out, off = [], 0
    while off < len(blob):
        (size,) = struct.unpack_from("<H", blob, off + 2)
        out.append(blob[off : off + 4 + size])
        off += 4 + size
    return out


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


MOTIVE_FRAMES = split_packets(read("motive21_natnet30_frames_162734-162741.bin"))


# --- recorded from Motive 2.1 (NatNet 3.0) ------------------------------------------------------


def test_motive_frame_values_asserted_by_python_natnet() -> None:
    """The values mje-nz/python_natnet's test_parse_mocapframe_packet_v3 asserts."""
    f = n.parse_frame(MOTIVE_FRAMES[0], (3, 0))
    assert f.frame == 162734
    assert f.marker_sets == ()
    assert len(f.rigid_bodies) == 1
    rb = f.rigid_bodies[0]
    assert rb.id == 2
    assert rb.pos == pytest.approx((0.1744466, 1.4471314, -0.7343040))
    assert rb.quat == pytest.approx((-0.05459423, 0.5099482, 0.04370357, -0.8573577))
    assert rb.mean_error == pytest.approx(0.0005152203)
    assert rb.tracking_valid
    assert f.skeletons == () and f.force_plates == () and f.devices == ()
    lm = f.labeled_markers
    assert len(lm) == 6
    assert (lm[0].model_id, lm[0].marker_id, lm[0].params) == (2, 1, 10)
    assert lm[0].pos == pytest.approx((0.1272162, 1.5050275, -0.8858284))
    assert lm[0].size == pytest.approx(0.02143982)
    assert lm[0].residual == pytest.approx(0.0002074828)
    assert (lm[5].model_id, lm[5].marker_id, lm[5].params) == (0, 50007, 18)
    assert lm[5].pos == pytest.approx((0.1708117, 1.5076591, -0.8402346))
    assert lm[5].residual == pytest.approx(0.0005593782)
    assert (f.timecode, f.timecode_sub) == (0, 0)
    assert f.timestamp == pytest.approx(1356.117, abs=1e-3)
    assert f.stamp_mid_exposure == 1416497730518
    assert f.stamp_data_received == 1416497745808
    assert f.stamp_transmit == 1416497748722
    assert f.params == 0 and not f.is_recording and not f.tracked_models_changed


def _sampleclient_frames() -> dict[int, dict]:
    """OptiTrack SampleClient's printout of the same frames: id → what it printed."""
    out: dict[int, dict] = {}
    cur: dict = {}
    lines = (DATA / "motive21_sampleclient_162734-162741.txt").read_text().splitlines()
    for i, line in enumerate(lines):
        if m := re.match(r"FrameID : (\d+)", line):
            cur = out.setdefault(int(m[1]), {"bodies": []})
        elif m := re.match(r"Timestamp : ([\d.]+)", line):
            cur["timestamp"] = float(m[1])
        elif m := re.match(r"Other Markers \[Count=(\d+)\]", line):
            cur["other"] = int(m[1])
        elif m := re.match(r"Labeled Markers \[Count=(\d+)\]", line):
            cur["labeled"] = int(m[1])
        elif m := re.match(r"Rigid Body \[ID=(\d+)\s+Error=[\d.]+\s+Valid=(\d)\]", line):
            values = [float(v) for v in lines[i + 2].split()]
            cur["bodies"].append((int(m[1]), bool(int(m[2])), values))
    return out


def test_motive_frames_agree_with_optitrack_sampleclient() -> None:
    printed = _sampleclient_frames()
    assert len(MOTIVE_FRAMES) == 8 and len(printed) == 8
    for pkt in MOTIVE_FRAMES:
        f = n.parse_frame(pkt, (3, 0))
        p = printed[f.frame]
        assert f.timestamp == pytest.approx(p["timestamp"], abs=0.0051)
        assert len(f.unlabeled_markers) == p["other"]
        assert len(f.labeled_markers) == p["labeled"]
        assert [(b.id, b.tracking_valid) for b in f.rigid_bodies] == [
            (i, v) for i, v, _ in p["bodies"]
        ]
        for b, (_, _, values) in zip(f.rigid_bodies, p["bodies"], strict=True):
            assert (*b.pos, *b.quat) == pytest.approx(values, abs=0.0051)
    frames = [n.parse_frame(p, (3, 0)).frame for p in MOTIVE_FRAMES]
    assert frames == list(range(162734, 162742))


def test_motive_frame_parses_the_same_as_3_1_and_is_refused_as_4_1() -> None:
    pkt = MOTIVE_FRAMES[3]
    assert n.parse_frame(pkt, (3, 1)) == n.parse_frame(pkt, (3, 0))
    with pytest.raises(n.NatNetError) as e:  # 4.1 would read a count as a section size
        n.parse_frame(pkt, (4, 1))
    assert e.value.reason == "bad_size"


def test_motive_occluded_frame_values_asserted_by_python_natnet() -> None:
    f = n.parse_frame(read("motive21_mocapframe_packet_occluded_v3.bin"), (3, 0))
    assert f.frame == 269007
    assert [b.id for b in f.rigid_bodies] == [7]
    assert [m.name for m in f.marker_sets] == ["FakeTree", "all"]
    expected = [
        (-0.1684834212064743, 0.2831866443157196, 0.4908055067062378),
        (-0.13990189135074615, 0.4736242890357971, 0.4416866898536682),
        (-0.12027807533740997, 0.18182460963726044, 0.462637722492218),
        (-0.24141907691955566, 0.2144920825958252, 0.4675152003765106),
        (-0.10057533532381058, 0.26159632205963135, 0.49067628383636475),
    ]
    assert list(f.marker_sets[0].markers) == expected
    # marker 1 is missing from the labeled markers (that is what python_natnet works around)
    assert [(m.model_id, m.marker_id) for m in f.labeled_markers] == [(7, k) for k in (2, 3, 4, 5)]
    assert [m.pos for m in f.labeled_markers] == expected[1:]


def test_motive_modeldef_and_server_info() -> None:
    md = n.parse_modeldef(read("motive21_modeldef_packet_v3.bin"), (3, 0))
    assert md.rigid_body_names() == {"RaceQuad": 2}
    assert md.rigid_body_ids() == {2: "RaceQuad"}
    rb = md.rigid_bodies[0]
    assert (rb.parent_id, rb.offset, rb.marker_count) == (-1, (0.0, 0.0, 0.0), 5)
    assert [(m.name, m.marker_names) for m in md.marker_sets] == [
        ("RaceQuad", ("Marker1", "Marker2", "Marker3", "Marker4", "Marker5")),
        ("all", tuple(f"RaceQuad_{k}" for k in range(1, 6))),
    ]
    info = n.parse_server_info(read("motive21_serverinfo_packet_v3.bin"))
    assert info == n.ServerInfo(
        "Motive", (2, 1, 0, 0), (3, 0, 0, 0), 3312787, 1511, True, "239.255.42.99"
    )
    assert info.version == (3, 0)
    assert isinstance(
        n.parse_packet(read("motive21_serverinfo_packet_v3.bin"), (4, 1)), n.ServerInfo
    )


def test_encoder_reproduces_motive_bytes() -> None:
    """Our encoder writes what Motive wrote, byte for byte (3.0)."""
    for pkt in [*MOTIVE_FRAMES, read("motive21_mocapframe_packet_occluded_v3.bin")]:
        assert n.encode_frame(n.parse_frame(pkt, (3, 0)), (3, 0)) == pkt


# --- made by jeguzzi/natnet_py's encoder (3.0, 4.0) ----------------------------------------------


@pytest.mark.parametrize(("name", "version"), [("v30", (3, 0)), ("v30", (3, 1)), ("v40", (4, 0))])
def test_natnet_py_frame(name: str, version: tuple[int, int]) -> None:
    pkt = read(f"natnet_py_frame_{name}.bin")
    f = n.parse_frame(pkt, version)
    assert f.frame == 4242
    assert [(b.id, b.tracking_valid) for b in f.rigid_bodies] == [
        (1, True),
        (2, False),
        (101, True),
    ]
    b = f.rigid_bodies[0]
    assert b.pos == (0.5, 1.25, -2.0)
    assert b.quat == pytest.approx((0.0, 0.38268343, 0.0, 0.92387953))
    assert b.mean_error == pytest.approx(0.0004)
    assert f.marker_sets[0].name == "drone1" and len(f.marker_sets[0].markers) == 2
    assert f.unlabeled_markers == ((9.0, 8.0, 7.0),)
    assert f.skeletons[0].id == 7 and f.skeletons[0].rigid_bodies[0].id == 7 << 16 | 1
    m = f.labeled_markers[0]
    assert (m.model_id, m.marker_id, m.params) == (1, 3, 10)
    assert f.force_plates == (n.AnalogDevice(5, ((1.0, 2.0), (3.0,))),)
    assert f.devices == (n.AnalogDevice(6, ((4.0, 5.0, 6.0),)),)
    assert (f.timecode, f.timecode_sub, f.timestamp) == (0x01020304, 5, 12.345678901234)
    assert (f.stamp_mid_exposure, f.stamp_data_received, f.stamp_transmit) == (
        1_000_000,
        1_000_500,
        1_001_000,
    )
    assert f.tracked_models_changed and not f.is_recording
    assert (f.precision_secs, f.precision_frac) == (0, 0)
    assert n.encode_frame(f, version) == pkt  # and our encoder writes the same bytes


@pytest.mark.parametrize(("name", "version"), [("v30", (3, 0)), ("v40", (4, 0))])
def test_natnet_py_modeldef_and_server_info(name: str, version: tuple[int, int]) -> None:
    md = n.parse_modeldef(read(f"natnet_py_modeldef_{name}.bin"), version)
    assert md.rigid_body_names() == {"drone1": 1, "payload1": 101}
    assert md.rigid_bodies[0].marker_count == 2
    assert md.marker_sets[0].marker_names == ("m1", "m2")
    assert md.skeletons[0].name == "walker" and md.skeletons[0].bones[0].name == "hip"
    assert md.skipped == 1  # the camera
    info = n.parse_server_info(read("natnet_py_serverinfo_v40.bin"))
    assert (info.app_name, info.app_version, info.version) == ("natnet_py", (1, 2, 3, 4), (4, 0))
    assert (info.clock_frequency, info.data_port, info.multicast_group) == (
        10_000_000,
        1511,
        "239.255.42.99",
    )


def test_4_0_frame_with_precision_timestamp_as_the_python_sdk_sample_reads_it() -> None:
    pkt = read("natnet_py_frame_v40.bin")
    cut = len(pkt) - 6  # before params and end tag
    body = pkt[4:cut] + struct.pack("<II", 77, 88) + pkt[cut:]
    f = n.parse_frame(struct.pack("<HH", 7, len(body)) + body, (4, 0))
    assert (f.precision_secs, f.precision_frac, f.frame) == (77, 88, 4242)


# --- round trips ---------------------------------------------------------------------------------


def _full_frame() -> n.FrameOfData:
    def rb(i: int, valid: bool) -> n.RigidBody:
        return n.RigidBody(
            i, (f32(0.1 * i), f32(-0.2), f32(3.5)), (0.0, 0.0, 0.5, 0.75), 0.25, int(valid)
        )

    marker = n.LabeledMarker(2 << 16 | 4, (0.5, 0.25, 0.125), 0.0625, 10, 0.5)
    return n.FrameOfData(
        frame=123456,
        rigid_bodies=(rb(1, True), rb(2, False), rb(101, True)),
        timestamp=98.7654321,
        marker_sets=(n.MarkerSet("drone1", ((1.0, 2.0, 3.0),)), n.MarkerSet("all", ())),
        unlabeled_markers=((4.0, 5.0, 6.0), (7.0, 8.0, 9.0)),
        skeletons=(n.Skeleton(3, (rb(3 << 16 | 1, True),)),),
        assets=(n.Asset(9, (rb(900, True),), (marker,)),),
        labeled_markers=(marker, marker._replace(id=17, params=0x12)),
        force_plates=(n.AnalogDevice(1, ((1.0, 2.0), ())),),
        devices=(n.AnalogDevice(2, ((3.0,),)),),
        timecode=0xDEADBEEF,
        timecode_sub=7,
        stamp_mid_exposure=2**40 + 1,
        stamp_data_received=2**40 + 2,
        stamp_transmit=2**63 + 3,
        precision_secs=1_700_000_000,
        precision_frac=123456789,
        params=0x03,
    )


@pytest.mark.parametrize("version", VERSIONS)
def test_round_trip_every_section(version: tuple[int, int]) -> None:
    f = _full_frame()
    pkt = n.encode_frame(f, version)
    got = n.parse_frame(pkt, version)
    want = f if version >= (4, 1) else replace(f, assets=(), precision_secs=0, precision_frac=0)
    assert got == want
    assert isinstance(n.parse_packet(pkt, version), n.FrameOfData)
    assert n.encode_frame(got, version) == pkt


@pytest.mark.parametrize("version", VERSIONS)
def test_round_trip_modeldef(version: tuple[int, int]) -> None:
    pkt = n.encode_modeldef({1: "drone1", 2: "drone2", 101: "payload1"}, version)
    md = n.parse_modeldef(pkt, version)
    assert md.rigid_body_ids() == {1: "drone1", 2: "drone2", 101: "payload1"}
    info = n.encode_server_info("sitl", (0, 1, 0, 0), (*version, 0, 0), 10**7, 1511)
    assert n.parse_server_info(info).version == version


# --- cross-check with the `natnet` package's parser (Tim Schneider, MIT) -------------------------


@pytest.mark.parametrize("version", VERSIONS)
def test_cross_check_with_natnet_package(version: tuple[int, int]) -> None:
    nn = pytest.importorskip("natnet", reason="the `natnet` package is in the test extra")
    from natnet.data_frame import DataFrame
    from natnet.packet_buffer import PacketBuffer

    packets = [n.encode_frame(_full_frame(), version)]
    if version < (4, 1):
        packets += [MOTIVE_FRAMES[0], read("natnet_py_frame_v30.bin")]
    for pkt in packets:
        ours = n.parse_frame(pkt, version)
        theirs = DataFrame.read_from_buffer(PacketBuffer(pkt[4:]), nn.Version(*version))
        assert theirs.prefix.frame_number == ours.frame
        assert [
            (b.id_num, b.pos, b.rot, b.marker_error, b.tracking_valid) for b in theirs.rigid_bodies
        ] == [(b.id, b.pos, b.quat, b.mean_error, b.tracking_valid) for b in ours.rigid_bodies]
        assert [s.id_num for s in theirs.skeletons] == [s.id for s in ours.skeletons]
        assert [(m.id_num, m.pos, m.param) for m in theirs.labeled_markers] == [
            (m.id, m.pos, m.params) for m in ours.labeled_markers
        ]
        assert [d.channel_arrays for d in theirs.devices] == [d.channels for d in ours.devices]
        if version < (4, 1):  # it does not read 4.1's precision timestamp, so its suffix is off
            s = theirs.suffix
            assert (s.timestamp, s.stamp_camera_mid_exposure, s.stamp_transmit, s.param) == (
                ours.timestamp,
                ours.stamp_mid_exposure,
                ours.stamp_transmit,
                ours.params,
            )
        else:
            assert [a.asset_id for a in theirs.assets] == [a.id for a in ours.assets]


# --- errors --------------------------------------------------------------------------------------


def _err(fn, *args) -> n.NatNetError:
    with pytest.raises(n.NatNetError) as e:
        fn(*args)
    assert isinstance(e.value, ValueError)
    assert f"(at byte {e.value.offset})" in str(e.value)
    return e.value


def _packet(msg_id: int, body: bytes) -> bytes:
    return struct.pack("<HH", msg_id, len(body)) + body


def _rigid_frame(version: tuple[int, int], n_bodies: int = 1) -> bytes:
    rbs = tuple(
        n.RigidBody(i, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.0, 1) for i in range(n_bodies)
    )
    return n.encode_frame(n.FrameOfData(5, rbs, 1.0), version)


def test_header_errors() -> None:
    e = _err(n.parse_frame, b"\x07\x00", (4, 1))
    assert (e.reason, e.offset) == ("truncated", 0) and "shorter than its header" in str(e)
    pkt = _rigid_frame((4, 1))
    e = _err(n.parse_frame, pkt[:-1], (4, 1))
    assert (e.reason, e.offset) == ("truncated", 2)
    assert f"header says {len(pkt) - 4} payload bytes, got {len(pkt) - 5}" in str(e)
    e = _err(n.parse_frame, pkt + b"\0", (4, 1))
    assert e.reason == "oversize"
    e = _err(n.parse_frame, read("motive21_modeldef_packet_v3.bin"), (3, 0))
    assert e.reason == "wrong_message" and "message id 5 is not NAT_FRAMEOFDATA (7)" in str(e)
    e = _err(n.parse_modeldef, pkt, (4, 1))
    assert e.reason == "wrong_message"
    e = _err(n.parse_server_info, pkt)
    assert e.reason == "wrong_message"
    e = _err(n.parse_packet, _packet(55, b""), (4, 1))
    assert (e.reason, e.offset) == ("unknown_message", 0) and "unknown message id 55" in str(e)
    assert n.parse_packet(_packet(n.NAT_KEEPALIVE, b""), (4, 1)) == n.OtherMessage(10, b"")


def test_version_errors() -> None:
    e = _err(n.parse_frame, _rigid_frame((4, 1)), (2, 9))
    assert e.reason == "unsupported_version" and "bitstream 2.9 not supported" in str(e)
    e = _err(n.parse_frame, _rigid_frame((4, 1)), "4.1")
    assert e.reason == "bad_version"
    with pytest.raises(n.NatNetError, match=r"4\.2 not supported"):
        n.encode_frame(n.FrameOfData(1), (4, 2))


def test_count_errors() -> None:
    pkt = bytearray(_rigid_frame((3, 0)))
    at = 4 + 4 + 4 + 4  # header, frame number, marker set count, unlabeled count → body count
    struct.pack_into("<i", pkt, at, -1)
    e = _err(n.parse_frame, bytes(pkt), (3, 0))
    assert (e.reason, e.offset) == ("bad_count", at) and "rigid bodies count -1 is negative" in str(
        e
    )
    struct.pack_into("<i", pkt, at, 1000)
    e = _err(n.parse_frame, bytes(pkt), (3, 0))
    assert (e.reason, e.offset) == ("truncated", at) and "rigid bodies count 1000" in str(e)


def test_4_1_section_size_errors() -> None:
    pkt = bytearray(_rigid_frame((4, 1), 2))
    at = 4 + 4 + 8 + 8 + 4  # rigid body count's size field
    assert struct.unpack_from("<i", pkt, at)[0] == 76
    struct.pack_into("<i", pkt, at, 75)
    e = _err(n.parse_frame, bytes(pkt), (4, 1))
    assert (e.reason, e.offset) == ("truncated", at + 4)  # 2 bodies no longer fit in 75 bytes
    struct.pack_into("<i", pkt, at, 80)
    e = _err(n.parse_frame, bytes(pkt), (4, 1))
    assert (e.reason, e.offset) == ("bad_size", at)
    assert "rigid bodies: byte size 80 but its 2 items take 76" in str(e)
    struct.pack_into("<i", pkt, at, 10**6)
    e = _err(n.parse_frame, bytes(pkt), (4, 1))
    assert (e.reason, e.offset) == ("bad_size", at) and "does not fit" in str(e)


def test_suffix_errors() -> None:
    pkt = _rigid_frame((4, 1))
    bad = bytearray(pkt)
    struct.pack_into("<i", bad, len(bad) - 4, 7)
    e = _err(n.parse_frame, bytes(bad), (4, 1))
    assert (e.reason, e.offset) == ("bad_end_tag", len(pkt) - 4)
    assert "end-of-data tag 7, want 0" in str(e)
    longer = _packet(7, pkt[4:] + b"\0\0")
    e = _err(n.parse_frame, longer, (4, 1))
    assert e.reason == "oversize" and "8 bytes left for params and end tag" in str(e)
    shorter = _packet(7, pkt[4:-2])
    e = _err(n.parse_frame, shorter, (4, 1))
    assert e.reason == "truncated" and "4 bytes left" in str(e)
    e = _err(n.parse_frame, _packet(7, b"\1\0\0\0"), (4, 1))
    assert (e.reason, e.offset) == ("truncated", 8) and "marker sets count" in str(e)


def test_string_errors() -> None:
    f = n.FrameOfData(1, marker_sets=(n.MarkerSet("abc", ()),))
    pkt = bytearray(n.encode_frame(f, (3, 0)))
    name_at = 4 + 4 + 4
    assert pkt[name_at : name_at + 4] == b"abc\0"
    pkt[name_at + 1] = 0xFF
    e = _err(n.parse_frame, bytes(pkt), (3, 0))
    assert (e.reason, e.offset) == ("bad_string", name_at) and "marker set name: not UTF-8" in str(
        e
    )
    body = struct.pack("<ii", 1, 1) + b"abcdefgh"  # one marker set, name never terminated
    e = _err(n.parse_frame, _packet(7, body), (3, 0))
    assert (e.reason, e.offset) == ("truncated", name_at) and "string not terminated" in str(e)


def test_modeldef_errors() -> None:
    unknown = _packet(5, struct.pack("<ii", 1, 42) + b"x" * 8)
    e = _err(n.parse_modeldef, unknown, (3, 0))
    assert (e.reason, e.offset) == ("unknown_dataset", 8)
    assert "type 42 cannot be skipped before 4.1" in str(e)
    sized = _packet(5, struct.pack("<iii", 1, 42, 8) + b"x" * 8)  # 4.1 skips it by its size
    assert n.parse_modeldef(sized, (4, 1)).skipped == 1
    pkt = n.encode_modeldef({1: "drone1"}, (4, 1))
    e = _err(n.parse_modeldef, _packet(5, pkt[4:] + b"\0"), (4, 1))
    assert e.reason == "oversize" and "1 bytes after the last dataset" in str(e)
    bad = bytearray(pkt)
    struct.pack_into("<i", bad, 12, 999)
    e = _err(n.parse_modeldef, bytes(bad), (4, 1))
    assert (e.reason, e.offset) == ("bad_size", 12)
    bad = bytearray(pkt)
    struct.pack_into("<i", bad, 12, struct.unpack_from("<i", pkt, 12)[0] + 1)
    bad = _packet(5, bytes(bad[4:]) + b"\0")
    e = _err(n.parse_modeldef, bad, (4, 1))
    assert (e.reason, e.offset) == ("bad_size", 8) and "used" in str(e)
    e = _err(n.parse_server_info, _packet(1, b"\0" * 100))
    assert e.reason == "bad_size" and "NAT_SERVERINFO payload of 100 bytes" in str(e)


def test_encoder_errors() -> None:
    many = n.FrameOfData(
        1, tuple(n.RigidBody(i, (0.0,) * 3, (0.0,) * 4, 0.0, 1) for i in range(2000))
    )
    with pytest.raises(ValueError, match=r"payload 76.* > 65535"):
        n.encode_frame(many, (3, 0))
    with pytest.raises(ValueError, match="contains NUL"):
        n.encode_modeldef({1: "a\0b"})
    with pytest.raises(ValueError, match="not a dotted quad"):
        n.encode_server_info("x", (1, 0, 0, 0), (4, 1, 0, 0), 1, 1511, True, "239.1")


@pytest.mark.parametrize("version", VERSIONS)
def test_truncated_and_corrupted_packets_raise_natnet_error_only(version: tuple[int, int]) -> None:
    """Any prefix of a frame (header fixed up) is refused; random byte flips either decode or
    raise NatNetError, never another exception."""
    pkt = n.encode_frame(_full_frame(), version)
    for k in range(4, len(pkt)):
        with pytest.raises(n.NatNetError):
            n.parse_frame(_packet(7, pkt[4:k]), version)
    rng = random.Random(1234)
    for _ in range(2000):
        bad = bytearray(pkt)
        for _ in range(rng.randint(1, 4)):
            bad[rng.randrange(4, len(bad))] = rng.randrange(256)
        with contextlib.suppress(n.NatNetError):
            n.parse_frame(bytes(bad), version)
