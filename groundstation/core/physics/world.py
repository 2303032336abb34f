"""The physics world: n quadcopters, their cables and payloads, floor, obstacles and wind.

Equations (2), (4) and (28) of the paper with a tension-only spring–damper cable, first-order motor
lag, quadratic drag in the wind and inelastic floor contact; see :mod:`._kernel` for the step.
Several teams share one world through ``TeamParams.payload_of`` (drones of different teams never
interact: cables only reach their own payload and drone–drone collisions are checked only inside a
team). Deterministic for a seed; fixed dt; no clocks, no I/O.

Usage::

    w = World(paper_team(), env, WindConfig(), dt=0.001, seed=0)
    w.reset(drone_pos)                     # drones and payloads resting on the floor
    w.step(thrust (n,), torque (n, 3), steps=5)
    w.drone_pos, w.tension, w.true_force_disturbance(), w.pop_events()
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from groundstation.core import frames
from groundstation.core.geometry import Clearances, Environment, clearances
from groundstation.core.physics import _kernel as K  # noqa: N812
from groundstation.core.physics.wind import WindConfig, WindState
from groundstation.core.vehicle import TeamParams

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ContactConfig:
    friction: float = 0.8
    """Coulomb friction coefficient with the floor."""
    crash_speed: float = 2.0
    """A floor impact faster than this (m/s, vertical) is a collision event (a crash)."""
    min_slack_time: float = 0.02
    """A cable must stay slack (both ends airborne) this long, s, to make a slack event; the
    spring mode's brief unloadings when a cable snaps taut are not reported."""


@dataclass(frozen=True)
class CollisionEvent:
    """A body started touching an obstacle. Any collision is a mission failure."""

    t: float
    body: str
    """"drone", "payload" or "cable"."""
    index: int
    """Drone index (drones and cables) or payload index."""
    obstacle: str
    """A box name, "ceiling", "floor" (a crash: impact faster than crash_speed) or "drone"."""
    position: tuple[float, float, float]
    """The body's position (a cable's: its drone's)."""
    depth: float
    """Signed clearance at detection (< 0); −impact speed for floor crashes; 0 for cables."""
    other: int = -1
    """The other drone (obstacle "drone") or the cable's payload."""


@dataclass(frozen=True)
class SlackEvent:
    """A cable went slack while its drone and payload were both airborne (and stayed slack at
    least ``ContactConfig.min_slack_time``)."""

    t: float
    """When it went slack."""
    drone: int
    payload: int
    position: tuple[float, float, float]
    """The drone's position when the event was recorded."""


def _team_pairs(payload_of: NDArray[np.int64]) -> NDArray[np.int64]:
    """The drone pairs (a < b) that share a payload, in (a, b) order; linear in the drones
    (grouped by payload first: the all-pairs scan took 0.8 s for 3000 drones)."""
    groups: dict[int, list[int]] = {}
    for i, v in enumerate(payload_of.tolist()):
        groups.setdefault(v, []).append(i)
    pairs = sorted((a, b) for g in groups.values() for k, a in enumerate(g) for b in g[k + 1 :])
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


PARALLEL_MIN_DRONES = 128
"""Drones from which ``World(parallel=None)`` steps its islands on threads. Waking the other
thread cost ~50 µs per parallel region on the 2-vCPU reference machine (OpenMP, measured before
the TBB layer, which wakes faster: the break-even is likely lower now), and two threads give
1.46x one (bench/bench_cores.py): the fast loop (~1.1 µs per drone and tick) breaks even near
140 drones (BENCHMARKS.md). A world stepped alone for a few steps per call gains later still."""


