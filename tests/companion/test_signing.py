"""MAVLink 2 signing on the companion's flight-controller link (``--signing-key``).

The fast SET_ATTITUDE_TARGET packer signs byte for byte as pymavlink; the companion signs every
frame it sends and uses only correctly signed frames from its flight controller; and a signed
companion flies a signed SITL over real UDP and Zenoh, while a wrongly keyed one gets nothing.
"""

from __future__ import annotations

import asyncio
import random
import socket
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from groundstation.bus import codec as c
from groundstation.bus import keys as k
from groundstation.bus.session import AsyncBus, hub_config, member_config
from groundstation.companion._mavfast import decode_hot, fields_of, pack_set_attitude_target
from groundstation.companion.process import SIGNING_LINK_ID, Companion, CompanionConfig
from groundstation.secure.signing import Verifier, setup_signing, signature_ok, timestamp_now
from groundstation.sitl.build import build_sim
from tests.sitl.conftest import SitlThread, free_base_port

M = mavlink
KEY = random.Random(21).randbytes(32)
WRONG = random.Random(22).randbytes(32)
T0 = timestamp_now(1.75e9)


def _fc(key: bytes | None, sysid: int = 1):
    mav = M.MAVLink(None, sysid, 1)
    if key is not None:
        setup_signing(mav, key, 1, timestamp=timestamp_now())
    return mav


def _packed(mav, msg) -> bytes:
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


def test_fast_packer_signs_byte_for_byte_as_pymavlink() -> None:
    rng = np.random.default_rng(23)
    fast, ref = M.MAVLink(None, 7, 191), M.MAVLink(None, 7, 191)
    for mav in (fast, ref):
        setup_signing(mav, KEY, 5, timestamp=T0)
    v = Verifier(KEY, timestamp=T0)
    for i in range(300):
        fast.seq = ref.seq = i % 256
        q = tuple(float(x) for x in rng.normal(size=4))
        thrust = 0.0 if i % 5 == 0 else float(rng.uniform())
        args = (i * 7, 7, 1, 0b111, q, (0.0, 0.0, 0.0), thrust)
        want = ref.set_attitude_target_encode(*args[:5], *args[5], args[6]).pack(ref)
        got = pack_set_attitude_target(fast, *args)
        assert got == want
        assert fast.signing.timestamp == ref.signing.timestamp == T0 + i + 1
        assert v.check(got) is None  # and the SITL's verifier takes it
    fast.signing.sign_outgoing = False
    assert not pack_set_attitude_target(fast, *args)[2] & 1  # type: ignore[index]


def test_hot_decoder_takes_signed_frames_only_when_asked() -> None:
    rng = np.random.default_rng(24)
    signed, plain = _fc(KEY, 3), _fc(None, 3)
    parser = M.MAVLink(None, 3, 191)
    for i in range(100):
        vals = [float(x) for x in rng.normal(size=6)]
        for mav in (signed, plain):
            data = _packed(mav, mav.local_position_ned_encode(i, *vals))
            ref = parser.parse_buffer(data)[0]
            is_signed = mav is signed
            got = decode_hot(data, signed=is_signed)
            assert got is not None and got[3] == fields_of(ref)
            assert decode_hot(data, signed=not is_signed) is None  # pymavlink decides
            bad = bytearray(data)
            bad[12] ^= 0x40
            assert decode_hot(bytes(bad), signed=is_signed) is None  # CRC


class Bench:
    """A signing companion whose flight-controller socket is ours; nothing in the background."""

    def __init__(self, key: bytes = KEY) -> None:
        self.comp = Companion(CompanionConfig(drone_id=1, team="t", signing_key=key))
        self.fc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.fc.bind(("127.0.0.1", 0))
        self.fc.settimeout(0.5)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect(self.fc.getsockname())
        self.comp._sock = sock

    def close(self) -> None:
        assert self.comp._sock is not None
        self.comp._sock.close()
        self.fc.close()

    def received(self) -> list[bytes]:
        out = []
        self.fc.setblocking(False)
        try:
            while True:
                out.append(self.fc.recv(65536))
        except BlockingIOError:
            pass
        self.fc.settimeout(0.5)
        return out


