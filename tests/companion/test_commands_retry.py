"""Commands are never lost and a restarted station is accepted.

Unit tests drive the companion's command and setpoint paths directly (a UDP socket stands in for
the flight controller, a list for the bus); the loopback test retries through real Zenoh sessions
and a fake flight controller while copies are deliberately lost at every hop.
"""

from __future__ import annotations

import asyncio
import socket
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from groundstation.bus import codec as c
from groundstation.bus import keys as k
from groundstation.bus.session import AsyncBus, hub_config, member_config
from groundstation.companion import process
from groundstation.companion.harness import FlightHarness
from groundstation.companion.process import Companion, CompanionConfig
from tests.companion.fake_fc import FakeFC

CMD = c.CommandCode
DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


class ListBus:
    """Stands in for AsyncBus: records every put."""

    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes, bool]] = []

    def publish(self, key: str, payload: bytes, *, reliable: bool = False) -> None:
        self.puts.append((key, payload, reliable))

    def acks(self) -> list[c.Ack]:
        return [c.decode(d)[1] for key, d, _ in self.puts if key.endswith("/ack")]

    def events(self) -> list[c.Event]:
        return [c.decode(d)[1] for key, d, _ in self.puts if key.endswith("/event")]


class Bench:
    """A companion whose flight-controller socket is ours; nothing runs in the background."""

    def __init__(self) -> None:
        self.comp = Companion(CompanionConfig(drone_id=1, team="t"))
        self.bus = ListBus()
        self.comp.bus = self.bus  # type: ignore[assignment]
        self.fc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.fc.bind(("127.0.0.1", 0))
        self.fc.settimeout(0.5)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect(self.fc.getsockname())
        self.comp._sock = sock
        self.parser = mavlink.MAVLink(None, 1, 1)
        self.station = c.Stamper(0)
        self.key = k.command_key("t", 1)

    def close(self) -> None:
        assert self.comp._sock is not None
        self.comp._sock.close()
        self.fc.close()

    def send(self, data: bytes) -> bytes:
        self.comp._on_command(self.key, data)
        return data

    def command(self, code: CMD, p1: float = 0.0) -> bytes:
        return self.send(self.station.encode(c.Command(code, p1)))

    def to_fc(self) -> list[Any]:
        """COMMAND_LONGs the companion has sent so far."""
        out = []
        self.fc.setblocking(False)
        try:
            while True:
                out += self.parser.parse_buffer(self.fc.recv(4096)) or []
        except BlockingIOError:
            pass
        return [m for m in out if m.get_type() == "COMMAND_LONG"]

    def ack(self, command: int, result: int = 0) -> None:
        self.comp._fc_COMMAND_ACK(mavlink.MAVLink_command_ack_message(command, result), 0.0)


@pytest.fixture
def bench(monkeypatch):
    monkeypatch.setattr(process, "CMD_RESEND_GAP", 0.0)
    b = Bench()
    yield b
    b.close()


def test_repeat_is_answered_again_never_executed_twice(bench):
    comp = bench.comp
    first = bench.command(CMD.SET_MODE, 4.0)
    (m,) = bench.to_fc()
    assert (m.command, m.param2, m.confirmation) == (DO_SET_MODE, 4.0, 0)
    bench.send(first)  # a retry while the FC has not answered: the COMMAND_LONG again
    (m,) = bench.to_fc()
    assert (m.command, m.param2, m.confirmation) == (DO_SET_MODE, 4.0, 1)
    bench.ack(DO_SET_MODE)
    assert bench.bus.acks() == [c.Ack(0, CMD.SET_MODE, 0)]
    bench.ack(DO_SET_MODE)  # the second copy's ACK: nobody waits for it
    for _ in range(3):  # retries after the answer: the same ack again, nothing to the FC
        bench.send(first)
    assert bench.to_fc() == [] and bench.bus.acks() == [c.Ack(0, CMD.SET_MODE, 0)] * 4
    assert all(rel for key, _, rel in bench.bus.puts if key.endswith("/ack"))  # reliably

    calls = []
    comp._start_control = lambda: calls.append(1) or 0  # type: ignore[method-assign]
    start = bench.command(CMD.START_CONTROL)
    bench.send(start)
    assert calls == [1] and bench.bus.acks()[-2:] == [c.Ack(1, CMD.START_CONTROL, 0)] * 2
    assert comp.counters.cmd_repeats == 5 and comp.counters.cmd_resent == 1


