"""Write errors become on_error calls and a counted stop; the caller never sees an exception,
never blocks, and a full queue is a counted drop."""

from __future__ import annotations

import errno
import io
import threading
import time
from pathlib import Path

import pytest

from groundstation.recorder import ReadReport, Recorder, read_messages
from tests.recorder.conftest import T0, write_every_topic


class _Disk(io.RawIOBase):
    """A disk that fills up after ``room`` bytes (ENOSPC), or blocks writes until released."""

    def __init__(self, room: int = 1 << 30, gate: threading.Event | None = None) -> None:
        self.room = room
        self.gate = gate
        self.data = bytearray()

    def writable(self) -> bool:
        return True

    def write(self, b: bytes) -> int:  # type: ignore[override]
        if self.gate is not None:
            self.gate.wait(10)
        if len(self.data) + len(b) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.data += b
        return len(b)


def _wait(pred, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.005)


def test_disk_full_calls_on_error_once_and_stops(tmp_path: Path) -> None:
    disk = _Disk(room=6000)
    errors: list[str] = []
    rec = Recorder(io.BufferedWriter(disk, 512), on_error=errors.append, flush_s=0.02)
    accepted = 0
    for k in range(2000):  # ~150 kB of messages into 6 kB of disk, from the caller's thread
        accepted += rec.write("/fill", T0 + k, {"k": k, "pad": "y" * 60})
        if k % 100 == 0:
            time.sleep(0.01)
    _wait(lambda: rec.failed)
    assert not rec.write("/fill", T0, {"k": -1})  # refused, no exception
    st = rec.close()
    assert len(errors) == 1 and "No space left on device" in errors[0]
    assert st.failed and st.errors == errors
    assert st.discarded >= 1 and st.written + st.discarded + st.bad >= accepted
    # what reached the disk before it filled is still a readable recording
    part = tmp_path / "part.mcap"
    part.write_bytes(bytes(disk.data))
    rep = ReadReport()
    ks = [m.json()["k"] for m in read_messages(part, rep)]
    assert not rep.complete and ks == list(range(len(ks)))


def test_dev_full(tmp_path: Path) -> None:
    errors: list[str] = []
    with open("/dev/full", "wb", buffering=0) as f:
        rec = Recorder(f, on_error=errors.append)
        _wait(lambda: rec.failed)  # the header's flush already fails
        assert not rec.pose_in(1, T0, (0.0, 0.0, 0.0))
        st = rec.close()
    assert st.failed and len(errors) == 1 and "errno 28" in errors[0]


def test_a_folder_that_cannot_be_created(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    errors: list[str] = []
    rec = Recorder(blocker / "sub" / "r.mcap", on_error=errors.append)
    assert rec.close().failed
    assert len(errors) == 1 and "cannot open the recording" in errors[0]
    write_every_topic(rec)  # after the failure: refused and counted, no exception
    assert rec.stats().discarded == 17


def test_a_message_that_cannot_be_encoded_is_counted_and_named_once(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    errors: list[str] = []
    with Recorder(path, on_error=errors.append) as rec:
        for k in range(3):
            rec.write("/bad", T0 + k, {"what": object()})
            rec.write("/good", T0 + k, {"k": k})
        rec.telemetry(2, T0, object())  # not a telemetry at all
    st = rec.stats()
    assert st.bad == 4 and st.written == 3 and not st.failed
    assert len(errors) == 2 and "/bad" in errors[0] and "/drone/2/telemetry" in errors[1]
    assert [m.json()["k"] for m in read_messages(path)] == [0, 1, 2]


def test_a_full_queue_drops_and_never_blocks_the_caller() -> None:
    gate = threading.Event()
    disk = _Disk(gate=gate)  # the writer thread blocks in its first write
    rec = Recorder(io.BufferedWriter(disk, 64), queue_max=100, flush_s=0.01)
    time.sleep(0.05)
    worst = 0.0
    results = []
    for k in range(1000):
        t0 = time.perf_counter()
        results.append(rec.pose_in(1, T0 + k, (0.0, 0.0, float(k))))
        worst = max(worst, time.perf_counter() - t0)
    assert worst < 1.0  # a call never waits for the disk (the writer is stuck for 10 s)
    assert sum(results) == 100 and rec.stats().dropped == 900
    gate.set()
    st = rec.close()
    assert st.written == 100 and st.dropped == 900 and not st.failed


def test_on_error_may_raise_or_close(tmp_path: Path) -> None:
    """A faulty hook does not take the writer down; close() from the hook does not deadlock."""
    rec: Recorder | None = None

    def hook(why: str) -> None:
        assert rec is not None
        rec.close()
        raise RuntimeError("the station's hook is broken")

    rec = Recorder(tmp_path / "f" / "x.mcap", on_error=hook)
    rec.write("/x", T0, {"a": object()})  # a bad message: the hook runs on the writer thread
    t0 = time.monotonic()
    st = rec.close(timeout=5)
    assert time.monotonic() - t0 < 4 and st.closed and st.bad == 1


@pytest.mark.parametrize("bad", [{"flush_s": 0}, {"compression": "zstd"}])
def test_bad_configuration_is_refused_at_once(bad: dict) -> None:
    with pytest.raises(ValueError):
        Recorder(io.BytesIO(), **bad)


def test_a_failing_flush_after_a_good_start_is_reported_once() -> None:
    """The header fits in the buffer; the first flush to the OS fails, and stays failed."""
    disk = _Disk(room=0)
    errors: list[str] = []
    rec = Recorder(io.BufferedWriter(disk, 1 << 16), on_error=errors.append, flush_s=0.01)
    _wait(lambda: rec.failed)
    time.sleep(0.05)  # several flush periods
    assert rec.close().failed and len(errors) == 1
