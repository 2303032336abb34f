"""One browser's control panel, built on any viser ``GuiApi`` (a client's; the server's in tests).

Callbacks only call :class:`~groundstation.console.actions.ConsoleActions` (which writes the
model); :meth:`Panels.refresh` is the only place handle properties are assigned, from a
:class:`~groundstation.console.model.Snapshot`. Assigning an input's value server-side fires its
callbacks in viser, so refresh runs them inside :meth:`Panels._quiet`, which they ignore.
"""

from __future__ import annotations

import contextlib
import html
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import viser
import viser.uplot

from groundstation.bus.api import TeamState
from groundstation.console.actions import JOGS, ConsoleActions
from groundstation.console.model import LOOK_COLORS, Snapshot, drone_look, norm3, tracking_error
from groundstation.console.scene import MOVABLE

Notify = Callable[[str, str, str], None]
"""(title, body, level) → shown to this browser."""

LEVEL_COLOR = {"info": "blue", "success": "green", "warning": "yellow", "error": "red"}
TABLE_PERIOD = 0.5
PLOT_PERIOD = 2.0
TARGET_PERIOD = 1.0
"""s between two updates of the leader-target input while the leader moves with the plan."""
SERIES_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
                 "#7f7f7f", "#bcbd22", "#17becf"]  # fmt: skip
STATE_COLOR = {
    TeamState.FLYING: "#2e7d32", TeamState.PAUSED: "#1565c0", TeamState.TAKING_OFF: "#2e7d32",
    TeamState.LANDING: "#1565c0", TeamState.ABORTED: "#c62828", TeamState.READY: "#2e7d32",
}  # fmt: skip


def _rgb(c: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*c)


def _esc(s: object) -> str:
    return html.escape(str(s))


