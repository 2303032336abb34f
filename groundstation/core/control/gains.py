"""Controller gains: the defaults we fly (SI units) and the paper's published values.

The paper's k3 = 9, k4 = 0.135, k5 = 0.004 put the poles of eq. (40) near −0.14 and −8.8 rad/s
(a 7 s attitude time constant) in SI units: its firmware evidently used scaled units. We ship gains
that are stable and fast in SI units; ``groundstation gains`` prints every loop's poles.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperGains:
    """Gains of the paper's controller (eqs. 22, 25, 36, 38). Per-axis tuples are (x, y, z)
    for the force loop and (roll, pitch, yaw) for the attitude loop."""

    k1: tuple[float, float, float] = (4.0, 4.0, 4.0)
    """eq. (22); with k2 the position error poles are −k ± j for k1 = k2 = k (here −4 ± j).
    Tuned on a rigid-body model with 20 ms motor lag: a 1 N step gust peaks at ≈ 3 cm."""
    k2: tuple[float, float, float] = (4.0, 4.0, 4.0)
    W3: float = 12.0
    """Force observer bandwidth, rad/s, eq. (25): time constant 1/W3 on a constant force
    (3× the position poles' real part)."""
    k3: tuple[float, float, float] = (40.0, 40.0, 20.0)
    """eq. (36): rate-loop gain. Eq. (40) poles: roll/pitch −19.7 ± 2j, yaw −10 (double)."""
    k4: tuple[float, float, float] = (10.0, 10.0, 5.0)
    """eq. (36): angle-to-rate gain."""
    k5: tuple[float, float, float] = (0.02, 0.02, 0.0)
    """eq. (36): derivative gain on the rate error (filtered)."""
    W0: float = 50.0
    """Torque observer bandwidth, rad/s, eq. (38): W5 = 2 W0, W6 = W0², both poles at −W0."""
    derivative_cutoff_hz: float = 30.0
    """First-order filter on de_r/dt in eq. (36)."""
    tilt_max_deg: float = 35.0
    """Tilt limit applied to the thrust direction of eq. (27)."""
    force_rate_hz: float = 400.0
    attitude_rate_hz: float = 200.0
    torque_map: str = "exact"
    """"exact": Euler accelerations → body torque through Ψ, J and ω × Jω; "paper": eq. (35)."""
    motor_model: bool = True
    """Feed both observers the command passed through the known motor lag (TeamParams.motor_tau)."""
    force_observer_form: str = "velocity"
    """"velocity" (acceleration-free z-form of eq. 25) or "acceleration" (uses NavState.acc)."""


PAPER_PUBLISHED = PaperGains(
    k1=(1.0, 1.0, 1.0),
    k2=(1.0, 1.0, 1.0),
    W3=1.0,
    k3=(9.0, 9.0, 9.0),
    k4=(0.135, 0.135, 0.135),
    k5=(0.004, 0.004, 0.004),
    W0=50.0,
)
"""Section V.B as printed. Not flyable in SI units (see the module docstring)."""


@dataclass(frozen=True)
class CascadeGains:
    """A stock-autopilot style PID cascade: position P → velocity PID → acceleration →
    attitude P → rate PID. Own weight is fed forward; the velocity integrator takes the rest."""

    pos_p: tuple[float, float, float] = (2.5, 2.5, 2.5)
    """Position loop poles with vel_p, vel_i: −3.5 ± 3.0j and −0.93 (the integrator's)."""
    vel_p: tuple[float, float, float] = (8.0, 8.0, 8.0)
    vel_i: tuple[float, float, float] = (8.0, 8.0, 8.0)
    vel_d: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel_i_limit: float = 5.0
    """m/s², clamp of the velocity integrator's acceleration output."""
    att_p: tuple[float, float, float] = (8.0, 8.0, 4.0)
    rate_p: tuple[float, float, float] = (30.0, 30.0, 15.0)
    rate_i: tuple[float, float, float] = (10.0, 10.0, 2.0)
    rate_d: tuple[float, float, float] = (0.3, 0.3, 0.0)
    tilt_max_deg: float = 35.0
    force_rate_hz: float = 400.0
    attitude_rate_hz: float = 200.0
