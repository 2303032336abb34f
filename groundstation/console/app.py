"""The console process: a viser server, the model, the operator's actions and one update loop.

::

    station = connect_sync("tcp/127.0.0.1:7447", "team1")
    app = ConsoleApp(station, port=8080)
    app.start()          # stream pumps, preview worker, mission watcher, update loop
    print(app.url)
    ...
    app.close()

Each browser that connects gets its own panel (:class:`~groundstation.console.panels.Panels`
on ``client.gui``) and slot and leader gizmos (:class:`~groundstation.console.scene.GizmoSet`
on ``client.scene``); the team, the room and the preview are one shared scene. The update loop
wakes at ``rate`` Hz, or at once when the model signals an urgent change (a drag, a verdict),
takes a snapshot and assigns handles inside ``server.atomic()``, then flushes.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import viser

from groundstation.client import Station
from groundstation.console.actions import PREVIEW_INTERVAL, ConsoleActions
from groundstation.console.mesh import load_quadcopter
from groundstation.console.model import ConsoleModel, Snapshot
from groundstation.console.panels import LEVEL_COLOR, Panels
from groundstation.console.scene import GizmoSet, SceneView, camera_for

MIN_PERIOD = 1.0 / 60.0
"""s, the shortest time between two redraws (urgent changes wake the loop early)."""


class Browser:
    """One connected browser: its panel, its gizmos, how to flush its messages, its camera."""

    def __init__(
        self,
        session: int,
        panels: Panels,
        gizmos: GizmoSet,
        flush: Callable[[], None],
        camera: Any = None,
    ) -> None:
        self.session = session
        self.panels = panels
        self.gizmos = gizmos
        self.flush = flush
        self.camera = camera
        self.framed = ""
        """sha256 of the mission the camera was last pointed at."""


class ConsoleApp:
    """The console (module docstring)."""

    def __init__(
        self,
        station: Station,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        rate: float = 30.0,
        mission_file: Path | None = None,
        clock: Callable[[], float] = time.monotonic,
        stats_file: Path | None = None,
        preview_interval: float = PREVIEW_INTERVAL,
        read_only: bool = False,
    ) -> None:
        self.station = station
        self.rate = float(rate)
        self.clock = clock
        self.stats_file = stats_file
        self.model = ConsoleModel(read_only=read_only)
        self.actions = ConsoleActions(
            station, self.model, mission_file=mission_file, clock=clock,
            preview_interval=preview_interval,
        )  # fmt: skip
        self.server = viser.ViserServer(
            host=host, port=port, label="groundstation console", verbose=False
        )
        self.server.gui.configure_theme(
            control_width="large", show_logo=False, show_share_button=False
        )
        with contextlib.suppress(AttributeError):  # viser ≥ 1.1: dock the panel on the right
            self.server.gui.main_panel.dock_right()
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = (-6.0, -6.5, 5.0)
        self.server.initial_camera.look_at = (0.0, 0.0, 1.0)
        self.scene = SceneView(self.server.scene, load_quadcopter())
        self.browsers: dict[int, Browser] = {}
        self._lock = threading.Lock()
        self._draw_lock = threading.Lock()
        self._stop = threading.Event()
        self._loop: threading.Thread | None = None
        self.redraws = 0
        self.redraw_s: list[float] = []
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}"

    # --- browsers --------------------------------------------------------------------------

    def attach(
        self,
        session: int,
        gui: Any,
        scene: Any,
        notify: Callable[[str, str, str], None] | None = None,
        flush: Callable[[], None] = lambda: None,
        prefix: str = "/edit",
        camera: Any = None,
    ) -> Browser:
        """Give ``session`` a panel on ``gui`` and gizmos on ``scene`` under ``prefix`` (a
        client's scene, or the server's in tests); the first session to attach takes control."""
        took = self.model.connect(session)
        panels = Panels(gui, self.actions, session, notify, self.clock)

        def moved(drone: int, gamma: tuple[float, float, float], phase: str) -> None:
            self.actions.edit_gamma(session, drone, gamma)

        def leader(target: tuple[float, float, float], phase: str) -> None:
            self.actions.edit_goto(session, target)

        gizmos = GizmoSet(scene, moved, prefix=prefix, on_leader=leader)
        b = Browser(session, panels, gizmos, flush, camera)
        with self._lock:
            self.browsers[session] = b
        if took:
            self.model.notify("Control", "this browser has control", "info", session)
        self.model.changed.set()
        return b

    def _connect(self, client: viser.ClientHandle) -> None:
        def notify(title: str, body: str, level: str) -> None:
            client.add_notification(
                title, body, color=LEVEL_COLOR.get(level, "blue"),  # type: ignore[arg-type]
                auto_close_seconds=20.0 if level == "error" else 6.0,
            )  # fmt: skip

        self.attach(
            client.client_id, client.gui, client.scene, notify, client.flush, camera=client.camera
        )

    def _disconnect(self, client: viser.ClientHandle) -> None:
        self.detach(client.client_id)

    def detach(self, session: int) -> None:
        with self._lock:
            self.browsers.pop(session, None)
        self.model.disconnect(session)

    # --- the update loop -------------------------------------------------------------------

    def draw(self) -> Snapshot:
        """One redraw of everything that changed (the loop's step; tests call it)."""
        with self._draw_lock:
            t0 = time.perf_counter()
            snap = self.model.snapshot()
            with self._lock:
                browsers = list(self.browsers.values())
            with self.server.atomic():
                self.scene.update(snap)
                for b in browsers:
                    self._frame(b, snap)
                    b.gizmos.update(snap, snap.controller == b.session)
                    b.panels.refresh(snap)
            self.server.flush()
            for b in browsers:
                b.flush()
            if snap.preview is not None:
                self.actions.preview_shown(snap.preview.rev, self.clock())
            self.redraws += 1
            self.redraw_s.append(time.perf_counter() - t0)
            if len(self.redraw_s) > 5000:
                del self.redraw_s[:2500]
            return snap

    def _frame(self, b: Browser, snap: Snapshot) -> None:
        """Point a browser's camera at the team once per mission (new browsers start there)."""
        geo = snap.geometry
        if geo is None or b.framed == geo.sha256:
            return
        pos, look = camera_for(geo)
        self.server.initial_camera.position = pos
        self.server.initial_camera.look_at = look
        if b.camera is not None:
            b.camera.position = pos
            b.camera.look_at = look
        b.framed = geo.sha256

    def _run(self) -> None:
        period = 1.0 / self.rate
        last_stats = time.monotonic()
        while not self._stop.is_set():
            t0 = time.monotonic()
            self.model.changed.wait(period)
            self.model.changed.clear()
            try:
                self.draw()
            except Exception as e:  # a redraw bug must not stop the console
                self.model.notify("Console redraw failed", f"{type(e).__name__}: {e}", "error")
            spent = time.monotonic() - t0
            if spent < MIN_PERIOD:
                self._stop.wait(MIN_PERIOD - spent)
            if self.stats_file is not None and time.monotonic() - last_stats > 2.0:
                self.write_stats()
                last_stats = time.monotonic()

    def start(self) -> None:
        """Start the background pieces and the update loop."""
        self.actions.start_background()
        self._loop = threading.Thread(target=self._run, name="console-draw", daemon=True)
        self._loop.start()

    def stats(self) -> dict[str, Any]:
        lat = np.asarray(self.model.latencies, float) * 1e3
        red = np.asarray(self.redraw_s, float) * 1e3
        pct = {q: float(np.percentile(lat, q)) if lat.size else None for q in (50, 99)}
        return {
            "drag_to_verdict_ms": {"n": int(lat.size), "p50": pct[50], "p99": pct[99],
                                   "max": float(lat.max()) if lat.size else None},
            "redraw_ms": {"n": int(red.size), "p50": float(np.median(red)) if red.size else None,
                          "p99": float(np.percentile(red, 99)) if red.size else None},
            "redraws": self.redraws,
            "formation_checks": self.actions.requests,
            "browsers": len(self.browsers),
        }  # fmt: skip

    def write_stats(self) -> None:
        if self.stats_file is not None:
            tmp = Path(str(self.stats_file) + ".tmp")
            tmp.write_text(json.dumps(self.stats(), indent=1))
            tmp.replace(self.stats_file)

    def close(self) -> None:
        self._stop.set()
        self.model.changed.set()
        if self._loop is not None:
            self._loop.join(3.0)
        self.actions.stop()
        self.write_stats()
        self.server.stop()
