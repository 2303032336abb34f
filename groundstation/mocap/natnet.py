"""OptiTrack NatNet 3.x/4.x packets: a pure parser and encoder (struct only; no I/O, no clocks).

Supported bitstream versions: 3.0, 3.1, 4.0 and 4.1 (:data:`SUPPORTED_VERSIONS`). The data stream
does not say which version it is; the client learns it from the server's NAT_SERVERINFO reply
(:func:`parse_server_info`) and passes it to :func:`parse_frame`/:func:`parse_packet`.

Layout (little-endian), after the 4-byte header ``<HH`` (message id, payload bytes):

NAT_FRAMEOFDATA (7)
    frame number (i32); marker sets (count; name, count, xyz f32 each); legacy "other"
    (unlabeled) markers (count; xyz each); rigid bodies (count; each id i32, x y z, qx qy qz qw,
    mean marker error f32, params i16 with bit 0x01 = tracking valid: 38 bytes); skeletons
    (count; id, rigid-body count, rigid bodies); **4.1 only:** assets (count; id, rigid-body count,
    rigid bodies, marker count, markers); labeled markers (count; id i32 = model << 16 | marker,
    xyz, size f32, params i16, residual f32: 26 bytes); force plates and devices (count; id,
    channel count, per channel a frame count and f32 values); then the suffix: timecode u32,
    timecode sub u32, timestamp f64 (s since the server started), camera mid-exposure,
    camera data received and transmit timestamps (u64, ticks of the server's high-resolution
    clock), **4.1 only:** precision timestamp seconds and fraction (u32 each), frame params i16
    (0x01 recording, 0x02 tracked models changed), end-of-data tag i32 (0).
    **NatNet 4.1 puts a byte size (i32) after each section's count**; 3.x and 4.0 do not.

NAT_MODELDEF (5)
    dataset count, then per dataset its type (0 marker set, 1 rigid body, 2 skeleton, 3 force
    plate, 4 device, 5 camera, 6 asset) and, **in 4.1**, its byte size, then the description.
    Only the names and ids matter here (rigid body name → streaming id); the rest is skipped.

NAT_SERVERINFO (1)
    application name (256 bytes, NUL-padded), application version and NatNet version (4 u8
    each), then (3.0+) the high-resolution clock frequency (u64), data port (u16), multicast
    flag (u8) and multicast group (4 bytes).

References: the NatNet SDK's direct-depacketization samples (``PacketClient.cpp`` and
``NatNetClient.py``, Apache-2.0). They disagree on one point: the Python sample reads the
precision timestamp for every 4.x stream, the C++ sample (and its comment) only from 4.1. A 4.0
frame is therefore accepted with or without it, told apart by the bytes left before the end tag
(6 or 14); the encoder writes 4.0 without it, as ``PacketClient.cpp`` reads it.

Errors: anything malformed raises :class:`NatNetError` (a ``ValueError``) naming what is wrong
and the byte offset (from the start of the packet, header included); a short machine-readable
``reason`` lets receivers count failures by kind. Values are returned as sent (floats may be
non-finite; callers that need poses check that); the structure is never guessed.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import NamedTuple

# --- message ids ---------------------------------------------------------------------------------

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100
KNOWN_MESSAGES = frozenset((0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 100))
"""Message ids of the NatNet protocol (11-14: disconnect by timeout, echo request/response,
discovery)."""

SUPPORTED_VERSIONS: tuple[tuple[int, int], ...] = ((3, 0), (3, 1), (4, 0), (4, 1))
TRACKING_VALID = 0x01
"""Rigid-body params bit: the body is tracked in this frame."""
MAX_PAYLOAD = 0xFFFF
"""The header's size field is 16 bits."""

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_HEADER = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_I32x2 = struct.Struct("<ii")
_VEC3 = struct.Struct("<3f")
_RB = struct.Struct("<i3f4ffh")  # 38 bytes
_LM = struct.Struct("<i4fhf")  # 26 bytes
_F32 = struct.Struct("<f")
_SUFFIX_HEAD = struct.Struct("<IIdQQQ")  # 40 bytes
_PRECISION = struct.Struct("<II")
_SUFFIX_TAIL = struct.Struct("<hi")  # params, end-of-data tag
_RB_DESC = struct.Struct("<ii3f")  # id, parent id, offset
_SERVER_HEAD = struct.Struct("<256s4B4B")
_SERVER_CONN = struct.Struct("<QHB4s")


