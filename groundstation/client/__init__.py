"""Python client of the ground-station service (:mod:`groundstation.bus.api`).

Async (:func:`connect`, :class:`StationClient`) and blocking (:func:`connect_sync`,
:class:`Station`, the same methods on a private loop thread), over Zenoh
(:class:`ZenohTransport`) or in memory (:class:`LocalTransport`, for tests).
"""

from groundstation.bus.api import (
    ApiError,
    Decision,
    DroneStates,
    ErrorInfo,
    MissionInfo,
    MissionText,
    PoseFrame,
    PreflightReport,
    StationEvent,
    TeamState,
    TeamStatus,
    Transition,
    ValidationResult,
)
from groundstation.client.aio import (
    ApiVersionError,
    BadReplyError,
    Connection,
    StationClient,
    Subscription,
    UnexpectedStateError,
    WaitTimeoutError,
    connect,
)
from groundstation.client.sync import Station, SyncSubscription, connect_sync
from groundstation.client.transport import (
    ClientClosedError,
    LocalTransport,
    StationTimeout,
    Transport,
    TransportError,
    ZenohTransport,
)

__all__ = [
    "ApiError",
    "ApiVersionError",
    "BadReplyError",
    "ClientClosedError",
    "Connection",
    "Decision",
    "DroneStates",
    "ErrorInfo",
    "LocalTransport",
    "MissionInfo",
    "MissionText",
    "PoseFrame",
    "PreflightReport",
    "Station",
    "StationClient",
    "StationEvent",
    "StationTimeout",
    "Subscription",
    "SyncSubscription",
    "TeamState",
    "TeamStatus",
    "Transition",
    "Transport",
    "TransportError",
    "UnexpectedStateError",
    "ValidationResult",
    "WaitTimeoutError",
    "ZenohTransport",
    "connect",
    "connect_sync",
]
