"""The console's state: one object that callbacks and stream pumps write and one update loop reads.

Pure apart from a lock: no viser, no client, no clock (every method that needs the time is given
``now``). Writers call the ``on_*`` and edit methods, which mark what changed (:attr:`revs`); the
update loop takes a :meth:`ConsoleModel.snapshot` and redraws only the parts whose revision moved.

Sessions are browser connections (viser client ids). One holds control at a time; the others
observe (read-only) except for land-all, which every session may press (the package docstring
says who may do what).

Two kinds of edit preview the same way and never at once: a :class:`FormationEdit` (the
followers' γ) and a :class:`GotoEdit` (the leader's target, the whole team moving with it).
Opening one drops the other. Their revisions come from one counter, so a verdict answers
exactly one revision of one edit (:attr:`Preview.kind` says which).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Literal

import numpy as np

from groundstation.bus.api import (
    Decision,
    DroneStates,
    DroneStatus,
    MissionInfo,
    PoseFrame,
    PreflightReport,
    StationEvent,
    TeamState,
    TeamStatus,
)

if TYPE_CHECKING:
    from groundstation.mission.schema import Mission

Vec3 = tuple[float, float, float]
Look = Literal["ok", "warning", "failsafe", "landing", "lost"]

LOOK_COLORS: dict[str, tuple[int, int, int]] = {
    "ok": (46, 160, 67),
    "warning": (230, 160, 0),
    "failsafe": (215, 40, 40),
    "landing": (60, 120, 220),
    "lost": (140, 140, 140),
}
"""RGB of each drone look (mesh colour; the label names the look when it is not ok)."""

MODE_LAND = 9
"""ArduCopter's LAND custom mode."""
LOW_BATTERY_PCT = 30
GAMMA_DECIMALS = 3
"""γ edits are kept to the millimetre."""
PLOT_DT = 0.5
"""s between two plotted samples."""
PLOT_WINDOW = 60.0
"""s of history kept and plotted."""
EVENTS_KEPT = 200
CONFIRM_WINDOW = 10.0
"""s within which the second action of a two-step command must come."""


def drone_look(d: DroneStatus, team: TeamState | None = None) -> Look:
    """How a drone is drawn: lost link, failsafe, landing, warning or ok."""
    if d.link in ("lost", "never"):
        return "lost"
    if d.armed and (d.supervisor in ("HOLD", "DESCEND", "CLEAR", "LAND") or not d.fc_link):
        return "failsafe"
    if d.mode == MODE_LAND or (team is TeamState.LANDING and d.armed):
        return "landing"
    low = 0 <= d.battery_pct < LOW_BATTERY_PCT
    if d.link == "warn" or low or d.mocap.state in ("WARN", "LOST") or not d.state_fresh:
        return "warning"
    return "ok"


def tracking_error(d: DroneStatus) -> float:
    """|pos − ref_pos| (m) while the drone's force loop is on, NaN otherwise."""
    if not d.controlling:
        return math.nan
    return float(np.linalg.norm(np.subtract(d.pos, d.ref_pos)))


def leader_reference(drones: DroneStates | None, geo: MissionGeometry | None) -> Vec3 | None:
    """The leader's reference position x_1d (+ the goto offset) from its telemetry."""
    if drones is None or geo is None:
        return None
    for d in drones.drones:
        if d.id == geo.leader:
            return _v3(d.ref_pos)
    return None


def norm3(v: Iterable[float]) -> float:
    return float(np.linalg.norm(np.asarray(tuple(v), dtype=float)))


@dataclass(frozen=True)
class Box:
    name: str
    lo: Vec3
    hi: Vec3


@dataclass(frozen=True)
class Blower:
    name: str
    lo: Vec3
    hi: Vec3
    direction: Vec3
    speed_max: float


@dataclass(frozen=True)
class MissionGeometry:
    """What the scene draws of a mission: the room, obstacles, blowers and the leader's path."""

    name: str
    sha256: str
    ids: tuple[int, ...]
    leader: int
    fence: Box
    floor_z: float
    ceiling_z: float | None
    boxes: tuple[Box, ...]
    blowers: tuple[Blower, ...]
    leader_path: np.ndarray
    """(K, 3) the plan's leader reference, sampled."""
    formation: dict[int, Vec3]
    """The initial γ of each follower."""
    separation: float
    cable_lengths: dict[int, float]


