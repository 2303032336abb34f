"""Setpoint supervision: what the force loop tracks, given how fresh the station's setpoints are.

Pure logic on an injected monotonic time ``now`` (s). States (codec.SupervisorState):

- WAITING: no setpoint yet; :meth:`reference` returns None (nothing to track; the flight
  controller holds its own take-off). With ``wait_after`` set, a control start (:meth:`start`)
  that no setpoint follows for that long lands (LAND): a station gone quiet during take-off does
  not leave the team hovering forever.
- TRACKING: the last accepted setpoint, extrapolated to ``now`` with its velocity and acceleration
  for at most ``extrapolate_max`` (smooths the 50 Hz stream for the 400 Hz loop).
- HOLD: no setpoint for ``stale_after`` (0.5 s) → hold the last reference's position (velocity
  and acceleration zero). Fresh setpoints bring it back to TRACKING.
- DESCEND: HOLD lasted ``land_after`` → the companion lowers the payload itself: straight down
  from the hold position at ``descent_rate`` (reached over a 1 s ramp), flown by its own force
  loop, whose observer feels the cable (:meth:`cable`, the pull D̂ + m g e3). When the pull has
  fallen below ``slack_fraction`` of its value at the start for ``slack_for`` s, the payload is
  on the floor: where it is follows from the last taut pull (the cable straight, of length
  ``cable_length``, along it); the descent goes on, cables slack, to ``floor_z + clear_height``
  → CLEAR. Reaching ``floor_z + land_height`` with no payload felt → LAND. Fresh setpoints no
  longer bring it back (the station must start control again).
- CLEAR: move horizontally away from the payload, ``clear_distance`` or as far as the cable
  reaches at that height (within 85 % of its length: never pulling the payload again), on a
  minimum-jerk path, so the drone does not land on the payload → LAND once there.
- LAND: latched; the shell switches the flight controller to LAND (and retries until it is).
  Only :meth:`reset` / :meth:`start` (a new control start) leaves it.

Each drone's companion descends on its own clock, but they lose the station together, so a team
descends together, at one rate, keeping its formation: the payload reaches the floor first and
slowly. (The station's coordinated descent, when it is alive, is the better answer.)

Out-of-order setpoints are dropped before they get here (bus.filter); :meth:`offer` also refuses a
setpoint whose mission time ``t`` is older than the last one, so the drone never jumps back, one
whose ``t`` runs ahead of the last one by more than the time since plus ``max_time_lead`` (2 s: a
forged far-future setpoint would otherwise lock every real one out as "older"), and, given
:class:`Limits`, one outside the mission's geofence or faster than its speed limit (each counted by
reason). The first setpoint after a control start or a new epoch has nothing to be checked against;
the bus's access control is what keeps forgers off it. Mission time is the station's: when the
station restarts (the bus filter sees its sequence begin again with newer stamps) the shell calls
:meth:`new_epoch`, which forgets the last mission time, so the new station's clock (starting again
near 0) is accepted; the reference itself is kept.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from groundstation.bus.codec import Setpoint, SetpointFlags, SupervisorState

Vec3 = tuple[float, float, float]
_Z3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Ref:
    pos: Vec3
    vel: Vec3
    acc: Vec3
    yaw: float


@dataclass(frozen=True)
class Limits:
    """What a setpoint may ask, from the mission: the geofence box and the speed limit."""

    lo: Vec3
    hi: Vec3
    max_speed: float
    margin: float = 0.1
    """m beyond the fence, and m/s (plus 10 %) beyond the speed limit, still accepted."""

    def violation(self, sp: Setpoint) -> str | None:
        """``"geofence"``, ``"speed"`` or None."""
        m = self.margin
        if any(
            not lo - m <= p <= hi + m for p, lo, hi in zip(sp.pos, self.lo, self.hi, strict=True)
        ):
            return "geofence"
        if math.sqrt(sum(v * v for v in sp.vel)) > 1.1 * self.max_speed + m:
            return "speed"
        return None


class SetpointSupervisor:
    def __init__(
        self,
        stale_after: float = 0.5,
        land_after: float = 5.0,
        extrapolate_max: float = 0.1,
        *,
        wait_after: float | None = None,
        limits: Limits | None = None,
        descent_rate: float = 0.3,
        floor_z: float = 0.0,
        land_height: float = 0.3,
        slack_fraction: float = 0.3,
        slack_for: float = 0.5,
        min_pull: float = 0.3,
        clear_distance: float = 0.6,
        clear_speed: float = 0.3,
        clear_height: float = 0.6,
        cable_length: float = 1.2,
        max_time_lead: float = 2.0,
    ) -> None:
        self.stale_after = stale_after
        self.max_time_lead = max_time_lead
        self.land_after = land_after
        self.extrapolate_max = extrapolate_max
        self.wait_after = wait_after
        self.limits = limits
        self.descent_rate = descent_rate
        self.floor_z = floor_z
        self.land_height = land_height
        self.slack_fraction = slack_fraction
        self.slack_for = slack_for
        self.min_pull = min_pull
        self.clear_distance = clear_distance
        self.clear_speed = clear_speed
        self.clear_height = clear_height
        self.cable_length = cable_length
        self.epochs = 0
        """Station restarts seen (:meth:`new_epoch` calls); not cleared by :meth:`reset`."""
        self.refused: Counter[str] = Counter()
        """Setpoints refused by reason: older, geofence, speed (not cleared by :meth:`reset`)."""
        self.reset()

    @property
    def refused_older(self) -> int:
        return self.refused["older"]

    def reset(self) -> None:
        self.state = SupervisorState.WAITING
        self._sp: Setpoint | None = None
        self._t_rx = 0.0
        self._hold: Ref | None = None
        self._hold_since = 0.0
        self.transitions: list[tuple[float, SupervisorState]] = []
        self._t_last: float | None = None
        self._wait_since: float | None = None
        self._pull0: Vec3 | None = None
        self._pull: Vec3 | None = None
        self._slack_since: float | None = None
        self._desc_t0 = 0.0
        self._clear_t0 = 0.0
        self._clear_from: Vec3 = _Z3
        self._clear_dir: tuple[float, float] = (0.0, 0.0)
        self._clear_T = 0.0
        self._clear_d = 0.0
        self._taut: tuple[Vec3, Vec3] | None = None
        self.payload_est: Vec3 | None = None
        """Where the payload was put down (estimated from the last taut cable), once it is."""

    def start(self, now: float) -> None:
        """Control (re)starts at ``now``: WAITING for a first setpoint, for ``wait_after``."""
        self.reset()
        self._wait_since = now

    def new_epoch(self) -> None:
        """The station restarted: forget the last mission time (its clock begins again)."""
        self._t_last = None
        self.epochs += 1

    def _go(self, now: float, state: SupervisorState) -> None:
        if state is not self.state:
            self.state = state
            self.transitions.append((now, state))

    @property
    def on_its_own(self) -> bool:
        """Lowering the payload, clearing it or landing: setpoints are no longer followed."""
        return self.state in (SupervisorState.DESCEND, SupervisorState.CLEAR, SupervisorState.LAND)

    def offer(self, sp: Setpoint, now: float) -> bool:
        """A setpoint accepted by the bus filter arrives at ``now``; False if refused."""
        if self.on_its_own:
            return False
        if self._t_last is not None and sp.t < self._t_last:
            self.refused["older"] += 1
            return False
        if (
            self._t_last is not None
            and sp.t > self._t_last + (now - self._t_rx) + self.max_time_lead
        ):
            self.refused["time_ahead"] += 1  # a mission clock running ahead of time: forged
            return False
        if self.limits is not None and (why := self.limits.violation(sp)) is not None:
            self.refused[why] += 1
            return False
        self._sp, self._t_rx, self._t_last = sp, now, sp.t
        if sp.flags & SetpointFlags.HOLD:
            self.hold(now, Ref(sp.pos, _Z3, _Z3, sp.yaw))
            self._hold_since = float("inf")  # an explicit hold never times out into a descent
            return True
        self._go(now, SupervisorState.TRACKING)
        return True

    def hold(self, now: float, at: Ref | None = None) -> None:
        """Hold ``at`` (default: the current reference's position)."""
        ref = at or self._extrapolated(now)
        if ref is None:
            return
        self._hold = Ref(ref.pos, _Z3, _Z3, ref.yaw)
        self._hold_since = now
        self._go(now, SupervisorState.HOLD)

    def land(self, now: float) -> None:
        self._go(now, SupervisorState.LAND)

    def descend(self, now: float) -> bool:
        """The station's coordinated descent: from the current reference's position, lower the
        payload now (DESCEND, as after ``land_after`` of HOLD). False when there is nothing to
        descend from (WAITING, no setpoint yet); True, unchanged, if already on its own."""
        if self.on_its_own:
            return True
        if self.state is SupervisorState.TRACKING:
            self.hold(now)
        if self.state is not SupervisorState.HOLD or self._hold is None:
            return False
        self._begin_descent(now)
        return True

    def cable(self, now: float, pull: Vec3) -> None:
        """The force observer's cable pull on the drone now (D̂ + m g e3, N, world)."""
        self._pull = pull
        if self.state is not SupervisorState.DESCEND or self._pull0 is None:
            return
        if self.payload_est is not None:
            return
        slack = _norm(pull) < self.slack_fraction * _norm(self._pull0)
        if not slack:
            self._slack_since = None
            assert self._hold is not None
            z, _ = self._descent_z(now)
            self._taut = ((self._hold.pos[0], self._hold.pos[1], z), pull)
        elif self._slack_since is None:
            self._slack_since = now

    def age(self, now: float) -> float:
        """s since the last accepted setpoint, −1 if none."""
        return -1.0 if self._sp is None else now - self._t_rx

    def _extrapolated(self, now: float) -> Ref | None:
        sp = self._sp
        if sp is None:
            return None
        dt = min(max(now - self._t_rx, 0.0), self.extrapolate_max)
        pos = tuple(
            p + v * dt + 0.5 * a * dt * dt for p, v, a in zip(sp.pos, sp.vel, sp.acc, strict=True)
        )
        vel = tuple(v + a * dt for v, a in zip(sp.vel, sp.acc, strict=True))
        return Ref(pos, vel, sp.acc, sp.yaw)  # type: ignore[arg-type]

    # --- the descent without a station ---------------------------------------------------------

    def _begin_descent(self, now: float) -> None:
        self._desc_t0 = now
        pull = self._pull
        self._pull0 = pull if pull is not None and _norm(pull) >= self.min_pull else None
        self._slack_since = None
        if self._pull0 is not None and self._hold is not None:
            self._taut = (self._hold.pos, self._pull0)
        self._go(now, SupervisorState.DESCEND)

    def _descent_z(self, now: float) -> tuple[float, float]:
        """(z, vz) of the descent: the rate reached over a 1 s ramp, never below the stop."""
        assert self._hold is not None
        t = max(now - self._desc_t0, 0.0)
        r = self.descent_rate
        dz = 0.5 * r * t * t if t < 1.0 else r * (t - 0.5)
        z0 = self._hold.pos[2]
        stop = self.floor_z + (self.land_height if self.payload_est is None else self.clear_height)
        z = max(z0 - dz, min(stop, z0))
        return z, (-r * min(t, 1.0) if z > stop else 0.0)

    def _payload_down(self) -> None:
        """The cable went slack: the payload is on the floor, where the last taut cable ended."""
        assert self._taut is not None
        (x, y, z), pull = self._taut
        n = _norm(pull)
        L = self.cable_length
        self.payload_est = (x + L * pull[0] / n, y + L * pull[1] / n, z + L * pull[2] / n)

    def _begin_clear(self, now: float) -> None:
        assert self._hold is not None and self.payload_est is not None
        z, _ = self._descent_z(now)
        x0, y0 = self._hold.pos[0], self._hold.pos[1]
        self._clear_from = (x0, y0, z)
        px, py, pz = self.payload_est
        r0 = math.hypot(x0 - px, y0 - py)
        reach = math.sqrt(max((0.85 * self.cable_length) ** 2 - (z - pz) ** 2, 0.0))
        d = min(self.clear_distance, reach - r0) if r0 > 1e-3 else 0.0
        self._clear_d = max(d, 0.0)
        self._clear_dir = ((x0 - px) / r0, (y0 - py) / r0) if r0 > 1e-3 else (0.0, 0.0)
        self._clear_T = 1.875 * self._clear_d / self.clear_speed  # min-jerk: peak clear_speed
        self._clear_t0 = now
        self._go(now, SupervisorState.CLEAR)

    def _clear_ref(self, now: float) -> Ref:
        assert self._hold is not None
        T = self._clear_T
        x0, y0, z = self._clear_from
        if T <= 0.0:
            return Ref(self._clear_from, _Z3, _Z3, self._hold.yaw)
        s = min(max((now - self._clear_t0) / T, 0.0), 1.0)
        d = self._clear_d
        p = d * (10 * s**3 - 15 * s**4 + 6 * s**5)
        v = d * (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        a = d * (60 * s - 180 * s**2 + 120 * s**3) / (T * T)
        ux, uy = self._clear_dir
        return Ref(
            (x0 + ux * p, y0 + uy * p, z),
            (ux * v, uy * v, 0.0),
            (ux * a, uy * a, 0.0),
            self._hold.yaw,
        )

    # --- the clock -------------------------------------------------------------------------------

    def update(self, now: float) -> SupervisorState:
        """Advance the timers; returns the state."""
        st = self.state
        if st is SupervisorState.WAITING:
            if (
                self.wait_after is not None
                and self._wait_since is not None
                and now - self._wait_since > self.wait_after
            ):
                self.land(now)
        elif st is SupervisorState.TRACKING and now - self._t_rx > self.stale_after:
            self.hold(now)
            self._hold_since = now
        elif st is SupervisorState.HOLD and now - self._hold_since > self.land_after:
            self._begin_descent(now)
        elif st is SupervisorState.DESCEND:
            if (
                self.payload_est is None
                and self._slack_since is not None
                and now - self._slack_since >= self.slack_for
            ):
                self._payload_down()
            z, _ = self._descent_z(now)
            if self.payload_est is not None and z <= self.floor_z + self.clear_height + 1e-9:
                self._begin_clear(now)
            elif self.payload_est is None and z <= self.floor_z + self.land_height + 1e-9:
                self.land(now)
        elif st is SupervisorState.CLEAR and now - self._clear_t0 > self._clear_T + 0.5:
            self.land(now)
        return self.state

    def reference(self, now: float) -> Ref | None:
        """The reference to track now (None while WAITING or LAND)."""
        st = self.update(now)
        if st is SupervisorState.TRACKING:
            return self._extrapolated(now)
        if st is SupervisorState.HOLD:
            return self._hold
        if st is SupervisorState.DESCEND:
            assert self._hold is not None
            z, vz = self._descent_z(now)
            x, y, _ = self._hold.pos
            return Ref((x, y, z), (0.0, 0.0, vz), _Z3, self._hold.yaw)
        if st is SupervisorState.CLEAR:
            return self._clear_ref(now)
        return None


def _norm(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
