"""The real station service on its secure config, and the real client on an operator's: the API
answers the console's and the client script's identities and nobody else's."""

from __future__ import annotations

import asyncio

import pytest

from groundstation import secure
from groundstation.bus.session import BusConfig
from groundstation.client import StationTimeout, connect
from groundstation.station.model import StationConfig
from groundstation.station.service import MocapMap, ServiceConfig, StationService
from tests.e2e.conftest import free_tcp_port
from tests.station.conftest import MISSION

pytestmark = pytest.mark.timeout(60)
TEAM = "sapi"


@pytest.mark.parametrize("auth", ["tls", "usrpwd"])
def test_the_station_answers_operators_only(tmp_path, auth) -> None:
    lay = secure.init(
        tmp_path / "bus", team=TEAM, drones=[1, 2, 3], auth=auth, port=free_tcp_port()
    )
    cfg = ServiceConfig(
        station=StationConfig(team=TEAM),
        bus=BusConfig.from_file(lay.config("station")),
        mocap="none",
        mocap_map=MocapMap(payload=None),
    )
    svc = StationService(cfg, MISSION)

    async def status_as(role: str, timeout: float) -> str:
        async with connect(None, TEAM, timeout, config_file=lay.config(role)) as gs:
            return (await gs.status()).state

    async def status_via_endpoint(role: str) -> str:
        """As ``groundstation console`` and ``fly`` under ``sim --secure``: the TLS files in
        the endpoint, no config file."""
        async with connect(lay.tls_endpoint(role), TEAM, 10.0) as gs:
            return (await gs.status()).state

    async def main() -> dict[str, str]:
        stop = asyncio.Event()
        task = asyncio.create_task(svc.run(stop))
        try:
            await asyncio.wait_for(svc.ready.wait(), 20)
            out = {}
            for role in ("console", "client"):
                out[role] = await status_as(role, 10.0)
            if auth == "tls":
                out["console via endpoint"] = await status_via_endpoint("console")
            for role in ("companion-1", "sitl"):
                try:
                    out[role] = await status_as(role, 1.0)
                except StationTimeout:
                    out[role] = "no answer"
            return out
        finally:
            stop.set()
            await asyncio.wait_for(task, 10)

    got = asyncio.run(asyncio.wait_for(main(), 50))
    assert got.pop("console via endpoint", "IDLE") == "IDLE"
    assert got == {
        "console": "IDLE",
        "client": "IDLE",
        "companion-1": "no answer",
        "sitl": "no answer",
    }
