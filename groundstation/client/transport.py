"""How the client reaches a station: one seam (:class:`Transport`), two implementations.

- :class:`ZenohTransport`: its own Zenoh session (peer mode connecting to the station by default,
  multicast scouting off, :class:`~groundstation.bus.session.BusConfig`). A request is a
  ``session.get`` on ``gs/<team>/station/api/<verb>`` whose callbacks (Zenoh's threads) complete an
  asyncio future with ``loop.call_soon_threadsafe``: the loop never blocks on the network.
- :class:`LocalTransport`: in memory, for tests and the console's tests. Requests call a handler
  (``StationApi.handle``) with the same bytes the bus would carry; :meth:`LocalTransport.push`
  delivers stream messages to the subscribers.

Both raise :class:`StationTimeout` when no answer arrives in time. A request is sent only once a
queryable matches its key (the station is up: Zenoh's matching status, checked every 50 ms until
the deadline), so a script started just before its station still works, and a request is never
sent twice: a station that received it and dropped it without an answer is a
:class:`TransportError` at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import threading
import weakref
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import zenoh

from groundstation.bus.api import api_key
from groundstation.bus.session import DEFAULT_ENDPOINT, BusConfig

Unsubscribe = Callable[[], None]
"""Returned by :meth:`Transport.subscribe`; calling it again is harmless."""

Handler = Callable[[str, bytes], bytes | Awaitable[bytes]]
"""``handler(verb, request_json) -> reply_json`` (``StationApi.handle``), plain or async."""

_RETRY_S = 0.05
"""s between two looks for a queryable serving a request's key."""


class StationTimeout(TimeoutError):  # noqa: N818 (the name scripts catch, as TimeoutError)
    """No station answered a request in time."""

    def __init__(self, verb: str, key: str, endpoint: str, timeout: float, detail: str = ""):
        super().__init__(
            f"no station answered {key} at {endpoint} within {timeout:g} s"
            + (f" ({detail})" if detail else "")
            + ": is `groundstation station` running?"
        )
        self.verb = verb
        self.key = key
        self.endpoint = endpoint
        self.timeout = timeout


class TransportError(ConnectionError):
    """The transport failed a request without a station's answer (a Zenoh error reply, ...)."""


class ClientClosedError(TransportError):
    """The client or its transport was closed."""


@runtime_checkable
class Transport(Protocol):
    """What :class:`~groundstation.client.aio.StationClient` needs from a transport."""

    endpoint: str
    """Where the station is, for messages."""

    async def request(self, verb: str, payload: bytes, timeout: float) -> bytes:
        """Send one API request, return the station's reply payload; :class:`StationTimeout`."""
        ...

    def subscribe(self, key: str, callback: Callable[[bytes], None]) -> Unsubscribe:
        """Call ``callback(payload)`` for each message on ``key`` (from any thread)."""
        ...

    def close(self) -> None:
        """Release the transport; later requests raise :class:`ClientClosedError`."""
        ...


def _settle(fut: asyncio.Future[bytes], value: bytes | BaseException | None) -> None:
    """Complete ``fut`` once (runs on its loop): bytes, an exception, or None (no reply)."""
    if fut.done():
        return
    if isinstance(value, BaseException):
        fut.set_exception(value)
    else:
        fut.set_result(b"" if value is None else value)