class NatNetError(ValueError):
    """A NatNet packet that cannot be decoded: ``reason`` (short, countable), ``offset`` (bytes)."""

    def __init__(self, reason: str, message: str, offset: int) -> None:
        self.reason = reason
        self.offset = offset
        super().__init__(f"NatNet: {message} (at byte {offset})")


# --- data ----------------------------------------------------------------------------------------


class RigidBody(NamedTuple):
    """One rigid body in a frame, in the server's axes (metres, quaternion x y z w)."""

    id: int
    pos: Vec3
    quat: Quat
    """(qx, qy, qz, qw) as NatNet sends it: body → server frame."""
    mean_error: float
    """Mean marker error, m."""
    params: int

    @property
    def tracking_valid(self) -> bool:
        return bool(self.params & TRACKING_VALID)


class LabeledMarker(NamedTuple):
    id: int
    """model id << 16 | marker id (legacy assets), else the active/point-cloud id."""
    pos: Vec3
    size: float
    params: int
    residual: float

    @property
    def model_id(self) -> int:
        return (self.id >> 16) & 0xFFFF

    @property
    def marker_id(self) -> int:
        return self.id & 0xFFFF


class MarkerSet(NamedTuple):
    name: str
    markers: tuple[Vec3, ...]


class Skeleton(NamedTuple):
    id: int
    rigid_bodies: tuple[RigidBody, ...]


class Asset(NamedTuple):
    """A NatNet 4.1 asset (e.g. a trained marker set): its rigid bodies and markers."""

    id: int
    rigid_bodies: tuple[RigidBody, ...]
    markers: tuple[LabeledMarker, ...]


class AnalogDevice(NamedTuple):
    """A force plate or peripheral device: per channel, the values of this frame's subframes."""

    id: int
    channels: tuple[tuple[float, ...], ...]


@dataclass(frozen=True, slots=True)
class FrameOfData:
    """A NAT_FRAMEOFDATA packet. Hi-res stamps are in ticks of the server clock."""

    frame: int
    rigid_bodies: tuple[RigidBody, ...] = ()
    timestamp: float = 0.0
    """s since the server started (Motive's software timestamp)."""
    marker_sets: tuple[MarkerSet, ...] = ()
    unlabeled_markers: tuple[Vec3, ...] = ()
    skeletons: tuple[Skeleton, ...] = ()
    assets: tuple[Asset, ...] = ()
    labeled_markers: tuple[LabeledMarker, ...] = ()
    force_plates: tuple[AnalogDevice, ...] = ()
    devices: tuple[AnalogDevice, ...] = ()
    timecode: int = 0
    timecode_sub: int = 0
    stamp_mid_exposure: int = 0
    stamp_data_received: int = 0
    stamp_transmit: int = 0
    precision_secs: int = 0
    """4.1 precision (e.g. PTP) timestamp, whole seconds; 0 when absent."""
    precision_frac: int = 0
    params: int = 0

    @property
    def is_recording(self) -> bool:
        return bool(self.params & 0x01)

    @property
    def tracked_models_changed(self) -> bool:
        return bool(self.params & 0x02)


@dataclass(frozen=True, slots=True)
class RigidBodyDescription:
    name: str
    id: int
    parent_id: int
    offset: Vec3
    marker_count: int = 0


@dataclass(frozen=True, slots=True)
class MarkerSetDescription:
    name: str
    marker_names: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class SkeletonDescription:
    name: str
    id: int
    bones: tuple[RigidBodyDescription, ...]


@dataclass(frozen=True, slots=True)
class ModelDef:
    """A NAT_MODELDEF packet: the descriptions this module understands, the rest counted."""

    rigid_bodies: tuple[RigidBodyDescription, ...] = ()
    marker_sets: tuple[MarkerSetDescription, ...] = ()
    skeletons: tuple[SkeletonDescription, ...] = ()
    skipped: int = 0
    """Force plates, devices, cameras, assets (and, in 4.1, unknown types): not decoded."""

    def rigid_body_names(self) -> dict[str, int]:
        """Top-level rigid body name → streaming id (skeleton bones are not included)."""
        return {rb.name: rb.id for rb in self.rigid_bodies}

    def rigid_body_ids(self) -> dict[int, str]:
        """Streaming id → name."""
        return {rb.id: rb.name for rb in self.rigid_bodies}