class Panels:
    """The panel of one session (module docstring)."""

    def __init__(
        self,
        gui: Any,
        actions: ConsoleActions,
        session: int,
        notify: Notify | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.gui = gui
        self.actions = actions
        self.session = session
        self.clock = clock
        self.shown: list[tuple[str, str, str]] = []
        """Every notice shown to this browser (title, body, level)."""
        self._notify = notify
        self._seen_notice = 0
        self._local = threading.local()
        self._revs: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._cache: dict[str, Any] = {}
        self.modal: Any = None
        self.modal_buttons: tuple[Any, Any] | None = None
        self.gammas: dict[int, Any] = {}
        self._build()

    # --- helpers ---------------------------------------------------------------------------

    @contextlib.contextmanager
    def _quiet(self) -> Iterator[None]:
        self._local.quiet = True
        try:
            yield
        finally:
            self._local.quiet = False

    def _operator(self) -> bool:
        """False inside refresh: a value assigned by the console, not typed by the operator."""
        return not getattr(self._local, "quiet", False)

    def _set(self, key: str, handle: Any, attr: str, value: Any) -> None:
        """Assign only when the value differs from the last one assigned."""
        if self._cache.get(key) != value:
            setattr(handle, attr, value)
            self._cache[key] = value

    def _due(self, key: str, period: float) -> bool:
        now = self.clock()
        if now - self._last.get(key, -math.inf) < period:
            return False
        self._last[key] = now
        return True

    def _on(self, handle: Any, fn: Callable[[], Any]) -> None:
        def cb(_: Any) -> None:
            if self._operator():
                fn()

        handle.on_click(cb)

    # --- building --------------------------------------------------------------------------

    def _build(self) -> None:
        g, a, s = self.gui, self.actions, self.session
        # the team's state, control and LAND ALL in a window of their own, floating over the
        # scene's bottom-left corner: visible however the main panel is scrolled
        self.safety = g.add_panel()
        with self.safety.add_tab("Team", viser.Icon.DRONE):
            self.head = g.add_html("<b>connecting to the station…</b>")
            self.land_all = g.add_button(
                "LAND ALL",
                color="orange",
                icon=viser.Icon.PLANE_ARRIVAL,
                hint="Land every drone where it is (any browser, any time; hotkey L)",
            )
            self.take = g.add_button("Take control", icon=viser.Icon.HAND_STOP)
        with contextlib.suppress(AttributeError, TypeError, ValueError):
            self.safety.float(x=15, y=-15, width=360)
        self._on(self.take, self._toggle_control)
        self._on(self.land_all, lambda: a.land_all(s))
        with contextlib.suppress(AttributeError, TypeError, ValueError):
            land_cmd = g.add_command("Land all", hotkey="L", description="land every drone")
            land_cmd.on_trigger(lambda _: a.land_all(s))
            pause_cmd = g.add_command("Pause", hotkey="P", description="pause the plan")
            pause_cmd.on_trigger(lambda _: a.command(s, "pause"))

        with g.add_folder("Mission"):
            self.upload = g.add_upload_button(
                "Upload mission (YAML / JSON)", icon=viser.Icon.UPLOAD, mime_type="*/*"
            )

            def uploaded(_: Any) -> None:
                f = self.upload.value
                a.upload(s, f.name, f.content)

            self.upload.on_upload(uploaded)
            self.report = g.add_html("")
        with g.add_folder("Flight"):
            self.busy = g.add_html("")
            self.start = g.add_button("Start (preflight, arm, fly)", color="green",
                                      icon=viser.Icon.PLAYER_PLAY)  # fmt: skip
            self._on(self.start, lambda: a.start(s))
            self.preflight_btn = g.add_button("Preflight only", icon=viser.Icon.CHECKLIST)
            self._on(self.preflight_btn, lambda: a.preflight(s))
            self.pause = g.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self._on(self.pause, lambda: a.command(s, "pause"))
            self.resume = g.add_button("Resume", icon=viser.Icon.PLAYER_TRACK_NEXT)
            self._on(self.resume, lambda: a.command(s, "resume"))
            self.reset = g.add_button("Reset (after landing)", icon=viser.Icon.REFRESH)
            self._on(self.reset, lambda: a.command(s, "reset"))
            self.abort = g.add_button("Abort…", color="orange", icon=viser.Icon.ALERT_TRIANGLE)
            self._on(self.abort, self._abort)
            self.estop = g.add_button("EMERGENCY STOP…", color="red", icon=viser.Icon.HAND_STOP)
            self._on(self.estop, self._estop)
        with g.add_folder("Formation"):
            self.verdict = g.add_html("")
            self.gamma_folder = g.add_folder("γ of each follower (m, from the leader)")
            self.unlock = g.add_checkbox("Unlock z", False, hint="let the gizmos and γ move in z")

            def unlock(_: Any) -> None:
                if self._operator():
                    a.set_unlock_z(s, self.unlock.value)

            self.unlock.on_update(unlock)
            self.blend = g.add_slider("Blend (s)", min=1.0, max=30.0, step=0.5, initial_value=4.0)

            def blend(_: Any) -> None:
                if self._operator():
                    a.set_blend(s, float(self.blend.value))

            self.blend.on_update(blend)
            self.apply = g.add_button("Apply", color="green", disabled=True, icon=viser.Icon.CHECK)
            self._on(self.apply, lambda: a.apply(s))
            self.cancel = g.add_button("Cancel", icon=viser.Icon.X)
            self._on(self.cancel, lambda: a.cancel(s))
            self.undo = g.add_button("Undo last applied", icon=viser.Icon.ARROW_BACK_UP)
            self._on(self.undo, lambda: a.undo(s))
        with g.add_folder("Leader goto (team paused)"):
            self.goto_verdict = g.add_html("")
            self.goto_target = g.add_vector3(
                "Leader target (m)",
                (0.0, 0.0, 0.0),
                step=0.05,
                hint="where the leader's reference goes; the team follows in formation",
            )

            def target(_: Any) -> None:
                if self._operator():
                    a.edit_goto(s, self.goto_target.value, by_input=True)

            self.goto_target.on_update(target)
            self.jog_step = g.add_number("Jog step (m)", 0.25, min=0.01, max=2.0, step=0.05)
            self.jog = g.add_button_group("Jog", tuple(JOGS))

            def jogged(_: Any) -> None:
                if self._operator():
                    a.jog(s, self.jog.value, float(self.jog_step.value))

            self.jog.on_click(jogged)
            self.goto_time = g.add_number(
                "Move time (s, 0: auto)",
                0.0,
                min=0.0,
                max=600.0,
                step=0.5,
                hint="0: a minimum-jerk move at the mission's speed and acceleration limits",
            )

            def goto_time(_: Any) -> None:
                if self._operator():
                    a.set_goto_duration(s, float(self.goto_time.value))

            self.goto_time.on_update(goto_time)
            self.go = g.add_button(
                "Fly the leader there", color="green", disabled=True, icon=viser.Icon.CHECK
            )
            self._on(self.go, lambda: a.apply_goto(s))
            self.goto_cancel = g.add_button("Cancel move", icon=viser.Icon.X)
            self._on(self.goto_cancel, lambda: a.cancel_goto(s))
            self.goto_back = g.add_button(
                "Back onto the plan (preview)",
                icon=viser.Icon.ARROW_BACK_UP,
                disabled=True,
                hint="a move that takes the leader's offset from the plan back to zero",
            )
            self._on(self.goto_back, lambda: a.goto_plan(s))
        tabs = g.add_tab_group()
        with tabs.add_tab("Drones", viser.Icon.DRONE):
            self.table = g.add_html("")
        with tabs.add_tab("Preflight", viser.Icon.CHECKLIST):
            self.checklist = g.add_html("<i>not run yet</i>")
        self.plots_tab = tabs.add_tab("Plots", viser.Icon.CHART_LINE)
        self.plot_track: Any = None
        self.plot_dhat: Any = None
        with self.plots_tab:
            self.plot_payload = g.add_uplot(
                data=(np.zeros(2, np.float32),) * 4,
                series=(
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="measured", stroke="#9467bd", width=2),
                    viser.uplot.Series(label="predicted", stroke="#2ca02c", dash=(6, 4)),
                    viser.uplot.Series(label="estimated", stroke="#e6b800"),
                ),
                title="payload height (m)",
                aspect=1.6,
                order=3.0,
            )
        with tabs.add_tab("Log", viser.Icon.LIST):
            self.log = g.add_html("")
        self._control_buttons = [
            self.upload, self.start, self.preflight_btn, self.pause, self.resume, self.reset,
            self.abort, self.estop, self.unlock, self.blend, self.jog_step, self.goto_time,
        ]  # fmt: skip

    def _per_drone_plot(self, title: str, ids: tuple[int, ...], order: float) -> Any:
        series = [viser.uplot.Series(label="t (s)")]
        series += [viser.uplot.Series(label=f"drone {i}", stroke=SERIES_COLORS[k % 10], width=1.5)
                   for k, i in enumerate(ids)]  # fmt: skip
        with self.plots_tab:
            return self.gui.add_uplot(
                data=(np.zeros(2, np.float32),) * (len(ids) + 1),
                series=tuple(series),
                title=title,
                aspect=1.6,
                order=order,
            )

    def _gamma_inputs(self, followers: tuple[int, ...]) -> None:
        for h in self.gammas.values():
            h.remove()
        self.gammas = {}
        with self.gamma_folder:
            for i in followers:
                h = self.gui.add_vector3(f"γ {i}", (0.0, 0.0, 0.0), step=0.05)

                def changed(_: Any, i: int = i, h: Any = h) -> None:
                    if self._operator():
                        self.actions.edit_gamma(self.session, i, h.value, by_input=True)

                h.on_update(changed)
                self.gammas[i] = h
        for k in [k for k in self._cache if k.startswith("gamma")]:
            del self._cache[k]

    # --- two-step commands -----------------------------------------------------------------

    def _toggle_control(self) -> None:
        m = self.actions.model
        if m.has_control(self.session):
            m.release_control(self.session)
        else:
            m.take_control(self.session)

    def _confirm(self, title: str, text: str, label: str, go: Callable[[], object]) -> None:
        if self.modal is not None:
            with contextlib.suppress(Exception):
                self.modal.close()
        with self.gui.add_modal(title) as modal:
            self.gui.add_markdown(text)
            ok = self.gui.add_button(label, color="red")
            no = self.gui.add_button("Cancel")
        self.modal, self.modal_buttons = modal, (ok, no)

        def confirmed(_: Any) -> None:
            modal.close()
            self.modal = None
            go()

        def cancelled(_: Any) -> None:
            modal.close()
            self.modal = None
            self.actions.cancel_confirm()

        ok.on_click(confirmed)
        no.on_click(cancelled)

    def _estop(self) -> None:
        if self.actions.estop_request(self.session):
            self._confirm(
                "EMERGENCY STOP",
                "**Cut every motor now?** The drones fall and the payload drops. "
                "To bring the team down safely use LAND ALL.",
                "MOTORS OFF",
                lambda: self.actions.estop_confirm(self.session),
            )

    def _abort(self) -> None:
        if self.actions.abort_request(self.session):
            self._confirm(
                "Abort the mission?",
                "The station stops the plan and lands the team where it is.",
                "ABORT",
                lambda: self.actions.abort_confirm(self.session),
            )

    # --- refresh ---------------------------------------------------------------------------

    def _changed(self, snap: Snapshot, tag: str, *keys: str) -> bool:
        """Did any of ``keys`` change since ``tag`` last looked?"""
        new = any(self._revs.get(f"{tag}:{k}") != snap.revs[k] for k in keys)
        for k in keys:
            self._revs[f"{tag}:{k}"] = snap.revs[k]
        return new

    def refresh(self, snap: Snapshot) -> None:
        """Assign every handle from ``snap`` (what changed, at the panel's own rates)."""
        with self._quiet():
            mine = snap.controller == self.session
            if self._changed(snap, "head", "status", "control", "busy", "mission"):
                self._head(snap, mine)
            if self._changed(snap, "report", "report"):
                title, lines, level = snap.mission_report
                self._set("report", self.report, "content", _report_html(title, lines, level))
            if self._changed(snap, "inputs", "mission"):
                geo = snap.geometry
                fol = tuple(i for i in geo.ids if i != geo.leader) if geo else ()
                if fol != tuple(self.gammas):
                    self._gamma_inputs(fol)
            if self._changed(snap, "formation", "edit", "preview", "status", "control", "drones"):
                self._formation(snap, mine)
                self._goto(snap, mine)
            if self._revs.get("drones") != snap.revs["drones"] and self._due("table", TABLE_PERIOD):
                self._revs["drones"] = snap.revs["drones"]
                self._set("table", self.table, "content", _drones_html(snap))
            if self._changed(snap, "preflight", "preflight"):
                self._set("pf", self.checklist, "content", _preflight_html(snap))
            if self._revs.get("plots") != snap.revs["plots"] and self._due("plots", PLOT_PERIOD):
                self._revs["plots"] = snap.revs["plots"]
                self._plots(snap)
            if self._changed(snap, "log", "log"):
                self._set("log", self.log, "content", _log_html(snap))
            self._notices(snap)

    def _head(self, snap: Snapshot, mine: bool) -> None:
        st = snap.status
        if st is None:
            text = "<b>waiting for the station…</b>"
        else:
            color = STATE_COLOR.get(st.state, "#555")
            mission = st.mission.name if st.mission else "no mission"
            text = (
                f"<div style='font-size:1.1em'><b style='color:{color}'>{st.state.value}</b>"
                f" · {_esc(mission)} · plan {st.plan_time:.1f} s {_esc(st.phase)}</div>"
                f"<div style='color:#666'>{_esc(st.cause)}</div>"
            )
        holder = (
            f"browser {snap.controller} has control"
            if snap.controller is not None
            else "nobody has control"
        )
        who = (
            "<b style='color:#2e7d32'>you have control</b>"
            if mine
            else f"<b style='color:#b26a00'>observing (read-only)</b> · {holder}"
        )
        busy = f" · <i>{_esc(snap.busy)}…</i>" if snap.busy else ""
        self._set("head", self.head, "content", text + f"<div>{who}{busy}</div>")
        self._set(
            "take", self.take, "label", "Observe (release control)" if mine else "Take control"
        )
        for k, h in enumerate(self._control_buttons):
            self._set(f"dis{k}", h, "disabled", not mine)
        self._set("busy", self.busy, "content", f"<i>{_esc(snap.busy)}…</i>" if snap.busy else "")

    def _formation(self, snap: Snapshot, mine: bool) -> None:
        target = snap.edit.gammas if snap.edit else snap.flying_gammas()
        for i, h in self.gammas.items():
            if i in target:
                v = tuple(round(float(x), 3) for x in target[i])
                if tuple(round(float(x), 3) for x in h.value) != v:
                    h.value = v
            self._set(f"gamma{i}dis", h, "disabled", not mine)
        self._set("verdict", self.verdict, "content", _verdict_html(snap))
        self._set("apply", self.apply, "disabled", not (mine and snap.can_apply()))
        self._set("cancel_dis", self.cancel, "disabled", not (mine and snap.edit is not None))
        self._set("undo_dis", self.undo, "disabled", not (mine and snap.has_undo))

    def _goto(self, snap: Snapshot, mine: bool) -> None:
        movable = snap.status is not None and snap.status.state in MOVABLE
        where = snap.goto.target if snap.goto is not None else snap.leader_ref()
        if where is not None and (
            snap.goto is not None or movable or self._due("target", TARGET_PERIOD)
        ):
            v = tuple(round(float(x), 3) for x in where)
            if tuple(round(float(x), 3) for x in self.goto_target.value) != v:
                self.goto_target.value = v
        self._set("goto_target_dis", self.goto_target, "disabled", not (mine and movable))
        self._set("goto_verdict", self.goto_verdict, "content", _goto_verdict_html(snap, movable))
        self._set("go", self.go, "disabled", not (mine and snap.can_go()))
        self._set("goto_cancel", self.goto_cancel, "disabled", not (mine and snap.goto is not None))
        off = snap.status.leader_offset if snap.status is not None else (0.0, 0.0, 0.0)
        shifted = norm3(off) >= 0.005
        self._set("goto_back", self.goto_back, "disabled", not (mine and movable and shifted))

    def _plots(self, snap: Snapshot) -> None:
        ids = snap.plot_ids
        if self._cache.get("plot_ids") != ids:
            for h in (self.plot_track, self.plot_dhat):
                if h is not None:
                    h.remove()
            self.plot_track = self._per_drone_plot("tracking error |pos − ref| (m)", ids, 1.0)
            self.plot_dhat = self._per_drone_plot("force observer |D̂| (N)", ids, 2.0)
            self._cache["plot_ids"] = ids
        if len(snap.tracking[0]) >= 2:
            self.plot_track.data = snap.tracking
            self.plot_dhat.data = snap.d_hat
        if len(snap.payload_z[0]) >= 2:
            self.plot_payload.data = snap.payload_z

    def _notices(self, snap: Snapshot) -> None:
        for n in snap.notices:
            if n.seq <= self._seen_notice:
                continue
            self._seen_notice = n.seq
            if n.session is not None and n.session != self.session:
                continue
            self.shown.append((n.title, n.body, n.level))
            if self._notify is not None:
                self._notify(n.title, n.body, n.level)