class ZenohTransport:
    """A Zenoh session of its own that reaches one team's station (module docstring)."""

    def __init__(
        self,
        endpoint: str | Sequence[str] | None = DEFAULT_ENDPOINT,
        config_file: str | Path | None = None,
        *,
        team: str = "team1",
        mode: str = "peer",
    ) -> None:
        """Open the session (blocks up to ~0.5 s in peer mode while nothing listens yet).

        ``endpoint``: where to connect (None: the config file's); ``mode``: ``peer`` (retries
        until the station is up) or ``client`` (fails at once without a station or router).
        """
        endpoints = [endpoint] if isinstance(endpoint, str) else list(endpoint or [])
        self.team = team
        self.endpoint = ", ".join(endpoints) or str(config_file)
        self.extra_replies = 0
        """Replies after the first (two stations serving one team is a misconfiguration)."""
        cfg = BusConfig(connect=endpoints, mode=mode, config_file=config_file)
        self._session = zenoh.open(cfg.to_zenoh())
        self._lock = threading.Lock()
        self._subscribers: dict[int, zenoh.Subscriber] = {}
        self._queriers: dict[str, zenoh.Querier] = {}
        self._next_sub = 0
        self._closed = False
        # a session whose Python-callback subscribers are still declared at interpreter exit
        # hangs the exit: close it then, or when this object is collected, if nobody did
        self._finalizer = weakref.finalize(
            self, _shutdown, self._session, self._subscribers, self._queriers, self._lock
        )

    async def request(self, verb: str, payload: bytes, timeout: float) -> bytes:
        """One query with INTERACTIVE_HIGH priority and BLOCK congestion control."""
        loop = asyncio.get_running_loop()
        key = api_key(self.team, verb)
        deadline = loop.time() + timeout
        while not self._matching(key):  # nothing serves the key yet: wait, send nothing
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise StationTimeout(verb, key, self.endpoint, timeout)
            await asyncio.sleep(min(_RETRY_S, remaining))
        remaining = max(deadline - loop.time(), 1e-3)
        fut: asyncio.Future[bytes] = loop.create_future()
        self._get(loop, fut, key, payload, remaining)
        late = StationTimeout(verb, key, self.endpoint, timeout, "it got the request, no answer")
        try:
            # Zenoh delivers its own timeout as an error reply; the margin covers a lost one
            got = await asyncio.wait_for(fut, remaining + 0.5)
        except TimeoutError:
            raise late from None
        except _ZenohReplyError as e:
            if e.text == "Timeout" or loop.time() >= deadline:
                raise late from None
            raise TransportError(f"{key} at {self.endpoint}: Zenoh error reply: {e.text}") from None
        if not got:
            if self._closed:
                raise ClientClosedError(f"transport to {self.endpoint} closed during {key}")
            raise TransportError(
                f"{key} at {self.endpoint}: the station dropped the request without an answer"
            )
        return got

    def _matching(self, key: str) -> bool:
        """Whether a queryable serves ``key`` now (a cached querier's matching status)."""
        if self._closed:
            raise ClientClosedError(f"transport to {self.endpoint} is closed")
        with self._lock:
            q = self._queriers.get(key)
            if q is None:
                q = self._queriers[key] = self._session.declare_querier(key)
        return bool(q.matching_status.matching)

    def _get(
        self,
        loop: asyncio.AbstractEventLoop,
        fut: asyncio.Future[bytes],
        key: str,
        payload: bytes,
        timeout: float,
    ) -> None:
        answered = False

        def post(value: bytes | BaseException | None) -> None:
            with contextlib.suppress(RuntimeError):  # the loop closed while Zenoh delivers
                loop.call_soon_threadsafe(_settle, fut, value)

        def on_reply(reply: zenoh.Reply) -> None:
            nonlocal answered
            if answered:
                self.extra_replies += 1
                return
            answered = True
            ok = reply.ok
            if ok is not None:
                post(ok.payload.to_bytes() or b"{}")  # b"" is reserved for "no reply"
            else:
                err = reply.err
                text = err.payload.to_bytes().decode("utf-8", "replace") if err else "?"
                post(_ZenohReplyError(text))

        def on_done() -> None:
            if not answered:
                post(None)

        self._session.get(
            key,
            # run on Zenoh's network thread (they only post to the loop): half the round trip
            # of the default extra Python thread hop (~0.6 ms instead of ~1.1 ms on loopback)
            zenoh.handlers.Callback(on_reply, on_done, indirect=False),
            payload=payload,
            timeout=timeout,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            congestion_control=zenoh.CongestionControl.BLOCK,
            consolidation=zenoh.ConsolidationMode.NONE,  # the first reply at once
        )

    def subscribe(self, key: str, callback: Callable[[bytes], None]) -> Unsubscribe:
        """A Zenoh subscriber calling ``callback(payload)`` on Zenoh's thread: keep it short."""
        if self._closed:
            raise ClientClosedError(f"transport to {self.endpoint} is closed")
        sub = self._session.declare_subscriber(
            key,
            # on Zenoh's network thread, as the requests' callbacks: the default (indirect)
            # callback thread is a non-daemon Python thread that hangs the interpreter's exit
            # while the subscriber is declared
            zenoh.handlers.Callback(lambda s: callback(s.payload.to_bytes()), indirect=False),
        )
        with self._lock:
            n = self._next_sub
            self._next_sub += 1
            self._subscribers[n] = sub

        def unsubscribe() -> None:
            with self._lock:
                s = self._subscribers.pop(n, None)
            if s is not None and not self._closed:
                s.undeclare()

        return unsubscribe

    def close(self) -> None:
        """Undeclare the subscribers and close the session."""
        self._closed = True
        self._finalizer()


