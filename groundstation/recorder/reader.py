"""Reading recordings, complete or cut short, record by record.

A recording killed mid-write has no summary, no footer and possibly half a chunk at its end.
:func:`read_messages` therefore reads from the start with mcap's ``StreamReader`` (never the
summary-based reader, which needs the footer), through a file wrapper that turns a short read
into "truncated here", and checks each chunk's CRC before yielding its messages: every message of
every complete chunk comes out, in file order, and nothing of a damaged one. :func:`copy_messages`
writes what was read into a new, complete and indexed file (``groundstation log check --out``).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import InvalidMagic
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer


class NotMcapError(ValueError):
    """The file does not start with MCAP's magic bytes."""


class _TruncatedError(EOFError):
    pass


class _Exact:
    """A read-only file whose short read raises (the stream reader would parse the rest)."""

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        self.pos += len(data)
        if n > 0 and len(data) < n:
            where = "after" if not data else "inside a record at"
            raise _TruncatedError(f"the file ends {where} byte {self.pos} (no footer: cut short)")
        return data


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One message of a recording."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    schema_name: str
    encoding: str
    sequence: int = 0
    channel_id: int = 0

    def json(self) -> Any:
        """The message decoded (JSON channels)."""
        return json.loads(self.data)


@dataclass
class ReadReport:
    """How a read went; filled in while :func:`read_messages` iterates."""

    size: int = 0
    messages: int = 0
    chunks: int = 0
    complete: bool = False
    """The footer was reached: the file was closed properly."""
    good_bytes: int = 0
    """End of the last record read in full."""
    stopped: str = ""
    """Why reading stopped early (empty for a complete file)."""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict, repr=False)
    channels: dict[int, Channel] = field(default_factory=dict, repr=False)


def read_messages(path: str | Path, report: ReadReport | None = None) -> Iterator[RecordedMessage]:
    """Every readable message of ``path`` in file order (chunk by chunk, so time order within a
    topic only as written). Raises FileNotFoundError/OSError when it cannot be opened and
    :class:`NotMcapError` when it is not MCAP; a truncated or damaged tail only ends the
    iteration (``report.stopped`` says where and why)."""
    rep = report if report is not None else ReadReport()
    p = Path(path)
    with open(p, "rb") as f:
        rep.size = p.stat().st_size
        src = _Exact(f)
        try:
            head = src.read(8)
        except _TruncatedError:
            raise NotMcapError(f"{p} is not an MCAP file ({rep.size} bytes)") from None
        if head != b"\x89MCAP0\r\n":
            raise NotMcapError(f"{p} is not an MCAP file (it starts with {head[:8]!r})")
        reader = StreamReader(src, skip_magic=True, emit_chunks=True)  # type: ignore[arg-type]
        rep.good_bytes = src.pos
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    inner = breakup_chunk(rec, validate_crc=True)
                    rep.chunks += 1
                    rep.good_bytes = src.pos
                    for r in inner:
                        if (m := _take(r, rep)) is not None:
                            yield m
                    continue
                rep.good_bytes = src.pos
                if isinstance(rec, Footer):
                    tail = src.read(8)
                    rep.complete = tail == head
                    rep.good_bytes = src.pos
                    break
                if isinstance(rec, Metadata):
                    rep.metadata[rec.name] = dict(rec.metadata)
                elif not isinstance(rec, DataEnd) and (m := _take(rec, rep)) is not None:
                    yield m
            else:
                rep.stopped = f"no footer after byte {rep.good_bytes}"
        except (_TruncatedError, InvalidMagic) as e:
            rep.stopped = str(e)
        except Exception as e:  # a damaged record or chunk: stop at the last good one
            rep.stopped = f"damaged record after byte {rep.good_bytes}: {type(e).__name__}: {e}"


def _take(rec: Any, rep: ReadReport) -> RecordedMessage | None:
    if isinstance(rec, Message):
        ch = rep.channels.get(rec.channel_id)
        if ch is None:
            return None  # a message without its channel cannot be interpreted
        sc = rep.schemas.get(ch.schema_id)
        rep.messages += 1
        return RecordedMessage(
            ch.topic,
            rec.log_time,
            rec.publish_time,
            rec.data,
            sc.name if sc else "",
            ch.message_encoding,
            rec.sequence,
            rec.channel_id,
        )
    if isinstance(rec, Schema):
        rep.schemas[rec.id] = rec
    elif isinstance(rec, Channel):
        rep.channels[rec.id] = rec
    return None


def copy_messages(src: str | Path, dst: str | Path, chunk_size: int = 1024 * 1024) -> ReadReport:
    """Write every readable message of ``src`` (and its metadata) to ``dst``: a complete, indexed
    MCAP file, the same schemas and channels. Returns the read report of ``src``."""
    rep = ReadReport()
    out = Path(dst)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.LZ4)
        w.start(profile="", library="groundstation-recorder")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for m in read_messages(src, rep):
            ch = rep.channels[m.channel_id]
            cid = channel_ids.get(ch.id)
            if cid is None:
                sid = 0
                if ch.schema_id:
                    sid = schema_ids.get(ch.schema_id, 0)
                    if not sid and (sc := rep.schemas.get(ch.schema_id)) is not None:
                        sid = schema_ids[sc.id] = w.register_schema(sc.name, sc.encoding, sc.data)
                cid = channel_ids[ch.id] = w.register_channel(
                    ch.topic, ch.message_encoding, sid, dict(ch.metadata)
                )
            w.add_message(cid, m.log_time_ns, m.data, m.publish_time_ns, m.sequence)
        for name, data in rep.metadata.items():
            w.add_metadata(name, data)
        w.finish()
    return rep
