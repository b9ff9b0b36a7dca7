"""Tuner benchmark: how close do the bench's PID searches get to the best PID there is?

The reference is a refined optimum of the tuning objective (the same one ``tune`` minimises: the
tuning split of the scenario set, the default constraints): a dense full-factorial log grid
(``--points`` per axis), pattern-search polishes (every poll) from its best few points and
Nelder-Mead from the best of their ends, all in log space inside the tuner's bounds (see
:func:`refined_optimum`). It is cached as JSON
(``experiments/data/tune_optimum/ROCKET__SCENARIOS.json``, see :func:`optimum_path`) together with
a fingerprint of the objective (the costs of three probe gain sets); a run whose probes cost
anything else (the rocket, the scenario set, the constraints or the simulator changed) recomputes
it, as does ``--refresh``.

Then, at the bench's budgets (grid 125, Bayes 48 over several seeds), each search's best tuning
cost and the validation-episode cost of its gains (the same objective on the validation episodes:
the shared cost plus the same constraint penalty, so a gain set that breaks the margins or the
limit-cycle check does not count as close), both as a relative gap to the refined optimum's, and
the evaluations until each search's incumbent came within 2 % of the optimum on either. The grid
search is flown on past its bench budget (``--grid-max-budget``; its rounds do not depend on the
budget, so its first 125 evaluations are exactly the bench's run) to find the budget at which it
gets there; it stops earlier where its pattern has converged.

The objective is rugged at the scale of 0.1 % of the gains (the tuning split's few episodes; see
:func:`roughness`, reported with the optimum): differences on the tuning split below about twice
that spread are noise, the validation split's larger sample is smoother.

    python -m experiments.tune_benchmark [--rocket R] [--scenarios S] [--points 10]
        [--grid-budget 125] [--grid-max-budget 600] [--grid-poll staged [compass full]] [--budget 48]
        [--seeds 0 1 2] [--refresh] [--json PATH] [--grid-cache DIR] [--quiet]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from rocket_env.config import Rocket
    from rocket_env.envs.scenarios import ScenarioSet
    from tuners.objective import Objective
    from tuners.search import SearchHistory

OPTIMUM_DIR = Path(__file__).parent / "data" / "tune_optimum"
WITHIN = 0.02  # "within 2 %" of the refined optimum's cost (tuning or validation)
ROUGH_SPAN = 1e-3  # the roughness ring around the optimum, log units (0.1 % of each gain)
NAMES = ("kp", "ki", "kd")
REFRESH_COMMAND = "python -m experiments.tune_benchmark --json out/tune_benchmark/result.json"


def optimum_path(rocket: str, scenarios: str, folder: str | Path = OPTIMUM_DIR) -> Path:
    """Where the refined optimum of ``rocket`` on the scenario set ``scenarios`` is cached."""
    def slug(name: str) -> str:
        return "-".join("".join(c if c.isalnum() else " " for c in name.lower()).split())

    return Path(folder) / f"{slug(rocket)}__{slug(scenarios)}.json"


def load_optimum(rocket: str, scenarios: str, folder: str | Path = OPTIMUM_DIR) -> dict[str, Any] | None:
    """The cached refined optimum as written (not checked against the objective; see
    :func:`fingerprint_matches`), or None where there is none."""
    path = optimum_path(rocket, scenarios, folder)
    return json.loads(path.read_text()) if path.is_file() else None


def probe_gains(bounds: dict[str, tuple[float, float]]) -> list[dict[str, float]]:
    """Three gain sets whose tuning costs fingerprint the objective: the seed's example, the plain
    PD example (ki at the lower bound: the search space is log-scaled) and the bounds' geometric
    centre."""
    from tuners.tune import PD_EXAMPLE, SEED_EXAMPLE

    centre = {n: math.sqrt(lo * hi) for n, (lo, hi) in bounds.items()}
    pd = {n: max(PD_EXAMPLE[n], bounds[n][0]) for n in bounds}
    return [{n: SEED_EXAMPLE[n] for n in bounds}, pd, centre]


def fingerprint(objective: Objective, bounds: dict[str, tuple[float, float]]) -> dict[str, Any]:
    """The objective's settings and the tuning costs of :func:`probe_gains` (one batched flight)."""
    probes = probe_gains(bounds)
    x = np.array([[p[n] for n in objective.names] for p in probes])
    cost = objective.evaluate(x).cost
    return {"rocket": objective.rocket.name, "scenarios": objective.scenarios.name, "names": list(objective.names),
            "bounds": {n: list(bounds[n]) for n in objective.names}, "constraints": dict(objective.constraints),
            "fixed": {k: v for k, v in objective.fixed.items() if k not in objective.names},
            "probes": [{"gains": p, "cost": float(c)} for p, c in zip(probes, cost, strict=True)]}


