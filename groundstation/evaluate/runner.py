"""Fast-time closed loop: a mission's references, a controller, sensors and the physics world.

The loop is event driven on the physics step grid (dt = 1 ms by default): the world advances in
one call to the next force-loop tick (400 Hz) or attitude-loop tick (200 Hz); the sensors are
read when the loops poll them (the mocap delivers what its rate and latency allow by then), so
Python runs per loop tick and the compiled kernel runs the physics steps in between. Rates are the
controller's own (``force_rate_hz``, ``attitude_rate_hz``); each loop is given the time since it
last ran as its ``dt``. Nothing here reads a clock except the injected ``clock``, used only to
report ``wall_seconds`` of the simulation loop.

Speed (issue 2's benchmark: experiment 1 at >= 50x real time on one core) comes from keeping the
Python work per tick small, without changing what is simulated:

- references: the force ticks fall on a known grid, so their references are sampled
  ``_RefTicks.CHUNK`` ticks at a time with one vectorised :meth:`CompiledPlan.sample_many` call
  (the same polynomials as ``sample``, evaluated by Horner's rule: equal to rounding); for batched
  worlds they are broadcast into preallocated (B n, 3) buffers instead of ``np.tile`` per tick;
- navigation: :class:`TeamNavigation` runs the IMU/AHRS read-out and the estimator prediction as
  one compiled call (same draws, same arithmetic);
- logging (team 0, 200 Hz) writes the recorder's rows in place, the world's part through one
  compiled call (:func:`_log_world`) on the world's live views;
- the flight software (``RunConfig.fast``, the default): each loop tick's sensors, estimator
  prediction, force and attitude loops and the physics steps up to the next event run as one
  compiled call of :class:`groundstation.evaluate.fastloop.FlightComputer`, on the modules' own
  state arrays and kernels (the mocap correction stays the modules' Python path). ``fast=False``
  runs the modular reference loop (``TeamNavigation.update``, ``controller.force_step``,
  ``controller.attitude_step``, ``World.step``); tests/evaluate/test_fastloop.py checks both give
  the same log and metrics.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

from groundstation.core.control import make_controller
from groundstation.core.control.types import AttitudeCommand, NavState, Reference
from groundstation.core.geometry import point_box_distance
from groundstation.core.physics.world import World
from groundstation.core.planning.reference import CompiledPlan, compile_plan
from groundstation.evaluate.estimator import TeamNavigation
from groundstation.evaluate.fastloop import FlightComputer, step_world, supports
from groundstation.evaluate.log import FlightLog, LogRecorder
from groundstation.evaluate.metrics import FlightMetrics, compute_metrics

ProgressFn = Callable[[float, float], None]
"""progress(sim_t, sim_total), called about once per simulated second."""


@dataclass
class RunConfig:
    controller: str = "paper"
    seed: int = 0
    dt: float = 0.001
    log_rate_hz: float = 200.0
    clearance_rate_hz: float = 20.0
    settle_after_s: float = 2.0
    """Simulated time after the plan ends (drones disarmed on the floor)."""
    perfect_navigation: bool = False
    """Feed the controllers the world's truth instead of the estimator (for diagnosis)."""
    stop_after_s: float | None = None
    """End the simulation early (benchmarks); metrics then cover the flight flown so far."""
    teams: int = 1
    """Fly this many copies of the team in one vectorised world (batched evaluation). Teams never
    interact; each has its own wind gusts and sensor noise. Metrics and the log are team 0's."""
    parallel: bool | None = None
    """Step the teams of a batched world on numba's threads (flight software and physics, one
    parallel region per tick); None: when the world has >= 2 teams and >= 128 drones (see
    :class:`~groundstation.core.physics.world.World`). Same results bit for bit either way."""
    fast: bool = True
    """Run each loop tick's flight software as one compiled call
    (:class:`groundstation.evaluate.fastloop.FlightComputer`); False runs the modular reference
    path (``TeamNavigation.update``, ``controller.force_step`` ...). Same results to rounding."""


@dataclass
class RunResult:
    metrics: FlightMetrics
    log: FlightLog
    plan: CompiledPlan
    window: tuple[float, float]
    extra: dict[str, Any] = field(default_factory=dict)


