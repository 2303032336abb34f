"""The simulated stack as ``groundstation sim`` starts it (station, mocap relay with NatNet from
the SITL, SITL, companions), as separate processes, plus a passive bus recorder of truth and
setpoints."""

from __future__ import annotations

import asyncio
import contextlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from groundstation.bus import api, keys
from groundstation.bus import codec as c
from groundstation.bus.session import AsyncBus, member_config
from groundstation.commands.sim import companion_argv, relay_argv, sitl_argv, station_argv
from groundstation.sitl.publish import decode_truth, truth_key
from tests.e2e.conftest import Ports, Procs
from tests.sitl.conftest import free_base_port

IDS = (1, 2, 3)


def set_param(ports: Ports, drone: int, name: str, value: float, timeout: float = 5.0) -> None:
    """PARAM_SET on drone ``drone``'s GCS port of the SITL, as a ground-control program would
    (the SITL's ``SIM_*`` fault injection, ``BATT_CAPACITY``), until its PARAM_VALUE echoes it."""
    import time

    from pymavlink import mavutil

    port = ports.mav_base + 10 * (drone - 1)
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=254, dialect="common")
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            m.mav.param_set_send(drone, 1, name.encode(), float(value), 9)  # REAL32
            got = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            while got is not None:
                if got.param_id == name and abs(got.param_value - value) < 1e-6:
                    return
                got = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        raise TimeoutError(f"drone {drone}: PARAM_SET {name}={value} not echoed in {timeout} s")
    finally:
        m.close()


async def explain(gs) -> str:
    """What each drone is doing and the station's last events: for a wait that timed out."""
    try:
        ds = await gs.drones()
        evs = await gs.events()
    except Exception as e:  # the station itself may be the one that stopped answering
        return f"(the station did not explain: {type(e).__name__}: {e})"
    rows = [
        f"drone {d.id}: {d.link} age {d.telemetry_age:.1f} s armed {d.armed} mode {d.mode} "
        f"sup {d.supervisor} pos {tuple(round(x, 2) for x in d.pos)} loop {d.loop_hz:.0f} Hz "
        f"fc_age {d.fc_age:.2f} retries {d.retries} err {d.last_error!r}"
        for d in ds.drones
    ]
    rows += [f"  [{e.t:8.2f} s] {e.severity} {e.source} {e.code}: {e.text}" for e in evs[-40:]]
    return "\n".join(rows)


async def wait_state(gs, state: str, timeout: float):
    """``gs.wait_for_state`` that, on a timeout, says what the drones and the station were doing."""
    from groundstation.client.aio import WaitTimeoutError

    try:
        return await gs.wait_for_state(state, timeout=timeout)
    except WaitTimeoutError as e:
        raise AssertionError(f"{e}\n{await explain(gs)}") from e


@dataclass
class Stack:
    ports: Ports
    natnet: int
    team: str
    lockstep: bool = False

    @property
    def endpoint(self) -> str:
        return self.ports.hub


def start_stack(
    procs: Procs,
    ports: Ports,
    mission: Path,
    team: str,
    truth_hz: float = 50.0,
    lockstep: bool = False,
    sitl_extra: tuple[str, ...] = (),
    relay: bool = True,
):
    """The stack as ``groundstation sim`` (``--lockstep``) starts it, with the truth topic.
    ``relay=False``: no relay process; the station receives NatNet and relays the poses itself
    (``groundstation station --mocap natnet``, the one-process layout)."""
    natnet = free_base_port(1) + 1  # the SITL serves NatNet commands one port below
    hub = ports.hub
    ls = ["--lockstep"] if lockstep else []
    station = station_argv(
        mission, team, hub, natnet, lockstep, relay=relay, record=procs.logdir / "flights"
    )
    sitl = sitl_argv(
        mission, team, hub, ports.mav_base, natnet, 0, "--debug-truth", str(truth_hz),
        *ls, *sitl_extra,
    )  # fmt: skip
    procs.start("station", *station)
    if relay:
        procs.start("relay", *relay_argv(mission, team, hub, natnet, lockstep))
    procs.start("sitl", *sitl)
    for i in IDS:
        procs.start(
            f"companion{i}",
            *companion_argv(mission, team, hub, i, ports.companion_port(i), lockstep),
        )
    return Stack(ports, natnet, team, lockstep)


