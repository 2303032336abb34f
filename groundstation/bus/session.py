"""Zenoh configuration and a thin asyncio adapter.

Every config built here is peer mode (unless a file says otherwise), has multicast scouting **off**
and uses explicit endpoints, by default on loopback, so no traffic leaves the machine. A Zenoh JSON5
config file (router client, TLS, ...) can be passed instead; multicast scouting is still forced
off, and endpoints given explicitly override the file's.

zenoh-python runs subscriber callbacks on its own threads; :class:`AsyncBus` hands each sample to
the asyncio loop with ``loop.call_soon_threadsafe`` into a bounded queue (oldest dropped,
counted).

Two qualities of service (:meth:`AsyncBus.publish`): streams (poses, setpoints, telemetry,
observer) use congestion control DROP at priority DATA — latest wins, a put never blocks; with
``reliable=True`` (commands, acks, events) the publisher is RELIABLE with congestion control BLOCK
at priority INTERACTIVE_HIGH, so a full transmission queue makes the put wait instead of dropping
the message (Zenoh closes a link blocked for longer than its ``wait_before_close``, 5 s by
default). Both are express (no batching delay).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"


def loopback(port: int) -> str:
    """``tcp/127.0.0.1:PORT``."""
    return f"tcp/127.0.0.1:{int(port)}"


@dataclass
class BusConfig:
    """What a process needs to join the bus."""

    listen: Sequence[str] = ()
    connect: Sequence[str] = ()
    mode: str = "peer"
    config_file: str | Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    """More ``insert_json5`` settings, path → JSON-able value."""

    @classmethod
    def from_file(cls, path: str | Path) -> BusConfig:
        """Exactly the Zenoh JSON5 config file ``path``: its mode, endpoints, TLS or usrpwd
        authentication and access control (e.g. a role's ``zenoh.json5`` from ``groundstation
        secure init``, :mod:`groundstation.secure`); multicast scouting is still forced off.

        The file is parsed here, so a missing or malformed one fails now with its path
        (``FileNotFoundError``, ``ValueError``) rather than when the session opens."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"no Zenoh config file {p}")
        try:
            zenoh.Config.from_file(str(p))
        except zenoh.ZError as e:
            raise ValueError(f"{p}: not a valid Zenoh config: {e}") from None
        return cls(config_file=p)

    def to_zenoh(self) -> zenoh.Config:
        """Build the zenoh.Config (multicast scouting always off)."""
        if self.config_file is not None:
            cfg = zenoh.Config.from_file(str(self.config_file))
        else:
            cfg = zenoh.Config()
            cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        if self.listen or self.config_file is None:
            cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.connect or self.config_file is None:
            cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        for path, value in self.extra.items():
            cfg.insert_json5(path, json.dumps(value))
        return cfg


def hub_config(port: int = DEFAULT_PORT) -> BusConfig:
    """The process the others connect to (station, harness): listens on loopback ``port``."""
    return BusConfig(listen=[loopback(port)])


def member_config(port: int = DEFAULT_PORT) -> BusConfig:
    """A process that connects to the hub on loopback ``port``; Zenoh retries until it is up."""
    return BusConfig(connect=[loopback(port)])


def open_session(cfg: BusConfig) -> zenoh.Session:
    return zenoh.open(cfg.to_zenoh())


class AsyncBus:
    """Publish bytes and receive samples in asyncio. Use inside a running loop."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop | None = None):
        self.session = session
        self.loop = loop or asyncio.get_running_loop()
        self._publishers: dict[tuple[str, bool], zenoh.Publisher] = {}
        self._batched: dict[str, zenoh.Publisher] = {}
        self._subscribers: list[zenoh.Subscriber] = []
        self.queue_overflows = 0

    @classmethod
    def open(cls, cfg: BusConfig) -> AsyncBus:
        return cls(open_session(cfg))

    def publisher(self, key: str, reliable: bool = False) -> zenoh.Publisher:
        """The cached publisher of ``key`` for one quality of service (module docstring)."""
        pub = self._publishers.get((key, reliable))
        if pub is None:
            if reliable:
                pub = self.session.declare_publisher(
                    key,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    priority=zenoh.Priority.INTERACTIVE_HIGH,
                    reliability=zenoh.Reliability.RELIABLE,
                    express=True,
                )
            else:
                pub = self.session.declare_publisher(
                    key,
                    congestion_control=zenoh.CongestionControl.DROP,
                    priority=zenoh.Priority.DATA,
                    express=True,
                )
            self._publishers[(key, reliable)] = pub
        return pub

    def stream_sender(
        self, key: str, *, reliable: bool = False, express: bool = False
    ) -> Callable[[bytes], None]:
        """The put of a high-rate stream (poses, setpoints) on ``key``, for the one thread that
        sends it: ``reliable`` as :meth:`publish` (express); otherwise DROP at DATA priority,
        batched by Zenoh's transmission thread unless ``express`` (each put written at once by
        the caller: lower latency, ~2x the CPU at 3600 puts a second)."""
        if reliable or express:
            return self.publisher(key, reliable).put
        pub = self._batched.get(key)
        if pub is None:
            pub = self._batched[key] = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA,
                express=False,
            )
        return pub.put

    def publish(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        """Put ``payload`` on ``key``: DROP (never blocks) or, ``reliable``, BLOCK (never drops)."""
        self.publisher(key, reliable).put(payload)

    def subscribe_callback(self, key_expr: str, fn: Callable[[str, bytes], None]) -> None:
        """Call ``fn(key, payload)`` on the asyncio loop for every sample."""
        loop = self.loop

        def on_sample(sample: zenoh.Sample) -> None:
            with contextlib.suppress(RuntimeError):  # loop closed while zenoh still delivers
                loop.call_soon_threadsafe(fn, str(sample.key_expr), sample.payload.to_bytes())

        self._subscribers.append(self.session.declare_subscriber(key_expr, on_sample))

    def subscribe_thread(self, key_expr: str, fn: Callable[[str, bytes], None]) -> None:
        """Call ``fn(key, payload)`` on Zenoh's own thread (not the loop: for a path that must
        not wait for it; bridge to the loop yourself)."""

        def on_sample(sample: zenoh.Sample) -> None:
            fn(str(sample.key_expr), sample.payload.to_bytes())

        self._subscribers.append(self.session.declare_subscriber(key_expr, on_sample))

    def subscribe(self, key_expr: str, maxsize: int = 1024) -> asyncio.Queue[tuple[str, bytes]]:
        """Samples as ``(key, payload)`` in a bounded queue; on overflow the oldest is dropped."""
        q: asyncio.Queue[tuple[str, bytes]] = asyncio.Queue(maxsize)

        def put(key: str, payload: bytes) -> None:
            if q.full():
                q.get_nowait()
                self.queue_overflows += 1
            q.put_nowait((key, payload))

        self.subscribe_callback(key_expr, put)
        return q

    def close(self) -> None:
        for s in self._subscribers:
            s.undeclare()
        for p in [*self._publishers.values(), *self._batched.values()]:
            with contextlib.suppress(zenoh.ZError):
                p.undeclare()
        self._subscribers.clear()
        self._publishers.clear()
        self._batched.clear()
        self.session.close()