def _shutdown(
    session: zenoh.Session,
    subscribers: dict[int, zenoh.Subscriber],
    queriers: dict[str, zenoh.Querier],
    lock: threading.Lock,
) -> None:
    with lock:
        decls: list[zenoh.Subscriber | zenoh.Querier] = [*subscribers.values(), *queriers.values()]
        subscribers.clear()
        queriers.clear()
    for d in decls:
        with contextlib.suppress(zenoh.ZError):
            d.undeclare()
    session.close()


class _ZenohReplyError(Exception):
    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.text = text


class LocalTransport:
    """In memory: requests call ``handler(verb, payload)``; :meth:`push` feeds the streams.

    The handler runs on the client's event loop, or with ``loop`` on that loop (the station's,
    when it runs on another thread). It may be async; raising :class:`TimeoutError` stands for a
    station that does not answer. ``publish_hook``, if given, is called once with :meth:`push`
    so an in-process station can publish its streams straight to this transport's subscribers.
    """

    def __init__(
        self,
        handler: Handler,
        publish_hook: Callable[[Callable[[str, bytes], None]], object] | None = None,
        *,
        team: str = "team1",
        loop: asyncio.AbstractEventLoop | None = None,
        endpoint: str = "local",
    ) -> None:
        self.handler = handler
        self.team = team
        self.endpoint = endpoint
        self.requests: list[tuple[str, bytes]] = []
        """Every (verb, payload) sent, in order (for tests)."""
        self._loop = loop
        self._lock = threading.Lock()
        self._subscribers: dict[str, dict[int, Callable[[bytes], None]]] = {}
        self._next_sub = 0
        self._closed = False
        if publish_hook is not None:
            publish_hook(self.push)

    async def request(self, verb: str, payload: bytes, timeout: float) -> bytes:
        """Call the handler; :class:`StationTimeout` if it raises TimeoutError or takes too long."""
        if self._closed:
            raise ClientClosedError(f"transport to {self.endpoint} is closed")
        self.requests.append((verb, payload))
        key = api_key(self.team, verb)
        try:
            return await asyncio.wait_for(self._call(verb, payload), timeout)
        except TimeoutError:
            raise StationTimeout(verb, key, self.endpoint, timeout) from None

    async def _call(self, verb: str, payload: bytes) -> bytes:
        here = asyncio.get_running_loop()
        if self._loop is None or self._loop is here:
            out = self.handler(verb, payload)
            return await out if inspect.isawaitable(out) else out

        async def there() -> bytes:
            out = self.handler(verb, payload)
            return await out if inspect.isawaitable(out) else out

        return await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(there(), self._loop))

    def subscribe(self, key: str, callback: Callable[[bytes], None]) -> Unsubscribe:
        """Register ``callback`` for messages pushed on exactly ``key``."""
        if self._closed:
            raise ClientClosedError(f"transport to {self.endpoint} is closed")
        with self._lock:
            n = self._next_sub
            self._next_sub += 1
            self._subscribers.setdefault(key, {})[n] = callback

        def unsubscribe() -> None:
            with self._lock:
                self._subscribers.get(key, {}).pop(n, None)

        return unsubscribe

    def push(self, key: str, payload: bytes) -> int:
        """Deliver ``payload`` to every subscriber of ``key`` (any thread); how many got it."""
        with self._lock:
            callbacks = list(self._subscribers.get(key, {}).values())
        for cb in callbacks:
            cb(payload)
        return len(callbacks)

    def subscribers(self, key: str) -> int:
        """How many subscriptions ``key`` has now."""
        with self._lock:
            return len(self._subscribers.get(key, {}))

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._subscribers.clear()