def fingerprint_matches(a: dict[str, Any], b: dict[str, Any], rtol: float = 1e-7) -> bool:
    """Whether two :func:`fingerprint` documents describe the same objective (settings equal, probe
    costs equal to ``rtol``)."""
    keys = ("rocket", "scenarios", "names", "bounds", "constraints", "fixed")
    if any(json.loads(json.dumps(a.get(k))) != json.loads(json.dumps(b.get(k))) for k in keys):
        return False
    pa, pb = a.get("probes", []), b.get("probes", [])
    return len(pa) == len(pb) and all(p["gains"] == q["gains"] and math.isclose(p["cost"], q["cost"], rel_tol=rtol)
                                      for p, q in zip(pa, pb, strict=True))


def _digest(fp: dict[str, Any]) -> str:
    rounded = {**fp, "probes": [{"gains": p["gains"], "cost": float(f"{p['cost']:.9g}")} for p in fp["probes"]]}
    return hashlib.sha256(json.dumps(rounded, sort_keys=True).encode()).hexdigest()[:12]


def _nelder_mead(evaluate, bounds: list[tuple[float, float]], x0: np.ndarray, folder: Path, max_evals: int,
                 step: float) -> dict[str, Any]:
    """Nelder-Mead in log space from ``x0`` (gains), candidates clipped to the bounds; every flight
    goes through a checkpoint so a killed run resumes without flying again."""
    from scipy.optimize import minimize

    from tuners.search import Checkpoint

    lo = np.log([b[0] for b in bounds])
    hi = np.log([b[1] for b in bounds])
    ckpt = Checkpoint(folder)
    trace: list[tuple] = []

    def f(u: np.ndarray) -> float:
        x = np.exp(np.clip(u, lo, hi))
        rec = ckpt.get(x)
        if rec is None:
            rec = {"x": [float(v) for v in x], "cost": float(evaluate(x[None, :])["cost"][0])}
            ckpt.add([rec])
        trace.append(ckpt.key(x))
        return float(rec["cost"])

    u0 = np.log(x0)
    simplex = np.vstack([u0] + [u0 + step * np.eye(u0.size)[k] * (1 if u0[k] + step <= hi[k] else -1)
                                for k in range(u0.size)])
    res = minimize(f, u0, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "maxfev": max_evals, "xatol": 1e-4, "fatol": 1e-7})
    x = np.exp(np.clip(res.x, lo, hi))
    return {"x": x, "cost": float(res.fun), "evaluations": len(trace), "keys": set(trace)}


