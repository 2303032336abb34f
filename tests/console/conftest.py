"""Fixtures of the console's unit tests: a live fake station and a console on it (no browser).

Panels and gizmos are attached to the server's own GUI and scene (no client connects); their
callbacks fire as viser fires them: assigning a GUI value server-side runs its callbacks, and a
gizmo drag is dispatched through viser's incoming-message handler, the path a browser's
``TransformControls*Message`` takes.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator

import pytest
from viser import _messages as vm
from viser._gui_handles import GuiEvent, UploadedFile
from viser.infra import ClientId

from groundstation.bus.api import TeamState
from groundstation.console.app import ConsoleApp
from tests.console.rig import MISSION, LiveStation, wait_for


@pytest.fixture
def live() -> Iterator[LiveStation]:
    ls = LiveStation(speed=10.0)
    ls.run(2.5)  # the fake flight controllers' navigation agrees with the mocap for 2 s
    ls.start()
    try:
        yield ls
    finally:
        ls.stop()


@pytest.fixture
def console(live: LiveStation) -> Iterator[ConsoleApp]:
    with live.station() as st:
        app = ConsoleApp(st, port=0, mission_file=MISSION)
        app.actions.start_background(workers=False)
        try:
            wait_for(lambda: app.model.status is not None, 5, "the first status")
            assert app.actions.sync_mission()
            yield app
        finally:
            app.close()


def airborne(live: LiveStation, app: ConsoleApp) -> None:
    """Preflight and take off through the client, until the team holds (PAUSED)."""
    st = app.station
    assert st.preflight().ok
    st.takeoff()
    wait_for(lambda: live.state() is TeamState.PAUSED, 20, "PAUSED after the take-off")
    wait_for(lambda: app.model.status and app.model.status.state is TeamState.PAUSED, 5, "status")
    wait_for(lambda: app.model.drones and all(d.controlling for d in app.model.drones.drones), 5)


def click(handle) -> None:
    """A button press as viser runs it server-side (the value set fires the callbacks)."""
    handle.value = True


def upload(handle, name: str, content: bytes) -> None:
    """What viser does when a browser's upload completes: set the value, run the callbacks."""
    handle._impl.value = UploadedFile(name, content)
    for cb in list(handle._impl.update_cb):
        cb(GuiEvent(client=None, client_id=None, target=handle))


def drag(app: ConsoleApp, name: str, position, owner: str = "", client: int = 0) -> None:
    """A gizmo drag (start, update, end) through viser's incoming-message dispatch."""
    loop = app.server.get_event_loop()
    wxyz = (1.0, 0.0, 0.0, 0.0)
    handler = app.server._websock_server._handle_incoming_message
    for msg in (
        vm.TransformControlsDragStartMessage(name, owner=owner),
        vm.TransformControlsUpdateMessage(name, wxyz, tuple(map(float, position)), owner=owner),
        vm.TransformControlsDragEndMessage(name, owner=owner),
    ):
        asyncio.run_coroutine_threadsafe(handler(ClientId(client), msg), loop).result(5)
