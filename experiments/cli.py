"""The ``rocket-env`` command line: ``fly``, ``servo-test`` and ``perf`` here; ``bench``, ``tune``,
``linearize``, ``train``/``evaluate``, ``sitl``/``export`` in the modules of ``COMMAND_MODULES``.

Degrees and millimetres live at this edge; everything passed inward is SI and radians.
"""

from __future__ import annotations

import argparse
import csv
import importlib.metadata
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import RocketFileError, load_rocket
from rocket_env.jsonio import to_json, write_json

_DEG_SUFFIXES = (("_rad_s", "_deg_s"), ("_rad", "_deg"))


def to_edge_units(name: str, values: np.ndarray) -> tuple[str, np.ndarray]:
    """Channel name and values with radians converted to degrees (the one conversion at the edge)."""
    for si, edge in _DEG_SUFFIXES:
        if name.endswith(si):
            return name[: -len(si)] + edge, np.degrees(values)
    return name, values




# --- fly -----------------------------------------------------------------------------------------


def _controller_overrides(args: argparse.Namespace) -> list[str]:
    sets = []
    for flag, key in (("kp", "kp"), ("ki", "ki"), ("kd", "kd"), ("k_all", "k_all"), ("k_damping", "k_damping"),
                      ("reference_thrust", "reference_thrust_n")):
        v = getattr(args, flag)
        if v is not None:
            sets.append(f"controller.{key}={v!r}")
    for flag in ("anti_windup", "torque_controller"):
        v = getattr(args, flag)
        if v is not None:
            sets.append(f"controller.{flag}={'true' if v else 'false'}")
    if args.derivative_on:
        sets.append(f'controller.derivative_on="{args.derivative_on}"')
    if args.setpoint:
        sets.append(f'controller.setpoint="{args.setpoint}"')
    return sets


