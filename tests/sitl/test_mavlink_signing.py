"""MAVLink 2 signing keys and checks (groundstation.secure.signing), and the SITL codec's use."""

from __future__ import annotations

import os
import random
import stat

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from groundstation.secure import signing as sg
from groundstation.sitl.codec import Decoder, Encoder

M = mavlink
T0 = sg.timestamp_now(1.75e9)


def _key(seed: int) -> bytes:
    return random.Random(seed).randbytes(32)


def _sender(key: bytes, sysid: int = 255, compid: int = 190, link_id: int = 0, ts: int = T0):
    mav = M.MAVLink(None, sysid, compid)
    sg.setup_signing(mav, key, link_id, timestamp=ts)
    return mav


def _frame(mav, msg=None) -> bytes:
    msg = msg or M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


# --- key files ------------------------------------------------------------------------------------


def test_generate_keys_writes_one_private_random_key_per_vehicle(tmp_path) -> None:
    d = tmp_path / "keys"
    paths = sg.generate_keys(d, [3, 1, 2])
    assert sorted(paths) == [1, 2, 3]
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    keys = set()
    for i, p in paths.items():
        assert p == sg.key_path(d, i) and p.name == f"mavlink-{i}.key"
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
        assert len(p.read_bytes()) == 32
        keys.add(sg.load_key(p))
    assert len(keys) == 3
    assert not [f for f in os.listdir(d) if f.endswith(".tmp")]
    with pytest.raises(sg.SigningKeyError, match="exist"):
        sg.generate_keys(d, [2])
    old = sg.load_key(paths[2])
    sg.generate_keys(d, [2], overwrite=True)  # rotation
    assert sg.load_key(paths[2]) != old
    assert sg.load_keys(d, [1, 3]) == {1: sg.load_key(paths[1]), 3: sg.load_key(paths[3])}
    for bad in (0, 256, True):
        with pytest.raises(sg.SigningKeyError, match="system id"):
            sg.key_path(d, bad)
    # the same key into a companion's own directory
    role = tmp_path / "companion-2" / "mavlink-2.key"
    sg.write_key(role, sg.load_key(paths[2]))
    assert sg.load_key(role) == sg.load_key(paths[2])
    assert stat.S_IMODE(role.parent.stat().st_mode) == 0o700
    with pytest.raises(sg.SigningKeyError, match="exists"):
        sg.write_key(role, _key(3))
    with pytest.raises(sg.SigningKeyError, match="32 bytes"):
        sg.write_key(tmp_path / "x.key", bytes(32))


def _write(path, data: bytes, mode: int = 0o600):
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def test_load_key_says_what_is_wrong(tmp_path) -> None:
    with pytest.raises(sg.SigningKeyError, match=r"no MAVLink signing key at .*secure init"):
        sg.load_key(tmp_path / "missing.key")
    with pytest.raises(sg.SigningKeyError, match=r"holds 31 bytes; .* is 32 bytes"):
        sg.load_key(_write(tmp_path / "short.key", bytes(range(1, 32))))
    with pytest.raises(sg.SigningKeyError, match="holds 33 bytes"):
        sg.load_key(_write(tmp_path / "long.key", bytes(range(1, 34))))
    with pytest.raises(sg.SigningKeyError, match="all zero"):
        sg.load_key(_write(tmp_path / "zero.key", bytes(32)))
    with pytest.raises(sg.SigningKeyError, match=r"accessible by others \(mode 0644\).*chmod 600"):
        sg.load_key(_write(tmp_path / "open.key", _key(1), 0o644))
    with pytest.raises(sg.SigningKeyError, match="not a key file"):
        sg.load_key(tmp_path)
    key = _key(2)
    assert sg.load_key(_write(tmp_path / "hex.key", key.hex().encode() + b"\n")) == key
    assert sg.load_key(_write(tmp_path / "raw.key", key)) == key


# --- checks ---------------------------------------------------------------------------------------


def test_frames_signed_by_pymavlink_are_accepted_in_order_and_replays_refused() -> None:
    key = _key(3)
    clock = [T0]
    v = sg.Verifier(key, timestamp=T0, clock=lambda: clock[0])
    gcs = _sender(key)
    frames = [_frame(gcs) for _ in range(5)]
    assert all(f[2] & 1 and len(f) > 13 and sg.signature_ok(key, f) for f in frames)
    assert [v.check(f) for f in frames] == [None] * 5
    assert v.check(frames[2]) == "replay" and v.check(frames[4]) == "replay"
    assert v.stats.ok == 5 and v.stats.replay == 2 and v.stats.refused == 2
    assert v.timestamp == T0 + 4  # ours follows the newest accepted
    assert v.stamp() == T0 + 5  # what we send comes after it
    clock[0] = T0 + 10**6
    assert v.stamp() == T0 + 10**6  # and not behind the clock


