"""Issue 5 failsafes, each over real sockets: a one-vehicle SITL served in this process (so the test
can cut its mocap or restart it), publishing mocap and truth on the bus, one
``groundstation companion`` process, and the test as the hub and harness.

- setpoints stop: the companion holds the last position, then lands after ``--land-after``;
- mocap stops for the drone: the flight controller's EKF failsafe lands it; the companion relays
  the flight controller's STATUSTEXT and mode change on the bus and stops controlling;
- the companion is killed: its SET_ATTITUDE_TARGET and external-navigation streams both stop; the
  flight controller's failsafes land the vehicle (GUID_TIMEOUT's brake-and-hold at 1 s, then the
  EKF failsafe at 1.3 s: 0.3 s stale plus ekf_check's 1 s, external navigation comes through the
  companion);
- the flight controller restarts: the companion reports the link lost, reconnects, re-requests its
  streams and the vehicle can be flown again.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from groundstation.bus import codec as c
from groundstation.bus.session import AsyncBus, BusConfig, hub_config
from groundstation.core.control.types import Reference
from groundstation.sitl.build import build_sim
from groundstation.sitl.publish import MocapPublisher
from tests.e2e.conftest import Ports, Procs, Station, run_async, start_companion
from tests.sitl.conftest import Client, SitlThread

TEAM = "fs"
ALT = 1.0
HOLD = np.array([[0.0, 0.0, ALT]])
LAND = 9
GUIDED = 4


class Still:
    def sample(self, t: float) -> Reference:
        return Reference.hold(HOLD)


@dataclass
class Rig:
    sitl: SitlThread
    pub: MocapPublisher
    ports: Ports

    def restart(self) -> None:
        """Stop the SITL (the flight controller goes away) and start a fresh one on the same
        ports: a flight-controller reboot."""
        links = self.sitl.links
        self.sitl.stop()
        self.pub.close()
        sim = build_sim(drones=1, mocap_direct=False)
        self.pub = MocapPublisher(sim, _member(self.ports), team=TEAM, truth_hz=50.0)
        s = SitlThread(sim)
        s.links = links
        self.sitl = s.start()


def _member(ports: Ports) -> BusConfig:
    return BusConfig(connect=[ports.hub], listen=["tcp/127.0.0.1:0"])


def _make_rig(ports: Ports, mocap_direct: bool = False) -> Rig:
    sim = build_sim(drones=1, mocap_direct=mocap_direct)
    pub = MocapPublisher(sim, _member(ports), team=TEAM, truth_hz=50.0)
    r = Rig(SitlThread(sim).start(), pub, ports)
    r.ports = Ports(ports.bus, r.sitl.links.base_port)
    return r


@pytest.fixture
def rig(ports: Ports) -> Iterator[Rig]:
    r = _make_rig(ports)
    try:
        yield r
    finally:
        r.sitl.stop()
        r.pub.close()


@pytest.fixture
def rig_direct(ports: Ports) -> Iterator[Rig]:
    """The SITL also feeds its flight controller the mocap directly (--mocap-direct)."""
    r = _make_rig(ports, mocap_direct=True)
    try:
        yield r
    finally:
        r.sitl.stop()
        r.pub.close()


def _codes(st: Station) -> list[str]:
    return [e.code.name for e in st.events[1]]


def _texts(st: Station) -> list[str]:
    return [e.text for e in st.events[1]]


async def _airborne(st: Station, procs: Procs) -> asyncio.Task:
    """Companion ready, GUIDED, armed, FC take-off to ALT, then the force loop holding HOLD with a
    live setpoint stream (returned task; cancel it to stop the stream)."""
    assert await st.wait_ready(60), procs.report()
    assert await st.wait_for(lambda: st.rec.poses[1] > 50, 10), "no mocap on the bus"
    await asyncio.sleep(0.5)
    for code, p1 in ((c.CommandCode.SET_MODE, 4.0), (c.CommandCode.ARM, 0.0)):
        a = await st.command(1, code, p1)
        assert a is not None and a.result == 0, (code, a, _texts(st), procs.report())
    a = await st.command(1, c.CommandCode.TAKEOFF, ALT)
    assert a is not None and a.result == 0
    assert await st.wait_for(lambda: st.z(1) > ALT - 0.05, 20), st.z(1)
    stream = asyncio.create_task(st.play(Still(), 0.0, 1e6))
    await asyncio.sleep(0.3)
    a = await st.command(1, c.CommandCode.START_CONTROL)
    assert a is not None and a.result == 0
    await asyncio.sleep(1.5)
    tel = st.latest(1)
    assert tel.flags & c.TEL_CONTROLLING and tel.custom_mode == GUIDED
    return stream


def _truth_since(st: Station, w_ns: int) -> np.ndarray:
    """Rows (wall s, x, y, z, simulated vz) of the truth published since ``w_ns``."""
    return np.array(
        [[t * 1e-9, *tr.rows[0].pos, tr.rows[0].vel[2]] for t, tr in st.rec.truth if t >= w_ns]
    )


def _fastest_descent(traj: np.ndarray) -> float:
    """The most negative simulated vertical speed (m/s). Read from the physics' own velocity:
    differencing positions over their publish stamps reads a burst of truth after a host stall
    (the real-time SITL catching up) as a fall."""
    return float(traj[:, 4].min())


async def _landed(st: Station, timeout: float) -> bool:
    return await st.wait_for(
        lambda: st.latest(1) is not None and not (st.latest(1).flags & c.TEL_ARMED), timeout
    )


def _session(rig: Rig) -> tuple[AsyncBus, Station]:
    bus = AsyncBus.open(hub_config(rig.ports.bus))
    return bus, Station(bus, TEAM, [1])


def test_setpoints_stop_companion_holds_lowers_then_lands(rig: Rig, procs: Procs):
    """No station: hold after 0.5 s without setpoints, after 2 s of hold lower the payload at
    0.3 m/s under the companion's own force control, move clear of it, then LAND."""

    async def go():
        bus, st = _session(rig)
        try:
            start_companion(procs, rig.ports, 1, TEAM, None, "--land-after", "2")
            stream = await _airborne(st, procs)
            stream.cancel()
            w_stop = time.time_ns()
            assert await st.wait_for(lambda: "SETPOINT_STALE" in _codes(st), 2.0)
            t_stale = time.time_ns()
            assert await st.wait_for(lambda: "LANDING" in _codes(st), 5.0), _codes(st)
            t_desc = time.time_ns()
            hold = _truth_since(st, w_stop)
            hold = hold[hold[:, 0] <= t_desc * 1e-9]
            assert await st.wait_for(lambda: st.latest(1).custom_mode == LAND, 15.0), _texts(st)
            descent = _truth_since(st, t_desc)
            descent = descent[descent[:, 3] > 0.35]  # the companion's own, down to 0.3 m
            assert await _landed(st, 20), _texts(st)
            return (t_stale - w_stop) * 1e-9, (t_desc - t_stale) * 1e-9, hold, descent, st
        finally:
            bus.close()

    stale_after, desc_after, hold, descent, st = run_async(go(), 150)
    err = np.linalg.norm(hold[:, 1:4] - HOLD[0], axis=1)
    vz = _fastest_descent(descent)
    print(f"stale after {stale_after:.2f} s, descent after {desc_after:.2f} s of hold, "
          f"hold error max {100 * err.max():.1f} cm, fastest descent {vz:.2f} m/s; "
          f"{[t for t in _texts(st) if 'payload' in t or 'land' in t.lower()]}")  # fmt: skip
    assert 0.4 < stale_after < 1.0
    assert 1.8 < desc_after < 3.0
    assert err.max() < 0.10
    assert vz > -0.45  # lowered at 0.3 m/s by the companion, not dropped
    assert st.truth_pos(1)[2] < 0.1


