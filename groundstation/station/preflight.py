"""The preflight checklist: pass / warn / fail per item and per drone (Skybrush's model). Pure.

Items, per drone: ``companion`` (telemetry fresh), ``fc_link`` (the companion hears its flight
controller), ``ext_nav`` (the flight controller's position is fresh and agrees with the mocap),
``mocap`` (the body's health), ``params`` (the flight controller's parameters equal
``firmware_params/``), ``battery``, ``start_position`` (where the mission's take-off expects the
drone, on the ground). Per team: ``mission`` (loaded and valid) and ``geofence`` (every drone and
the payload inside it). The team may arm when no item fails; warnings are shown, not blocking.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.bus import api
from groundstation.station.registry import Registry


@dataclass(frozen=True)
class PreflightConfig:
    start_tolerance: float = 0.30
    """m, horizontal distance from the mission's start position."""
    on_ground_z: float = 0.30
    """m, a drone higher than this is not on the ground."""
    ext_nav_tolerance: float = 0.10
    """m, flight controller's position against the mocap's."""
    ext_nav_settle: float = 2.0
    """s the two must have agreed (the flight controller's EKF has fused the external
    navigation for a while: ArduPilot refuses GUIDED before)."""
    battery_min_pct: int = 30
    battery_min_v: float = 10.5
    """V, for a 3S pack; −1 telemetry means unknown (a warning)."""


@dataclass(frozen=True)
class PreflightInputs:
    registry: Registry
    mission_ok: bool | None
    """None: no mission loaded; False: invalid."""
    mission_problems: Sequence[str] = ()
    mission_warnings: Sequence[str] = ()
    start_positions: Mapping[int, Sequence[float]] | None = None
    """Drone id → where the plan starts it (x, y, z)."""
    geofence: tuple[Sequence[float], Sequence[float]] | None = None
    payload_pos: Sequence[float] | None = None
    params_diff: Mapping[int, Sequence[str]] | None = None
    """Drone id → names of parameters that differ from firmware_params (empty: equal); None:
    the station has no parameter channel to compare with."""
    mocap_required: bool = True


def _item(name: str, ok: bool, detail: str, drone: int | None = None, warn: bool = False):
    status: api.CheckStatus = "pass" if ok else ("warn" if warn else "fail")
    return api.CheckItem(name=name, status=status, detail=detail, drone=drone)


