"""Plots of flights and servo tests (matplotlib, headless). Degrees at this edge only."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_flight(series: dict[str, np.ndarray], events: dict[str, float], title: str, path: Path) -> Path:
    """Six panels of one flight: attitude and setpoint, actuator, rates and AoA, trajectory,
    aerodynamic coefficients, CP/CG and thrust/mass. ``series`` as written by ``fly --json``."""
    plt = _pyplot()
    t = series["t_s"]
    fig, ax = plt.subplots(3, 2, figsize=(13, 10), sharex=True)
    a = ax[0, 0]
    a.plot(t, series["theta_deg"], label="theta")
    a.plot(t, series["setpoint_deg"], "--", label="setpoint")
    a.set_ylabel("deg")
    a.set_title("pitch angle")
    a = ax[0, 1]
    a.plot(t, series["actuator_deg"], label="actuator")
    a.plot(t, series["actuator_cmd_deg"], ":", label="command")
    a.set_ylabel("deg")
    a.set_title("actuator (mount / fin angle)")
    a = ax[1, 0]
    a.plot(t, series["q_deg_s"], label="Q (deg/s)")
    a.plot(t, series["alpha_deg"], label="alpha (deg)")
    a.set_title("pitch rate and angle of attack")
    a = ax[1, 1]
    a.plot(t, series["altitude_m"], label="altitude")
    a.plot(t, series["downrange_m"], label="downrange")
    a.set_ylabel("m")
    a.set_title("trajectory")
    a = ax[2, 0]
    for k in ("cn", "ca", "cm"):
        a.plot(t, series[k], label=k.upper())
    a.set_title("aerodynamic coefficients")
    a.set_xlabel("t (s)")
    a = ax[2, 1]
    a.plot(t, series["cp_m"], label="CP (m)")
    a.plot(t, series["cg_m"], label="CG (m)")
    a2 = a.twinx()
    a2.plot(t, series["thrust_n"], "k", alpha=0.4, label="thrust (N)")
    a2.set_ylabel("N")
    a.set_ylim(0.0, max(1.2 * float(np.max(series["cg_m"])), 0.1))
    a.set_title("CP, CG and thrust")
    a.set_xlabel("t (s)")
    for a in ax.flat:
        for name, te in events.items():
            if name in ("burnout", "apogee"):
                a.axvline(te, color="grey", lw=0.8, ls="--")
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_servo(resp: np.ndarray, title: str, path: Path) -> Path:
    """Servo step response (S0-ACT-8): command and position against time, in degrees."""
    plt = _pyplot()
    fig, a = plt.subplots(figsize=(7, 4))
    a.plot(resp[:, 0], np.degrees(resp[:, 1]), "--", label="latched command")
    a.plot(resp[:, 0], np.degrees(resp[:, 2]), label="servo position")
    a.set_xlabel("t (s)")
    a.set_ylabel("deg")
    a.set_title(title)
    a.grid(alpha=0.3)
    a.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
