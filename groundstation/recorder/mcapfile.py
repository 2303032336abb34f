"""A lean MCAP writer for the recorder's hot path, built on the ``mcap`` package's records.

``mcap.writer.Writer`` costs 4–9 µs a message in Python (a ``Message`` object, eight
``struct.pack`` calls and seeks in a ``BytesIO``, statistics), which alone was 10 % of a core at
30 drones' full rates. Here a message inside a chunk is one ``struct.pack`` of its 31-byte record
head plus its data appended to a list (~1 µs); everything else — header, schemas, channels,
chunks, metadata, the summary (schemas, channels, statistics, chunk and metadata indexes, summary
offsets) and the footer with its CRC — is written with ``mcap.records``' own classes in the layout
``mcap.writer.Writer`` produces (schemas and channels inside the chunk of their first message,
each chunk followed by its message indexes). ``tests/recorder`` reads the files with mcap's
stream and indexed readers and checks CRCs, indexes and statistics.
"""

from __future__ import annotations

import functools
import struct
import zlib
from collections import defaultdict
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
_MSG = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish time
_MSG_FIXED = 22  # the message record's fields before its data

try:
    import lz4.frame as _lz4
except ImportError:  # pragma: no cover (a dependency of mcap)
    _lz4 = None


@functools.cache
def _index_struct(n: int) -> struct.Struct:
    """A message index record of n/2 (log time, offset) pairs: opcode, record length, channel,
    records length, the pairs."""
    return struct.Struct(f"<BQHI{n}Q")


def _record(rec: object) -> bytes:
    b = RecordBuilder()
    rec.write(b)  # type: ignore[attr-defined]
    return b.end()