def test_set_mode_and_land_keep_their_own_acks(bench):
    """Both are DO_SET_MODE and COMMAND_ACK names only the command: one in flight at a time."""
    bench.command(CMD.SET_MODE, 4.0)
    land = bench.command(CMD.LAND)
    assert [m.param2 for m in bench.to_fc()] == [4.0]  # LAND waits for the first ACK
    bench.send(land)  # its retry does not jump the queue either
    assert bench.to_fc() == []
    bench.ack(DO_SET_MODE, 0)
    assert [m.param2 for m in bench.to_fc()] == [9.0]
    bench.ack(DO_SET_MODE, 4)
    assert bench.bus.acks() == [c.Ack(0, CMD.SET_MODE, 0), c.Ack(1, CMD.LAND, 4)]
    # the companion's own failsafe LAND queues the same way; its ACK is absorbed
    bench.command(CMD.SET_MODE, 4.0)
    bench.comp._set_mode(process.MODE_LAND)
    bench.ack(DO_SET_MODE)
    bench.ack(DO_SET_MODE)
    assert [m.param2 for m in bench.to_fc()] == [4.0, 9.0]
    assert bench.bus.acks()[2:] == [c.Ack(2, CMD.SET_MODE, 0)] and not bench.comp._pending


def test_queue_per_command_is_bounded(bench):
    for _ in range(process.CMD_QUEUE_MAX + 1):
        bench.command(CMD.SET_MODE, 4.0)  # the flight controller does not answer
    assert len(bench.to_fc()) == 1 and len(bench.comp._pending[DO_SET_MODE]) == 8
    assert bench.bus.acks() == [c.Ack(process.CMD_QUEUE_MAX, CMD.SET_MODE, 1)]


def test_unanswered_command_fails_after_timeout(bench):
    comp = bench.comp
    take = bench.command(CMD.TAKEOFF, 1.5)
    bench.command(CMD.LAND)  # another id: goes out at once
    assert [m.command for m in bench.to_fc()] == [NAV_TAKEOFF, DO_SET_MODE]
    bench.send(take)  # LAND was relayed since: re-sending TAKEOFF now would reorder them
    assert bench.to_fc() == [] and comp.counters.cmd_resent == 0
    now = time.monotonic()
    comp._expire_commands(now + 0.5 * process.CMD_ACK_TIMEOUT)
    assert bench.bus.acks() == []
    comp._expire_commands(now + process.CMD_ACK_TIMEOUT + 0.01)
    assert bench.bus.acks() == [c.Ack(0, CMD.TAKEOFF, 4), c.Ack(1, CMD.LAND, 4)]
    assert comp.counters.cmd_timeouts == 2 and not comp._pending
    assert sum("no COMMAND_ACK" in e.text for e in bench.bus.events()) == 2
    bench.send(take)  # the answer is recorded: FAILED again, no new COMMAND_LONG
    assert bench.to_fc() == [] and bench.bus.acks()[-1] == c.Ack(0, CMD.TAKEOFF, 4)
    bench.ack(NAV_TAKEOFF)  # a late ACK after the timeout is dropped (nothing waits)
    assert len(bench.bus.acks()) == 3


def test_filter_still_drops_and_a_restarted_station_is_accepted(bench):
    comp, f = bench.comp, bench.comp.cmd_filter
    now = time.time_ns()
    arm = c.Command(CMD.ARM)
    bench.send(c.encode(arm, src=0, seq=5, stamp_ns=now - 3_000_000_000))  # stale
    bench.send(c.encode(arm, src=0, seq=6, stamp_ns=now + 3_000_000_000))  # from the future
    bench.send(b"\xa7" + bytes(40))  # malformed
    assert bench.to_fc() == [] and f.stats.dropped["stale"] == 1
    assert f.stats.dropped["future"] == 1 and f.stats.total_dropped == 3
    first = bench.send(c.encode(arm, src=0, seq=10, stamp_ns=now))
    bench.ack(ARM_DISARM)
    bench.send(c.encode(c.Command(CMD.DISARM), src=0, seq=10, stamp_ns=now + 1))  # same seq
    bench.send(c.encode(c.Command(CMD.DISARM), src=0, seq=9, stamp_ns=now - 1))  # reordered
    assert len(bench.to_fc()) == 1 and f.stats.dropped["reordered"] == 1
    assert f.stats.dropped["replayed"] == 1
    bench.send(c.encode(arm, src=0, seq=10, stamp_ns=now + 2))  # the newest, re-stamped: a copy
    assert bench.bus.acks() == [c.Ack(10, CMD.ARM, 0)] * 2 and bench.to_fc() == []
    # the station restarts: seq 0 with a newer stamp is a new command, not an old one's copy
    bench.station = c.Stamper(0)
    bench.command(CMD.ARM)
    assert len(bench.to_fc()) == 1 and f.stats.restarts == 1 and list(comp._ledger) == [(0, 0)]
    bench.ack(ARM_DISARM, 4)
    assert bench.bus.acks()[-1] == c.Ack(0, CMD.ARM, 4)
    bench.send(first)  # the previous station's copy: its ledger is gone, the filter drops it
    assert bench.to_fc() == [] and len(bench.bus.acks()) == 3


