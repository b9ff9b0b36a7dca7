"""``rocket-env sweep``: a Monte-Carlo dispersion sweep of full flights (:mod:`experiments.sweep`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from experiments.backend_args import add_backend_args, backend_from_args


def sweep_controller(spec: str, rocket) -> Any:
    """The controller ``--controller`` names: ``pid`` (the rocket file's), ``lqr`` (the scheduled
    LQR on the shared cost's own weights) or a tune result JSON (PID, LQR or MPC)."""
    from tuners.families import make_family

    if spec == "pid":
        from rocket_env.flight_computer.controllers import SeedPID

        return SeedPID.for_rocket(rocket)
    if spec == "lqr":
        fam = make_family("lqr", rocket)
        return fam.controller(fam.vector(fam.baseline()))
    if not Path(spec).is_file():
        raise ValueError(f"--controller {spec}: not a file; allowed: pid, lqr or a tune result JSON")
    from experiments.tune_results import family_controller, read_tune_result, result_values, tune_result_family

    family = tune_result_family(spec)
    doc = read_tune_result(spec, rocket, family, fill_fixed=True)
    fam = make_family(str(family), rocket)
    return family_controller(fam, result_values(doc, fam))[0]


def cmd_sweep(args: argparse.Namespace) -> int:
    from experiments.sweep import check_settings, run_sweep
    from rocket_env.config import load_rocket
    from rocket_env.envs.dispersion import load_dispersion

    check_settings(args.flights, args.seed, args.chunk_flights, args.duration, args.table)
    rocket = load_rocket(args.rocket, args.set)
    dispersion = load_dispersion(args.dispersion, rocket)
    controller = sweep_controller(args.controller, rocket)
    backend = backend_from_args(args)
    try:
        print(f"sweep: {args.flights} flights of {rocket.name}, controller {args.controller}, dispersion "
              f"{dispersion.name} ({dispersion.source}), {args.backend} backend; out {args.out}", flush=True)
        res = run_sweep(rocket, dispersion, controller, args.controller, args.flights, args.out, seed=args.seed,
                        chunk_flights=args.chunk_flights, duration_s=args.duration, backend=backend, table=args.table,
                        figures=not args.no_plots, progress=not args.quiet)
    finally:
        backend.close()
    s = res.summary
    fr = s["failure_rate"]
    ap, tilt, land = s["apogee_m"], s["max_tilt_deg"], s["landing_m"]
    print(f"{s['flights']} flights ({res.resumed_chunks} chunks from the checkpoint, {res.flown_chunks} flown now) "
          f"in {res.wall_s:.1f} s")
    if ap.get("n"):
        print(f"apogee {ap['mean']:.1f} +- {ap['sd']:.1f} m (5-95 %: {ap['p5']:.1f} .. {ap['p95']:.1f})")
        print(f"largest tilt in the burn: median {tilt['p50']:.2f} deg, 95 % {tilt['p95']:.2f} deg")
    if land.get("n"):
        print(f"landing downrange {land['mean']:.1f} +- {land['sd']:.1f} m ({land['n']} landed)")
    print(f"failures {fr['count']} ({100 * fr['rate']:.2f} %, 95 % interval {100 * fr['ci95'][0]:.2f} .. "
          f"{100 * fr['ci95'][1]:.2f} %)")
    print(f"table: {res.table}; summary: {res.out / 'summary.json'}"
          + ("; plots: " + ", ".join(str(p) for p in res.figures) if res.figures else ""))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from experiments.sweep import DEFAULT_CHUNK_FLIGHTS, DEFAULT_DURATION_S, TABLES

    p = sub.add_parser("sweep", help="Monte-Carlo dispersion sweep: N full flights, landing and apogee spread, "
                                     "failure rate (checkpointed, resumable; local or Ray)")
    p.add_argument("rocket", nargs="?", default=None, help="rocket .toml file or built-in name (default: tvc)")
    p.add_argument("--flights", type=int, default=1000, help="flights (default 1000)")
    p.add_argument("--dispersion", default="default", metavar="FILE|NAME",
                   help="dispersion file or built-in set (default: default; docs/sweeps.md)")
    p.add_argument("--controller", default="pid", metavar="pid|lqr|TUNE_RESULT.json",
                   help="the rocket file's PID (default), the scheduled LQR, or a tune result (PID, LQR or MPC)")
    p.add_argument("--out", default="out/sweep", help="folder: checkpoint, table, summary, plots (default out/sweep)")
    p.add_argument("--seed", type=int, default=0, help="flight i draws from SeedSequence(seed, spawn_key=(i,))")
    p.add_argument("--chunk-flights", dest="chunk_flights", type=int, default=DEFAULT_CHUNK_FLIGHTS,
                   help=f"flights per compiled batch and checkpoint file (default {DEFAULT_CHUNK_FLIGHTS})")
    p.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help=f"longest flight, s (default {DEFAULT_DURATION_S:g}); a flight still up then has no landing")
    p.add_argument("--table", choices=TABLES, default="csv", help="table of every flight (default csv)")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="override a rocket-file field")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress")
    add_backend_args(p)
    p.set_defaults(func=cmd_sweep)