def cmd_fly(args: argparse.Namespace) -> int:
    from rocket_env.config import parse_setpoint
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.physics.model import build_model, static_margin_calibers
    from rocket_env.physics.params import P_STATIC_CP
    from rocket_env.sim import simulate
    from rocket_env.sim.state import LOG_CHANNELS

    rocket = load_rocket(args.rocket, list(args.set or []) + _controller_overrides(args))
    model = build_model(rocket)
    controller = SeedPID.for_rocket(rocket) if rocket.actuator.kind != "none" else None
    flight = simulate(model, controller, n=1, rng=np.random.default_rng(args.seed))
    # Flight.summary mixes value types by key (figures are floats, events_s a dict, stop_reason a str)
    summary: dict[str, Any] = flight.summary(0)
    setpoint = parse_setpoint(rocket.controller.setpoint)
    margin = static_margin_calibers(model)
    series: dict[str, np.ndarray] = {}
    for name in LOG_CHANNELS:
        key, vals = to_edge_units(name, flight.channel(name, 0))
        series[key] = vals
    series["setpoint_deg"] = np.degrees(setpoint.at(series["t_s"]))

    print(f"rocket      : {rocket.name}  ({rocket.source})")
    print(f"motor       : {rocket.motor.motor.name}, burn {rocket.motor.motor.burn_time_s:.2f} s, "
          f"{rocket.motor.motor.total_impulse_ns:.1f} N s")
    print(f"static margin at liftoff: {margin:+.2f} cal (CP {model.params[P_STATIC_CP]:.3f} m, CG "
          f"{rocket.mass.cg_liftoff_m:.3f} m){'  -- unstable without control' if margin < 0 else ''}")
    if controller is not None:
        c = rocket.controller
        print(f"controller  : seed PID kp={c.kp:g} ki={c.ki:g} kd={c.kd:g} k_damping={c.k_damping:g} "
              f"anti-windup={'on' if c.anti_windup else 'off'} torque={'on' if c.torque_controller else 'off'}, "
              f"setpoint {setpoint.describe()}")
    print(f"apogee      : {summary['apogee_m']:.1f} m at {summary['apogee_time_s']:.2f} s")
    print(f"max |theta| during burn: {math.degrees(summary['max_abs_theta_burn_rad']):.2f} deg")
    print(f"max |actuator|: {math.degrees(summary['max_abs_actuator_rad']):.2f} deg")
    print(f"max speed   : {summary['max_airspeed_m_s']:.1f} m/s (Mach {summary['max_mach']:.3f})")
    events = ", ".join(f"{k} {v:.3f} s" for k, v in summary["events_s"].items())
    print(f"events      : {events or 'none'}; stopped by {summary['stop_reason']} at {summary['flight_time_s']:.2f} s")
    if "mach_limit" in summary["events_s"]:
        print("WARNING: Mach exceeded 0.6, beyond the model's validity (S0-SCOPE-3)")

    out = {
        "rocket": rocket.name, "rocket_file": rocket.source, "seed": args.seed,
        "apogee_m": summary["apogee_m"], "apogee_time_s": summary["apogee_time_s"],
        "max_abs_theta_burn_deg": math.degrees(summary["max_abs_theta_burn_rad"]),
        "max_abs_actuator_deg": math.degrees(summary["max_abs_actuator_rad"]),
        "max_airspeed_m_s": summary["max_airspeed_m_s"], "max_mach": summary["max_mach"],
        "static_margin_cal": margin, "flight_time_s": summary["flight_time_s"],
        "events_s": summary["events_s"], "stop_reason": summary["stop_reason"],
        "setpoint": setpoint.describe(),
    }
    if args.json:
        doc = dict(out, series={k: v.tolist() for k, v in series.items()})
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        write_json(args.json, to_json(doc))
        print(f"json        : {args.json}")
    if args.plot != "none":
        from experiments.plots import plot_flight

        out_dir = Path(args.plot)
        out_dir.mkdir(parents=True, exist_ok=True)
        with open(out_dir / "flight.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(series.keys())
            w.writerows(np.column_stack(list(series.values())).tolist())
        png = plot_flight(series, summary["events_s"], f"{rocket.name}: seed PID, {setpoint.describe()}",
                          out_dir / "flight.png", body_length_m=rocket.body.length_m)
        print(f"plots, log  : {png}, {out_dir / 'flight.csv'}")
    return 0


# --- servo-test ------------------------------------------------------------------------------------


def cmd_servo_test(args: argparse.Namespace) -> int:
    from rocket_env.physics.servo import servo_step_response, step_metrics

    for name, value, ok in (("--deg", args.deg, 0.0 < args.deg <= 180.0),
                            ("--compensation", args.compensation, 0.0 < args.compensation <= 10.0),
                            ("--resolution", args.resolution, 0.0 <= args.resolution <= 10.0),
                            ("--period", args.period, 0.0 < args.period <= 1.0),
                            ("--dt", args.dt, 0.0 < args.dt <= 0.01), ("--steps", args.steps, args.steps >= 10)):
        if not (ok and math.isfinite(value)):
            raise ValueError(f"{name} = {value!r} is out of range (see rocket-env servo-test --help)")
    resp = servo_step_response(math.radians(args.deg), compensation=args.compensation,
                               resolution_rad=math.radians(args.resolution), period_s=args.period,
                               dt_s=args.dt, n_steps=args.steps)
    final = resp[-1, 1]
    rise, overshoot = step_metrics(resp[:, 0], resp[:, 2], final)
    first_move = float(resp[np.argmax(resp[:, 2] != 0.0), 0])
    print(f"servo step {args.deg:g} deg, compensation {args.compensation:g}, resolution {args.resolution:g} deg, "
          f"period {args.period:g} s, dt {args.dt:g} s")
    print(f"  first movement : {first_move:.3f} s")
    print(f"  10-90% rise    : {rise:.4f} s   (seed: 0.069 s for an SG90, S0-ACT-6)")
    print(f"  overshoot      : {overshoot:.2f} %")
    if args.plot:
        from experiments.plots import plot_servo

        print(f"  plot           : {plot_servo(resp, f'servo step {args.deg:g} deg', Path(args.plot))}")
    if args.json:
        write_json(args.json, {"rise_time_s": rise, "overshoot_pct": overshoot, "first_move_s": first_move,
                               "step_deg": args.deg, "compensation": args.compensation})
    return 0


# --- perf ----------------------------------------------------------------------------------------


def cmd_perf(args: argparse.Namespace) -> int:
    from experiments.perf import format_perf, run_perf

    res = run_perf(args.what, quick=args.quick, batch=args.batch, startup=not args.no_startup)
    print(format_perf(args.what, res))
    if args.json:
        write_json(args.json, to_json(res))
    return 0


# --- parser ----------------------------------------------------------------------------------------


def package_version() -> str:
    """The installed distribution's version (``rocket-env``), or the package's ``__version__`` when
    it runs from a checkout that was never installed."""
    try:
        return importlib.metadata.version("rocket-env")
    except importlib.metadata.PackageNotFoundError:
        from rocket_env import __version__

        return __version__


def build_parser(command_modules: bool = True) -> argparse.ArgumentParser:
    """The ``rocket-env`` parser; ``command_modules=False`` leaves out the sub-commands of
    ``COMMAND_MODULES`` (a built-in command parses the same without them, and starts faster)."""
    ap = argparse.ArgumentParser(prog="rocket-env", description="Model-rocket attitude-control simulator and tuner")
    ap.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = ap.add_subparsers(dest="command", required=True)

    fly = sub.add_parser("fly", help="fly one flight with the seed PID and print the summary")
    fly.add_argument("rocket", nargs="?", default=None,
                     help="rocket .toml file or built-in name (default: the built-in tvc rocket)")
    fly.add_argument("--setpoint", help="zero | step:DEG@T | ramp:DEG_PER_S@T (default: the rocket file's)")
    for flag in ("kp", "ki", "kd"):
        fly.add_argument(f"--{flag}", type=float, help=f"PID {flag} (rad/rad units, before the reduction)")
    fly.add_argument("--k-all", dest="k_all", type=float)
    fly.add_argument("--k-damping", dest="k_damping", type=float)
    fly.add_argument("--reference-thrust", dest="reference_thrust", type=float, help="torque controller T_ref (N)")
    fly.add_argument("--anti-windup", dest="anti_windup", action=argparse.BooleanOptionalAction, default=None)
    fly.add_argument("--torque-controller", dest="torque_controller", action=argparse.BooleanOptionalAction,
                     default=None)
    fly.add_argument("--derivative-on", choices=("error", "measurement"))
    fly.add_argument("--seed", type=int, default=0, help="seed of the gust generator (default 0)")
    fly.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                     help="override a rocket-file field for this run, validated like the file (repeatable)")
    fly.add_argument("--json", metavar="PATH", help="write the summary and the full time series")
    fly.add_argument("--plot", metavar="DIR", default="out/fly",
                     help="folder for flight.png and flight.csv (default out/fly; 'none' to skip)")
    fly.set_defaults(func=cmd_fly)

    st = sub.add_parser("servo-test", help="the seed's servo step test (S0-ACT-8)")
    st.add_argument("--deg", type=float, default=30.0, help="step size, servo degrees (default 30)")
    st.add_argument("--compensation", type=float, default=1.45, help="speed compensation (1.45 servo, 2.1 TVC mount)")
    st.add_argument("--resolution", type=float, default=1.0, help="servo resolution, deg (default 1)")
    st.add_argument("--period", type=float, default=0.02, help="servo command period, s (default 0.02)")
    st.add_argument("--dt", type=float, default=0.001, help="simulation step, s (default 0.001)")
    st.add_argument("--steps", type=int, default=1000, help="number of steps (default 1000)")
    st.add_argument("--plot", metavar="PATH", help="write the response plot (PNG)")
    st.add_argument("--json", metavar="PATH")
    st.set_defaults(func=cmd_servo_test)

    pf = sub.add_parser("perf", help="speed benchmarks")
    pf.add_argument("what", nargs="?", default="all", choices=("all", "physics", "env", "memory"),
                    help="all (default): physics, env and tuner figures with their references; memory: peak RSS "
                         "of a 100,000-episode rollout (10,000 with --quick; a few minutes)")
    pf.add_argument("--batch", type=int, default=1024, help="rockets in the batch / vector env (default 1024)")
    pf.add_argument("--quick", action="store_true",
                    help="shorter runs (noisier figures); skips the first-compile start-up, times processes once")
    pf.add_argument("--no-startup", action="store_true", help="skip the compile / start-up timing")
    pf.add_argument("--json", metavar="PATH")
    pf.set_defaults(func=cmd_perf)

    if not command_modules:
        return ap
    import importlib

    for module in COMMAND_MODULES:  # each adds its sub-commands with register(sub)
        importlib.import_module(module).register(sub)
    return ap


# Sub-commands that live in modules of their own (each has ``register(subparsers)``), so that
# their heavy imports (torch, cvxpy, ...) happen only when the command runs.
COMMAND_MODULES: tuple[str, ...] = (
    "experiments.cli_agents", "experiments.cli_sitl", "experiments.cli_linear", "experiments.cli_tune",
    "experiments.bench", "experiments.cli_import", "experiments.cli_sweep",
)


# The sub-commands defined in this module (see ``main``).
BUILTIN_COMMANDS: tuple[str, ...] = ("fly", "servo-test", "perf")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # (--version needs no command module either)
    builtin = bool(argv) and argv[0] in (*BUILTIN_COMMANDS, "--version")
    if not builtin:  # tuning, design and margins: small-matrix linear algebra (the built-ins do none)
        from rocket_env.threads import single_thread_blas

        single_thread_blas()
    # a built-in command needs none of the other command modules: not importing them saves start-up time
    args = build_parser(command_modules=not builtin).parse_args(argv)
    try:
        return args.func(args)
    except (RocketFileError, ValueError) as exc:
        print(f"rocket-env {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
