"""Benchmark (not a test): PPO, plain and residual, against the tuned PID and LQR on the same scenarios.

    python -m experiments.rl_benchmark [--seeds 0,1,2] [--timesteps N] [--variants plain,residual]
                                       [--jobs 2] [--out out/rl_benchmark] [--json PATH] [--export-reference]

1. **Baselines.** Tunes the PID and the LQR on the tuning episodes of ``tvc_default`` with the
   Bayesian search and budget ``rocket-env bench`` uses (48 evaluations each, seed 0); the PID's
   result is the residual policies' base (``--residual pid:OUT/tune_pid_bayes/result.json``).
2. **Training.** ``rocket-env train --scenarios tvc_default`` (plain) and the same with
   ``--residual`` for every training seed, ``--jobs`` runs at a time (one core each). A run folder
   that is there is reused when finished and resumed when not, so a killed benchmark loses no
   finished run.
3. **Scoring.** Each run's policy is its ``best/`` (picked on the tuning episodes, never on a
   validation one). Every policy, the PID and the LQR fly the validation episodes of ``tvc_default``,
   of the held-out stress set ``tvc_stress`` and a calm-air check (no wind, no gusts, no
   misalignment, no initial tilt). Per variant: the mean over training seeds with a 95 % t-interval,
   and the issue's targets checked for every seed: mean cost <= the PID's, no failure, no scenario
   above 1.5 x the PID's, calm air <= 0.1, stress mean <= 1.3 x the PID's.
4. **Report.** ``OUT/benchmark.json``, ``OUT/learning_curves.png`` (the tuning-episode cost of
   every run along its training, the PID's and the LQR's as lines) and a markdown table.
   ``--export-reference`` copies one run into ``agents/reference/`` (policy.json + actor.pt): of
   the variant with the most seeds meeting every target (or ``--reference-variant``), the seed
   whose ``best/`` has the lowest tuning-episode cost. It is the policy ``rocket-env bench`` flies
   by default.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

SCENARIOS = "tvc_default"
VARIANTS = ("plain", "residual")
TARGETS = {"max_scenario_ratio": 1.5, "max_calm_cost": 0.1, "max_stress_ratio": 1.3}
CALM_SET = {  # calm air: every classical controller flies it at zero cost
    "name": "calm", "tune_seed0": 0, "validation_seed0": 500_000,
    "scenario": [{"name": "calm air, no misalignment, no initial tilt", "env": "RocketEnv/TVCHold-v0", "episodes": 0,
                  "validation_episodes": 4,
                  "kwargs": {"wind_speed_m_s": 0.0, "gust_sd_m_s": 0.0,
                             "randomize": {"misalignment_deg": [0.0, 0.0]}}}],
}


def t_interval95(values: list[float]) -> tuple[float, float]:
    """(mean, half-width of the two-sided 95 % Student-t interval) of per-seed figures (NaN half-width for one seed)."""
    from scipy.stats import t

    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return float(v.mean()), math.nan
    return float(v.mean()), float(t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


def _baselines(out: Path, progress: bool) -> dict[str, Any]:
    """The Bayesian-tuned PID and LQR (tuned here once, then read back from OUT)."""
    from experiments.bench import tuned_controller
    from experiments.tune_results import read_tune_result
    from rocket_env.config import load_rocket
    from rocket_env.envs.scenarios import load_scenarios

    rocket = load_rocket(None)
    scen = load_scenarios(SCENARIOS)
    found = {}
    for family in ("pid", "lqr"):
        path = out / f"tune_{family}_bayes" / "result.json"
        given = {**read_tune_result(str(path), rocket, family, "bayes"), "_path": str(path)} if path.is_file() else None
        ctrl, info, _ = tuned_controller(rocket, scen, family, "bayes", given, 48, 0, out, progress)
        found[family] = {"controller": ctrl, "info": info, "result": str(path)}
    return found


def _run_dir(out: Path, variant: str, seed: int) -> Path:
    return out / f"{variant}_seed{seed}"


def _train_command(out: Path, variant: str, seed: int, timesteps: int | None, pid_result: str) -> list[str]:
    run = _run_dir(out, variant, seed)
    steps = [] if timesteps is None else ["--timesteps", str(timesteps)]
    if (run / "config.json").is_file() and not _saved_policies(run):
        shutil.rmtree(run)  # killed before its first checkpoint: nothing to resume, start it again
    if (run / "config.json").is_file():
        return [sys.executable, "-m", "experiments.cli", "train", "--resume", str(run), *steps, "--no-progress"]
    cmd = [sys.executable, "-m", "experiments.cli", "train", "--scenarios", SCENARIOS, "--seed", str(seed), *steps,
           "--out", str(run), "--no-progress"]
    if variant == "residual":
        cmd += ["--residual", f"pid:{pid_result}"]
    return cmd


def _saved_policies(run: Path) -> bool:
    """Whether a run folder holds a policy to resume from (its final one or a checkpoint)."""
    return (run / "policy.json").is_file() or any((run / "checkpoints").glob("step_*/policy.json"))


def _finished(run: Path, timesteps: int | None) -> bool:
    """The run is there and has its steps (``timesteps``, else its own config's)."""
    meta, cfg = run / "policy.json", run / "config.json"
    if not (meta.is_file() and cfg.is_file()):
        return False
    want = timesteps if timesteps is not None else int(json.loads(cfg.read_text())["run"]["timesteps"])
    return int(json.loads(meta.read_text()).get("num_timesteps", 0)) >= want


def train_all(out: Path, variants: list[str], seeds: list[int], timesteps: int | None, pid_result: str,
              jobs: int, progress: bool = True) -> None:
    """Train (or resume) every variant x seed run, ``jobs`` processes at a time, each on one core."""
    todo = [(v, s) for v in variants for s in seeds if not _finished(_run_dir(out, v, s), timesteps)]
    env = dict(os.environ, NUMBA_NUM_THREADS="1") if jobs > 1 else dict(os.environ)
    running: list[tuple[str, int, subprocess.Popen, Any]] = []
    from rocket_env.progress import Progress

    bar = Progress(len(todo), "training runs", progress, unit="runs", heartbeat_s=300.0)
    try:
        while todo or running:
            while todo and len(running) < jobs:
                v, s = todo.pop(0)
                log = open(out / f"{v}_seed{s}.log", "a")  # noqa: SIM115 (closed when the run ends)
                bar.write(f"training {v} seed {s} ... (log: {out / f'{v}_seed{s}.log'})")
                p = subprocess.Popen(_train_command(out, v, s, timesteps, pid_result), stdout=log,
                                     stderr=subprocess.STDOUT, env=env)
                running.append((v, s, p, log))
            time.sleep(2.0)
            for item in list(running):
                v, s, p, log = item
                if p.poll() is not None:
                    log.close()
                    running.remove(item)
                    if p.returncode != 0:
                        raise RuntimeError(f"training {v} seed {s} failed (exit {p.returncode}); see "
                                           f"{out / f'{v}_seed{s}.log'}")
                    bar.advance(1, f"{v} seed {s} done")
        bar.close()
    finally:  # a failed run or an interrupt ends the others too (each resumes from its checkpoint next time)
        for _, _, p, log in running:
            p.terminate()
            p.wait()
            log.close()


def _score(ctrl: Any, sets: dict[str, Any]) -> dict[str, Any]:
    from agents.evaluate import evaluate_controller

    res = {name: evaluate_controller(ctrl, sset) for name, sset in sets.items()}
    return {
        "mean_cost": res["main"]["mean_cost"], "failure_rate": res["main"]["failure_rate"],
        "per_scenario": [sc["mean_cost"] for sc in res["main"]["scenarios"]],
        "scenario_names": [sc["name"] for sc in res["main"]["scenarios"]],
        "stress_mean_cost": res["stress"]["mean_cost"], "stress_failure_rate": res["stress"]["failure_rate"],
        "calm_cost": res["calm"]["mean_cost"],
    }


def _ratios(row: dict[str, Any], pid: dict[str, Any]) -> np.ndarray:
    """Per-scenario cost / the PID's (a scenario the PID flies at zero cost: 1 if this one does too, else inf)."""
    a, b = np.asarray(row["per_scenario"], dtype=float), np.asarray(pid["per_scenario"], dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b > 0.0, a / np.where(b > 0.0, b, 1.0), np.where(a > 0.0, np.inf, 1.0))


def _targets(row: dict[str, Any], pid: dict[str, Any]) -> dict[str, bool]:
    ratios = _ratios(row, pid)
    return {
        "mean_cost_le_pid": bool(row["mean_cost"] <= pid["mean_cost"]),
        "no_failures": bool(row["failure_rate"] == 0.0),  # on the default set's validation episodes
        "no_scenario_above_1.5x_pid": bool(np.all(ratios <= TARGETS["max_scenario_ratio"])),
        "calm_le_0.1": bool(row["calm_cost"] <= TARGETS["max_calm_cost"]),
        "stress_le_1.3x_pid": bool(row["stress_mean_cost"] <= TARGETS["max_stress_ratio"] * pid["stress_mean_cost"]),
    }


def _curves(run: Path) -> dict[str, list[float]]:
    import csv

    path = run / "eval.csv"
    if not path.is_file():
        return {"steps": [], "mean_cost": []}
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {"steps": [int(r["total_timesteps"]) for r in rows], "mean_cost": [float(r["mean_cost"]) for r in rows]}


def plot_learning_curves(doc: dict[str, Any], path: Path) -> Path:
    """Tuning-episode cost along training, every run, with the PID's and LQR's on the same episodes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.5), constrained_layout=True)
    ax = fig.subplots()
    colors = {"plain": "tab:blue", "residual": "tab:orange"}
    for run in doc["runs"]:
        c = run["curve"]
        ax.plot(np.asarray(c["steps"]) / 1e6, c["mean_cost"], color=colors.get(run["variant"], "k"), lw=1.0,
                alpha=0.8, label=f"{run['variant']} (seed {run['seed']})")
    for name, style in (("Bayesian-tuned PID", "k--"), ("Bayesian-tuned LQR", "k:")):
        ax.axhline(doc["baselines"][name]["tune_mean_cost"], color="k", ls=style[1:], lw=1.2, label=name)
    ax.set_yscale("log")
    ax.set_xlabel("training steps (millions)")
    ax.set_ylabel("mean cost on the tuning episodes")
    ax.set_title(f"PPO on the {SCENARIOS} mixture: tuning-episode cost during training")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=90)
    return path


def run_benchmark(seeds: list[int], timesteps: int | None, variants: list[str], out: str | Path, jobs: int = 2,
                  progress: bool = True) -> dict[str, Any]:
    """Steps 1-4 of the module docstring; returns the figures (also in OUT/benchmark.json)."""
    from agents.evaluate import evaluate_controller
    from agents.policy import PolicyController
    from experiments.bench_metrics import STRESS_SCENARIOS, resolve_scenarios
    from rocket_env.envs.scenarios import load_scenarios, scenario_set_from_dict
    from rocket_env.jsonio import write_json

    t_start = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = _baselines(out, progress)
    t_train = time.time()
    train_all(out, variants, seeds, timesteps, base["pid"]["result"], jobs, progress)
    train_wall = time.time() - t_train
    sets = {"main": load_scenarios(SCENARIOS), "stress": load_scenarios(resolve_scenarios(STRESS_SCENARIOS)),
            "calm": scenario_set_from_dict(CALM_SET, source="rl_benchmark calm check")}
    baselines = {}
    for name, fam in (("Bayesian-tuned PID", "pid"), ("Bayesian-tuned LQR", "lqr")):
        row = _score(base[fam]["controller"], sets)
        row["tune_mean_cost"] = evaluate_controller(base[fam]["controller"], sets["main"], split="tune")["mean_cost"]
        row["parameters"] = base[fam]["info"]["parameters"]
        baselines[name] = row
    pid = baselines["Bayesian-tuned PID"]
    runs = []
    for v in variants:
        for s in seeds:
            run = _run_dir(out, v, s)
            pol = run / "best" if (run / "best" / "policy.json").is_file() else run
            pc = PolicyController.load(pol)
            row = _score(pc, sets)
            final = _score(PolicyController.load(run), sets) if pol != run else row
            meta = json.loads((run / "policy.json").read_text())
            runs.append({"variant": v, "seed": s, "policy": str(pol), "selected_at_steps": pc.meta.get("num_timesteps"),
                         "selected_tune_cost": (pc.meta.get("eval") or {}).get("mean_cost", math.inf),
                         "num_timesteps": meta["num_timesteps"], "train_wall_s": meta.get("wall_s"), **row,
                         "final": {k: final[k] for k in ("mean_cost", "failure_rate", "stress_mean_cost",
                                                         "calm_cost")},
                         "targets": _targets(row, pid), "curve": _curves(run)})
    summary = {}
    for v in variants:
        rs = [r for r in runs if r["variant"] == v]
        m, h = t_interval95([r["mean_cost"] for r in rs])
        sm, sh = t_interval95([r["stress_mean_cost"] for r in rs])
        summary[v] = {"seeds": len(rs), "mean_cost": m, "ci95": h, "stress_mean_cost": sm, "stress_ci95": sh,
                      "failure_rate_max": max(r["failure_rate"] for r in rs),
                      "calm_cost_max": max(r["calm_cost"] for r in rs),
                      "seeds_meeting_every_target": sum(all(r["targets"].values()) for r in rs),
                      "train_wall_s_mean": float(np.mean([r["train_wall_s"] or math.nan for r in rs]))}
    doc = {"scenarios": SCENARIOS, "stress": STRESS_SCENARIOS, "timesteps": timesteps, "seeds": seeds,
           "variants": variants, "targets": TARGETS, "baselines": baselines, "runs": runs, "summary": summary,
           "train_wall_s": train_wall, "benchmark_wall_s": time.time() - t_start,
           "load_average": list(os.getloadavg())}
    doc["plots"] = [str(plot_learning_curves(doc, out / "learning_curves.png"))]
    doc["table_markdown"] = markdown_table(doc)
    write_json(out / "benchmark.json", doc)
    return doc


def markdown_table(doc: dict[str, Any]) -> str:
    """The README's table: baselines, then each variant's mean over seeds (95 % t-interval) and every seed."""
    pid = doc["baselines"]["Bayesian-tuned PID"]
    lines = ["| controller | mean cost (validation) | failures | worst scenario / PID | stress mean (x PID) | "
             "calm air | targets met |", "|---|---|---|---|---|---|---|"]
    for name, b in doc["baselines"].items():
        ratio = float(np.max(_ratios(b, pid)))
        lines.append(f"| {name} | {b['mean_cost']:.3f} | {100 * b['failure_rate']:.0f} % | {ratio:.2f} | "
                     f"{b['stress_mean_cost']:.2f} ({b['stress_mean_cost'] / pid['stress_mean_cost']:.2f}) | "
                     f"{b['calm_cost']:.3f} | |")
    for v, s in doc["summary"].items():
        lines.append(f"| **PPO {v}**, mean of {s['seeds']} seeds | {s['mean_cost']:.3f} +- {s['ci95']:.3f} | "
                     f"<= {100 * s['failure_rate_max']:.0f} % | | "
                     f"{s['stress_mean_cost']:.2f} +- {s['stress_ci95']:.2f} "
                     f"({s['stress_mean_cost'] / pid['stress_mean_cost']:.2f}) | <= {s['calm_cost_max']:.3f} | "
                     f"{s['seeds_meeting_every_target']} of {s['seeds']} seeds |")
        for r in (r for r in doc["runs"] if r["variant"] == v):
            ratio = float(np.max(_ratios(r, pid)))
            missed = [k for k, ok in r["targets"].items() if not ok]
            lines.append(f"| PPO {v}, seed {r['seed']} | {r['mean_cost']:.3f} | {100 * r['failure_rate']:.1f} % | "
                         f"{ratio:.2f} | {r['stress_mean_cost']:.2f} "
                         f"({r['stress_mean_cost'] / pid['stress_mean_cost']:.2f})"
                         f" | {r['calm_cost']:.3f} | {'all' if not missed else 'missed: ' + ', '.join(missed)} |")
    return "\n".join(lines)


def reference_choice(doc: dict[str, Any], variant: str | None = None) -> dict[str, Any]:
    """The run to ship: of ``variant`` (None: the variant with the most seeds meeting every target,
    the first listed on a tie), the seed whose ``best/`` has the lowest tuning-episode cost (picked
    on the tuning episodes, as ``best/`` itself: never on a validation one)."""
    if variant is None:
        variant = max(doc["variants"], key=lambda v: (doc["summary"][v]["seeds_meeting_every_target"],
                                                      -doc["variants"].index(v)))
    runs = [r for r in doc["runs"] if r["variant"] == variant]
    if not runs:
        raise ValueError(f"--reference-variant {variant}: not benchmarked here (--variants "
                         f"{','.join(doc['variants'])})")
    return min(runs, key=lambda r: r["selected_tune_cost"])


def export_reference(doc: dict[str, Any], variant: str | None, dest: Path | None = None) -> Path:
    """Copy the run :func:`reference_choice` picks into ``dest/tvc_default_{variant}/``: policy.json
    (with how it was made, ``reference``) and actor.pt only (no training state, nothing that loads
    as code); ``dest`` None: the package's ``agents/reference/``, replacing the policy shipped there
    (the new folder is complete before the old one goes)."""
    from agents.policy import REFERENCE_DIR
    from rocket_env.jsonio import write_json

    dest = REFERENCE_DIR if dest is None else dest
    run = reference_choice(doc, variant)
    variant = run["variant"]
    target = dest / f"{SCENARIOS}_{variant}"
    tmp = dest / f".tmp_{target.name}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    shutil.copy2(Path(run["policy"]) / "actor.pt", tmp / "actor.pt")
    meta = json.loads((Path(run["policy"]) / "policy.json").read_text())
    cmd = f"rocket-env train --scenarios {SCENARIOS} --seed {run['seed']}"
    if variant == "residual":
        cmd += " --residual pid:TUNE_RESULT.json (the Bayesian-tuned PID: rocket-env tune --method bayes --budget 48)"
    meta["reference"] = {  # how it was made: what bench reports and the README quotes
        "command": cmd, "variant": variant, "seed": run["seed"], "run_timesteps": run["num_timesteps"],
        "selected_at_steps": run["selected_at_steps"], "selected_on": "the tuning episodes of " + SCENARIOS,
        "selected_tune_cost": run["selected_tune_cost"], "train_wall_s": run["train_wall_s"],
        "validation_mean_cost": run["mean_cost"], "stress_mean_cost": run["stress_mean_cost"]}
    write_json(tmp / "policy.json", meta, end="\n")
    old = dest / f".old_{target.name}"
    shutil.rmtree(old, ignore_errors=True)
    if target.exists():
        os.replace(target, old)
    os.replace(tmp, target)
    shutil.rmtree(old, ignore_errors=True)
    for other in dest.glob(f"{SCENARIOS}_*"):  # one reference policy per scenario set
        if other != target:
            shutil.rmtree(other)
    return target


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.rl_benchmark", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2", help="training seeds (default 0,1,2)")
    ap.add_argument("--timesteps", type=int, help="steps per run (default: each variant's config: plain 2M, "
                    "residual 1M)")
    ap.add_argument("--variants", default="plain,residual")
    ap.add_argument("--jobs", type=int, default=2, help="training runs at a time, one core each (default 2)")
    ap.add_argument("--out", default="out/rl_benchmark")
    ap.add_argument("--json", help="also write the figures here")
    ap.add_argument("--export-reference", action="store_true", help="copy the seed-0 policy into agents/reference/")
    ap.add_argument("--reference-variant", choices=VARIANTS,
                    help="which variant to export (default: see the docstring)")
    args = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--seeds {args.seeds!r}; allowed: integers separated by commas (e.g. 0,1,2)")
    variants = [v for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not seeds or args.jobs < 1:
        ap.error(f"--variants {args.variants!r} / --seeds {args.seeds!r} / --jobs {args.jobs}; allowed: "
                 f"{', '.join(VARIANTS)}, integers, jobs >= 1")
    if args.reference_variant and args.reference_variant not in variants:
        ap.error(f"--reference-variant {args.reference_variant}; allowed: one of --variants {args.variants}")
    doc = run_benchmark(seeds, args.timesteps, variants, args.out, args.jobs)
    print(doc["table_markdown"])
    print(f"training {doc['train_wall_s'] / 60:.1f} min, benchmark {doc['benchmark_wall_s'] / 60:.1f} min "
          f"(load average {doc['load_average'][0]:.2f})")
    if args.export_reference:
        print(f"reference policy: {export_reference(doc, args.reference_variant)}")
    if args.json:
        from rocket_env.jsonio import write_json

        write_json(args.json, doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