class McapWriter:
    """``start``; ``register_schema``/``register_channel``/``add_message(s)``/``add_metadata``;
    ``flush`` (close the open chunk, flush the stream); ``finish`` (summary and footer)."""

    def __init__(
        self, stream: IO[bytes], chunk_size: int = 64 * 1024, compression: str = "lz4"
    ) -> None:
        if compression not in ("lz4", ""):
            raise ValueError(f"compression must be 'lz4' or '', got {compression!r}")
        self._out = stream
        self._pos = 0
        self._chunk_size = chunk_size
        self._compression = compression if _lz4 is not None else ""
        self._parts: list[bytes] = []
        self._size = 0
        self._n = 0
        self._t0 = 0
        self._t1 = 0
        self._index: dict[int, list[int]] = {}
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: defaultdict[int, int] = defaultdict(int)
        self._messages = 0
        self._start = 0
        self._end = 0

    def _write(self, data: bytes) -> None:
        self._out.write(data)
        self._pos += len(data)

    def start(self, library: str = "groundstation-recorder", profile: str = "") -> None:
        self._write(MAGIC + _record(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        s = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(s)
        self._in_chunk(_record(s))
        return s.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict | None = None
    ) -> int:
        ch = Channel(
            len(self._channels) + 1, topic, message_encoding, dict(metadata or {}), schema_id
        )
        self._channels.append(ch)
        self._in_chunk(_record(ch))
        return ch.id

    def _in_chunk(self, rec: bytes) -> None:
        self._parts.append(rec)
        self._size += len(rec)

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        n = len(data)
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = []
        idx += (log_time, self._size)
        self._parts += (
            _MSG.pack(5, _MSG_FIXED + n, channel_id, sequence, log_time, publish_time),
            data,
        )
        self._size += 31 + n
        if self._n:
            if log_time < self._t0:
                self._t0 = log_time
            elif log_time > self._t1:
                self._t1 = log_time
        else:
            self._t0 = self._t1 = log_time
        self._n += 1
        if self._size >= self._chunk_size:
            self._end_chunk()

    def add_messages(self, batch: list[tuple[int, int, bytes]]) -> None:
        """``add_message`` for many (channel id, log time, data): publish time = log time,
        sequence 0; the recorder's path (one call a batch, the loop on local variables)."""
        pack, limit = _MSG.pack, self._chunk_size
        index, parts, size = self._index, self._parts, self._size
        n, t0, t1 = self._n, self._t0, self._t1
        for ch, t, data in batch:
            idx = index.get(ch)
            if idx is None:
                idx = index[ch] = []
            idx += (t, size)
            m = len(data)
            parts += (pack(5, _MSG_FIXED + m, ch, 0, t, t), data)
            size += 31 + m
            if not n:
                t0 = t1 = t
            elif t < t0:
                t0 = t
            elif t > t1:
                t1 = t
            n += 1
            if size >= limit:
                self._size, self._n, self._t0, self._t1 = size, n, t0, t1
                self._end_chunk()
                index, parts, size, n = self._index, self._parts, 0, 0
        self._size, self._n, self._t0, self._t1 = size, n, t0, t1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        rec = _record(Metadata(name, dict(data)))
        self._metadata_indexes.append(MetadataIndex(self._pos, len(rec), name))
        self._write(rec)

    def _end_chunk(self) -> None:
        if not self._n:
            return
        raw = b"".join(self._parts)
        data = _lz4.compress(raw) if self._compression else raw  # type: ignore[union-attr]
        chunk = _record(
            Chunk(self._compression, data, self._t1, self._t0, zlib.crc32(raw), len(raw))
        )
        start = self._pos
        self._write(chunk)
        offsets: dict[int, int] = {}
        index_start = self._pos
        parts = []
        k = index_start
        counts = self._counts
        for ch, flat in self._index.items():
            m = len(flat)
            rec = _index_struct(m).pack(Opcode.MESSAGE_INDEX, 6 + 8 * m, ch, 8 * m, *flat)
            offsets[ch] = k
            k += len(rec)
            parts.append(rec)
            counts[ch] += m >> 1
        self._write(b"".join(parts))
        self._chunk_indexes.append(
            ChunkIndex(
                chunk_length=len(chunk),
                chunk_start_offset=start,
                compression=self._compression,
                compressed_size=len(data),
                message_end_time=self._t1,
                message_index_length=self._pos - index_start,
                message_index_offsets=offsets,
                message_start_time=self._t0,
                uncompressed_size=len(raw),
            )
        )
        if self._messages:
            self._start, self._end = min(self._start, self._t0), max(self._end, self._t1)
        else:
            self._start, self._end = self._t0, self._t1
        self._messages += self._n
        self._parts, self._size, self._n, self._index = [], 0, 0, {}

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the stream to the OS."""
        self._end_chunk()
        self._out.flush()

    def finish(self) -> None:
        """The open chunk, the data end, the summary and the footer: a complete file."""
        self._end_chunk()
        self._parts, self._size = [], 0  # schemas/channels of no message: in the summary only
        self._write(_record(DataEnd(0)))
        summary_start = self._pos
        groups: list[tuple[int, list[bytes]]] = [
            (Opcode.SCHEMA, [_record(s) for s in self._schemas]),
            (Opcode.CHANNEL, [_record(c) for c in self._channels]),
            (Opcode.STATISTICS, [_record(self._statistics())]),
            (Opcode.CHUNK_INDEX, [_record(i) for i in self._chunk_indexes]),
            (Opcode.METADATA_INDEX, [_record(i) for i in self._metadata_indexes]),
        ]
        body = b""
        offsets = []
        for opcode, recs in groups:
            if not recs:
                continue
            group = b"".join(recs)
            offsets.append(SummaryOffset(opcode, summary_start + len(body), len(group)))
            body += group
        offset_start = summary_start + len(body)
        body += b"".join(_record(o) for o in offsets)
        head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(head, zlib.crc32(body))
        self._write(body + _record(Footer(summary_start, offset_start, crc)) + MAGIC)
        self._out.flush()

    def _statistics(self) -> Statistics:
        return Statistics(
            attachment_count=0,
            channel_count=len(self._channels),
            channel_message_counts=dict(self._counts),
            chunk_count=len(self._chunk_indexes),
            message_count=self._messages,
            message_end_time=self._end,
            message_start_time=self._start,
            metadata_count=len(self._metadata_indexes),
            schema_count=len(self._schemas),
        )