# --- html ----------------------------------------------------------------------------------


def _report_html(title: str, lines: tuple[str, ...], level: str) -> str:
    color = {"success": "#2e7d32", "error": "#c62828", "warning": "#b26a00"}.get(level, "#444")
    items = "".join(f"<li>{_esc(x)}</li>" for x in lines[:40])
    more = f"<li>… {len(lines) - 40} more</li>" if len(lines) > 40 else ""
    return (
        f"<div class='gs-report gs-{level}'><b style='color:{color}'>{_esc(title)}</b>"
        f"<ul style='margin:2px 0 0 1em;padding:0;font-size:0.85em'>{items}{more}</ul></div>"
    )


def _verdict_html(snap: Snapshot) -> str:
    ed, pv = snap.edit, snap.preview
    if pv is not None and pv.kind != "formation":
        pv = None
    if ed is None:
        if pv is not None and pv.decision is not None and pv.decision.applied:
            d = pv.decision
            return (f"<div class='gs-verdict gs-applied'><b style='color:#2e7d32'>applied</b>: "
                    f"decision {d.id}, payload to z {_z(d.payload_pos)}</div>")  # fmt: skip
        return ("<div class='gs-verdict gs-none' style='color:#666'>drag a slot gizmo or edit γ "
                "to preview a new formation</div>")  # fmt: skip
    if pv is None or pv.rev != ed.rev:
        return "<div class='gs-verdict gs-pending' style='color:#666'><b>checking…</b></div>"
    if pv.decision is None:
        return _no_verdict("gs-verdict", pv)
    d = pv.decision
    pay = "–" if d.payload_pos is None else f"{d.payload_pos[2]:.2f} m ({d.payload_lift:+.2f})"
    return _decision_html("gs-verdict", d, f"payload z {pay}")


