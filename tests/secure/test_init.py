"""``groundstation secure init|add|rotate|show``: the files, their modes, the certificates, the
configs Zenoh reads, refusing to overwrite, and what a rotation and a new drone do on a real bus."""

from __future__ import annotations

import json
import shutil
import stat
import time
from pathlib import Path

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from groundstation import secure
from groundstation.bus import keys as k
from groundstation.bus.session import BusConfig
from groundstation.cli import main
from tests.e2e.conftest import free_tcp_port
from tests.secure.conftest import SETTLE, Probe, until

pytestmark = pytest.mark.timeout(120)  # a hang fails; a busy machine does not


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def _cert(p: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(p.read_bytes())


def _json5(p: Path) -> dict:
    """Our configs: JSON with leading ``//`` comment lines."""
    lines = p.read_text().splitlines()
    return json.loads("\n".join(ln for ln in lines if not ln.startswith("//")))


def _cn(c: x509.Certificate) -> str:
    return c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def test_init_tls_writes_a_ca_certificates_keys_0600_and_configs(tmp_path, capsys) -> None:
    d = tmp_path / "bus"
    assert (
        main(["secure", "init", str(d), "--team", "t7", "--drones", "1,3", "--port", "7999"]) == 0
    )
    out = capsys.readouterr().out
    roles = ["station", "sitl", "companion-1", "companion-3", "console", "client"]
    for role in roles:
        assert f"  {role} " in out  # every role printed, with how to run it
    assert "--bus" in out and "keep it offline" in out
    assert _mode(d) == 0o700 and _mode(d / "ca") == 0o700
    assert _mode(d / "ca" / "ca.key") == 0o600
    ca = _cert(d / "ca" / "ca.crt")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for role in roles:
        rd = d / role
        assert _mode(rd) == 0o700 and _mode(rd / "key.pem") == 0o600
        assert (rd / "ca.crt").read_bytes() == (d / "ca" / "ca.crt").read_bytes()
        c = _cert(rd / "cert.pem")
        assert _cn(c) == role and c.issuer == ca.subject
        c.verify_directly_issued_by(ca)
        assert isinstance(c.public_key(), ec.EllipticCurvePublicKey)
        eku = c.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.CLIENT_AUTH in eku
        assert (ExtendedKeyUsageOID.SERVER_AUTH in eku) == (role == "station")
        cfg = _json5(rd / "zenoh.json5")
        zenoh.Config.from_file(str(rd / "zenoh.json5"))  # Zenoh reads it
        assert cfg["scouting"] == {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
        assert cfg["transport"]["shared_memory"] == {"enabled": False}
        assert cfg["access_control"]["enabled"] is True
        assert cfg["access_control"]["default_permission"] == "deny"
        tls = cfg["transport"]["link"]["tls"]
        assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
        assert tls["root_ca_certificate"] == str(rd / "ca.crt")
        if role == "station":
            assert cfg["listen"]["endpoints"] == ["tls/127.0.0.1:7999"]
            assert cfg["connect"]["endpoints"] == []
            assert tls["listen_private_key"] == str(rd / "key.pem")
        else:
            assert cfg["listen"]["endpoints"] == [] and cfg["connect"]["endpoints"] == [
                "tls/127.0.0.1:7999"
            ]
            assert tls["connect_certificate"] == str(rd / "cert.pem")
    san = _cert(d / "station" / "cert.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert [str(ip) for ip in san.value.get_values_for_type(x509.IPAddress)] == ["127.0.0.1"]
    manifest = json.loads((d / "secure.json").read_text())
    assert manifest["team"] == "t7" and manifest["drones"] == [1, 3]


def test_init_usrpwd_writes_passwords_and_the_dictionary_0600(tmp_path) -> None:
    lay = secure.init(tmp_path / "bus", drones=[2], auth="usrpwd", port=7998)
    assert not (tmp_path / "bus" / "ca").exists()
    assert _mode(lay.dictionary) == 0o600
    entries = dict(line.split(":", 1) for line in lay.dictionary.read_text().splitlines())
    assert set(entries) == {"sitl", "companion-2", "console", "client"}
    for role in entries:
        assert _mode(lay.password_file(role)) == 0o600 and _mode(lay.config(role)) == 0o600
        password = lay.password_file(role).read_text().strip()
        assert entries[role] == password and len(password) >= 40
        usrpwd = secure.role_config(lay, role)["transport"]["auth"]["usrpwd"]
        assert usrpwd == {"user": role, "password": password}
    station = secure.role_config(lay, "station")
    assert station["transport"]["auth"]["usrpwd"] == {"dictionary_file": str(lay.dictionary)}
    assert station["listen"]["endpoints"] == ["tcp/127.0.0.1:7998"]
    subjects = station["access_control"]["subjects"]
    assert {"id": "companion-2", "usernames": ["companion-2"]} in subjects


def test_init_refuses_an_existing_directory_unless_forced(tmp_path, capsys) -> None:
    d = tmp_path / "bus"
    assert main(["secure", "init", str(d)]) == 0
    key = (d / "station" / "key.pem").read_bytes()
    assert main(["secure", "init", str(d)]) == 2
    assert "exists: give --force" in capsys.readouterr().err
    assert (d / "station" / "key.pem").read_bytes() == key  # untouched
    assert main(["secure", "init", str(d), "--force", "--drones", "4"]) == 0
    assert (d / "station" / "key.pem").read_bytes() != key
    assert (d / "companion-4").is_dir() and not (d / "companion-1").exists()
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    assert main(["secure", "init", str(other), "--force"]) == 2
    assert "not a secure directory" in capsys.readouterr().err
    assert (other / "thesis.tex").read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bus", "notes"]  # no staging left


def test_secure_help_and_bad_arguments(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["secure", "init", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for word in ("--team", "--drones", "--auth", "--force", "usrpwd", "companion-<id>"):
        assert word in text
    with pytest.raises(SystemExit):
        main(["secure", "init", "x", "--drones", "1,300"])
    assert "1..255" in capsys.readouterr().err
    assert main(["secure", "show", "/nonexistent/bus"]) == 2
    assert "secure init" in capsys.readouterr().err


def test_rotate_refuses_what_it_cannot_rotate(tmp_path, capsys) -> None:
    secure.init(tmp_path / "bus", auth="usrpwd")
    assert main(["secure", "rotate", str(tmp_path / "bus"), "station"]) == 2
    assert "no credentials of its own" in capsys.readouterr().err
    assert main(["secure", "rotate", str(tmp_path / "bus"), "companion-9"]) == 2
    assert "no role 'companion-9'" in capsys.readouterr().err


def test_show_lists_roles_and_expiry(tmp_path, capsys) -> None:
    secure.init(tmp_path / "bus", drones=[1], port=7997)
    capsys.readouterr()
    assert main(["secure", "show", str(tmp_path / "bus")]) == 0
    out = capsys.readouterr().out
    assert "CN=companion-1" in out and "days)" in out and "tls/127.0.0.1:7997" in out


# --- maintenance on a real bus ---------------------------------------------------------------


@pytest.mark.parametrize("auth", ["tls", "usrpwd"])
def test_a_rotated_identity_is_locked_out_and_the_new_one_works(tmp_path, capsys, auth) -> None:
    """After ``rotate companion-2`` the old credentials (kept by a thief) do nothing: with TLS the
    old certificate, still signed by the CA, connects but its telemetry never reaches the
    station (the rules name only ``companion-2.r2``); with usrpwd the old password is refused.
    The new credentials work."""
    lay = secure.init(tmp_path / "bus", team="t", drones=[1, 2], auth=auth, port=free_tcp_port())
    stolen = tmp_path / "stolen"
    shutil.copytree(lay.role_dir("companion-2"), stolen)
    old_cfg = (
        (stolen / "zenoh.json5").read_text().replace(str(lay.role_dir("companion-2")), str(stolen))
    )
    (stolen / "zenoh.json5").write_text(old_cfg)
    assert main(["secure", "rotate", str(lay.directory), "companion-2"]) == 0
    out = capsys.readouterr().out
    assert "restart: companion-2, station" in out
    lay = secure.open_layout(lay.directory)
    assert lay.identity("companion-2") == ("companion-2.r2" if auth == "tls" else "companion-2")
    sessions = []
    try:
        station = zenoh.open(BusConfig.from_file(lay.config("station")).to_zenoh())
        sessions.append(station)
        new = zenoh.open(BusConfig.from_file(lay.config("companion-2")).to_zenoh())
        sessions.append(new)
        key = k.telemetry_key("t", 2)
        probe = Probe(station, [key])
        assert until(lambda: probe.has(key, b"new"), lambda: new.put(key, b"new"))
        thief = zenoh.open(BusConfig.from_file(stolen / "zenoh.json5").to_zenoh())
        sessions.append(thief)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            thief.put(key, b"stolen")
            time.sleep(0.02)
        time.sleep(SETTLE)
        assert not probe.has(key, b"stolen")
        linked = list(thief.info.peers_zid())
        assert linked == ([station.info.zid()] if auth == "tls" else [])
    finally:
        for s in reversed(sessions):
            s.close()


def test_add_a_drone_the_station_accepts_it(tmp_path, capsys) -> None:
    lay = secure.init(tmp_path / "bus", team="t", drones=[1], port=free_tcp_port())
    assert main(["secure", "add", str(lay.directory), "2"]) == 0
    assert "companion-2" in capsys.readouterr().out
    assert main(["secure", "add", str(lay.directory), "2"]) == 2
    assert "already there" in capsys.readouterr().err
    lay = secure.open_layout(lay.directory)
    assert lay.drones == [1, 2]
    _cert(lay.cert("companion-2")).verify_directly_issued_by(_cert(lay.ca_cert))
    sessions = []
    try:
        station = zenoh.open(BusConfig.from_file(lay.config("station")).to_zenoh())
        sessions.append(station)
        c2 = zenoh.open(BusConfig.from_file(lay.config("companion-2")).to_zenoh())
        sessions.append(c2)
        key, own = k.telemetry_key("t", 2), k.setpoint_key("t", 2)
        probe, at_c2 = Probe(station, [key]), Probe(c2, [own])
        assert until(lambda: probe.has(key), lambda: c2.put(key, b"tm"))
        assert until(lambda: at_c2.has(own), lambda: station.put(own, b"sp"))
    finally:
        for s in reversed(sessions):
            s.close()


def test_bus_config_from_file_fails_early_with_the_path(tmp_path) -> None:
    lay = secure.init(tmp_path / "bus", drones=[1], port=7996)
    cfg = BusConfig.from_file(lay.config("companion-1"))
    z = cfg.to_zenoh()
    assert json.loads(z.get_json("connect/endpoints")) == ["tls/127.0.0.1:7996"]
    assert json.loads(z.get_json("listen/endpoints")) == []
    assert z.get_json("scouting/gossip/enabled") == "false"
    with pytest.raises(FileNotFoundError, match=r"nope\.json5"):
        BusConfig.from_file(tmp_path / "nope.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "peer", listn: {} }')
    with pytest.raises(ValueError, match=r"bad\.json5: not a valid Zenoh config"):
        BusConfig.from_file(bad)


def test_init_and_add_give_every_vehicle_a_mavlink_signing_key(tmp_path):
    """One key per vehicle for the SITL (``sitl --signing-keys``), the same bytes in its
    companion's role directory (``companion --signing-key``), both 0600; ``add`` does the same."""
    from groundstation import secure
    from groundstation.secure import signing

    lay = secure.init(tmp_path / "s", team="t", drones=[1, 2])
    for d in (1, 2):
        fc, comp = signing.key_path(lay.mavlink_dir, d), lay.mavlink_key(d)
        assert signing.load_key(fc) == signing.load_key(comp)
        assert fc.stat().st_mode & 0o777 == 0o600 and comp.stat().st_mode & 0o777 == 0o600
    assert signing.load_key(lay.mavlink_key(1)) != signing.load_key(lay.mavlink_key(2))
    secure.add_drones(lay, [3])
    assert signing.load_key(lay.mavlink_key(3)) == signing.load_key(
        signing.key_path(lay.mavlink_dir, 3)
    )
