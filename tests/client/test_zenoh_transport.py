"""ZenohTransport against a real queryable on loopback (a peer listening on a free TCP port)."""

from __future__ import annotations

import asyncio
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import zenoh

from groundstation.bus import api
from groundstation.bus.api import Stream, TeamState, TeamStatus, Verb, api_wildcard, stream_key
from groundstation.bus.session import hub_config, loopback
from groundstation.client import (
    ApiError,
    StationTimeout,
    TransportError,
    ZenohTransport,
    connect,
    connect_sync,
)
from tests.client import TEAM, FakeStation, run, status

pytestmark = pytest.mark.timeout(120)  # a hang fails; a busy machine does not


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Hub:
    """A peer listening on loopback, standing in for the station: queryables and a publisher."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or _free_port()
        self.endpoint = loopback(self.port)
        self.session = zenoh.open(hub_config(self.port).to_zenoh())
        self._decls: list[Any] = []
        self.held: list[zenoh.Query] = []

    def serve(self, fake: FakeStation, team: str = TEAM) -> None:
        """Answer ``gs/<team>/station/api/*`` with the fake station's Reply JSON."""

        def on_query(query: zenoh.Query) -> None:
            verb = str(query.key_expr).rsplit("/", 1)[1]
            payload = query.payload.to_bytes() if query.payload is not None else b""
            with query:  # the final reply goes out when the query is dropped
                query.reply(query.key_expr, fake.handle(verb, payload))

        self._decls.append(self.session.declare_queryable(api_wildcard(team), on_query))

    def declare(self, key: str, on_query: Callable[[zenoh.Query], None]) -> None:
        self._decls.append(self.session.declare_queryable(key, on_query))

    def close(self) -> None:
        for d in self._decls:
            d.undeclare()
        self.held.clear()
        self.session.close()


@pytest.fixture
def hub() -> Iterator[Hub]:
    h = Hub()
    yield h
    h.close()


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_round_trip_typed_results_and_errors(hub: Hub, mode: str) -> None:
    fake = FakeStation({Verb.ARM: api.error("refused", "cannot arm", ["state is IDLE"])})
    hub.serve(fake)

    async def main() -> None:
        async with connect(hub.endpoint, team=TEAM, timeout=3.0, mode=mode) as gs:
            st = await gs.status()
            assert isinstance(st, TeamStatus) and st.state == TeamState.IDLE
            d = await gs.request_formation({2: (1.0, 0.5, 0.0)}, blend=3.0)
            assert d.accepted and d.id == 3
            with pytest.raises(ApiError) as info:
                await gs.arm(reason="script")
            assert info.value.code == "refused" and info.value.reasons == ["state is IDLE"]

    run(main(), 15)
    assert fake.last("request_formation") == {
        "v": 1,
        "gammas": {"2": [1.0, 0.5, 0.0]},
        "blend": 3.0,
        "apply": False,
    }
    assert fake.last("arm") == {"v": 1, "reason": "script"}


def test_no_queryable_times_out_within_the_bound(hub: Hub) -> None:
    async def main() -> tuple[float, StationTimeout]:
        async with connect(hub.endpoint, team=TEAM, timeout=1.0) as gs:
            t0 = time.monotonic()
            try:
                await gs.status()
            except StationTimeout as e:
                return time.monotonic() - t0, e
            raise AssertionError("status() answered without a station")

    dt, e = run(main(), 15)
    assert 0.9 < dt < 2.5
    assert str(e) == (
        f"no station answered gs/team1/station/api/status at {hub.endpoint} within 1 s: "
        "is `groundstation station` running?"
    )


def test_a_queryable_that_never_replies_times_out(hub: Hub) -> None:
    hub.declare(api.api_key(TEAM, Verb.STATUS), hub.held.append)  # keeps the query: no final

    async def main() -> float:
        async with connect(hub.endpoint, team=TEAM, timeout=1.0) as gs:
            t0 = time.monotonic()
            with pytest.raises(StationTimeout) as info:
                await gs.status()
            assert "api/status" in str(info.value)
            assert "within 1 s (it got the request, no answer)" in str(info.value)
            return time.monotonic() - t0

    assert 0.9 < run(main(), 15) < 2.5
    assert len(hub.held) == 1  # it did reach the queryable once, and was not sent again


def test_a_request_dropped_without_an_answer_is_not_sent_again(hub: Hub) -> None:
    got: list[bytes] = []

    def drop(query: zenoh.Query) -> None:
        got.append(query.payload.to_bytes() if query.payload is not None else b"")
        query.drop()

    hub.declare(api.api_key(TEAM, Verb.ARM), drop)

    async def main() -> float:
        async with connect(hub.endpoint, team=TEAM, timeout=3.0) as gs:
            t0 = time.monotonic()
            with pytest.raises(TransportError, match="dropped the request without an answer"):
                await gs.arm()
            return time.monotonic() - t0

    assert run(main(), 15) < 1.0
    time.sleep(0.2)
    assert len(got) == 1


def test_zenoh_error_reply_is_a_transport_error(hub: Hub) -> None:
    def refuse(query: zenoh.Query) -> None:
        with query:
            query.reply_err(b"station overloaded")

    hub.declare(api.api_key(TEAM, Verb.STATUS), refuse)

    async def main() -> None:
        async with connect(hub.endpoint, team=TEAM, timeout=2.0) as gs:
            with pytest.raises(TransportError, match="Zenoh error reply: station overloaded"):
                await gs.status()

    run(main(), 15)


def test_a_station_that_comes_up_late_is_still_answered() -> None:
    port = _free_port()
    holder: dict[str, Hub] = {}

    def late() -> None:
        time.sleep(0.8)
        h = Hub(port)
        h.serve(FakeStation())
        holder["hub"] = h

    t = threading.Thread(target=late)
    t.start()
    try:

        async def main() -> TeamStatus:
            async with connect(loopback(port), team=TEAM, timeout=8.0) as gs:
                return await gs.status()

        assert run(main(), 15).state == TeamState.IDLE
    finally:
        t.join(5)
        if "hub" in holder:
            holder["hub"].close()


def test_subscription_stream_over_zenoh(hub: Hub) -> None:
    key = stream_key(TEAM, Stream.STATUS)
    pub = hub.session.declare_publisher(key)

    async def main() -> list[float]:
        async with connect(hub.endpoint, team=TEAM) as gs, gs.status_stream(maxsize=100) as sub:
            first = None
            for i in range(200):  # until the subscription has reached the publisher
                pub.put(status(t=-1.0 - i).model_dump_json().encode())
                try:
                    first = await sub.get(0.05)
                    break
                except TimeoutError:
                    pass
            assert first is not None, "no stream message in 10 s"
            for i in range(10):
                pub.put(status(TeamState.FLYING, t=float(i)).model_dump_json().encode())
                await asyncio.sleep(0.005)
            got: list[float] = []
            while len(got) < 10:
                m = await sub.get(2.0)
                if m.t >= 0:
                    got.append(m.t)
            return got

    try:
        assert run(main(), 15) == [float(i) for i in range(10)]
    finally:
        pub.undeclare()


def _percentiles(samples: list[float]) -> tuple[float, float]:
    q = statistics.quantiles(samples, n=100, method="inclusive")
    return statistics.median(samples), q[98]


def test_round_trip_time(hub: Hub) -> None:
    hub.serve(FakeStation())

    async def main() -> list[float]:
        async with connect(hub.endpoint, team=TEAM, timeout=3.0) as gs:
            for _ in range(20):  # warm up
                await gs.status()
            out = []
            for _ in range(200):
                t0 = time.perf_counter()
                await gs.status()
                out.append(time.perf_counter() - t0)
            return out

    p50, p99 = _percentiles(run(main(), 15))
    with connect_sync(hub.endpoint, team=TEAM, timeout=3.0) as gs:
        for _ in range(20):
            gs.status()
        samples = []
        for _ in range(200):
            t0 = time.perf_counter()
            gs.status()
            samples.append(time.perf_counter() - t0)
    s50, s99 = _percentiles(samples)
    print(
        f"\nstatus() round trip over Zenoh loopback, 200 calls: async p50 {p50 * 1e3:.2f} ms, "
        f"p99 {p99 * 1e3:.2f} ms; blocking p50 {s50 * 1e3:.2f} ms, p99 {s99 * 1e3:.2f} ms"
    )
    assert p99 < 0.1 and s99 < 0.1


def test_transport_close_is_idempotent_and_refuses_more(hub: Hub) -> None:
    t = ZenohTransport(hub.endpoint, team=TEAM)
    unsub = t.subscribe(stream_key(TEAM, Stream.EVENTS), lambda b: None)
    t.close()
    unsub()
    t.close()

    async def main() -> None:
        with pytest.raises(TransportError, match="closed"):
            await t.request("status", b"{}", 1.0)

    run(main())


EXIT_SCRIPT = """
import asyncio, sys
from groundstation.client import connect

async def main():
    gs = await connect(sys.argv[1], timeout=1.0)  # never closed, a subscription declared
    gs.telemetry()

asyncio.run(main())
print("exiting")
"""


def test_an_unclosed_client_does_not_hang_the_interpreter_exit(hub: Hub) -> None:
    out = subprocess.run(
        [sys.executable, "-c", EXIT_SCRIPT, hub.endpoint],
        capture_output=True,
        text=True,
        timeout=10,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "exiting"
