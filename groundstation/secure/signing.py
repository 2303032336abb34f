"""MAVLink 2 signing between a companion (or ground station) and its flight controller.

Keys: one 32-byte secret per vehicle (MAVLink system id), in ``DIR/mavlink-<id>.key`` (mode 0600,
the directory 0700). :func:`generate_keys` writes them, :func:`load_key` reads one and refuses,
with the reason, a missing file, one of the wrong size, an all-zero key or a file others can
read; :func:`write_key` puts a key elsewhere (a companion's own directory) with the same care.
The flight controller and whatever speaks to it share the vehicle's key; a real ArduPilot gets it
over USB with SETUP_SIGNING (:func:`setup_signing_message`).

Signing as MAVLink 2 and ArduPilot do it (``mavlink_helpers.h`` ``mavlink_sign_packet`` /
``mavlink_signature_check``, ArduPilot ``libraries/GCS_MAVLink/GCS_Signing.cpp``):

- A signed frame has incompat flag 0x01 and a 13-byte trailer: link id (1 byte), timestamp
  (6 bytes, little endian, 10 µs units since 2015-01-01 00:00 UTC) and the first 6 bytes of
  SHA-256(key ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp).
- :class:`Verifier` checks input as ``mavlink_signature_check`` does, in its order: the signature
  first (a forged frame changes no state), then the timestamp of its stream (sender system,
  component, link id): it must be greater than the stream's last one (else ``replay``); a new
  stream is accepted if its timestamp is at most 60 s behind ours (``MAVLINK_SIGNING_TIMESTAMP_
  LIMIT``, else ``old_timestamp``) and while fewer than 16 streams are known
  (``MAVLINK_MAX_SIGNING_STREAMS``, else ``too_many_streams``). Our timestamp follows the newest
  one accepted. One verifier serves all the links of a vehicle (ArduPilot's ``signing_streams``
  is shared by its channels), so a frame captured on one link is a replay on another.
- Unsigned frames are refused (``unsigned``), and badly signed ones (``bad_signature``), except
  the messages ArduPilot's ``accept_unsigned_callback`` lets through: RADIO_STATUS and RADIO (what
  a telemetry radio injects). ArduPilot also accepts everything unsigned on MAVLINK_COMM_0 (USB on
  a board, "assumed to be secure"); a UDP link is not, so no link is exempt here.

pymavlink signs outgoing frames itself once :func:`setup_signing` is applied to a ``MAVLink``
object. It is not used to check input: ``MAVLink.check_signature`` (2.4.x) records a stream's
timestamp before it compares the signature, so one forged frame with a far-future timestamp
locks the real sender out; :class:`Verifier` does not.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

KEY_BYTES = 32
SIGNATURE_BLOCK = 13
"""Link id, 6-byte timestamp, 6-byte signature."""
EPOCH_2015 = 1420070400
"""Unix time of 2015-01-01 00:00 UTC, the signing timestamps' epoch."""
UNITS_PER_S = 100_000
"""Signing timestamps count 10 µs."""
TIMESTAMP_LIMIT = 60 * UNITS_PER_S
"""A new stream's timestamp may be this far behind ours (MAVLINK_SIGNING_TIMESTAMP_LIMIT, 60 s)."""
MAX_STREAMS = 16
"""Streams (sysid, compid, link id) remembered (MAVLINK_MAX_SIGNING_STREAMS)."""
MSG_RADIO_STATUS = 109
MSG_RADIO = 166
ACCEPT_UNSIGNED = frozenset({MSG_RADIO_STATUS, MSG_RADIO})
"""Messages ArduPilot accepts unsigned or badly signed (GCS_Signing.cpp ``accept_list``)."""
REASONS = ("unsigned", "bad_signature", "replay", "old_timestamp", "too_many_streams")
"""Why a frame was refused, as :class:`SigningStats` counts them."""
KEY_FILE = "mavlink-{id}.key"
DIR_MODE = 0o700
FILE_MODE = 0o600


class SigningKeyError(ValueError):
    """A signing key that cannot be written or read as asked (the message says why)."""


# --- keys -----------------------------------------------------------------------------------------


def _check_id(vehicle_id: int) -> int:
    if (
        isinstance(vehicle_id, bool)
        or not isinstance(vehicle_id, int)
        or not 1 <= vehicle_id <= 255
    ):
        raise SigningKeyError(f"vehicle id {vehicle_id!r}: a MAVLink system id is 1-255")
    return vehicle_id


def key_path(directory: str | os.PathLike[str], vehicle_id: int) -> Path:
    """Where vehicle ``vehicle_id``'s key is in ``directory``."""
    return Path(directory) / KEY_FILE.format(id=_check_id(vehicle_id))


