"""The rocketeer's main job: give the rocket, get PID gains that fly first time, with the
evidence: validation on held-out episodes, the seed's example gains scored alongside, margins
along the burn, plots, and a JSON result in the flight-computer convention."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.backends import Backend
from rocket_env.config import Rocket, rocket_digest
from rocket_env.envs.scenarios import ScenarioSet
from tuners.families import PIDFamily
from tuners.objective import DEFAULT_CONSTRAINTS, Objective
from tuners.search import SearchHistory, bayes_search, grid_search

METHODS = ("grid", "bayes")
DEFAULT_BUDGET = {"grid": 512, "bayes": 64}
# The seed's example gains (S0-CTRL-9, the "TVC" save the default rocket file carries) and a plain
# PD pair (kp 0.5, kd 0.05) as a second reference; both are scored on the validation episodes.
SEED_EXAMPLE = {"kp": 0.6, "ki": 0.05, "kd": 0.2}
PD_EXAMPLE = {"kp": 0.5, "ki": 0.0, "kd": 0.05}


def default_bounds(rocket: Rocket, names: tuple[str, ...]) -> dict[str, tuple[float, float]]:
    """The PID's log bounds (:meth:`tuners.families.PIDFamily.default_bounds`)."""
    return PIDFamily(rocket, names).default_bounds()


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
    fixed = objective.fixed  # the family's own dict: set the other parameters for this score, then restore
    saved = dict(fixed)
    fixed.update({k: float(v) for k, v in gains.items() if k in fixed and k not in objective.names})
    try:
        ev = objective.evaluate(x, split=split, keep=True)
    finally:
        fixed.clear()
        fixed.update(saved)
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
    names: tuple[str, ...] | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
    constraints: dict[str, float] | None = DEFAULT_CONSTRAINTS,
    folder: str | Path | None = None,
    q: int = 8,
    progress: bool = True,
    refine: bool = True,
    family: str = "pid",
    validate: bool = True,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Tune, validate, compare and summarise (the keys of the JSON result; the rollouts of the
    tuned and the untuned reference on the validation set are under ``_rollouts`` for the plots).

    ``family``: what is tuned (:mod:`tuners.families`): "pid" (``names`` default kp, ki, kd; the
    reference is the seed's example gains), "lqr" or "mpc" (their design weights; the reference is
    the design on the shared cost's own weights). ``constraints`` default to
    :data:`DEFAULT_CONSTRAINTS` (phase margin >= 30 deg and gain margin >= 6 dB up and down from lift-off
    to the start of tail-off); pass ``{}`` or None to tune on the cost alone. ``validate=False`` skips the
    validation flights of the tuned and the reference controllers (the bench flies its own).
    ``backend``: where the batches fly (:mod:`rocket_env.backends`; default this process): the same
    numbers either way."""
    if method not in METHODS:
        raise ValueError(f"method = {method!r}; allowed: {', '.join(METHODS)}")
    budget = DEFAULT_BUDGET[method] if budget is None else int(budget)
    if budget < 1:
        raise ValueError(f"budget = {budget}; allowed: >= 1 evaluations")
    objective = Objective(rocket, scenarios, names=names, constraints=constraints, family=family, backend=backend)
    fam = objective.family
    names = fam.names
    b = dict(fam.default_bounds())
    for key, value in (bounds or {}).items():
        if key not in names:
            raise ValueError(f"bounds for {key!r}, which is not tuned; tuned: {', '.join(names)}")
        b[key] = (float(value[0]), float(value[1]))
    if "horizon" in b and not b["horizon"][0] >= 1.0:
        raise ValueError(f"bounds for horizon = {b['horizon']}; allowed: low >= 1 (controller periods)")
    t0 = time.perf_counter()

    def evaluate(x: np.ndarray) -> dict[str, np.ndarray]:
        ev = objective.evaluate(x)
        return {"cost": ev.cost, "scenario_cost": ev.scenario_cost, "failure_rate": ev.failure_rate}

    # the digests: a resumed search must be of the same rocket and episodes, not only of the same names
    meta = {"rocket": rocket.name, "rocket_digest": rocket_digest(rocket), "scenarios": scenarios.name,
            "scenarios_digest": scenarios.digest(), "method": method, "seed": seed, "names": list(names),
            "bounds": {k: list(v) for k, v in b.items()}, "constraints": constraints or {}, "q": q,
            "refine": refine, "budget": budget}
    if fam.kind != "pid":  # a PID search's settings carry no family key (the default)
        meta["family"] = fam.kind
    bounds_list = [b[n] for n in names]
    if method == "grid":
        hist = grid_search(evaluate, bounds_list, budget, names, folder=folder, refine=refine, progress=progress,
                           meta=meta, progress_label=f"tune {fam.kind.upper()} grid")
    else:
        hist = bayes_search(evaluate, bounds_list, budget, names, seed=seed, q=q, folder=folder, progress=progress,
                            meta=meta, progress_label=f"tune {fam.kind.upper()} bayes")
    # the search's own wall time: a resumed search keeps the time its checkpointed evaluations took
    search_wall = max(hist.wall_s) if hist.wall_s else time.perf_counter() - t0
    bx, bc = hist.best()
    tuned = objective.gain_dict(bx)
    reference = {**fam.fixed, **SEED_EXAMPLE} if fam.kind == "pid" else fam.baseline()
    margins = objective.burn_margins(bx)
    result: dict[str, Any] = {
        "rocket": rocket.name,
        "scenarios": scenarios.name,
        "scenario_list": scenarios.describe(),
        "family": fam.kind,
        "method": method,
        "seed": seed,
        "budget": budget,
        "parameters": {k: float(v) for k, v in tuned.items()},
        "tuned": list(names),
        "bounds": {k: list(v) for k, v in b.items()},
        "cost": float(bc),
        "baseline_gains": {k: float(v) for k, v in reference.items()},
        "margins_across_burn": margin_rows(margins),
        "margins_summary": margin_summary(margins),
        "phase_margin_deg": margins.min_phase_margin_deg,
        "gain_margin_db": margins.min_gain_margin_db,
        "gain_margin_lower_db": margins.worst_lower_gain_margin_db,
        "stable_across_burn": bool(margins.all_stable),
        "evaluations": hist.n,
        "wall_time_s": search_wall,
        "convergence": {"best_cost": hist.best_so_far().tolist(), "wall_s": hist.wall_s},
        "constraints": constraints or {},
        "_history": hist,
        "_objective": objective,
    }
    if validate:
        val = score(objective, tuned)
        base = score(objective, reference)
        result.update({
            "validation_cost": val["cost"], "validation_pass_rate": val["pass_rate"], "validation": _strip(val),
            "baseline_cost": base["cost"], "baseline": _strip(base),
            "improvement_over_baseline": 1.0 - val["cost"] / base["cost"] if base["cost"] > 0 else math.nan,
            "_rollouts": {"tuned": val["rollout"], "baseline": base["rollout"]},
        })
    if fam.kind == "pid":
        assert isinstance(fam, PIDFamily)
        result["gains"] = fam.describe(bx)
        result["baseline_gains"] = {k: float(v) for k, v in SEED_EXAMPLE.items()}
        if validate:
            result["pd_example_gains"] = dict(PD_EXAMPLE)
            result["pd_example_cost"] = score(objective, {**fam.fixed, **PD_EXAMPLE})["cost"]
    return result


def margin_rows(margins: Any) -> list[dict[str, Any]]:
    """The margin sweep as one row per check time (t_s, stable, phase / gain / lower gain margin,
    delay margin, crossover)."""
    keys = ("stable", "phase_margin_deg", "gain_margin_db", "gain_margin_lower_db", "delay_margin_s", "crossover_hz")
    cols = {k: np.asarray(getattr(margins, k)) for k in keys}
    return [{"t_s": float(t), **{k: (bool(cols[k][i]) if k == "stable" else float(cols[k][i])) for k in keys}}
            for i, t in enumerate(np.asarray(margins.t_s))]


def margin_summary(margins: Any) -> dict[str, Any]:
    """The minima of the sweep with the times where they occur (what every margin claim quotes)."""
    return {
        "all_stable": bool(margins.all_stable), "check_times": int(np.asarray(margins.t_s).size),
        "min_phase_margin_deg": float(margins.min_phase_margin_deg),
        "min_phase_margin_t_s": float(margins.min_phase_margin_t_s),
        "min_gain_margin_db": float(margins.min_gain_margin_db),
        "min_gain_margin_t_s": float(margins.min_gain_margin_t_s),
        "worst_lower_gain_margin_db": float(margins.worst_lower_gain_margin_db),
        "worst_lower_gain_margin_t_s": float(margins.worst_lower_gain_margin_t_s),
        "min_delay_margin_s": float(margins.min_delay_margin_s),
        "min_delay_margin_t_s": float(margins.min_delay_margin_t_s),
    }


def _strip(scored: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in scored.items() if k != "rollout"}


def write_result(result: dict[str, Any], path: str | Path) -> Path:
    """The JSON result (private entries dropped, non-finite numbers as null)."""
    from rocket_env.jsonio import to_json, write_json

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return write_json(p, to_json(result, drop_private=True))


__all__ = ["DEFAULT_BUDGET", "PD_EXAMPLE", "METHODS", "SEED_EXAMPLE", "SearchHistory", "default_bounds",
           "margin_rows", "margin_summary", "score", "tune", "write_result"]
