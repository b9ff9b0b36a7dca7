"""Tune the default TVC rocket's PID through the Python API (the ``tuners`` package).

A Bayesian search over kp, ki and kd on a built-in scenario set, scored by the shared cost with
the stability-margin constraints along the burn, as ``rocket-env tune`` does; prints the gains,
the cost and the margins (16 evaluations on tvc_default: about 5 s of search on two idle cores).
``--budget`` is the small-budget flag (evaluations; the CLI's default is 48).

    python examples/tune_pid.py [--scenarios tvc_default] [--budget 16] [--method bayes|grid] [--seed 0]
"""

from __future__ import annotations

import argparse

from rocket_env.config import load_rocket
from rocket_env.envs.scenarios import load_scenarios
from tuners.tune import tune


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="tvc_default", help="built-in set or scenario file (default tvc_default)")
    ap.add_argument("--budget", type=int, default=16, help="evaluations (the small-budget flag; default 16)")
    ap.add_argument("--method", choices=("bayes", "grid"), default="bayes")
    ap.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    args = ap.parse_args(argv)

    rocket = load_rocket("tvc")
    scenarios = load_scenarios(args.scenarios)  # a built-in set by name, or a path
    result = tune(rocket, scenarios, method=args.method, budget=args.budget, seed=args.seed, progress=False)

    gains = result["parameters"]
    print(f"{args.method} search, {result['evaluations']} evaluations in {result['wall_time_s']:.1f} s "
          f"on {scenarios.name}")
    print("tuned PID: " + "  ".join(f"{k} {v:.4g}" for k, v in gains.items()) + "  (rad in, rad out)")
    # the search's objective: the tuning episodes' cost plus the penalty for margins short of the constraints
    print(f"search objective {result['cost']:.4f}; validation cost {result['validation_cost']:.4f} "
          f"(the seed's example gains: {result['baseline_cost']:.4f})")
    if result["stable_across_burn"]:
        print(f"margins along the burn: phase {result['phase_margin_deg']:.1f} deg, "
              f"gain +{result['gain_margin_db']:.1f} / {result['gain_margin_lower_db']:.1f} dB")
    else:  # a tiny budget can end on gains whose linear loop is unstable somewhere in the burn
        print("margins along the burn: the loop is unstable at some check time (no margins)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
