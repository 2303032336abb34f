"""Mocap ingest: one sample type for every mocap system, axis conversion, and the sources.

Every source turns what it receives into :class:`BodySample` lists (ENU z-up, metres, quaternion
(w, x, y, z) body → ENU) and hands each list to the ``on_samples`` callback given to
:meth:`MocapSource.start`, on the asyncio loop that called ``start``. Sources never raise for
bad input: they count it in ``stats`` by reason and go on.

- :class:`NatNetSource`: OptiTrack Motive's NatNet data stream over UDP, unicast or multicast,
  optionally asking the server's command port for the NatNet version and the rigid bodies'
  names (NAT_CONNECT → NAT_SERVERINFO, NAT_REQUEST_MODELDEF → NAT_MODELDEF). Each time the
  socket is readable it is drained, and only the newest frame of data waiting is parsed and
  delivered: a receiver that fell behind (a starved CPU) relays the present, not a queue of
  the past, oldest first. The frames passed over are counted (``stats.stale_skipped``); the
  body health then sees them as dropouts and a lower rate, which is what the companions get.
- :class:`BusPoseSource`: the poses already on the bus (``gs/<team>/drone/<id>/pose`` and
  ``gs/<team>/payload/<k>/pose``, e.g. from the SITL), as samples.

**Axes.** ``"zup"`` is the identity (Qualisys; Motive streaming with Up Axis = Z). ``"yup"`` is
Motive's default, right-handed with Y up; the ground station's ENU frame is reached by the proper
rotation R = Rx(+90°) (det +1)::

    x_enu = x_m,   y_enu = -z_m,   z_enu = y_m
    q_enu = (qw, qx, -qz, qy)        from Motive's (qx, qy, qz, qw)

The quaternion is the similarity transform q_R ⊗ q_m ⊗ q_R⁻¹: the body axes are mapped like the
world axes, so a body defined in Motive while level with its forward along Motive +X (FLU: left
along -Z, up along +Y) is identity in ENU, and a rotation by θ about Motive's up axis is a yaw of
θ about ENU z. :func:`pos_from_enu`/:func:`quat_from_enu` are the inverse (the SITL uses them).

**Plugging in Qualisys later** (qtm-rt, asyncio): a ``QualisysSource`` with the same ``start``/
``close``/``stats``: ``conn = await qtm_rt.connect(host)``; body names from
``await conn.get_parameters(parameters=["6d"])`` (XML, in body order: index + 1 as ``body_id``);
``await conn.stream_frames(components=["6d"], on_packet=cb)`` where ``cb`` takes
``packet.get_6d()`` → per body a position (mm: divide by 1000) and a 3x3 rotation matrix (to a
quaternion), NaN when the body is not tracked (``valid=False``); ``frame`` =
``packet.framenumber``, ``t_mocap`` = ``packet.timestamp`` µs · 1e-6, axis ``"zup"``; then
``on_samples`` as here. ``close`` calls ``conn.disconnect()``.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import math
import socket
import struct
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, Protocol

from groundstation.bus.udp import roomy_receive_buffer
from groundstation.mocap import natnet

if TYPE_CHECKING:
    from groundstation.bus.session import AsyncBus, BusConfig

Axis = Literal["zup", "yup"]
AXES: tuple[str, ...] = ("zup", "yup")
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
OnSamples = Callable[[list["BodySample"]], None]

PAYLOAD_ID_BASE = 100
"""Payload k (1, 2, ...) is body ``PAYLOAD_ID_BASE + k`` (the SITL's NatNet ids use the same)."""


@dataclass(frozen=True, slots=True)
class BodySample:
    """One body's pose from the mocap, in the ground station's frame."""

    body_id: int
    name: str | None
    pos: tuple[float, float, float]
    """ENU z-up, m."""
    quat: tuple[float, float, float, float]
    """(w, x, y, z), body → ENU."""
    valid: bool
    mean_error: float
    """Mean marker error, m (-1 when the source does not say)."""
    frame: int
    t_mocap: float
    """s, the mocap system's own timestamp."""
    t_rx: float
    """s, receive time on the source's injected clock."""
    latency: float = -1.0
    """s from the measurement (camera mid-exposure) to the transmission, as the mocap system
    reports it (NatNet's hi-res stamps and the server's clock frequency); −1 unknown."""


@dataclass
class SourceStats:
    packets: int = 0
    frames: int = 0
    samples: int = 0
    malformed: dict[str, int] = field(default_factory=dict)
    """Rejected input by reason (NatNet reasons, bus codec errors, ...)."""
    ignored: int = 0
    """Well-formed messages that carry no poses (keep-alives, responses...)."""
    invalid: int = 0
    """Samples sent with valid=False (not tracked, or a non-finite/degenerate pose)."""
    callback_errors: int = 0
    socket_errors: int = 0
    stale_skipped: int = 0
    """Frames of data read behind a newer one in the same drain of the socket, not parsed."""
    drains: int = 0
    """Times the socket was read until empty (one per readiness)."""
    last_frame: int | None = None

    def bad(self, reason: str) -> None:
        self.malformed[reason] = self.malformed.get(reason, 0) + 1


class MocapSource(Protocol):
    """What the station consumes. ``start`` returns once receiving (it does not block)."""

    stats: SourceStats

    async def start(self, on_samples: OnSamples) -> None: ...

    def close(self) -> None: ...


# --- axes ----------------------------------------------------------------------------------------


def check_axis(axis: str) -> Axis:
    if axis not in AXES:
        raise ValueError(f"mocap axis must be one of {', '.join(AXES)}, got {axis!r}")
    return axis  # type: ignore[return-value]


def pos_to_enu(axis: Axis, p: Vec3) -> Vec3:
    """A position in the mocap's axes → ENU."""
    if axis == "yup":
        return (p[0], -p[2], p[1])
    return (p[0], p[1], p[2])


def quat_to_enu(axis: Axis, q_xyzw: Quat) -> Quat:
    """A NatNet-ordered quaternion (x, y, z, w) in the mocap's axes → (w, x, y, z) body → ENU."""
    x, y, z, w = q_xyzw
    if axis == "yup":
        return (w, x, -z, y)
    return (w, x, y, z)


def pos_from_enu(axis: Axis, p: Vec3) -> Vec3:
    """Inverse of :func:`pos_to_enu`."""
    if axis == "yup":
        return (p[0], p[2], -p[1])
    return (p[0], p[1], p[2])


def quat_from_enu(axis: Axis, q_wxyz: Quat) -> Quat:
    """Inverse of :func:`quat_to_enu`: (w, x, y, z) → NatNet's (x, y, z, w) in the mocap's axes."""
    w, x, y, z = q_wxyz
    if axis == "yup":
        return (x, z, -y, w)
    return (x, y, z, w)


def _normalised(q: Quat) -> Quat | None:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (math.isfinite(n) and n > 0.5):
        return None
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


# --- NatNet --------------------------------------------------------------------------------------

_IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
_ZERO: Vec3 = (0.0, 0.0, 0.0)
CLIENT_NAME = "groundstation"


def connect_request(version: tuple[int, int] = (4, 1)) -> bytes:
    """NAT_CONNECT as NatNet clients send it: client name, client version, NatNet version."""
    payload = struct.pack("<256s4B4B", CLIENT_NAME.encode(), 0, 1, 0, 0, *version, 0, 0)
    return natnet.encode_message(natnet.NAT_CONNECT, payload)


def _is_frame(data: bytes) -> bool:
    """The datagram's NatNet message id is NAT_FRAMEOFDATA (its first two bytes)."""
    return len(data) >= 2 and data[0] == natnet.NAT_FRAMEOFDATA and data[1] == 0


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, src: NatNetSource) -> None:
        self.src = src

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.src._received(data)

    def error_received(self, exc: Exception) -> None:
        self.src.stats.socket_errors += 1