def test_mocap_stops_ekf_failsafe_lands_and_companion_reports(rig: Rig, procs: Procs):
    async def go():
        bus, st = _session(rig)
        try:
            start_companion(procs, rig.ports, 1, TEAM, None)
            stream = await _airborne(st, procs)
            rig.sitl.call(lambda: rig.sitl.sim.model.mocap_dropout.__setitem__(0, True))
            w_cut = time.time_ns()
            assert await st.wait_for(lambda: st.latest(1).custom_mode == LAND, 3.0)
            t_land = (time.time_ns() - w_cut) * 1e-9
            assert await st.wait_for(lambda: any("EKF Failsafe" in t for t in _texts(st)), 2.0), (
                _texts(st)
            )
            assert await _landed(st, 25), _texts(st)
            stream.cancel()
            return t_land, _truth_since(st, w_cut), st
        finally:
            bus.close()

    t_land, traj, st = run_async(go(), 150)
    texts = _texts(st)
    print(f"LAND {t_land:.2f} s after the mocap cut; fastest descent "
          f"{_fastest_descent(traj):.2f} m/s; events {texts}")  # fmt: skip
    assert 1.2 < t_land < 3.0, t_land  # 0.3 s stale + ekf_check's 1 s, and the telemetry
    assert any("control stopped" in t for t in texts)  # the companion left the loop to the FC
    assert "MODE_CHANGED" in _codes(st)
    assert _fastest_descent(traj) > -1.5, _fastest_descent(traj)  # a controlled descent
    assert st.truth_pos(1)[2] < 0.1


