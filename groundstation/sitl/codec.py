"""MAVLink 2 encoding and decoding on pymavlink's ``ardupilotmega`` dialect, with no I/O.

pymavlink has no asyncio API: an :class:`Encoder` packs messages with a ``MAVLink`` object whose
file is a byte sink, a :class:`Decoder` feeds whole datagrams to ``parse_buffer``. Bad frames
(CRC, unknown id, bad prefix, truncated) are counted, never raised.

Signing (MAVLink 2, as ArduPilot once a key is set): an :class:`Encoder` given a vehicle's
:class:`~groundstation.secure.signing.Verifier` signs every frame with that vehicle's key, its
link id and the vehicle's timestamp; a :class:`Decoder` given one passes on only the frames it
accepts (correctly signed and in time, or RADIO_STATUS/RADIO) and counts the others by reason in
the verifier's stats. Without one, nothing changes: nothing is signed or checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

if TYPE_CHECKING:
    from groundstation.secure.signing import Verifier

MAVLink_message = mavlink.MAVLink_message


class _Sink:
    """A file-like object collecting written bytes."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []

    def write(self, b: bytes) -> None:
        self.chunks.append(bytes(b))


class Encoder:
    """Packs messages as MAVLink 2 from one (system, component), signed when given a signer."""

    def __init__(
        self,
        sysid: int,
        compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        signing: Verifier | None = None,
        link_id: int = 0,
    ) -> None:
        self._sink = _Sink()
        self.mav = mavlink.MAVLink(self._sink, srcSystem=sysid, srcComponent=compid)
        self.signing: Verifier | None = None
        self.set_signing(signing, link_id)

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @sysid.setter
    def sysid(self, value: int) -> None:
        self.mav.srcSystem = int(value)

    def set_signing(self, signing: Verifier | None, link_id: int = 0) -> None:
        """Sign with ``signing``'s key and timestamp as link ``link_id`` (None: stop)."""
        self.signing = signing
        s = self.mav.signing
        if signing is None:
            s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = None, False, 0, 0
        else:
            s.secret_key, s.sign_outgoing, s.link_id = signing.key, True, int(link_id)

    def encode(self, msg: MAVLink_message) -> bytes:
        """One frame (the sequence number advances; signed: the vehicle's timestamp too)."""
        if self.signing is not None:
            self.mav.signing.timestamp = self.signing.stamp()
        self.mav.send(msg)
        return self._sink.chunks.pop()


@dataclass
class DecodeStats:
    frames: int = 0
    bad: int = 0
    """Bad CRC, unknown message id, bad prefix or other undecodable bytes."""
    truncated: int = 0
    """Datagrams that ended inside a frame."""
    unauthenticated: int = 0
    """Frames refused by the verifier (unsigned, badly signed, replayed, ...: its stats say)."""


class Decoder:
    """Decodes datagrams; each datagram is parsed on its own (a truncated frame never swallows
    the next datagram). With a ``verifier``, only the frames it accepts are returned."""

    def __init__(self, verifier: Verifier | None = None) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.stats = DecodeStats()
        self.verifier = verifier
        self.authentic = 0
        """Frames of the last datagram that authenticate their sender: of a known message type
        (CRC checked) and, with a verifier, correctly signed (not merely on its accept list)."""

    def _reset(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def feed(self, data: bytes) -> list[MAVLink_message]:
        out: list[MAVLink_message] = []
        authentic = 0
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:
            msgs = []
            self.stats.bad += 1
        v = self.verifier
        for m in msgs:
            if isinstance(m, mavlink.MAVLink_bad_data) or m.get_type() == "BAD_DATA":
                self.stats.bad += 1
                continue
            self.stats.frames += 1
            if v is not None:
                ok0 = v.stats.ok
                if v.check(m.get_msgbuf()) is not None:
                    self.stats.unauthenticated += 1
                    continue
                authentic += v.stats.ok - ok0
            elif not isinstance(m, mavlink.MAVLink_unknown):
                authentic += 1
            out.append(m)
        if self.mav.buf_len() > 0:
            self.stats.truncated += 1
        self._reset()
        self.authentic = authentic
        return out
