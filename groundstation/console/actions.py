"""What an operator can do, as blocking calls on the station's client (one method per control).

viser runs plain ``def`` callbacks on its thread pool; they call these methods, which call the
blocking :class:`~groundstation.client.Station` and write the outcome into the
:class:`~groundstation.console.model.ConsoleModel` (a report, a notice, a preview). Nothing
here touches a viser handle, so the same calls drive the console from a test or a script.

Three background pieces run beside the callbacks:

- the **stream pumps**, coroutines on the client's own loop feeding the model (status, drones,
  poses, events, decisions);
- the **preview worker**, a thread that checks the newest revision of the open edit, the
  followers' formation with ``request_formation(..., apply=False)`` or the leader's move with
  ``goto(..., apply=False)``, one request in flight, at most every ``preview_interval`` s
  (intermediate revisions are skipped: latest wins);
- the **mission watcher**, a thread that fetches the loaded mission's text when its sha256 changes
  (``Station.mission()``; a file passed with ``--mission`` or uploaded here if that verb is
  missing) and parses the geometry the scene draws.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import hashlib
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

from groundstation.bus.api import ApiError, Decision, TeamState
from groundstation.client import Station, StationTimeout, TransportError
from groundstation.console.model import ConsoleModel, Preview, Vec3, geometry_from_text

T = TypeVar("T")

NEEDS_PREFLIGHT = (TeamState.IDLE, TeamState.PREFLIGHT, TeamState.LANDED)
PREFLIGHT_WAIT = 45.0
"""s that Start keeps running preflight while it fails."""
JOGS: dict[str, tuple[int, float]] = {
    "-x": (0, -1.0),
    "+x": (0, 1.0),
    "-y": (1, -1.0),
    "+y": (1, 1.0),
    "-z": (2, -1.0),
    "+z": (2, 1.0),
}
"""Jog button → (axis, sign)."""
ASK_AGAIN = ("conflict", "busy")
"""Station refusal codes that mean "ask again": its reference changed while it checked, the
check came back too late, or too many checks are queued. A preview asks again; an apply is
refused and says so (the operator presses it again)."""
PREVIEW_INTERVAL = 0.125
"""s, the shortest time between two checks (formation or goto) sent while dragging (8 a
second). When the station checked on its loop, 12-30 checks a second for 20 s stalled its pose
relay long enough for the SITL flight controllers' EKF failsafe (all drones to LAND); 8 a second
did not. The station now checks on a worker thread (c3e0fd9) and refuses more than 8 queued
(``busy``); the limit stays, the checks still cost the station's process CPU."""


def _reasons(e: ApiError) -> str:
    return "\n".join(f"- {r}" for r in e.reasons[:12])


