"""The SITL's mocap as an OptiTrack NatNet stream (``groundstation sitl --mocap natnet[:PORT]``).

A listener on :attr:`SitlSim.mocap_listeners`, like :mod:`groundstation.sitl.publish` for the bus:
every mocap frame the sensor model delivers (noise, latency and dropouts already applied) becomes
one NAT_FRAMEOFDATA packet (:func:`groundstation.mocap.natnet.encode_frame`, bitstream 4.1 by
default) sent by UDP to ``host:port`` (default 127.0.0.1:1511), so at the mission's mocap rate.

- Rigid body ids are the vehicles' MAVLink system ids; payload k (1, 2, ...) is rigid body
  ``100 + k``. A body the mocap lost in that frame is still sent, with the tracking-valid bit
  cleared and a zero pose, as Motive does; a payload that is not seen likewise.
- Axes: Motive's default Y-up (``axis="yup"``: x_m = x, y_m = z, z_m = -y of ENU, see
  :mod:`groundstation.mocap.ingest`) or ``"zup"`` (ENU as is).
- Times: the frame number counts frames from 0; the timestamp is the simulated time the frame was
  *measured* (s); the hi-res stamps are ticks of a :data:`CLOCK_HZ` clock: mid-exposure and
  data-received at the measurement, transmit at the simulated delivery time, so
  (transmit - mid-exposure) / CLOCK_HZ is the sensor's latency.
- Command port (optional, ``command_port``; the command line uses PORT - 1 like Motive's
  1510/1511): NAT_CONNECT → NAT_SERVERINFO (NatNet version, clock, data port), NAT_REQUEST_MODELDEF
  → NAT_MODELDEF with the rigid bodies "drone<sysid>" and "payload<k>", NAT_KEEPALIVE ignored,
  anything else → NAT_UNRECOGNIZED_REQUEST. It is polled (non-blocking) once per mocap frame,
  from the thread that steps the simulation: no thread of its own. The data always goes to
  ``host:port``, whoever connects (no unicast subscription, no multicast).
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass

import numpy as np

from groundstation.mocap import natnet
from groundstation.mocap.ingest import (
    PAYLOAD_ID_BASE,
    Axis,
    check_axis,
    pos_from_enu,
    quat_from_enu,
)
from groundstation.sitl.model import MocapFrame
from groundstation.sitl.sim import SitlSim

DEFAULT_PORT = 1511
CLOCK_HZ = 10_000_000
"""Ticks per second of the hi-res stamps (as a Windows performance counter)."""
APP_NAME = "groundstation-sitl"
APP_VERSION = (0, 1, 0, 0)


def parse_mocap_spec(spec: str) -> int:
    """``natnet`` or ``natnet:PORT`` → the data port; ``ValueError`` naming the problem."""
    kind, _, port = spec.partition(":")
    if kind != "natnet":
        raise ValueError(f"--mocap: unknown stream {kind!r} (expected natnet or natnet:PORT)")
    if not port:
        return DEFAULT_PORT
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--mocap natnet:PORT: PORT must be 1..65535, got {port!r}")
    return int(port)


@dataclass
class StreamStats:
    frames: int = 0
    bodies: int = 0
    hidden: int = 0
    """Bodies sent with the tracking-valid bit cleared."""
    send_errors: int = 0
    commands: int = 0
    bad_commands: int = 0
    errors: int = 0


class NatNetStreamer:
    """Streams a :class:`SitlSim`'s mocap frames as NatNet; :meth:`close` when done."""

    def __init__(
        self,
        sim: SitlSim,
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        *,
        axis: Axis = "yup",
        version: tuple[int, int] = (4, 1),
        command_port: int | None = None,
        command_host: str = "127.0.0.1",
    ) -> None:
        self.sim = sim
        self.dest = (host, int(port))
        self.axis = check_axis(axis)
        self.version = natnet.check_version(version)
        self.ids = [fc.sysid for fc in sim.fcs]
        self.stats = StreamStats()
        self._frame = 0
        self._payloads = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.cmd: socket.socket | None = None
        if command_port is not None:
            cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                cmd.bind((command_host, int(command_port)))
            except OSError as exc:
                cmd.close()
                self.sock.close()
                raise OSError(
                    exc.errno,
                    f"NatNet command port {command_host}:{command_port}: {exc.strerror}",
                ) from exc
            cmd.setblocking(False)
            self.cmd = cmd
        sim.mocap_listeners.append(self.on_mocap)

    @property
    def command_address(self) -> tuple[str, int] | None:
        return None if self.cmd is None else self.cmd.getsockname()[:2]

    def names(self) -> dict[int, str]:
        """Rigid body id → name, as the model definitions say."""
        out = {i: f"drone{i}" for i in self.ids}
        out.update({PAYLOAD_ID_BASE + k: f"payload{k}" for k in range(1, self._payloads + 1)})
        return out

    def on_mocap(self, frame: MocapFrame) -> None:
        try:
            self.sock.sendto(self.encode(frame), self.dest)
        except OSError:  # nobody listening (ICMP refused), buffer full: a lost frame
            self.stats.send_errors += 1
        except Exception:  # the simulation must never stop for the stream
            self.stats.errors += 1
        if self.cmd is not None:
            try:
                self.serve_commands()
            except Exception:
                self.stats.errors += 1

    def _body(
        self, body_id: int, p: np.ndarray, q: np.ndarray | None, valid: bool
    ) -> natnet.RigidBody:
        pos = (float(p[0]), float(p[1]), float(p[2]))
        quat = (
            (1.0, 0.0, 0.0, 0.0)
            if q is None
            else (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        )
        nq = math.sqrt(sum(v * v for v in quat))
        if not (valid and math.isfinite(sum(pos)) and math.isfinite(nq) and nq > 0.5):
            self.stats.hidden += 1
            return natnet.RigidBody(body_id, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0)
        quat = (quat[0] / nq, quat[1] / nq, quat[2] / nq, quat[3] / nq)
        return natnet.RigidBody(
            body_id, pos_from_enu(self.axis, pos), quat_from_enu(self.axis, quat), 0.0,
            natnet.TRACKING_VALID,
        )  # fmt: skip

    def encode(self, frame: MocapFrame) -> bytes:
        """The NAT_FRAMEOFDATA packet for one mocap frame (advances the frame number)."""
        bodies = [
            self._body(i, frame.pos[r], frame.quat[r], bool(frame.valid[r]))
            for r, i in enumerate(self.ids)
        ]
        if frame.payload_pos is not None:
            pp = np.asarray(frame.payload_pos, dtype=float).reshape(-1, 3)
            self._payloads = max(self._payloads, len(pp))
            for k, p in enumerate(pp, start=1):
                bodies.append(self._body(PAYLOAD_ID_BASE + k, p, None, True))
        measured = round(frame.t * CLOCK_HZ)
        delivered = max(round(self.sim.t * CLOCK_HZ), measured)
        msg = natnet.FrameOfData(
            frame=self._frame,
            rigid_bodies=tuple(bodies),
            timestamp=float(frame.t),
            stamp_mid_exposure=measured,
            stamp_data_received=measured,
            stamp_transmit=delivered,
        )
        self._frame += 1
        self.stats.frames += 1
        self.stats.bodies += len(bodies)
        return natnet.encode_frame(msg, self.version)

    def serve_commands(self) -> None:
        """Answer every request waiting on the command port."""
        assert self.cmd is not None
        while True:
            try:
                data, addr = self.cmd.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from an earlier reply
                continue
            self.stats.commands += 1
            try:
                msg = natnet.parse_packet(data, self.version)
            except natnet.NatNetError:
                self.stats.bad_commands += 1
                continue
            reply = self._reply(msg)
            if reply:
                try:
                    self.cmd.sendto(reply, addr)
                except OSError:
                    self.stats.send_errors += 1

    def _reply(self, msg: natnet.Message) -> bytes | None:
        if not isinstance(msg, natnet.OtherMessage):
            return natnet.encode_message(natnet.NAT_UNRECOGNIZED_REQUEST)
        if msg.message_id == natnet.NAT_CONNECT:
            return natnet.encode_server_info(
                APP_NAME, APP_VERSION, (*self.version, 0, 0), CLOCK_HZ, self.dest[1]
            )
        if msg.message_id == natnet.NAT_REQUEST_MODELDEF:
            return natnet.encode_modeldef(self.names(), self.version)
        if msg.message_id == natnet.NAT_KEEPALIVE:
            return None
        return natnet.encode_message(natnet.NAT_UNRECOGNIZED_REQUEST)

    def close(self) -> None:
        if self.on_mocap in self.sim.mocap_listeners:
            self.sim.mocap_listeners.remove(self.on_mocap)
        self.sock.close()
        if self.cmd is not None:
            self.cmd.close()