class NatNetSource:
    """Receives a NatNet data stream; see the module docstring for axes and the command port.

    ``host``/``port``: where to receive (unicast: the address Motive sends to). ``multicast``: a
    group to join (Motive's default ``239.255.42.99``) on the interface whose address is
    ``interface``. ``version``: the bitstream version until a NAT_SERVERINFO says otherwise.
    ``server``: the NatNet command port (Motive: 1510) to ask for the version and the model
    definitions at start (and again when a frame says the tracked models changed); None to use
    ``version`` and ``names`` as given. ``clock`` stamps ``t_rx``.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 1511,
        *,
        multicast: str | None = None,
        interface: str = "127.0.0.1",
        version: tuple[int, int] = (4, 1),
        axis: Axis = "yup",
        names: Mapping[int, str] | None = None,
        server: tuple[str, int] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if multicast is not None and not ipaddress.ip_address(multicast).is_multicast:
            raise ValueError(f"NatNetSource: {multicast!r} is not a multicast group address")
        self.host, self.port = host, int(port)
        self.multicast, self.interface = multicast, interface
        self.version = natnet.check_version(version)
        self.axis = check_axis(axis)
        self.names: dict[int, str] = dict(names or {})
        self.server = server
        self.server_info: natnet.ServerInfo | None = None
        self.clock = clock
        self.stats = SourceStats()
        self._on_samples: OnSamples | None = None
        self._sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._transport: asyncio.DatagramTransport | None = None
        """The data socket's transport where the loop cannot watch a socket (Windows'
        proactor): one datagram at a time, no draining."""
        self._cmd: asyncio.DatagramTransport | None = None
        self._last_request = -math.inf

    MAX_DRAIN = 4096
    """Datagrams read at most per readiness (the loop gets its turn under a flood)."""
    BUFSIZE = 65536

    @property
    def address(self) -> tuple[str, int]:
        """The bound data address (the real port when ``port`` was 0)."""
        if self._sock is not None:
            return self._sock.getsockname()[:2]
        if self._transport is None:
            return self.host, self.port
        return self._transport.get_extra_info("sockname")[:2]

    def _data_socket(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        roomy_receive_buffer(sock)
        try:
            if self.multicast is None:
                sock.bind((self.host, self.port))
            else:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                # Linux/macOS: bind the group to receive only it; Windows binds the interface
                where = self.multicast if sys.platform != "win32" else self.interface
                sock.bind((where, self.port))
                mreq = socket.inet_aton(self.multicast) + socket.inet_aton(self.interface)
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            where = self.multicast or self.host
            raise OSError(
                exc.errno, f"NatNetSource: cannot receive on {where}:{self.port}: {exc.strerror}"
            ) from exc
        return sock

    async def start(self, on_samples: OnSamples) -> None:
        loop = asyncio.get_running_loop()
        self._on_samples = on_samples
        sock = self._data_socket()
        try:
            loop.add_reader(sock.fileno(), self._readable)
            self._sock, self._loop = sock, loop
        except NotImplementedError:
            transport, _ = await loop.create_datagram_endpoint(lambda: _Datagrams(self), sock=sock)
            self._transport = transport  # type: ignore[assignment]
        if self.server is not None:
            await self.connect(self.server)

    def _readable(self) -> None:
        """The data socket is readable: read every datagram waiting; deliver the newest frame
        of data (an older one only if the newer ones do not parse), count the others as
        ``stale_skipped``; other messages (model definitions, server info) are taken in."""
        sock, st = self._sock, self.stats
        if sock is None:
            return
        st.drains += 1
        frames: list[bytes] = []
        for _ in range(self.MAX_DRAIN):
            try:
                data = sock.recv(self.BUFSIZE)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                st.socket_errors += 1
                break
            if _is_frame(data):
                frames.append(data)
            else:
                self._received(data)
        samples: list[BodySample] = []
        while frames:  # newest first; an older one only when the newer did not parse
            parsed = st.frames
            samples = self.feed(frames.pop())
            if st.frames > parsed:
                break
        st.stale_skipped += len(frames)
        st.packets += len(frames)
        if samples and self._on_samples is not None:
            self._deliver(samples)

    def _deliver(self, samples: list[BodySample]) -> None:
        try:
            self._on_samples(samples)  # type: ignore[misc]
        except Exception:  # a consumer's bug must not stop the receiver
            self.stats.callback_errors += 1

    async def connect(self, server: tuple[str, int]) -> None:
        """Open the command channel to ``server`` and send NAT_CONNECT and NAT_REQUEST_MODELDEF;
        the replies (version, names) are taken in as they arrive."""
        if self._cmd is not None:
            self._cmd.close()
        self.server = server
        cmd, _ = await asyncio.get_running_loop().create_datagram_endpoint(
            lambda: _Datagrams(self), remote_addr=server
        )
        self._cmd = cmd  # type: ignore[assignment]
        cmd.sendto(connect_request(self.version))
        self.request_models()

    def request_models(self) -> None:
        """Ask the command port for the model definitions (names); no-op without one."""
        if self._cmd is not None:
            self._last_request = self.clock()
            self._cmd.sendto(natnet.encode_message(natnet.NAT_REQUEST_MODELDEF))

    def close(self) -> None:
        if self._sock is not None:
            if self._loop is not None and not self._loop.is_closed():
                self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
            self._sock = self._loop = None
        for t in (self._transport, self._cmd):
            if t is not None:
                t.close()
        self._transport = self._cmd = None

    def _received(self, data: bytes) -> None:
        samples = self.feed(data)
        if samples and self._on_samples is not None:
            self._deliver(samples)

    def set_model_def(self, md: natnet.ModelDef) -> None:
        """Take the rigid bodies' names from a model definition."""
        self.names = md.rigid_body_ids()

    def feed(self, data: bytes, t_rx: float | None = None) -> list[BodySample]:
        """One datagram → its samples (empty for non-frame or malformed packets, counted)."""
        st = self.stats
        st.packets += 1
        now = self.clock() if t_rx is None else t_rx
        try:
            msg = natnet.parse_packet(data, self.version)
        except natnet.NatNetError as exc:
            st.bad(exc.reason)
            return []
        if isinstance(msg, natnet.FrameOfData):
            return self._samples(msg, now)
        if isinstance(msg, natnet.ModelDef):
            self.set_model_def(msg)
        elif isinstance(msg, natnet.ServerInfo):
            try:
                self.version = natnet.check_version(msg.version)
                self.server_info = msg
            except natnet.NatNetError as exc:
                st.bad(exc.reason)
        else:
            st.ignored += 1
        return []

    def _samples(self, frame: natnet.FrameOfData, now: float) -> list[BodySample]:
        st = self.stats
        st.frames += 1
        st.last_frame = frame.frame
        if frame.tracked_models_changed and now - self._last_request > 1.0:
            self.request_models()
        axis, names, out = self.axis, self.names, []
        info = self.server_info
        lat = -1.0
        if info is not None and info.clock_frequency > 0 and frame.stamp_mid_exposure > 0:
            ticks = frame.stamp_transmit - frame.stamp_mid_exposure
            if 0 <= ticks < info.clock_frequency:  # under a second: a plausible latency
                lat = ticks / info.clock_frequency
        for rb in frame.rigid_bodies:
            pos = pos_to_enu(axis, rb.pos)
            q = _normalised(quat_to_enu(axis, rb.quat))
            valid = rb.tracking_valid
            if q is None or not math.isfinite(pos[0] + pos[1] + pos[2]):
                q, pos, valid = _IDENTITY, _ZERO, False
            if not valid:
                st.invalid += 1
            fn, ts, err = frame.frame, frame.timestamp, rb.mean_error
            out.append(BodySample(rb.id, names.get(rb.id), pos, q, valid, err, fn, ts, now, lat))
        st.samples += len(out)
        return out


