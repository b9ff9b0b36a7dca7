"""The bench's figures per controller: one JSON row (:func:`controller_row`) from a validation rollout,
and the README-style tables (:func:`markdown_table`, :func:`scenario_table`).

A row reports what safe-control-gym reports for a controller, over the validation episodes of a
scenario set and per scenario: success rate, constraint violations (attitude error above
:data:`~rocket_env.envs.metrics.ATTITUDE_ERROR_LIMIT_RAD`, time saturated, time at the servo's slew
rate), attitude RMSE, settling time with the settled fraction, control effort and total variation,
the mean, worst-case and CVaR(10 %) episode cost, and the cost during the burn and after burnout.

Averaging: costs are scenario-weighted as the tuners' score is (:func:`rocket_env.envs.scenarios.weighted_score`
of the per-scenario means): episode i of scenario k carries the probability
p_i = (w_k / sum_j w_j) / n_k, so ``mean_cost`` = sum_i p_i c_i, and ``burn_cost`` + ``post_burnout_cost``
= ``mean_cost``. ``cvar10_cost`` is the CVaR of that distribution (:func:`weighted_cvar`). Rates
(``failure_rate``, ``success_rate``, violation rates) and the other figures are plain means over the
episodes where they apply, as episode means. Degrees in the tables only.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import Rocket
from rocket_env.envs.metrics import ATTITUDE_ERROR_LIMIT_RAD, servo_slew_rate_rad_s
from rocket_env.envs.rollout import Rollout
from rocket_env.envs.scenarios import Z95, ScenarioSet, scenario_path, weighted_score_ci95

CVAR_ALPHA = 0.1  # CVaR(10 %): the mean of the worst 10 % of the episode-cost distribution
EXPERIMENT_SCENARIOS_DIR = Path(__file__).resolve().parent / "scenarios"  # sets of the experiments (held out)
STRESS_SCENARIOS = "tvc_stress"  # the held-out stress set: never tuned on (0 tuning episodes)

# figures averaged over the episodes where they are finite
MEAN_FIGURES = (
    "attitude_rmse_rad", "max_deflection_rad", "time_in_saturation_s", "overshoot_pct", "rise_time_s",
    "max_abs_attitude_error_rad", "time_attitude_error_over_limit_s", "max_actuator_rate_rad_s",
    "time_at_servo_rate_limit_s", "time_command_rate_over_slew_s", "control_effort_s", "total_variation",
)


def resolve_scenarios(name: str | Path | None, rocket: Rocket | None = None) -> Path:
    """The scenario file ``--scenarios NAME`` names: a file, a set of ``experiments/scenarios/``
    (``tvc_stress``), else a built-in set (:func:`rocket_env.envs.scenarios.scenario_path`)."""
    if name is not None and not Path(name).is_file():
        p = Path(name)
        own = EXPERIMENT_SCENARIOS_DIR / (p.name if p.suffix == ".toml" else p.name + ".toml")
        if p.parent == Path(".") and own.is_file():
            return own
    return scenario_path(name, rocket)


def episode_probabilities(index: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Each episode's probability in the scenario-weighted set: p_i = (w_k / sum w) / n_k for an
    episode of scenario k with n_k episodes (sums to 1 over the scenarios that have episodes).

    Parameters
    ----------
    index : (N,) each episode's scenario (:meth:`ScenarioSet.rows`)
    weights : (S,) the scenarios' weights
    """
    idx = np.asarray(index, dtype=np.int64)
    w = np.asarray(weights, dtype=float)
    counts = np.bincount(idx, minlength=w.size).astype(float)
    present = counts > 0
    wn = np.where(present, w, 0.0) / np.sum(w[present])
    return wn[idx] / counts[idx]


def weighted_cvar(values: np.ndarray, probabilities: np.ndarray, alpha: float = CVAR_ALPHA) -> float:
    """CVaR_alpha of a discrete distribution: the mean of its worst (largest) ``alpha`` of mass.

    Episodes sorted from the worst down fill the tail mass alpha; the one that crosses it counts
    with the part of its probability that fits (Rockafellar-Uryasev):
    CVaR = (1/alpha) sum_i c_(i) min(p_(i), max(0, alpha - sum_(j<i) p_(j))). CVaR_1 is the mean; a
    small alpha gives the worst value.

    Parameters
    ----------
    values : (N,) the episode costs c_i
    probabilities : (N,) their probabilities p_i (summing to 1)
    alpha : the tail mass, in (0, 1]
    """
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"weighted_cvar: alpha = {alpha!r}; allowed: 0 < alpha <= 1")
    c = np.asarray(values, dtype=float)
    p = np.asarray(probabilities, dtype=float)
    if c.shape != p.shape or c.size == 0:
        raise ValueError(f"weighted_cvar: {c.size} values and {p.size} probabilities; allowed: as many, >= 1")
    order = np.argsort(-c, kind="stable")
    c, p = c[order], p[order] / np.sum(p)
    before = np.concatenate([[0.0], np.cumsum(p)[:-1]])
    take = np.minimum(p, np.maximum(0.0, alpha - before))
    return float(np.sum(c * take) / alpha)