@dataclass(frozen=True)
class Notice:
    """A notification for one session (``session``) or every session (None)."""

    seq: int
    title: str
    body: str
    level: Literal["info", "success", "warning", "error"] = "info"
    session: int | None = None


@dataclass(frozen=True)
class LogLine:
    t: float
    severity: int
    source: str
    text: str


@dataclass
class FormationEdit:
    """An operator's formation in progress (γ by follower id, relative to the leader)."""

    base: dict[int, Vec3]
    """The formation flying when the edit began (cancel returns to it)."""
    gammas: dict[int, Vec3]
    rev: int = 0
    """Bumped on every change; a preview answers one revision."""
    moved_by_input: bool = False
    """Last change came from a number input: the gizmos must be moved to it."""


@dataclass
class GotoEdit:
    """An operator's move of the leader in progress: where its reference x_1d should go."""

    base: Vec3
    """The leader's reference when the edit began (cancel leaves the team there)."""
    target: Vec3
    duration: float | None = None
    """s of the move, None: the station's minimum-jerk duration at the mission's limits."""
    rev: int = 0
    """Bumped on every change; a preview answers one revision."""
    moved_by_input: bool = False
    """Last change came from a number input or a jog: the gizmo must be moved to it."""


@dataclass(frozen=True)
class Preview:
    """The station's verdict on one revision of the edit (formation or goto)."""

    rev: int
    decision: Decision | None
    error: str = ""
    """The station refused to check (not flying, plan blending, ...) or did not answer."""
    reasons: tuple[str, ...] = ()
    t_request: float = 0.0
    t_answer: float = 0.0
    kind: Literal["formation", "goto"] = "formation"
    retry: bool = False
    """The station said "ask again" (busy, or its reference changed during the check): shown,
    but no answer; the preview worker asks again."""


@dataclass
class Confirm:
    """A two-step command: :meth:`arm` opens a window, :meth:`confirm` inside it fires once."""

    window: float = CONFIRM_WINDOW
    armed_at: float | None = None
    by: int | None = None

    def arm(self, session: int, now: float) -> None:
        self.armed_at, self.by = now, session

    def cancel(self) -> None:
        self.armed_at, self.by = None, None

    def pending(self, now: float) -> bool:
        return self.armed_at is not None and now - self.armed_at <= self.window

    def confirm(self, session: int, now: float) -> bool:
        """True exactly once, for the session that armed it, inside the window."""
        ok = self.by == session and self.pending(now)
        self.cancel()
        return ok


class History:
    """Per-drone time series sampled every :data:`PLOT_DT`, :data:`PLOT_WINDOW` s kept."""

    def __init__(self, dt: float = PLOT_DT, window: float = PLOT_WINDOW) -> None:
        self.dt = dt
        self.n_max = int(window / dt) + 1
        self.t: deque[float] = deque(maxlen=self.n_max)
        self.rows: deque[dict[int, float]] = deque(maxlen=self.n_max)

    def add(self, t: float, values: Mapping[int, float]) -> bool:
        """Keep the sample if ``dt`` has passed since the last kept one (or time went back)."""
        if self.t and 0.0 <= t - self.t[-1] < self.dt:
            return False
        if self.t and t < self.t[-1]:  # a restarted station: start over
            self.t.clear()
            self.rows.clear()
        self.t.append(t)
        self.rows.append(dict(values))
        return True

    def arrays(self, ids: Iterable[int]) -> tuple[np.ndarray, ...]:
        """(t, series per id) as float32 arrays, NaN where an id had no value."""
        ids = list(ids)
        t = np.asarray(self.t, dtype=np.float32)
        cols = [np.asarray([r.get(i, np.nan) for r in self.rows], dtype=np.float32) for i in ids]
        return (t, *cols)


