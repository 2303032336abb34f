"""What is tested is what is flown: firmware_params/ carries the gains the code defaults to."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.core.control.gains import PaperGains

PARAMS = Path(__file__).resolve().parents[1] / "firmware_params"


def _read(path: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, value = line.replace(",", " ").split()[:2]
        assert name.isupper() and len(name) <= 16, f"{path.name}: bad name {name!r}"
        out[name] = float(value)
    return out


def test_paper_gains_match_the_code_defaults() -> None:
    p = _read(PARAMS / "common.parm")
    g = PaperGains()
    for k, axis in enumerate("XYZ"):
        assert p[f"CSP_K1_{axis}"] == pytest.approx(g.k1[k])
        assert p[f"CSP_K2_{axis}"] == pytest.approx(g.k2[k])
    for k, axis in enumerate("RPY"):
        assert p[f"CSP_K3_{axis}"] == pytest.approx(g.k3[k])
        assert p[f"CSP_K4_{axis}"] == pytest.approx(g.k4[k])
        assert p[f"CSP_K5_{axis}"] == pytest.approx(g.k5[k])
    assert p["CSP_W3"] == pytest.approx(g.W3)
    assert p["CSP_W0"] == pytest.approx(g.W0)
    assert p["CSP_TILT_MAX"] == pytest.approx(g.tilt_max_deg)
    assert p["CSP_DFILT_HZ"] == pytest.approx(g.derivative_cutoff_hz)
    assert p["CSP_CTRL_HZ"] == pytest.approx(g.attitude_rate_hz)


def test_external_navigation_and_guided_setup() -> None:
    p = _read(PARAMS / "common.parm")
    for src in ("POSXY", "VELXY", "POSZ", "VELZ", "YAW"):
        assert p[f"EK3_SRC1_{src}"] == 6  # ExternalNav
    assert p["VISO_TYPE"] == 1
    assert int(p["GUID_OPTIONS"]) & 8  # SET_ATTITUDE_TARGET thrust is thrust
    assert p["GUID_TIMEOUT"] > 0 and p["FS_GCS_ENABLE"] > 0 and p["FS_EKF_ACTION"] > 0


@pytest.mark.parametrize("i", [1, 2, 3])
def test_each_vehicle_sets_both_system_id_names(i: int) -> None:
    p = _read(PARAMS / f"vehicle{i}.parm")
    assert p["SYSID_THISMAV"] == i and p["MAV_SYSID"] == i
