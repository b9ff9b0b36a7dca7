"""Plots of a tune: responses before and after, convergence, a cost-landscape slice and
the margins along the burn. Degrees only here, at the edge."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from experiments.plots import new_axes, pitch_response_panel


def _what(result: dict[str, Any]) -> str:
    """``PID (Bayesian search) on tvc_default``: the tune's controller family, method and scenario set."""
    method = {"bayes": "Bayesian", "grid": "grid"}.get(result.get("method", ""), result.get("method", "?"))
    return f"{result.get('family', 'pid').upper()} ({method} search) on {result.get('scenarios', '?')}"


def reference_label(result: dict[str, Any]) -> str:
    """What a tune result's untuned reference is, for legends: the seed's gains or the default weights."""
    return "seed gains" if result.get("family", "pid") == "pid" else "default weights"


def plot_responses(result: dict[str, Any], path: Path, burnout_s: float | None = None) -> Path:
    """The first validation episode of every scenario, the untuned reference (the seed's example
    gains; an LQR / MPC on the shared cost's own weights) against the tuned controller; with
    ``burnout_s`` (s since launch) each panel is scaled to the burn and the coast after it shaded."""
    tuned, base = result["_rollouts"]["tuned"], result["_rollouts"]["baseline"]
    ref_label = reference_label(result)
    scen = result["validation"]["scenarios"]
    n = len(scen)
    fig, axes = new_axes(n, 1, (9.0, 2.2 * n + 0.5))
    row = 0
    handles: list[Any] = []
    labels: list[str] = []
    for k, sc in enumerate(scen):
        ax = axes[k, 0]
        pitch_response_panel(ax, [(base, f"pitch, {ref_label}", {"ls": "--"}), (tuned, "pitch, tuned", {"ls": "-"})],
                             row, burnout_s, {"color": "k", "ls": ":"})
        ax.set_ylabel("pitch (deg)")
        ax.set_title(f"{sc['name']}: cost {sc['cost']:.3g} tuned vs "
                     f"{result['baseline']['scenarios'][k]['cost']:.3g} {ref_label}", fontsize=9)
        if k == 0 or (burnout_s and not any("burnout" in lab for lab in labels)):
            handles, labels = ax.get_legend_handles_labels()
        row += int(sc["episodes"])
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=9, frameon=False)
    axes[-1, 0].set_xlabel("t since launch (s)")
    fig.suptitle(f"{result.get('rocket', '')}: {_what(result)}: first validation episode of each scenario",
                 fontsize=11)
    fig.savefig(path, dpi=90)
    return path


def plot_convergence(result: dict[str, Any], path: Path) -> Path:
    """Every evaluation's tuning cost and the best so far, against evaluations and wall time (log
    cost), beside the validation costs of the tuned and the untuned reference parameters."""
    conv = result["convergence"]
    best = np.array(conv["best_cost"], dtype=float)
    wall = np.array(conv["wall_s"], dtype=float)
    hist = result.get("_history")
    each = np.asarray(hist.cost, dtype=float) if hist is not None and len(hist.cost) == best.size else None
    fig, axes = new_axes(1, 2, (11.0, 4.2))
    for ax, x, xlabel in ((axes[0, 0], np.arange(1, best.size + 1), "evaluations"),
                          (axes[0, 1], wall, "wall time (s)")):
        if each is not None:
            ax.plot(x, np.maximum(each, 1e-9), ".", color="0.6", ms=4, label="each evaluation")
        ax.plot(x, best, "-", color="tab:blue", lw=2.0, label="best so far (tuning split, penalties included)")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("cost + constraint penalties (log)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
        if "baseline_cost" in result:
            ax.axhline(result["baseline_cost"], color="tab:red", ls="--", lw=1.0,
                       label=f"untuned reference, validation split ({result['baseline_cost']:.3g})")
        if "validation_cost" in result:
            ax.axhline(result["validation_cost"], color="tab:green", ls="--", lw=1.0,
                       label=f"tuned, validation split ({result['validation_cost']:.3g})")
        shown = [float(best.min())] if best.size else []
        shown += [float(result[k]) for k in ("baseline_cost", "validation_cost") if k in result]
        shown = [v for v in shown if v > 0 and math.isfinite(v)]
        if shown and best.size:
            ax.set_ylim(0.6 * min(shown), 2.0 * max(float(best[0]), max(shown)))
    axes[0, 1].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{_what(result)}: best tuning objective {best[-1]:.3g} after {best.size} evaluations"
                 if best.size else _what(result), fontsize=11)
    fig.savefig(path, dpi=90)
    return path