# --- the bus -------------------------------------------------------------------------------------


class BusPoseSource:
    """Bus poses → samples: drones as ``body_id`` = drone id (name ``drone<id>``), payload k as
    ``PAYLOAD_ID_BASE + k`` (``payload<k>``); ``frame`` = the message's sequence number,
    ``t_mocap`` = its header stamp (s, CLOCK_REALTIME as the SITL stamps it), ``t_rx`` =
    ``clock()`` (default ``time.time``: the same clock, so ``t_rx - t_mocap`` is the latency).

    Give it the station's :class:`~groundstation.bus.session.AsyncBus` (``bus``) or a config to
    open its own (``cfg``). Everything on the bus is tracked, so samples are valid; mean error
    is unknown (-1).
    """

    def __init__(
        self,
        bus: AsyncBus | None = None,
        *,
        cfg: BusConfig | None = None,
        team: str = "team1",
        payloads: bool = True,
        clock: Callable[[], float] = time.time,
    ) -> None:
        from groundstation.bus import keys

        if (bus is None) == (cfg is None):
            raise ValueError("BusPoseSource: give exactly one of bus= (AsyncBus) or cfg=")
        self.bus, self.cfg = bus, cfg
        self.team = team
        self._key_exprs = [keys.team_wildcard(team, keys.Kind.POSE)]
        if payloads:
            self._key_exprs.append(f"{keys.PREFIX}/{team}/payload/*/pose")
        self.clock = clock
        self.stats = SourceStats()
        self._own_bus = False
        self._subs: list[object] = []
        self._on_samples: OnSamples | None = None

    async def start(self, on_samples: OnSamples) -> None:
        from groundstation.bus.session import AsyncBus

        self._on_samples = on_samples
        if self.bus is None:
            self.bus = AsyncBus.open(self.cfg)
            self._own_bus = True
        loop = asyncio.get_running_loop()

        def hop(sample) -> None:  # on a zenoh thread
            with contextlib.suppress(RuntimeError):  # loop closed while zenoh still delivers
                loop.call_soon_threadsafe(
                    self._received, str(sample.key_expr), sample.payload.to_bytes()
                )

        for expr in self._key_exprs:
            self._subs.append(self.bus.session.declare_subscriber(expr, hop))

    def _received(self, key: str, payload: bytes) -> None:
        sample = self.feed(key, payload)
        if sample is not None and self._on_samples is not None:
            try:
                self._on_samples([sample])
            except Exception:  # a consumer's bug must not stop the receiver
                self.stats.callback_errors += 1

    def feed(self, key: str, payload: bytes, t_rx: float | None = None) -> BodySample | None:
        """One bus sample → a :class:`BodySample`, or None (counted in ``stats.malformed``)."""
        from groundstation.bus import codec, keys

        st = self.stats
        st.packets += 1
        now = self.clock() if t_rx is None else t_rx
        parts = key.split("/")
        try:
            if len(parts) == 5 and parts[2] == "payload" and parts[4] == "pose":
                if not parts[3].isdigit() or parts[3] != str(int(parts[3])):
                    raise keys.BusKeyError(f"bad payload id in {key!r}")
                k = int(parts[3])
                body_id, name, src = PAYLOAD_ID_BASE + k, f"payload{k}", 0
            else:
                dk = keys.parse_drone_key(key)
                if dk.kind is not keys.Kind.POSE:
                    raise keys.BusKeyError(f"not a pose key: {key!r}")
                body_id, name, src = dk.drone, f"drone{dk.drone}", dk.drone
            h, pose = codec.decode(payload, expect=codec.Pose)
        except keys.BusKeyError:
            st.bad("bad_key")
            return None
        except codec.CodecError as exc:
            st.bad(type(exc).__name__)
            return None
        if h.src != src:
            st.bad("wrong_source")
            return None
        st.samples += 1
        st.last_frame = h.seq
        return BodySample(
            body_id, name, pose.pos, pose.quat, True, -1.0, h.seq, h.stamp_ns * 1e-9, now
        )

    def close(self) -> None:
        for s in self._subs:
            with contextlib.suppress(Exception):  # already undeclared with its session
                s.undeclare()  # type: ignore[attr-defined]
        self._subs.clear()
        if self._own_bus and self.bus is not None:
            self.bus.close()
            self.bus = None
            self._own_bus = False


