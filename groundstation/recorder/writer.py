"""The :class:`Recorder`: MCAP written on a background thread, never blocking its callers.

A call (``write``, ``pose_in``, ``telemetry`` ...) appends one tuple to a bounded deque (no lock,
no wake-up: ~1 µs) or, when the deque is full, counts a drop. The writer thread wakes every
``poll_s``, encodes what is queued (:mod:`~groundstation.recorder.encode`), registers a topic's
schema and channel when its first message comes, and adds the messages to the open chunk (LZ4,
``chunk_size`` bytes). Every ``flush_s`` it drains the queue and flushes: the open chunk and its
message indexes go to the file and the file to the OS, so a ``kill -9`` loses only what was queued
since the last flush (plus the few milliseconds a flush takes); :func:`~groundstation.recorder.
reader.read_messages` reads such a file up to its last complete chunk. ``close()`` drains, writes
the summary and footer: a complete, indexed file.

An error opening or writing the file (disk full, I/O error, a vanished disk) calls ``on_error``
(from the writer thread) once and stops the recording: later calls return False and count as
``discarded``. A message that cannot be encoded calls ``on_error`` once per topic and counts as
``bad``. Nothing raises into a caller.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from groundstation.recorder import encode, topics
from groundstation.recorder.mcapfile import McapWriter
from groundstation.recorder.scene import SceneFrame, scene
from groundstation.recorder.schemas import Schema, schema_for_topic

ErrorHook = Callable[[str], None]
_BATCH = 64
"""Messages the writer encodes before it lets other threads have the GIL (time.sleep(0))."""


@dataclass
class RecorderStats:
    """Counters of one recording (a snapshot)."""

    path: str = ""
    written: int = 0
    """Messages added to the file (on disk at the next flush)."""
    dropped: int = 0
    """Refused because the queue was full."""
    discarded: int = 0
    """Refused because the recording had stopped (a write error, or after close)."""
    bad: int = 0
    """Could not be encoded (on_error names the topic once)."""
    queued: int = 0
    bytes: int = 0
    """File size at the last flush."""
    flushes: int = 0
    errors: list[str] = field(default_factory=list)
    failed: bool = False
    closed: bool = False
    writer_cpu_s: float = 0.0
    """CPU time of the writer thread so far."""


class Recorder:
    """Record messages to an MCAP file on a background thread; see the module docstring.

    ``output`` is a path (its folder is created; an existing file is never overwritten: ``_2``,
    ``_3`` … are tried) or a binary file object (flushed, not closed). ``log_time_ns`` arguments
    are UNIX-epoch nanoseconds (the station's ``wall_ns()``), so recordings of different processes
    line up; payloads must not be mutated after the call (they are encoded later).
    """

    def __init__(
        self,
        output: str | os.PathLike[str] | IO[bytes],
        *,
        on_error: ErrorHook | None = None,
        flush_s: float = 0.5,
        poll_s: float = 0.05,
        chunk_size: int = 64 * 1024,
        queue_max: int = 200_000,
        compression: str = "lz4",
        fsync: bool = False,
        metadata: dict[str, str] | None = None,
    ) -> None:
        if flush_s <= 0 or poll_s <= 0:
            raise ValueError("flush_s and poll_s must be > 0")
        self._output = output
        self.path = "" if hasattr(output, "write") else str(output)
        self._on_error = on_error
        self._flush_s = float(flush_s)
        self._poll_s = min(float(poll_s), self._flush_s)
        self._chunk_size = int(chunk_size)
        self._max = int(queue_max)
        if compression not in ("lz4", ""):
            raise ValueError(f"compression must be 'lz4' or '', got {compression!r}")
        self._compression = compression
        self._fsync = fsync
        self._metadata = dict(metadata or {})
        self._q: deque[tuple[str, int, encode.Encoder, Any, Schema | None]] = deque()
        self._accepting = True
        self._lock = threading.Lock()  # counters of the rare paths only
        self._closing = threading.Event()
        self._done = threading.Event()
        self._stats = RecorderStats(path=self.path)
        self._channels: dict[str, int] = {}
        self._schemas: dict[Schema, int] = {}
        self._bad_topics: set[str] = set()
        self._stream: IO[bytes] | None = None
        self._writer: McapWriter | None = None
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    # --- the callers' side (any thread) ---------------------------------------------------------

    def _put(self, topic: str, t_ns: int, enc: encode.Encoder, value: Any, schema: Any) -> bool:
        if not self._accepting:
            with self._lock:
                self._stats.discarded += 1
            return False
        if len(self._q) >= self._max:
            with self._lock:
                self._stats.dropped += 1
            return False
        self._q.append((topic, t_ns, enc, value, schema))
        return True

    def write(
        self, topic: str, log_time_ns: int, payload: Any, schema: Schema | None = None
    ) -> bool:
        """Record one JSON message: ``payload`` is JSON bytes/str, a dict (numpy values, enums,
        dataclasses and pydantic models inside are fine) or a pydantic model. ``schema``: the
        channel's when this is the topic's first message (default: by the topic's last segment,
        :func:`~groundstation.recorder.schemas.schema_for_topic`). False: dropped or stopped."""
        return self._put(topic, log_time_ns, encode.json_value, payload, schema)

    def pose_in(self, drone: int, t_ns: int, pos: Any, quat: Any = (1.0, 0.0, 0.0, 0.0)) -> bool:
        """A drone's mocap pose as received (quaternion w, x, y, z)."""
        return self._put(f"/drone/{drone}/pose_in", t_ns, encode.pose, (pos, quat), None)

    def pose_out(self, drone: int, t_ns: int, pos: Any, quat: Any, stamp_ns: int, seq: int) -> bool:
        """The pose relayed to a drone's companion, with its bus stamp and sequence number."""
        value = (pos, quat, stamp_ns, seq)
        return self._put(f"/drone/{drone}/pose_out", t_ns, encode.pose_out, value, None)

    def pose_relayed(
        self, drone: int, t_ns: int, pos: Any, quat: Any, stamp_ns: int, seq: int
    ) -> bool:
        """``pose_in`` and ``pose_out`` of a pose received and relayed, in one call (the station's
        hot path: one queue entry, the numbers formatted once)."""
        value = (f"/drone/{drone}/pose_out", pos, quat, stamp_ns, seq)
        return self._put(f"/drone/{drone}/pose_in", t_ns, encode.pose_pair, value, None)

    def payload_pose(self, t_ns: int, pos: Any, quat: Any = (1.0, 0.0, 0.0, 0.0)) -> bool:
        """The payload's mocap pose."""
        return self._put(topics.PAYLOAD_POSE, t_ns, encode.pose, (pos, quat), None)

    def setpoint(self, drone: int, t_ns: int, sp: Any) -> bool:
        """A setpoint sent (``pos, vel, acc, yaw, t, flags``: the bus codec's ``Setpoint``)."""
        return self._put(f"/drone/{drone}/setpoint", t_ns, encode.setpoint, sp, None)

    def telemetry(self, drone: int, t_ns: int, tel: Any) -> bool:
        """A companion's telemetry (the bus codec's ``Telemetry``)."""
        return self._put(f"/drone/{drone}/telemetry", t_ns, encode.telemetry, tel, None)

    def observer(self, drone: int, t_ns: int, obs: Any) -> bool:
        """A companion's observer estimates (the bus codec's ``Observer``)."""
        return self._put(f"/drone/{drone}/observer", t_ns, encode.observer, obs, None)

    def drone_event(self, drone: int, t_ns: int, ev: Any) -> bool:
        """A drone's event (the bus codec's ``Event``) as a foxglove.Log."""
        value = (f"drone {drone}", ev)
        return self._put(f"/drone/{drone}/event", t_ns, encode.event, value, None)

    def station_event(self, t_ns: int, ev: Any) -> bool:
        """A station event (the API's ``StationEvent``) as a foxglove.Log on /station/event."""
        value = (f"station/{getattr(ev, 'source', '')}", ev)
        return self._put("/station/event", t_ns, encode.event, value, None)

    def command(self, drone: int, t_ns: int, seq: int, cmd: Any) -> bool:
        """A command sent (each retry too), with its sequence number."""
        return self._put(f"/drone/{drone}/command", t_ns, encode.command, (seq, cmd), None)

    def ack(self, drone: int, t_ns: int, ack: Any) -> bool:
        """An ack received."""
        return self._put(f"/drone/{drone}/ack", t_ns, encode.ack, ack, None)

    def api(self, t_ns: int, verb: str, request: Any, reply: Any, seconds: float = 0.0) -> bool:
        """One API request and its reply (bytes as on the bus)."""
        value = (verb, request, reply, seconds)
        return self._put("/station/api", t_ns, encode.api_call, value, None)

    def decision(self, t_ns: int, decision: Any) -> bool:
        """A formation/goto decision (the API's ``Decision``)."""
        return self.write("/station/decision", t_ns, decision)

    def transition(self, t_ns: int, old: Any, new: Any, event: Any = "", reason: str = "") -> bool:
        """A flight-state transition."""
        value = (old, new, event, reason)
        return self._put("/station/transition", t_ns, encode.transition, value, None)

    def preflight(self, t_ns: int, report: Any) -> bool:
        """A preflight report."""
        return self.write("/station/preflight", t_ns, report)

    def status(self, t_ns: int, status: Any) -> bool:
        """A station status snapshot."""
        return self.write("/station/status", t_ns, status)

    def mission(self, t_ns: int, name: str, text: str | bytes) -> bool:
        """The mission flown: its text and SHA-256."""
        return self._put(topics.MISSION, t_ns, encode.mission, (name, text), None)

    def scene(self, t_ns: int, frame: SceneFrame) -> bool:
        """Drones, payload and cables for a 3D viewer (a few Hz is plenty)."""
        return self._put(topics.SCENE, t_ns, scene, frame, None)

    @property
    def failed(self) -> bool:
        return self._stats.failed

    def stats(self) -> RecorderStats:
        """A snapshot of the counters."""
        with self._lock:
            s = RecorderStats(**{**self._stats.__dict__, "errors": list(self._stats.errors)})
        s.queued = len(self._q)
        return s

    def close(self, timeout: float = 10.0) -> RecorderStats:
        """Stop accepting, write what is queued, the summary and the footer; idempotent."""
        self._accepting = False
        self._closing.set()
        if threading.current_thread() is not self._thread:  # on_error may call close()
            self._done.wait(timeout)
        return self.stats()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the writer thread ----------------------------------------------------------------------

    def _run(self) -> None:
        try:
            if self._open():
                self._loop()
        finally:
            self._stats.writer_cpu_s = time.thread_time()
            self._stats.closed = True
            self._done.set()

    def _open(self) -> bool:
        try:
            out = self._output
            if hasattr(out, "write"):
                self._stream = out  # type: ignore[assignment]
            else:
                self._stream = _open_new(Path(out))  # type: ignore[arg-type]
                self.path = self._stats.path = str(self._stream.name)
            w = McapWriter(self._stream, self._chunk_size, self._compression)
            w.start()
            if self._metadata:
                w.add_metadata("groundstation", self._metadata)
            self._writer = w
        except Exception as e:  # OSError, or a file object that raises anything
            self._fail(f"cannot open the recording {self.path or self._output!r}: {_why(e)}")
            return False
        return self._flush()

    def _loop(self) -> None:
        period = self._flush_s
        next_flush = time.monotonic() + period
        while True:
            now = time.monotonic()
            closing = self._closing.wait(max(0.0, min(self._poll_s, next_flush - now)))
            if not self._drain():
                return
            now = time.monotonic()
            if closing:
                self._finish()
                return
            if now >= next_flush:
                if not self._flush():
                    return
                next_flush += period
                if next_flush < now:  # fell behind (a stalled disk): no burst of flushes
                    next_flush = now + period
            self._stats.writer_cpu_s = time.thread_time()

    def _drain(self) -> bool:
        q, pop = self._q, self._q.popleft
        add = self._writer.add_messages  # type: ignore[union-attr]
        channels = self._channels
        n = 0
        batch: list[tuple[int, int, bytes]] = []
        try:
            while q:
                batch = []
                for _ in range(min(len(q), _BATCH)):
                    topic, t, enc, value, schema = pop()
                    try:
                        data = enc(value, t)
                    except Exception as e:
                        self._bad(topic, e)
                        continue
                    if type(data) is bytes:
                        ch = channels.get(topic) or self._channel(topic, schema)
                        batch.append((ch, t, data))
                        continue
                    for tp, tt, dd in data:  # several messages from one call
                        tp = tp or topic
                        batch.append((channels.get(tp) or self._channel(tp, schema), tt, dd))
                add(batch)
                n += len(batch)
                batch = []
                time.sleep(0)  # let the station's threads have the GIL between batches
        except Exception as e:
            with self._lock:
                self._stats.discarded += len(batch)  # the batch being written
            self._fail(f"recording {self.path} stopped: {_why(e)}")
            return False
        finally:
            self._stats.written += n
        return True

    def _channel(self, topic: str, schema: Schema | None) -> int:
        w = self._writer
        assert w is not None
        s = schema or schema_for_topic(topic)
        sid = self._schemas.get(s)
        if sid is None:
            sid = self._schemas[s] = w.register_schema(s.name, "jsonschema", s.data)
        ch = self._channels[topic] = w.register_channel(topic, "json", sid)
        return ch

    def _flush(self) -> bool:
        try:
            assert self._writer is not None and self._stream is not None
            self._writer.flush()
            if self._fsync:
                os.fsync(self._stream.fileno())
            self._stats.flushes += 1
            with contextlib.suppress(OSError, ValueError, AttributeError):
                self._stats.bytes = self._stream.tell()
            return True
        except Exception as e:
            self._fail(f"recording {self.path} stopped: {_why(e)}")
            return False

    def _finish(self) -> None:
        try:
            assert self._writer is not None and self._stream is not None
            self._writer.finish()
            self._stream.flush()
            if self._fsync:
                os.fsync(self._stream.fileno())
            with contextlib.suppress(OSError, ValueError, AttributeError):
                self._stats.bytes = self._stream.tell()
            if self._stream is not self._output:
                self._stream.close()
        except Exception as e:
            self._fail(f"recording {self.path} not finished: {_why(e)}")

    def _bad(self, topic: str, e: Exception) -> None:
        with self._lock:
            self._stats.bad += 1
        if topic not in self._bad_topics:
            self._bad_topics.add(topic)
            self._report(f"recorder: a message on {topic} cannot be recorded: {_why(e)}")

    def _fail(self, why: str) -> None:
        self._accepting = False
        if self._stats.failed:  # reported once
            return
        with self._lock:
            self._stats.failed = True
            self._stats.discarded += len(self._q)
            self._q.clear()
        if self._stream is not None and self._stream is not self._output:
            with contextlib.suppress(Exception):
                self._stream.close()
        self._report(why)

    def _report(self, why: str) -> None:
        with self._lock:
            self._stats.errors.append(why)
        if self._on_error is not None:
            with contextlib.suppress(Exception):
                self._on_error(why)


def _open_new(path: Path) -> IO[bytes]:
    """Open ``path`` for writing, never over an existing file (``name_2.mcap`` … instead)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for k in range(1, 1000):
        p = path if k == 1 else path.with_name(f"{path.stem}_{k}{path.suffix}")
        try:
            return open(p, "xb")  # closed by the recorder
        except FileExistsError:
            continue
    raise FileExistsError(f"{path} and 998 numbered variants exist")


def _why(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        return f"{e.strerror} ({type(e).__name__}, errno {e.errno})"
    return f"{type(e).__name__}: {e}"
