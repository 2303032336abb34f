"""Team-level triggers (issue 12): which drone's condition, held how long, asks the team for which
response. Pure: the drones' latest data, the mission's limits and the time are passed in.

Each trigger has a threshold, a time the condition must hold (``after``) and a response. A
(trigger, drone) fires once per flight; several at once answer with the strongest response, and a
response only ever escalates (:data:`RESPONSES`, in rising order: a hold can become a descent or
a landing, never the reverse). The station applies it (``StationModel._team_safety``):

========================  ============================================  =========  ========
trigger                   condition (threshold)                         after      response
========================  ============================================  =========  ========
``member_lost``           no telemetry for ``threshold`` s (1)          0          descend
``fc_link_lost``          the companion has not heard its flight        0          descend
                          controller for ``threshold`` s (1)
``fc_failsafe``           the flight controller left GUIDED on its own  0.3 s      descend
                          (LAND, RTL, a failsafe) or disarmed airborne
``mocap_lost``            the body's mocap health LOST                  1 s        descend
``battery_low``           battery ≤ ``threshold`` % (25)                2 s        descend
``battery_critical``      battery ≤ ``threshold`` % (15)                1 s        land
``tracking_error``        ‖position − reference‖ > ``threshold`` m      1 s        hold
                          (0.5)
``cable_pull``            the observed pull ‖D̂ + m g e3‖ (eq. 25)      0.5 s      hold
                          > ``threshold`` × the plan's largest tension
                          (2; formations applied in flight included)
``geofence``              the drone ``threshold`` m (0) outside the     0.5 s      descend
                          mission's geofence
``companion_starved``     the companion reports its force loop starved  0          hold
                          of CPU for 0.5 s (companion.starvation: its
                          rate, the state's age at use)
========================  ============================================  =========  ========

``descend`` is the coordinated descent (every drone still answering lowers the payload with the
others, clears it and lands: its companion's own procedure); ``land`` sends LAND to every drone;
``hold`` pauses the plan with every drone on its slot; ``none`` only reports. A drone landing on
its own (``fc_failsafe``, or its flight controller out of GUIDED when the descent starts, whatever
fired) or silent is left out of the descent: the others come down with it. ``cable_pull`` reads a
drone's D̂ only while its companion controls it (the observer models the companion's own thrust).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from groundstation.bus import codec as c
from groundstation.core.frames import GRAVITY

RESPONSES = ("none", "hold", "descend", "land")
"""In rising order of authority: a response is applied only when it outranks the current one."""
RANK = {r: k for k, r in enumerate(RESPONSES)}
GUIDED = 4
"""ArduPilot Copter's GUIDED mode number (the mode the companion flies in)."""
AIRBORNE_Z = 0.3
"""m: a drone disarmed above this is disarmed in the air."""


@dataclass(frozen=True)
class TriggerSpec:
    """One trigger's settings (units in the module's table)."""

    response: str
    threshold: float = 0.0
    after: float = 0.0

    def __post_init__(self) -> None:
        if self.response not in RESPONSES:
            raise ValueError(f"response must be one of {', '.join(RESPONSES)}, got {self.response}")
        if not (math.isfinite(self.threshold) and math.isfinite(self.after) and self.after >= 0):
            raise ValueError(f"threshold and after must be finite, after >= 0: {self}")


DEFAULT_TRIGGERS: dict[str, TriggerSpec] = {
    "member_lost": TriggerSpec("descend", 1.0),
    "fc_link_lost": TriggerSpec("descend", 1.0),
    "fc_failsafe": TriggerSpec("descend", 0.0, 0.3),
    "mocap_lost": TriggerSpec("descend", 0.0, 1.0),
    "battery_low": TriggerSpec("descend", 25.0, 2.0),
    "battery_critical": TriggerSpec("land", 15.0, 1.0),
    "tracking_error": TriggerSpec("hold", 0.5, 1.0),
    "cable_pull": TriggerSpec("hold", 2.0, 0.5),
    "geofence": TriggerSpec("descend", 0.0, 0.5),
    "companion_starved": TriggerSpec("hold", 0.0, 0.0),
}
LEFT_OUT = frozenset({"member_lost", "fc_link_lost", "fc_failsafe"})
"""Triggers whose drone is not sent the team's response (it cannot follow, or already lands)."""


def can_follow(tel: Any) -> bool:
    """A drone whose companion can fly the team's descent: armed and in GUIDED (one in LAND or a
    failsafe is coming down on its own; its companion would refuse the command)."""
    return tel is not None and bool(tel.flags & c.TEL_ARMED) and tel.custom_mode == GUIDED


def triggers(
    overrides: Mapping[str, Mapping[str, Any] | TriggerSpec] | None,
) -> dict[str, TriggerSpec]:
    """The defaults with ``overrides`` (by trigger name: a spec, or some of its fields)."""
    out = dict(DEFAULT_TRIGGERS)
    for name, v in (overrides or {}).items():
        if name not in out:
            raise ValueError(f"unknown trigger {name!r} (known: {', '.join(DEFAULT_TRIGGERS)})")
        if isinstance(v, TriggerSpec):
            out[name] = v
        else:
            base = out[name]
            out[name] = TriggerSpec(
                **{"response": base.response, "threshold": base.threshold, "after": base.after}
                | dict(v)
            )
    return out