def _drone_items(inp: PreflightInputs, cfg: PreflightConfig, i: int, now: float):
    r = inp.registry[i]
    st = r.status(now)
    yield (
        _item("companion", True, f"telemetry {st.telemetry_age:.2f} s old", i)
        if st.link == "ok"
        else _item(
            "companion",
            False,
            "no telemetry from the companion"
            if st.link == "never"
            else f"telemetry {st.telemetry_age:.1f} s old (link {st.link})",
            i,
            warn=st.link == "warn",
        )
    )
    if st.link in ("never", "lost"):
        return  # nothing else of this drone can be known
    yield _item(
        "fc_link",
        st.fc_link,
        "flight controller link up"
        if st.fc_link
        else "the companion does not hear its flight controller",
        i,
    )
    if not st.state_fresh:
        yield _item("ext_nav", False, "no fresh position from the flight controller", i)
    elif r.mocap_pos is not None:
        d = math.dist(st.pos, r.mocap_pos)
        since = r.nav_agree_since
        agreed = 0.0 if since is None else now - since
        yield _item(
            "ext_nav",
            d <= cfg.ext_nav_tolerance and agreed >= cfg.ext_nav_settle,
            f"flight controller position {100 * d:.1f} cm from the mocap's "
            f"(limit {100 * cfg.ext_nav_tolerance:.0f} cm), agreeing for {agreed:.1f} s "
            f"(needs {cfg.ext_nav_settle:.1f} s)",
            i,
        )
    else:
        yield _item(
            "ext_nav",
            False,
            "fresh position, but no mocap pose to compare",
            i,
            warn=not inp.mocap_required,
        )
    h = r.mocap_health
    if h.state == "OK":
        yield _item("mocap", True, f"{h.rate_hz:.0f} Hz, {h.dropouts} dropouts", i)
    elif h.state == "none":
        yield _item("mocap", False, "no mocap health for this body", i, warn=not inp.mocap_required)
    else:
        yield _item(
            "mocap", False, f"{h.state}: {h.reason or 'unhealthy'}", i, warn=h.state == "WARN"
        )
    if inp.params_diff is None:
        yield _item(
            "params",
            False,
            "not checked: no parameter channel to the flight "
            "controller (the companion does not relay parameters)",
            i,
            warn=True,
        )
    else:
        diff = list(inp.params_diff.get(i, ()))
        yield _item(
            "params",
            not diff,
            "equal to firmware_params"
            if not diff
            else f"differ from firmware_params: {', '.join(diff[:8])}",
            i,
        )
    pct, volt = st.battery_pct, st.battery_v
    if pct < 0 and volt < 0:
        yield _item("battery", False, "battery state unknown", i, warn=True)
    else:
        low = (0 <= pct < cfg.battery_min_pct) or (0 <= volt < cfg.battery_min_v)
        yield _item(
            "battery",
            not low,
            f"{pct}% {volt:.2f} V (minimum {cfg.battery_min_pct}%, {cfg.battery_min_v:.1f} V)",
            i,
        )
    if inp.start_positions is not None and i in inp.start_positions:
        want = np.asarray(inp.start_positions[i], dtype=float)
        pos = np.asarray(r.mocap_pos if r.mocap_pos is not None else st.pos, dtype=float)
        dxy = float(np.hypot(*(pos[:2] - want[:2])))
        ok = dxy <= cfg.start_tolerance and pos[2] <= cfg.on_ground_z
        yield _item(
            "start_position",
            ok,
            f"{100 * dxy:.0f} cm from the mission's start ({want[0]:.2f}, {want[1]:.2f}), "
            f"z {pos[2]:.2f} m (limits {100 * cfg.start_tolerance:.0f} cm, on the ground)",
            i,
        )


def run_preflight(
    inp: PreflightInputs, now: float, cfg: PreflightConfig | None = None
) -> api.PreflightReport:
    """Every item, in a stable order (team items first, then the drones in mission order)."""
    cfg = cfg or PreflightConfig()
    items: list[api.CheckItem] = []
    if inp.mission_ok is None:
        items.append(_item("mission", False, "no mission loaded"))
    elif not inp.mission_ok:
        items.append(_item("mission", False, "invalid: " + "; ".join(inp.mission_problems[:5])))
    else:
        w = list(inp.mission_warnings)
        items.append(
            _item(
                "mission",
                not w,
                "valid" if not w else f"valid, {len(w)} warning(s): " + "; ".join(w[:3]),
                warn=True,
            )
        )
    if inp.geofence is not None:
        lo, hi = (np.asarray(v, dtype=float) for v in inp.geofence)
        outside = []
        for i in inp.registry.ids:
            r = inp.registry[i]
            p = r.mocap_pos or (r.telemetry.pos if r.telemetry is not None else None)
            if p is not None and not (np.all(np.asarray(p) >= lo) and np.all(np.asarray(p) <= hi)):
                outside.append(f"drone {i} at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})")
        if inp.payload_pos is not None:
            p = np.asarray(inp.payload_pos, dtype=float)
            if not (np.all(p >= lo) and np.all(p <= hi)):
                outside.append(f"payload at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f})")
        items.append(
            _item(
                "geofence",
                not outside,
                "everything inside"
                if not outside
                else "outside the geofence: " + ", ".join(outside),
            )
        )
    for i in inp.registry.ids:
        items.extend(_drone_items(inp, cfg, i, now))
    return api.PreflightReport(ok=not any(it.status == "fail" for it in items), items=items, t=now)
