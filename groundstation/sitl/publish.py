"""The SITL's bus side: mocap poses out on Zenoh for the station, and a test-only truth topic.

A thin adapter on :attr:`SitlSim.mocap_listeners`: every mocap frame the sensor model delivers
(noise, latency and dropouts already applied by :class:`~groundstation.core.physics.sensors.Mocap`)
becomes one :class:`~groundstation.bus.codec.Pose` per visible drone on
``gs/<team>/drone/<id>/pose`` (``<id>`` = the vehicle's MAVLink system id) and one per visible
payload on ``gs/<team>/payload/<k>/pose`` (attitude identity: the payload is a point mass). A body
the mocap lost in that frame is simply not published, as a real mocap system does. Each drone's
poses are numbered by their own :class:`~groundstation.bus.codec.Stamper` (src = the drone id for
drone poses, 0 for payloads) and stamped with the wall-clock (CLOCK_REALTIME) time the pose was
*measured*: the delivery time minus the sensor's latency, scaled by the run speed.

**Truth topic (test/debug only, not for flight).** With ``truth_hz > 0`` the adapter also publishes
the simulator's ground truth on ``gs/<team>/sim/truth`` (:data:`TRUTH_KEY`): per drone the true
position, velocity, the world's total force disturbance (eq. 11: everything but thrust, i.e.
−m g e3 + cable tension + drag/wind), the same low-passed at ``truth_lp`` rad/s (default the
paper's W3 = 8 rad/s, the observer's bandwidth), the applied thrust and the cable's tension; and
each payload's position and velocity. Nothing in the flight chain
subscribes to it; it exists so end-to-end tests can compare the companions' estimates with the
truth across process boundaries. Its encoding (:func:`encode_truth`) is private to this module and
outside the bus contract's versioning.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from groundstation.bus import codec as c
from groundstation.bus import keys
from groundstation.bus.session import BusConfig, open_session
from groundstation.sitl.model import MocapFrame
from groundstation.sitl.sim import SitlSim

TRUTH_MAGIC = b"GSTR"
TRUTH_VERSION = 2
_TRUTH_HEAD = struct.Struct("<4sBxxxIqdII")
_TRUTH_ROW = struct.Struct("<B3d3d3d3ddd")
_TRUTH_PAYLOAD = struct.Struct("<3d3d")


def truth_key(team: str) -> str:
    """``gs/<team>/sim/truth`` (test/debug only)."""
    keys.team_wildcard(team, keys.Kind.POSE)  # validates the team name
    return f"{keys.PREFIX}/{team}/sim/truth"


@dataclass(frozen=True)
class TruthRow:
    drone: int
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    dforce: tuple[float, float, float]
    """World's total force disturbance on the drone (N, ENU), eq. (11), at the last step."""
    dforce_lp: tuple[float, float, float]
    """The same through a first-order low-pass of bandwidth ``truth_lp`` rad/s, updated every
    control period: what an ideal observer of that bandwidth would estimate."""
    thrust: float
    tension: float = 0.0
    """The drone's cable tension, N (0 slack)."""


@dataclass(frozen=True)
class PayloadTruth:
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]


@dataclass(frozen=True)
class Truth:
    seq: int
    stamp_ns: int
    """Wall clock (CLOCK_REALTIME) when published."""
    t_sim: float
    rows: tuple[TruthRow, ...]
    payloads: tuple[PayloadTruth, ...] = ()


def encode_truth(
    seq: int,
    stamp_ns: int,
    t_sim: float,
    rows: Sequence[TruthRow],
    payloads: Sequence[PayloadTruth] = (),
) -> bytes:
    head = (TRUTH_MAGIC, TRUTH_VERSION, seq & 0xFFFFFFFF, stamp_ns, t_sim, len(rows), len(payloads))
    out = [_TRUTH_HEAD.pack(*head)]
    for r in rows:
        out.append(
            _TRUTH_ROW.pack(r.drone, *r.pos, *r.vel, *r.dforce, *r.dforce_lp, r.thrust, r.tension)
        )
    for p in payloads:
        out.append(_TRUTH_PAYLOAD.pack(*p.pos, *p.vel))
    return b"".join(out)


