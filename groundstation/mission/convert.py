"""Conversions of the mission's environment and wind sections into core objects."""

from __future__ import annotations

from typing import Any


def environment_from_spec(spec: Any) -> Any:
    """``EnvironmentSpec`` → :class:`groundstation.core.geometry.Environment`."""
    raise NotImplementedError("groundstation.core.geometry has not landed yet")


def wind_from_spec(spec: Any) -> Any:
    """``WindSpec`` → :class:`groundstation.core.physics.wind.WindConfig`."""
    raise NotImplementedError("groundstation.core.physics.wind has not landed yet")
