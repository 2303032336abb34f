"""Issue 13's bus attacks, each on real Zenoh sessions over loopback: the same attack is run on
the open stack (where it must work: the control that shows the test can fail) and on the secure
stack from ``groundstation secure init`` (where it must not), with TLS and with usrpwd.

Every negative check waits for a positive control first (a message the same sessions are allowed
to exchange has arrived, so links and routes are up), then :data:`SETTLE` more for anything
forged still in flight."""

from __future__ import annotations

import time

import pytest
import zenoh

from groundstation.bus import api
from groundstation.bus import keys as k
from groundstation.bus.session import BusConfig, loopback
from groundstation.secure import pki
from tests.e2e.conftest import free_tcp_port
from tests.secure.conftest import SETTLE, TEAM, Probe, Stack, until

pytestmark = pytest.mark.timeout(120)  # a hang fails; a busy machine does not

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


@pytest.mark.parametrize(("kind", "auth"), [("open", "tls"), *(("secure", a) for a in AUTHS)])
def test_companion_2_cannot_subscribe_to_drone_1(make_stack, kind, auth) -> None:
    """Companion 2's identity subscribes to drone 1's keys, to a team wildcard and to all of
    ``gs/**``: it gets its own setpoints, and on the secure stack nothing of drone 1's."""
    stack = make_stack(kind, auth)
    station, _, probe = _station_and_companion(stack)
    spy = stack.open_attacker("companion-2", "client")
    own = _key(2, k.Kind.SETPOINT)
    stolen = Probe(
        spy,
        [own, *(_key(1, kd) for kd in TO_DRONE), k.team_wildcard(TEAM, k.Kind.SETPOINT), "gs/**"],
    )
    assert until(lambda: stolen.has(own), lambda: station.put(own, b"own"))
    _legit_delivery(station, probe)  # drone 1's keys are flowing to companion 1
    time.sleep(SETTLE)
    theirs = {key for key in stolen.got if key != own}
    if stack.secure:
        assert theirs == set()
    else:
        assert theirs == {_key(1, kd) for kd in TO_DRONE}


@pytest.mark.parametrize(("kind", "auth"), [("open", "tls"), *(("secure", a) for a in AUTHS)])
def test_companion_2_cannot_forge_drone_1_to_the_station(make_stack, kind, auth) -> None:
    """Companion 2's identity puts drone 1's telemetry and ack, and a lockstep clock tick: the
    station's subscribers get its own telemetry and, on the secure stack, none of the others."""
    stack = make_stack(kind, auth)
    station = stack.open("station")
    forged = [_key(1, k.Kind.TELEMETRY), _key(1, k.Kind.ACK), k.sim_clock_key(TEAM)]
    at_station = Probe(
        station,
        [
            k.team_wildcard(TEAM, k.Kind.TELEMETRY),
            k.team_wildcard(TEAM, k.Kind.ACK),
            k.sim_clock_key(TEAM),
        ],
    )
    attacker = stack.open_attacker("companion-2", "client")
    own = _key(2, k.Kind.TELEMETRY)
    assert until(lambda: at_station.has(own), lambda: attacker.put(own, b"own"))
    _forge(attacker, forged)
    time.sleep(SETTLE)
    got = {key for key in at_station.got if key != own}
    assert got == (set() if stack.secure else set(forged))


# --- no identity at all ----------------------------------------------------------------------


def _unauthenticated(stack: Stack, how: str, mode: str) -> BusConfig:
    """A session config that tries to join ``stack``'s station without valid credentials."""
    lay = stack.layout
    if how == "plain-tcp" or lay is None:
        return BusConfig(connect=[loopback(stack.port)], mode=mode)
    extra: dict[str, str] = {}
    if how == "tls-without-certificate":
        extra = {"transport/link/tls/root_ca_certificate": str(lay.ca_cert)}
    elif how == "certificate-of-another-ca":
        # the right common name, and a CA of the same name, but not the station's CA
        rogue_ca = pki.make_ca(f"{TEAM} bus CA")
        d = lay.directory.parent / "rogue"
        pki.save(pki.issue(rogue_ca, "companion-1"), d / "cert.pem", d / "key.pem")
        extra = {
            "transport/link/tls/root_ca_certificate": str(lay.ca_cert),
            "transport/link/tls/connect_certificate": str(d / "cert.pem"),
            "transport/link/tls/connect_private_key": str(d / "key.pem"),
        }
    elif how == "wrong-password":
        extra = {
            "transport/auth/usrpwd/user": "companion-1",
            "transport/auth/usrpwd/password": "not-the-password",
        }
    elif how != "no-password":
        raise ValueError(how)
    return BusConfig(connect=[lay.endpoint], mode=mode, extra=extra)


UNAUTHENTICATED = [
    ("open", "tls", "plain-tcp"),
    ("secure", "tls", "plain-tcp"),
    ("secure", "tls", "tls-without-certificate"),
    ("secure", "tls", "certificate-of-another-ca"),
    ("secure", "usrpwd", "no-password"),
    ("secure", "usrpwd", "wrong-password"),
]


