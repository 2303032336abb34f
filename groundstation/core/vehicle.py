"""Vehicle, cable and payload parameters of a team (plain frozen dataclasses of arrays).

Drones are indexed 0..n−1 along a leading axis everywhere in the core. Several teams may share one
vectorised world: ``payload_of[i]`` names the payload that drone i's cable holds, so a batch of B
teams of 3 is simply 3B drones and B payloads.

Defaults are the paper's team (section V.A): 0.8 kg quadcopters 40 cm across, 1.2 m massless cables,
a 0.3 kg point-mass payload. Inertia, thrust and torque limits, motor lag and drag are not given by
the paper; the values below are typical of a 40 cm, 0.8 kg quadcopter and are documented as such.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DroneParams:
    """One quadcopter. SI units."""

    mass: float = 0.8
    """kg, with battery (paper: 800 g)."""
    inertia: tuple[float, float, float] = (0.0085, 0.0085, 0.015)
    """Principal moments I_x, I_y, I_z, kg·m² (assumed; typical for a 40 cm quad)."""
    radius: float = 0.20
    """Half the width, m (paper: 40 cm square frame). Used as a disc for clearance."""
    height: float = 0.12
    """Body height, m; clearance treats the drone as a short cylinder radius × height."""
    f_max: float = 20.0
    """Maximum collective thrust, N (thrust-to-weight ≈ 2.5 for 0.8 kg)."""
    tau_max: tuple[float, float, float] = (1.2, 1.2, 0.15)
    """Torque limits about body x, y, z, N·m."""
    motor_tau: float = 0.02
    """First-order motor (thrust and torque) time constant, s."""
    drag_area: float = 0.04
    """C_d·A for the body, m² (quadratic drag ½ ρ C_d A |v_rel| v_rel)."""
    cable_length: float = 1.2
    """m (paper: 1.2 m, massless)."""


@dataclass(frozen=True)
class PayloadParams:
    mass: float = 0.3
    """kg (paper: 300 g, point mass)."""
    drag_area: float = 0.01
    """C_d·A, m²."""
    radius: float = 0.05
    """m, for clearance only (the dynamics treat it as a point)."""


@dataclass(frozen=True)
class CableParams:
    """Tension-only cable model: T = max(0, k (d − l) + c ḋ) while d > l, else 0."""

    stiffness: float = 5000.0
    """N/m. 0.3 kg hanging stretches it 0.6 mm: effectively inextensible for control."""
    damping: float = 4.0
    """N·s/m, only while taut; never makes T negative, so no energy is created."""


@dataclass(frozen=True)
class TeamParams:
    """Arrays over drones (leading axis n) and payloads (leading axis p)."""

    mass: Array
    inertia: Array  # (n, 3)
    radius: Array
    height: Array
    f_max: Array
    tau_max: Array  # (n, 3)
    motor_tau: Array
    drag_area: Array
    cable_length: Array
    payload_of: NDArray[np.int64]  # (n,) index of the payload each drone's cable holds
    payload_mass: Array  # (p,)
    payload_drag_area: Array  # (p,)
    payload_radius: Array  # (p,)
    cable: CableParams = field(default_factory=CableParams)
    air_density: float = 1.225

    @property
    def n(self) -> int:
        return int(self.mass.shape[0])

    @property
    def n_payloads(self) -> int:
        return int(self.payload_mass.shape[0])

    @staticmethod
    def from_drones(
        drones: list[DroneParams],
        payload: PayloadParams | None = None,
        cable: CableParams | None = None,
    ) -> TeamParams:
        """One team: every drone's cable holds the same payload."""
        payload = payload or PayloadParams()
        return TeamParams(
            mass=np.array([d.mass for d in drones], dtype=float),
            inertia=np.array([d.inertia for d in drones], dtype=float),
            radius=np.array([d.radius for d in drones], dtype=float),
            height=np.array([d.height for d in drones], dtype=float),
            f_max=np.array([d.f_max for d in drones], dtype=float),
            tau_max=np.array([d.tau_max for d in drones], dtype=float),
            motor_tau=np.array([d.motor_tau for d in drones], dtype=float),
            drag_area=np.array([d.drag_area for d in drones], dtype=float),
            cable_length=np.array([d.cable_length for d in drones], dtype=float),
            payload_of=np.zeros(len(drones), dtype=np.int64),
            payload_mass=np.array([payload.mass]),
            payload_drag_area=np.array([payload.drag_area]),
            payload_radius=np.array([payload.radius]),
            cable=cable or CableParams(),
        )

    def tiled(self, teams: int) -> TeamParams:
        """B copies of this team in one vectorised world (for batched evaluation)."""
        if teams < 1:
            raise ValueError(f"teams must be >= 1, got {teams}")
        p = self.n_payloads

        def rep(a: np.ndarray) -> np.ndarray:
            return np.concatenate([a] * teams, axis=0)

        return replace(
            self,
            mass=rep(self.mass),
            inertia=rep(self.inertia),
            radius=rep(self.radius),
            height=rep(self.height),
            f_max=rep(self.f_max),
            tau_max=rep(self.tau_max),
            motor_tau=rep(self.motor_tau),
            drag_area=rep(self.drag_area),
            cable_length=rep(self.cable_length),
            payload_of=np.concatenate([self.payload_of + k * p for k in range(teams)]),
            payload_mass=rep(self.payload_mass),
            payload_drag_area=rep(self.payload_drag_area),
            payload_radius=rep(self.payload_radius),
        )


def paper_team(n: int = 3) -> TeamParams:
    """The paper's team of n identical quadcopters and its 0.3 kg payload."""
    return TeamParams.from_drones([DroneParams() for _ in range(n)])
