"""The companion process against a fake flight controller, over real UDP and Zenoh (loopback)."""

import asyncio
import contextlib
import os
from collections.abc import AsyncIterator
from dataclasses import dataclass, field

import numpy as np

from groundstation.bus import codec as c
from groundstation.bus import keys as k
from groundstation.bus.session import AsyncBus, hub_config, member_config
from groundstation.companion.process import Companion, CompanionConfig
from groundstation.core.frames import GRAVITY
from tests.companion.fake_fc import FakeFC

BASE = 18000 + (os.getpid() % 500) * 4


async def _wait(pred, timeout: float, step: float = 0.02) -> bool:
    t = 0.0
    while t < timeout:
        if pred():
            return True
        await asyncio.sleep(step)
        t += step
    return pred()


async def _scenario() -> dict:
    fc_port, bus_port = BASE, BASE + 1
    fc = FakeFC(fc_port, sysid=2).start()
    hub = AsyncBus.open(hub_config(bus_port))
    cfg = CompanionConfig(
        drone_id=2,
        fc_port=fc_port,
        team="t",
        bus=member_config(bus_port),
        land_after=1.0,
        descent_rate=10.0,  # the fake flight controller does not move: a short descent
    )
    comp = Companion(cfg)
    stop = asyncio.Event()
    task = asyncio.create_task(comp.run(stop))
    tel: list[c.Telemetry] = []
    events: list[c.Event] = []
    acks: list[c.Ack] = []
    hub.subscribe_callback(k.telemetry_key("t", 2), lambda _, d: tel.append(c.decode(d)[1]))
    hub.subscribe_callback(k.event_key("t", 2), lambda _, d: events.append(c.decode(d)[1]))
    hub.subscribe_callback(k.ack_key("t", 2), lambda _, d: acks.append(c.decode(d)[1]))
    sp_st, cmd_st = c.Stamper(0), c.Stamper(0)
    out: dict = {}
    sp_task = None
    target = (0.3, -0.2, 1.9)
    try:
        assert await _wait(lambda: comp.state is not None and len(tel) > 0, 10.0)

        async def stream(n_max: int = 10**9) -> None:
            for i in range(n_max):
                sp = c.Setpoint(target, t=i * 0.02)
                hub.publish(k.setpoint_key("t", 2), sp_st.encode(sp))
                await asyncio.sleep(0.02)

        sp_task = asyncio.create_task(stream())
        await asyncio.sleep(0.2)
        hub.publish(k.command_key("t", 2), cmd_st.encode(c.Command(c.CommandCode.START_CONTROL)))
        assert await _wait(lambda: any(a.code is c.CommandCode.START_CONTROL for a in acks), 3.0)
        await asyncio.sleep(3.0)
        # bad input on the setpoint key: malformed, truncated, wrong version, replayed, older
        bad_version = bytearray(sp_st.encode(c.Setpoint(target)))
        bad_version[2] = 9
        for blob in (bytes(40), sp_st.encode(c.Setpoint(target))[:-3], bytes(bad_version)):
            hub.publish(k.setpoint_key("t", 2), blob)
            # paced: zenoh's default congestion control drops from a burst on a busy machine
            # (CI once lost the third of six back-to-back puts); the filter is under test here
            await asyncio.sleep(0.02)
        # back to back, encoded just now: the copy must follow its original before the
        # setpoint stream's next message makes both merely old
        good = sp_st.encode(c.Setpoint(target, t=0.0))
        # next in sequence and freshly stamped, but from earlier in the mission
        older = sp_st.encode(c.Setpoint((5.0, 5.0, 5.0), t=0.0))
        for blob in (good, good, older):  # reliably: three back to back, all must arrive
            hub.publish(k.setpoint_key("t", 2), blob, reliable=True)
        await asyncio.sleep(0.5)
        out["track"] = [t for t in tel[-20:]]
        out["steps"] = (comp.counters.steps_event, comp.counters.steps_fallback)  # FC streaming
        out["filter"] = dict(comp.sp_filter.stats.dropped)
        out["restarts"] = comp.sp_filter.stats.restarts
        out["refused_older"] = comp.supervisor.refused_older
        # setpoints stop: hold, lower (the payload), then land
        sp_task.cancel()
        assert await _wait(lambda: comp.supervisor.state is c.SupervisorState.HOLD, 1.5)
        assert await _wait(lambda: comp.supervisor.state is c.SupervisorState.DESCEND, 1.5)
        assert await _wait(lambda: comp.supervisor.state is c.SupervisorState.LAND, 2.0)
        assert await _wait(lambda: fc.mode == 9, 1.0)
        out["hold_pos"] = tel[-1].pos
        # flight controller restarts: link lost, then up again
        fc.stop()
        assert await _wait(lambda: not comp.fc_link_up, 3.0)
        fc2 = FakeFC(fc_port, sysid=2).start()
        try:
            assert await _wait(lambda: comp.fc_link_up and comp.state.t_fc < 2.0, 5.0)
            # the link-up event travels the bus: wait for it rather than read the list at once
            # (a loaded machine once had it in flight when the list was read)
            await _wait(lambda: [e.code for e in events].count(c.EventCode.FC_LINK_UP) >= 2, 3.0)
        finally:
            fc2.stop()
        out["events"] = [e.code for e in events]
        out["latency"] = np.array(comp.counters.latency)
        out["loop_p99_us"] = comp.loop_stats.err_p99_us()
        out["fc_got"] = dict(fc.got)
        out["m"], out["f_ext"] = fc.m, fc.f_ext
        return out
    finally:
        if sp_task:
            sp_task.cancel()
        stop.set()
        await asyncio.wait_for(task, 5.0)
        hub.close()
        if not fc._stop.is_set():
            fc.stop()