def run_mission(
    mission: Any,
    config: RunConfig | None = None,
    *,
    progress: ProgressFn | None = None,
    clock: Callable[[], float] = time.perf_counter,
    mission_name: str = "",
) -> RunResult:
    """Fly ``mission`` (a :class:`groundstation.mission.schema.Mission`) in fast time."""
    cfg = config or RunConfig()
    team1 = mission.team_params()
    B = int(cfg.teams)
    if B < 1:
        raise ValueError(f"teams must be >= 1, got {B}")
    team = team1.tiled(B)
    n1 = team1.n
    plan = compile_plan(mission)
    controller = make_controller(
        cfg.controller, team, mission.paper_gains(), mission.cascade_gains()
    )
    world = World(
        team, mission.environment(), mission.wind(), dt=cfg.dt, seed=cfg.seed, parallel=cfg.parallel
    )
    ref0 = _tile(plan.sample(0.0), B)
    payload0 = np.tile(np.array(plan.payload_start, dtype=float).reshape(1, 3), (B, 1))
    payload0[:, 2] = world.env.floor_z + team.payload_radius
    world.reset(ref0.pos[:, :2], yaw=ref0.yaw, payload_pos=payload0)
    nav_src = TeamNavigation(
        world,
        mission,
        seed=cfg.seed,
        perfect=cfg.perfect_navigation,
        update_hz=max(controller.force_rate_hz, controller.attitude_rate_hz),
    )

    dt = cfg.dt
    total_s = plan.duration + cfg.settle_after_s
    if cfg.stop_after_s is not None:
        total_s = min(total_s, float(cfg.stop_after_s))
    total_steps = math.ceil(total_s / dt)
    per_force = 1.0 / (controller.force_rate_hz * dt)
    per_att = 1.0 / (controller.attitude_rate_hz * dt)
    per_log = max(1, round(1.0 / (cfg.log_rate_hz * dt)))
    per_clr = max(1, round(1.0 / (cfg.clearance_rate_hz * dt)))
    window = (plan.takeoff_end, min(plan.landing_start, total_s))
    box_lo, box_hi = world.env.box_arrays()

    n = team.n
    rec = LogRecorder(total_steps // per_log + 2, n1, 1, list(plan.ids))
    logw = _LogWriter(rec, world, controller, n1)
    refs = _RefTicks(plan, B, per_force, dt)
    nav = nav_src.update(0.0)
    ref = ref0
    controller.reset(nav)
    cmd = AttitudeCommand(thrust=np.zeros(n), euler=np.zeros((n, 3)))
    tau = np.zeros((n, 3))
    armed = True
    j_force = j_att = 0
    next_force = next_att = 0
    last_force_t = last_att_t = 0.0
    min_payload_clr = math.inf
    next_progress = 0.0
    k = 0
    fc = FlightComputer(controller, nav_src) if cfg.fast and supports(controller, nav_src) else None
    with _gc_paused():  # the loop's objects are short-lived: reference counting frees them
        t0_wall = clock()
        if fc is not None:
            # The same event loop as below, the flight software of a tick in one compiled call with
            # the physics steps up to the next event (see fastloop). Log rows are written in two
            # parts: the world's before the tick's physics, the flight software's after it.
            flog = _FastLogWriter(logw, fc)
            ref_now: Reference = ref
            while k < total_steps:
                t = k * dt
                team_ref = None  # a force tick's team references, tiled by the kernel
                do_force = k >= next_force
                do_att = k >= next_att
                row = flog.record_world() if k % per_log == 0 else -1
                if k % per_clr == 0 and window[0] <= t <= window[1]:
                    min_payload_clr = min(
                        min_payload_clr, _payload_clearance(world, box_lo, box_hi)
                    )
                if progress is not None and t >= next_progress:
                    progress(t, total_s)
                    next_progress += 1.0
                fdt = adt = 0.0
                if do_force:
                    if armed and t >= plan.duration:
                        armed = False  # the plan is over: motors off on the floor
                    if armed:
                        if B > 1:  # the kernel tiles the team's references into the buffers
                            ref_now, team_ref = refs.buffers, refs.team(j_force)
                        else:
                            ref_now = refs.at(j_force)
                    fdt = t - last_force_t if j_force else 0.0
                    last_force_t = t
                    j_force += 1
                    next_force = math.ceil(j_force * per_force - 1e-9)
                if do_att:
                    adt = t - last_att_t if j_att else 0.0
                    last_att_t = t
                    j_att += 1
                    next_att = math.ceil(j_att * per_att - 1e-9)
                nxt = min(next_force, next_att, total_steps, (k // per_log + 1) * per_log)
                steps = max(1, nxt - k)
                if do_force or do_att:
                    fc.tick(t, do_force, fdt, do_att, adt, armed, ref_now, steps, team_ref)
                if row >= 0:
                    flog.record_fc(row, t, ref_now)
                if not (do_force or do_att):
                    step_world(world, fc.thrust, fc.torque, steps)
                k += steps
        while fc is None and k < total_steps:
            t = k * dt
            if k >= next_force or k >= next_att:
                nav = nav_src.update(t)
            if k >= next_force:
                if armed and t >= plan.duration:
                    armed = False  # the plan is over: motors off on the floor
                if armed:
                    ref = refs.at(j_force)
                    cmd = controller.force_step(t - last_force_t if j_force else 0.0, nav, ref)
                else:
                    cmd = AttitudeCommand(thrust=np.zeros(n), euler=nav.euler.copy())
                last_force_t = t
                j_force += 1
                next_force = math.ceil(j_force * per_force - 1e-9)
            if k >= next_att:
                if armed:
                    tau = controller.attitude_step(t - last_att_t if j_att else 0.0, nav, cmd)
                else:
                    tau = np.zeros((n, 3))
                last_att_t = t
                j_att += 1
                next_att = math.ceil(j_att * per_att - 1e-9)
            if k % per_log == 0:
                logw.record(t, ref, nav, cmd)
            if k % per_clr == 0 and window[0] <= t <= window[1]:
                min_payload_clr = min(min_payload_clr, _payload_clearance(world, box_lo, box_hi))
            if progress is not None and t >= next_progress:
                progress(t, total_s)
                next_progress += 1.0
            # Advance to the next loop tick or log row on the step grid. (The sensors are read only
            # when the loops poll them, at their ticks, so a mocap sampling instant in between is no
            # event: splitting world.step there would change nothing but cost a call.)
            nxt = min(next_force, next_att, total_steps, (k // per_log + 1) * per_log)
            steps = max(1, nxt - k)
            world.step(cmd.thrust, tau, steps)
            k += steps
        wall = clock() - t0_wall
    if progress is not None:
        progress(total_s, total_s)

    log = rec.finish()
    collisions = [_collision_dict(c, plan.ids) for c in world.collisions if c.index < n1]
    slack_in_flight = [
        s for s in world.slack_events if window[0] <= s.t <= window[1] and s.drone < n1
    ]
    metrics = compute_metrics(
        log,
        controller=cfg.controller,
        seed=cfg.seed,
        window=window,
        holds=[h for h in plan.stationary_intervals() if h[0] >= window[0] and h[1] <= window[1]],
        f_max=team.f_max,
        wall_seconds=wall,
        collisions=collisions,
        slack_events=len(slack_in_flight),
        payload_min_clearance=None if math.isinf(min_payload_clr) else float(min_payload_clr),
        mission=mission_name,
    )
    extra = {
        "teams": B,
        "drones": n,
        "parallel": world.parallel,
        "collisions_all_teams": len(world.collisions),
        # every team's final state (drones, payloads, cable tensions), for comparisons
        "final_state": np.concatenate([world._X.ravel(), world._Y.ravel(), world.tension]),
    }
    return RunResult(metrics=metrics, log=log, plan=plan, window=window, extra=extra)


@contextmanager
def _gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for the block (its passes, triggered by the loop's
    many short-lived objects, cost ~1.5% of a batched run and pause it at random)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _tile(ref: Reference, teams: int) -> Reference:
    if teams == 1:
        return ref
    return Reference(
        pos=np.tile(ref.pos, (teams, 1)),
        vel=np.tile(ref.vel, (teams, 1)),
        acc=np.tile(ref.acc, (teams, 1)),
        yaw=np.tile(ref.yaw, teams),
    )


class _RefTicks:
    """The team's references at the force ticks j = 0, 1, ... (t_j = ceil(j per_force) dt, the
    runner's grid), sampled ``CHUNK`` ticks at a time with :meth:`CompiledPlan.sample_many`.

    One team: each tick's Reference holds views into the chunk (fresh per chunk, never written).
    B teams: one set of (B n, 3) buffers, overwritten in place each tick (a Reference is only read
    within its tick: by the controller and the log).
    """

    CHUNK = 2048

    def __init__(self, plan: CompiledPlan, teams: int, per_force: float, dt: float) -> None:
        self.plan, self.B, self.per_force, self.dt = plan, teams, per_force, dt
        self.base = 0
        self.size = 0
        self.yaw = np.tile(plan.yaw, teams)
        n = plan.n * teams
        self._buf = [np.zeros((n, 3)) for _ in range(3)] if teams > 1 else []
        self._P = self._V = self._A = np.zeros((0, plan.n, 3))

    def _fill(self, j: int) -> None:
        js = np.arange(j, j + self.CHUNK, dtype=float)
        ks = np.ceil(js * self.per_force - 1e-9)
        self._P, self._V, self._A = self.plan.sample_many(ks * self.dt)
        self.base, self.size = j, self.CHUNK

    @property
    def buffers(self) -> Reference:
        """B > 1: the (B n, 3) buffers of :meth:`at` as they are (FlightComputer.tick fills
        them from :meth:`team`)."""
        b = self._buf
        return Reference(pos=b[0], vel=b[1], acc=b[2], yaw=self.yaw)

    def team(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One team's (pos, vel, acc) at force tick j: what :meth:`at` tiles (views)."""
        i = j - self.base
        if not 0 <= i < self.size:
            self._fill(j)
            i = 0
        return self._P[i], self._V[i], self._A[i]

    def at(self, j: int) -> Reference:
        pva = self.team(j)
        if self.B == 1:
            return Reference(pos=pva[0], vel=pva[1], acc=pva[2], yaw=self.yaw)
        n1 = self.plan.n
        for buf, src in zip(self._buf, pva, strict=True):
            buf.reshape(self.B, n1, 3)[:] = src
        return self.buffers


@njit(cache=True)
def _log_world(X, Y, tension, dforce, wind, n1, pos, euler, pay, ten, dtrue, wspeed):
    """Team 0's world part of a log row: positions, Euler angles (as quat_to_euler), payload 0,
    tensions, true disturbance, wind speed (as np.linalg.norm)."""
    for i in range(n1):
        w, x, y, z = X[i, 6], X[i, 7], X[i, 8], X[i, 9]
        r00 = 1 - 2 * (y * y + z * z)
        r10 = 2 * (x * y + w * z)
        r20 = 2 * (x * z - w * y)
        r21 = 2 * (y * z + w * x)
        r22 = 1 - 2 * (x * x + y * y)
        euler[i, 0] = np.arctan2(r21, r22)
        euler[i, 1] = -np.arcsin(min(max(r20, -1.0), 1.0))
        euler[i, 2] = np.arctan2(r10, r00)
        for k in range(3):
            pos[i, k] = X[i, k]
            dtrue[i, k] = dforce[i, k]
        ten[i] = tension[i]
        wspeed[i] = math.sqrt(wind[i, 0] * wind[i, 0] + wind[i, 1] * wind[i, 1] + wind[i, 2] ** 2)
    for k in range(3):
        pay[0, k] = Y[0, k]


class _LogWriter:
    """Record team 0 (the first n1 drones and payload 0) into a LogRecorder's rows in place."""

    def __init__(self, rec: LogRecorder, world: World, controller: Any, n1: int) -> None:
        self.rec, self.controller, self.n1 = rec, controller, n1
        self.d = rec.data
        self.views = world.live_views()

    def record(self, t: float, ref: Reference, nav: NavState, cmd: AttitudeCommand) -> None:
        k = self.rec.next_row()
        if k < 0:
            return
        d, n1, c, v = self.d, self.n1, self.controller, self.views
        d["t"][k] = t
        d["ref_pos"][k] = ref.pos[:n1]
        d["ref_vel"][k] = ref.vel[:n1]
        d["est_pos"][k] = nav.pos[:n1]
        d["euler_cmd"][k] = cmd.euler[:n1]
        d["thrust_cmd"][k] = cmd.thrust[:n1]
        d["force_dist_est"][k] = c.force_disturbance()[:n1]
        d["torque_dist_est"][k] = c.torque_disturbance()[:n1]
        _log_world(
            v["X"], v["Y"], v["tension"], v["dforce"], v["wind"], n1, d["pos"][k],
            d["euler"][k], d["payload_pos"][k], d["tension"][k], d["force_dist_true"][k],
            d["wind_speed"][k],
        )  # fmt: skip


@njit(cache=True)
def _log_fc(k, t, n1, dt_, dref_pos, dref_vel, dest, deul, dthr, dfd, dtd, rp, rv, npos, eta_c,
            thr, fd, has_fd, obs_x, has_td):  # fmt: skip
    """The flight software's part of log row k (team 0): as _LogWriter.record."""
    dt_[k] = t
    for i in range(n1):
        for j in range(3):
            dref_pos[k, i, j] = rp[i, j]
            dref_vel[k, i, j] = rv[i, j]
            dest[k, i, j] = npos[i, j]
            deul[k, i, j] = eta_c[i, j]
            dfd[k, i, j] = fd[i, j] if has_fd else 0.0
            dtd[k, i, j] = obs_x[i, j, 1] if has_td else 0.0
        dthr[k, i] = thr[i]


class _FastLogWriter:
    """_LogWriter's rows for the fast loop: the world's part (before the tick's physics) and the
    flight computer's (after the tick), each one compiled call."""

    def __init__(self, logw: _LogWriter, fc: FlightComputer) -> None:
        self.logw, self.fc = logw, fc
        d, c = logw.d, logw.controller
        fo = getattr(c, "force_observer", None)
        att = getattr(c, "attitude", None)
        obs = None if att is None else att.observer
        self._fd = (
            (c._D_hat, True) if fo is not None else (np.zeros((fc.thrust.shape[0], 3)), False)
        )
        self._td = (obs.x, True) if obs is not None else (np.zeros((1, 3, 2)), False)
        if fo is not None:
            assert c._D_hat is fo.D_hat
        self._d = (
            d["t"],
            d["ref_pos"],
            d["ref_vel"],
            d["est_pos"],
            d["euler_cmd"],
            d["thrust_cmd"],
            d["force_dist_est"],
            d["torque_dist_est"],
        )
        v = logw.views
        self._w = (v["X"], v["Y"], v["tension"], v["dforce"], v["wind"], logw.n1)
        self._wd = (d["pos"], d["euler"], d["payload_pos"], d["tension"], d["force_dist_true"],
                    d["wind_speed"])  # fmt: skip

    def record_world(self) -> int:
        k = self.logw.rec.next_row()
        if k >= 0:
            wd = self._wd
            _log_world(*self._w, wd[0][k], wd[1][k], wd[2][k], wd[3][k], wd[4][k], wd[5][k])
        return k

    def record_fc(self, k: int, t: float, ref: Reference) -> None:
        fc = self.fc
        _log_fc(k, t, self.logw.n1, *self._d, ref.pos, ref.vel, fc.nav.pos, fc.euler_cmd,
                fc.thrust, *self._fd, *self._td)  # fmt: skip


def _payload_clearance(world: World, box_lo: np.ndarray, box_hi: np.ndarray) -> float:
    """Team 0's payload clearance against obstacles, ceiling and floor while flying."""
    p = world.payload_pos[0]
    r = float(world.team.payload_radius[0])
    env = world.env
    c = p[2] - r - env.floor_z
    if env.ceiling_z is not None:
        c = min(c, env.ceiling_z - p[2] - r)
    if box_lo.shape[0]:
        c = min(c, float(np.min(point_box_distance(p[None, :], box_lo, box_hi))) - r)
    return float(c)


def _collision_dict(c: Any, ids: list[int]) -> dict[str, object]:
    who = f"{c.body} {ids[c.index]}" if c.body in ("drone", "cable") else f"{c.body} {c.index}"
    other = f" {ids[c.other]}" if c.obstacle == "drone" and c.other >= 0 else ""
    return {
        "t": round(c.t, 3),
        "body": c.body,
        "index": c.index,
        "obstacle": c.obstacle,
        "position": [round(v, 3) for v in c.position],
        "depth": round(c.depth, 4),
        "message": f"t={c.t:.2f} s: {who} hits {c.obstacle}{other} at "
        f"({c.position[0]:.2f}, {c.position[1]:.2f}, {c.position[2]:.2f}), depth {c.depth:.3f} m",
    }


__all__ = ["RunConfig", "RunResult", "run_mission"]
