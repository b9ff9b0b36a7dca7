"""``rocket-env sitl`` and ``rocket-env export``: flight code in the loop and flight-code export.

Degrees, g and microseconds live at this edge (and in the SITL line protocol); everything passed
inward is SI and radians.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import load_rocket
from rocket_env.sitl.errors import MAX_LINE_BYTES, MAX_LOG_BYTES, MAX_PLOT_POINTS
from rocket_env.validate import nonnegative, positive

SITL_USAGE = ("rocket-env sitl [ROCKET] [--json PATH] [--mode lockstep|realtime] [--seed N] [--set S.F=V ...] "
              "[options] -- PROGRAM ARGS...\n"
              "       rocket-env sitl [ROCKET] [options] --python FLIGHT.py\n"
              "       rocket-env sitl [ROCKET] [options] --serial PORT [--baud N]")

SITL_EPILOG = """\
protocol (one line each way; the program speaks first):
  program: A  or  A,PERIOD_US      handshake (with the program's loop period, lock-step)
  program: R                       sim: gyro_deg_s,acc_x_g,acc_z_g,alt_m,
  program: R2                      sim: gyro_deg_s,acc_x_g,acc_z_g,alt_m,theta_deg,t_s,
  program: T                       sim: t_s
  program: SERVO_DEG,PARACHUTE     the command (servo angle = u x N_red; 1 deploys and ends the flight)
  program: P,NAME,VALUE            plot a variable;  # TEXT: a log line
  EOF on the program's stdin: the flight is over (then the program and what it started are stopped).
limits: --timeout bounds every wait of a program or serial link, a line and the program reading its reply
  (a --python flight module runs inside the simulator: its calls are not timed out); --max-line-bytes,
  --max-log-bytes and --max-plot-points bound what it sends; passing one is an error naming it.
"""


class _SitlParser(argparse.ArgumentParser):
    """Splits its arguments at the first ``--``: what follows is the flight program's command line."""

    def parse_known_args(self, args=None, namespace=None):  # noqa: D102 (argparse's signature)
        args = list(sys.argv[1:] if args is None else args)
        program: list[str] = []
        if "--" in args:
            i = args.index("--")
            args, program = args[:i], args[i + 1:]
        ns, extra = super().parse_known_args(args, namespace)
        ns.program = program
        return ns, extra


def _flight_doc(rocket, model, flight, seed: int | None, stop_reason: str) -> tuple[dict[str, Any], dict]:
    """The summary and series exactly as ``fly --json`` writes them (keys, units, order)."""
    from experiments.cli import to_edge_units
    from rocket_env.config import parse_setpoint
    from rocket_env.physics.model import static_margin_calibers
    from rocket_env.sim.state import LOG_CHANNELS

    summary = flight.summary(0)
    setpoint = parse_setpoint(rocket.controller.setpoint)
    series: dict[str, np.ndarray] = {}
    for name in LOG_CHANNELS:
        key, vals = to_edge_units(name, flight.channel(name, 0))
        series[key] = vals
    series["setpoint_deg"] = np.degrees(setpoint.at(series["t_s"]))
    out = {
        "rocket": rocket.name, "rocket_file": rocket.source, "seed": seed,
        "apogee_m": summary["apogee_m"], "apogee_time_s": summary["apogee_time_s"],
        "max_abs_theta_burn_deg": math.degrees(summary["max_abs_theta_burn_rad"]),
        "max_abs_actuator_deg": math.degrees(summary["max_abs_actuator_rad"]),
        "max_airspeed_m_s": summary["max_airspeed_m_s"], "max_mach": summary["max_mach"],
        "static_margin_cal": static_margin_calibers(model), "flight_time_s": summary["flight_time_s"],
        "events_s": summary["events_s"], "stop_reason": stop_reason,
        "setpoint": setpoint.describe(),
    }
    return out, series


def _sitl_section(res, error: str | None) -> dict[str, Any]:
    t = res.ticks
    return {
        "program": res.program, "mode": res.mode, "period_s": res.period_s, "exit_code": res.exit_code,
        "error": error, "log": res.log,
        "ticks": {"t_s": t["t_s"].tolist(), "theta_deg": np.degrees(t["theta_rad"]).tolist(),
                  "gyro_deg_s": np.degrees(t["q_rad_s"]).tolist(), "acc_x_g": t["acc_x_g"].tolist(),
                  "acc_z_g": t["acc_z_g"].tolist(), "alt_m": t["altitude_m"].tolist(),
                  "servo_cmd_deg": np.degrees(t["servo_cmd_rad"]).tolist(), "parachute": t["parachute"].tolist()},
        "plots": {k: {"t_s": ts.tolist(), "value": vs.tolist()} for k, (ts, vs) in res.plots.items()},
    }


def _write_json(path: str, res, seed: int | None, error: str | None) -> None:
    from rocket_env.jsonio import to_json, write_json
    from rocket_env.physics.model import build_model

    doc: dict[str, Any] = {}
    if res.flight is not None:
        out, series = _flight_doc(res.rocket, build_model(res.rocket), res.flight, seed, res.stop_reason)
        doc = dict(out, series={k: v.tolist() for k, v in series.items()})
    else:
        doc = {"rocket": res.rocket.name, "rocket_file": res.rocket.source, "seed": seed,
               "stop_reason": res.stop_reason, "series": {}}
    doc["sitl"] = _sitl_section(res, error)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_json(path, to_json(doc))


def _print_flight(res) -> None:
    if res.flight is None:
        print(f"flight      : none (stopped by {res.stop_reason} at t = 0)")
        return
    s = res.summary()
    print(f"apogee      : {s['apogee_m']:.1f} m at {s['apogee_time_s']:.2f} s")
    print(f"max |theta| during burn: {math.degrees(s['max_abs_theta_burn_rad']):.2f} deg")
    print(f"max |actuator|: {math.degrees(s['max_abs_actuator_rad']):.2f} deg")
    print(f"max speed   : {s['max_airspeed_m_s']:.1f} m/s (Mach {s['max_mach']:.3f})")
    events = ", ".join(f"{k} {v:.3f} s" for k, v in s["events_s"].items())
    print(f"events      : {events or 'none'}; stopped by {s['stop_reason']} at {s['flight_time_s']:.2f} s")


def cmd_sitl(args: argparse.Namespace) -> int:
    from rocket_env.flight_computer.sensors import SensorSpec
    from rocket_env.sitl.protocol import SitlError
    from rocket_env.sitl.runner import run_sitl
    from rocket_env.sitl.transports import SerialTransport

    rocket = load_rocket(args.rocket, list(args.set or []))
    sources = [bool(args.program), args.python is not None, args.serial is not None]
    if sum(sources) != 1:
        raise ValueError("give exactly one flight program: '-- PROGRAM ARGS...', --python FLIGHT.py or "
                         "--serial PORT")
    for name, v in (("--timeout", args.timeout), ("--startup-timeout", args.startup_timeout),
                    ("--duration", args.duration)):
        if v is not None:
            positive(name, v, allowed="a number of seconds > 0")
    for name, v in (("--max-line-bytes", args.max_line_bytes), ("--max-log-bytes", args.max_log_bytes),
                    ("--max-plot-points", args.max_plot_points)):
        if v <= 0:
            raise ValueError(f"{name} = {v}; allowed: a whole number > 0")
    sd = {flag: 0.0 if v is None else nonnegative(flag, v) for flag, v in (
        ("--noise-attitude", args.noise_attitude), ("--noise-gyro", args.noise_gyro),
        ("--noise-accel", args.noise_accel), ("--noise-alt", args.noise_alt))}
    noise = SensorSpec(  # the SITL's white noise (rocket_env.sitl.runner.SITL_SENSOR_FIELDS)
        attitude_noise_sd_rad=math.radians(sd["--noise-attitude"]),
        gyro_noise_sd_rad_s=math.radians(sd["--noise-gyro"]),
        accel_noise_sd_g=sd["--noise-accel"],
        baro_noise_sd_m=sd["--noise-alt"],
    )
    if args.python is not None:
        from rocket_env.sitl.python_flight import load_flight_module

        program: Any = load_flight_module(args.python)
    elif args.serial is not None:
        program = SerialTransport(args.serial, args.baud, max_line_bytes=args.max_line_bytes)
    else:
        program = args.program
    print(f"rocket      : {rocket.name}  ({rocket.source})")
    try:
        res = run_sitl(rocket, program, rng=np.random.default_rng(args.seed), noise=noise,
                       noise_rng=np.random.default_rng(args.noise_seed) if noise.has_noise else None, mode=args.mode,
                       timeout_s=args.timeout, startup_timeout_s=args.startup_timeout, duration_s=args.duration,
                       max_line_bytes=args.max_line_bytes, max_log_bytes=args.max_log_bytes,
                       max_plot_points=args.max_plot_points)
    except SitlError as err:
        print(f"rocket-env sitl: error: {err}", file=sys.stderr)
        if err.result is not None and err.result.flight is not None:
            t_end = err.result.flight.channel("t_s", 0)[-1]
            print(f"flight log kept up to t = {t_end:.3f} s", file=sys.stderr)
        if args.json and err.result is not None:
            _write_json(args.json, err.result, args.seed, str(err))
            print(f"json        : {args.json} (partial)", file=sys.stderr)
        return 1
    print(f"program     : {res.program}  ({res.mode}, period {res.period_s * 1e3:g} ms)")
    _print_flight(res)
    if res.plots:
        print(f"plotted     : {', '.join(res.plots)}")
    if res.exit_code not in (None, 0):
        print(f"note        : the program exited with code {res.exit_code} after the flight")
    if res.mode == "realtime":
        print(f"max lag     : {res.max_lag_s * 1e3:.2f} ms behind the wall clock")
    if args.json:
        _write_json(args.json, res, args.seed, None)
        print(f"json        : {args.json}")
    if args.plot and res.flight is not None:
        from experiments.plots import plot_flight
        from rocket_env.physics.model import build_model

        _, series = _flight_doc(res.rocket, build_model(res.rocket), res.flight, args.seed, res.stop_reason)
        out_dir = Path(args.plot)
        out_dir.mkdir(parents=True, exist_ok=True)
        png = plot_flight(series, res.summary()["events_s"], f"{res.rocket.name}: SITL {res.program}",
                          out_dir / "sitl_flight.png", body_length_m=res.rocket.body.length_m)
        print(f"plot        : {png}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from rocket_env.sitl.export import export_flight_code, load_gains

    gains: dict[str, Any] | None = None
    rocket_ref: str | None = None
    overrides: list[str] = []
    source = "the rocket file's [controller]"
    if args.gains:
        gains, rocket_ref, overrides = load_gains(args.gains)
        source = str(args.gains)
    rocket = load_rocket(args.rocket or rocket_ref, overrides + list(args.set or []))
    written = export_flight_code(rocket, args.out, gains, lang=args.lang, gains_source=source)
    print(f"rocket      : {rocket.name}  ({rocket.source})")
    print(f"gains       : {source}")
    for path in written:
        print(f"wrote       : {path}")
    if args.lang in ("c", "all"):
        out = Path(args.out)
        print(f"build, fly  : cc -O2 -ffp-contract=off -o {out / 'flight_sitl'} {out / 'flight_sitl.c'} "
              f"{out / 'rocket_pid.c'} -lm && rocket-env sitl -- {out / 'flight_sitl'}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sitl`` and ``export`` sub-commands."""
    st = subparsers.add_parser("sitl", help="fly an external flight program in the loop (SITL, S0-SITL-1)",
                               usage=SITL_USAGE, epilog=SITL_EPILOG,
                               formatter_class=argparse.RawDescriptionHelpFormatter)
    st.__class__ = _SitlParser  # '--' splits off the program's own command line
    st.add_argument("rocket", nargs="?", default=None,
                    help="rocket .toml file or built-in name (default: the built-in tvc rocket)")
    st.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                    help="override a rocket-file field for this run (repeatable)")
    st.add_argument("--seed", type=int, default=0, help="seed of the gust generator (default 0, as fly)")
    st.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                    help="lockstep: simulated clock, deterministic (default); realtime: paced to the wall clock")
    st.add_argument("--timeout", type=float, default=5.0,
                    help="seconds to wait for each program line, and for it to read each reply (default 5; "
                         "program and serial links: a --python module's calls are not timed out)")
    st.add_argument("--startup-timeout", type=float, default=10.0,
                    help="seconds to wait for the handshake (default 10)")
    st.add_argument("--duration", type=float, help="flight duration, s (default: the rocket file's)")
    st.add_argument("--max-line-bytes", type=int, default=MAX_LINE_BYTES, metavar="N",
                    help=f"longest line the program may send, bytes (default {MAX_LINE_BYTES})")
    st.add_argument("--max-log-bytes", type=int, default=MAX_LOG_BYTES, metavar="N",
                    help=f"'# log' text kept in all, bytes (default {MAX_LOG_BYTES})")
    st.add_argument("--max-plot-points", type=int, default=MAX_PLOT_POINTS, metavar="N",
                    help=f"'P,NAME,VALUE' points kept in all (default {MAX_PLOT_POINTS})")
    st.add_argument("--python", metavar="FLIGHT.py", help="a Python flight module with setup(api) / loop(api)")
    st.add_argument("--serial", metavar="PORT", help="a board on a serial port (needs pyserial)")
    st.add_argument("--baud", type=int, default=1_000_000, help="serial baud rate (default 1000000)")
    st.add_argument("--noise-gyro", type=float, metavar="DEG_S", help="gyro noise SD, deg/s")
    st.add_argument("--noise-accel", type=float, metavar="G", help="accelerometer noise SD, g")
    st.add_argument("--noise-alt", type=float, metavar="M", help="altitude noise SD, m")
    st.add_argument("--noise-attitude", type=float, metavar="DEG", help="attitude (R2 theta) noise SD, deg")
    st.add_argument("--noise-seed", type=int, default=1, help="seed of the sensor noise (default 1)")
    st.add_argument("--json", metavar="PATH", help="write the summary and series as fly does, plus a 'sitl' "
                    "section (written up to the failure when the program fails)")
    st.add_argument("--plot", metavar="DIR", help="write sitl_flight.png into DIR")
    st.set_defaults(func=cmd_sitl)

    ex = subparsers.add_parser("export", help="write the tuned PID as C / Arduino flight code")
    ex.add_argument("--gains", metavar="TUNE_RESULT.json",
                    help='tune result {"gains": {"kp": .., "ki": .., "kd": .., ...}} (default: the rocket file\'s)')
    ex.add_argument("--rocket", help="rocket .toml or built-in name (default: the tune result's, else tvc)")
    ex.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="rocket-file override")
    ex.add_argument("--lang", choices=("c", "arduino", "all"), default="c",
                    help="c: rocket_pid.h/.c + flight_sitl.c; arduino: the rocket_pid/ sketch; all: both")
    ex.add_argument("--out", default="out/flight_code", help="output folder (default out/flight_code)")
    ex.set_defaults(func=cmd_export)
