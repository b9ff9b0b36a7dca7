"""Plots of ``rocket-env bench``: overlaid responses per scenario, cost distributions. Degrees here."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def _figure(rows: int, cols: int, size: tuple[float, float]):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, constrained_layout=True)
    return fig, fig.subplots(rows, cols, squeeze=False)


def plot_responses(rollouts: dict[str, Any], scen, path: Path) -> Path:
    """The first validation episode of every scenario, every controller overlaid (same seed)."""
    n = len(scen.scenarios)
    fig, axes = _figure(n, 1, (9.0, 2.3 * n + 0.5))
    first = 0
    for k, sc in enumerate(scen.scenarios):
        ax = axes[k, 0]
        ref = None
        for name, ro in rollouts.items():
            steps = int(ro.steps[first])
            ax.plot(ro.t_s[: steps + 1], np.degrees(ro.theta_rad[first, : steps + 1]), lw=1.2, label=name)
            ref = ro
        assert ref is not None  # bench always passes at least one controller's rollout
        steps = int(ref.steps[first])
        ax.plot(ref.t_s[: steps + 1], np.degrees(ref.setpoint_rad[first, : steps + 1]), "k:", lw=1.0, label="setpoint")
        ax.set_title(sc.name, fontsize=9)
        ax.set_ylabel("theta (deg)")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7, ncol=3)
        first += len(sc.validation_seeds)
    axes[-1, 0].set_xlabel("t (s)")
    fig.savefig(path, dpi=90)
    return path


def plot_costs(rows: list[dict[str, Any]], path: Path) -> Path:
    """Episode-cost distributions per controller (log scale)."""
    avail = [r for r in rows if r.get("available", True)]
    fig, axes = _figure(1, 1, (9.0, 4.0))
    ax = axes[0, 0]
    data = [np.maximum(np.array(r["episode_costs"]), 1e-6) for r in avail]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(avail) + 1), [r["name"] for r in avail], rotation=15, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("episode cost")
    ax.grid(alpha=0.3, which="both", axis="y")
    ax.set_title("cost of every validation episode (same episodes for every controller)", fontsize=9)
    fig.savefig(path, dpi=90)
    return path