def decode_truth(data: bytes) -> Truth:
    if len(data) < _TRUTH_HEAD.size:
        raise ValueError("truth: truncated")
    magic, version, seq, stamp, t_sim, n, n_pay = _TRUTH_HEAD.unpack_from(data)
    if magic != TRUTH_MAGIC or version != TRUTH_VERSION:
        raise ValueError("truth: bad magic or version")
    size = _TRUTH_HEAD.size + n * _TRUTH_ROW.size + n_pay * _TRUTH_PAYLOAD.size
    if len(data) != size:
        raise ValueError("truth: bad size")
    rows = []
    for k in range(n):
        v = _TRUTH_ROW.unpack_from(data, _TRUTH_HEAD.size + k * _TRUTH_ROW.size)
        rows.append(TruthRow(v[0], v[1:4], v[4:7], v[7:10], v[10:13], v[13], v[14]))
    base = _TRUTH_HEAD.size + n * _TRUTH_ROW.size
    pays = []
    for k in range(n_pay):
        v = _TRUTH_PAYLOAD.unpack_from(data, base + k * _TRUTH_PAYLOAD.size)
        pays.append(PayloadTruth(v[0:3], v[3:6]))
    return Truth(seq, stamp, t_sim, tuple(rows), tuple(pays))


@dataclass
class PublishStats:
    frames: int = 0
    poses: int = 0
    payload_poses: int = 0
    hidden: int = 0
    """Drone samples not published because the mocap lost the body."""
    truth: int = 0
    errors: int = 0