def refined_optimum(rocket: Rocket, scenarios: ScenarioSet, points: int = 10, starts: int = 2,
                    start_within: float = 2.0, polish_budget: int = 400, nm_starts: int = 2, nm_budget: int = 200,
                    cache: str | Path | None = OPTIMUM_DIR, work: str | Path = "out/tune_benchmark",
                    refresh: bool = False, progress: bool = True) -> dict[str, Any]:
    """The best PID (kp, ki, kd) on the tuning objective ``tune`` uses by default (module docstring).

    The dense grid's best ``starts`` points that cost at most ``start_within`` times its best are
    each polished by a pattern search with every poll (:data:`tuners.search.POLLS`), then the best
    ``nm_starts`` distinct ends by Nelder-Mead; the optimum is the lowest cost of all of it. (The
    objective is rugged at the 0.1 % scale of the gains, see :func:`roughness`, so local searches
    stop in different dips: several ends and two methods give a reference no single search owns.)

    Read from the cache when its fingerprint matches the objective's (and ``refresh`` is off),
    otherwise computed (checkpointed under ``work``, so a killed run resumes) and written there.
    Returns the cached document: ``gains``, ``cost`` (tuning split, constraint penalty in),
    ``validation_cost`` (the same objective on the validation episodes: shared cost plus the same
    constraint penalty; ``validation_shared_cost`` without it), the stages and the fingerprint."""
    from rocket_env.jsonio import to_json, write_json
    from tuners.objective import DEFAULT_CONSTRAINTS, Objective
    from tuners.search import POLLS, Checkpoint, grid_search, pattern_search
    from tuners.tune import default_bounds, score

    bounds = default_bounds(rocket, NAMES)
    objective = Objective(rocket, scenarios, names=NAMES, constraints=DEFAULT_CONSTRAINTS)
    fp = fingerprint(objective, bounds)
    settings = {"version": 5, "points": points, "starts": starts, "start_within": start_within, "polls": list(POLLS),
                "polish_budget": polish_budget, "nm_starts": nm_starts, "nm_budget": nm_budget}
    path = None if cache is None else optimum_path(rocket.name, scenarios.name, cache)
    if path is not None and path.is_file() and not refresh:
        doc = json.loads(path.read_text())
        if fingerprint_matches(doc.get("fingerprint", {}), fp) and doc.get("settings") == settings:
            doc["cached"] = str(path)
            return doc
    folder = Path(work) / f"optimum_{_digest(fp)}"
    d = len(NAMES)
    blist = [bounds[n] for n in NAMES]

    memo: dict[tuple, float] = {}  # the stages' checkpoints are separate; a point is flown once across them

    def evaluate(x: np.ndarray) -> dict[str, np.ndarray]:
        keys = [Checkpoint.key(row) for row in x]
        new = [k for k, key in enumerate(keys) if key not in memo]
        if new:
            for k, c in zip(new, objective.evaluate(x[new]).cost, strict=True):
                memo[keys[k]] = float(c)
        return {"cost": np.array([memo[key] for key in keys])}

    t0 = time.perf_counter()
    dense = grid_search(evaluate, blist, points**d, NAMES, folder=folder / "dense", refine=False, points=points,
                        progress=progress)
    seen = {Checkpoint.key(x) for x in dense.x}  # distinct candidates over every stage
    spacing = (np.log([b[1] for b in blist]) - np.log([b[0] for b in blist])) / (points - 1)
    order = np.argsort(dense.cost, kind="stable")
    picked = [int(k) for k in order[:starts] if dense.cost[k] <= start_within * dense.cost[order[0]]]
    polished: list[dict[str, Any]] = []
    for rank, k in enumerate(picked):
        for poll in POLLS:
            h = pattern_search(evaluate, blist, polish_budget, NAMES, dense.x[k], 0.5 * spacing,
                               folder=folder / f"polish_{rank}_{poll}", progress=progress,
                               label=f"polish {rank} {poll}", poll=poll)
            bx, bc = h.best()
            seen.update(Checkpoint.key(x) for x in h.x)
            polished.append({"start": dict(zip(NAMES, dense.x[k], strict=True)), "start_cost": dense.cost[k],
                             "poll": poll, "gains": dict(zip(NAMES, bx.tolist(), strict=True)), "cost": bc,
                             "evaluations": h.n, "wall_time_s": h.wall_s[-1]})
    ends: dict[tuple, dict[str, Any]] = {}
    for p in sorted(polished, key=lambda p: p["cost"]):
        ends.setdefault(Checkpoint.key(list(p["gains"].values())), p)
    nms = []
    for rank, p in enumerate(list(ends.values())[:nm_starts]):
        nm = _nelder_mead(evaluate, blist, np.array([p["gains"][n] for n in NAMES]), folder / f"nelder_mead_{rank}",
                          nm_budget, step=0.05)
        seen.update(nm["keys"])
        nms.append({"start_cost": p["cost"], "gains": dict(zip(NAMES, nm["x"].tolist(), strict=True)),
                    "cost": nm["cost"], "evaluations": nm["evaluations"], "improvement": 1.0 - nm["cost"] / p["cost"]})
    best = min(polished + nms, key=lambda p: p["cost"])
    final_x = np.array([best["gains"][n] for n in NAMES])
    final = objective.evaluate(final_x[None, :])
    gains = dict(zip(NAMES, final_x.tolist(), strict=True))
    val = score(objective, {**objective.fixed, **gains}, split="validation")
    margins = objective.burn_margins(final_x)
    gk = int(np.argmin(dense.cost))
    doc = {
        "rocket": rocket.name, "scenarios": scenarios.name, "gains": gains,
        "cost": float(final.cost[0]), "shared_cost": float(final.shared_cost[0]),
        "constraint_penalty": float(final.penalty[0]),
        "validation_cost": val["cost"] + val["constraint_penalty"], "validation_shared_cost": val["cost"],
        "validation_pass_rate": val["pass_rate"],
        "phase_margin_deg": margins.min_phase_margin_deg, "phase_margin_t_s": margins.min_phase_margin_t_s,
        "gain_margin_db": margins.min_gain_margin_db, "gain_margin_t_s": margins.min_gain_margin_t_s,
        "gain_margin_lower_db": margins.worst_lower_gain_margin_db,
        "gain_margin_lower_t_s": margins.worst_lower_gain_margin_t_s,
        "stable_across_burn": bool(margins.all_stable), "margin_check_times": int(np.asarray(margins.t_s).size),
        "roughness": roughness(objective, final_x),
        "dense_grid": {"points_per_axis": points, "evaluations": dense.n, "wall_time_s": dense.wall_s[-1],
                       "cost": dense.cost[gk], "gains": dict(zip(NAMES, dense.x[gk], strict=True))},
        "polish": polished,
        "nelder_mead": nms,
        "evaluations": len(seen),
        "wall_time_s_this_run": time.perf_counter() - t0,  # small where the checkpoints held the stages
        "settings": settings, "fingerprint": fp, "refresh_command": REFRESH_COMMAND,
    }
    doc = to_json(doc)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, doc, end="\n")
        doc["cached"] = str(path)
    return doc