def _mean_finite(x: np.ndarray) -> float:
    ok = np.isfinite(x)
    return float(np.mean(x[ok])) if np.any(ok) else math.nan


def _figures(m: dict[str, np.ndarray], rows: np.ndarray, prob: np.ndarray) -> dict[str, Any]:
    """The figures of a set of episodes (``rows``), costs weighted by ``prob`` (renormalised)."""
    p = prob[rows] / np.sum(prob[rows])
    cost = m["cost"][rows]
    step = np.isfinite(m["settled"][rows])
    settled = step & (m["settled"][rows] == 1.0)
    out: dict[str, Any] = {
        "episodes": int(rows.size),
        "worst_cost": float(np.max(cost)),
        "cvar10_cost": weighted_cvar(cost, p, CVAR_ALPHA),
        "failure_rate": float(np.mean(m["failed"][rows])),
        "success_rate": float(np.mean(m["success"][rows])),
        "attitude_violation_rate": float(np.mean(m["attitude_limit_violated"][rows])),
        "burn_cost": float(p @ m["burn_cost"][rows]),
        "post_burnout_cost": float(p @ m["post_burnout_cost"][rows]),
        "peak_actuator_rate_rad_s": float(np.max(m["max_actuator_rate_rad_s"][rows])),
        "step_episodes": int(np.count_nonzero(step)),
        "settled_fraction": float(np.count_nonzero(settled) / np.count_nonzero(step)) if np.any(step) else math.nan,
        "settling_time_s": float(np.mean(m["settling_time_s"][rows][settled])) if np.any(settled) else math.nan,
    }
    for key in MEAN_FIGURES:
        out[key] = _mean_finite(m[key][rows])
    return out


