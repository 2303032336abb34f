"""``groundstation sitl --signing-keys DIR`` and ``groundstation companion --signing-key FILE``."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from groundstation.cli import main
from groundstation.secure.signing import generate_keys, key_path, load_key, setup_signing
from tests.sitl.conftest import Client, free_base_port

MISSION = Path(__file__).resolve().parents[2] / "mission_files/paper_exp1_dynamic_formation.yaml"


def test_sitl_with_signing_keys_answers_only_signed_peers(tmp_path, capsys) -> None:
    keys = tmp_path / "keys"
    generate_keys(keys, [1, 2])  # vehicle 3's key is missing
    base = free_base_port(3)
    argv = ["sitl", str(MISSION), "--signing-keys", str(keys), "--mocap-direct", "--no-bus"]
    argv += ["--base-port", str(base), "--duration", "2.5"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"no MAVLink signing key at {key_path(keys, 3)}" in err
    generate_keys(keys, [3])
    rc: list[int] = []
    th = threading.Thread(target=lambda: rc.append(main(argv)))
    th.start()
    try:
        time.sleep(1.0)
        signed, plain = Client(base), Client(base + 10)
        setup_signing(signed.enc.mav, load_key(key_path(keys, 1)), 0)
        for c in (signed, plain):
            c.heartbeat()
        signed.pump(0.6)
        plain.pump(0.2)
        assert any(m.get_type() == "HEARTBEAT" for m in signed.inbox)
        assert all(m.get_msgbuf()[2] & 1 for m in signed.inbox)  # what the SITL sends is signed
        assert plain.inbox == []  # unsigned: not answered
    finally:
        th.join(10)
        signed.close()
        plain.close()
    assert rc == [0]
    out = capsys.readouterr().out
    assert f"MAVLink signing on every link (keys in {keys})" in out
    assert "vehicle 2: signing refused {'unsigned':" in out


def test_companion_refuses_a_bad_signing_key_file(tmp_path, capsys) -> None:
    short = tmp_path / "short.key"
    short.write_bytes(bytes(range(1, 20)))
    short.chmod(0o600)
    assert main(["companion", "--id", "1", "--signing-key", str(short)]) == 2
    assert "holds 19 bytes; a MAVLink signing key is 32 bytes" in capsys.readouterr().err
    assert main(["companion", "--id", "1", "--signing-key", str(tmp_path / "none.key")]) == 2
    assert "no MAVLink signing key at" in capsys.readouterr().err