def test_companion_tracks_observes_fails_safe_and_reconnects():
    out = asyncio.run(asyncio.wait_for(_scenario(), 40.0))
    track = out["track"]
    for t in track:
        assert np.linalg.norm(np.subtract(t.pos, t.ref_pos)) < 0.05, (t.pos, t.ref_pos)
        assert t.flags & c.TEL_CONTROLLING and t.supervisor is c.SupervisorState.TRACKING
    # observer: true total disturbance D̃ = −m g e3 + f_ext, within 20 %
    truth = np.array([0.0, 0.0, -out["m"] * GRAVITY]) + out["f_ext"]
    d_hat = np.array(track[-1].d_hat)
    assert np.linalg.norm(d_hat - truth) < 0.2 * np.linalg.norm(truth)
    f = out["filter"]
    assert f["malformed:BadMagicError"] == 1 and f["malformed:SizeError"] == 1
    assert f["malformed:VersionError"] == 1 and f["replayed"] >= 1
    # the setpoint of an older mission time passes the filter (newer seq and stamp), but the
    # supervisor refuses it: the reference never jumps back (a sender restart, which starts a
    # new mission-time epoch, is tests/companion/test_commands_retry.py's)
    assert out["restarts"] == 0 and out["refused_older"] >= 2
    assert all(t.ref_pos[0] < 1.0 for t in track)
    ev = out["events"]
    for code in (c.EventCode.SETPOINT_STALE, c.EventCode.LANDING, c.EventCode.FC_LINK_LOST):
        assert code in ev
    assert ev.count(c.EventCode.FC_LINK_UP) >= 2
    assert out["fc_got"]["SET_ATTITUDE_TARGET"] > 800
    # event-driven: most steps run on a just-completed input, so the typical latency is well
    # under one 2.5 ms period (loose bounds: shared test machines)
    ev, fb = out["steps"]
    assert ev > 4 * fb, out["steps"]
    assert np.percentile(out["latency"], 50) < 1.5e-3
    print("latency p50/p99 ms", np.percentile(out["latency"], [50, 99]) * 1e3)
    print("loop p99 period error us", out["loop_p99_us"])


@dataclass
class _Running:
    """Drone 3's companion running against a fake flight controller, with what it publishes."""

    fc: FakeFC
    hub: AsyncBus
    comp: Companion
    tel: list[c.Telemetry] = field(default_factory=list)
    events: list[c.Event] = field(default_factory=list)
    acks: list[c.Ack] = field(default_factory=list)