def plot_landscape(objective, result: dict[str, Any], path: Path, n: int = 9) -> Path:
    """Cost over a log grid of kp and kd with the other tuned gains at their best (tune split)."""
    names = list(objective.names)
    if "kp" not in names or "kd" not in names:
        raise ValueError("the landscape slice needs kp and kd among the tuned gains")
    best = np.array([result["gains"][k] for k in names])
    b = result["bounds"]
    kp = np.exp(np.linspace(math.log(b["kp"][0]), math.log(b["kp"][1]), n))
    kd = np.exp(np.linspace(math.log(b["kd"][0]), math.log(b["kd"][1]), n))
    grid = np.tile(best, (n * n, 1))
    grid[:, names.index("kp")] = np.repeat(kp, n)
    grid[:, names.index("kd")] = np.tile(kd, n)
    cost = objective.evaluate(grid).cost.reshape(n, n)
    fig, axes = new_axes(1, 1, (6.0, 5.0))
    ax = axes[0, 0]
    im = ax.pcolormesh(kd, kp, np.log10(cost), shading="nearest", cmap="viridis")
    fig.colorbar(im, ax=ax, label="log10 cost")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.plot(result["gains"]["kd"], result["gains"]["kp"], "r*", ms=12, label="tuned")
    ax.plot(result["baseline_gains"]["kd"], result["baseline_gains"]["kp"], "wo", label="seed gains")
    ax.set_xlabel("kd (rad/(rad/s))")
    ax.set_ylabel("kp (rad/rad)")
    others = [f"{k} = {result['gains'][k]:.3g}" for k in names if k not in ("kp", "kd")]
    ax.set_title("log10 cost on the tuning split over kp, kd" + (f"\nat {', '.join(others)}" if others else ""),
                 fontsize=9)
    ax.legend(fontsize=8, loc="lower left")
    fig.savefig(path, dpi=90)
    return path


def plot_margins(result: dict[str, Any], path: Path) -> Path:
    rows = result["margins_across_burn"]
    t = [r["t_s"] for r in rows]
    fig, axes = new_axes(1, 2, (10.0, 3.6))
    axes[0, 0].plot(t, [r["phase_margin_deg"] for r in rows], ".-", ms=3)
    axes[0, 0].set_ylabel("phase margin (deg)")
    axes[0, 1].plot(t, [r["gain_margin_db"] for r in rows], ".-", ms=3, label="upper")
    axes[0, 1].plot(t, [r["gain_margin_lower_db"] for r in rows], ".-", ms=3, label="lower (gain reduction)")
    axes[0, 1].set_ylabel("gain margin (dB)")
    axes[0, 1].legend(fontsize=8)
    for ax in axes[0]:
        ax.set_xlabel("t since launch (s)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_title("phase margin", fontsize=10)
    axes[0, 1].set_title("gain margins (0 dB: the loop is at its limit)", fontsize=10)
    axes[0, 1].axhline(0.0, color="k", lw=0.8)
    fig.suptitle(f"{_what(result)}: margins of the tuned loop along the burn (linear model, servo and sample "
                 "delays included)", fontsize=10)
    fig.savefig(path, dpi=90)
    return path


def tune_plots(result: dict[str, Any], objective, folder: str | Path, landscape: bool = True) -> list[Path]:
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    r = getattr(objective, "rocket", None)
    r = getattr(r, "rocket", r)  # a RocketModel carries its Rocket
    motor = getattr(r, "motor", None)
    burnout_s = motor.burnout_s if motor is not None else None
    paths = [plot_responses(result, out / "responses.png", burnout_s),
             plot_convergence(result, out / "convergence.png"),
             plot_margins(result, out / "margins.png")]
    if landscape and "kp" in objective.names and "kd" in objective.names:
        paths.append(plot_landscape(objective, result, out / "landscape.png"))
    return paths
