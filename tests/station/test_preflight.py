"""Each preflight item passes, warns and fails on what it should (fast time, no sockets)."""

from __future__ import annotations

import dataclasses

import pytest

from groundstation.bus import api
from groundstation.bus import codec as c
from groundstation.station.preflight import PreflightInputs, run_preflight
from groundstation.station.registry import Registry

START = {1: (0.0, 0.0, 0.0), 2: (1.0, 0.6, 0.0)}
FENCE = ((-2.0, -2.0, -0.1), (2.0, 2.0, 3.0))


def _tel(pos=(0.0, 0.0, 0.0), flags=c.TEL_FC_LINK | c.TEL_STATE_FRESH, pct=90, volt=12.4):
    return c.Telemetry(pos, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, pos, 0.0, 0.0, 400.0, 10.0, volt,
                       -1.0, 0.003, 0, 0, flags, c.SupervisorState.WAITING, pct)  # fmt: skip


def _reg(now: float = 10.0) -> Registry:
    reg = Registry([1, 2])
    for i, p in START.items():
        reg.on_telemetry(i, _tel(p), now - 0.05)
        reg.on_mocap(i, p, (1.0, 0.0, 0.0, 0.0), True, now - 0.01)
        reg[i].mocap_health = api.MocapHealth(state="OK", rate_hz=120.0)
        reg.on_telemetry(i, _tel(p), now - 0.04)  # agrees with the mocap from now on
        reg[i].nav_agree_since = now - 5.0
    return reg


def _inputs(reg: Registry, **kw) -> PreflightInputs:
    base = dict(registry=reg, mission_ok=True, start_positions=START, geofence=FENCE,
                params_diff={1: [], 2: []})  # fmt: skip
    base.update(kw)
    return PreflightInputs(**base)


def _status(rep: api.PreflightReport, name: str, drone: int | None) -> tuple[str, str]:
    it = next(i for i in rep.items if i.name == name and i.drone == drone)
    return it.status, it.detail


def test_all_pass() -> None:
    rep = run_preflight(_inputs(_reg()), 10.0)
    assert rep.ok and not rep.warnings(), [i for i in rep.items if i.status != "pass"]
    names = {(i.name, i.drone) for i in rep.items}
    for d in (1, 2):
        for n in ("companion", "fc_link", "ext_nav", "mocap", "params", "battery",
                  "start_position"):  # fmt: skip
            assert (n, d) in names
    assert ("mission", None) in names and ("geofence", None) in names


def test_companion_stale_warns_then_fails() -> None:
    reg = _reg()
    assert _status(run_preflight(_inputs(reg), 11.5), "companion", 1)[0] == "warn"
    rep = run_preflight(_inputs(reg), 15.0)
    assert _status(rep, "companion", 1) == ("fail", "telemetry 5.0 s old (link lost)")
    assert not rep.ok
    reg2 = Registry([1])
    assert _status(run_preflight(_inputs(reg2), 1.0), "companion", 1) == (
        "fail", "no telemetry from the companion")  # fmt: skip


@pytest.mark.parametrize(
    ("flags", "item", "detail"),
    [
        (c.TEL_STATE_FRESH, "fc_link", "does not hear its flight controller"),
        (c.TEL_FC_LINK, "ext_nav", "no fresh position"),
    ],
)
def test_flight_controller_items_fail(flags, item, detail) -> None:
    reg = _reg()
    reg.on_telemetry(2, _tel(START[2], flags), 9.99)
    st, d = _status(run_preflight(_inputs(reg), 10.0), item, 2)
    assert st == "fail" and detail in d


def test_ext_nav_must_agree_for_a_while() -> None:
    reg = Registry([1])
    for k in range(30):
        t = 10.0 + 0.1 * k
        reg.on_mocap(1, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), True, t)
        reg.on_telemetry(1, _tel((0.01, 0.0, 0.0)), t)
        if k == 10:
            reg.on_telemetry(1, _tel((0.5, 0.0, 0.0)), t)  # one disagreement restarts the count
    st, d = _status(run_preflight(_inputs(reg), 12.9), "ext_nav", 1)
    assert st == "fail" and "agreeing for 1.8 s (needs 2.0 s)" in d
    st, d = _status(run_preflight(_inputs(reg), 13.1), "ext_nav", 1)
    assert st == "pass", d


def test_ext_nav_disagreeing_with_mocap_fails() -> None:
    reg = _reg()
    reg.on_telemetry(1, _tel((0.2, 0.0, 0.0)), 9.99)
    st, d = _status(run_preflight(_inputs(reg), 10.0), "ext_nav", 1)
    assert st == "fail" and "20.0 cm from the mocap" in d


@pytest.mark.parametrize(("state", "want"), [("WARN", "warn"), ("LOST", "fail"), ("none", "fail")])
def test_mocap_health(state, want) -> None:
    reg = _reg()
    reg[2].mocap_health = api.MocapHealth(state=state, reason="rate 60 Hz")
    assert _status(run_preflight(_inputs(reg), 10.0), "mocap", 2)[0] == want


def test_params_unknown_warns_and_differing_fails() -> None:
    reg = _reg()
    assert _status(run_preflight(_inputs(reg, params_diff=None), 10.0), "params", 1)[0] == "warn"
    st, d = _status(run_preflight(_inputs(reg, params_diff={2: ["FS_EKF_ACTION"]}), 10.0),
                    "params", 2)  # fmt: skip
    assert st == "fail" and "FS_EKF_ACTION" in d


@pytest.mark.parametrize(("pct", "volt", "want"),
                         [(-1, -1.0, "warn"), (20, 12.0, "fail"), (80, 9.9, "fail"),
                          (80, 12.0, "pass")])  # fmt: skip
def test_battery(pct, volt, want) -> None:
    reg = _reg()
    reg.on_telemetry(1, _tel(START[1], pct=pct, volt=volt), 9.99)
    assert _status(run_preflight(_inputs(reg), 10.0), "battery", 1)[0] == want


def test_start_position_and_geofence() -> None:
    reg = _reg()
    reg.on_mocap(2, (1.5, 0.6, 0.0), (1.0, 0.0, 0.0, 0.0), True, 9.99)
    reg.on_telemetry(2, _tel((1.5, 0.6, 0.0)), 9.99)
    rep = run_preflight(_inputs(reg), 10.0)
    assert _status(rep, "start_position", 2)[0] == "fail"
    assert _status(rep, "geofence", None)[0] == "pass"
    reg.on_mocap(1, (0.0, 0.0, 0.5), (1.0, 0.0, 0.0, 0.0), True, 9.99)  # not on the ground
    reg.on_telemetry(1, _tel((0.0, 0.0, 0.5)), 9.99)
    assert _status(run_preflight(_inputs(reg), 10.0), "start_position", 1)[0] == "fail"
    rep = run_preflight(_inputs(reg, payload_pos=(3.0, 0.0, 0.0)), 10.0)
    st, d = _status(rep, "geofence", None)
    assert st == "fail" and "payload at (3.00, 0.00, 0.00)" in d


def test_mission_items() -> None:
    reg = _reg()
    assert _status(run_preflight(_inputs(reg, mission_ok=None), 10.0), "mission", None) == (
        "fail", "no mission loaded")  # fmt: skip
    st, d = _status(run_preflight(_inputs(reg, mission_warnings=["line 3: thin margin"]), 10.0),
                    "mission", None)  # fmt: skip
    assert st == "warn" and "thin margin" in d


def test_inputs_are_plain_data() -> None:
    assert dataclasses.is_dataclass(PreflightInputs)