def generate_keys(
    directory: str | os.PathLike[str], ids: Iterable[int], *, overwrite: bool = False
) -> dict[int, Path]:
    """A new random key per vehicle id in ``directory`` (created 0700 if missing), each file
    0600. An existing key is an error unless ``overwrite`` (rotation: replaced atomically)."""
    d = Path(directory)
    paths = {i: key_path(d, i) for i in sorted({_check_id(i) for i in ids})}
    if not overwrite:
        there = [str(p) for p in paths.values() if p.exists()]
        if there:
            raise SigningKeyError(
                f"signing keys exist: {', '.join(there)} (overwrite=True replaces them)"
            )
    for p in paths.values():
        write_key(p, secrets.token_bytes(KEY_BYTES), overwrite=overwrite)
    return paths


def write_key(path: str | os.PathLike[str], key: bytes, *, overwrite: bool = False) -> Path:
    """``key`` into ``path`` (mode 0600, written to a temporary file and renamed; the directory
    created 0700 if missing): to give a companion's role directory its vehicle's key."""
    p = Path(path)
    if len(key) != KEY_BYTES or not any(key):
        raise SigningKeyError(f"a MAVLink signing key is {KEY_BYTES} bytes, not all zero")
    if p.exists() and not overwrite:
        raise SigningKeyError(f"signing key {p} exists (overwrite=True replaces it)")
    d = p.parent
    if not d.exists():
        d.mkdir(mode=DIR_MODE, parents=True)
        os.chmod(d, DIR_MODE)  # mkdir's mode is masked by the umask
    elif not d.is_dir():
        raise SigningKeyError(f"{d} is not a directory")
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".mavlink-", suffix=".tmp")  # 0600
    try:
        os.fchmod(fd, FILE_MODE)
        os.write(fd, bytes(key))
        os.fsync(fd)
    finally:
        os.close(fd)
    try:
        os.replace(tmp, p)
    except OSError:
        os.unlink(tmp)
        raise
    return p


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in ``path`` (raw, or 64 hex digits); :class:`SigningKeyError` says what is
    wrong with a missing, unreadable, too open, short, long or all-zero key file."""
    p = Path(path)
    try:
        st = p.stat()
        if not p.is_file():
            raise SigningKeyError(f"{p} is not a key file")
        data = p.read_bytes()
    except FileNotFoundError:
        raise SigningKeyError(
            f"no MAVLink signing key at {p} (make the vehicles' keys with "
            "`groundstation secure init DIR`, or groundstation.secure.signing.generate_keys)"
        ) from None
    except PermissionError:
        raise SigningKeyError(f"cannot read the signing key {p}: permission denied") from None
    if st.st_mode & 0o077:
        raise SigningKeyError(
            f"signing key {p} is accessible by others (mode {st.st_mode & 0o777:04o}): "
            f"chmod 600 {p}"
        )
    key = data
    if len(data) != KEY_BYTES:
        text = data.strip()
        try:
            key = bytes.fromhex(text.decode("ascii")) if len(text) == 2 * KEY_BYTES else b""
        except (UnicodeDecodeError, ValueError):
            key = b""
        if len(key) != KEY_BYTES:
            raise SigningKeyError(
                f"signing key {p} holds {len(data)} bytes; a MAVLink signing key is "
                f"{KEY_BYTES} bytes (or {2 * KEY_BYTES} hex digits)"
            )
    if not any(key):
        raise SigningKeyError(
            f"signing key {p} is all zero (ArduPilot reads an all-zero key as signing disabled)"
        )
    return key


def load_keys(directory: str | os.PathLike[str], ids: Iterable[int]) -> dict[int, bytes]:
    """Every vehicle's key from ``directory`` (:func:`key_path`), by system id."""
    return {i: load_key(key_path(directory, i)) for i in ids}


# --- timestamps -----------------------------------------------------------------------------------


def timestamp_now(unix: float | None = None) -> int:
    """A signing timestamp (10 µs since 2015) for Unix time ``unix`` (default now)."""
    t = time.time() if unix is None else unix
    return max(int((t - EPOCH_2015) * UNITS_PER_S), 0)


# --- outgoing (pymavlink) ----------------------------------------------------------------------


def setup_signing(mav: Any, key: bytes, link_id: int = 0, timestamp: int | None = None) -> None:
    """Sign every frame a pymavlink ``MAVLink`` object packs from now on (as
    ``mavutil.mavfile.setup_signing``): ``key``, link id ``link_id``, the timestamp from now (or
    ``timestamp``). pymavlink adds 1 to the timestamp per frame; :func:`advance` keeps it on the
    clock. Do not parse input with the same object (module docstring: use :class:`Verifier`)."""
    if len(key) != KEY_BYTES:
        raise SigningKeyError(f"a MAVLink signing key is {KEY_BYTES} bytes, got {len(key)}")
    if not 0 <= link_id <= 255:
        raise SigningKeyError(f"link id {link_id}: 0-255")
    mav.signing.secret_key = bytes(key)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = int(link_id)
    mav.signing.allow_unsigned_callback = None
    mav.signing.timestamp = timestamp_now() if timestamp is None else int(timestamp)


def advance(mav: Any, timestamp: int | None = None) -> None:
    """Bring ``mav``'s signing timestamp up to now (never back): a sender whose timestamp only
    counts its frames falls behind the clock, and a restarted receiver (which starts from its
    clock) would refuse it as older than 60 s."""
    ts = timestamp_now() if timestamp is None else timestamp
    if ts > mav.signing.timestamp:
        mav.signing.timestamp = ts