@dataclass(frozen=True, slots=True)
class ServerInfo:
    app_name: str
    app_version: tuple[int, int, int, int]
    natnet_version: tuple[int, int, int, int]
    clock_frequency: int = 0
    """Ticks per second of the hi-res stamps (0 if the server did not say)."""
    data_port: int = 0
    multicast: bool = False
    multicast_group: str = ""

    @property
    def version(self) -> tuple[int, int]:
        """(major, minor) of the NatNet bitstream, as :func:`parse_frame` takes it."""
        return self.natnet_version[0], self.natnet_version[1]


@dataclass(frozen=True, slots=True)
class OtherMessage:
    """A well-formed message this module does not decode (connect, keep-alive, response...)."""

    message_id: int
    payload: bytes


Message = FrameOfData | ModelDef | ServerInfo | OtherMessage


# --- reading helpers -----------------------------------------------------------------------------


def check_version(version: tuple[int, int]) -> tuple[int, int]:
    """``version`` as a (major, minor) tuple, or :class:`NatNetError` if not supported."""
    try:
        v = (int(version[0]), int(version[1]))
    except (TypeError, ValueError, IndexError) as exc:
        raise NatNetError(
            "bad_version", f"version must be (major, minor), got {version!r}", 0
        ) from exc
    if v not in SUPPORTED_VERSIONS:
        ok = ", ".join(f"{a}.{b}" for a, b in SUPPORTED_VERSIONS)
        raise NatNetError("unsupported_version", f"bitstream {v[0]}.{v[1]} not supported ({ok})", 0)
    return v


def _need(off: int, n: int, end: int, what: str) -> None:
    if off + n > end:
        raise NatNetError(
            "truncated", f"{what}: needs {n} bytes, {max(end - off, 0)} left before {end}", off
        )


def _count(buf: bytes, off: int, end: int, what: str, min_item: int) -> int:
    _need(off, 4, end, f"{what} count")
    (n,) = _I32.unpack_from(buf, off)
    if n < 0:
        raise NatNetError("bad_count", f"{what} count {n} is negative", off)
    if n * min_item > end - off - 4:
        raise NatNetError(
            "truncated",
            f"{what} count {n} needs >= {n * min_item} bytes, {end - off - 4} left",
            off,
        )
    return n


def _cstr(buf: bytes, off: int, end: int, what: str) -> tuple[str, int]:
    i = buf.find(b"\0", off, end)
    if i < 0:
        raise NatNetError("truncated", f"{what}: string not terminated before {end}", off)
    try:
        return buf[off:i].decode("utf-8"), i + 1
    except UnicodeDecodeError as exc:
        raise NatNetError("bad_string", f"{what}: not UTF-8 ({exc.reason})", off) from exc


class _Section:
    """Count (and, in 4.1, byte size) of one data section; :meth:`close` checks the size."""

    __slots__ = ("end", "n", "size_at", "start", "what")

    def __init__(self, buf: bytes, off: int, end: int, sized: bool, what: str, min_item: int):
        self.what = what
        self.n = _count(buf, off, end, what, min_item)
        off += 4
        self.size_at = -1
        if sized:
            _need(off, 4, end, f"{what} byte size")
            (size,) = _I32.unpack_from(buf, off)
            if size < 0 or off + 4 + size > end:
                raise NatNetError(
                    "bad_size", f"{what} byte size {size} does not fit in the packet", off
                )
            self.size_at = off
            off += 4
            self.end = off + size
        else:
            self.end = end
        self.start = off

    def close(self, off: int) -> int:
        if self.size_at >= 0 and off != self.end:
            size = self.end - self.start
            raise NatNetError(
                "bad_size",
                f"{self.what}: byte size {size} but its {self.n} items take {off - self.start}",
                self.size_at,
            )
        return off


