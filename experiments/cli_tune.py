"""``rocket-env tune``: PID gains (or the LQR / MPC design weights) for a rocket file, by grid or
Bayesian search over batched flights, validated on held-out episodes and compared with the
untuned reference (the seed's example gains; the LQR / MPC on the shared cost's own weights)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from experiments.backend_args import add_backend_args, backend_from_args


def _bounds(items: list[str] | None) -> dict[str, tuple[float, float]]:
    out = {}
    for item in items or []:
        name, _, rng = item.partition("=")
        lo, _, hi = rng.partition(":")
        try:
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--bounds {item!r}: expected NAME=LOW:HIGH, e.g. kp=0.1:5") from None
    return out


def _change(improvement: float) -> str:
    """``improvement`` (the fraction by which the tuned cost is below the reference's) in words."""
    pct = 100.0 * improvement
    return f"{pct:.0f} % lower" if pct >= 0.0 else f"{-pct:.0f} % higher: tuned worse than the reference"


def cmd_tune(args: argparse.Namespace) -> int:
    from experiments.tune_plots import tune_plots
    from rocket_env.config import load_rocket
    from rocket_env.envs.scenarios import load_scenarios, scenario_path
    from tuners.tune import tune, write_result

    rocket = load_rocket(args.rocket, args.set)
    scen_file = scenario_path(args.scenarios, rocket)
    # --set changes every scenario's rocket, as it changes the rocket the margins are checked on
    scenarios = load_scenarios(scen_file, rocket=args.rocket if args.rocket else None, overrides=args.set)
    names = tuple(n.strip() for n in args.tune.split(",")) if args.tune else None
    constraints = {}
    if not args.no_margin_constraints:
        constraints["min_phase_margin_deg"] = args.min_phase_margin
        constraints["min_gain_margin_db"] = args.min_gain_margin
        constraints["max_final_p2p_deg"] = args.max_final_p2p
    if args.max_overshoot is not None:
        constraints["max_overshoot_pct"] = args.max_overshoot
    folder = Path(args.resume or args.out)
    if args.resume and not (folder / "evaluations.jsonl").is_file():
        raise ValueError(f"--resume {folder}: no evaluations.jsonl there to resume from")
    held = [n for n in ("evaluations.jsonl", "search.json") if (folder / n).is_file()]
    if not args.resume and held:
        raise ValueError(f"--out {folder}: holds a search already ({', '.join(held)}); pass --resume {folder} to "
                         "continue or extend it (a larger --budget), or choose another --out")
    what = ", ".join(names) if names else ("kp, ki, kd" if args.controller == "pid"
                                           else f"the {args.controller} design weights")
    print(f"tuning {what} of {rocket.name} by {args.method} search on {scenarios.name} "
          f"({scen_file}); checkpoint in {folder}")
    backend = backend_from_args(args)
    try:
        res = tune(rocket, scenarios, method=args.method, budget=args.budget, seed=args.seed, names=names,
                   bounds=_bounds(args.bounds), constraints=constraints or None, folder=folder, q=args.q,
                   progress=not args.quiet, family=args.controller, backend=backend)
    finally:
        backend.close()
    if "gains" in res:
        g = res["gains"]
        print("\ngains (flight-computer convention: rad in, rad out, before the x reduction):")
        print("  " + "  ".join(f"{k} {g[k]:.5g}" for k in ("kp", "ki", "kd", "k_damping", "k_all")))
        print(f"  reduction {g['reduction']:g}, max angle {math.degrees(g['max_angle_rad']):g} deg, period "
              f"{g['controller_dt_s']:g} s, anti-windup {g['anti_windup']}, torque controller "
              f"{g['torque_controller']}")
        reference = "the seed's example gains"
    else:
        print(f"\n{args.controller} design: " + "  ".join(f"{k} {v:.4g}" for k, v in res["parameters"].items()))
        reference = f"the {args.controller} on the shared cost's own weights"
    print(f"validation cost {res['validation_cost']:.4g} (pass rate {100 * res['validation_pass_rate']:.0f} %) vs "
          f"{reference} {res['baseline_cost']:.4g} ({_change(res['improvement_over_baseline'])})")
    ms = res["margins_summary"]
    print(f"margins along the burn ({ms['check_times']} times): phase >= {ms['min_phase_margin_deg']:.1f} deg "
          f"(at {ms['min_phase_margin_t_s']:.3f} s), gain +{ms['min_gain_margin_db']:.1f} dB (at "
          f"{ms['min_gain_margin_t_s']:.3f} s) / {ms['worst_lower_gain_margin_db']:.1f} dB (at "
          f"{ms['worst_lower_gain_margin_t_s']:.3f} s), stable throughout: {ms['all_stable']}")
    pm_min, gm_min = constraints.get("min_phase_margin_deg"), constraints.get("min_gain_margin_db")
    short = []
    if not ms["all_stable"]:
        short.append("the loop is unstable somewhere on the burn")
    if pm_min is not None and ms["min_phase_margin_deg"] < pm_min:
        short.append(f"phase margin {ms['min_phase_margin_deg']:.1f} < {pm_min:g} deg")
    if gm_min is not None and min(ms["min_gain_margin_db"], -ms["worst_lower_gain_margin_db"]) < gm_min:
        short.append(f"gain margin below {gm_min:g} dB up or down")
    if short:
        hint = (" Fixed PID gains may not reach them when the thrust, and so the authority, varies along the burn:"
                " try the torque controller (controller.torque_controller = true) or a scheduled LQR"
                " (--controller lqr)." if args.controller == "pid" else "")
        print(f"warning: the best candidate of {res['evaluations']} evaluations misses the margin constraints ("
              + "; ".join(short) + "): the result trades flight cost against the shortfall." + hint)
    print(f"{res['evaluations']} evaluations, {res['wall_time_s']:.1f} s of search")
    hist = res["_history"]
    if args.resume and hist.flown == 0:
        end = ("pass a larger --budget to extend it" if hist.n >= res["budget"] else
               f"it converged before its budget of {res['budget']}: a larger one adds nothing")
        print(f"the search in {folder} is finished: its {hist.n} evaluations were all in the checkpoint; {end}")
    for sc, sb in zip(res["validation"]["scenarios"], res["baseline"]["scenarios"], strict=True):
        print(f"  {sc['name']:<28s} cost {sc['cost']:8.3f} (reference {sb['cost']:8.3f})  failures "
              f"{100 * sc['failure_rate']:.0f} % (reference {100 * sb['failure_rate']:.0f} %)")
    out = Path(args.out if not args.resume else args.resume)
    json_target = Path(args.json or out / "result.json")
    replaced = json_target.exists()
    json_path = write_result(res, json_target)
    print(f"result: {json_path}" + (" (replaced the previous one)" if replaced else ""))
    if not args.no_plots:
        had = {p.name for p in out.glob("*.png")}
        paths = tune_plots(res, res["_objective"], out, landscape=not args.no_landscape and "gains" in res)
        again = sum(Path(p).name in had for p in paths)
        print("plots: " + ", ".join(str(p) for p in paths) + (f" ({again} replaced)" if again else ""))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="tune the PID gains or the LQR / MPC weights (grid or Bayesian search), "
                                    "validated, with plots")
    p.add_argument("--controller", choices=("pid", "lqr", "mpc"), default="pid",
                   help="what to tune: the PID's gains (default) or the LQR / MPC design weights")
    p.add_argument("rocket", nargs="?", default=None, help="rocket .toml file or built-in name (default: tvc)")
    p.add_argument("--method", choices=("grid", "bayes"), default="bayes")
    p.add_argument("--budget", type=int, help="evaluations (default: 512 grid, 64 bayes)")
    p.add_argument("--scenarios", metavar="FILE", help="scenario file or built-in set (default: the rocket's)")
    p.add_argument("--tune", default=None,
                   help="parameters to tune (PID default kp,ki,kd; k_damping may be added; LQR / MPC default: all)")
    p.add_argument("--bounds", action="append", metavar="NAME=LOW:HIGH",
                   help="search bounds of one gain (default: from the rocket's LQR gains)")
    p.add_argument("--min-phase-margin", dest="min_phase_margin", type=float, metavar="DEG", default=30.0,
                   help="penalise gains whose phase margin along the burn falls below this (default 30)")
    p.add_argument("--min-gain-margin", dest="min_gain_margin", type=float, metavar="DB", default=6.0,
                   help="penalise gains whose gain margin along the burn, up or down, falls below this (default 6)")
    p.add_argument("--max-final-p2p", dest="max_final_p2p", type=float, metavar="DEG", default=0.5,
                   help="penalise a limit cycle: peak-to-peak attitude over the last second of a 10 and a 20 deg "
                        "step above this (default 0.5)")
    p.add_argument("--no-margin-constraints", dest="no_margin_constraints", action="store_true",
                   help="tune on the flight cost alone (no margin or limit-cycle constraint)")
    p.add_argument("--max-overshoot", dest="max_overshoot", type=float, metavar="PCT")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--q", type=int, default=8, help="candidates per Bayesian round (default 8)")
    p.add_argument("--out", default="out/tune",
                   help="folder for the checkpoint, result.json and plots (a new one: a folder holding a search "
                        "is refused, see --resume)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the search checkpointed in DIR (the same settings; a larger --budget extends "
                        "a finished one)")
    p.add_argument("--json", metavar="PATH", help="also write the result here")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="override a rocket-file field")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-landscape", action="store_true", help="skip the landscape slice (81 more evaluations)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_backend_args(p)
    p.set_defaults(func=cmd_tune)