@pytest.mark.parametrize(("kind", "auth", "how"), UNAUTHENTICATED)
def test_an_unauthenticated_client_cannot_connect(make_stack, kind, auth, how) -> None:
    """No credentials, or credentials the station does not accept: opening a ``client``
    session (which needs its router or peer now) fails on the secure stack."""
    stack = make_stack(kind, auth)
    stack.open("station")
    cfg = _unauthenticated(stack, how, "client")
    if stack.secure:
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            stack.open_config(cfg)
    else:
        stack.open_config(cfg)


@pytest.mark.parametrize(("kind", "auth", "how"), UNAUTHENTICATED)
def test_an_unauthenticated_peer_reaches_no_drone(make_stack, kind, auth, how) -> None:
    """The same as a ``peer`` that also listens on loopback (issue 13: the open hub gossips it to
    the companions, which connect to it): it never gets a link, and its commands, setpoints and
    poses never reach companion 1."""
    stack = make_stack(kind, auth)
    station, _, probe = _station_and_companion(stack)
    cfg = _unauthenticated(stack, how, "peer")
    cfg.listen = [loopback(free_tcp_port())]
    attacker = stack.open_config(cfg)
    _legit_delivery(station, probe)
    forged = [_key(1, kd) for kd in TO_DRONE]
    if stack.secure:
        _forge(attacker, forged)
        time.sleep(SETTLE)
        assert b"forged" not in probe.payloads()
        assert list(attacker.info.peers_zid()) == []
    else:
        assert until(lambda: b"forged" in probe.payloads(), lambda: _forge(attacker, forged, 1))


# --- operators -------------------------------------------------------------------------------


@pytest.mark.parametrize(("kind", "auth"), [("open", "tls"), *(("secure", a) for a in AUTHS)])
def test_a_console_can_query_the_api_but_not_command_a_drone(make_stack, kind, auth) -> None:
    """A console's identity gets the station's ``api/status`` reply and its status stream, and
    its own commands and setpoints to drone 1 never arrive (on the secure stack)."""
    stack = make_stack(kind, auth)
    station, _, probe = _station_and_companion(stack)
    station.declare_queryable(
        api.api_wildcard(TEAM), lambda q: q.reply(q.key_expr, b'{"v": 1, "ok": true}')
    )
    console = stack.open_attacker("console", "client")
    streams = Probe(console, [api.stream_key(TEAM, api.Stream.STATUS)])
    status = api.stream_key(TEAM, api.Stream.STATUS)
    assert until(lambda: streams.has(status), lambda: station.put(status, b"{}"))
    replies: list[bytes] = []

    def ask() -> None:
        for r in console.get(api.api_key(TEAM, api.Verb.STATUS), timeout=0.5):
            if r.ok is not None:
                replies.append(r.ok.payload.to_bytes())

    assert until(lambda: bool(replies), ask)
    assert replies[0] == b'{"v": 1, "ok": true}'
    _legit_delivery(station, probe)
    forged = [_key(1, k.Kind.COMMAND), _key(1, k.Kind.SETPOINT)]
    _forge(console, forged)
    time.sleep(SETTLE)
    if stack.secure:
        assert b"forged" not in probe.payloads()
    else:
        assert until(lambda: b"forged" in probe.payloads(), lambda: _forge(console, forged, 1))


@pytest.mark.parametrize("auth", AUTHS)
def test_a_console_reaches_nothing_but_the_station(make_stack, auth) -> None:
    """On the secure stack a console sees no drone key and no simulator key, however it asks."""
    stack = make_stack("secure", auth)
    station, _, probe = _station_and_companion(stack)
    console = stack.open_attacker("console", "client")
    status = api.stream_key(TEAM, api.Stream.STATUS)
    spy = Probe(console, [status, "gs/**", f"gs/{TEAM}/drone/**", f"gs/{TEAM}/sim/**"])
    assert until(lambda: spy.has(status), lambda: station.put(status, b"{}"))
    _legit_delivery(station, probe)
    for key in (k.sim_ack_key(TEAM), k.payload_pose_key(TEAM)):
        station.put(key, b"station")
    time.sleep(SETTLE)
    assert set(spy.got) == {status}


# --- the simulator ---------------------------------------------------------------------------


@pytest.mark.parametrize("auth", AUTHS)
def test_the_sitl_has_its_clock_and_acks_and_cannot_move_a_drone(make_stack, auth) -> None:
    """The SITL's clock reaches the station and the station's ack reaches the SITL; the SITL's
    pose, setpoint and command for drone 1 and a forged ack do not arrive."""
    stack = make_stack("secure", auth)
    station, _, probe = _station_and_companion(stack)
    sitl = stack.open("sitl")
    clock, ack = k.sim_clock_key(TEAM), k.sim_ack_key(TEAM)
    at_station = Probe(station, [clock, ack, k.payload_pose_key(TEAM)])
    at_sitl = Probe(sitl, [ack])
    assert until(lambda: at_station.has(clock), lambda: sitl.put(clock, b"tick"))
    payload = k.payload_pose_key(TEAM)
    assert until(lambda: at_station.has(payload), lambda: sitl.put(payload, b"payload"))
    assert until(lambda: at_sitl.has(ack), lambda: station.put(ack, b"ack"))
    _legit_delivery(station, probe)
    _forge(sitl, [_key(1, kd) for kd in TO_DRONE] + [ack])
    time.sleep(SETTLE)
    assert b"forged" not in probe.payloads()
    assert b"forged" not in at_station.got.get(ack, [])