class MocapPublisher:
    """Publishes a :class:`SitlSim`'s mocap frames (and optionally truth) on the bus.

    Opens its own Zenoh session from ``cfg``; publishing is a non-blocking ``put`` from whatever
    thread steps the simulation. Call :meth:`close` when done.
    """

    def __init__(
        self,
        sim: SitlSim,
        cfg: BusConfig,
        team: str = "team1",
        speed: float = 1.0,
        truth_hz: float = 0.0,
        truth_lp: float = 8.0,
        clock_ns=time.time_ns,
        poses: bool = True,
        lockstep: bool = False,
    ) -> None:
        """``poses=False``: truth only (the mocap reaches the station another way, e.g. NatNet,
        and the station relays the poses: two publishers on one key would fight).
        ``lockstep``: poses stamped with their measurement's simulated time and sent reliably
        (:mod:`groundstation.sitl.lockstep`: the SITL waits for them)."""
        self.sim = sim
        self.team = team
        self.speed = float(speed)
        self.ids = [fc.sysid for fc in sim.fcs]
        self.lockstep = lockstep
        self._clock = (lambda: round(sim.t * 1e9)) if lockstep else clock_ns
        self.session = open_session(cfg)
        self._pose_pub = [self._declare(keys.pose_key(team, i)) for i in self.ids]
        self._pose_st = [c.Stamper(i, clock_ns) for i in self.ids]
        self._pay_pub: list = []
        self._pay_st: list[c.Stamper] = []
        self.truth_period = 1.0 / truth_hz if truth_hz > 0 else None
        self._truth_pub = (
            self.session.declare_publisher(truth_key(team), express=True)
            if self.truth_period
            else None
        )
        self._truth_seq = 0
        self._next_truth = 0.0
        self.truth_lp = float(truth_lp)
        self._d_lp: np.ndarray | None = None
        self.stats = PublishStats()
        if poses:
            sim.mocap_listeners.append(self.on_mocap)
        if self._truth_pub is not None:
            sim.step_listeners.append(self.on_step)

    def _declare(self, key: str):
        if not self.lockstep:
            return self.session.declare_publisher(key, express=True)
        import zenoh

        return self.session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
            express=True,
        )

    def _payload_pub(self, k: int):
        while len(self._pay_pub) <= k:
            j = len(self._pay_pub) + 1
            self._pay_pub.append(self._declare(keys.payload_pose_key(self.team, j)))
            self._pay_st.append(c.Stamper(0, self._clock))
        return self._pay_pub[k], self._pay_st[k]

    def on_mocap(self, frame: MocapFrame) -> None:
        try:
            self._publish_frame(frame)
        except Exception:  # the simulation must never stop for the bus
            self.stats.errors += 1

    def _dforce(self) -> np.ndarray:
        world = getattr(self.sim.model, "world", None)
        if world is None:
            return np.full((self.sim.n, 3), np.nan)
        return np.asarray(world.true_force_disturbance())

    def on_step(self) -> None:
        """Every control period: low-pass the true disturbance, publish truth at ``truth_hz``."""
        try:
            d = self._dforce()
            if self._d_lp is None:
                self._d_lp = d.copy()
            else:
                a = 1.0 - math.exp(-self.truth_lp * self.sim.period)
                self._d_lp += a * (d - self._d_lp)
            if self.sim.t + 1e-9 >= self._next_truth:
                self._next_truth = max(self._next_truth + self.truth_period, self.sim.t)
                self.publish_truth()
        except Exception:
            self.stats.errors += 1

    def _publish_frame(self, frame: MocapFrame) -> None:
        st = self.stats
        st.frames += 1
        if self.lockstep:  # simulated time: the measurement's own
            stamp = round(frame.t * 1e9)
        else:
            age = max(self.sim.t - frame.t, 0.0) / self.speed
            stamp = self._clock() - int(age * 1e9)
        pos, quat, valid = frame.pos, frame.quat, frame.valid
        for i in range(len(self.ids)):
            if not valid[i]:
                st.hidden += 1
                continue
            p = pos[i]
            q = quat[i]
            nq = math.sqrt(float(q @ q))
            if not (np.isfinite(p).all() and math.isfinite(nq) and nq > 0.5):
                st.hidden += 1
                continue
            body = c.Pose(
                (float(p[0]), float(p[1]), float(p[2])),
                (float(q[0] / nq), float(q[1] / nq), float(q[2] / nq), float(q[3] / nq)),
            )
            s = self._pose_st[i]
            data = c.encode(body, src=s.src, seq=s.seq, stamp_ns=stamp)
            s.seq = (s.seq + 1) & 0xFFFFFFFF
            self._pose_pub[i].put(data)
            st.poses += 1
        if frame.payload_pos is not None:
            for k, pp in enumerate(np.asarray(frame.payload_pos, dtype=float).reshape(-1, 3)):
                if not np.isfinite(pp).all():
                    continue
                pub, s = self._payload_pub(k)
                data = c.encode(
                    c.Pose((float(pp[0]), float(pp[1]), float(pp[2]))),
                    src=0,
                    seq=s.seq,
                    stamp_ns=stamp,
                )
                s.seq = (s.seq + 1) & 0xFFFFFFFF
                pub.put(data)
                st.payload_poses += 1

    def truth_rows(self) -> list[TruthRow]:
        model = self.sim.model
        pos = model.pos()
        world = getattr(model, "world", None)
        if world is not None:
            vel = np.asarray(world.drone_vel)
        else:
            vel = np.asarray(model.vel()) if hasattr(model, "vel") else np.zeros_like(pos)
        dforce = self._dforce()
        d_lp = dforce if self._d_lp is None else self._d_lp
        thrust = np.asarray(self.sim.thrust)
        tension = np.asarray(world.tension) if world is not None else np.zeros(len(self.ids))
        return [
            TruthRow(
                i,
                tuple(map(float, pos[r])),
                tuple(map(float, vel[r])),
                tuple(map(float, dforce[r])),
                tuple(map(float, d_lp[r])),
                float(thrust[r]),
                float(tension[r]),
            )  # type: ignore[arg-type]
            for r, i in enumerate(self.ids)
        ]

    def payload_rows(self) -> list[PayloadTruth]:
        world = getattr(self.sim.model, "world", None)
        if world is None:
            return []
        pos, vel = np.asarray(world.payload_pos), np.asarray(world.payload_vel)
        return [
            PayloadTruth(tuple(map(float, p)), tuple(map(float, v)))  # type: ignore[arg-type]
            for p, v in zip(pos.reshape(-1, 3), vel.reshape(-1, 3), strict=True)
        ]

    def publish_truth(self) -> None:
        assert self._truth_pub is not None
        data = encode_truth(
            self._truth_seq, self._clock(), self.sim.t, self.truth_rows(), self.payload_rows()
        )
        self._truth_seq += 1
        self._truth_pub.put(data)
        self.stats.truth += 1

    def close(self) -> None:
        if self.on_mocap in self.sim.mocap_listeners:
            self.sim.mocap_listeners.remove(self.on_mocap)
        if self.on_step in self.sim.step_listeners:
            self.sim.step_listeners.remove(self.on_step)
        for p in [*self._pose_pub, *self._pay_pub]:
            p.undeclare()
        if self._truth_pub is not None:
            self._truth_pub.undeclare()
        self.session.close()