class ConsoleActions:
    """The operator's verbs (module docstring); ``session`` is the calling browser."""

    def __init__(
        self,
        station: Station,
        model: ConsoleModel,
        *,
        mission_file: Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        preview_interval: float = PREVIEW_INTERVAL,
    ) -> None:
        self.station = station
        self.model = model
        self.clock = clock
        self.preview_interval = preview_interval
        self.texts: dict[str, tuple[str, str]] = {}
        """sha256 → (text, filename) of missions this console has seen (uploads, --mission)."""
        if mission_file is not None:
            text = Path(mission_file).read_text()
            self.texts[_sha(text)] = (text, Path(mission_file).name)
        self._stop = threading.Event()
        self._edit_changed = threading.Event()
        self._threads: list[threading.Thread] = []
        self._pumps: list[concurrent.futures.Future[Any]] = []
        self.edit_times: dict[int, float] = {}
        """Edit revision → clock() when the operator made it (drag → verdict latency)."""
        self.requests = 0
        self._missing: str | None = None
        """Formation checks sent by the preview worker."""

    # --- plumbing --------------------------------------------------------------------------

    def _allowed(self, session: int | None, what: str) -> bool:
        if self.model.has_control(session):
            return True
        self.model.notify(
            "Read-only", f"This browser observes: take control to {what}.", "warning", session
        )
        return False

    def _call(
        self, session: int | None, what: str, fn: Callable[..., T], *a: Any, **kw: Any
    ) -> T | None:
        """Run one station call; a refusal or a timeout becomes a notice (and None)."""
        self.model.set_busy(what)
        try:
            return fn(*a, **kw)
        except ApiError as e:
            body = e.info.message + ("\n" + _reasons(e) if e.reasons else "")
            self.model.notify(f"{what} refused", body, "error", session)
        except (StationTimeout, TimeoutError, TransportError) as e:
            self.model.notify(f"{what}: no answer", str(e), "error", session)
        except ValueError as e:
            self.model.notify(f"{what}: bad input", str(e), "error", session)
        finally:
            self.model.set_busy("")
        return None

    # --- missions --------------------------------------------------------------------------

    def upload(self, session: int | None, filename: str, content: bytes) -> bool:
        """Upload a mission file; the panel shows the validator's report either way."""
        if not self._allowed(session, "upload a mission"):
            return False
        try:
            text = content.decode("utf-8")
        except UnicodeDecodeError as e:
            self.model.set_report(f"{filename}: not UTF-8 text", [str(e)], "error")
            return False
        self.model.set_busy(f"uploading {filename}")
        try:
            info = self.station.upload_mission(text, filename=filename or "mission.yaml")
        except ApiError as e:
            lines = e.reasons or [e.info.message]
            level = "error"
            title = e.info.message if e.code == "invalid_mission" else f"refused: {e.info.message}"
            self.model.set_report(title, lines, level)
            self.model.notify("Mission refused", e.info.message, "error", session)
            return False
        except (StationTimeout, TimeoutError, TransportError, ValueError) as e:
            self.model.set_report(f"{filename}: not uploaded", [str(e)], "error")
            self.model.notify("Upload failed", str(e), "error", session)
            return False
        finally:
            self.model.set_busy("")
        self.texts[info.sha256] = (text, filename)
        lines = [
            f"{info.name}: {len(info.drones)} drones, leader {info.leader}, "
            f"plan {info.duration:.1f} s, sha256 {info.sha256[:12]}",
            *self._summary(),
            *(f"warning: {w}" for w in info.warnings),
        ]
        self.model.set_report(f"{filename} loaded", lines, "success")
        self.model.notify(
            "Mission loaded", f"{info.name} ({info.duration:.0f} s)", "success", session
        )
        self._load_geometry(text, filename, info.sha256, info)
        return True

    def _summary(self) -> list[str]:
        """Payload heights per formation and clearances from the validator's report."""
        try:
            rep = self.station.validate()
        except (ApiError, StationTimeout, TimeoutError, TransportError):
            return []
        s = rep.report.get("summary", {})
        out = []
        for f in s.get("formations", []):
            zmin, zmax = f.get("payload_z_min"), f.get("payload_z_max")
            if zmin is not None:
                out.append(f"formation {f.get('index')}: payload at {zmin:.2f}–{zmax:.2f} m")
        sep = s.get("min_separation", {})
        if "value" in sep:
            out.append(f"min separation {sep['value']:.2f} m (limit {sep.get('limit', 0):.2f})")
        for name, c in s.get("min_clearance", {}).items():
            out.append(f"clearance {name}: {c.get('value', 0):.2f} m")
        pk = s.get("peak_thrust", {})
        if "fraction" in pk:
            out.append(
                f"peak thrust {100 * pk['fraction']:.0f}% (limit {100 * pk.get('limit', 1):.0f}%)"
            )
        return out

    def _load_geometry(self, text: str, filename: str, sha: str, info: Any = None) -> bool:
        try:
            geo = geometry_from_text(text, filename, sha)
        except Exception as e:  # a mission the station accepted should parse here too
            self.model.notify("Cannot draw the mission", f"{type(e).__name__}: {e}", "warning")
            return False
        self.model.set_geometry(geo, info)
        return True

    def sync_mission(self) -> bool:
        """Fetch and draw the loaded mission if it changed (the watcher calls this)."""
        st = self.model.status
        info = st.mission if st is not None else None
        geo = self.model.geometry
        if info is None or (geo is not None and geo.sha256 == info.sha256):
            return False
        if info.sha256 not in self.texts:
            fetch = getattr(self.station, "mission", None)  # the station's `mission` verb
            if fetch is not None:
                with contextlib.suppress(ApiError, StationTimeout, TimeoutError, TransportError):
                    got = fetch()
                    self.texts[got.info.sha256] = (got.text, Path(got.info.source).name)
        if info.sha256 not in self.texts:
            if self._missing != info.sha256:
                self._missing = info.sha256
                self.model.notify(
                    "Mission not drawn",
                    f"the station flies {info.name} (sha256 {info.sha256[:12]}); upload it here "
                    "or pass it with --mission to see its geometry",
                    "warning",
                )
            return False
        text, name = self.texts[info.sha256]
        if not self._load_geometry(text, name, info.sha256, info):
            return False
        if self.model.mission_report[2] == "info":  # nothing uploaded here: say what flies
            self.model.set_report(
                f"{info.name} is loaded on the station",
                [f"{len(info.drones)} drones, leader {info.leader}, plan {info.duration:.1f} s, "
                 f"sha256 {info.sha256[:12]}", *(f"warning: {w}" for w in info.warnings)],
            )  # fmt: skip
        return True

    # --- the flight ------------------------------------------------------------------------

    def preflight(self, session: int | None) -> bool:
        if not self._allowed(session, "run preflight"):
            return False
        rep = self._call(session, "preflight", self.station.preflight)
        if rep is None:
            return False
        self.model.set_preflight(rep)
        if not rep.ok:
            fails = [f"{'drone ' + str(i.drone) if i.drone else 'team'} {i.name}: {i.detail}"
                     for i in rep.failures()]  # fmt: skip
            self.model.notify("Preflight failed", "\n".join(fails[:8]), "error", session)
        return rep.ok

    def start(self, session: int | None, preflight_wait: float = PREFLIGHT_WAIT) -> bool:
        """Start the plan (the station arms and takes off first). A team on the ground runs
        preflight first, again every second while it fails, for up to ``preflight_wait`` s
        (links and navigation settle in the first seconds of a stack), as ``sim --fly`` does."""
        if not self._allowed(session, "start"):
            return False
        st = self.model.status
        if st is None or st.state in NEEDS_PREFLIGHT:
            end = self.clock() + preflight_wait
            while True:
                rep = self._call(session, "preflight", self.station.preflight)
                if rep is None:
                    return False
                self.model.set_preflight(rep)
                if rep.ok:
                    break
                fails = [f"{'drone ' + str(i.drone) if i.drone else 'team'} {i.name}: {i.detail}"
                         for i in rep.failures()]  # fmt: skip
                if self.clock() >= end or self._stop.is_set():
                    self.model.notify("Preflight failed", "\n".join(fails[:8]), "error", session)
                    return False
                self.model.set_busy("waiting for preflight: " + "; ".join(fails[:2]))
                time.sleep(1.0)
        return self._call(session, "start", self.station.start, reason="console") is not None

    def command(self, session: int | None, verb: str) -> bool:
        """pause, resume, land, reset (each needs control; land-all does not)."""
        if verb == "land":
            return self.land_all(session)
        if verb not in ("pause", "resume", "reset", "takeoff"):
            raise ValueError(f"not a console command: {verb}")
        if not self._allowed(session, verb):
            return False
        return self._call(session, verb, getattr(self.station, verb), reason="console") is not None

    def land_all(self, session: int | None) -> bool:
        """Land the team where it is: every browser may, in control or not."""
        who = "console" if session is None else f"console browser {session}"
        return self._call(session, "land", self.station.land, reason=who) is not None

    def abort_request(self, session: int | None) -> bool:
        """First action of an abort: opens the confirmation (True if it did)."""
        if not self._allowed(session, "abort"):
            return False
        self.model.abort.arm(session or 0, self.clock())
        return True

    def abort_confirm(self, session: int | None) -> bool:
        """Second action: the abort is sent (only by the controller, right after the request)."""
        if not self._allowed(session, "abort"):  # control may have moved since the first action
            self.model.abort.cancel()
            return False
        if not self.model.abort.confirm(session or 0, self.clock()):
            self.model.notify(
                "Abort not sent", "confirm within 10 s of pressing Abort", "warning", session
            )
            return False
        return self._call(session, "abort", self.station.abort, reason="console") is not None

    def estop_request(self, session: int | None) -> bool:
        """First action of an emergency stop: opens the confirmation, sends nothing."""
        if not self._allowed(session, "stop the motors"):
            return False
        self.model.estop.arm(session or 0, self.clock())
        return True

    def estop_confirm(self, session: int | None) -> bool:
        """Second action: the motors are cut (only by the controller, right after
        :meth:`estop_request`)."""
        if not self._allowed(session, "stop the motors"):  # control may have moved meanwhile
            self.model.estop.cancel()
            return False
        if not self.model.estop.confirm(session or 0, self.clock()):
            self.model.notify(
                "Emergency stop not sent", "confirm within 10 s of pressing it", "warning", session
            )
            return False
        out = self._call(
            session, "emergency stop", self.station.emergency_stop, confirm=True, reason="console"
        )
        return out is not None

    def cancel_confirm(self) -> None:
        self.model.estop.cancel()
        self.model.abort.cancel()

    # --- formation -------------------------------------------------------------------------

    def edit_gamma(
        self, session: int | None, drone: int, gamma: Iterable[float], by_input: bool = False
    ) -> bool:
        """Move a follower's slot (a gizmo drag or a number input): the preview follows."""
        if not self.model.has_control(session):
            return False
        rev = self.model.set_gamma(drone, gamma, by_input=by_input)
        self.edit_times.setdefault(rev, self.clock())
        self._edit_changed.set()
        return True

    def set_blend(self, session: int | None, blend: float) -> None:
        if self.model.has_control(session):
            self.model.set_blend(blend)
            self._edit_changed.set()

    def set_unlock_z(self, session: int | None, on: bool) -> None:
        if self.model.has_control(session):
            self.model.set_unlock_z(on)

    def cancel(self, session: int | None) -> None:
        """Drop the edit: the gizmos snap back to the formation flying now."""
        if self.model.has_control(session):
            self.model.cancel_edit()

    def undo(self, session: int | None) -> bool:
        """Open an edit back to the formation before the last one applied here (checked too)."""
        prev = self.model.previous_formation
        if not self.model.has_control(session) or prev is None:
            return False
        self.model.cancel_edit()
        rev = self.model.set_gammas(prev)
        self.edit_times.setdefault(rev, self.clock())
        self._edit_changed.set()
        return True

    def apply(self, session: int | None) -> Decision | None:
        """Fly the previewed formation; impossible unless the station accepted this revision."""
        if not self._allowed(session, "apply a formation"):
            return None
        snap = self.model.snapshot()
        if not snap.can_apply() or snap.preview is None or snap.preview.decision is None:
            self.model.notify(
                "Nothing to apply", "the formation has no accepted preview", "warning", session
            )
            return None
        dec = self._call(
            session, "apply formation", self.station.apply_formation, snap.preview.decision.id
        )
        if dec is not None:
            self.model.applied(dec)
            self.model.notify(
                "Formation applied",
                f"decision {dec.id}: payload to {_fmt(dec.payload_pos)} "
                f"in {dec.t_end - dec.t_start:.1f} s",
                "success",
                session,
            )
        return dec

    # --- the leader's goto ------------------------------------------------------------------

    def _goto_edited(self, rev: int) -> None:
        self.edit_times.setdefault(rev, self.clock())
        self._edit_changed.set()

    def edit_goto(
        self, session: int | None, target: Iterable[float], *, by_input: bool = False
    ) -> bool:
        """Move the leader's target (a gizmo drag or the number input): the team's preview
        follows. A gizmo drag keeps the target's height unless z is unlocked."""
        if not self.model.has_control(session):
            return False
        keep_z = not by_input and not self.model.unlock_z
        try:
            rev = self.model.set_goto(target, by_input=by_input, keep_z=keep_z)
        except ValueError as e:
            self.model.notify("Leader move", str(e), "warning", session)
            return False
        self._goto_edited(rev)
        return True

    def jog(self, session: int | None, button: str, step: float) -> bool:
        """Jog the leader's target by ``step`` m (``button`` one of :data:`JOGS`)."""
        if not self._allowed(session, "move the leader"):
            return False
        axis, sign = JOGS[button]
        try:
            rev = self.model.jog(axis, sign * abs(float(step)))
        except ValueError as e:
            self.model.notify("Leader move", str(e), "warning", session)
            return False
        self._goto_edited(rev)
        return True

    def goto_plan(self, session: int | None) -> bool:
        """Open a leader move back onto the plan (the goto offset to zero), previewed like any
        other. After a goto, resume flies the rest of the plan shifted by that offset."""
        if not self._allowed(session, "move the leader"):
            return False
        st, lead = self.model.status, self.model.leader_ref()
        if st is None or lead is None:
            return False
        back = tuple(a - b for a, b in zip(lead, st.leader_offset, strict=True))
        return self.edit_goto(session, back, by_input=True)

    def set_goto_duration(self, session: int | None, duration: float) -> None:
        if self.model.has_control(session):
            self.model.set_goto_duration(duration)
            self._edit_changed.set()

    def cancel_goto(self, session: int | None) -> None:
        """Drop the leader's move: its gizmo snaps back to the leader, nothing flew."""
        if self.model.has_control(session):
            self.model.cancel_goto()

    def apply_goto(self, session: int | None) -> Decision | None:
        """Fly the previewed leader move; impossible unless the station accepted this revision.

        The station has no "apply decision" for a goto: the same target and duration go again
        with ``apply=True`` and the station checks them again before anything flies. A move
        that no longer passes is refused there, shown as this revision's verdict, not flown."""
        if not self._allowed(session, "move the leader"):
            return None
        snap = self.model.snapshot()
        g = snap.goto
        if not snap.can_go() or g is None:
            self.model.notify(
                "Nothing to fly", "the leader's move has no accepted preview", "warning", session
            )
            return None
        dec = self._call(
            session, "leader goto", self.station.goto, g.target, duration=g.duration, apply=True
        )
        if dec is None:
            return None
        if not dec.applied:
            self.model.set_preview(Preview(g.rev, dec, kind="goto"))
            self.model.notify(
                "Leader move refused",
                "it no longer passes the station's checks:\n"
                + "\n".join(f"- {r}" for r in dec.reasons[:8]),
                "error",
                session,
            )
            return dec
        self.model.goto_applied(dec)
        self.model.notify(
            "Leader moving",
            f"decision {dec.id}: leader to {_fmt(dec.target)} in {dec.t_end - dec.t_start:.1f} s,"
            f" payload to {_fmt(dec.payload_pos)}",
            "success",
            session,
        )
        return dec

    def _check_goto(self, rev: int, target: Vec3, duration: float | None) -> Preview:
        t0 = self.clock()
        self.requests += 1
        try:
            dec = self.station.goto(target, duration=duration, apply=False)
            return Preview(rev, dec, t_request=t0, t_answer=self.clock(), kind="goto")
        except ApiError as e:
            again = e.code in ASK_AGAIN
            msg, why = e.info.message, tuple(e.reasons)
            return Preview(rev, None, msg, why, t0, self.clock(), "goto", retry=again)
        except (StationTimeout, TimeoutError, TransportError) as e:
            return Preview(rev, None, f"no answer: {e}", (), t0, self.clock(), "goto")

    def check_now(self) -> Preview | None:
        """One check of the newest revision of the open edit, the formation or the leader's
        move (the worker's step; tests call it)."""
        greq = self.model.goto_request()
        if greq is not None:
            pv = self._check_goto(*greq)
            self.model.set_preview(pv)
            return pv
        req = self.model.edit_request()
        if req is None:
            return None
        rev, gammas, blend = req
        t0 = self.clock()
        self.requests += 1
        try:
            dec = self.station.request_formation(gammas, blend=blend, apply=False)
            pv = Preview(rev, dec, t_request=t0, t_answer=self.clock())
        except ApiError as e:
            again = e.code in ASK_AGAIN
            pv = Preview(rev, None, e.info.message, tuple(e.reasons), t0, self.clock(), retry=again)
        except (StationTimeout, TimeoutError, TransportError) as e:
            pv = Preview(rev, None, f"no answer: {e}", (), t0, self.clock())
        self.model.set_preview(pv)
        return pv

    def preview_shown(self, rev: int, now: float) -> None:
        """The verdict for ``rev`` left the server: record drag → verdict latencies."""
        for r in [r for r in self.edit_times if r <= rev]:
            self.model.latencies.append(now - self.edit_times.pop(r))

    # --- background ------------------------------------------------------------------------

    def start_background(self, workers: bool = True) -> None:
        """Stream pumps on the client's loop; with ``workers`` the preview worker and the
        mission watcher too (tests may drive those by hand: :meth:`check_now`,
        :meth:`sync_mission`)."""
        c = self.station.client
        feeds = [
            (lambda: c.status_stream(maxsize=8), self.model.on_status),
            (lambda: c.telemetry(maxsize=4), self.model.on_drones),
            (lambda: c.poses(maxsize=2), self.model.on_poses),
            (lambda: c.events_stream(maxsize=1024), self.model.on_event),
            (lambda: c.decisions(maxsize=64), self.model.on_decision),
        ]
        for make, handle in feeds:
            coro = _pump(make, handle)
            self._pumps.append(asyncio.run_coroutine_threadsafe(coro, self.station.loop))
        if workers:
            self.start_worker("preview")
            self.start_worker("watch")

    def start_worker(self, name: str) -> None:
        """Start the ``preview`` worker or the mission ``watch`` thread."""
        target = {"preview": self._preview_loop, "watch": self._watch_loop}[name]
        t = threading.Thread(target=target, name=f"console-{name}", daemon=True)
        t.start()
        self._threads.append(t)

    def _preview_loop(self) -> None:
        last = 0.0
        while not self._stop.is_set():
            self._edit_changed.wait(0.5)
            self._edit_changed.clear()
            while not self._stop.is_set() and self.model.pending():
                wait = last + self.preview_interval - self.clock()
                if wait > 0:
                    time.sleep(wait)
                last = self.clock()
                self.check_now()

    def _watch_loop(self) -> None:
        first = True
        while not self._stop.is_set():
            try:
                if first or self.model.status is None:
                    self.model.on_status(self.station.status())
                    if first:
                        for ev in self.station.events(after=-1, limit=100):
                            self.model.on_event(ev, live=False)
                        self.model.on_drones(self.station.drones())
                    first = False
                self.sync_mission()
            except (ApiError, StationTimeout, TimeoutError, TransportError):
                pass
            except Exception as e:  # keep watching whatever one answer did
                self.model.notify("Console error", f"{type(e).__name__}: {e}", "error")
            self._stop.wait(0.5)

    def stop(self) -> None:
        self._stop.set()
        self._edit_changed.set()
        for f in self._pumps:
            f.cancel()
        for t in self._threads:
            t.join(2.0)


async def _pump(make: Callable[[], Any], handle: Callable[[Any], None]) -> None:
    sub = make()
    try:
        async for msg in sub:
            handle(msg)
    finally:
        sub.close()


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _fmt(v: Iterable[float] | None) -> str:
    return "?" if v is None else "(" + ", ".join(f"{x:.2f}" for x in v) + ")"
