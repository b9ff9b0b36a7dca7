"""Tuner benchmark: does the Bayesian tuner reach within 2 % of the dense grid's best
cost with at most 10 % of the grid's evaluations? Both on the default rocket's scenario set
(tuning split), measured in one run; prints the figures and optionally writes them as JSON.

    python -m experiments.tune_benchmark [--points 10] [--budget 100] [--seeds 0 1 2] [--json PATH]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np


def tuner_benchmark(points: int = 10, budget: int = 100, seeds: tuple[int, ...] = (0, 1, 2),
                    scenarios: str | None = None, progress: bool = True, grid_cache: str | None = None) -> dict:
    """``grid_cache``: a folder for the dense grid's checkpoint, so that a rerun does not fly it again."""
    from rocket_env.config import load_rocket
    from rocket_env.envs.scenarios import load_scenarios, scenario_path
    from tuners.objective import Objective
    from tuners.search import bayes_search, grid_search
    from tuners.tune import default_bounds

    rocket = load_rocket(None)
    scen = load_scenarios(scenario_path(scenarios, rocket))
    names = ("kp", "ki", "kd")
    b = default_bounds(rocket, names)
    bounds = [b[n] for n in names]
    objective = Objective(rocket, scen, names=names)

    def evaluate(x: np.ndarray) -> dict[str, np.ndarray]:
        return {"cost": objective.evaluate(x).cost}

    t0 = time.perf_counter()
    grid = grid_search(evaluate, bounds, points ** len(names), names, refine=False, points=points, progress=progress,
                       folder=grid_cache)
    grid_wall = time.perf_counter() - t0
    gx, gc = grid.best()
    runs: list[dict[str, Any]] = []
    for seed in seeds:
        t0 = time.perf_counter()
        h = bayes_search(evaluate, bounds, budget, names, seed=seed, progress=progress)
        wall = time.perf_counter() - t0
        bx, bc = h.best()
        best = h.best_so_far()
        within = np.flatnonzero(best <= 1.02 * gc)
        runs.append({"seed": seed, "best_cost": bc, "gains": dict(zip(names, bx.tolist(), strict=True)),
                     "evaluations": h.n, "wall_time_s": wall, "gap_to_grid": bc / gc - 1.0,
                     "evaluations_to_2pct": int(within[0]) + 1 if within.size else None})
    ok = [r for r in runs if r["gap_to_grid"] <= 0.02 and r["evaluations"] <= 0.1 * grid.n]
    return {
        "scenarios": scen.name, "grid_points_per_axis": points, "grid_evaluations": grid.n,
        "grid_best_cost": gc, "grid_gains": dict(zip(names, gx.tolist(), strict=True)), "grid_wall_time_s": grid_wall,
        "bayes": runs, "bayes_budget": budget, "bayes_within_2pct_runs": len(ok), "bayes_runs": len(runs),
        "bounds": b,
    }


def format_tuner(res: dict) -> str:
    lines = [f"tuner benchmark on {res['scenarios']} (tuning split)",
             f"  dense grid {res['grid_points_per_axis']}^3: {res['grid_evaluations']} evaluations, "
             f"{res['grid_wall_time_s']:.0f} s, best cost {res['grid_best_cost']:.4f} at "
             + " ".join(f"{k} {v:.4g}" for k, v in res["grid_gains"].items())]
    for r in res["bayes"]:
        to2 = r["evaluations_to_2pct"]
        share = 100 * r["evaluations"] / res["grid_evaluations"]
        lines.append(f"  bayes seed {r['seed']}: {r['evaluations']} evaluations ({share:.0f} %"
                     f" of the grid), {r['wall_time_s']:.0f} s, best {r['best_cost']:.4f} "
                     f"({100 * r['gap_to_grid']:+.2f} % vs grid; within 2 % after {to2 if to2 else 'never'})")
    lines.append(f"  within 2 % of the grid with <= 10 % of its evaluations: {res['bayes_within_2pct_runs']} of "
                 f"{res['bayes_runs']} seeds")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10)
    ap.add_argument("--budget", type=int, default=100)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--scenarios")
    ap.add_argument("--json")
    ap.add_argument("--grid-cache", dest="grid_cache", help="checkpoint folder for the dense grid (reused if there)")
    args = ap.parse_args(argv)
    res = tuner_benchmark(args.points, args.budget, tuple(args.seeds), args.scenarios, grid_cache=args.grid_cache)
    print(format_tuner(res))
    if args.json:
        from rocket_env.jsonio import write_json

        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
