"""The rocketeer's main job: give the rocket, get PID gains that fly first time, with the
evidence: validation on held-out episodes, the seed's example gains scored alongside, margins
along the burn, plots, and a JSON result in the flight-computer convention."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import Rocket
from rocket_env.envs.scenarios import ScenarioSet
from tuners.objective import DEFAULT_CONSTRAINTS, Objective
from tuners.search import SearchHistory, bayes_search, grid_search

METHODS = ("grid", "bayes")
DEFAULT_BUDGET = {"grid": 512, "bayes": 64}
# The seed's example gains (S0-CTRL-9, the "TVC" save the default rocket file carries) and a plain
# PD pair (kp 0.5, kd 0.05) as a second reference; both are scored on the validation episodes.
SEED_EXAMPLE = {"kp": 0.6, "ki": 0.05, "kd": 0.2}
PD_EXAMPLE = {"kp": 0.5, "ki": 0.0, "kd": 0.05}


def default_bounds(rocket: Rocket, names: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """Log bounds from the scale of the rocket's own LQR gains at mid-burn: the attitude gain K_theta
    sets kp and ki, the rate gain K_q sets kd and k_damping (a PID kp of K_theta is the LQR's
    stiffness); the span is 1/50x to 2x, wide enough to hold the seed's gains."""
    from tuners.lqr import design_lqr

    m = rocket.motor
    sched = design_lqr(rocket, times_s=np.array([0.5 * m.motor.burn_time_s]))
    k_theta, k_q = abs(float(sched.K[0, 0])), abs(float(sched.K[0, 1]))
    if not (k_theta > 0.0 and k_q > 0.0):
        raise ValueError(f"the LQR gains of {rocket.name!r} are degenerate; give the bounds yourself (--bounds)")
    table = {"kp": (k_theta / 50.0, 2.0 * k_theta), "ki": (k_theta / 500.0, k_theta), "kd": (k_q / 50.0, 2.0 * k_q),
             "k_damping": (k_q / 100.0, k_q)}
    return {n: table[n] for n in names}


def _metric_means(ro, rows: np.ndarray) -> dict[str, float]:
    ms = [ro.metrics(int(i)) for i in rows]
    out = {}
    for key in ("cost", "attitude_rmse_rad", "max_deflection_rad", "time_in_saturation_s", "overshoot_pct",
                "rise_time_s", "settling_time_s", "max_abs_theta_rad"):
        vals = np.array([m[key] for m in ms], dtype=float)
        ok = np.isfinite(vals)
        out[key] = float(np.mean(vals[ok])) if np.any(ok) else math.nan
    out["failure_rate"] = float(np.mean([m["failed"] for m in ms]))
    out["episodes"] = float(len(ms))
    return out


def score(objective: Objective, gains: dict[str, float], split: str = "validation") -> dict[str, Any]:
    """A gain set on every episode of ``split``: the shared cost (no constraint penalty; that is
    reported beside it), per-scenario figures, pass rate (episodes without a failure)."""
    x = np.array([[gains[n] for n in objective.names]])
    saved = dict(objective.fixed)
    objective.fixed.update({k: v for k, v in gains.items() if k in objective.fixed})
    try:
        ev = objective.evaluate(x, split=split, keep=True)
    finally:
        objective.fixed = saved
    _, ro = ev.rollouts[0]
    _, _, index = objective.scenarios.rows(split)
    idx = np.asarray(index)
    per = []
    for k, sc in enumerate(objective.scenarios.scenarios):
        rows = np.flatnonzero(idx == k)
        if rows.size:
            per.append({"name": sc.name, **_metric_means(ro, rows)})
    return {"gains": {k: float(v) for k, v in gains.items()}, "cost": float(ev.shared_cost[0]),
            "constraint_penalty": float(ev.penalty[0]), "pass_rate": float(1.0 - np.mean(ro.failed)),
            "scenarios": per, "rollout": ro}


