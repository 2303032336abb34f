"""Lockstep simulation time for the simulated stack (``groundstation sitl --lockstep``).

As ArduPilot's lockstep SITL and ROS 2's ``/clock`` with ``use_sim_time``: the SITL publishes its
time on ``gs/<team>/sim/clock`` after every flight-controller tick (the time_boot its state
messages carry), and runs the next control period only when every participant has answered:

- every vehicle flown by its companion (armed, GUIDED, on SET_ATTITUDE_TARGET): a
  SET_ATTITUDE_TARGET carrying the time_boot_ms of the last LOCAL_POSITION_NED sent to it on the
  companion link, i.e. the companion has stepped its force loop on that state;
- the station, once it has acknowledged a first tick: an ack on ``gs/<team>/sim/ack`` no older
  than ``station_slack`` (one setpoint period), i.e. its setpoints up to then are out;
- every vehicle fed external navigation (a vision sample in the last second): a
  VISION_POSITION_ESTIMATE measured no more than ``pose_slack`` before the newest mocap frame in
  which its body was visible, i.e. the whole pose path (NatNet → station → bus → companion →
  MAVLink) has caught up, up to the companion's 50 Hz decimation of the mocap's frames. In
  lockstep the station stamps poses in simulated time, so the flight controller fuses each at
  its measurement time (:attr:`~groundstation.sitl.fc.FlightController.stamped_nav`).

So every process sees the same sequence of simulated inputs however loaded the machine is, and the
whole stack runs as fast as its slowest participant answers (capped by the runner's speed).
A participant that has not answered within ``timeout`` wall seconds is a **fault**: it is counted
and named, and left out of the barrier until it answers again, so a dead companion or station
does not freeze the world; the flight controllers' own timeouts (in simulated time) then act,
as they would on a real vehicle.

:class:`Barrier` is the pure bookkeeping (no clock, no I/O); :class:`LockstepBus` is its Zenoh
adapter (publishes the clock, receives the station's acks).
"""

from __future__ import annotations

import contextlib
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from groundstation.bus import codec as c
from groundstation.bus import keys

DEFAULT_TIMEOUT = 0.5
"""Wall s a participant may take to answer before it is a fault (below the companions' 1 s
flight-controller link timeout, so the others do not see their link drop)."""
DEFAULT_STATION_SLACK = 0.02
"""Simulated s the station may lag (one 50 Hz setpoint period)."""
DEFAULT_POSE_SLACK = 0.04
"""Simulated s a vehicle's newest vision sample may be older than its newest visible mocap
frame (two periods of the companion's 50 Hz pose decimation)."""
STATION = "station"


def vehicle_name(i: int) -> str:
    """The companion of vehicle ``i`` (0-based) answering its states."""
    return f"companion {i + 1}"


def pose_name(i: int) -> str:
    """The pose path (mocap → station → companion → flight controller) of vehicle ``i``."""
    return f"pose path {i + 1}"


@dataclass
class BarrierStats:
    barriers: int = 0
    waits: int = 0
    """Barriers that had to wait for an answer."""
    wait_total: float = 0.0
    """Wall s spent waiting."""
    wait_max: float = 0.0
    faults: Counter[str] = field(default_factory=Counter)
    """Timeouts per participant."""
    rejoined: Counter[str] = field(default_factory=Counter)


