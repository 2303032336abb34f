"""Setpoint supervision: what the force loop tracks, given how fresh the station's setpoints are.

Pure logic on an injected monotonic time ``now`` (s). States (codec.SupervisorState):

- WAITING: no setpoint yet; :meth:`reference` returns None (nothing to track).
- TRACKING: the last accepted setpoint, extrapolated to ``now`` with its velocity and acceleration
  for at most ``extrapolate_max`` (smooths the 50 Hz stream for the 400 Hz loop).
- HOLD: no setpoint for ``stale_after`` (0.5 s) → hold the last reference's position (velocity
  and acceleration zero). Fresh setpoints bring it back to TRACKING.
- LAND: HOLD lasted ``land_after`` → land (latched: the shell switches the flight controller to
  LAND). Only :meth:`reset` (a new take-off / control start) leaves it.

Out-of-order setpoints are dropped before they get here (bus.filter); :meth:`offer` also refuses a
setpoint whose mission time ``t`` is older than the last one, so the drone never jumps back.
Mission time is the station's: when the station restarts (the bus filter sees its sequence begin
again with newer stamps) the shell calls :meth:`new_epoch`, which forgets the last mission time,
so the new station's clock (starting again near 0) is accepted; the reference itself is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.bus.codec import Setpoint, SetpointFlags, SupervisorState

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Ref:
    pos: Vec3
    vel: Vec3
    acc: Vec3
    yaw: float


class SetpointSupervisor:
    def __init__(
        self, stale_after: float = 0.5, land_after: float = 5.0, extrapolate_max: float = 0.1
    ) -> None:
        self.stale_after = stale_after
        self.land_after = land_after
        self.extrapolate_max = extrapolate_max
        self.epochs = 0
        """Station restarts seen (:meth:`new_epoch` calls); not cleared by :meth:`reset`."""
        self.reset()

    def reset(self) -> None:
        self.state = SupervisorState.WAITING
        self._sp: Setpoint | None = None
        self._t_rx = 0.0
        self._hold: Ref | None = None
        self._hold_since = 0.0
        self.transitions: list[tuple[float, SupervisorState]] = []
        self.refused_older = 0
        self._t_last: float | None = None

    def new_epoch(self) -> None:
        """The station restarted: forget the last mission time (its clock begins again)."""
        self._t_last = None
        self.epochs += 1

    def _go(self, now: float, state: SupervisorState) -> None:
        if state is not self.state:
            self.state = state
            self.transitions.append((now, state))

    def offer(self, sp: Setpoint, now: float) -> bool:
        """A setpoint accepted by the bus filter arrives at ``now``; False if refused."""
        if self.state is SupervisorState.LAND:
            return False
        if self._t_last is not None and sp.t < self._t_last:
            self.refused_older += 1
            return False
        self._sp, self._t_rx, self._t_last = sp, now, sp.t
        if sp.flags & SetpointFlags.HOLD:
            self.hold(now, Ref(sp.pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), sp.yaw))
            self._hold_since = float("inf")  # an explicit hold never times out into LAND
            return True
        self._go(now, SupervisorState.TRACKING)
        return True

    def hold(self, now: float, at: Ref | None = None) -> None:
        """Hold ``at`` (default: the current reference's position)."""
        ref = at or self._extrapolated(now)
        if ref is None:
            return
        self._hold = Ref(ref.pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), ref.yaw)
        self._hold_since = now
        self._go(now, SupervisorState.HOLD)

    def land(self, now: float) -> None:
        self._go(now, SupervisorState.LAND)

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

    def update(self, now: float) -> SupervisorState:
        """Advance the timers; returns the state."""
        if self.state is SupervisorState.TRACKING and now - self._t_rx > self.stale_after:
            self.hold(now)
            self._hold_since = now
        if self.state is SupervisorState.HOLD and now - self._hold_since > self.land_after:
            self.land(now)
        return self.state

    def reference(self, now: float) -> Ref | None:
        """The reference to track now (None while WAITING or LAND)."""
        st = self.update(now)
        if st is SupervisorState.TRACKING:
            return self._extrapolated(now)
        if st is SupervisorState.HOLD:
            return self._hold
        return None
