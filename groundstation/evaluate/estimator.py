"""What each drone's flight controller knows: the world's sensors run through the estimator.

``TeamNavigation`` samples the mocap (with its noise, latency and dropouts), the IMU and the AHRS of
the world and fuses them with :class:`groundstation.core.estimation.NavEstimator` into the
:class:`NavState` the controllers consume. With ``perfect=True`` it hands over the world's truth
(a diagnostic, to separate estimation error from control error).
"""

from __future__ import annotations

from typing import Any

from groundstation.core.control.types import NavState
from groundstation.core.physics.sensors import MocapConfig, SensorConfig, SensorSuite
from groundstation.core.physics.world import World


def mocap_config(mission: Any) -> MocapConfig:
    """The mission's ``sensors.mocap`` section as the physics sensor model's config."""
    m = mission.sensors.mocap
    return MocapConfig(
        rate_hz=m.rate_hz,
        pos_noise=m.pos_noise,
        att_noise=m.yaw_noise,
        latency=m.latency,
        dropout_prob=m.dropout,
    )


class TeamNavigation:
    """Sensors + estimator for every drone of a world; ``update(t)`` → NavState."""

    def __init__(self, world: World, mission: Any, seed: int = 0, perfect: bool = False) -> None:
        self.world = world
        self.perfect = perfect
        n = world.n
        base = int(mission.sensors.seed) * 1000 + int(seed) * 7919
        mocap = mocap_config(mission)
        self.sensors = SensorSuite(world, SensorConfig(mocap=mocap), seed=base)
        self._mocap_period_steps = max(1, round(1.0 / (mocap.rate_hz * world.dt)))
        self._estimator: Any = None
        if not perfect:
            from groundstation.core.estimation import NavEstimator

            self._estimator = NavEstimator(n)
            self._estimator.reset(world.drone_pos, yaw=world.drone_euler[:, 2])

    def next_step(self, k: int) -> int:
        """The next physics step at which a sensor must be sampled (after step k)."""
        if self.perfect:
            return k + 10**9
        p = self._mocap_period_steps
        return (k // p + 1) * p

    def update(self, t: float) -> NavState:
        w = self.world
        if self.perfect:
            return NavState(
                pos=w.drone_pos.copy(),
                vel=w.drone_vel.copy(),
                acc=w.drone_acc.copy(),
                euler=w.drone_euler.copy(),
                omega=w.drone_omega.copy(),
            )
        est = self._estimator
        dt = t - est.t
        r = self.sensors.poll()
        est.predict(max(dt, 0.0), r.imu.accel, r.imu.gyro, r.ahrs_euler)
        if r.mocap is not None:
            est.update(r.mocap)
        return est.nav()


__all__ = ["TeamNavigation", "mocap_config"]