def _rigid_bodies(buf: bytes, off: int, n: int, end: int, what: str) -> tuple[tuple, int]:
    size = n * 38
    _need(off, size, end, f"{what} ({n} x 38 bytes)")
    out = tuple(
        RigidBody(v[0], (v[1], v[2], v[3]), (v[4], v[5], v[6], v[7]), v[8], v[9])
        for v in _RB.iter_unpack(buf[off : off + size])
    )
    return out, off + size


def _markers(buf: bytes, off: int, n: int, end: int, what: str) -> tuple[tuple, int]:
    size = n * 26
    _need(off, size, end, f"{what} ({n} x 26 bytes)")
    out = tuple(
        LabeledMarker(v[0], (v[1], v[2], v[3]), v[4], v[5], v[6])
        for v in _LM.iter_unpack(buf[off : off + size])
    )
    return out, off + size


def _vec3s(buf: bytes, off: int, n: int, end: int, what: str) -> tuple[tuple, int]:
    size = n * 12
    _need(off, size, end, f"{what} ({n} x 12 bytes)")
    return tuple(_VEC3.iter_unpack(buf[off : off + size])), off + size


def _analog(buf: bytes, off: int, end: int, what: str) -> tuple[AnalogDevice, int]:
    _need(off, 8, end, f"{what} id and channel count")
    dev_id, nch = _I32x2.unpack_from(buf, off)
    if nch < 0:
        raise NatNetError("bad_count", f"{what} {dev_id}: channel count {nch} is negative", off + 4)
    off += 8
    channels = []
    for c in range(nch):
        nf = _count(buf, off, end, f"{what} {dev_id} channel {c} frame", 4)
        off += 4
        channels.append(struct.unpack_from(f"<{nf}f", buf, off))
        off += 4 * nf
    return AnalogDevice(dev_id, tuple(channels)), off


def _header(data: bytes | bytearray | memoryview) -> tuple[bytes, int, int]:
    buf = bytes(data)
    if len(buf) < 4:
        raise NatNetError("truncated", f"packet of {len(buf)} bytes is shorter than its header", 0)
    msg_id, nbytes = _HEADER.unpack_from(buf)
    if len(buf) != 4 + nbytes:
        kind = "truncated" if len(buf) < 4 + nbytes else "oversize"
        raise NatNetError(
            kind, f"message {msg_id}: header says {nbytes} payload bytes, got {len(buf) - 4}", 2
        )
    return buf, msg_id, nbytes


def _expect(msg_id: int, want: int, name: str) -> None:
    if msg_id != want:
        raise NatNetError("wrong_message", f"message id {msg_id} is not {name} ({want})", 0)


# --- frames --------------------------------------------------------------------------------------


def parse_frame(data: bytes | bytearray | memoryview, version: tuple[int, int]) -> FrameOfData:
    """A whole NAT_FRAMEOFDATA packet (header included) → :class:`FrameOfData`."""
    ver = check_version(version)
    buf, msg_id, _ = _header(data)
    _expect(msg_id, NAT_FRAMEOFDATA, "NAT_FRAMEOFDATA")
    return _frame(buf, 4, len(buf), ver)