@dataclass(frozen=True)
class Context:
    """What the conditions are measured against: the mission's limits and the payload."""

    fence_lo: tuple[float, float, float] | None = None
    fence_hi: tuple[float, float, float] | None = None
    mass: Mapping[int, float] = field(default_factory=dict)
    """kg per drone (its weight is subtracted from D̂: the rest is its cable's pull)."""
    planned_tension: float = 0.0
    """N: the largest cable tension the plan (and the formations applied in flight) expects;
    0 leaves ``cable_pull`` out."""
    station_lands: bool = False
    """The station itself sent LAND or DESCEND (the flight controllers' LAND is expected)."""


@dataclass(frozen=True)
class Condition:
    trigger: str
    drone: int
    value: float
    text: str


def conditions(
    records: Iterable[Any], now: float, specs: Mapping[str, TriggerSpec], ctx: Context
) -> list[Condition]:
    """Every trigger condition true now, per drone (``records``: the registry's
    :class:`~groundstation.station.registry.DroneRecord` s)."""
    out: list[Condition] = []
    for r in records:
        i, tel = r.id, r.telemetry
        age = None if r.t_telemetry is None else now - r.t_telemetry
        lost = specs["member_lost"]
        if tel is None or age is None or age > lost.threshold:
            what = "never heard" if age is None else f"no telemetry for {age:.1f} s"
            out.append(Condition("member_lost", i, math.inf if age is None else age, what))
            continue  # nothing below is fresh
        never = tel.fc_age <= -0.5  # −1: never heard (a lockstep clock may read a few ms < 0)
        if never or tel.fc_age > specs["fc_link_lost"].threshold:
            what = "never heard" if never else f"silent for {tel.fc_age:.1f} s"
            out.append(Condition("fc_link_lost", i, tel.fc_age, f"flight controller {what}"))
        else:
            armed = bool(tel.flags & c.TEL_ARMED)
            fell = not armed and tel.pos[2] > AIRBORNE_Z
            if not ctx.station_lands and ((armed and tel.custom_mode != GUIDED) or fell):
                why = "disarmed in the air" if fell else f"in mode {tel.custom_mode}"
                out.append(Condition("fc_failsafe", i, float(tel.custom_mode), why))
        if tel.flags & c.TEL_STARVED:
            what = f"companion starved of CPU (force loop {tel.loop_hz:.0f} Hz)"
            out.append(Condition("companion_starved", i, tel.loop_hz, what))
        if r.mocap_health.state == "LOST":
            out.append(Condition("mocap_lost", i, 0.0, f"mocap LOST ({r.mocap_health.reason})"))
        pct = tel.battery_pct
        for name in ("battery_critical", "battery_low"):
            if 0 <= pct <= specs[name].threshold:
                out.append(Condition(name, i, float(pct), f"battery {pct} %"))
                break  # the critical one, when both
        err = math.dist(tel.pos, tel.ref_pos)
        if err > specs["tracking_error"].threshold:
            out.append(Condition("tracking_error", i, err, f"{err:.2f} m off its reference"))
        if ctx.planned_tension > 0 and tel.flags & c.TEL_CONTROLLING:
            # D̂ means a cable's pull only while the companion's force loop flies the vehicle
            m = ctx.mass.get(i, 0.0)
            d = tel.d_hat
            pull = math.sqrt(d[0] ** 2 + d[1] ** 2 + (d[2] + m * GRAVITY) ** 2)
            ratio = pull / ctx.planned_tension
            if ratio > specs["cable_pull"].threshold:
                what = (
                    f"cable pull {pull:.1f} N, {ratio:.1f}× the plan's {ctx.planned_tension:.1f} N"
                )
                out.append(Condition("cable_pull", i, ratio, what))
        if ctx.fence_lo is not None and ctx.fence_hi is not None:
            p = r.mocap_pos if r.mocap_pos is not None and r.mocap_valid else tel.pos
            out_by = max(
                max(lo - x, x - hi) for x, lo, hi in zip(p, ctx.fence_lo, ctx.fence_hi, strict=True)
            )
            if out_by > specs["geofence"].threshold:
                out.append(Condition("geofence", i, out_by, f"{out_by:.2f} m outside the geofence"))
    return out


@dataclass(frozen=True)
class Trip:
    """A trigger that fired: its condition held for its ``after``."""

    trigger: str
    drone: int
    response: str
    text: str


class Watch:
    """Which conditions have held since when; each (trigger, drone) fires once per flight."""

    def __init__(self, specs: Mapping[str, TriggerSpec]) -> None:
        self.specs = dict(specs)
        self._since: dict[tuple[str, int], float] = {}
        self.fired: set[tuple[str, int]] = set()

    def reset(self) -> None:
        """A new flight."""
        self._since.clear()
        self.fired.clear()

    def update(self, active: Iterable[Condition], now: float) -> list[Trip]:
        """The conditions true now → the trips that fire now."""
        seen = set()
        trips = []
        for cnd in active:
            key = (cnd.trigger, cnd.drone)
            seen.add(key)
            since = self._since.setdefault(key, now)
            spec = self.specs[cnd.trigger]
            if key not in self.fired and now - since >= spec.after:
                self.fired.add(key)
                held = f" for {now - since:.1f} s" if spec.after > 0 else ""
                trips.append(
                    Trip(
                        cnd.trigger,
                        cnd.drone,
                        spec.response,
                        f"drone {cnd.drone}: {cnd.text}{held}",
                    )
                )
        for key in [k for k in self._since if k not in seen]:
            del self._since[key]  # the condition cleared: its clock starts again
        return trips


def strongest(trips: Iterable[Trip]) -> str:
    """The strongest response among ``trips`` ('none' when there are none)."""
    return max((t.response for t in trips), key=RANK.__getitem__, default="none")
