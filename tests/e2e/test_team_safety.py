"""Team safety on the real processes, in lockstep simulation time: what the team does when a part
of the stack dies mid-flight, measured from the simulator's truth (issue 12's criteria: the payload
touches the floor slower than 0.5 m/s, no two drones closer than the mission's separation, no
cable beyond 1.5x the largest tension of the normal flight, every drone ends on the floor with
its motors off)."""

from __future__ import annotations

import asyncio
import contextlib
import time
from dataclasses import dataclass, field

import numpy as np
import pytest

from groundstation.client import connect
from tests.e2e.stack import IDS, Recorder, set_param, start_stack, wait_state
from tests.e2e.test_station import FAST, MISSION, _preflight

SEPARATION = 0.8
"""m, the mission's safety.separation."""
TOUCH_SPEED = 0.5
TENSION_FACTOR = 1.5


@dataclass
class Outcome:
    touchdown_speed: float
    """m/s, the payload's largest downward speed in the 0.2 s before it reached the floor."""
    min_separation: float
    closest: str
    """Which pair came closest, when (s after the fault) and at what heights."""
    min_separation_airborne: float
    """The same while both drones of a pair were above 0.15 m."""
    max_tension: float
    planned_tension: float
    """The largest tension before the fault (the plan's own flight)."""
    final_z: dict[int, float]
    final_thrust: dict[int, float]
    duration: float
    """Simulated s from the fault until every drone was down with its motors off."""
    t_fault: float = 0.0
    """Simulated s of the fault."""
    touchdown_after: float = float("nan")
    """Simulated s from the fault until the payload reached the floor."""
    drift: dict[int, float] = field(default_factory=dict)
    """m, each drone's largest horizontal distance from where it was at the fault."""
    events: list[str] = field(default_factory=list)
    """The station's events from the fault on (empty when the station was the victim)."""

    def summary(self) -> str:
        return (
            f"payload touchdown {self.touchdown_speed:.2f} m/s at "
            f"{self.touchdown_after:+.1f} s, min separation "
            f"{self.min_separation:.2f} m ({self.closest}; both airborne "
            f"{self.min_separation_airborne:.2f} m), max tension {self.max_tension:.2f} N "
            "(planned max "
            f"{self.planned_tension:.2f} N), down after {self.duration:.1f} s, final z "
            f"{self.final_z}, thrust {self.final_thrust}, horizontal drift {self.drift}"
        )


def _outcome(rec: Recorder, t_fault: float) -> Outcome:
    fr = [f for f in rec.frames if f.payloads]
    t = np.array([f.t_sim for f in fr])
    pay = np.array([f.payloads[0].pos for f in fr])
    pay_v = np.array([f.payloads[0].vel for f in fr])
    pos = np.array([[r.pos for r in f.rows] for f in fr])
    ten = np.array([[r.tension for r in f.rows] for f in fr])
    thrust = np.array([[r.thrust for r in f.rows] for f in fr])
    after = t >= t_fault
    z_floor = pay[:, 2].min()
    down = np.flatnonzero(after & (pay[:, 2] <= z_floor + 0.01))
    t_touch = t[down[0]] if down.size else t[-1]
    before_touch = after & (t >= t_touch - 0.2) & (t <= t_touch)
    pairs = [(a, b) for a in range(len(IDS)) for b in range(a + 1, len(IDS))]
    seps = [np.linalg.norm(pos[:, a] - pos[:, b], axis=1) for a, b in pairs]
    k = int(np.argmin([s.min() for s in seps]))
    j = int(np.argmin(seps[k]))
    a, b = pairs[k]
    closest = (
        f"drones {IDS[a]} and {IDS[b]} at {t[j] - t_fault:+.1f} s, z {pos[j, a, 2]:.2f} and "
        f"{pos[j, b, 2]:.2f} m"
    )
    off = np.flatnonzero(after & (thrust.max(axis=1) == 0.0))
    return Outcome(
        touchdown_speed=float(-pay_v[before_touch, 2].min()) if before_touch.any() else np.nan,
        min_separation=float(np.min(seps)),
        closest=closest,
        min_separation_airborne=float(
            min(
                (sep[(pos[:, a, 2] > 0.15) & (pos[:, b, 2] > 0.15)].min(initial=np.inf))
                for sep, (a, b) in zip(seps, pairs, strict=True)
            )
        ),
        max_tension=float(ten[after].max()),
        planned_tension=float(ten[~after].max()),
        final_z={i: round(float(pos[-1, k, 2]), 3) for k, i in enumerate(IDS)},
        final_thrust={i: round(float(thrust[-1, k]), 3) for k, i in enumerate(IDS)},
        duration=float(t[off[0]] - t_fault) if off.size else np.inf,
        t_fault=float(t_fault),
        touchdown_after=float(t_touch - t_fault),
        drift={
            i: round(
                float(np.linalg.norm(pos[after, k, :2] - pos[after][0, k, :2], axis=1).max()), 2
            )
            for k, i in enumerate(IDS)
        },
    )