def _frame(buf: bytes, off: int, end: int, ver: tuple[int, int]) -> FrameOfData:
    sized = ver >= (4, 1)
    _need(off, 4, end, "frame number")
    (frame,) = _I32.unpack_from(buf, off)
    off += 4

    sec = _Section(buf, off, end, sized, "marker sets", 5)
    off = sec.start
    msets = []
    for _ in range(sec.n):
        name, off = _cstr(buf, off, sec.end, "marker set name")
        k = _count(buf, off, sec.end, f"marker set {name!r} marker", 12)
        pts, off = _vec3s(buf, off + 4, k, sec.end, f"marker set {name!r} markers")
        msets.append(MarkerSet(name, pts))
    off = sec.close(off)

    sec = _Section(buf, off, end, sized, "unlabeled markers", 12)
    unlabeled, off = _vec3s(buf, sec.start, sec.n, sec.end, "unlabeled markers")
    off = sec.close(off)

    sec = _Section(buf, off, end, sized, "rigid bodies", 38)
    bodies, off = _rigid_bodies(buf, sec.start, sec.n, sec.end, "rigid bodies")
    off = sec.close(off)

    sec = _Section(buf, off, end, sized, "skeletons", 8)
    off = sec.start
    skels = []
    for _ in range(sec.n):
        _need(off, 8, sec.end, "skeleton id and rigid body count")
        sk_id, nrb = _I32x2.unpack_from(buf, off)
        if nrb < 0:
            raise NatNetError("bad_count", f"skeleton {sk_id}: bone count {nrb} is negative", off)
        bones, off = _rigid_bodies(buf, off + 8, nrb, sec.end, f"skeleton {sk_id} bones")
        skels.append(Skeleton(sk_id, bones))
    off = sec.close(off)

    assets = []
    if sized:
        sec = _Section(buf, off, end, sized, "assets", 12)
        off = sec.start
        for _ in range(sec.n):
            _need(off, 8, sec.end, "asset id and rigid body count")
            a_id, nrb = _I32x2.unpack_from(buf, off)
            if nrb < 0:
                raise NatNetError("bad_count", f"asset {a_id}: rigid body count {nrb} < 0", off)
            rbs, off = _rigid_bodies(buf, off + 8, nrb, sec.end, f"asset {a_id} rigid bodies")
            nmk = _count(buf, off, sec.end, f"asset {a_id} marker", 26)
            mks, off = _markers(buf, off + 4, nmk, sec.end, f"asset {a_id} markers")
            assets.append(Asset(a_id, rbs, mks))
        off = sec.close(off)

    sec = _Section(buf, off, end, sized, "labeled markers", 26)
    labeled, off = _markers(buf, sec.start, sec.n, sec.end, "labeled markers")
    off = sec.close(off)

    plates_devices = []
    for what in ("force plate", "device"):
        sec = _Section(buf, off, end, sized, what + "s", 8)
        off = sec.start
        items = []
        for _ in range(sec.n):
            item, off = _analog(buf, off, sec.end, what)
            items.append(item)
        off = sec.close(off)
        plates_devices.append(tuple(items))

    _need(off, _SUFFIX_HEAD.size, end, "frame suffix")
    tc, tc_sub, ts, mid, rcv, tx = _SUFFIX_HEAD.unpack_from(buf, off)
    off += _SUFFIX_HEAD.size
    left = end - off
    prec = (0, 0)
    if ver >= (4, 1) or (ver == (4, 0) and left == _PRECISION.size + _SUFFIX_TAIL.size):
        _need(off, _PRECISION.size, end, "precision timestamp")
        prec = _PRECISION.unpack_from(buf, off)
        off += _PRECISION.size
    left = end - off
    if left != _SUFFIX_TAIL.size:
        reason = "truncated" if left < _SUFFIX_TAIL.size else "oversize"
        raise NatNetError(
            reason, f"frame {frame}: {left} bytes left for params and end tag, want 6", off
        )
    params, eod = _SUFFIX_TAIL.unpack_from(buf, off)
    if eod != 0:
        raise NatNetError("bad_end_tag", f"frame {frame}: end-of-data tag {eod}, want 0", off + 2)
    return FrameOfData(
        frame, bodies, ts, tuple(msets), unlabeled, tuple(skels), tuple(assets), labeled,
        plates_devices[0], plates_devices[1], tc, tc_sub, mid, rcv, tx, prec[0], prec[1],
        params & 0xFFFF,
    )  # fmt: skip


# --- model definitions ---------------------------------------------------------------------------


def parse_modeldef(data: bytes | bytearray | memoryview, version: tuple[int, int]) -> ModelDef:
    """A whole NAT_MODELDEF packet → :class:`ModelDef` (rigid bodies, marker sets, skeletons)."""
    ver = check_version(version)
    buf, msg_id, _ = _header(data)
    _expect(msg_id, NAT_MODELDEF, "NAT_MODELDEF")
    return _modeldef(buf, 4, len(buf), ver)


