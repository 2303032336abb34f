"""Assemble a SITL from a mission file or a bare team."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.core.vehicle import TeamParams, paper_team
from groundstation.sitl.model import CoreWorldModel, RigidQuads, VehicleModel
from groundstation.sitl.params import FIRMWARE_DIR, load_vehicle_params
from groundstation.sitl.sim import SitlSim


def team_layout(team: TeamParams, teams: int, spacing: float = 8.0) -> np.ndarray:
    """(n·teams, 2) floor positions: the paper's formation 1 per team, teams ``spacing`` m apart."""
    n = team.n
    base = np.array([[0.0, 0.0], [1.0, 0.6], [1.0, -0.6]])
    if n > 3:
        extra = np.array([[-1.0 - 0.8 * k, 0.0] for k in range(n - 3)])
        base = np.vstack([base, extra])
    base = base[:n]
    return np.vstack([base + np.array([spacing * k, 0.0]) for k in range(teams)])


def build_sim(
    mission: str | Path | None = None,
    teams: int = 1,
    mocap_direct: bool = True,
    model: str = "core",
    param_dir: str | Path = FIRMWARE_DIR,
    seed: int = 0,
    fc_divider: int = 2,
    drones: int = 3,
) -> SitlSim:
    """A :class:`SitlSim` for a mission (or the paper's team), optionally ``teams`` copies.

    ``model`` is ``"core"`` (the project's physics world with cables and payload) or ``"rigid"``
    (independent rigid bodies, no cables: the stand-alone model). Without a mission the team is
    the paper's, of ``drones`` quadcopters.
    """
    env = wind = sensors = None
    yaw = None
    if mission is not None:
        from groundstation.mission import load_mission

        m = load_mission(mission)
        team = m.team_params()
        start = np.asarray(m.team.start, dtype=float)
        one = start + m.initial_gammas()[:, :2]
        env, wind = m.environment(), m.wind()
        yaw = np.full(team.n * teams, np.deg2rad(m.team.yaw_deg))
        pos = np.vstack([one + np.array([8.0 * k, 0.0]) for k in range(teams)])
    else:
        team = paper_team(drones)
        pos = team_layout(team, teams)
    if teams > 1:
        team = team.tiled(teams)
    vm: VehicleModel
    if model == "core":
        vm = CoreWorldModel(team, pos, env=env, wind=wind, sensors=sensors, yaw=yaw, seed=seed)
    elif model == "rigid":
        vm = RigidQuads(team, np.c_[pos, np.zeros(len(pos))], seed=seed)
    else:
        raise ValueError(f"model must be 'core' or 'rigid', got {model!r}")
    # compile (or load from cache) every core kernel now, not in the first real-time periods
    from groundstation.core.warmup import warm_up

    warm_up()
    vm.step(np.zeros(team.n), np.zeros((team.n, 3)), 1)
    params = [load_vehicle_params(i + 1, param_dir) for i in range(team.n)]
    return SitlSim(vm, params, mocap_direct=mocap_direct, fc_divider=fc_divider)
