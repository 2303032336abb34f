"""Issue 10 acceptance on the real processes: the station (NatNet in, the API) flying the SITL
through the companions, driven only through ``groundstation.client``."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator

import numpy as np
import pytest

from groundstation.client import connect
from tests.e2e.conftest import MISSIONS, ROOT
from tests.e2e.stack import IDS, Recorder, start_stack, wait_state

MISSION = MISSIONS / "exp1_short.yaml"
TRACK_BAR = 0.10
OBS_BAR_N = 0.5
"""N: |D̂ − D_lp| of every force observer once converged (measured 0.15–0.33 N max; the
station's drones stream runs at 10 Hz wall, so a fast lockstep flight gives ~100 samples)."""
FAST = ("--speed", "inf")
"""Lockstep as fast as the stack answers (about 3x real time on 2 idle cores)."""


async def _preflight(gs, timeout: float = 60.0):
    end = time.monotonic() + timeout
    while True:
        rep = await gs.preflight()
        if rep.ok or time.monotonic() > end:
            return rep
        await asyncio.sleep(0.5)


def _commands_all_acked(st) -> None:
    cmd = st.commands
    assert cmd["timeouts"] == 0 and cmd["refused"] == 0, cmd
    assert cmd["acked"] == cmd["sent"] > 0, cmd


def fly_exp1(procs, ports, team: str, lockstep: bool = False, sitl_extra: tuple[str, ...] = ()):
    """exp1_short through the station, start to LANDED: (tracking errors by drone, status,
    drones, summary)."""
    stack = start_stack(procs, ports, MISSION, team, lockstep=lockstep, sitl_extra=sitl_extra)
    rec = Recorder()

    async def main():
        rec.open(stack)
        await rec.ready()
        async with connect(stack.endpoint, stack.team, timeout=10.0) as gs:
            rep = await _preflight(gs)
            assert rep.ok, [f"{i.drone} {i.name}: {i.detail}" for i in rep.failures()]
            await gs.start()
            st = await wait_state(gs, "LANDED", 150)
            await asyncio.sleep(0.5)
            return st, await gs.drones()

    try:
        st, drones = asyncio.run(asyncio.wait_for(main(), 240))
    finally:
        rec.close()
    err = rec.tracking()
    summary = {
        i: f"max {100 * e.max():.1f} cm rms {100 * np.sqrt(np.mean(e**2)):.1f} cm ({e.size})"
        for i, e in err.items()
    }
    print(summary, st.commands)
    if lockstep:  # the station's D̂ on the simulated time axis
        ob = rec.observer_error()
        rec.observer_summary = {
            i: f"observer max {e.max():.2f} N p95 {np.percentile(e, 95):.2f} N ({e.size})"
            for i, e in ob.items()
        }
        print(rec.observer_summary)
        for i, e in ob.items():  # a frozen observer at -m g e3 would be ~1 N off (the cable)
            assert e.size > 50 and e.max() < OBS_BAR_N, (i, rec.observer_summary)
    return err, st, drones, summary, rec


def _check_flight(procs, err, st, drones, summary, rec) -> None:
    for i in IDS:
        assert err[i].size > 500, (i, err[i].size, procs.report())
        assert err[i].max() < TRACK_BAR, (i, summary, procs.report())
        assert rec.truth_pos(i)[2] < 0.15
    _commands_all_acked(st)
    assert all(not d.armed for d in drones.drones)


def test_exp1_short_through_the_station(procs, ports):
    """NatNet in, the station's executor, companions, SITL, in lockstep simulation time as fast
    as the stack answers: the plan flown from start to LANDED, every drone within 10 cm of the
    station's setpoints, every command acknowledged."""
    _check_flight(procs, *fly_exp1(procs, ports, "st", lockstep=True, sitl_extra=FAST))


@pytest.mark.slow
def test_exp1_short_in_real_time(procs, ports):
    """The same flight paced to the wall clock, as ``make demo`` runs it. Not in the default
    suite: on a slow or shared 2-core host the companions' 400 Hz loops starve (330-347 Hz, p99
    period error 5-7 ms in the clean-clone CI run of 2026-12-23) and the team diverges in flight
    (issue 12's "a starved machine is a fault too"); the default suite flies in lockstep."""
    _check_flight(procs, *fly_exp1(procs, ports, "rt"))


def test_example_script_widens_then_refuses_a_side_swap(procs, ports, tmp_path):
    """examples/fly_mission.py through the client: upload, preflight, take-off, a widening that
    is accepted and flown (the payload within 5 cm of the prediction), a side swap refused for
    separation and never flown, land. In lockstep (the script waits in the station's time): in
    real time, with the station recording beside it, a starved companion once diverged in the
    widening (loop at 352 Hz, p99 period error 5 ms; the station's recording shows it)."""
    stack = start_stack(procs, ports, MISSION, "ex", lockstep=True)
    out = tmp_path / "fly.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "fly_mission.py"),
            "--endpoint",
            stack.endpoint,
            "--team",
            stack.team,
            "--mission",
            str(MISSION),
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
        cwd=ROOT,
    )
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-3000:] + procs.report()
    res = json.loads(out.read_text())
    w = res["widen"]
    assert w["accepted"] and w["applied"], log
    assert w["lift_predicted"] > 0.3, log
    assert w["after"][2] - w["before"][2] > 0.3, log  # the payload really rose
    assert np.linalg.norm(w["error"]) < 0.05, log
    s = res["swap"]
    assert not s["accepted"] and not s["applied"], log
    assert any("separation" in r or "apart" in r for r in s["reasons"]), s
    assert res["state"] == "LANDED"
    print(log[-2500:])