@dataclass(frozen=True)
class Snapshot:
    """A consistent copy of the model for one redraw."""

    revs: dict[str, int]
    status: TeamStatus | None
    drones: DroneStates | None
    poses: PoseFrame | None
    geometry: MissionGeometry | None
    mission_info: MissionInfo | None
    mission_report: tuple[str, tuple[str, ...], str]
    """(title, lines, level) of the last upload or load."""
    preflight: PreflightReport | None
    edit: FormationEdit | None
    preview: Preview | None
    controller: int | None
    sessions: tuple[int, ...]
    log: tuple[LogLine, ...]
    notices: tuple[Notice, ...]
    tracking: tuple[np.ndarray, ...]
    d_hat: tuple[np.ndarray, ...]
    payload_z: tuple[np.ndarray, ...]
    plot_ids: tuple[int, ...]
    unlock_z: bool
    blend: float
    busy: str
    estimate: PayloadEstimate | None
    has_undo: bool = False
    goto: GotoEdit | None = None

    def can_apply(self) -> bool:
        """An accepted, unapplied verdict on the formation edit as it stands now."""
        p, e = self.preview, self.edit
        return bool(
            e is not None
            and p is not None
            and p.kind == "formation"
            and p.rev == e.rev
            and p.decision is not None
            and p.decision.accepted
            and not p.decision.applied
        )

    def can_go(self) -> bool:
        """An accepted, unapplied verdict on the leader's move as it stands now."""
        p, g = self.preview, self.goto
        return bool(
            g is not None
            and p is not None
            and p.kind == "goto"
            and p.rev == g.rev
            and p.decision is not None
            and p.decision.accepted
            and not p.decision.applied
        )

    def leader_ref(self) -> Vec3 | None:
        """The leader's reference position (from its telemetry), None before any."""
        return leader_reference(self.drones, self.geometry)

    def flying_gammas(self) -> dict[int, Vec3]:
        """The formation flying now: the station's γ, else the mission's initial one."""
        if self.status is not None and self.status.gammas:
            lead = self.geometry.leader if self.geometry else None
            return {i: g for i, g in self.status.gammas.items() if i != lead}
        return dict(self.geometry.formation) if self.geometry else {}


@dataclass(frozen=True)
class PayloadEstimate:
    """The hook for the observer-based payload estimate (a later issue fills it)."""

    pos: Vec3
    tensions: dict[int, float]


