"""The blocking wrapper: generated twins, plain threads, running loops, the deadlock guard."""

from __future__ import annotations

import asyncio
import inspect
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from groundstation.bus import api
from groundstation.bus.api import Reply, Stream, TeamState, TeamStatus, Verb, stream_key
from groundstation.client import (
    ApiError,
    ClientClosedError,
    LocalTransport,
    Station,
    StationClient,
    StationTimeout,
    SyncSubscription,
    connect_sync,
)
from groundstation.client.sync import public_coroutines, public_streams
from tests.client import TEAM, FakeStation, status

pytestmark = pytest.mark.timeout(120)  # a hang fails; a busy machine does not


@pytest.fixture
def fake() -> FakeStation:
    return FakeStation()


@pytest.fixture
def gs(fake: FakeStation) -> Iterator[tuple[Station, LocalTransport]]:
    transport = LocalTransport(fake.handle)
    with connect_sync(transport=transport, timeout=1.0) as station:
        yield station, transport


def test_every_public_async_method_has_a_sync_twin() -> None:
    coros = public_coroutines(StationClient)
    streams = public_streams(StationClient)
    assert {"status", "arm", "request_formation", "wait_for_state", "wait_until"} <= set(coros)
    assert set(streams) == {"telemetry", "poses", "events_stream", "decisions", "status_stream"}
    # nothing public and awaitable or iterable escapes the two lists
    for name, member in inspect.getmembers(StationClient):
        if name.startswith("_") or name == "aclose" or not inspect.isfunction(member):
            continue
        assert name in coros or name in streams, f"StationClient.{name} has no sync twin"
    for name, fn in {**coros, **streams}.items():
        twin = getattr(Station, name)
        assert not inspect.iscoroutinefunction(twin), name
        assert twin.__doc__ == fn.__doc__ and twin.__doc__, name
        a, s = inspect.signature(fn), inspect.signature(twin)
        assert list(a.parameters.values()) == list(s.parameters.values()), name
        if name in coros:
            assert s.return_annotation == a.return_annotation, name
        else:
            assert s.return_annotation.startswith("SyncSubscription["), name
    assert callable(Station.close) and not hasattr(Station, "aclose")


def test_calls_from_a_plain_thread(gs: tuple[Station, LocalTransport], fake: FakeStation) -> None:
    station, _ = gs
    out: dict[str, Any] = {}

    def worker() -> None:
        out["status"] = station.status()
        out["transition"] = station.arm(reason="go")
        out["decision"] = station.request_formation({2: (1.0, 0.0, 0.0)})

    t = threading.Thread(target=worker)
    t.start()
    t.join(10)
    assert isinstance(out["status"], TeamStatus)
    assert out["transition"].state == TeamState.ARMED
    assert out["decision"].accepted
    assert fake.last("arm") == {"v": 1, "reason": "go"}
    assert station.team == TEAM and station.endpoint == "local"


def test_errors_cross_the_thread_boundary(fake: FakeStation) -> None:
    fake.replies[Verb.ARM] = api.error("refused", "cannot arm", ["state is IDLE"])

    def never(verb: str, payload: bytes) -> bytes:
        if verb == "status":
            raise TimeoutError
        return fake.handle(verb, payload)

    with connect_sync(transport=LocalTransport(never), timeout=0.2) as station:
        with pytest.raises(ApiError) as info:
            station.arm()
        assert info.value.reasons == ["state is IDLE"]
        with pytest.raises(StationTimeout, match=r"api/status at local within 0\.2 s"):
            station.status()
        with pytest.raises(ValueError, match="confirm=True"):
            station.emergency_stop()
        with pytest.raises(TypeError):
            station.arm(1, 2, 3)  # wrong arity fails on the caller's thread
    assert [v for v, _ in fake.requests] == ["arm"]


def test_calls_from_inside_a_running_loop(gs: tuple[Station, LocalTransport]) -> None:
    station, _ = gs

    async def main() -> TeamStatus:
        return station.status()  # blocks this loop, but it is not the Station's

    assert asyncio.run(main()).state == TeamState.IDLE


def test_a_blocking_call_on_the_private_loop_thread_raises(
    gs: tuple[Station, LocalTransport],
) -> None:
    station, _ = gs
    done = threading.Event()
    caught: list[BaseException] = []

    def on_loop() -> None:
        try:
            station.status()
        except BaseException as e:
            caught.append(e)
        done.set()

    station.loop.call_soon_threadsafe(on_loop)
    assert done.wait(5), "the guard did not fire: the loop deadlocked"
    assert isinstance(caught[0], RuntimeError)
    assert "would deadlock" in str(caught[0])
    assert station.status().state == TeamState.IDLE  # the loop still serves


def test_wait_may_outlast_the_request_timeout(fake: FakeStation) -> None:
    t0 = time.monotonic()

    def answer(req: dict[str, Any]) -> Reply:
        late = time.monotonic() - t0 > 0.8
        return api.ok(status(TeamState.FLYING if late else TeamState.TAKING_OFF))

    fake.replies[Verb.STATUS] = answer
    with connect_sync(transport=LocalTransport(fake.handle), timeout=0.3) as station:
        st = station.wait_for_state(TeamState.FLYING, timeout=3.0, poll=0.05)
    assert st.state == TeamState.FLYING and time.monotonic() - t0 > 0.8


def test_iterators_block_count_drops_and_end_on_close(fake: FakeStation) -> None:
    transport = LocalTransport(fake.handle)
    key = stream_key(TEAM, Stream.STATUS)
    station = connect_sync(transport=transport)
    sub = station.status_stream(maxsize=2)
    assert isinstance(sub, SyncSubscription)
    assert transport.subscribers(key) == 1
    for i in range(4):
        transport.push(key, status(t=float(i)).model_dump_json().encode())
    assert [next(sub).t, sub.get(1.0).t] == [2.0, 3.0]
    assert sub.dropped == 2 and station.dropped["status"] == 2
    with pytest.raises(TimeoutError):
        sub.get(0.05)

    got: list[float] = []
    other = station.telemetry()

    def consume() -> None:
        got.extend(m.t for m in other)  # blocks until the Station closes

    t = threading.Thread(target=consume)
    t.start()
    time.sleep(0.05)
    station.close()
    t.join(5)
    assert not t.is_alive(), "closing the Station did not end a blocked iterator"
    assert got == [] and list(sub) == []
    assert not station._thread.is_alive() and station.loop.is_closed()
    with pytest.raises(ClientClosedError):
        station.status()
    station.close()  # twice is fine


def test_subscription_close_unsubscribes(gs: tuple[Station, LocalTransport]) -> None:
    station, transport = gs
    key = stream_key(TEAM, Stream.DECISIONS)
    with station.decisions() as sub:
        assert transport.subscribers(key) == 1
    deadline = time.monotonic() + 2
    while transport.subscribers(key) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert transport.subscribers(key) == 0
    with pytest.raises(StopIteration):
        sub.get(1.0)


def test_timeout_is_shared_with_the_async_client(gs: tuple[Station, LocalTransport]) -> None:
    station, _ = gs
    assert station.timeout == 1.0
    station.timeout = 2.5
    assert station.client.timeout == 2.5


def test_connect_failure_stops_the_loop_thread() -> None:
    before = {t.ident for t in threading.enumerate()}
    transport = LocalTransport(FakeStation().handle, team="other")
    with pytest.raises(ValueError, match="addresses team"):
        Station(transport=transport)
    time.sleep(0.05)
    assert {t.ident for t in threading.enumerate() if t.name.startswith("station-client")} <= before