def test_forgeries_change_nothing_and_a_new_stream_must_be_recent() -> None:
    key, wrong = _key(4), _key(5)
    v = sg.Verifier(key, timestamp=T0)
    # a forged frame with a far-future timestamp (pymavlink's own check would record it first)
    forged = _frame(_sender(wrong, ts=T0 + 10**12))
    assert v.check(forged) == "bad_signature"
    assert v.streams == {} and v.timestamp == T0
    assert v.check(_frame(_sender(key))) is None  # the real sender is not locked out
    # a new stream (another component) 61 s behind us is too old; 59 s is not
    assert v.check(_frame(_sender(key, compid=191, ts=T0 - 61 * 100_000))) == "old_timestamp"
    assert v.check(_frame(_sender(key, compid=191, ts=T0 - 59 * 100_000))) is None
    # the stream key is (sysid, compid, link id): another link id is another stream
    assert v.check(_frame(_sender(key, link_id=7, ts=T0 + 1))) is None
    assert set(v.streams) == {(255, 190, 0), (255, 191, 0), (255, 190, 7)}
    unsigned = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(M.MAVLink(None, 255, 190))
    assert v.check(unsigned) == "unsigned"
    v1 = M.MAVLink(None, 255, 190)
    assert v.check(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(v1, force_mavlink1=True)) == (
        "unsigned"
    )
    assert v.stats.as_dict() == {
        "ok": 3,
        "accepted_unsigned": 0,
        "unsigned": 2,
        "bad_signature": 1,
        "replay": 0,
        "old_timestamp": 1,
        "too_many_streams": 0,
    }


def test_at_most_sixteen_streams() -> None:
    key = _key(6)
    v = sg.Verifier(key, timestamp=T0)
    for sysid in range(1, 17):
        assert v.check(_frame(_sender(key, sysid=sysid))) is None
    assert v.check(_frame(_sender(key, sysid=17))) == "too_many_streams"
    assert v.check(_frame(_sender(key, sysid=16, ts=T0 + 1))) is None  # known streams go on


def test_radio_status_and_radio_pass_unsigned_or_badly_signed_as_in_ardupilot() -> None:
    key = _key(7)
    v = sg.Verifier(key, timestamp=T0)
    radio = M.MAVLink(None, 51, 68)  # a SiK radio's ids
    rs = M.MAVLink_radio_status_message(200, 190, 90, 80, 70, 0, 0)
    assert v.check(rs.pack(radio)) is None
    assert v.check(M.MAVLink_radio_message(200, 190, 90, 80, 70, 0, 0).pack(radio)) is None
    assert v.check(_frame(_sender(_key(8)), rs)) is None  # wrong key: on the list all the same
    assert v.check(_frame(_sender(_key(8)))) == "bad_signature"
    assert v.stats.accepted_unsigned == 3 and v.stats.ok == 0


def test_any_flipped_bit_of_a_signed_frame_is_refused() -> None:
    key = _key(9)
    rng = random.Random(10)
    gcs = _sender(key)
    msg = M.MAVLink_command_long_message(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)
    for _ in range(300):
        v = sg.Verifier(key, timestamp=T0)
        good = bytearray(_frame(gcs, msg))
        bad = bytearray(good)
        i = rng.randrange(3, len(bad))  # after the magic, length and signed flag
        bad[i] ^= 1 << rng.randrange(8)
        assert v.check(bytes(bad)) is not None, i
        assert v.check(bytes(good)) is None  # the forgery left the stream alone


def test_sitl_codec_signs_with_the_vehicles_timestamp_and_filters_input() -> None:
    key = _key(11)
    v = sg.Verifier(key, timestamp=T0, clock=lambda: T0)
    gcs_link, companion_link = Encoder(1, signing=v, link_id=0), Encoder(1, signing=v, link_id=1)
    hb = M.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3)
    frames = [gcs_link.encode(hb), companion_link.encode(hb), gcs_link.encode(hb)]
    stamps = [int.from_bytes(f[-12:-6], "little") for f in frames]
    assert [f[-13] for f in frames] == [0, 1, 0]
    assert stamps == [T0 + 1, T0 + 2, T0 + 3]  # one timestamp per vehicle, shared by its links
    assert all(sg.signature_ok(key, f) for f in frames)
    # what the vehicle's decoder lets through
    dec = Decoder(sg.Verifier(key, timestamp=T0))
    ok = _frame(_sender(key))
    assert len(dec.feed(ok)) == 1 and dec.authentic == 1
    assert dec.feed(ok) == [] and dec.authentic == 0  # replayed
    assert dec.feed(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(M.MAVLink(None, 9))) == []
    radio = M.MAVLink_radio_status_message(200, 190, 90, 80, 70, 0, 0).pack(M.MAVLink(None, 51))
    assert len(dec.feed(radio)) == 1 and dec.authentic == 0  # accepted, but it proves nobody
    assert dec.stats.frames == 4 and dec.stats.unauthenticated == 2
    # without a verifier nothing is signed or checked (as before)
    plain = Encoder(1).encode(hb)
    assert not plain[2] & 1 and len(Decoder().feed(ok)) == 1


def test_setup_signing_message_carries_the_key() -> None:
    key = _key(12)
    msg = sg.setup_signing_message(1, 1, key, timestamp=T0)
    back = M.MAVLink(None).parse_buffer(msg.pack(M.MAVLink(None, 255, 190)))[0]
    assert bytes(back.secret_key) == key and back.initial_timestamp == T0
    with pytest.raises(sg.SigningKeyError):
        sg.setup_signing(M.MAVLink(None), key[:31])
