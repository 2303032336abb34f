"""Issue 13's MAVLink attacks over real UDP, by a process that can only send to the SITL's ports.

(a) PARAM_SET of the failsafes and the arming checks, (b) GUIDED, arm and take off, (c) a forced
disarm in flight (COMMAND_LONG ARM_DISARM, param2 21196), each from an unsigned sender, a sender
signing with the wrong key and one replaying a legitimate signed frame. With a signing key set on
the vehicle (as ``groundstation sitl --signing-keys DIR``) none of them changes anything and each
is counted by its reason; without a key the SITL stays as open as ArduPilot without one.

(d) Starvation: eight 1-byte senders at 200 Hz each must not evict the ground station from the
link's peer table (with the old table, evicting the oldest address, it got 4 frames in 5 s
instead of 255).
"""

from __future__ import annotations

import random
import socket
import threading
import time

import pytest

from groundstation.secure.signing import setup_signing
from groundstation.sitl import runner as runner_mod
from groundstation.sitl.params import REAL32
from tests.sitl.conftest import M, fly_to

GUIDED = 4
GUARDED = ("FS_GCS_ENABLE", "FS_EKF_ACTION", "ARMING_CHECK")


def _key(seed: int) -> bytes:
    return random.Random(seed).randbytes(32)


KEY = _key(13)
WRONG = _key(14)


def _signed_sitl(sitl_factory, key: bytes = KEY):
    s = sitl_factory()
    s.call(lambda: s.runner.set_signing({s.sim.fcs[0].sysid: key}))
    return s


def _signed_client(client_factory, port: int, key: bytes = KEY, link_id: int = 0):
    """A ground station signing with ``key`` (its first heartbeat signed too)."""
    c = client_factory(port)
    setup_signing(c.enc.mav, key, link_id)
    c.heartbeat()
    return c


def _attacker(client_factory, port: int, kind: str, key: bytes = WRONG):
    """An unsigned or wrongly keyed sender speaking as the ground station (system 255)."""
    c = client_factory(port)
    if kind == "wrong-key":
        setup_signing(c.enc.mav, key, 0)
    return c


def _params(s) -> dict[str, float]:
    fc = s.sim.fcs[0]
    return s.call(lambda: {n: float(fc.params[n]) for n in GUARDED})  # type: ignore[return-value]


def _param_attack(c) -> None:
    for name in GUARDED:
        c.send(M.MAVLink_param_set_message(1, 1, name.encode(), 0.0, REAL32))


def _takeoff_attack(c) -> None:
    c.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, GUIDED, 0, 0, 0, 0, 0))
    c.pump(0.05)
    c.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, *[0] * 5))
    c.pump(0.05)
    c.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *[0] * 6, 2.0))


def _disarm_attack(c) -> None:
    c.send(
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, *[0] * 5)
    )


def _signing_stats(s):
    return s.call(lambda: s.runner.signing[0].stats)


@pytest.mark.parametrize("kind", ["unsigned", "wrong-key"])
def test_param_set_and_takeoff_from_an_unauthorised_sender_change_nothing(
    sitl_factory, client_factory, kind: str
) -> None:
    s = _signed_sitl(sitl_factory)
    before = _params(s)
    assert all(v != 0 for v in before.values()), before
    bad = _attacker(client_factory, s.port(0), kind)
    bad_companion = _attacker(client_factory, s.port(0, 1), kind)  # the companion's port too
    bad.pump(0.3)  # external navigation converges: the take-off would succeed if accepted
    for c in (bad, bad_companion):
        _param_attack(c)
        _takeoff_attack(c)
    bad.pump(1.0)
    fc = s.sim.fcs[0]
    assert _params(s) == before
    assert s.call(lambda: (fc.armed, fc.mode)) == (False, 0)
    assert s.sim.model.pos()[0, 2] < 0.1
    st = _signing_stats(s)
    reason = "unsigned" if kind == "unsigned" else "bad_signature"
    # 3 PARAM_SET + 3 COMMAND_LONG + heartbeats per sender, all refused (UDP on loopback: kept)
    assert getattr(st, reason) >= 2 * (3 + 3 + 1), st
    assert st.ok == 0, st
    # nothing was sent to them: only correctly signed peers are answered
    assert not any(m.get_type() == "PARAM_VALUE" for m in bad.inbox)
    assert not any(m.get_type() in ("COMMAND_ACK", "HEARTBEAT") for m in bad.inbox)


@pytest.mark.parametrize("kind", ["unsigned", "wrong-key"])
def test_forced_disarm_in_flight_from_an_unauthorised_sender_changes_nothing(
    sitl_factory, client_factory, kind: str
) -> None:
    s = _signed_sitl(sitl_factory)
    gcs = _signed_client(client_factory, s.port())
    fly_to(gcs, 1.0)  # the signed ground station flies it
    bad = _attacker(client_factory, s.port(), kind)
    for _ in range(3):
        _disarm_attack(bad)
        bad.pump(0.1)
    gcs.pump(0.5)
    fc = s.sim.fcs[0]
    assert s.call(lambda: (fc.armed, fc.mode)) == (True, GUIDED)
    assert abs(s.sim.model.pos()[0, 2] - 1.06) < 0.15
    # the signed ground station is still answered and still in command
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 9).result == M.MAV_RESULT_ACCEPTED  # LAND


