"""Zenoh key expressions of the bus: one place that builds and parses every key.

Layout (``<team>`` and ``<id>`` are single chunks of ``[A-Za-z0-9_-]``; drone ids are the MAVLink
system ids, 1..255)::

    gs/<team>/drone/<id>/pose        mocap pose of one drone (station or mocap → companion)
    gs/<team>/drone/<id>/setpoint    reference x_d, v_d, a_d, ψ_d (station → companion, >= 50 Hz)
    gs/<team>/drone/<id>/telemetry   state, D̂, thrust, loop timing, mode, armed, battery (companion)
    gs/<team>/drone/<id>/observer    force and torque disturbance estimates (companion →)
    gs/<team>/drone/<id>/event       STATUSTEXT relays and companion events (companion →)
    gs/<team>/drone/<id>/command     arm, disarm, mode, take-off, land, hold (station → companion)
    gs/<team>/drone/<id>/ack         result of a command (companion → station)
    gs/<team>/payload/<id>/pose      mocap pose of a payload (mocap → station)
    gs/<team>/sim/clock              lockstep simulation time (SITL → station)
    gs/<team>/sim/ack                simulation time handled (station → SITL)

Wildcards for subscribers: :func:`team_wildcard` (``gs/<team>/drone/*/<kind>``) and
:func:`all_teams_wildcard` (``gs/*/drone/*/<kind>``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

PREFIX = "gs"

_CHUNK = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class Kind(StrEnum):
    """The per-drone topics."""

    POSE = "pose"
    SETPOINT = "setpoint"
    TELEMETRY = "telemetry"
    OBSERVER = "observer"
    EVENT = "event"
    COMMAND = "command"
    ACK = "ack"


class BusKeyError(ValueError):
    """A team name, drone id or key expression that the contract does not allow."""


def _team(team: str) -> str:
    if not isinstance(team, str) or not _CHUNK.match(team):
        raise BusKeyError(f"team name must match [A-Za-z0-9_-]{{1,64}}, got {team!r}")
    return team


def _id(drone: int) -> str:
    if isinstance(drone, bool) or not isinstance(drone, int) or not 1 <= drone <= 255:
        raise BusKeyError(f"drone id must be an int in 1..255 (MAVLink system id), got {drone!r}")
    return str(drone)


def drone_key(team: str, drone: int, kind: Kind | str) -> str:
    """``gs/<team>/drone/<id>/<kind>``."""
    return f"{PREFIX}/{_team(team)}/drone/{_id(drone)}/{Kind(kind).value}"


def pose_key(team: str, drone: int) -> str:
    return drone_key(team, drone, Kind.POSE)


def setpoint_key(team: str, drone: int) -> str:
    return drone_key(team, drone, Kind.SETPOINT)


def telemetry_key(team: str, drone: int) -> str:
    return drone_key(team, drone, Kind.TELEMETRY)


def observer_key(team: str, drone: int) -> str:
    return drone_key(team, drone, Kind.OBSERVER)


def event_key(team: str, drone: int) -> str:
    return drone_key(team, drone, Kind.EVENT)


def command_key(team: str, drone: int) -> str:
    return drone_key(team, drone, Kind.COMMAND)


def ack_key(team: str, drone: int) -> str:
    return drone_key(team, drone, Kind.ACK)


def payload_pose_key(team: str, payload: int = 1) -> str:
    """``gs/<team>/payload/<id>/pose``."""
    return f"{PREFIX}/{_team(team)}/payload/{_id(payload)}/pose"


def mocap_health_key(team: str) -> str:
    """``gs/<team>/mocap/health``: the mocap relay's health of every body (JSON
    :class:`groundstation.bus.api.MocapReport`, 10 Hz)."""
    return f"{PREFIX}/{_team(team)}/mocap/health"


def mocap_frame_key(team: str) -> str:
    """``gs/<team>/mocap/frame``: every body the relay accepted in one mocap frame (codec
    ``PoseFrame``), for the station: one message a frame instead of one a body."""
    return f"{PREFIX}/{_team(team)}/mocap/frame"


def sim_clock_key(team: str) -> str:
    """``gs/<team>/sim/clock``: the lockstep SITL's simulation time (codec ``SimTime``)."""
    return f"{PREFIX}/{_team(team)}/sim/clock"


def sim_ack_key(team: str) -> str:
    """``gs/<team>/sim/ack``: the station has handled the simulation time up to ``t_ns``."""
    return f"{PREFIX}/{_team(team)}/sim/ack"


def team_wildcard(team: str, kind: Kind | str) -> str:
    """``gs/<team>/drone/*/<kind>``: one kind from every drone of a team."""
    return f"{PREFIX}/{_team(team)}/drone/*/{Kind(kind).value}"


def all_teams_wildcard(kind: Kind | str) -> str:
    """``gs/*/drone/*/<kind>``: one kind from every drone of every team."""
    return f"{PREFIX}/*/drone/*/{Kind(kind).value}"


@dataclass(frozen=True)
class DroneKey:
    team: str
    drone: int
    kind: Kind


def parse_drone_key(key: str) -> DroneKey:
    """Inverse of :func:`drone_key`; raises :class:`BusKeyError` on anything else."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != PREFIX or parts[2] != "drone":
        raise BusKeyError(f"not a drone key: {key!r}")
    _team(parts[1])
    if not parts[3].isdigit() or parts[3] != str(int(parts[3])):
        raise BusKeyError(f"bad drone id in {key!r}")
    drone = int(parts[3])
    _id(drone)
    try:
        kind = Kind(parts[4])
    except ValueError as exc:
        raise BusKeyError(f"unknown kind {parts[4]!r} in {key!r}") from exc
    return DroneKey(parts[1], drone, kind)
