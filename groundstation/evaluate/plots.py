"""PNG plots of an evaluated flight, of the kinds in the paper's figures 9, 11, 12 and 13.

- ``tracking.png`` (figs. 9, 11, 13): target (blue) and actual (red) position per axis and drone;
- ``errors.png``: 3D tracking error per drone, with the flight window shaded;
- ``disturbances.png`` (fig. 12): estimated torque disturbance (roll, pitch, yaw) and estimated
  force disturbance (e1, e2, e3) per drone, with the world's true force disturbance dashed;
- ``payload.png``: payload altitude and cable tensions.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from groundstation.evaluate.log import FlightLog

AXIS_NAMES = ("e1 (x)", "e2 (y)", "e3 (z)")


def write_plots(log: FlightLog, out: Path, window: tuple[float, float], title: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        _tracking(log, out / "tracking.png", title),
        _errors(log, out / "errors.png", window, title),
        _disturbances(log, out / "disturbances.png", title),
        _payload(log, out / "payload.png", title),
    ]
    plt.close("all")
    return paths


def _tracking(log: FlightLog, path: Path, title: str) -> Path:
    n = log.n
    fig, axes = plt.subplots(3, n, figsize=(4.2 * n, 7.5), sharex=True, squeeze=False)
    for row, k in enumerate((2, 0, 1)):  # the paper orders altitude, e1, e2
        for i in range(n):
            ax = axes[row, i]
            ax.plot(log.t, log.ref_pos[:, i, k], color="tab:blue", lw=1.0, label="target")
            ax.plot(log.t, log.pos[:, i, k], color="tab:red", lw=0.8, label="actual")
            ax.set_ylabel(f"{AXIS_NAMES[k]} [m]")
            if row == 0:
                ax.set_title(f"drone {log.drone_ids[i]}")
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _errors(log: FlightLog, path: Path, window: tuple[float, float], title: str) -> Path:
    fig, ax = plt.subplots(figsize=(9, 3.5))
    err = np.linalg.norm(log.pos - log.ref_pos, axis=-1)
    for i in range(log.n):
        ax.plot(log.t, 100 * err[:, i], lw=0.8, label=f"drone {log.drone_ids[i]}")
    ax.axvspan(window[0], window[1], color="0.9", zorder=0, label="flight window")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖x − x_d‖ [cm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _disturbances(log: FlightLog, path: Path, title: str) -> Path:
    n = log.n
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 6), sharex=True, squeeze=False)
    colors = ("tab:blue", "tab:orange", "tab:green")
    for i in range(n):
        ax = axes[0, i]
        for k, name in enumerate(("roll", "pitch", "yaw")):
            ax.plot(log.t, log.torque_dist_est[:, i, k], lw=0.8, color=colors[k], label=name)
        ax.set_title(f"drone {log.drone_ids[i]}: torque disturbance")
        ax.set_ylabel("D̂_η [rad/s²]")
        ax.grid(alpha=0.3)
        ax = axes[1, i]
        for k, name in enumerate(AXIS_NAMES):
            ax.plot(log.t, log.force_dist_est[:, i, k], lw=0.9, color=colors[k], label=name)
            ax.plot(log.t, log.force_dist_true[:, i, k], lw=0.7, ls="--", color=colors[k])
        ax.set_title(f"drone {log.drone_ids[i]}: force disturbance (dashed: true)")
        ax.set_ylabel("D̂ [N]")
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[1, 0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _payload(log: FlightLog, path: Path, title: str) -> Path:
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    a1.plot(log.t, log.payload_pos[:, 0, 2], color="k", lw=1.0)
    a1.set_ylabel("payload z [m]")
    a1.grid(alpha=0.3)
    for i in range(log.n):
        a2.plot(log.t, log.tension[:, i], lw=0.8, label=f"cable {log.drone_ids[i]}")
    a2.set_ylabel("tension [N]")
    a2.set_xlabel("t [s]")
    a2.grid(alpha=0.3)
    a2.legend(fontsize=8)
    a1.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