def _rb_desc(
    buf: bytes, off: int, end: int, ver: tuple[int, int]
) -> tuple[RigidBodyDescription, int]:
    name, off = _cstr(buf, off, end, "rigid body name")
    _need(off, _RB_DESC.size, end, f"rigid body {name!r} id, parent and offset")
    rb_id, parent, ox, oy, oz = _RB_DESC.unpack_from(buf, off)
    off += _RB_DESC.size
    n = _count(buf, off, end, f"rigid body {name!r} marker", 16)
    off += 4 + 16 * n  # marker offsets (12 each), active labels (4 each)
    if ver >= (4, 0):
        for k in range(n):
            _, off = _cstr(buf, off, end, f"rigid body {name!r} marker {k} name")
    return RigidBodyDescription(name, rb_id, parent, (ox, oy, oz), n), off


def _skip_desc(buf: bytes, off: int, end: int, kind: int) -> int:
    """Offset after a force plate (3), device (4) or camera (5) description."""
    if kind == 3:
        _need(off, 4, end, "force plate id")
        _, off = _cstr(buf, off + 4, end, "force plate serial")
        fixed = 4 * (2 + 3 + 144 + 12 + 2)  # width, length, origin, cal matrix, corners, 2 types
        _need(off, fixed, end, "force plate geometry")
        off += fixed
    elif kind == 4:
        _need(off, 4, end, "device id")
        _, off = _cstr(buf, off + 4, end, "device name")
        _, off = _cstr(buf, off, end, "device serial")
        _need(off, 8, end, "device types")
        off += 8
    else:
        _, off = _cstr(buf, off, end, "camera name")
        _need(off, 28, end, "camera pose")
        return off + 28
    n = _count(buf, off, end, "channel name", 1)
    off += 4
    for k in range(n):
        _, off = _cstr(buf, off, end, f"channel {k} name")
    return off


def _modeldef(buf: bytes, off: int, end: int, ver: tuple[int, int]) -> ModelDef:
    sized = ver >= (4, 1)
    n = _count(buf, off, end, "dataset", 8 if sized else 4)
    off += 4
    rbs: list[RigidBodyDescription] = []
    msets: list[MarkerSetDescription] = []
    skels: list[SkeletonDescription] = []
    skipped = 0
    for i in range(n):
        _need(off, 4, end, f"dataset {i} type")
        (kind,) = _I32.unpack_from(buf, off)
        at = off
        off += 4
        stop = end
        if sized:
            _need(off, 4, end, f"dataset {i} byte size")
            (size,) = _I32.unpack_from(buf, off)
            off += 4
            if size < 0 or off + size > end:
                raise NatNetError("bad_size", f"dataset {i} byte size {size} does not fit", off - 4)
            stop = off + size
        if kind == 0:
            name, off = _cstr(buf, off, stop, "marker set name")
            k = _count(buf, off, stop, f"marker set {name!r} marker name", 1)
            off += 4
            names = []
            for j in range(k):
                s, off = _cstr(buf, off, stop, f"marker set {name!r} marker {j} name")
                names.append(s)
            msets.append(MarkerSetDescription(name, tuple(names)))
        elif kind == 1:
            rb, off = _rb_desc(buf, off, stop, ver)
            rbs.append(rb)
        elif kind == 2:
            name, off = _cstr(buf, off, stop, "skeleton name")
            _need(off, 8, stop, f"skeleton {name!r} id and bone count")
            sk_id, nb = _I32x2.unpack_from(buf, off)
            if nb < 0:
                raise NatNetError("bad_count", f"skeleton {name!r}: bone count {nb} < 0", off + 4)
            off += 8
            bones = []
            for _ in range(nb):
                b, off = _rb_desc(buf, off, stop, ver)
                bones.append(b)
            skels.append(SkeletonDescription(name, sk_id, tuple(bones)))
        elif kind in (3, 4, 5) and not sized:
            off = _skip_desc(buf, off, stop, kind)
            skipped += 1
        elif sized:
            off = stop
            skipped += 1
        else:
            raise NatNetError(
                "unknown_dataset", f"dataset {i}: type {kind} cannot be skipped before 4.1", at
            )
        if sized and off != stop:
            raise NatNetError(
                "bad_size",
                f"dataset {i} (type {kind}): size {stop - at - 8}, used {off - at - 8}",
                at,
            )
    if off != end:
        raise NatNetError("oversize", f"{end - off} bytes after the last dataset", off)
    return ModelDef(tuple(rbs), tuple(msets), tuple(skels), skipped)