def tune(
    rocket: Rocket,
    scenarios: ScenarioSet,
    method: str = "bayes",
    budget: int | None = None,
    seed: int = 0,
    names: tuple[str, ...] = ("kp", "ki", "kd"),
    bounds: dict[str, tuple[float, float]] | None = None,
    constraints: dict[str, float] | None = DEFAULT_CONSTRAINTS,
    folder: str | Path | None = None,
    q: int = 8,
    progress: bool = True,
    refine: bool = True,
) -> dict[str, Any]:
    """Tune, validate, compare and summarise (the keys of the JSON result; the rollouts of the
    tuned and seed gains on the validation set are under ``_rollouts`` for the plots).

    ``constraints`` default to :data:`DEFAULT_CONSTRAINTS` (phase margin >= 30 deg and gain
    margin >= 6 dB along the burn); pass ``{}`` or None to tune on the cost alone."""
    if method not in METHODS:
        raise ValueError(f"method = {method!r}; allowed: {', '.join(METHODS)}")
    budget = DEFAULT_BUDGET[method] if budget is None else int(budget)
    if budget < 1:
        raise ValueError(f"budget = {budget}; allowed: >= 1 evaluations")
    b = dict(default_bounds(rocket, names))
    for key, value in (bounds or {}).items():
        if key not in names:
            raise ValueError(f"bounds for {key!r}, which is not tuned; tuned: {', '.join(names)}")
        b[key] = (float(value[0]), float(value[1]))
    objective = Objective(rocket, scenarios, names=names, constraints=constraints)
    t0 = time.perf_counter()

    def evaluate(x: np.ndarray) -> dict[str, np.ndarray]:
        ev = objective.evaluate(x)
        return {"cost": ev.cost, "scenario_cost": ev.scenario_cost, "failure_rate": ev.failure_rate}

    meta = {"rocket": rocket.name, "scenarios": scenarios.name, "method": method, "seed": seed, "names": list(names),
            "bounds": {k: list(v) for k, v in b.items()}, "constraints": constraints or {}, "q": q,
            "refine": refine, "budget": budget}
    bounds_list = [b[n] for n in names]
    if method == "grid":
        hist = grid_search(evaluate, bounds_list, budget, names, folder=folder, refine=refine, progress=progress,
                           meta=meta)
    else:
        hist = bayes_search(evaluate, bounds_list, budget, names, seed=seed, q=q, folder=folder, progress=progress,
                            meta=meta)
    search_wall = time.perf_counter() - t0
    bx, bc = hist.best()
    tuned = objective.gain_dict(bx)
    val = score(objective, tuned)
    base = score(objective, {**objective.fixed, **SEED_EXAMPLE})
    pd_base = score(objective, {**objective.fixed, **PD_EXAMPLE})
    margins = objective.margins(bx)
    stable = [m for m in margins if m["stable"]]
    pid = objective.controller(bx[None, :])
    result: dict[str, Any] = {
        "rocket": rocket.name,
        "scenarios": scenarios.name,
        "scenario_list": scenarios.describe(),
        "method": method,
        "seed": seed,
        "budget": budget,
        "gains": {**{k: float(v) for k, v in tuned.items()}, "k_all": float(np.ravel(pid.k_all)[0]),
                  "reduction": pid.reduction, "max_angle_rad": pid.max_angle_rad,
                  "anti_windup": pid.anti_windup, "derivative_on": pid.derivative_on,
                  "torque_controller": pid.torque_controller, "reference_thrust_n": pid.reference_thrust_n,
                  "controller_dt_s": pid.period_s,
                  "convention": "radians in and out; the output is the mount/fin angle before x reduction"},
        "tuned": list(names),
        "bounds": {k: list(v) for k, v in b.items()},
        "cost": float(bc),
        "validation_cost": val["cost"],
        "validation_pass_rate": val["pass_rate"],
        "validation": _strip(val),
        "baseline_gains": {k: float(v) for k, v in SEED_EXAMPLE.items()},
        "baseline_cost": base["cost"],
        "baseline": _strip(base),
        "pd_example_gains": dict(PD_EXAMPLE),
        "pd_example_cost": pd_base["cost"],
        "improvement_over_baseline": 1.0 - val["cost"] / base["cost"] if base["cost"] > 0 else math.nan,
        "margins_across_burn": margins,
        "phase_margin_deg": min((m["phase_margin_deg"] for m in stable), default=math.nan),
        "gain_margin_db": min((m["gain_margin_db"] for m in stable), default=math.nan),
        "gain_margin_lower_db": max((m["gain_margin_lower_db"] for m in stable), default=math.nan),
        "stable_across_burn": len(stable) == len(margins),
        "evaluations": hist.n,
        "wall_time_s": search_wall,
        "convergence": {"best_cost": hist.best_so_far().tolist(), "wall_s": hist.wall_s},
        "constraints": constraints or {},
        "_rollouts": {"tuned": val["rollout"], "baseline": base["rollout"]},
        "_history": hist,
        "_objective": objective,
    }
    return result


def _strip(scored: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in scored.items() if k != "rollout"}


def write_result(result: dict[str, Any], path: str | Path) -> Path:
    """The JSON result (private entries dropped, non-finite numbers as null)."""
    from rocket_env.jsonio import to_json, write_json

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return write_json(p, to_json(result, drop_private=True))


__all__ = ["DEFAULT_BUDGET", "PD_EXAMPLE", "METHODS", "SEED_EXAMPLE", "SearchHistory", "default_bounds", "score",
           "tune", "write_result"]
