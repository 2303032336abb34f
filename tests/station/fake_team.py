"""A fast-time stand-in for the companions and flight controllers behind the station's model.

It records what the model sends (:class:`Outbox`), answers commands as a companion relaying to
ArduPilot would (optionally losing copies, seeded), and moves each drone: the flight controller's
take-off climbs to the handover height, force control tracks the streamed reference exactly, LAND
descends and disarms on the floor. Telemetry flows back to the model at every :meth:`step`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from groundstation.bus import api
from groundstation.bus import codec as c
from groundstation.station.model import StationModel

MODE_GUIDED, MODE_LAND = 4, 9


@dataclass
class Drone:
    id: int
    pos: np.ndarray
    armed: bool = False
    mode: int = 0
    controlling: bool = False
    target_z: float | None = None
    landing: bool = False
    descending: bool = False
    """Lowering the payload on the companion's own procedure (DESCEND)."""
    acks: dict[int, c.Ack] = field(default_factory=dict)
    """seq → ack: a repeated sequence number is answered with the same ack (idempotent)."""
    acted: int = 0


HOVER_D_HAT = (0.0, 0.0, -(0.8 * 9.80665 + 1.0))
"""D̂ = −m g e3 + T q of a hovering 0.8 kg drone whose cable pulls 1 N straight down."""


class Recorder:
    """The model's Outbox: every copy of every command, every event and decision."""

    def __init__(self) -> None:
        self.commands: list[tuple[int, int, c.Command]] = []
        self.events: list[api.StationEvent] = []
        self.decisions: list[api.Decision] = []
        self.transitions: list[tuple[Any, Any, Any]] = []
        self.missions: list[str] = []
        self.preflights: list[api.PreflightReport] = []

    def send_command(self, drone: int, seq: int, command: c.Command) -> None:
        self.commands.append((drone, seq, command))

    def emit(self, event: api.StationEvent) -> None:
        self.events.append(event)

    def decision(self, decision: api.Decision) -> None:
        self.decisions.append(decision)

    def transition(self, step: Any, ev: Any) -> None:
        self.transitions.append((step.previous, step.state, ev))

    def mission(self, mission: Any) -> None:
        self.missions.append(mission.sha256)

    def preflight(self, report: api.PreflightReport) -> None:
        self.preflights.append(report)


class FakeTeam:
    def __init__(
        self,
        starts: dict[int, np.ndarray],
        rec: Recorder,
        loss: float = 0.0,
        seed: int = 0,
        refuse: dict[c.CommandCode, int] | None = None,
    ) -> None:
        self.drones = {i: Drone(i, np.array(p, dtype=float)) for i, p in starts.items()}
        self.rec = rec
        self.rng = np.random.default_rng(seed)
        self.loss = loss
        self.refuse = refuse or {}
        self._seen = 0
        self.lost_copies = 0
        self.silent: set[int] = set()
        self.stuck: set[int] = set()
        """Drones whose LAND never completes (they stay armed in the air)."""
        self.d_hat: dict[int, tuple[float, float, float]] = {}
        """Force-observer estimates to report (default HOVER_D_HAT: a 0.8 kg drone's weight and
        a 1 N cable pull straight down)."""
        self.battery_pct: dict[int, int] = {}
        """Battery % to report (default 90)."""
        self.track_offset: dict[int, tuple[float, float, float]] = {}
        """Added to a drone's position (and its mocap): a tracking error."""
        self.fc_age: dict[int, float] = {}
        """s since the companion heard its flight controller (default 0.003)."""
        self.starved: set[int] = set()
        """Drones whose companion reports itself starved of CPU (TEL_STARVED)."""
        self.mocap_state: dict[int, str] = {}
        """Mocap health state to report (default OK)."""

    def _answer(self, d: Drone, seq: int, cmd: c.Command) -> c.Ack | None:
        if seq in d.acks:
            return d.acks[seq]
        result = 0
        if cmd.code in self.refuse and self.refuse[cmd.code] == d.id:
            result = 4
        elif cmd.code is c.CommandCode.SET_MODE:
            d.mode = int(cmd.p1)
        elif cmd.code is c.CommandCode.ARM:
            result = 0 if d.mode == MODE_GUIDED else 4
            d.armed = result == 0
        elif cmd.code is c.CommandCode.DISARM:
            d.armed = False
            d.controlling = False
        elif cmd.code is c.CommandCode.TAKEOFF:
            result = 0 if d.armed else 4
            d.target_z = cmd.p1
        elif cmd.code is c.CommandCode.START_CONTROL:
            d.controlling = True
        elif cmd.code is c.CommandCode.LAND:
            d.mode, d.controlling, d.landing = MODE_LAND, False, True
        elif cmd.code is c.CommandCode.DESCEND:  # the companion's own lowering, then LAND
            result = 0 if d.controlling else 2
            d.descending = d.controlling
            d.controlling, d.landing = False, d.controlling
        d.acted += 1
        ack = c.Ack(seq, cmd.code, result)
        d.acks[seq] = ack
        return ack

    def step(self, model: StationModel, now: float, dt: float) -> None:
        """Deliver new command copies, move the drones by dt, send telemetry and acks."""
        new = self.rec.commands[self._seen :]
        self._seen = len(self.rec.commands)
        for drone, seq, cmd in new:
            d = self.drones[drone]
            if drone in self.silent or self.rng.random() < self.loss:
                self.lost_copies += 1
                continue
            ack = self._answer(d, seq, cmd)
            if ack is not None:
                model.on_ack(drone, ack, now)
        sp = model.setpoints(now)
        for k, (i, d) in enumerate(self.drones.items()):
            if d.controlling and sp is not None:
                d.pos = np.array(sp[1].pos[k], dtype=float)
            elif d.landing and i not in self.stuck:
                d.pos[2] = max(d.pos[2] - 0.5 * dt, 0.0)
                if d.pos[2] <= 0.0:
                    d.armed, d.landing = False, False
            elif d.armed and d.target_z is not None:
                d.pos[2] = min(d.pos[2] + 0.5 * dt, d.target_z)
            if i in self.silent:
                continue
            flags = (
                (c.TEL_ARMED if d.armed else 0)
                | c.TEL_FC_LINK
                | c.TEL_STATE_FRESH
                | (c.TEL_CONTROLLING if d.controlling else 0)
                | (c.TEL_STARVED if i in self.starved else 0)
            )
            ref = tuple(map(float, d.pos))
            p = tuple(map(float, d.pos + np.asarray(self.track_offset.get(i, (0.0, 0.0, 0.0)))))
            tel = c.Telemetry(
                p,
                (0.0,) * 3,
                (0.0,) * 3,
                self.d_hat.get(i, HOVER_D_HAT),
                ref,
                0.0,
                0.0,
                400.0,
                50.0,
                12.4,
                0.01,
                self.fc_age.get(i, 0.003),
                0,
                d.mode,
                flags,
                c.SupervisorState.TRACKING,
                self.battery_pct.get(i, 90),
            )
            model.on_telemetry(i, tel, now)
            model.on_mocap_pose(i, p, (1.0, 0.0, 0.0, 0.0), True, now)
            state = self.mocap_state.get(i, "OK")
            model.on_mocap_health(i, api.MocapHealth(state=state, rate_hz=120.0), now)