# --- server info and dispatch --------------------------------------------------------------------


def parse_server_info(data: bytes | bytearray | memoryview) -> ServerInfo:
    """A whole NAT_SERVERINFO packet → :class:`ServerInfo` (the stream's NatNet version)."""
    buf, msg_id, nbytes = _header(data)
    _expect(msg_id, NAT_SERVERINFO, "NAT_SERVERINFO")
    if nbytes not in (_SERVER_HEAD.size, _SERVER_HEAD.size + _SERVER_CONN.size):
        want = f"{_SERVER_HEAD.size} or {_SERVER_HEAD.size + _SERVER_CONN.size}"
        raise NatNetError("bad_size", f"NAT_SERVERINFO payload of {nbytes} bytes, want {want}", 2)
    v = _SERVER_HEAD.unpack_from(buf, 4)
    raw = v[0].split(b"\0", 1)[0]
    try:
        name = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise NatNetError("bad_string", f"server name is not UTF-8 ({exc.reason})", 4) from exc
    info = ServerInfo(name, tuple(v[1:5]), tuple(v[5:9]))  # type: ignore[arg-type]
    if nbytes == _SERVER_HEAD.size:
        return info
    freq, port, mcast, group = _SERVER_CONN.unpack_from(buf, 4 + _SERVER_HEAD.size)
    return ServerInfo(
        info.app_name, info.app_version, info.natnet_version, freq, port, bool(mcast),
        ".".join(str(b) for b in group),
    )  # fmt: skip


def parse_packet(data: bytes | bytearray | memoryview, version: tuple[int, int]) -> Message:
    """Any NatNet packet: frames, model definitions and server info decoded, other known ids as
    :class:`OtherMessage`; an unknown id or a malformed packet raises :class:`NatNetError`."""
    buf, msg_id, _ = _header(data)
    if msg_id == NAT_FRAMEOFDATA:
        return _frame(buf, 4, len(buf), check_version(version))
    if msg_id == NAT_MODELDEF:
        return _modeldef(buf, 4, len(buf), check_version(version))
    if msg_id == NAT_SERVERINFO:
        return parse_server_info(buf)
    if msg_id not in KNOWN_MESSAGES:
        raise NatNetError("unknown_message", f"unknown message id {msg_id}", 0)
    return OtherMessage(msg_id, buf[4:])


# --- encoder -------------------------------------------------------------------------------------


