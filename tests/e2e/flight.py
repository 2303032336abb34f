"""Fly a mission end to end: SITL and companions as processes, the test as the hub/harness."""

from __future__ import annotations

import asyncio
import gc
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.bus import codec as c
from groundstation.bus.session import AsyncBus, hub_config
from groundstation.core.frames import GRAVITY
from groundstation.core.planning.reference import compile_plan, handover_time
from groundstation.mission import load_mission
from tests.e2e.conftest import Ports, Procs, Station, start_companion, start_sitl

IDS = (1, 2, 3)
HANDOVER_ALT = 0.5
"""The flight controller's own take-off climbs to here (cables still slack), then the companions'
force loops take over on the plan's take-off reference from the same height."""


@dataclass
class FlightResult:
    track_err: dict[int, np.ndarray] = field(default_factory=dict)
    """drone → |true position − setpoint| (m) over the evaluation window"""
    obs_rel_err: dict[int, np.ndarray] = field(default_factory=dict)
    """drone → |D̂ − D_lp| / |D_lp| over the converged window"""
    obs_abs_err: dict[int, np.ndarray] = field(default_factory=dict)
    """drone → |D̂ − D_lp| (N)"""
    obs_raw_rel_err: dict[int, np.ndarray] = field(default_factory=dict)
    """drone → |mean D̂ − mean D| / |mean D| per 1 s block (the raw, unfiltered truth)"""
    cable_force: dict[int, float] = field(default_factory=dict)
    """drone → mean |D + m g e3| over the window (the non-gravity part), N"""
    landed_z: dict[int, float] = field(default_factory=dict)
    obs_worst_t: dict[int, float] = field(default_factory=dict)
    """drone → mission time of the largest observer error"""
    track_worst_t: dict[int, float] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    events: dict[int, list[str]] = field(default_factory=dict)
    mass: float = 0.8
    gc_pauses: list[float] = field(default_factory=list)
    """The harness's garbage collections during the flight (s each): the harness publishes the
    setpoints, so a long pause here is a gap in every drone's stream at once."""

    def summary(self) -> str:
        lines = []
        for i in sorted(self.track_err):
            e = self.track_err[i]
            o = self.obs_rel_err.get(i, np.array([np.nan]))
            a = self.obs_abs_err.get(i, np.array([np.nan]))
            r = self.obs_raw_rel_err.get(i, np.array([np.nan]))
            lines.append(
                f"drone {i}: tracking max {100 * e.max():.1f} cm, p99 "
                f"{100 * np.percentile(e, 99):.1f} cm, rms {100 * np.sqrt(np.mean(e**2)):.1f} cm "
                f"({e.size} samples, worst at t={self.track_worst_t.get(i, np.nan):.1f} s); "
                f"observer vs low-passed truth max {100 * o.max():.1f}% "
                f"(at t={self.obs_worst_t.get(i, np.nan):.1f} s) "
                f"(p95 {100 * np.percentile(o, 95):.1f}%, max {a.max():.2f} N), vs raw truth "
                f"1 s means max {100 * r.max():.1f}%; non-gravity part "
                f"{self.cable_force.get(i, np.nan):.2f} N"
            )
        lines.append("timings: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.timings.items()))
        g = self.gc_pauses
        lines.append(
            f"harness: {len(g)} garbage collections in flight, longest "
            f"{1e3 * max(g, default=0.0):.1f} ms"
        )
        return "\n".join(lines)


def _events(st: Station) -> str:
    return "\n".join(f"{i}: {[f'{e.code.name}:{e.text}' for e in st.events[i]]}" for i in IDS)


def _interp_rows(ts: np.ndarray, t_src: np.ndarray, v_src: np.ndarray) -> np.ndarray:
    """Linear interpolation of (T, 3) samples ``v_src`` at times ``t_src`` onto ``ts``."""
    return np.stack([np.interp(ts, t_src, v_src[:, k]) for k in range(3)], axis=1)


async def fly(
    procs: Procs,
    ports: Ports,
    mission: Path,
    team: str = "e2e",
    t_end: float | None = None,
    settle: float = 1.0,
    converge: float = 3.0,
) -> tuple[FlightResult, Station]:
    """Start the SITL and three companions, fly ``mission`` to ``t_end`` (default: 2 s into the
    landing phase), land with the flight controllers' LAND, and measure."""
    m = load_mission(mission)
    plan = compile_plan(m)
    res = FlightResult(mass=float(m.team_params().mass[0]))
    bus = AsyncBus.open(hub_config(ports.bus))
    st = Station(bus, team, IDS)
    w0 = time.monotonic()
    # The harness runs inside pytest's process, whose heap has grown over the whole suite: the
    # objects alive now are frozen out of the collector (a full collection over them is a
    # pause in every setpoint stream at once), and the collections left are timed.
    gc_t0 = [0.0]

    def _gc_timer(phase: str, _info: dict) -> None:
        if phase == "start":
            gc_t0[0] = time.perf_counter()
        else:
            res.gc_pauses.append(time.perf_counter() - gc_t0[0])

    gc.freeze()
    gc.callbacks.append(_gc_timer)
    try:
        start_sitl(procs, ports, mission, team, "--debug-truth", "50")
        for i in IDS:
            start_companion(procs, ports, i, team, mission)
        assert await st.wait_ready(60), "companions never saw their flight controllers\n" + (
            procs.report()
        )
        assert await st.wait_for(lambda: all(st.rec.poses[i] > 50 for i in IDS), 10), (
            "no mocap poses on the bus"
        )
        await asyncio.sleep(0.5)  # external navigation fused for a while
        res.timings["startup"] = time.monotonic() - w0
        for code, p1 in (
            (c.CommandCode.SET_MODE, 4.0),
            (c.CommandCode.ARM, 0.0),
            (c.CommandCode.TAKEOFF, HANDOVER_ALT),
        ):
            acks = await st.command_all(code, p1)
            assert all(a is not None and a.result == 0 for a in acks), (
                f"{code.name} refused: {acks}\n{_events(st)}\n{procs.report()}"
            )
        assert await st.wait_for(lambda: all(st.z(i) > HANDOVER_ALT - 0.05 for i in IDS), 20), (
            f"take-off did not reach {HANDOVER_ALT} m: {[st.z(i) for i in IDS]}"
        )
        await asyncio.sleep(1.0)  # the flight controller's hold settles
        t0 = handover_time(plan, HANDOVER_ALT)
        t1 = plan.landing_start + 2.0 if t_end is None else t_end
        play = asyncio.create_task(st.play(plan, t0, t1))
        await asyncio.sleep(0.15)
        acks = await st.command_all(c.CommandCode.START_CONTROL)
        assert all(a is not None and a.result == 0 for a in acks), acks
        w_ctrl = time.time_ns()
        await play
        w_land = time.time_ns()
        res.timings["played"] = (w_land - w_ctrl) * 1e-9
        acks = await st.command_all(c.CommandCode.LAND)
        assert all(a is not None and a.result == 0 for a in acks), acks
        await st.wait_for(lambda: all(st.z(i) < 0.1 for i in IDS), 15)
        await st.wait_for(lambda: all(not (st.latest(i).flags & c.TEL_ARMED) for i in IDS), 15)
        for i in IDS:
            p = st.truth_pos(i)
            res.landed_z[i] = float("nan") if p is None else float(p[2])
        res.timings["total"] = time.monotonic() - w0
    finally:
        gc.callbacks.remove(_gc_timer)
        gc.unfreeze()
        bus.close()
    res.events = {i: [f"{e.code.name}:{e.text}" for e in st.events[i]] for i in IDS}
    # "converged": the observer has had ``converge`` s since control start and the payload's
    # lift-off (a step in the true disturbance as the cables go taut) is over: from the end of the
    # plan's take-off phase
    sp_w = np.array([w for w, _ in st.rec.setpoints], dtype=float)
    w_hover = float(np.interp(plan.takeoff_end, st.rec.plan_t, sp_w))
    w_conv = max(w_ctrl + int(converge * 1e9), int(w_hover))
    _measure(res, st, w_ctrl + int(settle * 1e9), w_conv, w_land)
    return res, st


def _measure(res: FlightResult, st: Station, w_track: int, w_conv: int, w_end: int) -> None:
    rec = st.rec
    sp_t = np.array([t for t, _ in rec.setpoints], dtype=float)
    sp = np.array([p for _, p in rec.setpoints])
    tr_t = np.array([t for t, _ in rec.truth], dtype=float)
    mg = np.array([0.0, 0.0, res.mass * GRAVITY])
    for row, i in enumerate(IDS):
        k = next(j for j, r in enumerate(rec.truth[0][1].rows) if r.drone == i)
        pos = np.array([tr.rows[k].pos for _, tr in rec.truth])
        d_raw = np.array([tr.rows[k].dforce for _, tr in rec.truth])
        d_lp = np.array([tr.rows[k].dforce_lp for _, tr in rec.truth])
        sel = (tr_t >= w_track) & (tr_t <= w_end)
        ref = _interp_rows(tr_t[sel], sp_t, sp[:, row, :])
        res.track_err[i] = np.linalg.norm(pos[sel] - ref, axis=1)
        obs = rec.observer[i]
        ob_t = np.array([t for t, _ in obs], dtype=float)
        ob = np.array([d for _, d in obs])
        osel = (ob_t >= w_conv) & (ob_t <= w_end)
        truth_at = _interp_rows(ob_t[osel], tr_t, d_lp)
        err = np.linalg.norm(ob[osel] - truth_at, axis=1)
        res.obs_abs_err[i] = err
        res.obs_rel_err[i] = err / np.linalg.norm(truth_at, axis=1)
        if err.size:
            w_max = ob_t[osel][int(np.argmax(err))]
            res.obs_worst_t[i] = float(np.interp(w_max, sp_t, rec.plan_t))
        if res.track_err[i].size:
            w_max = tr_t[sel][int(np.argmax(res.track_err[i]))]
            res.track_worst_t[i] = float(np.interp(w_max, sp_t, rec.plan_t))
        tsel = (tr_t >= w_conv) & (tr_t <= w_end)
        res.cable_force[i] = float(np.mean(np.linalg.norm(d_raw[tsel] + mg, axis=1)))
        blocks = []
        for a in np.arange(w_conv, w_end - 1e9, 1e9):
            bt = (tr_t >= a) & (tr_t < a + 1e9)
            bo = (ob_t >= a) & (ob_t < a + 1e9)
            if bt.sum() > 10 and bo.sum() > 5:
                dm = d_raw[bt].mean(axis=0)
                blocks.append(np.linalg.norm(ob[bo].mean(axis=0) - dm) / np.linalg.norm(dm))
        res.obs_raw_rel_err[i] = np.array(blocks) if blocks else np.array([np.nan])
