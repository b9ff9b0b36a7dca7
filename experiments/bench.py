"""``rocket-env bench``: every controller on the same scenarios, seeds and cost.

Flies, on the validation episodes of one scenario set: the seed's example PID gains, the
grid-tuned PID, the Bayesian-tuned PID (both tuned here on the tuning episodes, or read from tune
results), the scheduled LQR, the robust LMI gain and, when one is given, a trained RL policy.
Prints a markdown table (mean cost with a 95 % confidence interval, failure rate, attitude RMSE,
max deflection, time in saturation, overshoot, settling time), writes it with a JSON of the same
figures, and plots the responses per scenario and the cost distributions.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.jsonio import to_json, write_json


def _summary(name: str, ro, scen, index: np.ndarray, extra: dict[str, Any]) -> dict[str, Any]:
    """One table row from a validation rollout: scenario-weighted mean cost with its 95 % CI."""
    from rocket_env.envs.scenarios import weighted_score_ci95

    ms = ro.all_metrics()
    cost = ro.episode_cost
    s = len(scen.scenarios)
    means, var = np.zeros(s), np.zeros(s)
    per = []
    for k, sc in enumerate(scen.scenarios):
        c = cost[index == k]
        means[k] = c.mean()
        var[k] = c.var(ddof=1) / c.size if c.size > 1 else 0.0
        rows = np.flatnonzero(index == k)
        per.append({"name": sc.name, "cost": float(means[k]), "failure_rate": float(np.mean(ro.failed[rows])),
                    "episodes": int(rows.size)})
    mean, half = weighted_score_ci95(means, var, scen.weights)

    def avg(key: str) -> float:
        vals = np.array([m[key] for m in ms], dtype=float)
        ok = np.isfinite(vals)
        return float(np.mean(vals[ok])) if np.any(ok) else math.nan

    return {
        "name": name, "available": True, "mean_cost": mean, "cost_ci95": [mean - half, mean + half],
        "failure_rate": float(np.mean(ro.failed)), "attitude_rmse_rad": avg("attitude_rmse_rad"),
        "max_deflection_rad": avg("max_deflection_rad"), "time_in_saturation_s": avg("time_in_saturation_s"),
        "overshoot_pct": avg("overshoot_pct"), "settling_time_s": avg("settling_time_s"),
        "rise_time_s": avg("rise_time_s"), "episodes": int(ro.n), "scenarios": per,
        "episode_costs": cost.tolist(), **extra,
    }


def run_bench(
    rocket_name: str | None = None,
    scenarios_file: str | None = None,
    grid_result: str | None = None,
    bayes_result: str | None = None,
    policy: str | None = None,
    grid_budget: int = 125,
    bayes_budget: int = 48,
    out: str | Path = "out/bench",
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    from rocket_env.config import load_rocket
    from rocket_env.envs.rollout import rollout
    from rocket_env.envs.scenarios import load_scenarios, scenario_path
    from rocket_env.flight_computer.controllers import SeedPID
    from tuners.lqr import design_lqr
    from tuners.robust import design_robust
    from tuners.tune import SEED_EXAMPLE, tune, write_result

    t_start = time.perf_counter()
    rocket = load_rocket(rocket_name)
    scen_path = scenario_path(scenarios_file, rocket)
    scen = load_scenarios(scen_path, rocket=rocket_name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tasks, seeds, scenario_of_row = scen.rows("validation")
    index = np.asarray(scenario_of_row)

    def fly(ctrl):
        return rollout(tasks[0], ctrl, seeds, tasks=tasks)

    controllers: list[tuple[str, Any, dict[str, Any]]] = []
    cfg = rocket.controller
    base = {"kp": SEED_EXAMPLE["kp"], "ki": SEED_EXAMPLE["ki"], "kd": SEED_EXAMPLE["kd"], "k_damping": cfg.k_damping}
    controllers.append(("seed example PID", SeedPID.for_rocket(rocket, **base), {"gains": base}))
    timings: dict[str, float] = {}
    for method, given, budget in (("grid", grid_result, grid_budget), ("bayes", bayes_result, bayes_budget)):
        t0 = time.perf_counter()
        if given:
            doc = json.loads(Path(given).read_text())
            gains = {k: float(doc["gains"][k]) for k in ("kp", "ki", "kd", "k_damping")}
            info = {"gains": gains, "source": str(given), "evaluations": doc.get("evaluations")}
        else:
            res = tune(rocket, scen, method=method, budget=budget, seed=seed, folder=out / f"tune_{method}",
                       progress=progress)
            write_result(res, out / f"tune_{method}" / "result.json")
            gains = {k: res["gains"][k] for k in ("kp", "ki", "kd", "k_damping")}
            info = {"gains": gains, "evaluations": res["evaluations"], "tune_wall_time_s": res["wall_time_s"],
                    "source": str(out / f"tune_{method}" / "result.json")}
        timings[f"tune_{method}_s"] = time.perf_counter() - t0
        label = "grid-tuned PID" if method == "grid" else "Bayesian-tuned PID"
        controllers.append((label, SeedPID.for_rocket(rocket, **gains), info))
    t0 = time.perf_counter()
    sched = design_lqr(rocket)
    controllers.append(("scheduled LQR", sched.controller(),
                        {"design": sched.meta, "schedule_points": len(sched.times_s)}))
    timings["lqr_design_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    robust = design_robust(rocket)
    timings["robust_design_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    rollouts: dict[str, Any] = {}
    for name, ctrl, info in controllers:
        ro = fly(ctrl)
        rollouts[name] = ro
        rows.append(_summary(name, ro, scen, index, info))
    if robust.feasible:
        ro = fly(robust.controller())
        rollouts["robust LMI gain"] = ro
        rows.append(_summary("robust LMI gain", ro, scen, index, {"design": robust.as_dict()}))
    else:
        rows.append({"name": "robust LMI gain", "available": False, "why": f"LMIs infeasible ({robust.status})"})
    if policy:
        from agents.policy import PolicyController

        pc = PolicyController.load(policy)
        ro = fly(pc)
        rollouts["RL policy"] = ro
        rows.append(_summary("RL policy", ro, scen, index, {"source": str(policy), **pc.meta}))
    else:
        rows.append({"name": "RL policy", "available": False,
                     "why": "no trained policy given (train one with rocket-env train, then bench --policy DIR)"})
    timings["validation_flights_s"] = time.perf_counter() - t0  # every controller's flights and their figures
    doc = {
        "rocket": rocket.name, "scenarios": scen.name, "scenario_file": str(scen_path),
        "scenario_list": scen.describe(), "validation_episodes": len(seeds), "controllers": rows,
        "timings_s": timings,
    }
    t0 = time.perf_counter()
    from experiments.bench_plots import plot_costs, plot_responses

    doc["plots"] = [str(plot_responses(rollouts, scen, out / "responses.png")),
                    str(plot_costs(rows, out / "costs.png"))]
    timings["plots_s"] = time.perf_counter() - t0
    doc["table_markdown"] = markdown_table(rows)
    doc["wall_time_s"] = time.perf_counter() - t_start  # the whole run, plots included
    return doc


PHASES = (("tune_grid_s", "tuning grid"), ("tune_bayes_s", "tuning Bayesian"), ("lqr_design_s", "LQR design"),
          ("robust_design_s", "robust design"), ("validation_flights_s", "validation flights"), ("plots_s", "plots"))


def format_timings(doc: dict[str, Any]) -> str:
    """One line: the run's wall time and each phase's (s), from ``doc["timings_s"]``."""
    t = doc["timings_s"]
    parts = ", ".join(f"{label} {t[key]:.1f} s" for key, label in PHASES if key in t)
    return f"wall time {doc['wall_time_s']:.0f} s: {parts}"


def _deg(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{math.degrees(x):.2f}"


def _num(x: float, fmt: str = "{:.2f}") -> str:
    return "-" if x is None or not math.isfinite(x) else fmt.format(x)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = ("| controller | mean cost (95 % CI) | failures | attitude RMSE (deg) | max deflection (deg) | "
            "saturated (s) | overshoot (%) | settling (s) |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        if not r.get("available", True):
            lines.append(f"| {r['name']} | n/a: {r['why']} | | | | | | |")
            continue
        lo, hi = r["cost_ci95"]
        lines.append(
            f"| {r['name']} | {r['mean_cost']:.3f} ({lo:.3f}-{hi:.3f}) | {100 * r['failure_rate']:.1f} % | "
            f"{_deg(r['attitude_rmse_rad'])} | {_deg(r['max_deflection_rad'])} | {_num(r['time_in_saturation_s'])} | "
            f"{_num(r['overshoot_pct'], '{:.1f}')} | {_num(r['settling_time_s'])} |")
    return "\n".join(lines)


def scenario_table(rows: list[dict[str, Any]]) -> str:
    avail = [r for r in rows if r.get("available", True)]
    names = [s["name"] for s in avail[0]["scenarios"]]
    lines = ["| controller | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    for r in avail:
        lines.append(f"| {r['name']} | " + " | ".join(f"{s['cost']:.3f}" for s in r["scenarios"]) + " |")
    return "\n".join(lines)


def cmd_bench(args: argparse.Namespace) -> int:
    doc = run_bench(args.rocket, args.scenarios, args.grid_result, args.bayes_result, args.policy,
                    grid_budget=args.grid_budget, bayes_budget=args.bayes_budget, out=args.out, seed=args.seed,
                    progress=not args.quiet)
    rows = doc["controllers"]
    print(f"\n{doc['rocket']} on {doc['scenarios']}: {doc['validation_episodes']} validation episodes "
          "(seeds never used for tuning), same seeds for every controller\n")
    for r in rows:
        if r.get("available", True) and "gains" in r:
            g = r["gains"]
            print(f"  {r['name']:<20s} kp {g['kp']:.4g}  ki {g['ki']:.4g}  kd {g['kd']:.4g}  (rad in, rad out, "
                  "before the reduction)")
    print()
    print(doc["table_markdown"])
    print("\nper scenario (mean cost):\n")
    print(scenario_table(rows))
    out = Path(args.out)
    (out / "table.md").write_text(doc["table_markdown"] + "\n\n" + scenario_table(rows) + "\n")
    json_path = Path(args.json) if args.json else out / "bench.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    write_json(json_path, to_json(doc))
    print(f"\ntable: {out / 'table.md'}   json: {json_path}   plots: {', '.join(doc['plots'])}")
    print(format_timings(doc))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="tune the PID and compare every controller on the same scenarios")
    p.add_argument("rocket", nargs="?", default=None, help="rocket .toml file or built-in name (default: tvc)")
    p.add_argument("--scenarios", metavar="FILE", help="scenario file or built-in set (default: the rocket's)")
    p.add_argument("--grid-result", dest="grid_result", metavar="JSON", help="use this grid tune result")
    p.add_argument("--bayes-result", dest="bayes_result", metavar="JSON", help="use this Bayesian tune result")
    p.add_argument("--grid-budget", dest="grid_budget", type=int, default=125, help="grid evaluations (default 125)")
    p.add_argument("--bayes-budget", dest="bayes_budget", type=int, default=48,
                   help="Bayesian evaluations (default 48)")
    p.add_argument("--policy", metavar="DIR", help="a trained RL policy (rocket-env train's run folder)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/bench", help="folder for table.md, bench.json, plots and the tunes")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_bench)
