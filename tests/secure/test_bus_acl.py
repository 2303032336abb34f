"""Issue 13's bus attacks, each on real Zenoh sessions over loopback: the same attack is run on
the open stack (where it must work: the control that shows the test can fail) and on the secure
stack from ``groundstation secure init`` (where it must not), with TLS and with usrpwd.

Every negative check waits for a positive control first (a message the same sessions are allowed
to exchange has arrived, so links and routes are up), then :data:`SETTLE` more for anything
forged still in flight."""

from __future__ import annotations

import time

import pytest

from groundstation.bus import api
from groundstation.bus import keys as k
from tests.secure.conftest import SETTLE, TEAM, Probe, Stack, until

pytestmark = pytest.mark.timeout(30)

AUTHS = ["tls", "usrpwd"]
TO_DRONE = (k.Kind.COMMAND, k.Kind.SETPOINT, k.Kind.POSE)
FROM_DRONE = (k.Kind.TELEMETRY, k.Kind.OBSERVER, k.Kind.EVENT, k.Kind.ACK)


def _key(drone: int, kind: k.Kind) -> str:
    return k.drone_key(TEAM, drone, kind)


def _station_and_companion(stack: Stack):
    """The station (hub) and companion 1, with companion 1 receiving its three keys."""
    station = stack.open("station")
    c1 = stack.open("companion-1")
    probe = Probe(c1, [_key(1, kind) for kind in TO_DRONE])
    return station, c1, probe


def _legit_delivery(station, probe: Probe) -> None:
    """Positive control: the station's own puts on companion 1's keys arrive."""
    for kind in TO_DRONE:
        key = _key(1, kind)
        assert until(
            lambda key=key: probe.has(key, b"station"), lambda key=key: station.put(key, b"station")
        ), kind


def _forge(attacker, keys: list[str], n: int = 5) -> None:
    for _ in range(n):
        for key in keys:
            attacker.put(key, b"forged")
        time.sleep(0.01)


# --- what must work --------------------------------------------------------------------------


@pytest.mark.parametrize("auth", AUTHS)
def test_station_and_companion_exchange_on_the_secure_stack(make_stack, auth) -> None:
    """Each allowed flow arrives: station → companion 1 (pose, setpoint, command), companion 1 →
    station (telemetry, observer, event, ack), and a console's query of the station's API."""
    stack = make_stack("secure", auth)
    station, c1, probe = _station_and_companion(stack)
    at_station = Probe(station, [k.team_wildcard(TEAM, kind) for kind in FROM_DRONE])
    station.declare_queryable(
        api.api_wildcard(TEAM), lambda q: q.reply(q.key_expr, b'{"v": 1, "ok": true}')
    )
    _legit_delivery(station, probe)
    for kind in FROM_DRONE:
        key = _key(1, kind)
        assert until(lambda key=key: at_station.has(key), lambda key=key: c1.put(key, b"c1")), kind
    console = stack.open("console")
    replies = []
    until(
        lambda: bool(replies),
        lambda: replies.extend(
            r.ok.payload.to_bytes()
            for r in console.get(api.api_key(TEAM, api.Verb.STATUS), timeout=0.5)
            if r.ok is not None
        ),
    )
    assert replies == [b'{"v": 1, "ok": true}']


# --- a stolen companion identity -------------------------------------------------------------


@pytest.mark.parametrize("how", ["client", "listening-peer"])
@pytest.mark.parametrize(("kind", "auth"), [("open", "tls"), *(("secure", a) for a in AUTHS)])
def test_companion_2_cannot_command_move_or_spoof_drone_1(make_stack, kind, auth, how) -> None:
    """Companion 2's identity publishes drone 1's command, setpoint and pose: on the open stack
    companion 1 receives them (the hub routes a client's puts; gossip connects a listening peer
    to companion 1), on the secure one never."""
    stack = make_stack(kind, auth)
    station, _, probe = _station_and_companion(stack)
    attacker = stack.open_attacker("companion-2", how)
    forged = [_key(1, kd) for kd in TO_DRONE]
    # the attacker's own allowed put reaching the station: its link is up
    own = Probe(station, [_key(2, k.Kind.TELEMETRY)])
    assert until(
        lambda: own.has(_key(2, k.Kind.TELEMETRY)),
        lambda: attacker.put(_key(2, k.Kind.TELEMETRY), b"own"),
    )
    _legit_delivery(station, probe)
    _forge(attacker, forged)
    time.sleep(SETTLE)
    if stack.secure:
        assert b"forged" not in probe.payloads()
    else:
        until(lambda: b"forged" in probe.payloads(), lambda: _forge(attacker, forged, 1))
        assert b"forged" in probe.payloads()
