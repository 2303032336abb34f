"""The station configuration file: defaults, flags over the file, refusals naming the field."""

from __future__ import annotations

import argparse

import pytest

from groundstation.commands import station as cmd
from groundstation.station.config import ConfigError, load_config


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    cmd.configure(p)
    return p.parse_args(list(argv))


def test_defaults_are_loopback_bus_poses_and_body_ids() -> None:
    cfg = load_config(None).service_config()
    assert cfg.bus.listen == ["tcp/127.0.0.1:7447"] and cfg.mocap == "bus"
    assert cfg.mocap_map.bodies == {} and cfg.mocap_map.drone_of(3, None) == 3
    assert cfg.mocap_host == "127.0.0.1" and cfg.station.team == "team1"


def test_file_then_flags(tmp_path) -> None:
    f = tmp_path / "lab.yaml"
    f.write_text(
        "team: lab\n"
        "mocap:\n  source: natnet:1511\n  axis: zup\n  server: 10.0.0.5:1510\n"
        "  bodies: {quad_a: 1, quad_b: 2, 7: 3}\n  payload: box\n"
        "preflight: {battery_min_pct: 40}\n"
    )
    cfg = load_config(f).service_config()
    assert cfg.station.team == "lab" and cfg.mocap == "natnet:1511" and cfg.mocap_axis == "zup"
    assert cfg.mocap_server == ("10.0.0.5", 1510)
    assert cfg.mocap_map.drone_of(99, "quad_b") == 2 and cfg.mocap_map.drone_of(7, None) == 3
    assert cfg.mocap_map.drone_of(8, None) is None and cfg.mocap_map.is_payload(0, "box")
    assert cfg.station.preflight.battery_min_pct == 40
    args = _args("--config", str(f), "--team", "lab2", "--mocap-axis", "yup", "--body", "x=4")
    cfg = load_config(args.config, cmd.overrides(args)).service_config()
    assert cfg.station.team == "lab2" and cfg.mocap_axis == "yup"
    assert cfg.mocap_map.bodies == {"quad_a": 1, "quad_b": 2, 7: 3, "x": 4}  # --body adds
    assert cfg.station.preflight.battery_min_pct == 40  # the file's, kept


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("mocap: {sorce: natnet}\n", "mocap.sorce: Extra inputs are not permitted"),
        ("mocap: {source: optitrack}\n", "mocap.source: Value error, expected natnet[:PORT]"),
        ("mocap: {server: nowhere}\n", "mocap.server: Value error, expected HOST:PORT"),
        ("handover: -1\n", "handover: Input should be greater than 0"),
        ("- a\n- b\n", "expected a mapping at the top, got list"),
        ("team: [unclosed\n", "not YAML"),
    ],
)
def test_refusals_name_the_field(tmp_path, text: str, where: str) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=r"bad\.yaml") as e:
        load_config(f)
    assert where in str(e.value)


def test_missing_file_and_bad_body_flag(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(SystemExit, match="expected BODY=DRONE"):
        cmd.overrides(_args("--body", "quad_a"))


def test_the_started_line_tells_how_to_connect_for_an_endpoint_and_for_a_config_file() -> None:
    from groundstation.bus.session import BusConfig
    from groundstation.commands.station import _client_hint
    from groundstation.station.service import ServiceConfig

    cfg = ServiceConfig()
    cfg.bus = BusConfig(listen=["tcp/127.0.0.1:7447"])
    assert "connect_sync('tcp/127.0.0.1:7447', 'team1')" in _client_hint(cfg)
    cfg.bus = BusConfig(config_file="/etc/gs/station/zenoh.json5")
    hint = _client_hint(cfg)
    assert "zenoh.json5" not in hint  # the station's own file is no client's
    assert "connect_sync(None, 'team1', config_file=" in hint and "secure show" in hint


def test_mocap_source_relay_is_accepted_and_a_typo_is_named() -> None:
    assert load_config(None, {"mocap": {"source": "relay"}}).service_config().mocap == "relay"
    with pytest.raises(ConfigError, match="natnet\\[:PORT\\], relay, bus or none"):
        load_config(None, {"mocap": {"source": "relais"}})


def test_the_team_safety_response_comes_from_the_file_and_a_bad_one_is_named() -> None:
    st = load_config(None, {"safety": {"member_response": "hold"}}).service_config().station
    assert st.member_response == "hold" and st.member_stale == 1.0
    with pytest.raises(ConfigError, match=r"safety\.member_response"):
        load_config(None, {"safety": {"member_response": "panic"}})
    with pytest.raises(ConfigError, match=r"safety\.member_stale"):
        load_config(None, {"safety": {"member_stale": -1}})


def test_safety_triggers_from_the_file_over_the_defaults(tmp_path) -> None:
    f = tmp_path / "station.yaml"
    f.write_text(
        "safety:\n  battery_low: {threshold: 30, response: land}\n  geofence: {after: 0}\n"
    )
    st = load_config(f).service_config().station
    spec = st.trigger_specs
    assert spec["battery_low"].threshold == 30 and spec["battery_low"].response == "land"
    assert spec["battery_low"].after == 2.0  # the default kept
    assert spec["geofence"].after == 0 and spec["geofence"].response == "descend"
    f.write_text("safety:\n  battery_low: {treshold: 30}\n")
    with pytest.raises(ConfigError, match=r"safety\.battery_low\.treshold"):
        load_config(f)
