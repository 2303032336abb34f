"""Every drone the station knows: its latest telemetry, observer estimates, mocap health, command
statistics and link state. Pure: receive times are passed in.

Link state follows MAVProxy's swarm panel: ``ok`` while telemetry is fresh, ``warn`` after
:data:`LINK_WARN_S`, ``lost`` after :data:`LINK_LOST_S`, ``never`` before the first message.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from groundstation.bus import api
from groundstation.bus import codec as c

LINK_WARN_S = 1.0
LINK_LOST_S = 4.0
EVENTS_KEPT = 200


def link_state(age: float | None) -> api.LinkState:
    if age is None:
        return "never"
    if age < LINK_WARN_S:
        return "ok"
    return "warn" if age < LINK_LOST_S else "lost"


@dataclass
class DroneRecord:
    id: int
    telemetry: c.Telemetry | None = None
    t_telemetry: float | None = None
    observer: c.Observer | None = None
    t_observer: float | None = None
    mocap_pos: tuple[float, float, float] | None = None
    mocap_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    mocap_valid: bool = False
    t_mocap: float | None = None
    mocap_health: api.MocapHealth = field(default_factory=lambda: api.MocapHealth(state="none"))
    events: deque[c.Event] = field(default_factory=lambda: deque(maxlen=EVENTS_KEPT))
    acks: int = 0
    retries: int = 0
    last_error: str = ""
    link: api.LinkState = "never"
    nav_agree_since: float | None = None
    """Since when the flight controller's position has been fresh and within the tolerance of
    the mocap's (external navigation fused), None while it is not."""

    def age(self, now: float) -> float | None:
        return None if self.t_telemetry is None else now - self.t_telemetry

    def status(self, now: float) -> api.DroneStatus:
        age = self.age(now)
        t = self.telemetry
        base = dict(
            id=self.id,
            link=link_state(age),
            telemetry_age=-1.0 if age is None else age,
            mocap=self.mocap_health,
            mocap_pos=self.mocap_pos,
            acks=self.acks,
            retries=self.retries,
            last_error=self.last_error,
        )
        if self.observer is not None:
            base["torque_hat"] = self.observer.torque
        if t is None:
            return api.DroneStatus(**base)
        return api.DroneStatus(
            **base,
            pos=t.pos,
            vel=t.vel,
            euler=t.euler,
            ref_pos=t.ref_pos,
            d_hat=t.d_hat,
            thrust=t.thrust,
            armed=bool(t.flags & c.TEL_ARMED),
            mode=t.custom_mode,
            fc_link=bool(t.flags & c.TEL_FC_LINK),
            state_fresh=bool(t.flags & c.TEL_STATE_FRESH),
            controlling=bool(t.flags & c.TEL_CONTROLLING),
            supervisor=t.supervisor.name,
            battery_v=t.battery_v,
            battery_pct=t.battery_pct,
            loop_hz=t.loop_hz,
            loop_p99_us=t.loop_err_p99_us,
            setpoint_age=t.setpoint_age,
            fc_age=t.fc_age,
        )


class Registry:
    """The records of a team's drones, by id, in the mission's order."""

    def __init__(self, ids: list[int], nav_tolerance: float = 0.10) -> None:
        self.ids = list(ids)
        self.nav_tolerance = nav_tolerance
        self.drones = {i: DroneRecord(i) for i in self.ids}

    def __contains__(self, drone: int) -> bool:
        return drone in self.drones

    def __getitem__(self, drone: int) -> DroneRecord:
        return self.drones[drone]

    def on_telemetry(self, drone: int, tel: c.Telemetry, now: float) -> None:
        r = self.drones[drone]
        r.telemetry, r.t_telemetry = tel, now
        fresh = bool(tel.flags & c.TEL_STATE_FRESH)
        agree = (
            fresh
            and r.mocap_pos is not None
            and r.mocap_valid
            and math.dist(tel.pos, r.mocap_pos) <= self.nav_tolerance
        )
        if not agree:
            r.nav_agree_since = None
        elif r.nav_agree_since is None:
            r.nav_agree_since = now

    def on_observer(self, drone: int, obs: c.Observer, now: float) -> None:
        r = self.drones[drone]
        r.observer, r.t_observer = obs, now

    def on_event(self, drone: int, ev: c.Event) -> None:
        r = self.drones[drone]
        r.events.append(ev)
        if ev.severity <= 3:
            r.last_error = ev.text or ev.code.name

    def on_mocap(self, drone: int, pos, quat, valid: bool, now: float) -> None:
        r = self.drones[drone]
        r.mocap_pos, r.mocap_quat, r.mocap_valid, r.t_mocap = pos, quat, valid, now

    def update_links(self, now: float) -> list[tuple[int, api.LinkState, api.LinkState]]:
        """Recompute every link state; returns the (drone, old, new) that changed."""
        changed = []
        for r in self.drones.values():
            new = link_state(r.age(now))
            if new != r.link:
                changed.append((r.id, r.link, new))
                r.link = new
        return changed

    def armed(self, drone: int) -> bool:
        t = self.drones[drone].telemetry
        return t is not None and bool(t.flags & c.TEL_ARMED)

    def z(self, drone: int) -> float | None:
        t = self.drones[drone].telemetry
        return None if t is None else t.pos[2]

    def statuses(self, now: float) -> list[api.DroneStatus]:
        return [self.drones[i].status(now) for i in self.ids]
