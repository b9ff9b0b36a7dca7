"""Plots of ``rocket-env bench``: overlaid responses per scenario, cost distributions. Degrees here.

matplotlib's object API on an Agg canvas (:func:`experiments.plots.new_axes`): no pyplot, no
backend change."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from experiments.plots import new_axes, pitch_response_panel


def plot_responses(rollouts: dict[str, Any], scen, path: Path, burnout_s: float | None = None,
                   title: str | None = None) -> Path:
    """The first validation episode of every scenario, every controller overlaid (same seed).

    With ``burnout_s`` (s since launch) each panel's pitch scale is that of the burn, and the coast
    after it (where attitude control ends) is shaded; the curves may leave the panel there."""
    n = len(scen.scenarios)
    fig, axes = new_axes(n, 1, (10.0, 2.15 * n + 1.1))
    first = 0
    handles: list[Any] = []
    labels: list[str] = []
    for k, sc in enumerate(scen.scenarios):
        ax = axes[k, 0]
        pitch_response_panel(ax, [(ro, name, {"lw": 1.3}) for name, ro in rollouts.items()], first, burnout_s,
                             {"color": "k", "ls": ":", "lw": 1.2})
        seed = sc.validation_seeds[0] if len(sc.validation_seeds) else None
        ax.set_title(f"{sc.name}" + (f" (validation seed {seed})" if seed is not None else ""), fontsize=10,
                     loc="left")
        ax.set_ylabel("pitch (deg)", fontsize=9)
        if k == 0:
            handles, labels = ax.get_legend_handles_labels()
        first += len(sc.validation_seeds)
    axes[-1, 0].set_xlabel("t since launch (s)")
    fig.legend(handles, labels, loc="outside lower center", ncol=min(5, len(labels)), fontsize=8.5, frameon=False)
    fig.suptitle(title or "pitch angle in the first validation episode of each scenario, every controller",
                 fontsize=11)
    fig.savefig(path, dpi=90)
    return path


def plot_costs(rows: list[dict[str, Any]], path: Path, title: str | None = None) -> Path:
    """Episode-cost distributions per controller (log scale): a box per controller (median line,
    quartile box, whiskers to 1.5 IQR, outliers as circles) and its scenario-weighted mean with the
    95 % CI (the table's ``mean_cost`` and ``cost_ci95``)."""
    avail = [r for r in rows if r.get("available", True)]
    fig, grid = new_axes(1, 1, (10.0, 4.8))
    ax = grid[0, 0]
    data = [np.maximum(np.array(r["episode_costs"], dtype=float), 1e-6) for r in avail]
    ax.boxplot(data, showfliers=True, medianprops={"color": "tab:orange", "lw": 1.8},
               flierprops={"marker": "o", "ms": 3.5, "alpha": 0.6})
    # the table's figure: the scenario-weighted mean and its 95 % CI (experiments.bench_metrics)
    means = [float(r.get("mean_cost", np.mean(d))) for r, d in zip(avail, data, strict=True)]
    ci = np.array([r.get("cost_ci95", [m, m]) for r, m in zip(avail, means, strict=True)], dtype=float)
    err = np.abs(np.vstack([np.array(means) - ci[:, 0], ci[:, 1] - np.array(means)]))
    ax.errorbar(range(1, len(avail) + 1), means, yerr=err, fmt="D", color="tab:blue", ms=6, capsize=3,
                label="weighted mean cost, 95 % CI (the table's figure)")
    for x, m in enumerate(means, start=1):
        ax.annotate(f"{m:#.3g}", (x, m), xytext=(7, 0), textcoords="offset points", va="center", fontsize=8.5,
                    color="tab:blue", bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})
    ax.plot([], [], color="tab:orange", lw=1.8, label="median")
    ax.set_xticks(range(1, len(avail) + 1), [r["name"] for r in avail], rotation=15, fontsize=9)
    ax.set_yscale("log")
    ax.set_ylabel("episode cost (log scale; lower is better)")
    ax.grid(alpha=0.3, which="both", axis="y")
    n = min((len(d) for d in data), default=0)
    ax.set_title(title or f"cost of every validation episode ({n} episodes, the same for every controller)",
                 fontsize=11)
    fig.legend(loc="outside lower center", ncol=2, fontsize=8.5, frameon=False)
    lo = min((float(d.min()) for d in data if d.size), default=math.nan)
    if math.isfinite(lo):
        ax.set_ylim(bottom=0.5 * lo)
    fig.savefig(path, dpi=90)
    return path