def test_restamped_retry_of_an_older_command_is_a_copy(bench):
    """The station (groundstation/station) re-stamps each copy and may have several commands
    out per drone: a re-stamped copy of an older seq is a retry, not a sender restart."""
    comp, f = bench.comp, bench.comp.cmd_filter
    now = time.time_ns()
    bench.send(c.encode(c.Command(CMD.TAKEOFF, 1.5), src=0, seq=0, stamp_ns=now))
    bench.send(c.encode(c.Command(CMD.ARM), src=0, seq=1, stamp_ns=now + 1000))
    assert [m.command for m in bench.to_fc()] == [NAV_TAKEOFF, ARM_DISARM]
    bench.ack(ARM_DISARM)
    bench.send(c.encode(c.Command(CMD.TAKEOFF, 1.5), src=0, seq=0, stamp_ns=now + 250_000_000))
    assert bench.to_fc() == [] and f.stats.restarts == 0  # pending, but ARM was relayed since
    bench.ack(NAV_TAKEOFF)
    bench.send(c.encode(c.Command(CMD.TAKEOFF, 1.5), src=0, seq=0, stamp_ns=now + 500_000_000))
    assert bench.bus.acks() == [c.Ack(1, CMD.ARM, 0)] + [c.Ack(0, CMD.TAKEOFF, 0)] * 2
    assert bench.to_fc() == [] and f.stats.restarts == 0 and comp.counters.cmd_repeats == 2
    # the same seq and body stamped 11 s after the first: a new station, the command runs again
    later = now + 11_000_000_000
    comp.cmd_filter._clock = lambda: later
    bench.send(c.encode(c.Command(CMD.TAKEOFF, 1.5), src=0, seq=0, stamp_ns=later))
    assert [m.command for m in bench.to_fc()] == [NAV_TAKEOFF] and f.stats.restarts == 1


def test_old_exact_copy_is_answered_but_not_run(bench):
    """A retry keeps its first stamp: answered after the 2 s a new command may be old."""
    comp = bench.comp
    t_old = time.time_ns() - 1_900_000_000
    data = bench.send(c.encode(c.Command(CMD.HOLD), src=0, seq=3, stamp_ns=t_old))
    assert bench.bus.acks() == [c.Ack(3, CMD.HOLD, 0)]
    rec = comp._ledger[(0, 3)]
    time.sleep(0.15)  # now the copy is > 2 s old
    bench.send(data)
    assert bench.bus.acks() == [c.Ack(3, CMD.HOLD, 0)] * 2 and comp._ledger[(0, 3)] is rec
    assert comp.cmd_filter.stats.dropped["stale"] == 0


def test_far_future_setpoint_does_not_lock_out_the_station_or_a_restarted_one():
    comp = Companion(CompanionConfig(drone_id=1, team="t"))
    key = k.setpoint_key("t", 1)
    a = c.Stamper(0)
    comp._on_setpoint(key, a.encode(c.Setpoint((0.0, 0.0, 1.0), t=1.0)))
    comp._on_setpoint(key, a.encode(c.Setpoint((9.0, 9.0, 9.0), t=1e6)))  # a bad or forged clock
    for i in range(3):  # the same station goes on: its setpoints are taken, none is "older"
        comp._on_setpoint(key, a.encode(c.Setpoint((1.0, 0.0, 1.0), t=1.02 + 0.02 * i)))
    sup = comp.supervisor
    assert sup.refused == {"time_ahead": 1} and sup.refused_older == 0
    assert sup.reference(time.monotonic()).pos[0] == 1.0
    b = c.Stamper(0)  # the station restarted: seq from 0, newer stamps, mission time near 0
    for i in range(3):
        comp._on_setpoint(key, b.encode(c.Setpoint((2.0, float(i), 1.0), t=0.02 * i)))
    assert comp.sp_filter.stats.restarts == 1 and sup.epochs == 1 and sup.refused_older == 0
    ref = sup.reference(time.monotonic())
    assert sup.state is c.SupervisorState.TRACKING and ref.pos[:2] == (2.0, 2.0)