@dataclass
class Recorder:
    """Truth rows and the station's setpoints on one time axis: the senders' wall stamps (ns),
    or in lockstep simulated time (ns): the truth's, and each setpoint's mission time shifted by
    the station's (simulated time − mission time) from its lockstep acks."""

    truth: list[tuple[int, dict[int, np.ndarray]]] = field(default_factory=list)
    truth_d: list[dict[int, np.ndarray]] = field(default_factory=list)
    frames: list = field(default_factory=list)
    """Every truth message as decoded (:class:`~groundstation.sitl.publish.Truth`)."""
    """Per truth row: drone → the true force disturbance low-passed at the observer's W3."""
    observer: dict[int, list[tuple[int, np.ndarray]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    setpoints: dict[int, list[tuple[int, np.ndarray]]] = field(
        default_factory=lambda: defaultdict(list)
    )
    bus: AsyncBus | None = None
    lockstep: bool = False
    offset_ns: int | None = None
    """Lockstep: simulated − mission time of the station (from its first ack)."""
    _pending: list[tuple[int, int, np.ndarray]] = field(default_factory=list)
    observer_summary: dict[int, str] = field(default_factory=dict)

    def open(self, stack: Stack) -> None:
        self.lockstep = stack.lockstep
        self.bus = AsyncBus.open(member_config(stack.ports.bus))
        self.bus.subscribe_callback(truth_key(stack.team), self._on_truth)
        self.bus.subscribe_callback(keys.team_wildcard(stack.team, keys.Kind.SETPOINT), self._on_sp)
        if self.lockstep:
            self.bus.subscribe_callback(keys.sim_ack_key(stack.team), self._on_ack)
            # the companions' D̂ as the station streams it (a peer-mode hub does not forward the
            # companions' own observer topic to other peers)
            self.bus.subscribe_callback(api.stream_key(stack.team, api.Stream.DRONES), self._on_ob)

    def _on_truth(self, key: str, data: bytes) -> None:
        with contextlib.suppress(ValueError):
            t = decode_truth(data)
            at = round(t.t_sim * 1e9) if self.lockstep else t.stamp_ns
            self.truth.append((at, {r.drone: np.array(r.pos) for r in t.rows}))
            self.truth_d.append({r.drone: np.array(r.dforce_lp) for r in t.rows})
            self.frames.append(t)

    def _on_ob(self, key: str, data: bytes) -> None:
        if self.offset_ns is None:
            return
        ds = api.DroneStates.model_validate_json(data)
        at = round(ds.t * 1e9) + self.offset_ns
        for d in ds.drones:
            self.observer[d.id].append((at, np.array(d.d_hat)))

    def _on_ack(self, key: str, data: bytes) -> None:
        with contextlib.suppress(c.CodecError):
            _, a = c.decode(data, c.SimTime)
            assert isinstance(a, c.SimTime)
            if self.offset_ns is None:
                self.offset_ns = a.t_ns - a.mission_ns
                for drone, t_ns, p in self._pending:
                    self.setpoints[drone].append((t_ns + self.offset_ns, p))
                self._pending.clear()

    def _on_sp(self, key: str, data: bytes) -> None:
        with contextlib.suppress(c.CodecError, keys.BusKeyError):
            h, sp = c.decode(data, c.Setpoint)
            assert isinstance(sp, c.Setpoint)
            drone = keys.parse_drone_key(key).drone
            if not self.lockstep:
                self.setpoints[drone].append((h.stamp_ns, np.array(sp.pos)))
            elif self.offset_ns is None:
                self._pending.append((drone, round(sp.t * 1e9), np.array(sp.pos)))
            else:
                self.setpoints[drone].append((round(sp.t * 1e9) + self.offset_ns, np.array(sp.pos)))

    async def ready(self, timeout: float = 30.0) -> None:
        """Until the truth (and in lockstep the station's acks) arrive: subscribed before the
        flight starts, so that the tracking window is the whole flight."""
        end = asyncio.get_running_loop().time() + timeout
        while not self.truth or (self.lockstep and self.offset_ns is None):
            if asyncio.get_running_loop().time() > end:
                raise TimeoutError("the recorder heard no truth / station acks")
            await asyncio.sleep(0.05)

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()

    def tracking(self, skip: float = 2.0) -> dict[int, np.ndarray]:
        """drone → |true position − setpoint| over the setpoint stream, after ``skip`` s
        (the plan-rate ramp after control starts)."""
        out = {}
        tr_t = np.array([t for t, _ in self.truth], dtype=float)
        for i in IDS:
            sp = self.setpoints[i]
            sp_t = np.array([t for t, _ in sp], dtype=float)
            sp_p = np.array([p for _, p in sp])
            sel = (tr_t >= sp_t[0] + skip * 1e9) & (tr_t <= sp_t[-1])
            pos = np.array([rows[i] for (_, rows) in self.truth])[sel]
            ref = np.stack([np.interp(tr_t[sel], sp_t, sp_p[:, k]) for k in range(3)], axis=1)
            out[i] = np.linalg.norm(pos - ref, axis=1)
        return out

    def observer_error(self, settle: float = 5.0, before_end: float = 2.0) -> dict[int, np.ndarray]:
        """Lockstep: drone → |D̂ − D_lp| (N) from ``settle`` s after the first setpoint to
        ``before_end`` s before the last, D̂ as the station's drones stream shows it (10 Hz, from
        20 Hz telemetry: up to ~0.15 s old), D_lp the true disturbance low-passed at the
        observer's bandwidth. A frozen observer at −m g e3 would score the cable pull (~1 N
        here). The last seconds hold the payload's set-down, where the cable goes slack faster
        than a sample that old can show (0.3–0.5 N in the last two samples of a loaded run)."""
        out = {}
        tr_t = np.array([t for t, _ in self.truth], dtype=float)
        for i in IDS:
            sp_t = [t for t, _ in self.setpoints[i]]
            ob = self.observer[i]
            ob_t = np.array([t for t, _ in ob], dtype=float)
            sel = (ob_t >= sp_t[0] + settle * 1e9) & (ob_t <= sp_t[-1] - before_end * 1e9)
            d = np.array([row[i] for row in self.truth_d])
            ref = np.stack([np.interp(ob_t[sel], tr_t, d[:, k]) for k in range(3)], axis=1)
            out[i] = np.linalg.norm(np.array([f for _, f in ob])[sel] - ref, axis=1)
        return out

    def truth_pos(self, drone: int) -> np.ndarray:
        return self.truth[-1][1][drone]
