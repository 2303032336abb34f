"""A fast decoder for the three 400 Hz flight-controller messages (the companion's hot path).

pymavlink's parser walks each datagram byte by byte in Python (~15-30 µs a message); the force
loop's input is 1200 messages a second. :func:`decode_hot` handles the common case, one MAVLink 2
frame filling the datagram, of LOCAL_POSITION_NED, ATTITUDE or HIGHRES_IMU, unsigned (or, with
``signed=True``, signed and nothing else): it checks the length and the CRC (with pymavlink's
CRC-16/MCRF4XX and the message's CRC_EXTRA), restores MAVLink 2's trimmed trailing zeros and
unpacks with pymavlink's own ``struct`` layout. The signature is not checked here: the caller
verifies the frame (:class:`groundstation.secure.signing.Verifier`) before using the values.
Anything else (other messages, several frames in one datagram, the other signing state, MAVLink
1, a bad CRC) returns None and goes through pymavlink as before, so nothing is dropped or
accepted that pymavlink would not.

:func:`pack_set_attitude_target` frames the companion's 400 Hz output byte for byte as pymavlink
would, signed as pymavlink's ``sign_packet`` signs when the ``MAVLink`` object signs.

Values are returned in a fixed order per message (``FIELDS``), the same order
:func:`fields_of` takes from a pymavlink message.
"""

from __future__ import annotations

import hashlib
import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

FIELDS: dict[str, tuple[str, ...]] = {
    "LOCAL_POSITION_NED": ("time_boot_ms", "x", "y", "z", "vx", "vy", "vz"),
    "ATTITUDE": ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"),
    "HIGHRES_IMU": ("xacc", "yacc", "zacc"),
}

_CLASSES = {
    "LOCAL_POSITION_NED": mavlink.MAVLink_local_position_ned_message,
    "ATTITUDE": mavlink.MAVLink_attitude_message,
    "HIGHRES_IMU": mavlink.MAVLink_highres_imu_message,
}

_crc = getattr(mavlink, "mcrf4xx", None)
"""fastcrc's CRC-16/MCRF4XX as pymavlink uses it (None: not installed → no fast path)."""

_HDR = struct.Struct("<BBBBBBBHB")  # magic len incompat compat seq sys comp msgid(lo16, hi8)

_SIGNED = 0x01
"""MAVLINK_IFLAG_SIGNED."""
_SIGNED_LEN = 12 + 13
"""Header, CRC and the signature block around a signed frame's payload."""
_SIG = struct.Struct("<BQ")  # link id, timestamp (the first 6 of its 8 bytes are sent)

_HOT: dict[int, tuple[str, struct.Struct, bytes, tuple[int, ...]]] = {}
for _name, _cls in _CLASSES.items():
    _order = list(_cls.ordered_fieldnames)
    _HOT[_cls.id] = (
        _name,
        _cls.unpacker,
        bytes([_cls.crc_extra]),
        tuple(_order.index(f) for f in FIELDS[_name]),
    )


def decode_hot(data: bytes, signed: bool = False) -> tuple[str, int, int, tuple] | None:
    """(name, sysid, compid, values) of a lone hot frame, or None (use pymavlink). ``signed``:
    only a signed frame (its signature still to be verified by the caller), else only unsigned."""
    n = len(data)
    if _crc is None or n < 12 or data[0] != 0xFD:
        return None
    _, plen, incompat, _, _, sysid, compid, lo, hi = _HDR.unpack_from(data)
    if incompat != (_SIGNED if signed else 0) or n != plen + (_SIGNED_LEN if signed else 12):
        return None
    hot = _HOT.get(lo | hi << 16)
    if hot is None:
        return None
    name, unpacker, extra, pick = hot
    crc = _crc(extra, _crc(data[1 : 10 + plen], 0xFFFF))
    if crc != data[10 + plen] | data[11 + plen] << 8:
        return None
    size = unpacker.size
    if plen > size:
        return None
    payload = data[10 : 10 + plen]
    if plen < size:
        payload += bytes(size - plen)
    vals = unpacker.unpack(payload)
    return name, sysid, compid, tuple(vals[i] for i in pick)


def fields_of(m: Any) -> tuple:
    """The :data:`FIELDS` values of a pymavlink message of a hot type."""
    return tuple(getattr(m, f) for f in FIELDS[m.get_type()])


_SAT = mavlink.MAVLink_set_attitude_target_message
_SAT_EXTRA = bytes([_SAT.crc_extra])
_SAT_ID = (_SAT.id & 0xFFFF, _SAT.id >> 16)


def pack_set_attitude_target(
    mav: Any,
    time_boot_ms: int,
    target_system: int,
    target_component: int,
    type_mask: int,
    q: tuple[float, float, float, float],
    body_rates: tuple[float, float, float],
    thrust: float,
) -> bytes | None:
    """SET_ATTITUDE_TARGET framed exactly as ``mav.set_attitude_target_encode(...).pack(mav)``
    (MAVLink 2, trailing zeros trimmed, ``mav.seq``; when ``mav`` signs, signed with its key,
    link id and timestamp, which then advances by one, as pymavlink's ``sign_packet``), in ~3 µs
    instead of ~15. None when fastcrc is missing (use pymavlink)."""
    if _crc is None or float(mavlink.WIRE_PROTOCOL_VERSION) != 2.0:
        return None
    payload = _SAT.unpacker.pack(
        time_boot_ms,
        q[0],
        q[1],
        q[2],
        q[3],
        body_rates[0],
        body_rates[1],
        body_rates[2],
        thrust,
        target_system,
        target_component,
        type_mask,
    )
    payload = payload.rstrip(b"\0") or payload[:1]
    signing = mav.signing
    signed = signing.sign_outgoing
    header = _HDR.pack(
        0xFD,
        len(payload),
        _SIGNED if signed else 0,
        0,
        mav.seq,
        mav.srcSystem,
        mav.srcComponent,
        *_SAT_ID,
    )
    frame = header + payload
    crc = _crc(_SAT_EXTRA, _crc(frame[1:], 0xFFFF))
    frame += bytes((crc & 0xFF, crc >> 8))
    if not signed:
        return frame
    frame += _SIG.pack(signing.link_id, signing.timestamp)[:7]
    signing.timestamp += 1
    return frame + hashlib.sha256(signing.secret_key + frame).digest()[:6]
