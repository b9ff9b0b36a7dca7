"""Benchmark (not a test): PPO on TVCHold-v0 against the seed PID and a grid-tuned PID stand-in.

    python -m experiments.rl_benchmark [--timesteps 1000000] [--out out/rl_benchmark] [--seed 0]
                                       [--config FILE] [--held-out 100] [--json PATH]

1. Grid-tunes the seed PID (a coarse stand-in for the tuners): kp x ki x kd over a grid,
   every candidate flown on the same training seeds in one batched rollout, lowest mean cost wins.
2. Trains PPO with the default config (``agents/configs/ppo_TVCHold-v0.toml``) in
   ``OUT/ppo`` for the largest number of whole rollouts within ``--timesteps`` (or resumes the
   run when it is there and unfinished; reuses it when finished).
3. Scores the final PPO policy, the best-by-evaluation PPO policy (picked on the eval seeds
   20000.., never on the held-out ones), the seed PID and the grid-tuned PID on the held-out
   seeds 10000.. through the same rollout harness and cost.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ENV = "RocketEnv/TVCHold-v0"
SEED_GAINS = {"kp": 0.6, "ki": 0.05, "kd": 0.2}  # the default rocket file's (seed 000's TVC example)
GRID = {"kp": np.round(np.linspace(0.2, 2.0, 10), 3), "ki": np.array([0.0, 0.05, 0.2]),
        "kd": np.round(np.linspace(0.05, 0.6, 12), 3)}
TRAIN_SEEDS = list(range(32))  # PID grid search; the held-out seeds start at 10000


def grid_tune_pid(task: Any, seeds: list[int] = TRAIN_SEEDS) -> dict[str, Any]:
    """The grid point of (kp, ki, kd) with the lowest mean cost on ``seeds`` (all candidates x seeds
    in one batched rollout, per-row gains)."""
    from rocket_env.envs.rollout import rollout
    from rocket_env.flight_computer.controllers import SeedPID

    cands = list(itertools.product(GRID["kp"], GRID["ki"], GRID["kd"]))
    n = len(seeds)
    gains = {k: np.repeat([c[j] for c in cands], n) for j, k in enumerate(("kp", "ki", "kd"))}
    t0 = time.time()
    ro = rollout(task, SeedPID.for_rocket(task.rocket, **gains), seeds * len(cands))
    costs = ro.episode_cost.reshape(len(cands), n).mean(axis=1)
    best = int(np.argmin(costs))
    return {"kp": float(cands[best][0]), "ki": float(cands[best][1]), "kd": float(cands[best][2]),
            "train_mean_cost": float(costs[best]), "candidates": len(cands), "train_seeds": n,
            "wall_s": time.time() - t0}


def _row(name: str, res: dict[str, Any]) -> dict[str, Any]:
    m = res["scenarios"][0]["metrics"]
    return {"controller": name, "mean_cost": res["mean_cost"], "median_cost": res["scenarios"][0]["median_cost"],
            "max_cost": res["scenarios"][0]["max_cost"], "failure_rate": res["failure_rate"],
            "attitude_rmse_deg": math.degrees(m["attitude_rmse_rad"]),
            "max_abs_theta_deg": math.degrees(m["max_abs_theta_rad"]),
            "max_deflection_deg": math.degrees(m["max_deflection_rad"]),
            "time_in_saturation_s": m["time_in_saturation_s"],
            "episode_cost": res["scenarios"][0]["episode_cost"]}


def run_benchmark(timesteps: int = 1_000_000, out: str | Path = "out/rl_benchmark", seed: int = 0,
                  config: str | None = None, held_out: int = 100) -> dict[str, Any]:
    """Run the three steps of the module docstring; returns the figures (also written to OUT/benchmark.json)."""
    from agents.config import load_config
    from agents.evaluate import default_scenarios, evaluate_controller, held_out_seeds
    from agents.policy import PolicyController
    from agents.train import train
    from rocket_env.envs.registration import ENV_KWARGS
    from rocket_env.envs.task import make_task
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.jsonio import write_json

    t_start = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    task = make_task(**ENV_KWARGS["TVCHold-v0"])
    print("grid-tuning the PID stand-in ...", file=sys.stderr, flush=True)
    pid = grid_tune_pid(task)
    print(f"  kp={pid['kp']:g} ki={pid['ki']:g} kd={pid['kd']:g}: mean cost {pid['train_mean_cost']:.4g} on "
          f"{pid['train_seeds']} training seeds ({pid['candidates']} candidates, {pid['wall_s']:.0f} s)",
          file=sys.stderr, flush=True)

    # PPO collects whole rollouts (n_steps x n_envs steps): stay within the budget
    cfg = load_config("ppo", ENV, config, timesteps=timesteps, seed=seed)
    chunk = int(cfg["algo"]["n_steps"]) * int(cfg["run"]["n_envs"])
    timesteps = max(timesteps - timesteps % chunk, chunk)
    run_dir = out / "ppo"
    meta_path = run_dir / "policy.json"
    if meta_path.is_file() and json.loads(meta_path.read_text())["num_timesteps"] >= timesteps:
        print(f"reusing the finished run {run_dir}", file=sys.stderr)
    elif (run_dir / "config.json").is_file():
        train(resume=run_dir, timesteps=timesteps)
    else:
        train("ppo", ENV, timesteps=timesteps, seed=seed, config=config, out=run_dir)
    meta = json.loads(meta_path.read_text())

    held = held_out_seeds(held_out)
    scen = default_scenarios(ENV, seeds=held)
    rows = []
    final = PolicyController.load(run_dir)
    rows.append(_row(f"PPO final ({meta['num_timesteps']:,} steps)", evaluate_controller(final, scen)))
    best_meta = None
    if (run_dir / "best" / "policy.json").is_file():
        best = PolicyController.load(run_dir / "best")
        best_meta = best.meta
        rows.append(_row(f"PPO best-by-eval ({best.meta['num_timesteps']:,} steps)", evaluate_controller(best, scen)))
    rows.append(_row("seed PID (kp=0.6 ki=0.05 kd=0.2)",
                     evaluate_controller(SeedPID.for_rocket(task.rocket, **SEED_GAINS), scen)))
    tuned = SeedPID.for_rocket(task.rocket, kp=pid["kp"], ki=pid["ki"], kd=pid["kd"])
    rows.append(_row(f"grid-tuned PID stand-in (kp={pid['kp']:g} ki={pid['ki']:g} kd={pid['kd']:g})",
                     evaluate_controller(tuned, scen)))
    ref, ref_costs = rows[-1]["mean_cost"], np.array(rows[-1]["episode_cost"])
    for r in rows:
        r["vs_tuned_pid_pct"] = 100.0 * (r["mean_cost"] / ref - 1.0)
        r["episodes_better_than_tuned_pid"] = float(np.mean(np.array(r["episode_cost"]) < ref_costs))
    doc = {
        "env": ENV, "held_out_seeds": [held[0], held[-1]], "timesteps": meta["num_timesteps"],
        "train_wall_s": meta["wall_s"], "pid_grid": pid, "best_eval": (best_meta or {}).get("eval"), "results": rows,
        "target": "PPO mean cost within 10 % of the tuned PID",
        "met": bool(min(r["vs_tuned_pid_pct"] for r in rows if r["controller"].startswith("PPO")) <= 10.0),
        "benchmark_wall_s": time.time() - t_start,
    }
    write_json(out / "benchmark.json", doc)
    return doc


def format_benchmark(doc: dict[str, Any]) -> str:
    """The figures as a text table."""
    lines = [f"PPO on {doc['env']}: {doc['timesteps']:,} steps, {doc['train_wall_s'] / 60:.1f} min training wall time "
             f"(benchmark {doc['benchmark_wall_s'] / 60:.1f} min); held-out seeds "
             f"{doc['held_out_seeds'][0]}..{doc['held_out_seeds'][1]}",
             f"{'controller':<58} {'mean cost':>9} {'median':>7} {'vs tuned':>9} {'fail':>5} {'RMSE deg':>8} "
             f"{'sat s':>6} {'better':>6}"]
    for r in doc["results"]:
        lines.append(f"{r['controller']:<58} {r['mean_cost']:9.4f} {r['median_cost']:7.3f} "
                     f"{r['vs_tuned_pid_pct']:+8.1f}% {100 * r['failure_rate']:4.0f}% {r['attitude_rmse_deg']:8.3f} "
                     f"{r['time_in_saturation_s']:6.3f} {100 * r['episodes_better_than_tuned_pid']:5.0f}%")
    lines.append(f"target ({doc['target']}): {'met' if doc['met'] else 'NOT met'}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.rl_benchmark", description=__doc__.split("\n\n")[0])
    ap.add_argument("--timesteps", type=int, default=1_000_000)
    ap.add_argument("--out", default="out/rl_benchmark")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", help="TOML overriding agents/configs/ppo_TVCHold-v0.toml")
    ap.add_argument("--held-out", type=int, default=100, help="held-out episodes (seeds 10000..)")
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args(argv)
    doc = run_benchmark(args.timesteps, args.out, args.seed, args.config, args.held_out)
    print(format_benchmark(doc))
    if args.json:
        from rocket_env.jsonio import write_json

        write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