def setup_signing_message(
    target_system: int, target_component: int, key: bytes, timestamp: int | None = None
) -> Any:
    """SETUP_SIGNING giving ``key`` to a real flight controller (send it over USB, which
    ArduPilot accepts unsigned; it stores the key and signs from then on)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    if len(key) != KEY_BYTES:
        raise SigningKeyError(f"a MAVLink signing key is {KEY_BYTES} bytes, got {len(key)}")
    ts = timestamp_now() if timestamp is None else timestamp
    return mavlink.MAVLink_setup_signing_message(target_system, target_component, list(key), ts)


# --- incoming -------------------------------------------------------------------------------------


@dataclass
class SigningStats:
    """Frames checked by a :class:`Verifier`, accepted and refused by reason."""

    ok: int = 0
    """Correctly signed, in time."""
    accepted_unsigned: int = 0
    """Unsigned or badly signed but on the accept list (RADIO_STATUS, RADIO)."""
    unsigned: int = 0
    bad_signature: int = 0
    replay: int = 0
    """Timestamp not after its stream's last one."""
    old_timestamp: int = 0
    """A new stream more than 60 s behind our timestamp."""
    too_many_streams: int = 0

    @property
    def refused(self) -> int:
        return (
            self.unsigned
            + self.bad_signature
            + self.replay
            + self.old_timestamp
            + self.too_many_streams
        )

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class Verifier:
    """Checks frames against one key as ArduPilot does (module docstring), and holds the
    vehicle's signing timestamp for what it sends (:meth:`stamp`)."""

    def __init__(
        self,
        key: bytes,
        timestamp: int | None = None,
        *,
        accept_unsigned: frozenset[int] = ACCEPT_UNSIGNED,
        max_streams: int = MAX_STREAMS,
        clock: Callable[[], int] = timestamp_now,
    ) -> None:
        if len(key) != KEY_BYTES:
            raise SigningKeyError(f"a MAVLink signing key is {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self.clock = clock
        self.timestamp = clock() if timestamp is None else int(timestamp)
        """Ours: the newest accepted or sent, or the clock (10 µs since 2015)."""
        self.streams: dict[tuple[int, int, int], int] = {}
        """(sysid, compid, link id) → the last timestamp accepted."""
        self.accept_unsigned = accept_unsigned
        self.max_streams = max_streams
        self.stats = SigningStats()
        self.last_reason: str | None = None

    def check(self, frame: bytes | bytearray | memoryview) -> str | None:
        """None if ``frame`` (one whole MAVLink frame, CRC already checked) is accepted, else why
        it is refused (one of :data:`REASONS`, counted)."""
        n = len(frame)
        if n >= 10 and frame[0] == 0xFD:
            signed = frame[2] & 0x01
            sysid, compid = frame[5], frame[6]
            msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        elif n >= 6:  # MAVLink 1 cannot be signed
            signed, sysid, compid, msgid = 0, frame[3], frame[4], frame[5]
        else:
            signed, sysid, compid, msgid = 0, -1, -1, -1
        if not signed:
            reason: str | None = "unsigned"
        elif n < 10 + 2 + SIGNATURE_BLOCK:
            reason = "bad_signature"
        else:
            reason = self._verify(bytes(frame), sysid, compid)
        st = self.stats
        if reason is None:
            st.ok += 1
        elif msgid in self.accept_unsigned:
            st.accepted_unsigned += 1
            reason = None
        else:
            setattr(st, reason, getattr(st, reason) + 1)
        self.last_reason = reason
        return reason

    def _verify(self, frame: bytes, sysid: int, compid: int) -> str | None:
        sig = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(sig, frame[-6:]):
            return "bad_signature"  # before anything is remembered: a forgery changes nothing
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (sysid, compid, link_id)
        last = self.streams.get(stream)
        if last is None:
            if len(self.streams) >= self.max_streams:
                return "too_many_streams"
            if ts + TIMESTAMP_LIMIT < self.timestamp:
                return "old_timestamp"
        elif ts <= last:
            return "replay"
        self.streams[stream] = ts
        if ts > self.timestamp:
            self.timestamp = ts
        return None

    def stamp(self) -> int:
        """The timestamp for the next frame sent: after every one sent or accepted, and not
        behind the clock."""
        ts = max(self.timestamp + 1, self.clock())
        self.timestamp = ts
        return ts


def signature_ok(key: bytes, frame: bytes | bytearray) -> bool:
    """Whether ``frame`` carries a correct signature for ``key`` (no timestamp check; tests)."""
    if len(frame) < 10 + 2 + SIGNATURE_BLOCK or frame[0] != 0xFD or not frame[2] & 1:
        return False
    sig = hashlib.sha256(bytes(key) + bytes(frame[:-6])).digest()[:6]
    return hmac.compare_digest(sig, bytes(frame[-6:]))