def _no_verdict(cls: str, pv: Any) -> str:
    """The station did not check: it refused (shown red) or said to ask again (grey)."""
    if pv.retry:
        return (
            f"<div class='{cls} gs-pending' style='color:#666'><b>checking…</b> (the station: "
            f"{_esc(pv.error)})</div>"
        )
    why = "".join(f"<li>{_esc(r)}</li>" for r in pv.reasons[:6])
    return (
        f"<div class='{cls} gs-refused' style='color:#c62828'><b>cannot check: "
        f"{_esc(pv.error)}</b><ul>{why}</ul></div>"
    )


def _decision_html(cls: str, d: Any, first: str) -> str:
    """A verdict: ACCEPTED or REFUSED, ``first`` line, tensions, separation, thrust, reasons."""
    ok = d.accepted
    color = "#2e7d32" if ok else "#c62828"
    head = "ACCEPTED" if ok else "REFUSED"
    reasons = "".join(f"<li>{_esc(r)}</li>" for r in d.reasons[:6])
    warn = "".join(f"<li>warning: {_esc(w)}</li>" for w in d.warnings[:3])
    ten = ", ".join(f"{t:.1f}" for t in d.tensions) or "–"
    return (
        f"<div class='{cls} gs-{'accepted' if ok else 'refused'}' "
        f"style='border-left:6px solid {color};padding-left:6px'>"
        f"<b style='color:{color};font-size:1.15em'>{head}</b> (decision {d.id}, "
        f"checked in {d.elapsed_ms:.0f} ms)<br>"
        f"{first}<br>tensions {ten} N<br>"
        f"min separation {d.min_separation:.2f} m · peak thrust {100 * d.peak_thrust_fraction:.0f}%"
        f"<ul style='margin:2px 0 0 1em;padding:0'>{reasons}{warn}</ul></div>"
    )


