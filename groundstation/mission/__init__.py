"""The mission language: schema, loader and errors (see :mod:`groundstation.mission.schema`)."""

from groundstation.mission.errors import MissionError, MissionIssue
from groundstation.mission.limits import MAX_BYTES, Limits
from groundstation.mission.loader import load_mission, parse_mission
from groundstation.mission.schema import Mission

__all__ = [
    "MAX_BYTES",
    "Limits",
    "Mission",
    "MissionError",
    "MissionIssue",
    "load_mission",
    "parse_mission",
]
