"""Compile (or load from numba's on-disk cache) every kernel of the core before real time starts.

The core's hot loops are numba kernels compiled on first call (``cache=True`` keeps the machine
code in ``__pycache__``). A first call inside a real-time loop would stall it for seconds on a
fresh install: a SITL vehicle would fall, a companion would miss its deadlines. Real-time shells
call :func:`warm_up` at start-up; CI calls it once before the tests so that every subprocess finds
the cache hot. Pure: it runs the public APIs on a small throwaway team; no I/O of its own.
"""

from __future__ import annotations

import numpy as np


def warm_up(n: int = 3) -> None:
    """Run every compiled path once on a throwaway team of ``n`` drones."""
    from groundstation.core import frames
    from groundstation.core.control import PaperController, PaperGains, make_controller
    from groundstation.core.control.types import Reference
    from groundstation.core.estimation import NavEstimator
    from groundstation.core.physics.sensors import SensorSuite
    from groundstation.core.physics.world import World
    from groundstation.core.planning.equilibrium import hanging_equilibrium_many
    from groundstation.core.vehicle import paper_team

    team = paper_team(n)
    pos = np.column_stack([np.arange(n, dtype=float), np.zeros(n), np.full(n, 1.5)])
    world = World(team)
    world.reset(pos[:, :2])
    world.step(np.zeros(n), np.zeros((n, 3)), 1)
    world.step(np.full(n, 1.0), np.zeros((n, 3)), 3)
    sensors = SensorSuite(world)
    est = NavEstimator(n)
    est.reset(world.drone_pos, yaw=np.zeros(n))
    r = sensors.poll()
    est.predict(0.0025, r.imu.accel, r.imu.gyro, r.ahrs_euler)
    est.update_mocap(0.0, world.drone_pos, np.zeros(n), np.ones(n, dtype=bool))
    nav = est.nav()
    ref = Reference.hold(pos)
    for name in ("paper", "no-observer", "cascade"):
        ctl = make_controller(name, team)
        ctl.reset(nav)
        cmd = ctl.force_step(0.0025, nav, ref)
        ctl.attitude_step(0.005, nav, cmd)
    # the SITL flies the attitude loop alone, with per-vehicle gain rows
    g = PaperGains()
    loop = PaperController(team, g).attitude
    loop.k3, loop.k4, loop.k5 = (np.tile(np.asarray(k, float), (n, 1)) for k in (g.k3, g.k4, g.k5))
    loop.reset(nav.euler, nav.omega)
    loop.step(0.005, nav.euler, nav.omega, nav.euler)
    q = frames.euler_to_quat(nav.euler)
    frames.quat_to_rot_fast(q)
    frames.quat_to_euler_fast(q)
    frames.euler_to_rot_fast(nav.euler)
    frames.body_rates_to_euler_rates_fast(nav.euler, nav.omega)
    hanging_equilibrium_many(pos[None, :, :], team.cable_length, float(team.payload_mass[0]))
