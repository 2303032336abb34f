"""The parameter protocol over real UDP, and the firmware_params/ files."""

from __future__ import annotations

from groundstation.sitl.params import FIRMWARE_DIR, REAL32, ParamStore, load_vehicle_params
from tests.sitl.conftest import M


def test_files_have_only_known_names_and_distinct_sysids() -> None:
    for i in (1, 2, 3):
        p = load_vehicle_params(i)
        assert p.unknown == []
        assert p["SYSID_THISMAV"] == i and p["MAV_SYSID"] == i
        assert p["GUID_OPTIONS"] == 8
        assert p["EK3_SRC1_POSXY"] == 6 and p["VISO_TYPE"] == 1
    assert (FIRMWARE_DIR / "common.parm").exists()
    assert load_vehicle_params(7)["SYSID_THISMAV"] == 7  # SITL teams larger than the real one


def test_unknown_names_in_a_file_are_collected(tmp_path) -> None:
    f = tmp_path / "x.parm"
    f.write_text("GUID_TIMEOUT 2.5 # comment\nNOT_A_PARAM 1\nFS_GCS_ENABLE,1\n")
    p = ParamStore()
    p.load(f)
    assert p["GUID_TIMEOUT"] == 2.5 and p["FS_GCS_ENABLE"] == 1
    assert p.unknown == ["NOT_A_PARAM"]
    assert p.set("FS_GCS_ENABLE", 3.7).value == 4.0  # cast to its integer type
    assert p.set("FS_GCS_ENABLE", float("nan")) is None


def test_param_protocol_over_udp(sitl_factory, client_factory) -> None:
    s = sitl_factory()
    c = client_factory(s.port())
    store = s.sim.fcs[0].params
    n = len(store)
    c.send(M.MAVLink_param_request_list_message(1, 1))
    got = {}
    while len(got) < n:
        m = c.wait("PARAM_VALUE", 3)
        assert m.param_count == n
        got[m.param_index] = (m.param_id, m.param_value, m.param_type)
    assert sorted(got) == list(range(n))
    for i, (name, value, ptype) in got.items():
        p = store.by_index(i)
        assert (p.name, p.ptype) == (name, ptype)
        assert abs(p.value - value) < 1e-6 * max(1.0, abs(value))

    # read by name (ArduPilot answers with index -1, i.e. 65535) and by index
    c.send(M.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
    m = c.wait("PARAM_VALUE", 2, lambda m: m.param_id == "GUID_TIMEOUT")
    assert m.param_type == REAL32 and m.param_index == 65535 and m.param_count == n
    k = store.index_of("FS_GCS_TIMEOUT")
    c.send(M.MAVLink_param_request_read_message(1, 1, b"", k))
    m = c.wait("PARAM_VALUE", 2)
    assert (m.param_id, m.param_index) == ("FS_GCS_TIMEOUT", k)

    # set a known parameter: echoed, and read back
    c.send(M.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 2.25, REAL32))
    m = c.wait("PARAM_VALUE", 2, lambda m: m.param_id == "GUID_TIMEOUT")
    assert m.param_value == 2.25
    c.send(M.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
    assert c.wait("PARAM_VALUE", 2, lambda m: m.param_id == "GUID_TIMEOUT").param_value == 2.25

    # unknown names are refused as ArduPilot refuses them: silently, nothing changes
    refused0 = s.sim.fcs[0].counters.refused
    c.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, REAL32))
    c.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
    c.send(M.MAVLink_param_request_read_message(1, 1, b"", n + 5))
    c.pump(0.4)
    assert not [x for x in c.inbox if x.get_type() == "PARAM_VALUE"]
    assert "NO_SUCH_PARAM" not in store
    assert len(store) == n
    assert s.sim.fcs[0].counters.refused == refused0 + 3

    # a request for another system is not answered
    c.send(M.MAVLink_param_request_list_message(9, 1))
    c.pump(0.3)
    assert not [x for x in c.inbox if x.get_type() == "PARAM_VALUE"]