def roughness(objective: Objective, x: np.ndarray, span: float = ROUGH_SPAN) -> dict[str, Any]:
    """How rugged the objective is at ``x``: the costs of the 3^d - 1 neighbours at +- ``span`` (log
    units) on the tuning and the validation split (constraint penalty in), as the spread
    relative to the cost at ``x``. A gap to the optimum smaller than this spread is noise."""
    d = len(x)
    cube = np.stack(np.meshgrid(*([np.array([-1.0, 0.0, 1.0])] * d), indexing="ij"), axis=-1).reshape(-1, d)
    ring = np.exp(np.log(x) + span * cube[np.any(cube != 0.0, axis=1)])
    out: dict[str, Any] = {"span_log": span, "points": len(ring)}
    for split in ("tune", "validation"):
        c = objective.evaluate(np.vstack([x, ring]), split=split).cost
        rel = c[1:] / c[0] - 1.0
        out[split] = {"cost": float(c[0]), "min_rel": float(rel.min()), "median_rel": float(np.median(rel)),
                      "max_rel": float(rel.max()), "sd_rel": float(np.std(c[1:]) / c[0])}
    return out


def _incumbents(cost: list[float]) -> list[int]:
    """Indices where the best cost so far drops (the first evaluation included)."""
    out, best = [], math.inf
    for k, c in enumerate(cost):
        if c < best:
            out.append(k)
            best = c
    return out


class _Validation:
    """Validation-split costs of gain sets, memoised (the incumbents of several rows meet): the
    objective (constraint penalty in: a gain set that breaks a constraint is not within 2 % of a
    feasible optimum however well it flies) and the shared cost alone (the bench's figure)."""

    def __init__(self, objective: Objective):
        self.objective = objective
        self.done: dict[tuple[float, ...], tuple[float, float]] = {}

    def __call__(self, xs: list[list[float]]) -> list[tuple[float, float]]:
        keys = [tuple(x) for x in xs]
        new = list(dict.fromkeys(k for k in keys if k not in self.done))
        if new:
            ev = self.objective.evaluate(np.array(new), split="validation")
            self.done.update(zip(new, zip(ev.cost.tolist(), ev.shared_cost.tolist(), strict=True), strict=True))
        return [self.done[k] for k in keys]


def _method_row(objective: Objective, hist: SearchHistory, budget: int, opt: dict[str, Any],
                validation: _Validation) -> dict[str, Any]:
    """A search's figures after ``budget`` evaluations against the refined optimum: its best tuning
    cost and that gain set's validation cost, both as a gap to the optimum's, and the evaluations
    until its incumbent came within 2 % of the optimum on either (wall time as first flown)."""
    n = min(budget, hist.n)
    inc = _incumbents(hist.cost[:n])
    val = validation([hist.x[k] for k in inc])
    k = inc[-1]
    t_target, v_target = (1.0 + WITHIN) * opt["cost"], (1.0 + WITHIN) * opt["validation_cost"]
    to_t = next((j + 1 for j in inc if hist.cost[j] <= t_target), None)
    to_v = next((j + 1 for j, v in zip(inc, val, strict=True) if v[0] <= v_target), None)
    return {"evaluations": n, "best_cost": hist.cost[k], "gains": dict(zip(objective.names, hist.x[k], strict=True)),
            "wall_time_s": hist.wall_s[n - 1], "tune_gap": hist.cost[k] / opt["cost"] - 1.0,
            "validation_cost": val[-1][0], "validation_shared_cost": val[-1][1],
            "validation_gap": val[-1][0] / opt["validation_cost"] - 1.0,
            "evaluations_to_2pct": to_t, "evaluations_to_2pct_validation": to_v}