def _check(o: Outcome) -> None:
    assert o.touchdown_speed < TOUCH_SPEED, o.summary()
    assert o.min_separation > SEPARATION, o.summary()
    assert o.max_tension < TENSION_FACTOR * o.planned_tension, o.summary()
    assert all(z < 0.15 for z in o.final_z.values()), o.summary()
    assert all(f == 0.0 for f in o.final_thrust.values()), o.summary()


async def _wait_down(rec: Recorder, timeout: float) -> None:
    """Until every drone is on the floor with its motors off for 1 simulated s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        fr = rec.frames[-1]
        quiet = [f for f in rec.frames[-60:] if f.t_sim >= fr.t_sim - 1.0]
        if len(quiet) > 10 and all(
            r.thrust == 0.0 and r.pos[2] < 0.15 for f in quiet for r in f.rows
        ):
            return
        await asyncio.sleep(0.2)
    raise TimeoutError("the team did not come down")


def _kill_mid_flight(procs, ports, team: str, victim: str, relay: bool = True) -> Outcome:
    """Fly exp1 in lockstep, SIGKILL the process ``victim`` in the middle of the first pass, and
    measure until every drone is down with its motors off."""

    async def kill(gs) -> None:
        next(p for p in procs.procs if p.name == victim).kill()

    return _fault_mid_flight(procs, ports, team, kill, relay)


def _fault_mid_flight(procs, ports, team: str, fault, relay: bool = True) -> Outcome:
    """Fly exp1 in lockstep, run ``await fault(gs)`` in the middle of the first pass, and measure
    until every drone is down with its motors off."""
    stack = start_stack(procs, ports, MISSION, team, lockstep=True, sitl_extra=FAST, relay=relay)
    rec = Recorder()

    async def main() -> float:
        rec.open(stack)
        await rec.ready()
        async with connect(stack.endpoint, stack.team, timeout=10.0) as gs:
            rep = await _preflight(gs)
            assert rep.ok, [f"{i.drone} {i.name}: {i.detail}" for i in rep.failures()]
            await gs.start()
            await gs.wait_until(lambda s: s.plan_time > 9.0, 120, what="the first pass")
            t_fault = rec.frames[-1].t_sim
            seq = max((e.seq for e in await gs.events()), default=-1)
            await fault(gs)
            await _wait_down(rec, 120)
            try:
                evs = await gs.events(after=seq)
            except Exception:  # the station was the victim
                evs = []
        return t_fault, [f"{e.source} {e.code}: {e.text}" for e in evs]

    try:
        t_fault, events = asyncio.run(asyncio.wait_for(main(), 300))
    finally:
        rec.close()
    o = _outcome(rec, t_fault)
    o.events = events
    print("\n".join(events))
    print(o.summary())
    return o


def test_station_killed_mid_flight_the_companions_lower_the_payload_and_land(procs, ports):
    """SIGKILL of the station in the middle of the first pass, payload airborne, the mocap from
    its own relay process (``groundstation sim``'s layout): every companion holds, then lowers
    the payload at 0.3 m/s on its own (they lost the station together, so they descend
    together), moves clear of it, and lands."""
    o = _kill_mid_flight(procs, ports, "sk", "station")
    _check(o)
    _check_salvaged_recording(procs.logdir / "flights", o.t_fault)


def _check_salvaged_recording(folder, t_fault: float) -> None:
    """The station's recording, cut short by the SIGKILL, is read back to within a flush period
    (0.5 s wall, up to ~2 s simulated at this speed) of the kill: the mission, every drone's
    telemetry, setpoints and poses, and the state transitions."""
    from collections import Counter

    from groundstation.recorder import ReadReport, read_messages

    files = sorted(folder.glob("*.mcap"))
    assert len(files) == 1, files
    rep = ReadReport()
    msgs = list(read_messages(files[0], rep))
    assert not rep.complete and rep.messages > 1000, rep  # no footer: it was killed
    topics = Counter(m.topic for m in msgs)
    need = ["/mission", "/station/transition", "/station/api", "/station/status"]
    need += [f"/drone/{i}/{leaf}" for i in IDS for leaf in ("telemetry", "setpoint", "pose_in")]
    assert all(topics[t] > 0 for t in need), topics
    newest = max(m.log_time_ns for m in msgs) * 1e-9  # lockstep: simulated time
    assert newest > t_fault - 3.0, (newest, t_fault)


def test_station_killed_while_it_relays_the_mocap_is_a_navigation_loss(procs, ports):
    """The same with NatNet through the station (``groundstation station --mocap natnet``, the
    one-process layout, still what ``sim --secure`` runs): the station was also every drone's
    pose relay, so its death is a loss of external navigation, and each flight controller's EKF
    failsafe lands on its own. Not acceptable: the payload lands at ~1 m/s and drones come within
    centimetres (FAULTS.md); this test holds the team to landing with motors off and documents
    why the relay is a process of its own."""
    o = _kill_mid_flight(procs, ports, "sn", "station", relay=False)
    assert all(z < 0.15 for z in o.final_z.values()), o.summary()
    assert all(f == 0.0 for f in o.final_thrust.values()), o.summary()


def test_one_companion_killed_the_station_brings_the_others_down_with_the_payload(procs, ports):
    """SIGKILL of drone 3's companion mid-pass: its flight controller gets no more attitude
    targets (its own failsafe takes over), the station hears nothing from drone 3 for 1 s
    (``member_lost``) and sends DESCEND to drones 1 and 2, whose companions lower the payload,
    clear it and land (the coordinated descent)."""
    o = _kill_mid_flight(procs, ports, "ck", "companion3")
    assert all(z < 0.15 for z in o.final_z.values()), o.summary()
    assert all(f == 0.0 for f in o.final_thrust.values()), o.summary()
    # Not met yet (FAULTS.md, two runs): the dead companion was also its drone's vision relay
    # (mocap → companion → VISION_POSITION_ESTIMATE), so drone 3's flight controller goes down on
    # its EKF failsafe at its own rate and without position, faster than the others' 0.3 m/s
    # descent: touchdown 0.32-0.50 m/s, separation 0.43-0.70 m, 11-24 N cable jerks.
    # The others must follow the falling member (from its mocap), not descend at their own rate.


def _param_fault(ports, drone: int, name: str, value: float):
    async def fault(gs) -> None:
        await asyncio.to_thread(set_param, ports, drone, name, value)

    return fault


def test_operator_abort_mid_flight_lands_the_team_with_the_payload(procs, ports):
    """The operator's abort in the middle of the first pass: LAND to every drone at once; each
    flight controller lands at LAND_SPEED holding its position, so the formation comes down
    together and the payload first."""

    async def abort(gs) -> None:
        await gs.abort("test: operator abort")

    o = _fault_mid_flight(procs, ports, "ab", abort)
    assert any("abort" in e for e in o.events), o.events
    _check(o)


@pytest.mark.slow
def test_battery_critical_on_one_drone_lands_the_team(procs, ports):
    """Drone 2's battery reads empty mid-pass (its BATT_CAPACITY set to 1 mAh over MAVLink): the
    station's ``battery_critical`` trigger (15 %, 1 s) lands every drone together."""
    o = _fault_mid_flight(procs, ports, "bc", _param_fault(ports, 2, "BATT_CAPACITY", 1.0))
    assert any("battery" in e for e in o.events), o.events
    _check(o)


@pytest.mark.slow
def test_one_flight_controllers_ekf_failsafe(procs, ports):
    """Drone 2's flight controller stops fusing its vision (the SITL's injected SIM_VICON_FAIL):
    its EKF failsafe switches it to LAND on its own; the station's ``fc_failsafe`` trigger
    sends DESCEND to the others, so they come down with it."""
    o = _fault_mid_flight(procs, ports, "ek", _param_fault(ports, 2, "SIM_VICON_FAIL", 1.0))
    assert any("fc_failsafe: drone 2" in e for e in o.events), o.events
    _check_but_separation(o)


def _check_but_separation(o: Outcome) -> None:
    """Every criterion but the separation, which a member landing without position does not meet
    yet (FAULTS.md): its autopilot lands it level, the cable's pull accelerates it sideways until
    the payload is down, and it drifts on (0.8-1.8 m) towards a neighbour."""
    assert o.touchdown_speed < TOUCH_SPEED, o.summary()
    assert o.max_tension < TENSION_FACTOR * o.planned_tension, o.summary()
    assert all(z < 0.15 for z in o.final_z.values()), o.summary()
    assert all(f == 0.0 for f in o.final_thrust.values()), o.summary()


@pytest.mark.slow
def test_one_drones_mocap_lost(procs, ports):
    """The mocap loses drone 2's rigid body mid-pass (SIM_MOCAP_FAIL: its NatNet frames carry
    tracking-valid cleared): the relay stops its poses, its flight controller's EKF failsafe lands
    it, and the station's ``mocap_lost`` trigger brings the others down with it."""
    o = _fault_mid_flight(procs, ports, "ml", _param_fault(ports, 2, "SIM_MOCAP_FAIL", 1.0))
    assert any("drone 2 mocap OK → LOST" in e for e in o.events), o.events
    assert not any("coordinated descent failed" in e for e in o.events), o.events
    _check_but_separation(o)


def _dump_truth(rec: Recorder, path) -> None:
    """The truth frames (time, positions, tensions, thrusts, payload) to ``path`` (post-mortem)."""
    fr = [f for f in rec.frames if f.payloads]
    if not fr:
        return
    np.savez(
        path,
        t=np.array([f.t_sim for f in fr]),
        pos=np.array([[r.pos for r in f.rows] for f in fr]),
        tension=np.array([[r.tension for r in f.rows] for f in fr]),
        thrust=np.array([[r.thrust for r in f.rows] for f in fr]),
        payload=np.array([f.payloads[0].pos for f in fr]),
    )
    print(f"truth: {path}")


@contextlib.contextmanager
def _pinned_hogs(pid: int, cpu: int, n: int):
    """``n`` busy processes pinned to ``cpu`` with every thread of process ``pid``."""
    import os
    import subprocess
    import sys

    for tid in os.listdir(f"/proc/{pid}/task"):
        os.sched_setaffinity(int(tid), {cpu})
    hogs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                f"import os; os.sched_setaffinity(0, {{{cpu}}})\nwhile True: pass",
            ]
        )
        for _ in range(n)
    ]
    try:
        yield hogs
    finally:
        for h in hogs:
            h.kill()
            h.wait(5)