# --- through Zenoh and a fake flight controller ---------------------------------------------------


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LossyFC(FakeFC):
    """Loses the first COMMAND_LONG of each id in ``lose_first``; never ACKs ids in ``mute``."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.lose_first: set[int] = set()
        self.mute: set[int] = set()
        self.copies: list[tuple[int, float, int]] = []
        """(command, param1, confirmation) of every COMMAND_LONG that arrived."""

    def _handle(self, m: Any) -> None:
        if m.get_type() == "COMMAND_LONG" and m.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            self.copies.append((m.command, m.param1, m.confirmation))
            if m.command in self.lose_first:
                self.lose_first.discard(m.command)
                return
            if m.command in self.mute:
                return
        super()._handle(m)


async def _retry_scenario() -> dict[str, Any]:
    fc_port, bus_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    fc = LossyFC(fc_port, sysid=1).start()
    hub = AsyncBus.open(hub_config(bus_port))
    comp = Companion(
        CompanionConfig(drone_id=1, fc_port=fc_port, bus=member_config(bus_port), land_after=30)
    )
    # test-only hooks: lose the first copies of a command before the companion, and its first ack
    lose_cmd: dict[int, int] = {}
    lose_ack: set[int] = set()
    on_command, publish = comp._on_command, comp._publish

    def lossy_command(key: str, data: bytes) -> None:
        seq = c.decode(data)[0].seq
        if lose_cmd.get(seq, 0) > 0:
            lose_cmd[seq] -= 1
            return
        on_command(key, data)

    def lossy_publish(kind: k.Kind, body: c.Body) -> None:
        if isinstance(body, c.Ack) and body.cmd_seq in lose_ack:
            lose_ack.discard(body.cmd_seq)
            return
        publish(kind, body)

    comp._on_command = lossy_command  # type: ignore[method-assign]
    comp._publish = lossy_publish  # type: ignore[method-assign]
    stop = asyncio.Event()
    task = asyncio.create_task(comp.run(stop))
    h = FlightHarness(hub, "team1", [1])
    out: dict[str, Any] = {}

    async def timed(name: str, code: CMD, p1: float = 0.0) -> c.Ack | None:
        t0 = time.monotonic()
        ack = await h.command(1, code, p1)
        out[name] = (ack, time.monotonic() - t0)
        return ack

    try:
        assert await h.wait_for(lambda: h.latest(1) is not None and comp.fc_link_up, 10)
        lose_ack.add(h._cmd[1].seq)  # SET_MODE: its first ack is lost on the way back
        await timed("set_mode", CMD.SET_MODE, 4.0)
        lose_cmd[h._cmd[1].seq] = 2  # ARM: the first two copies never reach the companion
        await timed("arm", CMD.ARM)
        fc.lose_first.add(NAV_TAKEOFF)  # TAKEOFF: the first COMMAND_LONG is lost on UDP
        await timed("takeoff", CMD.TAKEOFF, 1.8)
        out["copies_3"] = list(fc.copies)
        n = len(fc.commands)
        out["pair"] = await asyncio.gather(
            h.command(1, CMD.SET_MODE, 4.0), h.command(1, CMD.LAND)
        )  # sent back to back: both DO_SET_MODE
        out["pair_modes"] = [p2 for cmd, _, p2 in fc.commands[n:] if cmd == DO_SET_MODE]
        fc.mute.add(ARM_DISARM)  # the flight controller never answers DISARM
        await timed("disarm", CMD.DISARM)
        out["copies"], out["counters"] = list(fc.copies), comp.counters
        out["cmd_drops"] = dict(comp.cmd_filter.stats.dropped)
        # setpoints: one far-future mission time (refused: no lock-out), then the station
        # restarts
        old = c.Stamper(0)
        for t in (0.0, 0.02, 1e6, 0.06, 0.08):  # reliably: every one must arrive
            sp = old.encode(c.Setpoint((0.0, 0.0, 1.8), t=t))
            h.bus.publish(k.setpoint_key("team1", 1), sp, reliable=True)
            await asyncio.sleep(0.02)
        assert await h.wait_for(lambda: comp.supervisor.refused["time_ahead"] == 1, 1.0)
        assert comp.supervisor.refused_older == 0
        new = FlightHarness(hub, "team1", [1])  # the restarted station: seqs from 0 again
        ok = False
        for i in range(100):
            sp = c.Setpoint((1.0, 0.5, 1.8), t=0.02 * i)
            new.bus.publish(k.setpoint_key("team1", 1), new._sp[1].encode(sp))
            await asyncio.sleep(0.02)
            tel = new.latest(1)
            if ok := tel is not None and tel.ref_pos[:2] == (1.0, 0.5):
                break
        out["epoch"] = (ok, comp.supervisor.epochs, comp.sp_filter.stats.restarts)
        return out
    finally:
        stop.set()
        await asyncio.wait_for(task, 5)
        hub.close()
        fc.stop()


def test_retries_through_zenoh_and_a_lossy_flight_controller():
    out = asyncio.run(asyncio.wait_for(_retry_scenario(), 19))
    for name, code in (("set_mode", CMD.SET_MODE), ("arm", CMD.ARM), ("takeoff", CMD.TAKEOFF)):
        ack, dt = out[name]
        assert ack is not None and ack.code is code and ack.result == 0, (name, ack)
        print(f"{name}: acked after {dt * 1e3:.0f} ms")
    assert out["set_mode"][1] > 0.2 and out["arm"][1] > 0.45  # through retries, not luck
    # one COMMAND_LONG each for SET_MODE (its ack re-sent from the ledger) and ARM (its lost
    # copies never reached the companion); TAKEOFF's first was lost on UDP: re-sent once
    first_three = [(DO_SET_MODE, 1.0, 0), (ARM_DISARM, 1.0, 0)]
    assert out["copies_3"] == [*first_three, (NAV_TAKEOFF, 0.0, 0), (NAV_TAKEOFF, 0.0, 1)]
    first_ack, land_ack = out["pair"]
    assert first_ack.code is CMD.SET_MODE and land_ack.code is CMD.LAND
    assert first_ack.result == 0 and land_ack.result == 0 and out["pair_modes"] == [4.0, 9.0]
    ack, dt = out["disarm"]
    assert ack is not None and ack.result == 4  # MAV_RESULT_FAILED from the companion
    assert process.CMD_ACK_TIMEOUT <= dt < process.CMD_ACK_TIMEOUT + 0.5
    disarm = [cf for cmd, p1, cf in out["copies"] if (cmd, p1) == (ARM_DISARM, 0.0)]
    assert disarm == list(range(len(disarm))) and len(disarm) >= 4  # a copy at each retry
    print(f"disarm unanswered by the FC: FAILED after {dt * 1e3:.0f} ms, {len(disarm)} copies")
    n = out["counters"]
    assert n.cmd_repeats >= 5 and n.cmd_resent == len(disarm) and n.cmd_timeouts == 1
    assert out["cmd_drops"] == {}, out["cmd_drops"]  # no retry was taken for a replay
    ok, epochs, restarts = out["epoch"]
    assert ok and epochs == 1 and restarts == 1


def test_after_control_stops_the_supervisor_does_not_time_out_into_its_own_landing():
    """Seen after every normal landing (station LAND): the supervisor kept its stale-setpoint
    timers and, 5.5 s later, reported HOLD, DESCEND and "landing on its own" at error severity."""
    comp = Companion(CompanionConfig(drone_id=1, team="t"))
    sup = comp.supervisor
    now = time.monotonic()
    sup.start(now)
    assert sup.offer(c.Setpoint((0.0, 0.0, 1.0), t=1.0), now)
    comp.controlling = True
    comp._stop_control("land commanded", send_hold=False)
    assert sup.update(now + 30.0) is c.SupervisorState.WAITING
    sup._go(now, c.SupervisorState.LAND)  # its own landing is kept (the LAND retries need it)
    comp.controlling = True
    comp._stop_control("landing", send_hold=False)
    assert sup.state is c.SupervisorState.LAND