def test_replayed_signed_frames_are_refused(sitl_factory, client_factory) -> None:
    """A legitimate signed PARAM_SET captured and sent again (same or another port) is refused
    as a replay: timestamps are monotonic per (sysid, compid, link id), shared by the links."""
    s = _signed_sitl(sitl_factory)
    gcs = _signed_client(client_factory, s.port())
    frames = []
    for value in (0.0, 1.0):  # the capture sets ARMING_CHECK 0; the operator sets it back
        frame = gcs.enc.encode(M.MAVLink_param_set_message(1, 1, b"ARMING_CHECK", value, REAL32))
        frames.append(frame)
        gcs.send_raw(frame)
        assert gcs.wait("PARAM_VALUE", 2, lambda m: m.param_id == "ARMING_CHECK").param_value == (
            value
        )
    replayer = client_factory(s.port(0, 1))
    replayer.send_raw(frames[0])  # on the companion's port
    gcs.send_raw(frames[0])  # and on the ground station's own port
    gcs.pump(0.5)
    assert _params(s)["ARMING_CHECK"] == 1.0
    assert _signing_stats(s).replay >= 2


def test_radio_status_is_accepted_unsigned_as_by_ardupilot(sitl_factory, client_factory) -> None:
    s = _signed_sitl(sitl_factory)
    radio = client_factory(s.port())
    radio.send(M.MAVLink_radio_status_message(200, 190, 90, 80, 70, 0, 0))
    radio.pump(0.3)
    st = _signing_stats(s)
    assert st.accepted_unsigned >= 1 and st.unsigned >= 1  # the radio's frame; its heartbeat


def test_without_a_key_the_sitl_is_as_open_as_ardupilot_without_one(
    sitl_factory, client_factory
) -> None:
    """Default behaviour unchanged: any MAVLink sender is obeyed (the attacks above succeed)."""
    s = sitl_factory()
    c = client_factory(s.port())
    _param_attack(c)
    c.pump(0.5)
    assert _params(s) == dict.fromkeys(GUARDED, 0.0)


# --- (d) starvation -------------------------------------------------------------------------------


def _flood(port: int, senders: int, hz: float, stop: threading.Event) -> int:
    """``senders`` sockets sending one random byte each at ``hz``; the datagrams sent."""
    rng = random.Random(7)
    socks = []
    for _ in range(senders):
        sk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sk.bind(("127.0.0.1", 0))
        socks.append(sk)
    n = 0
    t0 = time.monotonic()
    try:
        while not stop.is_set():
            for sk in socks:
                sk.sendto(bytes([rng.randrange(256)]), ("127.0.0.1", port))
                n += 1
            k = n // senders
            time.sleep(max(0.0, t0 + k / hz - time.monotonic()))
    finally:
        for sk in socks:
            sk.close()
    return n


def _frames_in(c, seconds: float) -> int:
    c.inbox.clear()
    c.pump(seconds)
    return len(c.inbox)


@pytest.mark.parametrize("signed", [False, True])
def test_garbage_senders_do_not_evict_the_ground_station(
    sitl_factory, client_factory, signed: bool
) -> None:
    s = _signed_sitl(sitl_factory) if signed else sitl_factory()
    gcs = _signed_client(client_factory, s.port()) if signed else client_factory(s.port())
    gcs.pump(0.5)
    calm = _frames_in(gcs, 1.0)
    assert calm > 30, calm  # the link's default streams
    stop = threading.Event()
    box: list[int] = []
    flood = threading.Thread(target=lambda: box.append(_flood(s.port(), 8, 200.0, stop)))
    flood.start()
    try:
        time.sleep(0.3)
        flooded = _frames_in(gcs, 2.0)
    finally:
        stop.set()
        flood.join()
    assert flooded > 0.8 * 2 * calm, (calm, flooded)
    ep = s.runner.endpoints[0][0]
    refused = s.call(lambda: dict(ep.peers_refused))
    assert refused.get("invalid", 0) > 0.5 * box[0], (refused, box)
    assert s.call(lambda: len(ep.peers)) == 1


def test_a_full_table_admits_a_newcomer_only_in_the_slot_of_a_long_silent_peer(
    sitl_factory, client_factory, monkeypatch
) -> None:
    monkeypatch.setattr(runner_mod, "PEER_SILENT", 0.6)
    s = sitl_factory()
    ep = s.runner.endpoints[0][0]
    peers = [client_factory(s.port()) for _ in range(runner_mod.MAX_PEERS)]  # each heartbeats
    late = client_factory(s.port())
    late.send_raw(b"\x00")
    time.sleep(0.2)
    assert s.call(lambda: (len(ep.peers), dict(ep.peers_refused))) == (8, {"full": 1, "invalid": 1})
    addr = ("127.0.0.1", late.sock.getsockname()[1])
    assert s.call(lambda: addr in ep.peers) is False
    for _ in range(5):  # all but the first keep talking
        for c in peers[1:]:
            c.heartbeat()
        time.sleep(0.15)
    late.heartbeat()
    time.sleep(0.1)
    first = ("127.0.0.1", peers[0].sock.getsockname()[1])
    assert s.call(lambda: (addr in ep.peers, first in ep.peers, len(ep.peers))) == (True, False, 8)
    assert late.wait("HEARTBEAT", 2).get_srcSystem() == 1  # and it is answered now
