"""``rocket-env train`` and ``rocket-env evaluate``: stable-baselines3 agents.

torch and SB3 are imported only when a command runs, so ``rocket-env --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from rocket_env.jsonio import to_json, write_json

TRUST_PICKLE_HELP = ("accept a policy folder (for --resume: a run folder) in the old pickle-based format (model.zip, "
                     "vecnormalize.pkl): loading a pickle can run any code, so only for a folder you trust")


def _seed_list(text: str) -> list[int]:
    """``A..B`` (inclusive) or ``A,B,C``."""
    try:
        if ".." in text:
            a, b = (int(x) for x in text.split(".."))
            seeds = list(range(a, b + 1))
        else:
            seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--seeds {text!r}; allowed: A..B (inclusive) or A,B,C (integers >= 0)") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds {text!r}; allowed: A..B (inclusive) or A,B,C (integers >= 0)")
    return seeds


def residual_table(text: str, scale: float | None, rocket) -> dict[str, object]:
    """The ``[residual]`` table of ``--residual pid[:TUNE_RESULT.json]`` (and ``--residual-scale``):
    the rocket file's PID, or the PID gains of a tune result checked against the training ``rocket``."""
    from agents.residual import DEFAULT_SCALE, residual_from_tune_result

    kind, colon, path = text.partition(":")
    if kind != "pid" or (colon and not path):
        raise ValueError(f"--residual {text!r}; allowed: pid (the rocket file's PID) or pid:TUNE_RESULT.json")
    table: dict[str, object] = {"base": "pid"}
    if path:
        from experiments.tune_results import read_tune_result

        doc = read_tune_result(path, rocket, "pid")
        table = residual_from_tune_result(doc, path, DEFAULT_SCALE).as_table()
        del table["scale"]  # the config's (or --residual-scale's)
    if scale is not None:
        if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
            raise ValueError(f"--residual-scale {scale!r}; allowed: a number > 0 and <= 1 (a fraction of full travel)")
        table["scale"] = scale
    return table


def _training_rocket(args: argparse.Namespace):
    """The rocket the run trains (its env's or scenario set's, with --config's [env] / [run] scenarios)."""
    from agents.config import load_config
    from agents.train import training_setup

    cfg = load_config(args.algo or "ppo", args.env or "RocketEnv/TVCHold-v0", args.config, scenarios=args.scenarios,
                      rocket_overrides=args.set)
    return training_setup(cfg)[0].rocket


