"""The flight recorder: every message of a flight in an MCAP file that loses nothing on a crash.

:class:`Recorder` writes on a background thread fed by a bounded queue (a call costs ~1 µs and
never blocks: a full queue is a counted drop); LZ4 chunks of 64 kB, flushed every 0.5 s, so a
``kill -9`` loses at most the last flush period; write errors (disk full) go to ``on_error`` and
stop the recording, never raise. :func:`read_messages` reads complete and truncated files alike,
:func:`copy_messages` repairs one, :func:`write_flight_log` writes a fast-time evaluation in the
same topics (:mod:`~groundstation.recorder.topics`), and ``groundstation log info|export|check``
are the tools. Schemas: Foxglove's well-known ``foxglove.PoseInFrame``, ``foxglove.SceneUpdate``
and ``foxglove.Log`` (JSON-schema encoded), ``groundstation.*`` JSON schemas for the rest
(:mod:`~groundstation.recorder.schemas`). This package imports no shell (only ``core`` for
frames): the station hands it the bus codec's dataclasses and the API's models as they are.

How the station records (``groundstation/station/service.py``; ``rec`` is ``self.recorder``, None
while nothing is recorded, so every call is guarded by ``if rec:``; ``wall = self.wall_ns()``)::

    from groundstation.recorder import Recorder, SceneFrame, recording_path

    # one file per mission flown: open when a mission is installed (StationModel._install), or at
    # preflight; close it (off the loop: close() joins the writer) a few seconds after LANDED or
    # ABORTED, when the next mission is installed, and when the service stops
    name = m.model.name or Path(m.source).name                  # the file's name if unnamed
    path = recording_path(cfg.record_dir, name, datetime.fromtimestamp(wall / 1e9))
    rec = Recorder(path, on_error=lambda why: self._to_loop(self._recorder_failed, why),
                   metadata={"team": self.team, "mission": name, "sha256": m.sha256})
    rec.mission(wall, name, m.text)
    ...
    await asyncio.to_thread(rec.close)            # returns RecorderStats (written, dropped, ...)
    # _recorder_failed(why), on the loop: self.model.emit(3, "recorder", why, self.clock())
    #   (the writer thread calls on_error once; the recording has stopped, the station flies on)

    # _on_samples (mocap thread), per drone sample: after the relay's publish (stamp_ns and seq
    # as encoded), both topics in one call; a sample not relayed (rejected, invalid) as pose_in:
    rec.pose_relayed(drone, wall, s.pos, s.quat, stamp_ns, seq)
    rec.pose_in(drone, wall, s.pos, s.quat)
    #   the payload body:
    rec.payload_pose(wall, s.pos)
    # _publish_setpoints, after each publish (one wall for the tick):
    rec.setpoint(i, wall, sp)
    # _on_telemetry / _on_observer / _on_event / _on_ack, after the decode (got = drone, h, body):
    rec.telemetry(drone, wall, body); rec.observer(drone, wall, body)
    rec.drone_event(drone, wall, body); rec.ack(drone, wall, body)
    # _BusOutbox.send_command (every retry), emit, decision:
    rec.command(drone, stamp_ns, seq, command)
    rec.station_event(wall, event)
    rec.decision(wall, decision)
    # _answer: keep the reply bytes, time the call
    reply = self.api.handle(verb, payload); query.reply(key, reply)
    rec.api(wall, verb, payload, reply, time.perf_counter() - t0)
    # state transitions (StationModel._fire through an Outbox hook, so none is missed between
    # two ticks): rec.transition(wall, step.previous, step.state, ev, step.cause)
    # preflight: rec.preflight(wall, report); status stream (1-2 Hz): rec.status(wall, status)
    # _stream_loop at ~10 Hz, for a 3D viewer:
    rec.scene(wall, SceneFrame({i: pos_i, ...}, payload_pos, quats={i: quat_i, ...}))

Payloads are encoded later on the writer thread: pass values that are not mutated afterwards
(the codec's frozen dataclasses, a fresh pydantic model, tuples).
"""

from typing import Any

from groundstation.recorder.paths import recording_path, safe_name
from groundstation.recorder.reader import (
    NotMcapError,
    ReadReport,
    RecordedMessage,
    copy_messages,
    read_messages,
)
from groundstation.recorder.scene import SceneFrame
from groundstation.recorder.schemas import Schema, schema_for_topic
from groundstation.recorder.writer import Recorder, RecorderStats


def __getattr__(name: str) -> Any:
    # write_flight_log needs numpy and the core's frames: loaded when first used, so importing
    # the recorder stays light (a station's import, a crash test's child)
    if name == "write_flight_log":
        from groundstation.recorder.flightlog import write_flight_log

        return write_flight_log
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "NotMcapError",
    "ReadReport",
    "RecordedMessage",
    "Recorder",
    "RecorderStats",
    "SceneFrame",
    "Schema",
    "copy_messages",
    "read_messages",
    "recording_path",
    "safe_name",
    "schema_for_topic",
    "write_flight_log",
]
