"""The physics world: quadcopters, cables, payloads, floor, obstacles, wind and sensors.

See :mod:`.world` (eqs. 2, 4, 28 with tension-only cables), :mod:`.wind`, :mod:`.sensors`.
"""

from groundstation.core.physics.sensors import (
    AhrsConfig,
    ImuConfig,
    MocapConfig,
    MocapSample,
    SensorConfig,
    SensorReadings,
    SensorSuite,
)
from groundstation.core.physics.wind import BlowerZone, WindConfig, wind_at
from groundstation.core.physics.world import CollisionEvent, ContactConfig, SlackEvent, World

__all__ = [
    "AhrsConfig",
    "BlowerZone",
    "CollisionEvent",
    "ContactConfig",
    "ImuConfig",
    "MocapConfig",
    "MocapSample",
    "SensorConfig",
    "SensorReadings",
    "SensorSuite",
    "SlackEvent",
    "WindConfig",
    "World",
    "wind_at",
]