@contextlib.contextmanager
def busy_cores() -> Iterator[int]:
    """Two busy processes per core while the block runs; yields how many."""
    n = 2 * (os.cpu_count() or 2)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield n
    finally:
        for h in hogs:
            h.kill()
            h.wait(5)


@pytest.fixture
def cpu_hogs():
    """Two busy processes per core, for the length of the test."""
    with busy_cores() as n:
        yield n


def _figures(err) -> dict[int, tuple[float, float]]:
    return {i: (float(e.max()), float(np.sqrt(np.mean(e**2)))) for i, e in err.items()}


def test_lockstep_figures_do_not_depend_on_load(procs, ports, tmp_path):
    """Lockstep exp1 on an idle machine, then with two busy processes per core beside it: the
    same tracking figures within noise (max within 5 mm, RMS within 1.5 mm), every command
    acknowledged, and no lockstep fault (every participant answered every period)."""
    idle = fly_exp1(procs, ports, "li", lockstep=True, sitl_extra=FAST)
    _check_flight(procs, *idle)
    next(p for p in procs.procs if p.name == "sitl").stop()  # the SITL first
    procs.stop_all()
    with busy_cores():
        loaded = fly_exp1(procs, ports, "lo", lockstep=True, sitl_extra=FAST)
    _check_flight(procs, *loaded)
    a, b = _figures(idle[0]), _figures(loaded[0])
    print("idle", a, "loaded", b)
    for i in IDS:
        assert abs(a[i][0] - b[i][0]) < 0.005, (i, a, b)
        assert abs(a[i][1] - b[i][1]) < 0.0015, (i, a, b)
    sitl = [p for p in procs.procs if p.name == "sitl"]
    sitl[-1].stop()  # first: the others' ends are no lockstep faults
    procs.stop_all()
    others = "".join(  # the closing figures of the pose path's other hops, for a fault's cause
        p.log.read_text(errors="replace")[-600:]
        for p in procs.procs
        if p.name == "relay" or p.name.startswith("companion")
    )
    for p in sitl:
        text = p.log.read_text(errors="replace")
        assert "lockstep fault" not in text, text[-2000:] + others
        assert "lockstep:" in text, text[-2000:]  # the SITL's closing figures were printed


def test_no_command_lost_while_every_core_is_busy(procs, ports, cpu_hogs):
    """Two busy processes per core: arm, the flight controllers' take-off, LAND, repeated; every
    command is acknowledged (retried with the same sequence number where a copy was late). The
    world in lockstep: commands and acks still travel the real sockets and the station's retries
    run on its clock, but the flight does not depend on the load (the real-time variant below
    has flown away under this load)."""
    _commands_through_cycles(procs, ports, cpu_hogs, lockstep=True)


@pytest.mark.slow
def test_no_command_lost_while_every_core_is_busy_in_real_time(procs, ports, cpu_hogs):
    """The same paced to the wall clock. Not in the default suite: in the clean-clone CI runs of
    2026-12-22 and 2026-12-23 the team never reached LANDED here (the flight controllers'
    estimates read 300 m after the land command while the mocap saw the drones low; LAND acked
    late, FAULTS.md "A starved machine"), an open bug of the real-time stack under load."""
    _commands_through_cycles(procs, ports, cpu_hogs, lockstep=False)


def _commands_through_cycles(procs, ports, cpu_hogs, lockstep: bool) -> None:
    stack = start_stack(procs, ports, MISSION, "ld", lockstep=lockstep)
    cycles = 2

    async def main():
        # a generous API timeout: with the suite itself run beside two busy processes per core
        # this test keeps four per core busy, and a starved station answers late, not never
        async with connect(stack.endpoint, stack.team, timeout=45.0) as gs:
            for k in range(cycles):
                rep = await _preflight(gs, 90.0)
                assert rep.ok, (k, [f"{i.drone} {i.name}: {i.detail}" for i in rep.failures()])
                await gs.takeoff()
                await gs.wait_until(
                    lambda s: s.phase != "" and s.plan_rate > 0.5, 60, what="force control on"
                )
                await gs.land()
                st = await wait_state(gs, "LANDED", 90)
                _commands_all_acked(st)
                await gs.reset()
                await asyncio.sleep(1.0)
            return await gs.status()

    st = asyncio.run(asyncio.wait_for(main(), 420))
    print(f"{cpu_hogs} hogs, {cycles} cycles:", st.commands)
    _commands_all_acked(st)
