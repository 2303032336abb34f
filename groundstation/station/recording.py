"""The station's flight recordings: one MCAP file per mission flown (issue 12's recorder).

:class:`Recordings` is the life cycle only; what is recorded, and where, is the service's (each
call site guarded by ``if rec := self.recordings.rec:``; the recorder never blocks and never
raises, see :mod:`groundstation.recorder`). A file is opened when a mission is installed, or at
preflight when the previous flight's file was closed; it is closed :data:`CLOSE_AFTER` s after
the team is LANDED or ABORTED (the last acks, events and telemetry of the landing are in it),
when the next flight's preflight or the next mission begins, and when the station stops. A
write error (a full disk) becomes one station event; the station flies on, and the next flight
tries a new file.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from groundstation.recorder import Recorder, RecorderStats, recording_path

CLOSE_AFTER = 5.0
"""s after LANDED or ABORTED before the flight's file is closed."""


class Recordings:
    """Open, rotate and close the recordings of one station (on the station's loop)."""

    def __init__(
        self,
        folder: str | Path | None,
        team: str,
        wall_ns: Callable[[], int],
        on_error: Callable[[str], None],
        date_ns: Callable[[], int] | None = None,
    ) -> None:
        """``folder`` None: record nothing. ``wall_ns``: the messages' log time (the station's
        bus clock: simulated in lockstep); ``date_ns``: the file name's (the real clock;
        default ``wall_ns``). ``on_error(why)`` is called on the writer's thread."""
        self.folder = None if folder is None else Path(folder)
        self.team = team
        self.wall_ns = wall_ns
        self.date_ns = date_ns or wall_ns
        self.on_error = on_error
        self.rec: Recorder | None = None
        """The open recording, or None."""
        self.closed: list[RecorderStats] = []
        """Each closed recording's final counters (the newest last)."""
        self._ended_at: float | None = None
        self._closers: list[threading.Thread] = []
        self._sha = ""
        self._preflown = False
        """A preflight has run into the open file (a re-upload then starts a new one)."""

    def start(self, mission: Any, now_wall: datetime | None = None) -> Recorder | None:
        """A new file for ``mission`` (a :class:`~groundstation.station.model.Mission`); the
        open one, if any, is closed first (off the caller's thread); the same mission installed
        again before anything was flown keeps its file."""
        if self.rec is not None and mission.sha256 == self._sha and not self._preflown:
            return self.rec
        self.close_soon()
        if self.folder is None:
            return None
        name = mission.model.name or Path(mission.source).name
        when = now_wall or datetime.fromtimestamp(self.date_ns() / 1e9)
        rec = Recorder(
            recording_path(self.folder, name, when),
            on_error=self.on_error,
            metadata={"team": self.team, "mission": str(name), "sha256": mission.sha256},
        )
        rec.mission(self.wall_ns(), str(name), mission.text)
        self.rec, self._ended_at, self._sha, self._preflown = rec, None, mission.sha256, False
        return rec

    def flight_ended(self, now: float) -> None:
        """The team is LANDED or ABORTED (call every tick while it is): close after
        :data:`CLOSE_AFTER` s."""
        if self.rec is None:
            return
        if self._ended_at is None:
            self._ended_at = now
        elif now - self._ended_at >= CLOSE_AFTER:
            self.close_soon()

    def flying(self) -> None:
        """The team left LANDED/ABORTED (a reset): the landing's countdown is off."""
        self._ended_at = None

    def preflight(self, mission: Any) -> Recorder | None:
        """The file for a preflight: the open one, unless its flight has ended (then a new one)."""
        if self.rec is None or self._ended_at is not None:
            self.close_soon()
            self.start(mission)
        self._preflown = self.rec is not None
        return self.rec

    def close_soon(self) -> None:
        """Stop the open recording and write its footer on a thread of its own (it may take a
        while to drain its queue: never on the loop)."""
        rec, self.rec, self._ended_at = self.rec, None, None
        if rec is not None:
            t = threading.Thread(target=self._close, args=(rec,), name="recorder-close")
            t.start()
            self._closers = [c for c in self._closers if c.is_alive()] + [t]

    def _close(self, rec: Recorder) -> None:
        self.closed.append(rec.close())

    def close_all(self, timeout: float = 10.0) -> None:
        """Close the open recording and wait for every close to finish (the station stops)."""
        self.close_soon()
        for t in self._closers:
            t.join(timeout)
        self._closers = []