def _islands(
    payload_of: NDArray[np.int64], n_payloads: int, pairs: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Rows (d0, d1, p0, p1, m0, m1): the drones, payloads and drone pairs of each independent
    island (a payload and its drones). Drones must be grouped by payload in payload order (as
    ``TeamParams.tiled`` lays teams out); otherwise the world is one island."""
    n = len(payload_of)
    m = pairs.shape[0]
    if n == 0 or n_payloads < 2 or np.any(np.diff(payload_of) < 0):
        return np.array([[0, n, 0, n_payloads, 0, m]], dtype=np.int64)
    j = np.arange(n_payloads)
    d = np.searchsorted(payload_of, j, side="left"), np.searchsorted(payload_of, j, side="right")
    pa = payload_of[pairs[:, 0]] if m else np.zeros(0, dtype=np.int64)
    mm = np.searchsorted(pa, j, side="left"), np.searchsorted(pa, j, side="right")
    return np.column_stack([d[0], d[1], j, j + 1, mm[0], mm[1]]).astype(np.int64)


class World:
    """A vectorised world of quadcopters carrying cable-suspended point-mass payloads."""

    def __init__(
        self,
        team: TeamParams,
        env: Environment | None = None,
        wind: WindConfig | None = None,
        dt: float = 0.001,
        seed: int = 0,
        contact: ContactConfig | None = None,
        event_capacity: int = 1024,
        parallel: bool | None = None,
    ) -> None:
        """``parallel``: step the independent islands (a payload and its drones; in a batched
        world, the teams) on numba's threads; the same result bit for bit either way. None:
        when there are at least 2 islands and PARALLEL_MIN_DRONES drones (below that waking the
        threads costs more than they save)."""
        self.team = team
        self.env = env or Environment()
        self.wind_config = wind or WindConfig()
        self.contact = contact or ContactConfig()
        self.dt = float(dt)
        self.seed = int(seed)
        n, p = team.n, team.n_payloads
        self.n, self.n_payloads = n, p
        P = np.zeros((n, K.NP))
        P[:, K.P_M] = team.mass
        P[:, K.P_J : K.P_J + 3] = team.inertia
        P[:, K.P_R] = team.radius
        P[:, K.P_H] = team.height
        P[:, K.P_FMAX] = team.f_max
        P[:, K.P_TMAX : K.P_TMAX + 3] = team.tau_max
        P[:, K.P_ALPHA] = 1.0 - np.exp(-self.dt / np.maximum(team.motor_tau, 1e-9))
        P[:, K.P_CDA] = team.drag_area
        P[:, K.P_LEN] = team.cable_length
        P[:, K.P_DTM] = self.dt / team.mass
        P[:, K.P_DTJ : K.P_DTJ + 3] = self.dt / team.inertia
        self._P = P
        Q = np.zeros((p, K.NQ))
        Q[:, K.Q_M] = team.payload_mass
        Q[:, K.Q_CDA] = team.payload_drag_area
        Q[:, K.Q_R] = team.payload_radius
        Q[:, K.Q_DTM] = self.dt / team.payload_mass
        self._Q = Q
        self._pof = np.ascontiguousarray(team.payload_of, dtype=np.int64)
        self._pairs = _team_pairs(self._pof)
        self._isl = _islands(self._pof, p, self._pairs)
        n_isl = self._isl.shape[0]
        self.parallel = (
            (n_isl >= 2 and n >= PARALLEL_MIN_DRONES) if parallel is None else bool(parallel)
        )
        cap = int(event_capacity) if n_isl == 1 else max(64, int(event_capacity) // n_isl)
        self._ev_fc = np.zeros((n_isl * cap, 5))
        self._ev_ic = np.zeros((n_isl * cap, 4), dtype=np.int64)
        self._ev_nc = np.zeros((n_isl, 2), dtype=np.int64)
        lo, hi = self.env.box_arrays()
        self._box_lo, self._box_hi = np.ascontiguousarray(lo), np.ascontiguousarray(hi)
        self._obstacles = (*(b.name for b in self.env.boxes), "ceiling", "floor", "drone")
        S = np.zeros(K.NS)
        S[K.S_DT] = self.dt
        S[K.S_G] = frames.GRAVITY
        S[K.S_RHO] = team.air_density
        S[K.S_K] = team.cable.stiffness
        S[K.S_C] = team.cable.damping
        S[K.S_FLOOR] = self.env.floor_z
        S[K.S_CEIL] = np.inf if self.env.ceiling_z is None else self.env.ceiling_z
        S[K.S_MU] = self.contact.friction
        S[K.S_CRASH] = self.contact.crash_speed
        S[K.S_SLACK] = self.contact.min_slack_time
        self._S = S
        self._wind = WindState(self.wind_config, n + p, seed=self.seed)
        self._wconst = np.asarray(self.wind_config.constant, dtype=float)
        self._gust_steps = max(1, round(1.0 / (self.wind_config.update_hz * self.dt)))
        self._ev_f = np.zeros((event_capacity, 5))
        self._ev_i = np.zeros((event_capacity, 4), dtype=np.int64)
        self._ev_n = np.zeros(2, dtype=np.int64)
        self._cmd = np.zeros((n, 4))
        self.reset(np.zeros((n, 2)))

    # --- setup ------------------------------------------------------------------------------

    def reset(
        self,
        drone_pos: ArrayLike,
        yaw: ArrayLike | None = None,
        payload_pos: ArrayLike | None = None,
        drone_vel: ArrayLike | None = None,
        payload_vel: ArrayLike | None = None,
        fixed: ArrayLike | None = None,
        seed: int | None = None,
        max_stretch: float = 0.02,
    ) -> None:
        """Place the bodies and clear time, events, motors and wind.

        ``drone_pos`` is (n, 3), or (n, 2) for drones resting on the floor. ``payload_pos`` (p, 3)
        defaults to resting on the floor under the mean of its drones. ``fixed`` (n,) bool holds
        drones in place (an anchor: no integration, zero velocity; their cables still pull).
        Thrust starts at zero. Raises ValueError when a cable would start stretched more than
        ``max_stretch`` m (a huge spring force: almost always a mistake).
        """
        n, p = self.n, self.n_payloads
        dp = np.asarray(drone_pos, dtype=float).reshape(n, -1)
        X = np.zeros((n, K.NX))
        X[:, 0:2] = dp[:, 0:2]
        floor = self.env.floor_z
        X[:, 2] = dp[:, 2] if dp.shape[1] == 3 else floor + 0.5 * self.team.height
        yaw = np.zeros(n) if yaw is None else np.broadcast_to(np.asarray(yaw, float), (n,))
        X[:, K.X_QUAT] = np.cos(0.5 * yaw)
        X[:, K.X_QUAT + 3] = np.sin(0.5 * yaw)
        if drone_vel is not None:
            X[:, 3:6] = np.asarray(drone_vel, dtype=float).reshape(n, 3)
        X[:, K.X_CONTACT] = X[:, 2] <= floor + 0.5 * self.team.height + 1e-9
        Y = np.zeros((p, K.NY))
        if payload_pos is None:
            for j in range(p):
                sel = self._pof == j
                Y[j, 0:2] = X[sel, 0:2].mean(axis=0) if sel.any() else 0.0
            Y[:, 2] = floor + self.team.payload_radius
        else:
            Y[:, 0:3] = np.asarray(payload_pos, dtype=float).reshape(p, 3)
        if payload_vel is not None:
            Y[:, 3:6] = np.asarray(payload_vel, dtype=float).reshape(p, 3)
        Y[:, K.Y_CONTACT] = Y[:, 2] <= floor + self.team.payload_radius + 1e-9
        self._X, self._Y = X, Y
        self._P[:, K.P_FIXED] = 0.0 if fixed is None else np.asarray(fixed, dtype=bool)
        self._S[K.S_T] = 0.0
        self._tension = np.zeros(n)
        self._taut = np.zeros(n, dtype=np.bool_)
        self._slack_since = np.full(n, np.nan)
        self._dforce = np.zeros((n, 3))
        self._wind_out = np.zeros((n + p, 3))
        nb = len(self.env.boxes)
        self._coll = np.zeros((2 * n + p, nb + 3), dtype=np.int8)
        self._pair_coll = np.zeros(self._pairs.shape[0], dtype=np.int8)
        self._coll[:n, nb + 1] = X[:, K.X_CONTACT]
        self._coll[n : n + p, nb + 1] = Y[:, K.Y_CONTACT]
        self._ev_n[:] = 0
        self._ev_nc[:] = 0
        self._events_read = 0
        self.collisions: list[CollisionEvent] = []
        self.slack_events: list[SlackEvent] = []
        self._cmd[:] = 0.0
        self._wind.reset(self.seed if seed is None else seed)
        self._gp, self._bp = self._wind.kernel_arrays(self._gust_steps * self.dt)
        self._noise = self._wind.draw_block(64)
        # [row of the noise block, steps to the next wind update, steps between updates,
        #  island ranges for the parallel kernel (numba's thread count)]
        self._nstate = np.array(
            [0, self._gust_steps, self._gust_steps, numba.get_num_threads()], dtype=np.int64
        )
        # initialise tensions, taut flags and the disturbance read-out without moving anything
        self._refresh_cables()
        ext = np.linalg.norm(Y[self._pof, 0:3] - X[:, 0:3], axis=1) - self.team.cable_length
        if ext.size and ext.max() > max_stretch:
            i = int(np.argmax(ext))
            raise ValueError(
                f"cable {i} starts stretched {ext[i]:.3f} m beyond its length "
                f"(tension {self.team.cable.stiffness * ext[i]:.0f} N): place the payload closer"
            )
        self._pack()

    def _pack(self) -> None:
        """Copy the kernel's arrays into three flat buffers and rebind them as views."""
        ws = self._wind
        src = {
            "X": self._X, "P": self._P, "Y": self._Y, "Q": self._Q, "cmd": self._cmd,
            "S": self._S, "box_lo": self._box_lo, "box_hi": self._box_hi, "wc": self._wconst,
            "gust": ws.gust, "B": ws.blowers, "bspeed": ws.speed, "bu": ws.u, "gp": self._gp,
            "bp": self._bp, "noise": self._noise, "tension": self._tension,
            "slack_since": self._slack_since, "dforce": self._dforce, "wind_out": self._wind_out,
            "ev_f": self._ev_f, "pof": self._pof, "nstate": self._nstate, "pairs": self._pairs,
            "ev_i": self._ev_i, "ev_n": self._ev_n, "taut": self._taut, "coll": self._coll,
            "pair_coll": self._pair_coll, "isl": self._isl, "ev_fc": self._ev_fc,
            "ev_ic": self._ev_ic, "ev_nc": self._ev_nc,
        }  # fmt: skip
        layout = []
        bufs = []
        views: dict[str, np.ndarray] = {}
        for order, dtype in ((K.FLOATS, np.float64), (K.INTS, np.int64), (K.INT8S, np.int8)):
            size = sum(int(np.asarray(src[name]).size) for name, _ in order)
            buf = np.zeros(max(size, 1), dtype=dtype)
            off = 0
            for name, ndim in order:
                a = np.asarray(src[name])
                rows = a.shape[0] if a.ndim else 1
                cols = a.shape[1] if ndim == 2 else 1
                v = buf[off : off + rows * cols]
                v[:] = a.reshape(-1)
                views[name] = v.reshape(rows, cols) if ndim == 2 else v
                layout.append((off, rows, cols))
                off += rows * cols
            bufs.append(buf)
        self._F, self._I, self._C = bufs
        self._L = np.array(layout, dtype=np.int64)
        v = views
        self._X, self._P, self._Y, self._Q, self._cmd = v["X"], v["P"], v["Y"], v["Q"], v["cmd"]
        self._S, self._box_lo, self._box_hi, self._wconst = (
            v["S"],
            v["box_lo"],
            v["box_hi"],
            v["wc"],
        )
        ws.gust, ws.blowers, ws.speed, ws.u = v["gust"], v["B"], v["bspeed"], v["bu"]
        self._gp, self._bp, self._noise = v["gp"], v["bp"], v["noise"]
        self._tension, self._slack_since, self._dforce = v["tension"], v["slack_since"], v["dforce"]
        self._wind_out, self._ev_f, self._pof, self._nstate = (
            v["wind_out"],
            v["ev_f"],
            v["pof"],
            v["nstate"],
        )
        self._pairs, self._ev_i, self._ev_n = v["pairs"], v["ev_i"], v["ev_n"]
        self._taut, self._coll, self._pair_coll = v["taut"], v["coll"], v["pair_coll"]
        self._isl, self._ev_fc, self._ev_ic, self._ev_nc = (
            v["isl"], v["ev_fc"], v["ev_ic"], v["ev_nc"]
        )  # fmt: skip
        self._run = K.run_packed_parallel if self.parallel else K.run_packed

    def set_fixed(self, fixed: ArrayLike) -> None:
        """Hold (True) or release drones (an anchor option for tests and ground rigs)."""
        self._P[:, K.P_FIXED] = np.asarray(fixed, dtype=bool)

    def _refresh_cables(self) -> None:
        d = self._Y[self._pof, 0:3] - self._X[:, 0:3]
        dist = np.linalg.norm(d, axis=1)
        ext = dist - self.team.cable_length
        self._taut = ext > 0
        self._tension = np.where(self._taut, self.team.cable.stiffness * np.maximum(ext, 0), 0.0)

    # --- stepping ---------------------------------------------------------------------------

    def step(self, thrust_cmd: ArrayLike, torque_cmd: ArrayLike, steps: int = 1) -> None:
        """Advance ``steps`` physics steps of dt with the commands held (zero-order hold)."""
        cmd = self._cmd
        cmd[:, 0] = thrust_cmd
        cmd[:, 1:4] = torque_cmd
        left = int(steps)
        F, IB, C, L = self._F, self._I, self._C, self._L
        run = self._run
        while left > 0:
            done = run(F, IB, C, L, left)
            left -= done
            if left > 0:  # the noise block ran out at a wind update
                self._noise[:] = self._wind.draw_block(self._noise.shape[0])
                self._nstate[0] = 0
        if self._ev_n[0] > self._events_read:
            self._collect_events()

    def _collect_events(self) -> None:
        for m in range(self._events_read, int(self._ev_n[0])):
            t, x, y, z, depth = self._ev_f[m]
            kind, idx, obs, other = (int(v) for v in self._ev_i[m])
            pos = (float(x), float(y), float(z))
            if kind == K.EV_SLACK:
                self.slack_events.append(SlackEvent(float(t), idx, other, pos))
            else:
                body = ("drone", "payload", "cable")[kind]
                self.collisions.append(
                    CollisionEvent(
                        float(t), body, idx, self._obstacles[obs], pos, float(depth), other
                    )
                )
        # recycle the buffer
        self._ev_n[0] = 0
        self._events_read = 0

    @property
    def events_dropped(self) -> int:
        """Events lost because the buffer overflowed within one ``step`` call."""
        return int(self._ev_n[1])

    def pop_events(self) -> tuple[list[CollisionEvent], list[SlackEvent]]:
        """Collision and slack events since the last pop (and forget them)."""
        c, s = self.collisions, self.slack_events
        self.collisions, self.slack_events = [], []
        return c, s

    def live_views(self) -> dict[str, Array]:
        """Read-only *views* (not copies) of the state, updated in place by every ``step``:
        ``X`` (n, NX) and ``Y`` (p, NY) packed drone and payload states (columns as in
        :mod:`._kernel`), ``tension`` (n,), ``dforce`` (n, 3) (the true disturbance of
        :meth:`true_force_disturbance`), ``wind`` (n + p, 3). Valid until the next ``reset``. For
        hot loops (the fast-time evaluator's logging) that cannot afford the copies below."""
        out = {
            "X": self._X,
            "Y": self._Y,
            "tension": self._tension,
            "dforce": self._dforce,
            "wind": self._wind_out,
        }
        views = {}
        for k, a in out.items():
            v = a.view()
            v.flags.writeable = False
            views[k] = v
        return views

    # --- read-outs (copies) -----------------------------------------------------------------

    @property
    def t(self) -> float:
        return float(self._S[K.S_T])

    @property
    def drone_pos(self) -> Array:
        return self._X[:, 0:3].copy()

    @property
    def drone_vel(self) -> Array:
        return self._X[:, 3:6].copy()

    @property
    def drone_quat(self) -> Array:
        """(n, 4) body → world, w first."""
        return self._X[:, 6:10].copy()

    @property
    def drone_euler(self) -> Array:
        return frames.quat_to_euler(self._X[:, 6:10])

    @property
    def drone_omega(self) -> Array:
        """(n, 3) body rates, rad/s."""
        return self._X[:, 10:13].copy()

    @property
    def drone_acc(self) -> Array:
        """(n, 3) world kinematic acceleration over the last step (contact included)."""
        return self._X[:, K.X_ACC : K.X_ACC + 3].copy()

    @property
    def thrust(self) -> Array:
        """(n,) actual (lagged, clipped) collective thrust, N."""
        return self._X[:, K.X_F].copy()

    @property
    def torque(self) -> Array:
        """(n, 3) actual (lagged, clipped) body torque, N·m."""
        return self._X[:, K.X_TAU : K.X_TAU + 3].copy()

    @property
    def drone_contact(self) -> NDArray[np.bool_]:
        return self._X[:, K.X_CONTACT] != 0.0

    @property
    def payload_pos(self) -> Array:
        return self._Y[:, 0:3].copy()

    @property
    def payload_vel(self) -> Array:
        return self._Y[:, 3:6].copy()

    @property
    def payload_acc(self) -> Array:
        return self._Y[:, 6:9].copy()

    @property
    def payload_contact(self) -> NDArray[np.bool_]:
        return self._Y[:, K.Y_CONTACT] != 0.0

    @property
    def tension(self) -> Array:
        """(n,) cable tensions, N (≥ 0)."""
        return self._tension.copy()

    @property
    def taut(self) -> NDArray[np.bool_]:
        return self._taut != 0

    @property
    def wind_drones(self) -> Array:
        """(n, 3) wind at each drone during the last step."""
        return self._wind_out[: self.n].copy()

    @property
    def wind_payloads(self) -> Array:
        return self._wind_out[self.n :].copy()

    @property
    def blower_speed(self) -> Array:
        return self._wind.speed.copy()

    def cable_directions(self) -> Array:
        """(n, 3) unit q_i from drone i to its payload (eq. 1)."""
        d = self._Y[self._pof, 0:3] - self._X[:, 0:3]
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

    def true_force_disturbance(self) -> Array:
        """(n, 3) total force on each drone except its thrust, over the last step (eq. 11):
        −m g e3 + T q + drag/wind (+ the floor's reaction while on the ground)."""
        return self._dforce.copy()

    def energy(self) -> float:
        """Kinetic (translational + rotational) + gravitational + cable spring energy, J."""
        tm = self.team
        g = frames.GRAVITY
        X, Y = self._X, self._Y
        ke = 0.5 * np.sum(tm.mass * np.sum(X[:, 3:6] ** 2, axis=1))
        ke += 0.5 * np.sum(tm.inertia * X[:, 10:13] ** 2)
        ke += 0.5 * np.sum(tm.payload_mass * np.sum(Y[:, 3:6] ** 2, axis=1))
        pe = g * (np.sum(tm.mass * X[:, 2]) + np.sum(tm.payload_mass * Y[:, 2]))
        d = np.linalg.norm(Y[self._pof, 0:3] - X[:, 0:3], axis=1)
        ext = np.maximum(d - tm.cable_length, 0.0)
        return float(ke + pe + 0.5 * tm.cable.stiffness * np.sum(ext**2))

    def clearances(self, drone_tilt: bool = False) -> Clearances:
        """Signed clearances of the current state (see :func:`geometry.clearances`)."""
        tilt = None
        if drone_tilt:
            R = frames.quat_to_rot(self._X[:, 6:10])
            tilt = np.arccos(np.clip(R[:, 2, 2], -1.0, 1.0))
        return clearances(
            self.env,
            self._X[:, 0:3],
            self.team.radius,
            self.team.height,
            self._Y[:, 0:3],
            self.team.payload_radius,
            cables=self._Y[self._pof, 0:3],
            team=self._pof,
            drone_tilt=tilt,
        )
