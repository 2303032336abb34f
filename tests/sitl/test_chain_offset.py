"""The real-time chain without sockets: the SITL's simulation core (its flight controllers' own
navigation estimate, attitude loop, the core world with cables and payload, IMU/AHRS/mocap
models) flown by the companion's force loop, in fast time. At hover its steady tracking offset
against truth must stay small: a biased flight-controller velocity estimate (no accelerometer-bias
state) once made it 1-1.7 cm per drone here (and 1.2-1.9 cm RMS over the e2e experiment 1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.companion.control import FcState, ForceLoop
from groundstation.core.control.gains import PaperGains
from groundstation.core.vehicle import DroneParams
from groundstation.sitl.build import build_sim
from groundstation.sitl.codec import mavlink
from groundstation.sitl.fc import GUIDED

MISSION = Path(__file__).resolve().parents[2] / "mission_files/paper_exp1_dynamic_formation.yaml"
OFFSET_BAR = 0.004
"""m: measured 0.01-0.09 cm with the bias state and the mocap delay fused (1.06-1.65 cm before)."""


def test_hover_offset_of_the_sitl_and_companion_chain() -> None:
    sim = build_sim(MISSION, mocap_direct=True)
    nav, n = sim.nav, sim.n
    for _ in range(100):  # external navigation fused for a while
        sim.step()
    for fc in sim.fcs:
        assert fc.set_mode(GUIDED, sim.t)
        assert fc._arm(sim.t, True)[0] == mavlink.MAV_RESULT_ACCEPTED
        assert fc._takeoff(sim.t, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    while sim.t < 12.0:
        sim.step()
    team = sim.team
    loops = [
        ForceLoop(DroneParams(mass=float(team.mass[i]), f_max=float(team.f_max[i])), PaperGains())
        for i in range(n)
    ]

    def state(i: int) -> FcState:
        tb = int((sim.t - sim.fcs[i].boot) * 1000)
        return FcState(
            tuple(map(float, np.float32(nav.pos[i]))),
            tuple(map(float, np.float32(nav.vel[i]))),
            tuple(nav.euler[i]),
            tuple(nav.omega_body[i]),
            tuple(nav.acc[i]),
            tb / 1000.0,
            sim.t,
            tb,
        )

    for i in range(n):
        loops[i].reset(state(i))
    hold = nav.pos.copy()
    yaw = nav.euler[:, 2].copy()
    t0 = sim.t
    errs = []
    while sim.t < t0 + 10.0:
        for i in range(n):
            st = state(i)
            tgt = loops[i].step(st, hold[i], (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), float(yaw[i]))
            msg = mavlink.MAVLink_set_attitude_target_message(
                st.time_boot_ms, sim.fcs[i].sysid, 1, 7, list(tgt.q_ned), 0, 0, 0, tgt.thrust_norm
            )
            sim.handle(i, 0, msg)
        sim.step()
        if sim.t > t0 + 5.0:
            errs.append(sim.model.pos() - hold)
    offset = np.linalg.norm(np.mean(errs, axis=0), axis=1)
    print("hover offset, cm:", np.round(offset * 100, 2))
    assert (offset < OFFSET_BAR).all(), offset
