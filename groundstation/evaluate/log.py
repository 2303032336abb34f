"""A flight log: time series recorded by the fast-time evaluator, one row per force-loop tick."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass
class FlightLog:
    """Arrays with time on the leading axis (T), then drones (n). World frame, SI units."""

    t: Array
    ref_pos: Array  # (T, n, 3) target x_id
    ref_vel: Array  # (T, n, 3)
    pos: Array  # (T, n, 3) true position
    est_pos: Array  # (T, n, 3) the controller's estimate
    euler: Array  # (T, n, 3) true attitude
    euler_cmd: Array  # (T, n, 3) commanded attitude
    thrust_cmd: Array  # (T, n) N
    payload_pos: Array  # (T, p, 3)
    tension: Array  # (T, n) N
    force_dist_est: Array  # (T, n, 3) N, controller's D̂
    force_dist_true: Array  # (T, n, 3) N, world's total disturbance on each drone (eq. 11)
    torque_dist_est: Array  # (T, n, 3) rad/s²
    wind_speed: Array  # (T, n) m/s at each drone
    drone_ids: list[int] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.pos.shape[1])


class LogRecorder:
    """Preallocated recorder: ``record(k, **arrays)`` writes row k; ``finish()`` trims."""

    def __init__(self, rows: int, n: int, p: int, drone_ids: list[int]) -> None:
        self._k = 0
        self._rows = rows
        self.drone_ids = drone_ids
        shapes: dict[str, tuple[int, ...]] = {
            "t": (rows,),
            "ref_pos": (rows, n, 3),
            "ref_vel": (rows, n, 3),
            "pos": (rows, n, 3),
            "est_pos": (rows, n, 3),
            "euler": (rows, n, 3),
            "euler_cmd": (rows, n, 3),
            "thrust_cmd": (rows, n),
            "payload_pos": (rows, p, 3),
            "tension": (rows, n),
            "force_dist_est": (rows, n, 3),
            "force_dist_true": (rows, n, 3),
            "torque_dist_est": (rows, n, 3),
            "wind_speed": (rows, n),
        }
        self._data = {k: np.zeros(s) for k, s in shapes.items()}

    @property
    def data(self) -> dict[str, np.ndarray]:
        """The preallocated arrays by field name (for writers that fill rows in place)."""
        return self._data

    def next_row(self) -> int:
        """Claim the next row for in-place writes into :attr:`data`; −1 when full."""
        if self._k >= self._rows:
            return -1
        self._k += 1
        return self._k - 1

    def record(self, **values: object) -> None:
        if self._k >= self._rows:
            return
        k = self._k
        for name, value in values.items():
            self._data[name][k] = value
        self._k += 1

    def finish(self) -> FlightLog:
        k = self._k
        trimmed = {name: a[:k] for name, a in self._data.items()}
        return FlightLog(**trimmed, drone_ids=self.drone_ids)
