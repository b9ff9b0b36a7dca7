"""``rocket-env bench``: every controller tuned alike and flown on the same scenarios, seeds and cost.

Tunes on the tuning episodes of one scenario set, with the same constraints for all (margins along
the burn, no limit cycle): the PID by grid and by Bayesian search, the scheduled LQR's and the
MPC's design weights by the same Bayesian search and budget (or reads tune results); designs the
certified robust gain; and flies these, the seed's example gains and an RL policy (``--policy DIR``,
by default the reference policy shipped for the built-in rocket and set) on the validation
episodes of the set and of a held-out stress set. Prints and
writes the tables (:mod:`experiments.bench_metrics`: mean, CVaR and worst cost, success,
violations, tracking, effort, burn and after-burnout cost, tuning effort; the margins along the
burn per linear controller), a JSON of every figure, the plots, and with ``--robustness`` the
robustness curves (:mod:`experiments.robustness`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.bench_metrics import (
    STRESS_SCENARIOS,
    controller_row,
    margin_table,
    markdown_table,
    resolve_scenarios,
    scenario_table,
)
from experiments.cli_agents import TRUST_PICKLE_HELP
from experiments.tune_results import read_tune_result
from rocket_env.jsonio import to_json, write_atomic, write_json

TUNED = (  # (family, method, row name, phase key): every tuned row, the same Bayesian budget for all but the grid
    ("pid", "grid", "grid-tuned PID", "tune_grid_s"),
    ("pid", "bayes", "Bayesian-tuned PID", "tune_bayes_s"),
    ("lqr", "bayes", "Bayesian-tuned LQR", "tune_lqr_s"),
    ("mpc", "bayes", "Bayesian-tuned MPC", "tune_mpc_s"),
)


def _resolve_policy(policy: str | None, rocket, rocket_name: str | None,
                    scenarios_file: str | None) -> tuple[str | None, str]:
    """(the policy folder to fly, or None, and why none): ``--policy DIR``; "none"; or by default the
    shipped reference policy (:func:`agents.policy.reference_policy`) when the bench flies the built-in
    rocket on its default scenario set, which is what it was trained for."""
    if policy == "none":
        return None, "turned off (--policy none)"
    if policy:
        return policy, ""
    if rocket_name not in (None, "tvc") or scenarios_file not in (None, "tvc_default"):
        return None, (f"the shipped policy was trained for the built-in rocket on tvc_default; train one for "
                      f"{rocket.name} (rocket-env train --scenarios ...), then bench --policy DIR")
    from agents.policy import reference_policy

    ref = reference_policy("tvc_default")
    if ref is None:
        return None, "no reference policy shipped (python -m experiments.rl_benchmark --export-reference)"
    return str(ref), ""


def tuned_controller(rocket, scen, family: str, method: str, given: dict[str, Any] | None, budget: int, seed: int,
                      out: Path, progress: bool, backend: Any = None) -> tuple[Any, dict[str, Any], Any]:
    """(controller, row info, family) of one tuned row: tuned here on the tuning split, or from a tune
    result already read by :func:`read_tune_result` (``given``: its path under "_path")."""
    from experiments.tune_results import family_controller, result_values
    from tuners.families import make_family
    from tuners.tune import tune, write_result

    fam = make_family(family, rocket)
    if given:
        doc = given
        values = result_values(doc, fam)
        info = {"source": doc["_path"], "tuning_evaluations": doc.get("evaluations"),
                "tuning_wall_time_s": doc.get("wall_time_s")}
    else:
        folder = out / f"tune_{family}_{method}"
        res = tune(rocket, scen, method=method, budget=budget, seed=seed, folder=folder, progress=progress,
                   # the bench flies every row's validation episodes itself
                   family=family, validate=False, backend=backend)
        write_result(res, folder / "result.json")
        values = res["parameters"]
        info = {"tuning_evaluations": res["evaluations"], "tuning_wall_time_s": res["wall_time_s"],
                "source": str(folder / "result.json")}
    controller, x = family_controller(fam, values)
    info["parameters"] = values
    if family == "pid":
        info["gains"] = {k: values[k] for k in ("kp", "ki", "kd", "k_damping")}
    return controller, info, (fam, x)


def _margin_fields(bm) -> dict[str, Any]:
    """The row's margin figures from the sweep along the burn (:mod:`rocket_env.linear.burn_margins`)."""
    from tuners.tune import margin_summary

    ms = margin_summary(bm)
    return {"min_phase_margin_deg": ms["min_phase_margin_deg"], "min_gain_margin_db": ms["min_gain_margin_db"],
            "worst_lower_gain_margin_db": ms["worst_lower_gain_margin_db"],
            "min_margin_t_s": ms["min_phase_margin_t_s"], "margins": ms}