class ConsoleModel:
    """All the console's state behind one lock (module docstring)."""

    def __init__(self, read_only: bool = False) -> None:
        self.read_only = read_only
        """A replay: no browser takes control (nothing can be flown)."""
        self.lock = threading.RLock()
        self.revs: dict[str, int] = {
            k: 0
            for k in (
                "status",
                "drones",
                "poses",
                "mission",
                "report",
                "preflight",
                "edit",
                "preview",
                "control",
                "log",
                "notices",
                "plots",
                "busy",
            )
        }
        self.status: TeamStatus | None = None
        self.drones: DroneStates | None = None
        self.poses: PoseFrame | None = None
        self.geometry: MissionGeometry | None = None
        self.mission_info: MissionInfo | None = None
        self.mission_report: tuple[str, tuple[str, ...], str] = (
            "No mission uploaded from this console yet",
            (),
            "info",
        )
        self.preflight: PreflightReport | None = None
        self.edit: FormationEdit | None = None
        self.goto: GotoEdit | None = None
        self.preview: Preview | None = None
        self._last_rev = 0
        self.controller: int | None = None
        self.sessions: list[int] = []
        self.log: deque[LogLine] = deque(maxlen=EVENTS_KEPT)
        self.notices: deque[Notice] = deque(maxlen=100)
        self._notice_seq = 0
        self._event_seq = -1
        self.tracking = History()
        self.d_hat = History()
        self.payload_z = History()
        self.unlock_z = False
        self.blend = 4.0
        self.busy = ""
        """What a session is waiting for (shown in the panel), empty when idle."""
        self.goto_duration: float | None = None
        """s of a leader move, None: the station's own (minimum jerk at the mission's limits)."""
        self.estop = Confirm()
        self.abort = Confirm()
        self.previous_formation: dict[int, Vec3] | None = None
        """The formation before the last one applied here (undo)."""
        self.estimate: PayloadEstimate | None = None
        self.latencies: deque[float] = deque(maxlen=2000)
        """s from a gizmo update to its verdict leaving the server (filled by the app)."""
        self.changed = threading.Event()
        """Set on every change that should be drawn without waiting for the next tick."""

    def _bump(self, *keys: str, urgent: bool = False) -> None:
        for k in keys:
            self.revs[k] += 1
        if urgent:
            self.changed.set()

    # --- station streams -------------------------------------------------------------------

    def rewind(self) -> None:
        """A replay jumped back: forget the streams' state, the log and the plots (what comes
        next is older than what was seen)."""
        with self.lock:
            self.status = self.drones = self.poses = None
            self.estimate = None
            self.log.clear()
            self._event_seq = -1
            self.tracking, self.d_hat, self.payload_z = History(), History(), History()
            self._bump("status", "drones", "poses", "log", "plots", urgent=True)

    def on_status(self, st: TeamStatus) -> None:
        with self.lock:
            old = self.status
            if old is not None and st.epoch == old.epoch and st.t < old.t:
                return  # an older message than one already seen
            self.status = st
            self._bump("status")

    def on_drones(self, ds: DroneStates) -> None:
        with self.lock:
            self.drones = ds
            self._bump("drones")
            est = getattr(ds, "payload_estimate", None)  # the station's observer-only estimate
            if est is not None and est.ok and est.pos is not None:
                self.estimate = PayloadEstimate(_v3(est.pos), dict(est.tensions))
                self._bump("poses")
            elif est is not None:
                self.estimate = None
            err = {d.id: tracking_error(d) for d in ds.drones}
            if self.tracking.add(ds.t, err):
                self.d_hat.add(ds.t, {d.id: norm3(d.d_hat) for d in ds.drones})
                pz: dict[int, float] = {}
                if self.poses is not None and self.poses.payload is not None:
                    pz[0] = self.poses.payload.pos[2] if self.poses.payload.valid else math.nan
                pred = self._predicted_payload_z()
                if pred is not None:
                    pz[1] = pred
                if self.estimate is not None:
                    pz[2] = self.estimate.pos[2]
                self.payload_z.add(ds.t, pz)
                self._bump("plots")

    def _predicted_payload_z(self) -> float | None:
        p = self.preview
        if p is None or p.decision is None or not p.decision.applied:
            return None
        return None if p.decision.payload_pos is None else p.decision.payload_pos[2]

    def on_poses(self, frame: PoseFrame) -> None:
        with self.lock:
            self.poses = frame
            self._bump("poses")

    def on_event(self, ev: StationEvent, live: bool = True) -> None:
        """A station event: logged once (by seq); a live one of severity ≤ 3 also notifies."""
        with self.lock:
            if ev.seq <= self._event_seq:
                return
            self._event_seq = ev.seq
            self.log.append(LogLine(ev.t, ev.severity, ev.source, f"{ev.code}: {ev.text}"))
            self._bump("log")
            if live and ev.severity <= 3:
                self._notify(f"{ev.source}: {ev.code}", ev.text, "error", None)

    def on_decision(self, dec: Decision) -> None:
        """Any formation or goto decision, whoever asked: logged."""
        with self.lock:
            verdict = "accepted" if dec.accepted else "refused: " + "; ".join(dec.reasons[:2])
            text = f"{dec.kind} decision {dec.id} {verdict}{' (applied)' if dec.applied else ''}"
            self.log.append(LogLine(dec.t_start, 5 if dec.accepted else 4, "planner", text))
            self._bump("log")

    def set_geometry(self, geo: MissionGeometry | None, info: MissionInfo | None = None) -> None:
        with self.lock:
            self.geometry = geo
            if info is not None:
                self.mission_info = info
            self.edit = None
            self.goto = None
            self.preview = None
            self._bump("mission", "edit", "preview", urgent=True)

    def set_report(self, title: str, lines: Iterable[str], level: str = "info") -> None:
        with self.lock:
            self.mission_report = (title, tuple(lines), level)
            self._bump("report", urgent=True)

    def set_preflight(self, rep: PreflightReport) -> None:
        with self.lock:
            self.preflight = rep
            self._bump("preflight", urgent=True)

    def set_busy(self, what: str) -> None:
        with self.lock:
            self.busy = what
            self._bump("busy", urgent=True)

    def set_estimate(self, est: PayloadEstimate | None) -> None:
        """The observer-based payload estimate (the estimator issue's hook)."""
        with self.lock:
            self.estimate = est
            self._bump("poses")

    # --- sessions and control --------------------------------------------------------------

    def connect(self, session: int) -> bool:
        """A browser connected; it takes control if nobody holds it. True if it did."""
        with self.lock:
            if session not in self.sessions:
                self.sessions.append(session)
            took = self.controller is None and not self.read_only
            if took:
                self.controller = session
            self._bump("control", urgent=True)
            return took

    def disconnect(self, session: int) -> None:
        with self.lock:
            if session in self.sessions:
                self.sessions.remove(session)
            if self.controller == session:
                self.controller = None
                self._drop_edits()
                self._bump("edit", "preview")
            self._bump("control", urgent=True)

    def take_control(self, session: int) -> int | None:
        """``session`` takes control; returns who had it (told by a notice)."""
        with self.lock:
            if self.read_only:
                self._notify("Replay", "a recorded flight: nothing to control", "info", session)
                return None
            prev = self.controller
            if prev == session:
                return prev
            self.controller = session
            if prev is not None:
                self._notify("Control taken", f"browser {session} took control", "warning", prev)
            self._drop_edits()
            self._bump("control", "edit", "preview", urgent=True)
            return prev

    def release_control(self, session: int) -> None:
        with self.lock:
            if self.controller == session:
                self.controller = None
                self._drop_edits()
                self._bump("control", "edit", "preview", urgent=True)

    def _drop_edits(self) -> None:
        """Control changed hands: no edit and no half-confirmed command survive it."""
        self.edit = None
        self.goto = None
        self.preview = None
        self.estop.cancel()
        self.abort.cancel()

    def has_control(self, session: int | None) -> bool:
        with self.lock:
            return session is not None and session == self.controller

    # --- formation editing -----------------------------------------------------------------

    def _begin_edit(self) -> FormationEdit:
        if self.edit is None:
            if self.goto is not None:  # one edit at a time: a slot drag drops a leader move
                self.goto = None
            base = self._flying_gammas()
            # revisions go on across edits: an old edit's verdict never answers a new one
            self.edit = FormationEdit(base=dict(base), gammas=dict(base), rev=self._last_rev)
        return self.edit

    def _flying_gammas(self) -> dict[int, Vec3]:
        lead = self.geometry.leader if self.geometry else None
        if self.status is not None and self.status.gammas:
            return {i: _v3(g) for i, g in self.status.gammas.items() if i != lead}
        return dict(self.geometry.formation) if self.geometry else {}

    def set_gamma(self, drone: int, gamma: Iterable[float], *, by_input: bool = False) -> int:
        """Move one follower's slot; z is kept unless unlocked. Returns the edit's revision."""
        with self.lock:
            ed = self._begin_edit()
            g = tuple(float(x) for x in gamma)
            if len(g) != 3 or not all(math.isfinite(x) for x in g):
                raise ValueError(f"γ must be 3 finite numbers, got {g}")
            g = _v3(
                round(x, GAMMA_DECIMALS) + 0.0 for x in g
            )  # a browser's float32 echo is no edit
            if not self.unlock_z:
                old = ed.gammas.get(drone, ed.base.get(drone, (0.0, 0.0, 0.0)))
                g = (g[0], g[1], old[2])
            if ed.gammas.get(drone) == g:
                return ed.rev
            ed.gammas[drone] = g
            ed.rev += 1
            self._last_rev = ed.rev
            ed.moved_by_input = by_input
            self._bump("edit", urgent=True)
            return ed.rev

    def set_gammas(self, gammas: Mapping[int, Iterable[float]], *, by_input: bool = True) -> int:
        """Replace several slots at once (undo, a script-like edit)."""
        with self.lock:
            rev = 0
            for i, g in gammas.items():
                rev = self.set_gamma(i, g, by_input=by_input)
            return rev

    def cancel_edit(self) -> None:
        with self.lock:
            if self.edit is not None:
                self.edit = None
                self.preview = None
                self._bump("edit", "preview", urgent=True)

    def edit_request(self) -> tuple[int, dict[int, Vec3], float] | None:
        """(revision, γ, blend) the preview worker should check, None if it has it already."""
        with self.lock:
            ed = self.edit
            if ed is None:
                return None
            pv = self.preview
            if pv is not None and pv.kind == "formation" and pv.rev == ed.rev and not pv.retry:
                return None
            return ed.rev, dict(ed.gammas), self.blend

    def set_preview(self, preview: Preview) -> None:
        """A verdict arrived; kept only if it answers the edit (of its kind) still open."""
        with self.lock:
            open_ = self.goto if preview.kind == "goto" else self.edit
            if open_ is None or preview.rev > open_.rev:
                return
            if self.preview is not None and self.preview.rev > preview.rev:
                return
            self.preview = preview
            self._bump("preview", urgent=True)

    def applied(self, decision: Decision) -> None:
        """The station applied the edit: remember the formation it replaced (undo)."""
        with self.lock:
            if self.edit is not None:
                self.previous_formation = dict(self.edit.base)
                self._bump("control")
            self.preview = replace(self.preview, decision=decision) if self.preview else None
            self.edit = None
            self._bump("edit", "preview", urgent=True)

    def set_unlock_z(self, on: bool) -> None:
        with self.lock:
            self.unlock_z = bool(on)
            self._bump("edit", urgent=True)

    def set_blend(self, blend: float) -> None:
        with self.lock:
            if blend > 0 and blend != self.blend:
                self.blend = float(blend)
                if self.edit is not None:
                    self.edit.rev += 1  # the verdict depends on the blend
                    self._last_rev = self.edit.rev
                    self._bump("edit", urgent=True)

    # --- the leader's goto ------------------------------------------------------------------

    def leader_ref(self) -> Vec3 | None:
        """The leader's reference position (its telemetry), None before any."""
        with self.lock:
            return leader_reference(self.drones, self.geometry)

    def _begin_goto(self) -> GotoEdit:
        if self.goto is None:
            base = self.leader_ref()
            if base is None:
                raise ValueError("no leader reference yet (no telemetry from the leader)")
            self.edit = None  # one edit at a time: a leader move drops a slot edit
            self._last_rev += 1  # a fresh revision: no earlier verdict answers this edit
            self.goto = GotoEdit(base, base, self.goto_duration, rev=self._last_rev)
            self._bump("edit", urgent=True)
        return self.goto

    def set_goto(
        self, target: Iterable[float], *, by_input: bool = False, keep_z: bool = False
    ) -> int:
        """Move the leader's target (m, world); ``keep_z`` holds its height (a gizmo drag with
        z locked). Returns the edit's revision."""
        with self.lock:
            t = tuple(float(x) for x in target)
            if len(t) != 3 or not all(math.isfinite(x) for x in t):
                raise ValueError(f"the leader's target must be 3 finite numbers, got {t}")
            ed = self._begin_goto()
            new = _v3(round(x, GAMMA_DECIMALS) + 0.0 for x in t)
            if keep_z:
                new = (new[0], new[1], ed.target[2])
            if new == ed.target:
                return ed.rev
            return self._goto_moved(ed, new, by_input)

    def jog(self, axis: int, step: float) -> int:
        """Move the leader's target by ``step`` m along axis 0, 1 or 2 (x, y, z)."""
        with self.lock:
            if axis not in (0, 1, 2) or not math.isfinite(step):
                raise ValueError(f"a jog is an axis 0-2 and a finite step, got {axis}, {step}")
            ed = self._begin_goto()
            new = list(ed.target)
            new[axis] = round(new[axis] + step, GAMMA_DECIMALS) + 0.0
            return self._goto_moved(ed, _v3(new), True)

    def _goto_moved(self, ed: GotoEdit, target: Vec3, by_input: bool) -> int:
        ed.target = target
        ed.rev = self._last_rev = self._last_rev + 1
        ed.moved_by_input = by_input
        self._bump("edit", urgent=True)
        return ed.rev

    def set_goto_duration(self, duration: float | None) -> None:
        """The leader move's duration (None or ≤ 0: the station's own)."""
        with self.lock:
            d = None if duration is None or duration <= 0 else float(duration)
            if d == self.goto_duration:
                return
            self.goto_duration = d
            if self.goto is not None:
                self.goto.duration = d
                self.goto.rev = self._last_rev = self._last_rev + 1  # the verdict depends on it
                self._bump("edit", urgent=True)

    def goto_request(self) -> tuple[int, Vec3, float | None] | None:
        """(revision, target, duration) the preview worker should check, None if it has it."""
        with self.lock:
            g = self.goto
            if g is None:
                return None
            p = self.preview
            if p is not None and p.kind == "goto" and p.rev == g.rev and not p.retry:
                return None
            return g.rev, g.target, g.duration

    def pending(self) -> bool:
        """Is there an edit revision the station has not checked yet?"""
        return self.goto_request() is not None or self.edit_request() is not None

    def cancel_goto(self) -> None:
        with self.lock:
            if self.goto is not None:
                self.goto = None
                self.preview = None
                self._bump("edit", "preview", urgent=True)

    def goto_applied(self, decision: Decision) -> None:
        """The station flies the leader's move: the edit closes, its verdict stays shown."""
        with self.lock:
            rev = self.goto.rev if self.goto is not None else self._last_rev
            self.preview = Preview(rev, decision, kind="goto")
            self.goto = None
            self._bump("edit", "preview", urgent=True)

    # --- notices ---------------------------------------------------------------------------

    def _notify(self, title: str, body: str, level: str, session: int | None) -> None:
        self._notice_seq += 1
        self.notices.append(Notice(self._notice_seq, title, body, level, session))  # type: ignore[arg-type]
        self._bump("notices", urgent=True)

    def notify(
        self, title: str, body: str, level: str = "info", session: int | None = None
    ) -> None:
        with self.lock:
            self._notify(title, body, level, session)
            if level in ("warning", "error"):
                self.log.append(LogLine(-1.0, 3 if level == "error" else 4, "console", title))
                self._bump("log")

    # --- the redraw's view -----------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        with self.lock:
            ids = tuple(d.id for d in self.drones.drones) if self.drones else ()
            if not ids and self.geometry is not None:
                ids = self.geometry.ids
            ed = self.edit
            return Snapshot(
                revs=dict(self.revs),
                status=self.status,
                drones=self.drones,
                poses=self.poses,
                geometry=self.geometry,
                mission_info=self.mission_info,
                mission_report=self.mission_report,
                preflight=self.preflight,
                edit=None
                if ed is None
                else FormationEdit(dict(ed.base), dict(ed.gammas), ed.rev, ed.moved_by_input),
                preview=self.preview,
                controller=self.controller,
                sessions=tuple(self.sessions),
                log=tuple(self.log),
                notices=tuple(self.notices),
                tracking=self.tracking.arrays(ids),
                d_hat=self.d_hat.arrays(ids),
                payload_z=self.payload_z.arrays((0, 1, 2)),
                plot_ids=ids,
                unlock_z=self.unlock_z,
                blend=self.blend,
                busy=self.busy,
                estimate=self.estimate,
                has_undo=self.previous_formation is not None,
                goto=None if self.goto is None else replace(self.goto),
            )