def _goto_verdict_html(snap: Snapshot, movable: bool) -> str:
    off = snap.status.leader_offset if snap.status is not None else (0.0, 0.0, 0.0)
    note = (
        f"<div class='gs-offset' style='color:#b26a00'>leader offset from the plan {_xyz(off)} m:"
        " resume flies the rest of the plan shifted by it</div>"
        if norm3(off) >= 0.005
        else ""
    )
    return _goto_verdict(snap, movable) + note


def _goto_verdict(snap: Snapshot, movable: bool) -> str:
    g, pv = snap.goto, snap.preview
    if pv is not None and pv.kind != "goto":
        pv = None
    if g is None:
        if pv is not None and pv.decision is not None and pv.decision.applied:
            d = pv.decision
            return (
                f"<div class='gs-goto gs-moving'><b style='color:#2e7d32'>flying</b>: "
                f"decision {d.id}, leader to {_xyz(d.target)} in "
                f"{d.t_end - d.t_start:.1f} s</div>"
            )
        hint = (
            "drag the leader's gizmo or jog to preview a move of the whole team"
            if movable
            else "pause the team to move the leader (the station checks a goto while the "
            "plan holds)"
        )
        return f"<div class='gs-goto gs-none' style='color:#666'>{hint}</div>"
    if pv is None or pv.rev != g.rev:
        return "<div class='gs-goto gs-pending' style='color:#666'><b>checking…</b></div>"
    if pv.decision is None:
        return _no_verdict("gs-goto", pv)
    d = pv.decision
    dist = float(np.linalg.norm(np.subtract(g.target, g.base)))
    pay = "–" if d.payload_pos is None else f"{d.payload_pos[2]:.2f} m"
    first = (
        f"leader to {_xyz(g.target)} ({dist:.2f} m in {d.t_end - d.t_start:.1f} s)<br>"
        f"payload z {pay}"
    )
    return _decision_html("gs-goto", d, first)