def controller_row(name: str, rollout: Rollout, scenario_set: ScenarioSet, scenario_index: np.ndarray | list[int],
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """One bench row from a controller's validation rollout (rows in :meth:`ScenarioSet.rows` order).

    Parameters
    ----------
    name : the row's name (contains PID, LQR, MPC, robust or RL as fits).
    rollout : the controller flown on every validation episode, with logs.
    scenario_set : the set those episodes belong to (names and weights).
    scenario_index : (N,) each episode's scenario.
    extra : added to the row as is (gains, design, tuning effort: ``tuning_evaluations``,
        ``tuning_wall_time_s`` are shown in :func:`markdown_table` when present; ``tuning_steps``:
        a learned policy's training steps, shown instead of evaluations).

    Returns
    -------
    dict (JSON-safe after :func:`rocket_env.jsonio.to_json`): ``name``, ``available``, ``mean_cost`` (the
    scenario-weighted mean, what the tuners minimise), ``cost_ci95``, ``failure_rate``, ``success_rate``,
    ``cvar10_cost``, ``worst_cost``, ``episodes``, ``episode_costs``, the violations, effort, settling and
    burn / post-burnout figures of the module docstring, ``servo_slew_rate_rad_s`` and
    ``attitude_error_limit_rad`` (the references of the violations), ``scenarios`` (name, cost,
    failure_rate, episodes) and ``per_scenario`` (each scenario's name, weight and the same figures).
    """
    index = np.asarray(scenario_index, dtype=np.int64)
    if index.shape != (rollout.n,):
        raise ValueError(f"controller_row: scenario_index has {index.size} entries for {rollout.n} episodes")
    m = rollout.episode_metrics()
    cost = m["cost"]
    s = len(scenario_set.scenarios)
    means, var = np.zeros(s), np.zeros(s)
    per: list[dict[str, Any]] = []
    short: list[dict[str, Any]] = []
    prob = episode_probabilities(index, scenario_set.weights)
    for k, sc in enumerate(scenario_set.scenarios):
        rows = np.flatnonzero(index == k)
        if rows.size == 0:
            raise ValueError(f"controller_row: scenario {sc.name!r} has no episodes in the rollout")
        c = cost[rows]
        means[k] = c.mean()
        var[k] = c.var(ddof=1) / c.size if c.size > 1 else 0.0
        half = float(Z95 * math.sqrt(var[k]))
        fig = _figures(m, rows, prob)
        per.append({"name": sc.name, "weight": sc.weight, "mean_cost": float(means[k]),
                    "cost_ci95": [float(means[k]) - half, float(means[k]) + half], **fig})
        short.append({"name": sc.name, "cost": float(means[k]), "failure_rate": fig["failure_rate"],
                      "episodes": int(rows.size)})
    mean, half = weighted_score_ci95(means, var, scenario_set.weights)
    rocket = rollout.task.rocket
    slew = servo_slew_rate_rad_s(rocket) if rocket.actuator.max_angle_rad > 0.0 else math.nan
    return {
        "name": name, "available": True, "mean_cost": mean, "cost_ci95": [mean - half, mean + half],
        **_figures(m, np.arange(rollout.n), prob), "servo_slew_rate_rad_s": slew,
        "attitude_error_limit_rad": ATTITUDE_ERROR_LIMIT_RAD, "scenarios": short, "per_scenario": per,
        "episode_costs": cost.tolist(), **(extra or {}),
    }


def _deg(x: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if x is None or not math.isfinite(x) else fmt.format(math.degrees(x))


def _num(x: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if x is None or not math.isfinite(x) else fmt.format(x)


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100.0 * x:.0f} %"


def _effort(r: dict[str, Any]) -> str:
    n = r.get("tuning_evaluations")
    t = r.get("tuning_wall_time_s")
    if r.get("tuning_steps") is not None:  # a learned policy: env steps of training
        n = f"{r['tuning_steps'] / 1e6:.2g}M steps"
    if n is None and t is None:
        return "-"
    return " / ".join(s for s in (f"{n}" if n is not None else "", f"{t:.0f} s" if t is not None else "") if s)


TABLE_COLUMNS = ("controller", "mean cost (95 % CI)", "CVaR 10 %", "worst", "success", "RMSE (deg)",
                 "err > 10 deg (s)", "saturated (s)", "peak rate (deg/s)", "settling (s), settled", "effort",
                 "burn / after burnout", "tuning (evals / time)")


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The README's bench table, one line per controller (rows of :func:`controller_row`; a row with
    ``available`` False shows its ``why``): the columns a control engineer reads first. The JSON
    has every figure."""
    ncol = len(TABLE_COLUMNS)
    lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * ncol]
    for r in rows:
        if not r.get("available", True):
            lines.append(f"| {r['name']} | n/a: {r['why']} |" + " |" * (ncol - 2))
            continue
        lo, hi = r["cost_ci95"]
        settle = f"{_num(r['settling_time_s'])}, {_pct(r['settled_fraction'])}" if r["step_episodes"] else "-"
        cells = [
            r["name"], f"{r['mean_cost']:.3f} ({lo:.3f}-{hi:.3f})", f"{r['cvar10_cost']:.3f}",
            f"{r['worst_cost']:.3f}", _pct(r["success_rate"]), _deg(r["attitude_rmse_rad"]),
            _num(r["time_attitude_error_over_limit_s"], "{:.3f}"), _num(r["time_in_saturation_s"]),
            _deg(r["peak_actuator_rate_rad_s"], "{:.0f}"), settle, _num(r["control_effort_s"], "{:.3f}"),
            f"{r['burn_cost']:.3f} / {r['post_burnout_cost']:.3f}", _effort(r),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def margin_table(rows: list[dict[str, Any]]) -> str:
    """The linear controllers' stability margins along the burn (rows with
    ``min_phase_margin_deg``, from :func:`rocket_env.linear.burn_margins` sweeps): each minimum with
    the time it occurs (s since launch)."""
    lines = ["| controller | min phase margin (deg) | min gain margin up (dB) | gain margin down (dB) | "
             "min delay margin (ms) | stable all along |", "|" + "---|" * 6]
    for r in rows:
        if not r.get("available", True) or "margins" not in r:
            continue
        m = r["margins"]

        def at(v: float, t: float, fmt: str = "{:.1f}") -> str:
            return f"{_num(v, fmt)} at {t:.3f} s" if math.isfinite(v) else _num(v, fmt)

        lines.append(f"| {r['name']} | {at(m['min_phase_margin_deg'], m['min_phase_margin_t_s'])} | "
                     f"{at(m['min_gain_margin_db'], m['min_gain_margin_t_s'])} | "
                     f"{at(m['worst_lower_gain_margin_db'], m['worst_lower_gain_margin_t_s'])} | "
                     f"{at(1000.0 * m['min_delay_margin_s'], m['min_delay_margin_t_s'], '{:.0f}')} | "
                     f"{'yes' if m['all_stable'] else 'NO'} |")
    return "\n".join(lines)


def scenario_table(rows: list[dict[str, Any]]) -> str:
    """Per scenario (one column each): each controller's mean cost / CVaR(10 %) and, where episodes
    failed, the failure rate (rows of :func:`controller_row`)."""
    avail = [r for r in rows if r.get("available", True)]
    if not avail:
        return "(no controller available)"
    names = [s["name"] for s in avail[0]["per_scenario"]]
    lines = ["| controller | " + " | ".join(names) + " |",
             "|" + "---|" * (len(names) + 1)]
    for r in avail:
        cells = []
        for s in r["per_scenario"]:
            cell = f"{s['mean_cost']:.3f} / {s['cvar10_cost']:.3f}"
            if s["failure_rate"] > 0.0:
                cell += f" ({_pct(s['failure_rate'])} failed)"
            cells.append(cell)
        lines.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


__all__ = ["CVAR_ALPHA", "EXPERIMENT_SCENARIOS_DIR", "MEAN_FIGURES", "STRESS_SCENARIOS", "TABLE_COLUMNS",
           "controller_row", "episode_probabilities", "margin_table", "markdown_table", "resolve_scenarios",
           "scenario_table", "weighted_cvar"]