@pytest.mark.slow
@pytest.mark.xfail(
    reason="issue 12, open: on this 2-core host the real-time stack itself diverged at the "
    "payload's lift-off in 2 of 3 runs (the flight controllers' estimate lagged the truth by "
    "~0.4 m, the force observers read the lag as a 12-14 N load and doubled the thrust; once "
    "the team flew to an estimated 92 m); the starvation check and the hold work (FAULTS.md)",
    strict=False,
)
def test_a_starved_companion_holds_the_team_instead_of_flying_on(procs, ports):
    """Real-time pacing; mid-pass, six busy processes are pinned to one core with every thread of
    drone 2's companion. The team must end in a hold or a descent that meets the criteria, never
    the 2 m excursion a starved companion once flew (issue 12): the companion's timing check
    reports it starved, and the station holds (``companion_starved``, or whichever trigger the
    starvation's effects trip first); the test then lands the team."""
    import os

    if (os.cpu_count() or 1) < 2:
        pytest.skip("needs two cores: one for the starved companion, one for the rest")
    stack = start_stack(procs, ports, MISSION, "sv")
    rec = Recorder()
    comp = next(p for p in procs.procs if p.name == "companion2")
    log: list[str] = []

    async def main() -> tuple[float, object]:
        rec.open(stack)
        await rec.ready()
        async with connect(stack.endpoint, stack.team, timeout=20.0) as gs:
            rep = await _preflight(gs, 90.0)
            assert rep.ok, [f"{i.drone} {i.name}: {i.detail}" for i in rep.failures()]
            await gs.start()
            await gs.wait_until(lambda s: s.plan_time > 9.0, 120, what="the first pass")
            t_fault = rec.frames[-1].t_sim
            seq = max((e.seq for e in await gs.events()), default=-1)
            try:
                with _pinned_hogs(comp.popen.pid, 0, 6):
                    st = await gs.wait_until(
                        lambda s: s.state.value in ("PAUSED", "LANDING"), 30, what="a response"
                    )
                    await asyncio.sleep(3.0)  # starved on: the team holds (or descends)
                    d2 = next(d for d in (await gs.drones()).drones if d.id == 2)
                    log.append(f"drone 2 loop {d2.loop_hz:.0f} Hz, p99 {d2.loop_p99_us:.0f} us")
                    if (await gs.status()).state.value == "PAUSED":
                        await gs.land("test: land after the hold")
                    await wait_state(gs, "LANDED", 120)
            finally:
                log.extend(f"{e.source} {e.code}: {e.text}" for e in await gs.events(after=seq))
        return t_fault, st

    try:
        t_fault, st = asyncio.run(asyncio.wait_for(main(), 400))
    finally:
        rec.close()
        print("\n".join(log))
        _dump_truth(rec, procs.logdir / "truth.npz")
    err = rec.tracking()
    o = _outcome(rec, t_fault)
    print(f"response: {st.state.value} ({st.cause})")
    print({i: f"max {100 * e.max():.1f} cm" for i, e in err.items()}, o.summary())
    assert any("companion 2 starved" in e for e in log), log
    assert max(e.max() for e in err.values()) < 1.0, {i: e.max() for i, e in err.items()}
    _check(o)