@contextlib.asynccontextmanager
async def _running(offset: int, **cfg) -> AsyncIterator[_Running]:
    """Drone 3's companion on ports ``BASE + offset`` (flight controller) and the next (bus)."""
    fc_port, bus_port = BASE + offset, BASE + offset + 1
    fc = FakeFC(fc_port, sysid=3).start()
    hub = AsyncBus.open(hub_config(bus_port))
    comp = Companion(
        CompanionConfig(drone_id=3, fc_port=fc_port, team="t", bus=member_config(bus_port), **cfg)
    )
    stop = asyncio.Event()
    task = asyncio.create_task(comp.run(stop))
    r = _Running(fc, hub, comp)
    hub.subscribe_callback(k.telemetry_key("t", 3), lambda _, d: r.tel.append(c.decode(d)[1]))
    hub.subscribe_callback(k.event_key("t", 3), lambda _, d: r.events.append(c.decode(d)[1]))
    hub.subscribe_callback(k.ack_key("t", 3), lambda _, d: r.acks.append(c.decode(d)[1]))
    try:
        yield r
    finally:
        stop.set()
        await asyncio.wait_for(task, 5.0)
        hub.close()
        fc.stop()


async def _starved_scenario() -> tuple[list[c.Telemetry], list[c.Event]]:
    """Control on, with limits no loop can meet (10x the nominal rate): the companion reports
    itself starved within ~0.5 s of its window filling, and stops judging once control stops."""
    from groundstation.companion.starvation import StarvationLimits

    async with _running(2, starvation=StarvationLimits(min_rate_fraction=10.0)) as r:
        hub, comp, tel = r.hub, r.comp, r.tel
        sp_st, cmd_st = c.Stamper(0), c.Stamper(0)
        assert await _wait(lambda: comp.state is not None and len(tel) > 0, 10.0)
        for i in range(10):
            hub.publish(k.setpoint_key("t", 3), sp_st.encode(c.Setpoint((0, 0, 1), t=i * 0.02)))
            await asyncio.sleep(0.02)
        hub.publish(k.command_key("t", 3), cmd_st.encode(c.Command(c.CommandCode.START_CONTROL)))

        async def stream() -> None:
            for i in range(10, 10**9):
                hub.publish(k.setpoint_key("t", 3), sp_st.encode(c.Setpoint((0, 0, 1), t=i * 0.02)))
                await asyncio.sleep(0.02)

        sp = asyncio.create_task(stream())
        ok = await _wait(lambda: any(t.flags & c.TEL_STARVED for t in tel), 5.0)
        sp.cancel()
        assert ok, [e.text for e in r.events]
        hub.publish(k.command_key("t", 3), cmd_st.encode(c.Command(c.CommandCode.STOP_CONTROL)))
        assert await _wait(lambda: not comp.starve.starved, 3.0)
        await asyncio.sleep(0.3)
        return tel, r.events


def test_companion_reports_itself_starved():
    tel, events = asyncio.run(asyncio.wait_for(_starved_scenario(), 40.0))
    said = [e.text for e in events if e.code is c.EventCode.STARVED]
    assert said[0].startswith("companion 3 starved: force loop"), said
    assert "< 1000% of 400" in said[0], said
    assert said[-1] == "companion 3 not controlling: timing no longer judged", said
    assert not tel[-1].flags & c.TEL_STARVED


async def _forged_commands_scenario() -> tuple[list[c.Ack], dict, Companion]:
    async with _running(4) as r:
        st = c.Stamper(0)
        assert await _wait(lambda: r.comp.fc_link_up, 10.0)
        before = dict(r.fc.got)
        for cmd in (
            c.Command(c.CommandCode.TAKEOFF, 1e30),  # issue 13's attack
            c.Command(c.CommandCode.SET_MODE, 1.0),  # ACRO
            c.Command(c.CommandCode.DISARM, 0.0, 7.0),
        ):
            r.hub.publish(k.command_key("t", 3), st.encode(cmd), reliable=True)
            await asyncio.sleep(0.05)
        assert await _wait(lambda: len(r.acks) >= 3, 5.0), r.acks
        await asyncio.sleep(0.3)
        return r.acks, {m: r.fc.got.get(m, 0) - before.get(m, 0) for m in r.fc.got}, r.comp


def test_companion_refuses_commands_no_station_may_send():
    """A take-off to 1e30 m, a mode without position hold and a disarm with an unknown
    parameter are answered DENIED and never reach the flight controller."""
    acks, got, comp = asyncio.run(asyncio.wait_for(_forged_commands_scenario(), 40.0))
    assert [a.result for a in acks] == [2, 2, 2], acks
    assert got.get("COMMAND_LONG", 0) == 0, got
    assert dict(comp.counters.cmd_refused) == {"takeoff_altitude": 1, "mode": 1, "disarm_param": 1}
    assert "refused 1 disarm_param, 1 mode, 1 takeoff_altitude" in comp.summary()
