"""Recordings read with the ``mcap`` library's own readers, not ours: the summary (schemas,
channels, statistics, chunk indexes), indexed reads by topic and time, CRCs and message indexes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk

from groundstation.recorder import Recorder, copy_messages, read_messages
from tests.recorder.conftest import T0


def test_mcap_reader_sees_schemas_channels_and_statistics(recording: Path) -> None:
    with open(recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        schemas = {s.name: s for s in summary.schemas.values()}
        assert {"foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.Log"} <= set(schemas)
        for s in schemas.values():
            assert s.encoding == "jsonschema"
            body = json.loads(s.data)
            assert body["title"] == s.name and body["type"] == "object"
        pose = json.loads(schemas["foxglove.PoseInFrame"].data)
        assert set(pose["properties"]["pose"]["properties"]) == {"position", "orientation"}
        topics = {c.topic: c for c in summary.channels.values()}
        assert len(topics) == 17 and all(c.message_encoding == "json" for c in topics.values())
        assert summary.schemas[topics["/drone/1/pose_out"].schema_id].name == "foxglove.PoseInFrame"
        st = summary.statistics
        assert st.message_count == 17 and st.channel_count == 17 and st.chunk_count == 1
        assert st.schema_count == len(schemas) and st.metadata_count == 1
        assert sum(st.channel_message_counts.values()) == 17
        assert st.message_start_time == T0 and st.message_end_time == T0 + 1
        assert [m.name for m in reader.iter_metadata()] == ["groundstation"]
        n = 0
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.id == channel.schema_id
            json.loads(message.data)
            n += 1
        assert n == 17


def test_indexed_reads_by_topic_and_time_over_many_chunks(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    path = tmp_path / "many.mcap"
    times = np.sort(rng.integers(0, 10**9, size=2000)) + T0
    with Recorder(path, chunk_size=2048) as rec:
        for k, t in enumerate(times.tolist()):
            rec.write(f"/t/{k % 4}", t, {"k": k})
    with open(path, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None and s.statistics.message_count == 2000
        assert len(s.chunk_indexes) == s.statistics.chunk_count > 20
        got = [json.loads(m.data)["k"] for _, _, m in reader.iter_messages(topics=["/t/2"])]
        assert got == list(range(2, 2000, 4))
        lo, hi = int(times[500]), int(times[1500])
        got = [m.log_time for _, _, m in reader.iter_messages(starting_at=lo, ending_before=hi)]
        assert got == sorted(t for t in times.tolist() if lo <= t < hi)


def test_crcs_and_message_indexes_agree_with_the_chunks(tmp_path: Path) -> None:
    """Every chunk's CRC checks, and its message index points at each message's offset in it."""
    path = tmp_path / "idx.mcap"
    with Recorder(path, chunk_size=1500) as rec:
        for k in range(300):
            rec.write(f"/i/{k % 3}", T0 + 7 * k, {"k": k})
    chunk: Chunk | None = None
    indexes: list[ChunkIndex] = []
    checked = 0
    with open(path, "rb") as f:
        for rec_ in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
            if isinstance(rec_, Chunk):
                chunk = rec_
                records = breakup_chunk(chunk, validate_crc=True)
                assert records
            elif isinstance(rec_, MessageIndex):
                assert chunk is not None
                data = _uncompressed(chunk)
                for log_time, offset in rec_.records:
                    # a message record: opcode 5, length, channel id, sequence, log time
                    assert data[offset] == 5
                    assert (
                        int.from_bytes(data[offset + 9 : offset + 11], "little") == rec_.channel_id
                    )
                    assert int.from_bytes(data[offset + 15 : offset + 23], "little") == log_time
                    checked += 1
            elif isinstance(rec_, ChunkIndex):
                indexes.append(rec_)
    assert checked == 300 and len(indexes) > 5


def _uncompressed(chunk: Chunk) -> bytes:
    import lz4.frame

    return lz4.frame.decompress(chunk.data) if chunk.compression == "lz4" else chunk.data


def test_a_repaired_copy_reads_with_the_mcap_library(recording: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(recording.read_bytes()[:-200])  # footer and summary gone
    fixed = tmp_path / "fixed.mcap"
    rep = copy_messages(cut, fixed)
    assert not rep.complete and rep.messages == 17
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == 17
        topics = sorted(c.topic for _, c, _ in reader.iter_messages())
    assert topics == sorted(m.topic for m in read_messages(recording))