def test_companion_killed_fc_failsafes_land(rig: Rig, procs: Procs):
    async def go():
        bus, st = _session(rig)
        try:
            comp = start_companion(procs, rig.ports, 1, TEAM, None)
            await _airborne(st, procs)
            p0 = st.truth_pos(1)
            comp.kill()
            w_kill = time.time_ns()
            fc = rig.sitl.sim.fcs[0]
            modes = []
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end and fc.armed:
                modes.append((time.time_ns(), fc.mode, fc._guided_kind))
                await asyncio.sleep(0.05)
            return p0, modes, _truth_since(st, w_kill), fc, st
        finally:
            bus.close()

    p0, modes, traj, fc, _st = run_async(go(), 150)
    w0 = traj[0, 0]
    first_land = next((t * 1e-9 - w0 for t, m, _ in modes if m == LAND), None)
    print(f"companion killed: LAND after {first_land} s; armed at end: {fc.armed}")
    assert first_land is not None and first_land < 2.5, first_land
    assert not fc.armed
    before = traj[traj[:, 0] < w0 + first_land]
    assert np.linalg.norm(before[:, 1:4] - p0, axis=1).max() < 0.15  # held while failsafes act
    assert _fastest_descent(traj) > -1.5, _fastest_descent(traj)
    assert traj[-1, 3] < 0.1


def test_fc_restart_companion_reconnects(rig: Rig, procs: Procs):
    async def go():
        bus, st = _session(rig)
        try:
            start_companion(procs, rig.ports, 1, TEAM, None)
            assert await st.wait_ready(60), procs.report()
            await asyncio.sleep(0.5)
            await asyncio.to_thread(rig.sitl.stop)
            assert await st.wait_for(lambda: "FC_LINK_LOST" in _codes(st), 5.0), _codes(st)
            await asyncio.sleep(1.0)
            assert not st.ready(1)
            await asyncio.to_thread(rig.restart)
            n_up = _codes(st).count("FC_LINK_UP")
            assert await st.wait_for(lambda: _codes(st).count("FC_LINK_UP") > n_up, 10.0)
            assert await st.wait_for(lambda: st.ready(1), 10.0)
            # the new flight controller is fully usable through the companion
            stream = await _airborne(st, procs)
            stream.cancel()
            a = await st.command(1, c.CommandCode.LAND)
            assert a is not None and a.result == 0
            assert await _landed(st, 20)
            return st
        finally:
            bus.close()

    st = run_async(go(), 150)
    print(_codes(st))


def test_companion_killed_guided_timeout_holds_then_gcs_failsafe_lands(
    rig_direct: Rig, procs: Procs
):
    """With external navigation independent of the companion (the SITL's mocap-direct, as a
    flight controller wired to the mocap would be), killing the companion shows the layers one by
    one: GUID_TIMEOUT (1 s) brakes and holds; then, the ground station gone too (its heartbeats
    stop), the GCS failsafe (FS_GCS_TIMEOUT 5 s) lands."""
    rig = rig_direct
    gcs = Client(rig.sitl.port(0, 0))  # a ground-control program on the GCS link, sysid 255

    async def pump(stop: asyncio.Event) -> None:
        while not stop.is_set():
            await asyncio.to_thread(gcs.pump, 0.1)
            gcs.inbox.clear()

    async def go():
        bus, st = _session(rig)
        stop_gcs = asyncio.Event()
        hb = asyncio.create_task(pump(stop_gcs))
        try:
            comp = start_companion(procs, rig.ports, 1, TEAM, None)
            await _airborne(st, procs)
            p0 = st.truth_pos(1)
            comp.kill()
            w_kill = time.time_ns()
            stop_gcs.set()  # the station's side goes silent with it
            await hb
            fc = rig.sitl.sim.fcs[0]
            log = []
            t_end = time.monotonic() + 30
            while time.monotonic() < t_end and fc.armed:
                log.append((time.time_ns() * 1e-9, fc.mode, fc._guided_kind))
                await asyncio.sleep(0.05)
            return p0, log, _truth_since(st, w_kill), fc
        finally:
            stop_gcs.set()
            hb.cancel()
            bus.close()
            gcs.close()

    p0, log, traj, fc = run_async(go(), 150)
    w0 = traj[0, 0]
    t_hold = next((t - w0 for t, m, k in log if m == GUIDED and k == "hold"), None)
    t_land = next((t - w0 for t, m, _ in log if m == LAND), None)
    print(f"companion killed: guided hold after {t_hold} s, LAND after {t_land} s")
    assert t_hold is not None and 0.8 < t_hold < 1.6
    # FS_GCS_TIMEOUT is 5 s after the *last* heartbeat, which the 1 Hz ground-control program
    # may have sent up to a second before the kill.
    assert t_land is not None and 3.9 < t_land < 7.0
    held = traj[traj[:, 0] < w0 + t_land]
    assert np.linalg.norm(held[:, 1:4] - p0, axis=1).max() < 0.10
    assert not fc.armed and traj[-1, 3] < 0.1