def run_bench(
    rocket_name: str | None = None,
    scenarios_file: str | None = None,
    grid_result: str | None = None,
    bayes_result: str | None = None,
    policy: str | None = None,
    grid_budget: int = 200,
    bayes_budget: int = 48,
    out: str | Path = "out/bench",
    seed: int = 0,
    progress: bool = True,
    lqr_result: str | None = None,
    mpc_result: str | None = None,
    stress_file: str | None = None,
    robustness: bool = False,
    trust_pickle: bool = False,
    overrides: list[str] | None = None,
    backend: Any = None,
) -> dict[str, Any]:
    """Tune, design and fly every controller (module docstring); the bench document (JSON-safe
    after :func:`rocket_env.jsonio.to_json`). ``stress_file``: a held-out scenario set flown beside
    the main one (default: ``experiments/scenarios/tvc_stress.toml`` for the built-in TVC rocket,
    none for others; "none" turns it off). ``robustness``: the robustness curves too.
    ``trust_pickle``: ``policy`` may be a folder in the old pickle-based format
    (:meth:`agents.policy.PolicyController.load`). ``overrides``: ``SECTION.FIELD=VALUE`` strings (the
    CLI's ``--set``) applied to the rocket of every scenario, tuned and flown alike. ``backend``: where
    the tuning and validation batches fly (:mod:`rocket_env.backends`; default this process): the same
    numbers either way."""
    from rocket_env.config import load_rocket
    from rocket_env.envs.rollout import rollout
    from rocket_env.envs.scenarios import load_scenarios
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.linear.burn_margins import burn_plant, pid_burn_margins, state_feedback_burn_margins
    from rocket_env.progress import Progress
    from tuners.robust import design_robust
    from tuners.tune import SEED_EXAMPLE

    t_start = time.perf_counter()
    rocket = load_rocket(rocket_name, overrides)
    scen_path = resolve_scenarios(scenarios_file, rocket)
    scen = load_scenarios(scen_path, rocket=rocket_name, overrides=overrides)
    sets = [("main", scen)]
    if stress_file is None and rocket_name in (None, "tvc") and scenarios_file is None:
        stress_file = STRESS_SCENARIOS  # the built-in rocket's held-out set (never tuned on)
    if stress_file and stress_file != "none":
        stress_file = str(resolve_scenarios(stress_file, rocket))
        sets.append(("stress", load_scenarios(stress_file, rocket=rocket_name, overrides=overrides)))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    controllers: list[tuple[str, Any, dict[str, Any]]] = []
    linear: dict[str, Any] = {}  # row name -> the linear controller whose loop the margins are taken on
    cfg = rocket.controller
    base = {"kp": SEED_EXAMPLE["kp"], "ki": SEED_EXAMPLE["ki"], "kd": SEED_EXAMPLE["kd"], "k_damping": cfg.k_damping}
    seed_pid = SeedPID.for_rocket(rocket, **base)
    controllers.append(("seed example PID", seed_pid, {"gains": base, "tuning_evaluations": 0}))
    linear["seed example PID"] = seed_pid
    timings: dict[str, float] = {}
    paths = {("pid", "grid"): grid_result, ("pid", "bayes"): bayes_result, ("lqr", "bayes"): lqr_result,
             ("mpc", "bayes"): mpc_result}
    given = {key: ({**read_tune_result(path, rocket, *key), "_path": str(path)} if path else None)
             for key, path in paths.items()}  # every given file checked before anything is tuned
    # the RL policy is loaded and checked before anything is tuned: a wrong folder fails at once
    rl_row = None
    policy, why_no_policy = _resolve_policy(policy, rocket, rocket_name, scenarios_file)
    if policy:
        from agents.policy import PolicyController

        pc = PolicyController.load(policy, trust_pickle=trust_pickle)
        if pc.meta.get("rocket") not in (None, rocket.name) or pc.max_angle_rad != rocket.actuator.max_angle_rad:
            raise ValueError(f"--policy {policy}: trained on rocket {pc.meta.get('rocket')!r} (travel "
                             f"{pc.max_angle_rad:.4g} rad); this bench flies {rocket.name!r} (travel "
                             f"{rocket.actuator.max_angle_rad:.4g} rad): train a policy on it (rocket-env train "
                             "--scenarios ...)")
        keep = ("algo", "num_timesteps", "seed", "wall_s", "scenarios", "residual", "rocket")
        about: dict[str, Any] = {k: pc.meta[k] for k in keep if k in pc.meta}  # not the weights nor the statistics
        made = pc.meta.get("reference", {})  # a shipped policy: its whole run, not the step it was picked at
        rl_row = ("RL policy", pc, {"source": str(policy),
                                              "tuning_steps": made.get("run_timesteps", pc.meta.get("num_timesteps")),
                                              "tuning_wall_time_s": made.get("train_wall_s", pc.meta.get("wall_s")),
                                              "policy": {**about, **({"reference": made} if made else {})}})

    for family, method, label, key in TUNED:
        t0 = time.perf_counter()
        budget = grid_budget if method == "grid" else bayes_budget
        ctrl, info, (fam, x) = tuned_controller(rocket, scen, family, method, given[(family, method)], budget,
                                                 seed, out, progress, backend)
        timings[key] = time.perf_counter() - t0
        controllers.append((label, ctrl, info))
        linear[label] = fam.linear_controller(x)
    t0 = time.perf_counter()
    robust = design_robust(rocket, progress=progress)
    timings["robust_design_s"] = time.perf_counter() - t0
    if robust.feasible:
        rc = robust.controller()
        controllers.append(("robust LMI gain", rc, {"design": robust.as_dict(), "tuning_evaluations": 0}))
        linear["robust LMI gain"] = rc
    t0 = time.perf_counter()
    plant = burn_plant(rocket)
    margins = {}
    with Progress(len(linear), "margins along the burn", progress) as bar:
        for name, lc in linear.items():
            bar.update(bar.done, name)
            margins[name] = (pid_burn_margins(plant, lc) if isinstance(lc, SeedPID) else
                             state_feedback_burn_margins(plant, lc))
            bar.advance()
    timings["margins_s"] = time.perf_counter() - t0
    if rl_row is not None:
        controllers.append(rl_row)
    t0 = time.perf_counter()
    results: dict[str, list[dict[str, Any]]] = {}
    rollouts: dict[str, Any] = {}
    n_episodes = sum(len(sset.rows("validation")[1]) for _, sset in sets) * len(controllers)
    flights = Progress(n_episodes, "validation flights", progress, unit="episodes")
    for set_name, sset in sets:
        tasks, seeds, index = sset.rows("validation")
        rows: list[dict[str, Any]] = []
        for name, ctrl, info in controllers:
            flights.update(flights.done, f"{name} ({set_name} set)")
            ro = rollout(tasks[0], ctrl, seeds, tasks=tasks, backend=backend)
            flights.advance(len(seeds))
            extra = dict(info)
            if name in margins:
                extra.update(_margin_fields(margins[name]))
            rows.append(controller_row(name, ro, sset, np.asarray(index), extra))
            if set_name == "main":
                rollouts[name] = ro
        if not robust.feasible:
            rows.append({"name": "robust LMI gain", "available": False, "why": f"LMIs infeasible ({robust.status})"})
        if not policy:
            rows.append({"name": "RL policy", "available": False, "why": why_no_policy})
        results[set_name] = rows
    flights.close("")
    timings["validation_flights_s"] = time.perf_counter() - t0  # every controller's flights and their figures
    doc: dict[str, Any] = {
        "rocket": rocket.name, "overrides": list(overrides or []), "scenarios": scen.name,
        "scenario_file": str(scen_path),
        "scenario_list": scen.describe(), "validation_episodes": len(scen.rows("validation")[1]),
        "controllers": results["main"], "timings_s": timings,
    }
    if "stress" in results:
        stress = dict(sets)["stress"]
        doc["stress"] = {"scenarios": stress.name, "scenario_file": str(stress_file),
                         "scenario_list": stress.describe(), "validation_episodes": len(stress.rows("validation")[1]),
                         "controllers": results["stress"]}
    if robustness:
        from experiments.robustness import plot_robustness, robustness_curves

        t0 = time.perf_counter()
        curves = robustness_curves(rocket, [(n, c) for n, c, _ in controllers], seed=seed, progress=progress,
                                   backend=backend)
        doc["robustness"] = curves
        doc.setdefault("plots", []).append(str(plot_robustness(curves, out / "robustness.png")))
        timings["robustness_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    from experiments.bench_plots import plot_costs, plot_responses

    burnout_s = rocket.motor.burnout_s
    n_val = doc["validation_episodes"]
    doc["plots"] = [str(plot_responses(rollouts, scen, out / "responses.png", burnout_s=burnout_s,
                                       title=f"{rocket.name} on {scen.name}: pitch angle in the first validation "
                                             "episode of each scenario")),
                    str(plot_costs(results["main"], out / "costs.png",
                                   title=f"{rocket.name} on {scen.name}: cost of all {n_val} validation episodes "
                                         "(the same for every controller)")),
                    *doc.get("plots", [])]
    timings["plots_s"] = time.perf_counter() - t0
    doc["table_markdown"] = markdown_table(results["main"])
    doc["wall_time_s"] = time.perf_counter() - t_start  # the whole run, plots included
    return doc


PHASES = (("tune_grid_s", "tuning PID grid"), ("tune_bayes_s", "PID Bayesian"), ("tune_lqr_s", "LQR Bayesian"),
          ("tune_mpc_s", "MPC Bayesian"), ("robust_design_s", "robust design"), ("margins_s", "margins"),
          ("validation_flights_s", "validation flights"), ("robustness_s", "robustness curves"), ("plots_s", "plots"))


def format_timings(doc: dict[str, Any]) -> str:
    """One line: the run's wall time and each phase's (s), from ``doc["timings_s"]``."""
    t = doc["timings_s"]
    parts = ", ".join(f"{label} {t[key]:.1f} s" for key, label in PHASES if key in t)
    return f"wall time {doc['wall_time_s']:.0f} s: {parts}"


def cmd_bench(args: argparse.Namespace) -> int:
    from experiments.backend_args import backend_from_args

    backend = backend_from_args(args)
    try:
        doc = run_bench(args.rocket, args.scenarios, args.grid_result, args.bayes_result, args.policy,
                        grid_budget=args.grid_budget, bayes_budget=args.bayes_budget, out=args.out, seed=args.seed,
                        progress=not args.quiet, lqr_result=args.lqr_result, mpc_result=args.mpc_result,
                        stress_file=args.stress, robustness=args.robustness, trust_pickle=args.trust_pickle,
                        overrides=args.set, backend=backend)
    finally:
        backend.close()
    rows = doc["controllers"]
    print(f"\n{doc['rocket']} on {doc['scenarios']}: {doc['validation_episodes']} validation episodes "
          "(seeds never used for tuning), same seeds for every controller\n")
    for r in rows:
        if r.get("available", True) and "gains" in r:
            g = r["gains"]
            print(f"  {r['name']:<20s} kp {g['kp']:.4g}  ki {g['ki']:.4g}  kd {g['kd']:.4g}  (rad in, rad out, "
                  "before the reduction)")
        elif r.get("available", True) and "parameters" in r:
            print(f"  {r['name']:<20s} " + "  ".join(f"{k} {v:.4g}" for k, v in r["parameters"].items()))
    sections = [doc["table_markdown"], "per scenario (mean cost / CVaR 10 %):\n\n" + scenario_table(rows),
                "stability margins from lift-off to the start of tail-off (linear loops broken at the plant input; "
                "MPC: its unconstrained linear equivalent):\n\n"
                + margin_table(rows)]
    if "stress" in doc:
        st = doc["stress"]
        sections += [f"held-out stress set {st['scenarios']} ({st['validation_episodes']} episodes, never tuned on):"
                     f"\n\n" + markdown_table(st["controllers"]),
                     "stress set per scenario (mean cost / CVaR 10 %):\n\n" + scenario_table(st["controllers"])]
    text = "\n\n".join(sections)
    print(text)
    out = Path(args.out)
    write_atomic(out / "table.md", lambda fh: fh.write((text + "\n").encode("utf-8")))  # the one atomic write
    json_path = Path(args.json) if args.json else out / "bench.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    write_json(json_path, to_json(doc))
    print(f"\ntable: {out / 'table.md'}   json: {json_path}   plots: {', '.join(doc['plots'])}")
    print(format_timings(doc))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="tune every controller alike and compare them on the same scenarios")
    p.add_argument("rocket", nargs="?", default=None, help="rocket .toml file or built-in name (default: tvc)")
    p.add_argument("--scenarios", metavar="FILE", help="scenario file or built-in set (default: the rocket's)")
    p.add_argument("--stress", metavar="FILE",
                   help="a held-out scenario set flown beside it (default: the TVC stress set for the built-in "
                        "rocket; 'none': off)")
    p.add_argument("--grid-result", dest="grid_result", metavar="JSON", help="use this grid PID tune result")
    p.add_argument("--bayes-result", dest="bayes_result", metavar="JSON", help="use this Bayesian PID tune result")
    p.add_argument("--lqr-result", dest="lqr_result", metavar="JSON", help="use this LQR tune result")
    p.add_argument("--mpc-result", dest="mpc_result", metavar="JSON", help="use this MPC tune result")
    p.add_argument("--grid-budget", dest="grid_budget", type=int, default=200,
                   help="grid PID evaluations (default 200: within 2 %% of the refined optimum)")
    p.add_argument("--bayes-budget", dest="bayes_budget", type=int, default=48,
                   help="Bayesian evaluations of each of PID, LQR and MPC (default 48)")
    p.add_argument("--policy", metavar="DIR", help="a trained RL policy (rocket-env train's run folder; default: "
                   "the shipped reference policy for the built-in rocket on tvc_default; 'none': no RL row)")
    p.add_argument("--trust-pickle", dest="trust_pickle", action="store_true", help=TRUST_PICKLE_HELP)
    p.add_argument("--robustness", action="store_true",
                   help="also the robustness curves: cost and failures against wind, misalignment, mass and "
                        "servo speed")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="override a rocket-file field of every scenario's rocket (e.g. aero.model=extended)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/bench", help="folder for table.md, bench.json, plots and the tunes")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--quiet", action="store_true")
    from experiments.backend_args import add_backend_args

    add_backend_args(p)
    p.set_defaults(func=cmd_bench)