def test_the_companion_signs_all_it_sends_and_takes_only_signed_frames() -> None:
    b = Bench()
    try:
        comp = b.comp
        comp._heartbeat()
        comp._request_streams()
        comp._set_mode(4)
        sent = b.received()
        assert len(sent) == 1 + 5 + 1
        fc_side = Verifier(KEY)
        for data in sent:
            assert signature_ok(KEY, data) and data[-13] == SIGNING_LINK_ID
            assert fc_side.check(data) is None  # timestamps increase frame by frame
        # from the flight controller: unsigned, wrongly keyed, then correctly signed frames
        good, unsigned, wrong = _fc(KEY), _fc(None), _fc(WRONG)
        t = 0.0
        for mav in (unsigned, wrong):
            for msg in (
                mav.local_position_ned_encode(10, 0.1, 0.2, -1.0, 0, 0, 0),
                mav.attitude_encode(10, 0.0, 0.0, 0.3, 0, 0, 0),
                mav.heartbeat_encode(2, 3, 129, 4, 4),
            ):
                t += 0.001
                assert comp._on_fc_datagram(_packed(mav, msg), t) is False
        assert comp.state is None and comp.fc_last_rx is None and comp.counters.fc_rx == 0
        assert comp.counters.fc_unauthenticated == 6
        st = comp.signing_stats
        assert (st.unsigned, st.bad_signature, st.ok) == (3, 3, 0)
        pos = _packed(good, good.local_position_ned_encode(20, 0.1, 0.2, -1.0, 0, 0, 0))
        att = _packed(good, good.attitude_encode(20, 0.0, 0.0, 0.3, 0, 0, 0))
        assert comp._on_fc_datagram(pos, 1.0) is False
        assert comp._on_fc_datagram(att, 1.001) is True  # a complete input
        assert comp.state is not None and comp.state.time_boot_ms == 20
        assert comp._on_fc_datagram(pos, 1.002) is False  # replayed
        assert st.replay == 1 and st.ok == 2 and comp.counters.fc_rx == 2
        radio = _packed(unsigned, unsigned.radio_status_encode(200, 190, 90, 80, 70, 0, 0))
        comp._on_fc_datagram(radio, 1.003)
        assert st.accepted_unsigned == 1
    finally:
        b.close()


def test_frames_from_both_threads_leave_in_timestamp_order() -> None:
    """The real-time thread and the loop both send: a frame signed first but sent second would
    be a replay at the flight controller (1 in ~800 frames in a signed flight, before the frames
    were sent under the encoder lock)."""
    b = Bench()
    got: list[bytes] = []
    done = threading.Event()

    def drain() -> None:
        b.fc.settimeout(0.05)
        while True:
            try:
                got.append(b.fc.recv(65536))
            except TimeoutError:
                if done.is_set():
                    break

    def send(n: int) -> None:
        for _ in range(n):
            b.comp._heartbeat()

    b.fc.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    try:
        rx = threading.Thread(target=drain)
        rx.start()
        senders = [threading.Thread(target=send, args=(1000,)) for _ in range(2)]
        for t in senders:
            t.start()
        for t in senders:
            t.join()
        done.set()
        rx.join()
    finally:
        b.close()
    v = Verifier(KEY)
    # (UDP may drop some under load: a gap is no replay)
    assert [v.check(d) for d in got] == [None] * len(got) and len(got) > 500, v.stats


def test_without_a_key_nothing_is_signed_or_checked() -> None:
    b = Bench(key=None)  # type: ignore[arg-type]
    try:
        b.comp._heartbeat()
        (data,) = b.received()
        assert not data[2] & 1
        plain = _fc(None)
        pos = _packed(plain, plain.local_position_ned_encode(20, 0.1, 0.2, -1.0, 0, 0, 0))
        b.comp._on_fc_datagram(pos, 1.0)
        assert b.comp.counters.fc_rx == 1 and b.comp.signing_stats is None
    finally:
        b.close()


# --- over real UDP and Zenoh ----------------------------------------------------------------------


