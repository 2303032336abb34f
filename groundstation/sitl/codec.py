"""MAVLink 2 encoding and decoding on pymavlink's ``ardupilotmega`` dialect, with no I/O.

pymavlink has no asyncio API: an :class:`Encoder` packs messages with a ``MAVLink`` object whose
file is a byte sink, a :class:`Decoder` feeds whole datagrams to ``parse_buffer``. Bad frames
(CRC, unknown id, bad prefix, truncated) are counted, never raised.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAVLink_message = mavlink.MAVLink_message


class _Sink:
    """A file-like object collecting written bytes."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []

    def write(self, b: bytes) -> None:
        self.chunks.append(bytes(b))


class Encoder:
    """Packs messages as MAVLink 2 from one (system, component)."""

    def __init__(self, sysid: int, compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1) -> None:
        self._sink = _Sink()
        self.mav = mavlink.MAVLink(self._sink, srcSystem=sysid, srcComponent=compid)

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @sysid.setter
    def sysid(self, value: int) -> None:
        self.mav.srcSystem = int(value)

    def encode(self, msg: MAVLink_message) -> bytes:
        """One frame (the sequence number advances)."""
        self.mav.send(msg)
        return self._sink.chunks.pop()


@dataclass
class DecodeStats:
    frames: int = 0
    bad: int = 0
    """Bad CRC, unknown message id, bad prefix or other undecodable bytes."""
    truncated: int = 0
    """Datagrams that ended inside a frame."""


class Decoder:
    """Decodes datagrams; each datagram is parsed on its own (a truncated frame never swallows
    the next datagram)."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.stats = DecodeStats()

    def _reset(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def feed(self, data: bytes) -> list[MAVLink_message]:
        out: list[MAVLink_message] = []
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:
            msgs = []
            self.stats.bad += 1
        for m in msgs:
            if isinstance(m, mavlink.MAVLink_bad_data) or m.get_type() == "BAD_DATA":
                self.stats.bad += 1
            else:
                self.stats.frames += 1
                out.append(m)
        if self.mav.buf_len() > 0:
            self.stats.truncated += 1
        self._reset()
        return out