def _xyz(p: tuple[float, float, float] | None) -> str:
    return "–" if p is None else "(" + ", ".join(f"{x:.2f}" for x in p) + ")"


def _z(p: tuple[float, float, float] | None) -> str:
    return "–" if p is None else f"{p[2]:.2f} m"


def _drones_html(snap: Snapshot) -> str:
    if snap.drones is None:
        return "<i>no telemetry yet</i>"
    team = snap.status.state if snap.status else None
    rows = []
    for d in snap.drones.drones:
        look = drone_look(d, team)
        err = tracking_error(d)
        bat = f"{d.battery_pct}%" if d.battery_pct >= 0 else "–"
        age = f"{d.telemetry_age:.1f}" if d.telemetry_age >= 0 else "–"
        rows.append(
            f"<tr class='gs-drone' data-id='{d.id}'><td style='color:{_rgb(LOOK_COLORS[look])}'>"
            f"<b>{d.id}</b> {look}</td><td>{d.mode}</td><td>{'yes' if d.armed else 'no'}</td>"
            f"<td>{bat}</td><td>{d.link} {age}</td><td>{d.loop_hz:.0f}</td>"
            f"<td>{'–' if math.isnan(err) else f'{100 * err:.1f}'}</td>"
            f"<td>{norm3(d.d_hat):.2f}</td><td>{_esc(d.supervisor)}</td></tr>"
        )
    return (
        "<table style='font-size:0.8em;width:100%'><tr><th>drone</th><th>mode</th><th>armed</th>"
        "<th>bat</th><th>link s</th><th>loop Hz</th><th>err cm</th><th>|D̂| N</th><th>sup</th>"
        "</tr>" + "".join(rows) + "</table>"
    )


