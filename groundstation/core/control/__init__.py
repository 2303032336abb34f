"""Controllers and observers: the paper's (eqs. 12–38) and two baselines, one interface."""

from __future__ import annotations

from groundstation.core.control.attitude import (
    AttitudeLoop,
    TorqueObserver,
    euler_accel_to_torque,
    gamma,
    torque_to_euler_accel,
)
from groundstation.core.control.baselines import CascadeController, NoObserverController
from groundstation.core.control.force import ForceObserver, MotorLag, force_control
from groundstation.core.control.gains import PAPER_PUBLISHED, CascadeGains, PaperGains
from groundstation.core.control.paper import PaperController
from groundstation.core.control.poles import LoopPoles, loop_report
from groundstation.core.control.thrust_direction import thrust_direction, thrust_vector
from groundstation.core.control.types import (
    AttitudeCommand,
    NavState,
    Reference,
    TeamController,
)
from groundstation.core.vehicle import TeamParams

CONTROLLER_NAMES: tuple[str, ...] = ("paper", "no-observer", "cascade")


def make_controller(
    name: str,
    team: TeamParams,
    paper_gains: PaperGains | None = None,
    cascade_gains: CascadeGains | None = None,
) -> TeamController:
    """A controller by name: "paper", "no-observer" or "cascade"."""
    if name == "paper":
        return PaperController(team, paper_gains)
    if name == "no-observer":
        return NoObserverController(team, paper_gains)
    if name == "cascade":
        return CascadeController(team, cascade_gains)
    raise ValueError(f"unknown controller {name!r}; valid names: {', '.join(CONTROLLER_NAMES)}")


__all__ = [
    "CONTROLLER_NAMES",
    "PAPER_PUBLISHED",
    "AttitudeCommand",
    "AttitudeLoop",
    "CascadeController",
    "CascadeGains",
    "ForceObserver",
    "LoopPoles",
    "MotorLag",
    "NavState",
    "NoObserverController",
    "PaperController",
    "PaperGains",
    "Reference",
    "TeamController",
    "TorqueObserver",
    "euler_accel_to_torque",
    "force_control",
    "gamma",
    "loop_report",
    "make_controller",
    "thrust_direction",
    "thrust_vector",
    "torque_to_euler_accel",
]