def tuner_benchmark(rocket_name: str | None = None, scenarios: str | None = None, points: int = 10,
                    grid_budget: int = 125, grid_max_budget: int = 600, budget: int = 48,
                    seeds: tuple[int, ...] = (0, 1, 2), polls: tuple[str, ...] = ("staged",),
                    refresh: bool = False, work: str | Path = "out/tune_benchmark",
                    cache: str | Path | None = OPTIMUM_DIR, progress: bool = True,
                    optimum_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The refined optimum (cached) and the grid (one row per pattern ``polls``) and Bayesian
    searches at the bench's budgets against it (module docstring). Every search is checkpointed
    under ``work`` by the objective's fingerprint, so a rerun on an unchanged objective flies
    nothing again. ``optimum_options``: further keywords of :func:`refined_optimum`."""
    from rocket_env.config import load_rocket
    from rocket_env.envs.scenarios import load_scenarios, scenario_path
    from tuners.objective import DEFAULT_CONSTRAINTS, Objective
    from tuners.search import bayes_search, first_grid_points, grid_search
    from tuners.tune import SEED_EXAMPLE, default_bounds

    rocket = load_rocket(rocket_name)
    scen = load_scenarios(scenario_path(scenarios, rocket), rocket=rocket_name)
    opt = refined_optimum(rocket, scen, points=points, cache=cache, work=work, refresh=refresh, progress=progress,
                          **(optimum_options or {}))
    b = default_bounds(rocket, NAMES)
    blist = [b[n] for n in NAMES]
    objective = Objective(rocket, scen, names=NAMES, constraints=DEFAULT_CONSTRAINTS)
    validation = _Validation(objective)
    folder = Path(work) / f"searches_{_digest(opt['fingerprint'])}"

    def evaluate(x: np.ndarray) -> dict[str, np.ndarray]:
        return {"cost": objective.evaluate(x).cost}

    first = first_grid_points(grid_budget, len(NAMES))
    grids = []
    for poll in polls:
        g = grid_search(evaluate, blist, max(grid_budget, grid_max_budget), NAMES, points=first, progress=progress,
                        folder=folder / f"grid_{poll}_first{first}", poll=poll)
        grids.append({"poll": poll, "first_grid_points_per_axis": first, "first_grid_evaluations": first ** len(NAMES),
                      **_method_row(objective, g, grid_budget, opt, validation),
                      "flown_on": {"converged": g.n < max(grid_budget, grid_max_budget),
                                   **_method_row(objective, g, g.n, opt, validation)}})
    runs = []
    for seed in seeds:
        h = bayes_search(evaluate, blist, budget, NAMES, seed=seed, progress=progress,
                         folder=folder / f"bayes_{budget}_seed{seed}")
        runs.append({"seed": seed, **_method_row(objective, h, budget, opt, validation)})
    seed_val = validation([[SEED_EXAMPLE[n] for n in NAMES]])[0][1]
    return {
        "rocket": rocket.name, "scenarios": scen.name, "constraints": dict(objective.constraints), "bounds": b,
        "within": WITHIN, "optimum": {k: v for k, v in opt.items() if k != "fingerprint"},
        "optimum_cache": opt.get("cached"), "grid_budget": grid_budget, "grid_max_budget": grid_max_budget,
        "grid": grids, "bayes_budget": budget, "bayes": runs,
        "bayes_within_2pct_runs": sum(r["evaluations_to_2pct"] is not None for r in runs), "bayes_runs": len(runs),
        "seed_example_validation_shared_cost": seed_val,
    }


def _pct(x: float) -> str:
    return f"{100 * x:+.2f} %"


def format_tuner(res: dict[str, Any]) -> str:
    opt = res["optimum"]
    dg, rough = opt["dense_grid"], opt["roughness"]
    polish = " ".join(f"{p['cost']:.4f} ({p['poll']})" for p in opt["polish"])
    nms = " ".join(f"{p['cost']:.4f}" for p in opt["nelder_mead"])

    def gains(g: dict[str, float]) -> str:
        return " ".join(f"{k} {v:.4g}" for k, v in g.items())

    def to2(n: int | None) -> str:
        return str(n) if n is not None else "never"

    def row(r: dict[str, Any]) -> str:
        broken = " [constraints broken]" if r["validation_cost"] > r["validation_shared_cost"] else ""
        return (f"tuning {r['best_cost']:.4f} ({_pct(r['tune_gap'])}), validation {r['validation_cost']:.4f}{broken} "
                f"({_pct(r['validation_gap'])}); within 2 % after {to2(r['evaluations_to_2pct'])} (tuning), "
                f"{to2(r['evaluations_to_2pct_validation'])} (validation)")

    lines = [
        f"tuner benchmark: {res['rocket']} on {res['scenarios']}, constraints "
        + (", ".join(f"{k} {v:g}" for k, v in res["constraints"].items()) or "none"),
        f"  refined optimum ({opt.get('cached') or 'not cached'}): tuning cost {opt['cost']:.4f}, validation "
        f"{opt['validation_cost']:.4f} at {gains(opt['gains'])}",
        f"    constraint penalty {opt['constraint_penalty']:.4f} of it"
        + (" (the best found breaks a constraint)" if opt["constraint_penalty"] > 0 else "")
        + f"; PM {opt['phase_margin_deg']:.1f} deg at {opt['phase_margin_t_s']:.3g} s, GM "
        f"{opt['gain_margin_db']:+.1f} dB at {opt['gain_margin_t_s']:.3g} s, lower GM "
        f"{opt['gain_margin_lower_db']:+.1f} dB at {opt['gain_margin_lower_t_s']:.3g} s",
        f"    dense grid {dg['points_per_axis']}^3 best {dg['cost']:.4f} ({_pct(dg['cost'] / opt['cost'] - 1)}); "
        f"pattern polish {polish}; Nelder-Mead {nms}; {opt['evaluations']} evaluations",
        f"    roughness (neighbours at +-{rough['span_log']:g} in log gain): tuning sd "
        f"{100 * rough['tune']['sd_rel']:.2f} %"
        f" (min {_pct(rough['tune']['min_rel'])}), validation sd {100 * rough['validation']['sd_rel']:.2f} %"
        f" (min {_pct(rough['validation']['min_rel'])})",
    ]
    for g in res["grid"]:
        f = g["flown_on"]
        lines.append(f"  grid ({g['poll']} poll, {g['first_grid_points_per_axis']}^3 first) at {g['evaluations']}: "
                     + row(g))
        lines.append(f"    flown on to {f['evaluations']}{' (converged)' if f['converged'] else ''}: " + row(f))
    for r in res["bayes"]:
        lines.append(f"  bayes seed {r['seed']} at {r['evaluations']}: " + row(r))
    lines.append(f"  Bayes within 2 % of the refined optimum's tuning cost at {res['bayes_budget']}: "
                 f"{res['bayes_within_2pct_runs']} of {res['bayes_runs']} seeds; seed example validation "
                 f"{res['seed_example_validation_shared_cost']:.4f} (shared cost)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from tuners.search import POLLS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rocket", help="rocket file or built-in name (default: the default TVC rocket)")
    ap.add_argument("--scenarios", help="scenario set (default: the rocket's default set)")
    ap.add_argument("--points", type=int, default=10, help="dense grid points per axis for the refined optimum")
    ap.add_argument("--grid-budget", dest="grid_budget", type=int, default=125, help="the bench's grid budget")
    ap.add_argument("--grid-max-budget", dest="grid_max_budget", type=int, default=600,
                    help="fly the grid search on to this many evaluations to find where it comes within 2 %%")
    ap.add_argument("--budget", type=int, default=48, help="the bench's Bayesian budget")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--grid-poll", dest="grid_poll", nargs="+", default=["staged"], choices=list(POLLS),
                    help="the grid search's pattern polls to compare (one row each)")
    ap.add_argument("--refresh", action="store_true", help="recompute the refined optimum even if its cache matches")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--grid-cache", dest="grid_cache", default="out/tune_benchmark",
                    help="checkpoint folder of every search (reused while the objective is unchanged)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    res = tuner_benchmark(args.rocket, args.scenarios, args.points, args.grid_budget, args.grid_max_budget,
                          args.budget, tuple(args.seeds), tuple(args.grid_poll), refresh=args.refresh,
                          work=args.grid_cache, progress=not args.quiet)
    print(format_tuner(res))
    if args.json:
        from rocket_env.jsonio import to_json, write_json

        write_json(args.json, to_json(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
