"""Nothing lost on a crash: a recorder killed with SIGKILL leaves a file from which every message
older than one flush period is read back; a file cut at any byte reads up to its last chunk."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.recorder import NotMcapError, ReadReport, Recorder, read_messages
from tests.recorder.conftest import T0

ROOT = Path(__file__).resolve().parents[2]
FLUSH_S = 0.2
SLACK_S = 0.1
"""What a flush itself takes and how late the writer thread may wake on a busy machine."""


def test_sigkill_loses_at_most_one_flush_period(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.recorder.crash_writer", str(path), str(FLUSH_S)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    reports: list[tuple[int, float]] = []
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        t_end = time.monotonic() + 6 * FLUSH_S
        while time.monotonic() < t_end:
            line = proc.stdout.readline().split()
            assert line and line[0] != "error", line
            reports.append((int(line[0]), float(line[1])))
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        proc.wait(5)
    assert proc.returncode == -signal.SIGKILL

    rep = ReadReport()
    seqs, times = [], []
    for m in read_messages(path, rep):
        if m.topic == "/crash/seq":
            d = m.json()
            seqs.append(d["k"])
            times.append(d["t"])
    assert not rep.complete and rep.stopped  # no footer: the writer never finished
    assert seqs == list(range(len(seqs)))  # a prefix, no holes, in order
    old = [k for k, t in reports if t < t_kill - FLUSH_S - SLACK_S]
    assert len(old) > 10, "the child reported too little to judge"
    lag = t_kill - max(times, default=-math.inf)
    assert max(old) < len(seqs), (
        f"message {max(old)} (older than {FLUSH_S + SLACK_S} s at the kill) lost: "
        f"only {len(seqs)} salvaged, the newest {lag:.3f} s old"
    )


def _messages_by_chunk_end(path: Path) -> list[tuple[int, int]]:
    """(end offset of each chunk, messages in it), from the complete file's summary."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    out = []
    for ci in summary.chunk_indexes:
        end = ci.chunk_start_offset + ci.chunk_length
        n = 0
        with open(path, "rb") as f:
            reader = make_reader(f)
            for _ in reader.iter_messages(
                starting_at=ci.message_start_time, ending_at=ci.message_end_time
            ):
                n += 1
        out.append((end, n))
    return out


def test_a_file_cut_anywhere_reads_up_to_its_last_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "whole.mcap"
    with Recorder(path, chunk_size=1024) as rec:
        for k in range(400):
            rec.write("/cut", T0 + k * 10_000_000, {"k": k, "pad": "x" * (k % 17)})
    data = path.read_bytes()
    ends = _messages_by_chunk_end(path)
    assert len(ends) > 10
    rng = np.random.default_rng(7)
    cuts = sorted({*rng.integers(8, len(data), size=60).tolist(), *(e for e, _ in ends), 8, 9})
    cut_file = tmp_path / "cut.mcap"
    for cut in cuts:
        cut_file.write_bytes(data[:cut])
        rep = ReadReport()
        got = [m.json()["k"] for m in read_messages(cut_file, rep)]
        expected = sum(n for end, n in ends if end <= cut)
        assert got == list(range(expected)), f"cut at {cut}"
        assert rep.complete is (cut == len(data))
        assert rep.good_bytes <= cut and (rep.stopped == "") is rep.complete
    for cut in (0, 5):
        cut_file.write_bytes(data[:cut])
        with pytest.raises(NotMcapError):
            list(read_messages(cut_file))