class RelayFrameSource:
    """The mocap relay's frames (``gs/<team>/mocap/frame``, codec ``PoseFrame``) → samples: one
    message a mocap frame with every body the relay accepted (drone i is body i, payload k body
    ``PAYLOAD_ID_BASE + k``), ``t_mocap`` its header stamp (s), ``t_rx`` = ``clock()``. On the
    asyncio loop that called :meth:`start`, as the other sources."""

    def __init__(self, bus: AsyncBus, team: str = "team1", clock: Callable[[], float] = time.time):
        from groundstation.bus import keys

        self.bus = bus
        self.key = keys.mocap_frame_key(team)
        self.clock = clock
        self.stats = SourceStats()
        self._sub: object | None = None
        self._on_samples: OnSamples | None = None

    async def start(self, on_samples: OnSamples) -> None:
        self._on_samples = on_samples
        loop = asyncio.get_running_loop()

        def hop(sample) -> None:  # on a zenoh thread
            with contextlib.suppress(RuntimeError):  # loop closed while zenoh still delivers
                loop.call_soon_threadsafe(self._received, sample.payload.to_bytes())

        self._sub = self.bus.session.declare_subscriber(self.key, hop)

    def _received(self, payload: bytes) -> None:
        samples = self.feed(payload)
        if samples and self._on_samples is not None:
            try:
                self._on_samples(samples)
            except Exception:  # a consumer's bug must not stop the receiver
                self.stats.callback_errors += 1

    def feed(self, payload: bytes, t_rx: float | None = None) -> list[BodySample]:
        """One frame message → its samples ([] when malformed, counted by codec error)."""
        from groundstation.bus import codec

        st = self.stats
        st.packets += 1
        now = self.clock() if t_rx is None else t_rx
        try:
            h, fr = codec.decode(payload, expect=codec.PoseFrame)
        except codec.CodecError as exc:
            st.bad(type(exc).__name__)
            return []
        assert isinstance(fr, codec.PoseFrame)
        st.frames += 1
        st.last_frame = fr.frame
        t = h.stamp_ns * 1e-9
        out = []
        for b in fr.bodies:
            k = b.id - PAYLOAD_ID_BASE
            name = f"payload{k}" if k > 0 else f"drone{b.id}"
            if not b.valid:
                st.invalid += 1
            out.append(BodySample(b.id, name, b.pos, b.quat, b.valid, -1.0, fr.frame, t, now))
        st.samples += len(out)
        return out

    def close(self) -> None:
        if self._sub is not None:
            with contextlib.suppress(Exception):  # already undeclared with its session
                self._sub.undeclare()  # type: ignore[attr-defined]
            self._sub = None