async def _until(pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        await asyncio.sleep(0.02)
    return pred()


async def _fly_signed(sitl: SitlThread, bus_port: int) -> dict:
    hub = AsyncBus.open(hub_config(bus_port))
    comps = [  # the wrongly keyed one on its own team: it must not answer our commands
        Companion(
            CompanionConfig(
                drone_id=1,
                fc_port=sitl.port(0, 1),
                team=team,
                bus=member_config(bus_port),
                signing_key=key,
            )
        )
        for key, team in ((KEY, "t"), (WRONG, "wrong"))
    ]
    good, bad = comps
    stop = asyncio.Event()
    tasks = [asyncio.create_task(cp.run(stop)) for cp in comps]
    acks: list[c.Ack] = []
    hub.subscribe_callback(k.ack_key("t", 1), lambda _, d: acks.append(c.decode(d)[1]))
    cmd, sp = c.Stamper(0), c.Stamper(0)
    fc = sitl.sim.fcs[0]
    out: dict = {}
    try:
        assert await _until(lambda: good.fc_link_up and good.state is not None, 5.0)
        # GUIDED needs a position: external navigation converges first (as tests/sitl's fly_to)
        assert await _until(lambda: sitl.call(lambda: fc.nav_healthy(sitl.sim.t)), 3.0)
        await asyncio.sleep(0.3)

        def command(code: c.CommandCode, p1: float = 0.0) -> None:
            hub.publish(k.command_key("t", 1), cmd.encode(c.Command(code, p1)), reliable=True)

        async def acked(code: c.CommandCode) -> int:
            assert await _until(lambda: any(a.code is code for a in acks), 3.0), code
            return next(a.result for a in acks if a.code is code)

        command(c.CommandCode.SET_MODE, 4.0)
        assert await acked(c.CommandCode.SET_MODE) == 0
        command(c.CommandCode.ARM)
        assert await acked(c.CommandCode.ARM) == 0
        command(c.CommandCode.START_CONTROL)
        assert await acked(c.CommandCode.START_CONTROL) == 0
        target = (0.0, 0.0, 0.6)
        for i in range(100):  # 2 s of setpoints: the companion's force loop lifts it
            hub.publish(k.setpoint_key("t", 1), sp.encode(c.Setpoint(target, t=i * 0.02)))
            await asyncio.sleep(0.02)
        out["z"] = float(sitl.sim.model.pos()[0, 2])
        out["attitude_driven"] = sitl.call(lambda: fc.attitude_driven(sitl.sim.t))
        out["sitl"] = sitl.call(lambda: sitl.runner.signing[0].stats.as_dict())
        out["peers"] = sitl.call(lambda: len(sitl.runner.endpoints[0][1].peers))
    finally:
        stop.set()
        await asyncio.wait_for(asyncio.gather(*tasks), 5.0)
        hub.close()
    # the companions have stopped: their counters hold still
    out["targets_sent"] = good.counters.targets_sent
    out["good"] = good.signing_stats.as_dict()
    out["fc_rx"] = good.counters.fc_rx
    out["bad"] = (bad.fc_link_up, bad.counters.fc_rx, bad.counters.targets_sent)
    return out


def test_a_signed_companion_flies_a_signed_sitl_and_a_wrongly_keyed_one_gets_nothing() -> None:
    sim = build_sim(drones=1, mocap_direct=True)
    sitl = SitlThread(sim).start()
    try:
        sitl.call(lambda: sitl.runner.set_signing({1: KEY}))
        out = asyncio.run(asyncio.wait_for(_fly_signed(sitl, free_base_port(1)), 30.0))
    finally:
        sitl.stop()
    assert out["attitude_driven"] and out["z"] > 0.3, out
    assert out["targets_sent"] > 300, out  # signed SET_ATTITUDE_TARGET at ~400 Hz, taken
    # every frame it took from the SITL was verified (the SITL streams ~300 frames/s to it)
    assert out["good"]["ok"] == out["fc_rx"] > 500 and out["good"]["bad_signature"] == 0, out
    assert out["bad"] == (False, 0, 0), out  # the wrong key: never answered
    sitl_stats = out["sitl"]
    assert sitl_stats["ok"] > 300 and sitl_stats["bad_signature"] > 0, sitl_stats
    assert sitl_stats["unsigned"] == 0 and sitl_stats["replay"] == 0, sitl_stats
    assert out["peers"] == 1  # only the signed companion is a peer of the companion link
