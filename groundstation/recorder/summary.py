"""``groundstation log info``: topics, counts, duration and gaps of a recording."""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.recorder.reader import ReadReport, read_messages


@dataclass
class TopicSummary:
    topic: str
    schema: str
    count: int
    first_ns: int
    last_ns: int
    gaps: list[tuple[int, float]] = field(default_factory=list)
    """(log time the gap starts, its length in s) for every gap longer than the threshold."""

    @property
    def rate_hz(self) -> float:
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if span > 0 and self.count > 1 else 0.0


@dataclass
class LogSummary:
    path: str
    report: ReadReport
    topics: list[TopicSummary]
    gap_s: float

    @property
    def messages(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def start_ns(self) -> int:
        return min((t.first_ns for t in self.topics), default=0)

    @property
    def end_ns(self) -> int:
        return max((t.last_ns for t in self.topics), default=0)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    def to_json(self) -> dict:
        r = self.report
        return {
            "path": self.path,
            "complete": r.complete,
            "stopped": r.stopped,
            "bytes": r.size,
            "chunks": r.chunks,
            "messages": self.messages,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "gap_threshold_s": self.gap_s,
            "metadata": r.metadata,
            "topics": {
                t.topic: {
                    "schema": t.schema,
                    "count": t.count,
                    "rate_hz": round(t.rate_hz, 3),
                    "first_ns": t.first_ns,
                    "last_ns": t.last_ns,
                    "gaps": [{"start_ns": s, "seconds": round(g, 6)} for s, g in t.gaps],
                }
                for t in self.topics
            },
        }


def summarize(path: str | Path, gap_s: float = 1.0) -> LogSummary:
    """Read the whole file (truncated ones too); per topic its count, time span and every gap
    between consecutive messages (in log-time order) longer than ``gap_s``."""
    rep = ReadReport()
    times: dict[str, array] = {}
    schema: dict[str, str] = {}
    for m in read_messages(path, rep):
        a = times.get(m.topic)
        if a is None:
            a = times[m.topic] = array("q")
            schema[m.topic] = m.schema_name
        a.append(m.log_time_ns)
    out = []
    for topic in sorted(times):
        t = np.sort(np.frombuffer(times[topic], dtype=np.int64))
        d = np.diff(t)
        big = np.flatnonzero(d > gap_s * 1e9)
        gaps = [(int(t[k]), float(d[k]) / 1e9) for k in big]
        out.append(TopicSummary(topic, schema[topic], len(t), int(t[0]), int(t[-1]), gaps))
    return LogSummary(str(path), rep, out, gap_s)


def format_summary(s: LogSummary, max_gaps: int = 5) -> str:
    """The human-readable table of ``groundstation log info``."""
    r = s.report
    state = "complete" if r.complete else f"TRUNCATED ({r.stopped})"
    lines = [
        f"{s.path}: {r.size} bytes, {r.chunks} chunks, {state}",
        f"{s.messages} messages on {len(s.topics)} topics, {s.duration_s:.3f} s"
        + (f" from {s.start_ns / 1e9:.3f} (UNIX s)" if s.topics else ""),
    ]
    for name, md in r.metadata.items():
        lines.append(f"metadata {name}: " + ", ".join(f"{k}={v}" for k, v in md.items()))
    if not s.topics:
        return "\n".join(lines)
    w = max(len(t.topic) for t in s.topics)
    lines.append(
        f"{'topic':<{w}}  {'count':>8}  {'rate Hz':>8}  {'span s':>9}  gaps>{s.gap_s:g}s  schema"
    )
    for t in s.topics:
        span = (t.last_ns - t.first_ns) / 1e9
        lines.append(
            f"{t.topic:<{w}}  {t.count:>8}  {t.rate_hz:>8.1f}  {span:>9.3f}  {len(t.gaps):>8}  "
            f"{t.schema}"
        )
    for t in s.topics:
        for start, g in t.gaps[:max_gaps]:
            at = (start - s.start_ns) / 1e9
            lines.append(f"gap on {t.topic}: {g:.3f} s at +{at:.3f} s")
        if len(t.gaps) > max_gaps:
            lines.append(f"gap on {t.topic}: ... {len(t.gaps) - max_gaps} more")
    return "\n".join(lines)
