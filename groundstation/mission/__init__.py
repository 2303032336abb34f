"""The mission language: schema, loader and errors (see :mod:`groundstation.mission.schema`)."""

from groundstation.mission.errors import MissionError, MissionIssue
from groundstation.mission.loader import load_mission, parse_mission
from groundstation.mission.schema import Mission

__all__ = ["Mission", "MissionError", "MissionIssue", "load_mission", "parse_mission"]
