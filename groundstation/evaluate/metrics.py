"""Tracking and payload metrics of one evaluated flight (pure functions of a :class:`FlightLog`).

Definitions (the numbers ``metrics.json`` carries):

- tracking error e_i(t) = x_i(t) − x_id(t), true position against the target of eq. (8), measured
  from the end of take-off to the start of landing (the *flight window*);
- ``rms_error_m`` / ``max_error_m``: RMS and maximum of ‖e_i‖ (3D) over the flight window; the
  per-axis figures are the same of each component;
- ``steady_state_alt_error_m``: over every interval in the flight window where the reference is
  stationary for at least ``min_hold_s``, the mean altitude error over the second half of that
  interval (after transients); the largest magnitude over intervals is reported, with its sign;
- tilt: the angle between the body z axis and e3; thrust fraction: f_d / f_max;
- payload swing: the angle between −e3 and the line from the drones' centroid to the payload.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from groundstation.evaluate.log import FlightLog

AXES = ("x", "y", "z")


@dataclass
class DroneMetrics:
    rms_error_m: float
    max_error_m: float
    rms_error_axis_m: dict[str, float]
    max_error_axis_m: dict[str, float]
    steady_state_alt_error_m: float
    max_tilt_deg: float
    max_thrust_fraction: float


@dataclass
class PayloadMetrics:
    min_clearance_m: float | None
    max_swing_deg: float
    max_tension_n: float
    slack_events: int
    collisions: int


@dataclass
class FlightMetrics:
    controller: str
    seed: int
    sim_seconds: float
    wall_seconds: float
    flight_window_s: tuple[float, float]
    drones: dict[str, DroneMetrics]
    payload: PayloadMetrics
    collisions: list[dict[str, object]] = field(default_factory=list)
    mission: str = ""

    def to_json(self) -> dict[str, object]:
        d = asdict(self)
        d["flight_window_s"] = list(self.flight_window_s)
        return d

    @property
    def worst_max_error_m(self) -> float:
        return max(d.max_error_m for d in self.drones.values())

    @property
    def worst_rms_error_m(self) -> float:
        return max(d.rms_error_m for d in self.drones.values())


def flight_mask(t: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    return (t >= window[0]) & (t <= window[1])


def steady_state_error(
    t: np.ndarray,
    err_z: np.ndarray,
    holds: list[tuple[float, float]],
    min_hold_s: float = 3.0,
) -> float:
    """Signed mean altitude error of the worst hold (second half of each hold ≥ ``min_hold_s``)."""
    worst = 0.0
    for t0, t1 in holds:
        if t1 - t0 < min_hold_s:
            continue
        m = (t >= 0.5 * (t0 + t1)) & (t <= t1)
        if not np.any(m):
            continue
        mean = float(np.mean(err_z[m]))
        if abs(mean) > abs(worst):
            worst = mean
    return worst


def tilt_deg(euler: np.ndarray) -> np.ndarray:
    """Tilt angle of ZYX Euler angles: acos(cos φ cos θ)."""
    c = np.cos(euler[..., 0]) * np.cos(euler[..., 1])
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def compute_metrics(
    log: FlightLog,
    *,
    controller: str,
    seed: int,
    window: tuple[float, float],
    holds: list[tuple[float, float]],
    f_max: np.ndarray,
    wall_seconds: float,
    collisions: list[dict[str, object]],
    slack_events: int,
    payload_min_clearance: float | None,
    mission: str = "",
) -> FlightMetrics:
    m = flight_mask(log.t, window)
    if not np.any(m):
        end = float(log.t[-1]) if len(log.t) else 0.0
        raise ValueError(f"flight window {window} holds no samples (log covers 0..{end:.1f} s)")
    err = log.pos[m] - log.ref_pos[m]  # (T, n, 3)
    norm = np.linalg.norm(err, axis=-1)
    tm = log.t[m]
    drones: dict[str, DroneMetrics] = {}
    tilt = tilt_deg(log.euler[m])
    for i, did in enumerate(log.drone_ids):
        drones[str(did)] = DroneMetrics(
            rms_error_m=float(np.sqrt(np.mean(norm[:, i] ** 2))),
            max_error_m=float(np.max(norm[:, i])),
            rms_error_axis_m={
                a: float(np.sqrt(np.mean(err[:, i, k] ** 2))) for k, a in enumerate(AXES)
            },
            max_error_axis_m={a: float(np.max(np.abs(err[:, i, k]))) for k, a in enumerate(AXES)},
            steady_state_alt_error_m=steady_state_error(tm, err[:, i, 2], holds),
            max_tilt_deg=float(np.max(tilt[:, i])),
            max_thrust_fraction=float(np.max(log.thrust_cmd[m][:, i] / f_max[i])),
        )
    centroid = log.pos[m].mean(axis=1)  # (T, 3); one team per log
    rel = log.payload_pos[m][:, 0, :] - centroid
    swing = np.degrees(
        np.arccos(np.clip(-rel[:, 2] / np.maximum(np.linalg.norm(rel, axis=-1), 1e-9), -1, 1))
    )
    payload = PayloadMetrics(
        min_clearance_m=payload_min_clearance,
        max_swing_deg=float(np.max(swing)),
        max_tension_n=float(np.max(log.tension)),
        slack_events=int(slack_events),
        collisions=len(collisions),
    )
    return FlightMetrics(
        controller=controller,
        seed=seed,
        sim_seconds=float(log.t[-1]) if len(log.t) else 0.0,
        wall_seconds=wall_seconds,
        flight_window_s=window,
        drones=drones,
        payload=payload,
        collisions=collisions,
        mission=mission,
    )


def format_table(metrics: FlightMetrics) -> str:
    """A plain-text report: one row per drone, then the payload."""
    lines = [
        f"mission {metrics.mission}  controller {metrics.controller}  seed {metrics.seed}  "
        f"sim {metrics.sim_seconds:.1f} s in {metrics.wall_seconds:.2f} s wall "
        f"({metrics.sim_seconds / max(metrics.wall_seconds, 1e-9):.1f}x real time)",
        f"flight window {metrics.flight_window_s[0]:.1f}..{metrics.flight_window_s[1]:.1f} s",
        "",
        f"{'drone':>5} {'rms3D':>7} {'max3D':>7} {'rms x':>7} {'rms y':>7} {'rms z':>7} "
        f"{'max x':>7} {'max y':>7} {'max z':>7} {'ss alt':>8} {'tilt':>6} {'thrust':>6}",
        f"{'':>5} {'cm':>7} {'cm':>7} {'cm':>7} {'cm':>7} {'cm':>7} {'cm':>7} {'cm':>7} "
        f"{'cm':>7} {'cm':>8} {'deg':>6} {'f/fmax':>6}",
    ]
    for did, d in metrics.drones.items():
        r, mx = d.rms_error_axis_m, d.max_error_axis_m
        lines.append(
            f"{did:>5} {100 * d.rms_error_m:7.2f} {100 * d.max_error_m:7.2f} "
            f"{100 * r['x']:7.2f} {100 * r['y']:7.2f} {100 * r['z']:7.2f} "
            f"{100 * mx['x']:7.2f} {100 * mx['y']:7.2f} {100 * mx['z']:7.2f} "
            f"{100 * d.steady_state_alt_error_m:8.2f} {d.max_tilt_deg:6.1f} "
            f"{d.max_thrust_fraction:6.2f}"
        )
    p = metrics.payload
    clr = "n/a" if p.min_clearance_m is None else f"{p.min_clearance_m:.3f} m"
    lines += [
        "",
        f"payload: min clearance {clr}, max swing {p.max_swing_deg:.1f} deg, "
        f"max tension {p.max_tension_n:.2f} N, slack events {p.slack_events}, "
        f"collisions {p.collisions}",
    ]
    for c in metrics.collisions[:10]:
        lines.append(f"  collision: {c.get('message', c)}")
    if len(metrics.collisions) > 10:
        lines.append(f"  ... and {len(metrics.collisions) - 10} more")
    return "\n".join(lines)
