"""Conversions of the mission's environment and wind sections into core objects."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from groundstation.core.geometry import Environment
    from groundstation.core.physics.sensors import SensorConfig
    from groundstation.core.physics.wind import WindConfig
    from groundstation.mission.schema import EnvironmentSpec, SensorsSpec, WindSpec


def environment_from_spec(spec: EnvironmentSpec) -> Environment:
    """``EnvironmentSpec`` → :class:`groundstation.core.geometry.Environment` (an unnamed box
    is called by its field path, ``environment.boxes[k]``, so messages point into the file)."""
    from groundstation.core.geometry import Box, Environment

    boxes = tuple(
        Box(b.name or f"environment.boxes[{k}]", b.lo, b.hi) for k, b in enumerate(spec.boxes)
    )
    return Environment(floor_z=spec.floor_z, ceiling_z=spec.ceiling_z, boxes=boxes)


def wind_from_spec(spec: WindSpec) -> WindConfig:
    """``WindSpec`` → :class:`groundstation.core.physics.wind.WindConfig` (the seed is
    ``spec.seed``, for :class:`~groundstation.core.physics.wind.WindState`)."""
    from groundstation.core.physics.wind import BlowerZone, WindConfig

    g = spec.gusts
    blowers = tuple(
        BlowerZone(
            lo=b.lo,
            hi=b.hi,
            direction=b.direction,
            speed_min=b.speed_min,
            speed_max=b.speed_max,
            edge=b.edge,
            fluctuation_time=b.fluctuation_time,
        )
        for b in spec.blowers
    )
    return WindConfig(
        constant=spec.constant,
        gust_intensity=g.intensity,
        gust_length_scale=g.length_scale,
        gust_reference_speed=g.reference_speed,
        gust_vertical_ratio=g.vertical_ratio,
        update_hz=spec.update_hz,
        blowers=blowers,
    )


def sensors_from_spec(spec: SensorsSpec) -> SensorConfig:
    """``SensorsSpec`` → :class:`groundstation.core.physics.sensors.SensorConfig` (the mocap
    section; IMU and AHRS keep the sensor models' defaults)."""
    from groundstation.core.physics.sensors import MocapConfig, SensorConfig

    m = spec.mocap
    return SensorConfig(
        mocap=MocapConfig(
            rate_hz=m.rate_hz,
            pos_noise=m.pos_noise,
            att_noise=m.yaw_noise,
            latency=m.latency,
            dropout_prob=m.dropout,
        )
    )