def encode_message(message_id: int, payload: bytes = b"") -> bytes:
    """Header + payload; raises ``ValueError`` if the payload does not fit the 16-bit size."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"NatNet message {message_id}: payload {len(payload)} B > {MAX_PAYLOAD}")
    return _HEADER.pack(message_id, len(payload)) + payload


def _pack_rbs(bodies: Iterable[RigidBody]) -> bytes:
    pack = _RB.pack
    return b"".join(pack(b.id, *b.pos, *b.quat, b.mean_error, _i16(b.params)) for b in bodies)


def _pack_markers(markers: Iterable[LabeledMarker]) -> bytes:
    return b"".join(_LM.pack(m.id, *m.pos, m.size, _i16(m.params), m.residual) for m in markers)


def _i16(v: int) -> int:
    v &= 0xFFFF
    return v - 0x10000 if v & 0x8000 else v


def _cs(s: str) -> bytes:
    b = s.encode("utf-8")
    if b"\0" in b:
        raise ValueError(f"NatNet string {s!r} contains NUL")
    return b + b"\0"


def encode_frame(frame: FrameOfData, version: tuple[int, int] = (4, 1)) -> bytes:
    """A whole NAT_FRAMEOFDATA packet for ``frame`` in bitstream ``version``.

    Every section is written (the SITL leaves all but the rigid bodies empty). Assets and the
    precision timestamp exist only from 4.1 and are dropped for older versions.
    """
    ver = check_version(version)
    sized = ver >= (4, 1)

    def section(n: int, body: bytes) -> bytes:
        return _I32.pack(n) + (_I32.pack(len(body)) if sized else b"") + body

    def analog(items: tuple[AnalogDevice, ...]) -> bytes:
        out = []
        for d in items:
            out.append(_I32x2.pack(d.id, len(d.channels)))
            for ch in d.channels:
                out.append(_I32.pack(len(ch)) + struct.pack(f"<{len(ch)}f", *ch))
        return section(len(items), b"".join(out))

    parts = [_I32.pack(frame.frame)]
    parts.append(
        section(
            len(frame.marker_sets),
            b"".join(
                _cs(m.name)
                + _I32.pack(len(m.markers))
                + b"".join(_VEC3.pack(*p) for p in m.markers)
                for m in frame.marker_sets
            ),
        )
    )
    parts.append(
        section(
            len(frame.unlabeled_markers), b"".join(_VEC3.pack(*p) for p in frame.unlabeled_markers)
        )
    )
    parts.append(section(len(frame.rigid_bodies), _pack_rbs(frame.rigid_bodies)))
    parts.append(
        section(
            len(frame.skeletons),
            b"".join(
                _I32x2.pack(s.id, len(s.rigid_bodies)) + _pack_rbs(s.rigid_bodies)
                for s in frame.skeletons
            ),
        )
    )
    if sized:
        parts.append(
            section(
                len(frame.assets),
                b"".join(
                    _I32x2.pack(a.id, len(a.rigid_bodies))
                    + _pack_rbs(a.rigid_bodies)
                    + _I32.pack(len(a.markers))
                    + _pack_markers(a.markers)
                    for a in frame.assets
                ),
            )
        )
    parts.append(section(len(frame.labeled_markers), _pack_markers(frame.labeled_markers)))
    parts.append(analog(frame.force_plates))
    parts.append(analog(frame.devices))
    parts.append(
        _SUFFIX_HEAD.pack(
            frame.timecode & 0xFFFFFFFF,
            frame.timecode_sub & 0xFFFFFFFF,
            frame.timestamp,
            frame.stamp_mid_exposure,
            frame.stamp_data_received,
            frame.stamp_transmit,
        )
    )
    if sized:
        parts.append(_PRECISION.pack(frame.precision_secs, frame.precision_frac))
    parts.append(_SUFFIX_TAIL.pack(_i16(frame.params), 0))
    return encode_message(NAT_FRAMEOFDATA, b"".join(parts))


def encode_modeldef(
    rigid_bodies: Mapping[int, str] | Iterable[RigidBodyDescription],
    version: tuple[int, int] = (4, 1),
) -> bytes:
    """A NAT_MODELDEF packet of rigid bodies (no markers): ``{id: name}`` or descriptions."""
    ver = check_version(version)
    if isinstance(rigid_bodies, Mapping):
        descs = [RigidBodyDescription(n, i, -1, (0.0, 0.0, 0.0)) for i, n in rigid_bodies.items()]
    else:
        descs = list(rigid_bodies)
    out = [_I32.pack(len(descs))]
    for d in descs:
        body = _cs(d.name) + _RB_DESC.pack(d.id, d.parent_id, *d.offset) + _I32.pack(0)
        out.append(_I32.pack(1))
        if ver >= (4, 1):
            out.append(_I32.pack(len(body)))
        out.append(body)
    return encode_message(NAT_MODELDEF, b"".join(out))


def encode_server_info(
    app_name: str,
    app_version: tuple[int, int, int, int],
    natnet_version: tuple[int, int, int, int],
    clock_frequency: int,
    data_port: int,
    multicast: bool = False,
    multicast_group: str = "0.0.0.0",
) -> bytes:
    """A NAT_SERVERINFO packet (the 3.0+ layout with connection info)."""
    name = app_name.encode("utf-8")
    if len(name) > 255:
        raise ValueError(f"NatNet server name {app_name!r} longer than 255 bytes")
    try:
        group = bytes(int(x) for x in multicast_group.split("."))
    except ValueError as exc:
        raise ValueError(f"multicast group {multicast_group!r} is not a dotted quad") from exc
    if len(group) != 4:
        raise ValueError(f"multicast group {multicast_group!r} is not a dotted quad")
    payload = _SERVER_HEAD.pack(name, *app_version, *natnet_version) + _SERVER_CONN.pack(
        clock_frequency, data_port, int(bool(multicast)), group
    )
    return encode_message(NAT_SERVERINFO, payload)
