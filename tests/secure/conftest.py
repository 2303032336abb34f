"""Real Zenoh sessions over loopback in the roles of the bus, on the open stack or the secure one.

:class:`Stack` opens a role's session: on the **secure** stack from the role's ``zenoh.json5``
written by :func:`groundstation.secure.init` (mutual TLS or usrpwd, access control); on the
**open** stack as the processes run by default (``hub_config``/``member_config``: plain TCP, no
authentication, gossip on). An attacker is opened from a role's credentials (a stolen or
misused identity) or from none, in ``client`` mode (a hub routes a client's messages to its
other sessions) or as a listening ``peer`` (gossip would tell the hub's peers to connect to it).

:class:`Probe` records what a session's subscribers receive, so a test can wait for its positive
controls and then check that nothing forged arrived.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest
import zenoh

from groundstation import secure
from groundstation.bus.session import BusConfig, hub_config, loopback, member_config
from tests.e2e.conftest import free_tcp_port

TEAM = "sec"
DRONES = (1, 2)
SETTLE = 0.4
"""s to wait, after a positive control arrived, for anything forged still on its way (a hop
through the station takes well under 10 ms on loopback)."""


class Probe:
    """What one session's subscribers on ``key_exprs`` received: payloads per key."""

    def __init__(self, session: zenoh.Session, key_exprs: Sequence[str]) -> None:
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self.got: dict[str, list[bytes]] = defaultdict(list)
        self._subs = [session.declare_subscriber(k, self._on) for k in key_exprs]

    def _on(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.got[str(sample.key_expr)].append(sample.payload.to_bytes())
            self._cond.notify_all()

    def has(self, key: str, payload: bytes | None = None) -> bool:
        with self._lock:
            got = self.got.get(key, [])
            return bool(got) if payload is None else payload in got

    def payloads(self) -> set[bytes]:
        with self._lock:
            return {p for ps in self.got.values() for p in ps}

    def wait(self, pred: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``pred()`` (called with the probe's lock free) or ``timeout`` s."""
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                return False
            time.sleep(0.01)
        return True


def until(pred: Callable[[], bool], action: Callable[[], None], timeout: float = 4.0) -> bool:
    """Repeat ``action`` every 20 ms until ``pred()``; False after ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        action()
        time.sleep(0.02)
        if pred():
            return True
    return False


class Stack:
    """Sessions in the roles of one team's bus, closed by :meth:`close`."""

    def __init__(self, kind: str, auth: str, directory: Path) -> None:
        self.kind, self.auth = kind, auth
        self.port = free_tcp_port()
        self.sessions: list[zenoh.Session] = []
        self.layout: secure.Layout | None = None
        if kind == "secure":
            self.layout = secure.init(
                directory / "bus", team=TEAM, drones=DRONES, auth=auth, port=self.port
            )

    @property
    def secure(self) -> bool:
        return self.layout is not None

    def config(self, role: str, mode: str | None = None, listen: str | None = None) -> BusConfig:
        """``role``'s bus config; ``mode``/``listen`` override what the role would use."""
        if self.layout is not None:
            cfg = BusConfig.from_file(self.layout.config(role))
            if listen:
                cfg.listen = [listen]
                if self.auth == "tls":  # a TLS listener needs a certificate: the role's own
                    cfg.extra["transport/link/tls/listen_certificate"] = str(self.layout.cert(role))
                    cfg.extra["transport/link/tls/listen_private_key"] = str(self.layout.key(role))
        elif role == secure.STATION:
            cfg = hub_config(self.port)
        else:
            cfg = member_config(self.port)
            if listen:
                cfg.listen = [listen]
        if mode:
            cfg.extra["mode"] = mode
        return cfg

    def open(self, role: str, mode: str | None = None, listen: str | None = None) -> zenoh.Session:
        return self.open_config(self.config(role, mode, listen))

    def open_config(self, cfg: BusConfig) -> zenoh.Session:
        s = zenoh.open(cfg.to_zenoh())
        self.sessions.append(s)
        return s

    def open_attacker(self, role: str | None, how: str) -> zenoh.Session:
        """A session with ``role``'s credentials (None: none at all) that attacks ``how``:
        ``client`` (the hub routes for it) or ``listening-peer`` (gossip bait)."""
        if how == "client":
            mode, listen = "client", None
        elif how == "listening-peer":
            mode = "peer"
            listen = self._bait_endpoint(role)
        else:
            raise ValueError(how)
        if role is not None:
            return self.open(role, mode, listen)
        cfg = BusConfig(connect=[loopback(self.port)], mode=mode, listen=[listen] if listen else [])
        return self.open_config(cfg)

    def _bait_endpoint(self, role: str | None) -> str:
        port = free_tcp_port()
        tls = self.layout is not None and self.auth == "tls" and role is not None
        return f"tls/127.0.0.1:{port}" if tls else loopback(port)

    def close(self) -> None:
        for s in reversed(self.sessions):
            s.close()
        self.sessions.clear()


@pytest.fixture
def make_stack(tmp_path: Path) -> Iterator[Callable[..., Stack]]:
    """``make_stack("secure"|"open", auth)``: a :class:`Stack`, closed after the test."""
    made: list[Stack] = []

    def make(kind: str, auth: str = "tls") -> Stack:
        s = Stack(kind, auth, tmp_path / f"{kind}-{auth}-{len(made)}")
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()
