"""The blocking client: :class:`StationClient` on a private event-loop thread.

::

    with connect_sync("tcp/127.0.0.1:7447", team="team1") as gs:
        gs.upload_mission("missions/exp1.yaml")
        gs.arm()
        for frame in gs.telemetry():
            ...

Every public coroutine method of :class:`~groundstation.client.aio.StationClient` has a blocking
twin here, generated from it (the pattern of asyncua's ``sync.py``): it runs the coroutine on the
private loop with ``asyncio.run_coroutine_threadsafe`` and waits for its result, so the two APIs
cannot drift; the stream methods return a :class:`SyncSubscription`, a blocking iterator. Calling
a blocking method on the private loop's own thread would deadlock and raises ``RuntimeError``.
Any other thread may call, a thread that runs its own event loop included (it blocks there).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import inspect
import threading
from collections.abc import Callable, Coroutine, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Generic, Self, TypeVar

from groundstation.bus.session import DEFAULT_ENDPOINT
from groundstation.client.aio import DEFAULT_TIMEOUT, StationClient, Subscription, connect
from groundstation.client.transport import ClientClosedError, Transport

T = TypeVar("T")
M = TypeVar("M")

_GRACE = 2.0
"""s beyond a call's own timeouts before the blocking side gives up waiting for its result."""
_OPEN_GRACE = 10.0
"""s to open the transport (a peer session waits ~0.5 s for an endpoint that is not up)."""


def public_coroutines(cls: type) -> dict[str, Callable[..., Any]]:
    """The public coroutine methods of ``cls`` (``aclose`` aside: the sync side has ``close``)."""
    return {
        name: fn
        for name, fn in inspect.getmembers(cls, inspect.iscoroutinefunction)
        if not name.startswith("_") and name != "aclose"
    }


def public_streams(cls: type) -> dict[str, Callable[..., Any]]:
    """The methods of ``cls`` that return a :class:`Subscription` (marked ``_stream``)."""
    return {
        name: fn
        for name, fn in inspect.getmembers(cls, inspect.isfunction)
        if not name.startswith("_") and getattr(fn, "_stream", False)
    }


