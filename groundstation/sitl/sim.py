"""The SITL's simulation core: n flight controllers flying one vehicle model. No I/O, no clock.

Each :meth:`SitlSim.step` is one control period (``CSP_CTRL_HZ``, 200 Hz by default): read the
sensors, let every flight controller's estimator predict (and, with ``mocap_direct``, fuse its own
mocap pose), tick the flight controllers, run the vectorised controllers over all vehicles, and
advance the physics ``steps_per_period`` steps (1 kHz physics: 5 steps) with the commands held.

Control: position-type setpoints (GUIDED position/velocity/acceleration targets, take-off, LAND,
LOITER, BRAKE) go through the core's ``cascade`` force loop; every attitude (from the force loop or
from SET_ATTITUDE_TARGET) is flown by the paper's thrust-direction loop with its torque observer
(:class:`~groundstation.core.control.attitude.AttitudeLoop`), gains from the ``CSP_*`` parameters.
Both loops run once per control period.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from groundstation.core.control import CascadeController, PaperController
from groundstation.core.control.types import NavState, Reference
from groundstation.core.frames import GRAVITY
from groundstation.sitl.codec import MAVLink_message
from groundstation.sitl.estimator import NavBank
from groundstation.sitl.fc import (
    SP_ATT,
    SP_ATT_CLIMB,
    SP_OFF,
    SP_POS,
    FlightController,
    Outgoing,
    VehicleSpec,
)
from groundstation.sitl.model import MocapFrame, VehicleModel
from groundstation.sitl.params import ParamStore, cascade_gains, paper_gains

Array = np.ndarray

CLIMB_P = 4.0
"""1/s, vertical-speed loop of climb-rate setpoints (ALT_HOLD, GUIDED_NOGPS, LAND without nav)."""
CLIMB_I = 2.0
CLIMB_I_LIMIT = 4.0
BARO_FALLBACK_AFTER = 0.3
"""s without external navigation after which the estimator fuses the barometer for height."""
BARO_NOISE = 0.05
"""m, white noise of the simulated barometer"""


class SitlSim:
    """n simulated ArduPilot flight controllers on a :class:`VehicleModel`."""

    def __init__(
        self,
        model: VehicleModel,
        params: list[ParamStore],
        mocap_direct: bool = True,
        n_links: int = 2,
        fc_divider: int = 2,
    ) -> None:
        team = model.params
        n = team.n
        if len(params) != n:
            raise ValueError(f"{len(params)} parameter sets for {n} vehicles")
        self.model = model
        self.team = team
        self.n = n
        self.mocap_direct = mocap_direct
        rate = float(params[0]["CSP_CTRL_HZ"])
        self.steps_per_period = max(1, round(1.0 / (rate * model.dt)))
        self.period = self.steps_per_period * model.dt
        self.fc_divider = max(1, int(fc_divider))
        self.nav = NavBank(n)
        self.fcs = [
            FlightController(
                params[i],
                self.nav,
                i,
                VehicleSpec(float(team.mass[i]), float(team.f_max[i])),
                n_links=n_links,
                now=model.t,
            )
            for i in range(n)
        ]
        self._pg = paper_gains(params[0])
        self.cascade = CascadeController(team, cascade_gains(params[0]))
        self.paper = PaperController(team, self._pg)
        self.att = self.paper.attitude
        self._param_versions = [-1] * n
        self._apply_gains()
        r = model.poll()
        self.nav.predict(r.t, r.gyro, r.accel, r.euler)
        ns = self.nav.state()
        self.cascade.reset(ns)
        self.att.reset(ns.euler, ns.omega)
        self._kind = np.zeros(n, dtype=np.int64)
        self._climb_i = np.zeros(n)
        self._ref = Reference.hold(ns.pos)
        self._euler_sp = np.zeros((n, 3))
        self._thrust_sp = np.zeros(n)
        self._climb_sp = np.zeros(n)
        self.thrust = np.zeros(n)
        self.torque = np.zeros((n, 3))
        self._count = 0
        self._rng = np.random.default_rng(1234)
        self._baro_drift = np.zeros(n)
        self.mocap_listeners: list[Callable[[MocapFrame], None]] = []
        """Called with every mocap frame (the SITL publishes these for the ground station)."""
        self.step_listeners: list[Callable[[], None]] = []
        """Called after every control period (e.g. the test-only truth publisher)."""

    @property
    def t(self) -> float:
        return float(self.model.t)

    @property
    def ticks(self) -> int:
        """Control periods run; the flight controllers tick when it is a multiple of
        ``fc_divider``."""
        return self._count

    def _baro(self) -> Array:
        """Barometric height: true height, a slow drift and noise (ArduPilot always has a baro)."""
        self._baro_drift += self._rng.normal(0.0, 0.002, self.n)
        return self.model.pos()[:, 2] + self._baro_drift + self._rng.normal(0, BARO_NOISE, self.n)

    def handle(self, i: int, link: int, msg: MAVLink_message) -> list[Outgoing]:
        """One decoded message for vehicle ``i`` on link ``link``, at the current sim time."""
        return self.fcs[i].handle(link, msg, self.t)

    def _apply_gains(self) -> None:
        """Per-vehicle thrust-direction gains from each vehicle's CSP_* parameters, and the
        injected mocap fault SIM_MOCAP_FAIL (the mocap system loses the vehicle's body: its
        frames carry it as not tracked) of each vehicle whose parameters changed."""
        versions = [fc.params.version for fc in self.fcs]
        if versions == self._param_versions:
            return
        for i, (fc, v) in enumerate(zip(self.fcs, self._param_versions, strict=True)):
            if fc.params.version != v:
                self.model.mocap_dropout[i] = fc.params["SIM_MOCAP_FAIL"] != 0
        self._param_versions = versions
        gains = [paper_gains(fc.params) for fc in self.fcs]
        self.att.k3 = np.array([g.k3 for g in gains])
        self.att.k4 = np.array([g.k4 for g in gains])
        self.att.k5 = np.array([g.k5 for g in gains])

    def _reset_vehicles(self, rows: Array, ns: NavState) -> None:
        """Vehicles ``rows`` (re)start: their loops start afresh from ``ns``, the others' go on."""
        self.cascade.reset(ns, rows=rows)
        self.att.reset(ns.euler, ns.omega, rows=rows)
        self._climb_i[rows] = 0.0

    def step(self) -> list[tuple[int, Outgoing]]:
        """One control period. Returns the flight controllers' periodic messages."""
        n = self.n
        r = self.model.poll()
        t = r.t
        nav = self.nav
        nav.predict(t, r.gyro, r.accel, r.euler)
        if r.mocap is not None:
            self._on_mocap(r.mocap, t)
        stale = (t - nav.last_nav) > BARO_FALLBACK_AFTER
        if stale.any():
            nav.correct_height(stale, self._baro(), self.period)
        out: list[tuple[int, Outgoing]] = []
        self._count += 1
        if self._count % self.fc_divider == 0:
            for i, fc in enumerate(self.fcs):
                for o in fc.tick(t):
                    out.append((i, o))
            self._apply_gains()
        # gather setpoints
        kind = np.empty(n, dtype=np.int64)
        ref = self._ref
        for i, fc in enumerate(self.fcs):
            sp = fc.sp
            k = sp.kind
            kind[i] = k
            if k == SP_POS:
                ref.pos[i] = sp.pos
                ref.vel[i] = sp.vel
                ref.acc[i] = sp.acc
                ref.yaw[i] = sp.yaw
            elif k != SP_OFF:
                self._euler_sp[i] = sp.euler
                self._thrust_sp[i] = sp.thrust
                self._climb_sp[i] = sp.climb
        ns = nav.state()
        started = (self._kind == SP_OFF) & (kind != SP_OFF)
        if started.any():
            self._reset_vehicles(np.flatnonzero(started), ns)
        self._kind = kind
        not_pos = kind != SP_POS
        if not_pos.any():
            ref.pos[not_pos] = ns.pos[not_pos]
            ref.vel[not_pos] = ns.vel[not_pos]
            ref.acc[not_pos] = 0.0
            ref.yaw[not_pos] = ns.euler[not_pos, 2]
        dt = self.period
        cmd = self.cascade.force_step(dt, ns, ref)
        thrust = np.asarray(cmd.thrust, dtype=float).copy()
        euler_d = np.asarray(cmd.euler, dtype=float).copy()
        att = kind == SP_ATT
        if att.any():
            euler_d[att] = self._euler_sp[att]
            thrust[att] = self._thrust_sp[att]
        climb = kind == SP_ATT_CLIMB
        if climb.any():
            e = self._euler_sp[climb]
            euler_d[climb] = e
            err = self._climb_sp[climb] - ns.vel[climb, 2]
            self._climb_i[climb] = np.clip(
                self._climb_i[climb] + CLIMB_I * err * dt, -CLIMB_I_LIMIT, CLIMB_I_LIMIT
            )
            tilt = np.maximum(np.cos(ns.euler[climb, 0]) * np.cos(ns.euler[climb, 1]), 0.5)
            a_z = GRAVITY + CLIMB_P * err + self._climb_i[climb]
            thrust[climb] = self.team.mass[climb] * a_z / tilt
        thrust = np.clip(thrust, 0.0, self.team.f_max)
        tau = self.att.step(dt, ns.euler, ns.omega, euler_d)
        off = kind == SP_OFF
        if off.any():
            thrust[off] = 0.0
            tau[off] = 0.0
            self.att.tau_cmd[off] = 0.0
        self.thrust = thrust
        self.torque = tau
        for i, fc in enumerate(self.fcs):
            fc.thrust_out = float(thrust[i])
        self.model.step(thrust, tau, self.steps_per_period)
        for cb in self.step_listeners:
            cb()
        return out

    def _on_mocap(self, frame: MocapFrame, t: float) -> None:
        for cb in self.mocap_listeners:
            cb(frame)
        if not self.mocap_direct:
            return
        q = frame.quat
        yaw = np.arctan2(
            2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2)
        )
        for i in np.flatnonzero(frame.valid):
            self.fcs[i].external_nav(t, frame.pos[i], float(yaw[i]))