def _preflight_html(snap: Snapshot) -> str:
    rep = snap.preflight
    if rep is None:
        return "<i>not run yet</i>"
    mark = {"pass": ("✔", "#2e7d32"), "warn": ("!", "#b26a00"), "fail": ("✘", "#c62828")}
    rows = "".join(
        f"<tr class='gs-check gs-{i.status}'><td style='color:{mark[i.status][1]}'>"
        f"{mark[i.status][0]} {i.status}</td><td>{'team' if i.drone is None else i.drone}</td>"
        f"<td>{_esc(i.name)}</td><td>{_esc(i.detail)}</td></tr>"
        for i in rep.items
    )
    verdict = (
        "<b style='color:#2e7d32'>passed</b>" if rep.ok else "<b style='color:#c62828'>failed</b>"
    )
    return f"<div>preflight {verdict}</div><table style='font-size:0.8em'>{rows}</table>"


def _log_html(snap: Snapshot) -> str:
    sev = {0: "#c62828", 1: "#c62828", 2: "#c62828", 3: "#c62828", 4: "#b26a00"}
    lines = [
        f"<div style='color:{sev.get(e.severity, '#333')}'>"
        f"{'' if e.t < 0 else f'{e.t:7.1f} '}[{_esc(e.source)}] {_esc(e.text)}</div>"
        for e in reversed(snap.log[-40:])
    ]
    return "<div style='font-family:monospace;font-size:0.75em'>" + "".join(lines) + "</div>"