class SyncSubscription(Generic[M]):
    """A blocking iterator over a :class:`Subscription`; ends when closed or the Station is."""

    def __init__(self, station: Station, sub: Subscription[Any]) -> None:
        self._station = station
        self._sub = sub

    @property
    def dropped(self) -> int:
        """Messages dropped because the queue was full."""
        return self._sub.dropped

    @property
    def malformed(self) -> int:
        return self._sub.malformed

    def __iter__(self) -> Self:
        return self

    def __next__(self) -> M:
        try:
            return self._station._run(self._sub.__anext__(), None)
        except (StopAsyncIteration, ClientClosedError, concurrent.futures.CancelledError):
            raise StopIteration from None

    def get(self, timeout: float | None = None) -> M:
        """The next message; ``TimeoutError`` after ``timeout`` s, StopIteration once ended."""
        try:
            return self._station._run(self._sub.get(timeout), None)
        except (StopAsyncIteration, ClientClosedError, concurrent.futures.CancelledError):
            raise StopIteration from None

    def close(self) -> None:
        """Unsubscribe (from any thread); iteration ends after the queued messages."""
        loop = self._station.loop
        if not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # closed in between
                loop.call_soon_threadsafe(self._sub.close)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Station:
    """A blocking :class:`StationClient`: the same methods, results and exceptions."""

    def __init__(
        self,
        endpoint: str | Sequence[str] | None = DEFAULT_ENDPOINT,
        team: str = "team1",
        timeout: float = DEFAULT_TIMEOUT,
        transport: Transport | None = None,
        *,
        config_file: str | Path | None = None,
        mode: str = "peer",
    ) -> None:
        """Start the private loop thread and connect (see :func:`~groundstation.client.connect`)."""
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(
            target=self.loop.run_forever, name=f"station-client-{team}", daemon=True
        )
        self._closed = False
        self._thread.start()
        conn = connect(endpoint, team, timeout, transport, config_file=config_file, mode=mode)

        async def open_() -> StationClient:
            return await conn

        try:
            self.client: StationClient = self._run(open_(), timeout + _OPEN_GRACE)
        except BaseException:
            self._stop_loop()
            raise

    @property
    def team(self) -> str:
        return self.client.team

    @property
    def endpoint(self) -> str:
        return self.client.endpoint

    @property
    def timeout(self) -> float:
        """s, how long each request waits for the station's answer."""
        return self.client.timeout

    @timeout.setter
    def timeout(self, value: float) -> None:
        self.client.timeout = float(value)

    @property
    def dropped(self) -> dict[str, int]:
        return dict(self.client.dropped)

    @property
    def closed(self) -> bool:
        return self._closed

    def _run(self, coro: Coroutine[Any, Any, T], bound: float | None) -> T:
        """Run ``coro`` on the private loop and wait (at most ``bound`` s) for its result."""
        if threading.get_ident() == self._thread.ident:
            coro.close()
            raise RuntimeError(
                "a blocking Station method was called on the Station's own event-loop thread, "
                "where it would deadlock; use the async StationClient (Station.client) there"
            )
        if self.loop.is_closed() or not self._thread.is_alive():
            coro.close()
            raise ClientClosedError("the Station is closed")
        fut = asyncio.run_coroutine_threadsafe(coro, self.loop)
        done, _ = concurrent.futures.wait([fut], bound)
        if not done:
            fut.cancel()
            raise TimeoutError(f"no result from the Station's loop within {bound:g} s")
        return fut.result()

    def _bound(
        self, fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]
    ) -> float:
        """How long a forwarded call may take: its ``timeout`` argument plus a request's."""
        try:
            bound = inspect.signature(fn).bind(self.client, *args, **kwargs)
        except TypeError:
            return self.client.timeout + _GRACE
        bound.apply_defaults()
        own = bound.arguments.get("timeout")
        extra = float(own) if isinstance(own, int | float) else 0.0
        return extra + self.client.timeout + _GRACE

    def close(self) -> None:
        """Close the client (ending every iterator) and stop the loop thread."""
        if self._closed:
            return
        try:
            self._run(self.client.aclose(), self.client.timeout + _GRACE)
        finally:
            self._closed = True
            self._stop_loop()

    def _stop_loop(self) -> None:
        async def cancel_rest() -> None:
            me = asyncio.current_task()
            rest = [t for t in asyncio.all_tasks() if t is not me]
            for t in rest:
                t.cancel()
            await asyncio.gather(*rest, return_exceptions=True)

        if threading.get_ident() == self._thread.ident:
            raise RuntimeError("Station.close() called on the Station's own event-loop thread")
        if not self.loop.is_closed():
            concurrent.futures.wait(
                [asyncio.run_coroutine_threadsafe(cancel_rest(), self.loop)], _GRACE
            )
            self.loop.call_soon_threadsafe(self.loop.stop)
            self._thread.join(_GRACE)
            if not self._thread.is_alive():
                self.loop.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _forward(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def method(self: Station, *args: Any, **kwargs: Any) -> Any:
        coro = getattr(self.client, name)(*args, **kwargs)
        return self._run(coro, self._bound(fn, args, kwargs))

    return method


def _forward_stream(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def method(self: Station, *args: Any, **kwargs: Any) -> SyncSubscription[Any]:
        async def make() -> Subscription[Any]:
            return getattr(self.client, name)(*args, **kwargs)

        return SyncSubscription(self, self._run(make(), self.client.timeout + _GRACE))

    sig = inspect.signature(fn)
    ret = str(sig.return_annotation).replace("Subscription", "SyncSubscription", 1)
    method.__signature__ = sig.replace(return_annotation=ret)  # type: ignore[attr-defined]
    method.__annotations__ = {**fn.__annotations__, "return": ret}
    return method


for _name, _fn in public_coroutines(StationClient).items():
    setattr(Station, _name, _forward(_name, _fn))
for _name, _fn in public_streams(StationClient).items():
    setattr(Station, _name, _forward_stream(_name, _fn))


def connect_sync(
    endpoint: str | Sequence[str] | None = DEFAULT_ENDPOINT,
    team: str = "team1",
    timeout: float = DEFAULT_TIMEOUT,
    transport: Transport | None = None,
    *,
    config_file: str | Path | None = None,
    mode: str = "peer",
) -> Station:
    """A connected blocking :class:`Station` (``with connect_sync(...) as gs:``)."""
    return Station(endpoint, team, timeout, transport, config_file=config_file, mode=mode)