def cmd_train(args: argparse.Namespace) -> int:
    from agents.train import train

    if args.residual_scale is not None and not args.residual:
        raise ValueError("--residual-scale needs --residual pid[:TUNE_RESULT.json]")
    residual = residual_table(args.residual, args.residual_scale, _training_rocket(args)) if args.residual else None
    res = train(args.algo, args.env, timesteps=args.timesteps, n_envs=args.n_envs, seed=args.seed,
                config=args.config, out=args.out, resume=args.resume, progress=not args.no_progress,
                verbose=1 if args.verbose else 0, scenarios=args.scenarios, residual=residual,
                trust_pickle=args.trust_pickle, rocket_overrides=args.set)
    run = res.config["run"]
    what = f"the scenario mixture of {run['scenarios']}" if run.get("scenarios") else run["env"]
    kind = " (residual on its PID)" if res.config.get("residual") else ""
    print(f"trained     : {run['algo']}{kind} on {what}, {res.num_timesteps:,} steps ({res.wall_s:.1f} s this call)")
    print(f"run folder  : {res.run_dir}  (policy.json + actor.pt: the policy; training.pt/.json"
          f"{', replay_buffer.npz' if run['algo'] == 'sac' else ''}: for --resume; config.json/.toml, progress.csv)")
    if res.best_eval:
        b = res.best_eval
        print(f"best eval   : mean cost {b['mean_cost']:.4g}, failure rate {b['failure_rate']:.3g} at "
              f"{b['num_timesteps']:,} steps -> {res.run_dir / 'best'}")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from agents.evaluate import evaluate

    seeds = _seed_list(args.seeds) if args.seeds else None
    res = evaluate(args.policy, args.scenarios, seeds, trust_pickle=args.trust_pickle)
    print(f"policy      : {res['policy']} ({res['algo']}, {res['num_timesteps']:,} steps, {res['env']})")
    for sc in res["scenarios"]:
        m = sc["metrics"]
        print(f"  {sc['name']:<16}: {sc['n_episodes']} episodes, mean cost {sc['mean_cost']:.4g} (median "
              f"{sc['median_cost']:.4g}), failures {100 * sc['failure_rate']:.1f} %, attitude RMSE "
              f"{math.degrees(m['attitude_rmse_rad']):.3f} deg, max deflection "
              f"{math.degrees(m['max_deflection_rad']):.2f} deg, saturated {m['time_in_saturation_s']:.3f} s")
    print(f"mean_cost   : {res['mean_cost']:.6g} over {res['n_episodes']} episodes, failure rate "
          f"{res['failure_rate']:.3g}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        write_json(args.json, to_json(res))
        print(f"json        : {args.json}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``evaluate`` to the ``rocket-env`` parser."""
    tr = sub.add_parser("train", help="train a PPO or SAC attitude controller (stable-baselines3)")
    tr.add_argument("--algo", choices=("ppo", "sac"), default=None, help="algorithm (default ppo)")
    tr.add_argument("--env", default=None, help="env id, e.g. RocketEnv/TVCHold-v0 (the default)")
    tr.add_argument("--timesteps", type=int, help="total env steps (default: the config's)")
    tr.add_argument("--n-envs", dest="n_envs", type=int, help="rockets stepped at once (default: the config's)")
    tr.add_argument("--seed", type=int, help="seed of the env rows and the networks (default: the config's)")
    tr.add_argument("--config", metavar="FILE", help="TOML file overriding agents/configs/{algo}_{env}.toml")
    tr.add_argument("--out", metavar="DIR", help="run folder (default out/agents/{algo}_{env}_seed{seed})")
    tr.add_argument("--resume", metavar="DIR", help="continue a run from its newest checkpoint")
    tr.add_argument("--scenarios", metavar="NAME|FILE", help="train on a scenario set's mixture (e.g. tvc_default: "
                    "its scenarios with tuning episodes, weighted as the set weighs them, never a validation seed) "
                    "instead of one --env")
    tr.add_argument("--residual", metavar="pid[:TUNE_RESULT.json]", help="residual RL: the action adds a bounded "
                    "correction to this PID's command (the rocket file's gains, or a tune result's)")
    tr.add_argument("--residual-scale", dest="residual_scale", type=float, metavar="FRACTION",
                    help="the correction's bound, a fraction of full travel (default 0.2)")
    tr.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                    help="override a rocket-file field of the env's rocket, or of every scenario's (e.g. "
                    "aero.model=extended); saved with the policy")
    tr.add_argument("--trust-pickle", dest="trust_pickle", action="store_true", help=TRUST_PICKLE_HELP)
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.add_argument("--verbose", action="store_true", help="print SB3's log table at every update")
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("evaluate", help="score a trained policy: mean cost and the standard metrics")
    ev.add_argument("--policy", required=True, metavar="DIR", help="run folder, checkpoint folder or best/")
    ev.add_argument("--scenarios", metavar="FILE", help="scenario file or built-in set, as for tune and bench: its "
                    "validation episodes are flown (default: the set it trained on, else its training env on the "
                    "held-out seeds 10000..10099)")
    ev.add_argument("--seeds", metavar="A..B", help="seeds for the training env instead of 10000..10099")
    ev.add_argument("--json", metavar="PATH", help="write the summary (mean_cost, failure_rate, metrics) as JSON")
    ev.add_argument("--trust-pickle", dest="trust_pickle", action="store_true", help=TRUST_PICKLE_HELP)
    ev.set_defaults(func=cmd_evaluate)