def mission_geometry(m: Mission, sha256: str = "", path_samples: int = 200) -> MissionGeometry:
    """Scene geometry of a parsed mission (the plan compiled for the leader's path)."""
    from groundstation.core.planning.reference import compile_plan

    env = m.environment_spec
    fence = m.safety.geofence
    plan = compile_plan(m)
    ts = np.linspace(0.0, plan.duration, path_samples)
    path = np.asarray(plan.leader_many(ts)[0], dtype=float).reshape(-1, 3)
    lengths = np.asarray(m.team_params().cable_length, dtype=float)
    return MissionGeometry(
        name=m.name,
        sha256=sha256,
        ids=tuple(m.ids),
        leader=int(m.team.leader),
        fence=Box("geofence", _v3(fence.lo), _v3(fence.hi)),
        floor_z=float(env.floor_z),
        ceiling_z=None if env.ceiling_z is None else float(env.ceiling_z),
        boxes=tuple(Box(b.name, _v3(b.lo), _v3(b.hi)) for b in env.boxes),
        blowers=tuple(
            Blower(b.name, _v3(b.lo), _v3(b.hi), _v3(b.direction), float(b.speed_max))
            for b in m.wind_spec.blowers
        ),
        leader_path=path,
        formation={int(k): _v3(v) for k, v in m.team.formation.items()},
        separation=float(m.safety.separation),
        cable_lengths={int(i): float(lengths[k]) for k, i in enumerate(m.ids)},
    )


def _v3(v: Iterable[float]) -> Vec3:
    x, y, z = (float(a) for a in v)
    return (x, y, z)


def geometry_from_text(text: str, filename: str, sha256: str = "") -> MissionGeometry:
    """Parse mission text (raises :class:`~groundstation.mission.MissionError`) into geometry."""
    from groundstation.mission import parse_mission

    return mission_geometry(parse_mission(text, filename), sha256)


__all__ = [
    "LOOK_COLORS",
    "Blower",
    "Box",
    "Confirm",
    "ConsoleModel",
    "FormationEdit",
    "GotoEdit",
    "History",
    "LogLine",
    "MissionGeometry",
    "Notice",
    "PayloadEstimate",
    "Preview",
    "Snapshot",
    "drone_look",
    "geometry_from_text",
    "mission_geometry",
    "tracking_error",
]
