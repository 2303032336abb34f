"""A small fake ArduPilot flight controller over UDP for the companion's tests.

Point mass (0.8 kg) in the air at 1.8 m; the commanded attitude is applied at once; thrust is
``thrust_norm · f_max`` (GUID_OPTIONS bit 3). A constant external force ``f_ext`` (N, ENU) stands
in for the payload. Streams LOCAL_POSITION_NED, ATTITUDE, HIGHRES_IMU at ``rate`` Hz, HEARTBEAT at
1 Hz (GUIDED, armed), ACKs COMMAND_LONG, and records what it got.
"""

from __future__ import annotations

import select
import socket
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from groundstation.core.frames import (
    GRAVITY,
    enu_to_ned,
    euler_enu_to_ned,
    euler_ned_to_enu,
    euler_to_rot,
    quat_to_euler,
)


class FakeFC:
    def __init__(self, port: int, sysid: int = 1, f_ext=(0.0, 0.0, -0.98), rate: float = 400.0):
        self.port, self.sysid, self.rate = port, sysid, rate
        self.m, self.f_max = 0.8, 20.0
        self.f_ext = np.asarray(f_ext, dtype=float)
        self.pos = np.array([0.0, 0.0, 1.8])
        self.vel = np.zeros(3)
        self.euler = np.zeros(3)
        self.thrust = self.m * GRAVITY - self.f_ext[2]  # held hover before any target
        self.mode = 4
        self.got: dict[str, int] = {}
        self.commands: list[tuple[int, float, float]] = []
        self.peer = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> FakeFC:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.setblocking(False)
        self.rx_time = 0.0
        """monotonic time the datagram being handled was received (for latency measurements)."""
        self.mav = mavlink.MAVLink(None, self.sysid, 1)
        self.mav.robust_parsing = True
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    def _send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def _handle(self, m) -> None:
        t = m.get_type()
        self.got[t] = self.got.get(t, 0) + 1
        if t == "SET_ATTITUDE_TARGET":
            eta_ned = quat_to_euler(np.array(m.q))
            self.euler = euler_ned_to_enu(eta_ned)
            self.thrust = float(m.thrust) * self.f_max
        elif t == "COMMAND_LONG":
            self.commands.append((m.command, m.param1, m.param2))
            if m.command == mavlink.MAV_CMD_DO_SET_MODE:
                self.mode = int(m.param2)
            self._send(self.mav.command_ack_encode(m.command, 0))

    def _run(self) -> None:
        dt = 1.0 / self.rate
        next_t = time.monotonic()
        next_hb = 0.0
        last = time.monotonic()
        while not self._stop.is_set():
            # wait for a datagram or the next tick, whichever is first (streams on time)
            wait = next_t - time.monotonic()
            if wait > 0:
                select.select([self.sock], [], [], min(wait, 0.05))
            while True:
                try:
                    data, addr = self.sock.recvfrom(4096)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # ICMP from a peer that went away
                    break
                self.rx_time = time.monotonic()
                self.peer = addr
                for m in self.mav.parse_buffer(data) or []:
                    self._handle(m)
            now = time.monotonic()
            if now < next_t:
                continue
            next_t += dt
            h = now - last
            last = now
            R = euler_to_rot(self.euler)
            acc = (self.thrust * R[:, 2] + self.f_ext) / self.m - np.array([0, 0, GRAVITY])
            self.vel = self.vel + acc * h
            self.pos = self.pos + self.vel * h
            tb = int((now - self.t0) * 1000)
            p, v = enu_to_ned(self.pos), enu_to_ned(self.vel)
            e = euler_enu_to_ned(self.euler)
            self._send(self.mav.local_position_ned_encode(tb, *p, *v))
            self._send(self.mav.attitude_encode(tb, *e, 0.0, 0.0, 0.0))
            sf = R.T @ (acc + np.array([0, 0, GRAVITY]))
            self._send(
                self.mav.highres_imu_encode(
                    tb * 1000, sf[0], -sf[1], -sf[2], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
                )
            )
            if now >= next_hb:
                next_hb = now + 1.0
                self._send(
                    self.mav.heartbeat_encode(
                        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                        mavlink.MAV_MODE_FLAG_SAFETY_ARMED | 1, self.mode, 4,
                    )
                )  # fmt: skip