class Barrier:
    """Who has answered which simulated time. Pure: times are passed in."""

    def __init__(
        self,
        n: int,
        station_slack: float = DEFAULT_STATION_SLACK,
        pose_slack: float = DEFAULT_POSE_SLACK,
    ) -> None:
        self.n = n
        self.station_slack = station_slack
        self.pose_slack = pose_slack
        self.mocap_meas = [-float("inf")] * n
        """Measurement time of the newest delivered mocap frame showing each vehicle."""
        self.vision_meas = [-float("inf")] * n
        """Measurement time of each vehicle's newest vision sample."""
        self.state_tb = [-1] * n
        """time_boot_ms of the last state sent to each vehicle's companion."""
        self.target_tb = [-1] * n
        """time_boot_ms carried by each vehicle's last SET_ATTITUDE_TARGET."""
        self.dropped: set[str] = set()
        """Participants left out after a fault, until they answer again."""
        self.station_t: float | None = None
        """Last simulated time the station acknowledged; None until it joins."""
        self.stats = BarrierStats()

    def sent_state(self, i: int, tb_ms: int) -> None:
        self.state_tb[i] = tb_ms

    def got_target(self, i: int, tb_ms: int) -> None:
        self.target_tb[i] = max(self.target_tb[i], tb_ms)
        name = vehicle_name(i)
        if name in self.dropped and tb_ms >= self.state_tb[i]:
            self.dropped.discard(name)
            self.stats.rejoined[name] += 1

    def mocap_frame(self, t_meas: float, valid: Sequence[bool]) -> None:
        for i in range(self.n):
            if valid[i]:
                self.mocap_meas[i] = t_meas

    def got_vision(self, i: int, t_meas: float) -> None:
        self.vision_meas[i] = max(self.vision_meas[i], t_meas)
        name = pose_name(i)
        if name in self.dropped and not self._pose_behind(i):
            self.dropped.discard(name)
            self.stats.rejoined[name] += 1

    def _pose_behind(self, i: int) -> bool:
        return self.vision_meas[i] < self.mocap_meas[i] - self.pose_slack - 1e-9

    def got_ack(self, t: float) -> None:
        self.station_t = t if self.station_t is None else max(self.station_t, t)
        if STATION in self.dropped:
            self.dropped.discard(STATION)
            self.stats.rejoined[STATION] += 1

    def waiting(
        self, t: float, driven: Sequence[bool], fed: Sequence[bool] | None = None
    ) -> list[str]:
        """Participants the simulated time ``t`` still waits for (empty: advance). ``driven``:
        vehicles flown by their companion's targets; ``fed``: vehicles on external navigation."""
        out = [
            vehicle_name(i)
            for i in range(self.n)
            if driven[i]
            and self.target_tb[i] < self.state_tb[i]
            and vehicle_name(i) not in self.dropped
        ]
        if fed is not None:
            out += [
                pose_name(i)
                for i in range(self.n)
                if fed[i] and self._pose_behind(i) and pose_name(i) not in self.dropped
            ]
        st = self.station_t
        if st is not None and st < t - self.station_slack - 1e-9 and STATION not in self.dropped:
            out.append(STATION)
        return out

    def detail(self, name: str) -> str:
        """What ``name`` has not answered, for a fault report."""
        if name == STATION:
            return f"{name}: last acknowledged t = {self.station_t} s"
        kind, _, num = name.rpartition(" ")
        i = int(num) - 1
        if kind == "companion":
            return (
                f"{name}: last target for state {self.target_tb[i]} ms, state {self.state_tb[i]} ms"
            )
        if kind == "pose path":
            lag = self.mocap_meas[i] - self.vision_meas[i]
            return f"{name}: newest vision sample {1e3 * lag:.0f} ms older than the newest frame"
        return name

    def fault(self, who: Sequence[str]) -> None:
        """``who`` did not answer in time: count it and leave it out until it answers."""
        for name in who:
            self.stats.faults[name] += 1
            self.dropped.add(name)


class LockstepBus:
    """The barrier's bus side: the clock out (reliable), the station's acks in.

    ``on_ack`` is called on Zenoh's thread: bridge it to the runner's loop."""

    def __init__(self, session, team: str, on_ack: Callable[[float], None]) -> None:
        import zenoh

        self._stamper = c.Stamper(0)
        self._pub = session.declare_publisher(
            keys.sim_clock_key(team),
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            reliability=zenoh.Reliability.RELIABLE,
            express=True,
        )
        self._on_ack = on_ack
        self.malformed = 0
        self._sub = session.declare_subscriber(keys.sim_ack_key(team), self._ack)

    def _ack(self, sample) -> None:
        try:
            _, body = c.decode(sample.payload.to_bytes(), c.SimTime)
        except c.CodecError:
            self.malformed += 1
            return
        assert isinstance(body, c.SimTime)
        self._on_ack(body.t_ns * 1e-9)

    def publish(self, t: float) -> None:
        self._pub.put(self._stamper.encode(c.SimTime(round(t * 1e9))))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._sub.undeclare()
            self._pub.undeclare()
