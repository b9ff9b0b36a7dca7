"""``rocket-env linearize``: the rocket's linear model at a time of its burn, the loop with a PID,
the scheduled LQR or the robust gain, its margins (Nyquist-based, valid for the open-loop-unstable
TVC rocket) and the sample-rate check, as text, JSON and Bode / Nyquist / root-locus plots."""

from __future__ import annotations

import argparse
import math
import textwrap
from pathlib import Path
from typing import Any

import numpy as np


def _cplx(values) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in values]


def _fmt_poles(values) -> str:
    return ", ".join(f"{v.real:.4g}{v.imag:+.4g}j" if abs(v.imag) > 1e-12 else f"{v.real:.4g}" for v in values)


def _controller(args: argparse.Namespace, rocket, model):
    """(name, controller settings, loop builder, burn sweep) from the flags; ``model`` is the rocket's
    nominal_model. The loop builder takes a linear model; the sweep takes a BurnPlant."""
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.linear.burn_margins import pid_burn_margins, state_feedback_burn_margins
    from rocket_env.linear.loops import pid_loop, state_feedback_loop

    if args.lqr or args.robust:
        if args.lqr:
            from tuners.lqr import design_lqr

            sched = design_lqr(model, servo_delay=not args.no_servo_delay, integral_weight=args.integral_weight)
            ctrl, name = sched.controller(), "scheduled LQR"
            extra = {"K": sched.K.tolist(), "k_i": sched.k_i.tolist(), "times_s": sched.times_s.tolist()}
        else:
            from tuners.robust import design_robust

            res = design_robust(model, servo_delay=not args.no_servo_delay, progress=True)
            if not res.feasible:
                raise ValueError(f"the robust LMIs are infeasible ({res.status}); no gain to analyse")
            ctrl, name, extra = res.controller(), "robust LMI gain", res.as_dict()
        # the schedule is read at the model's time since launch, as the controller flies it
        return (name, extra, lambda lm: state_feedback_loop(lm, ctrl),
                lambda plant: state_feedback_burn_margins(plant, ctrl))
    over = {k: getattr(args, k) for k in ("kp", "ki", "kd", "k_damping") if getattr(args, k) is not None}
    pid = SeedPID.for_rocket(rocket, **over)
    gains = {"kp": float(pid.kp), "ki": float(pid.ki), "kd": float(pid.kd), "k_all": float(pid.k_all),
             "k_damping": float(pid.k_damping), "torque_controller": pid.torque_controller}
    return "seed PID", gains, lambda lm: pid_loop(lm, pid), lambda plant: pid_burn_margins(plant, pid)


def _burn_rows(bm, n: int) -> list[dict[str, Any]]:
    """Table rows of the dense sweep: ``n`` check times spread evenly over it (n > 0), else the times of
    its minima."""
    t = bm.t_s
    if n > 0:
        picks = sorted({int(np.argmin(np.abs(t - x))) for x in np.linspace(t[0], t[-1], n)})
        return [bm.at(float(t[i])) for i in picks]
    at = {bm.min_phase_margin_t_s, bm.min_gain_margin_t_s, bm.worst_lower_gain_margin_t_s, bm.min_delay_margin_t_s,
          *bm.unstable_t_s[:1].tolist()}
    return [bm.at(x) for x in sorted(x for x in at if math.isfinite(x))]


def _print_burn(bm, times, rows: list[dict[str, Any]], build_s: float, sweep_s: float) -> None:
    def db(x: float) -> str:
        return f"{x:+.2f} dB" if math.isfinite(x) else ("none" if not math.isnan(x) else "n/a")

    print(f"\nalong the burn: {bm.t_s.size} check times, {times.start_s:g}-{times.end_s:g} s every "
          f"<= {times.spacing_s * 1e3:g} ms, with the thrust peak {times.thrust_peak_s:g} s, the steepest thrust "
          f"change {times.steepest_thrust_change_s:g} s and the tail-off start {times.tail_off_start_s:g} s "
          f"(models {build_s:.2f} s, sweep {sweep_s * 1e3:.0f} ms)")
    if bm.all_stable:
        print("  closed loop: STABLE at every check time")
    else:
        print(f"  closed loop: UNSTABLE at {bm.unstable_t_s.size} check time(s), from {bm.unstable_t_s[0]:g} s"
              " (the minima below are over the stable times)")
    print(f"  min phase margin {bm.min_phase_margin_deg:.2f} deg at {bm.min_phase_margin_t_s:g} s; "
          f"min gain margin {db(bm.min_gain_margin_db)} at {bm.min_gain_margin_t_s:g} s; "
          f"worst lower gain margin {db(bm.worst_lower_gain_margin_db)} at {bm.worst_lower_gain_margin_t_s:g} s; "
          f"min delay margin {bm.min_delay_margin_s * 1e3:.1f} ms at {bm.min_delay_margin_t_s:g} s")
    print("      t_s   PM_deg   GM_dB  GMlow_dB  delay_ms  xover_Hz  stable")
    for r in rows:
        print(f"    {r['t_s']:5.2f} {r['phase_margin_deg']:8.2f} {r['gain_margin_db']:7.2f} "
              f"{r['gain_margin_lower_db']:9.2f} {r['delay_margin_s'] * 1e3:9.1f} {r['crossover_hz']:9.3f}  "
              f"{r['stable']}")


def cmd_linearize(args: argparse.Namespace) -> int:
    from experiments.margin_plots import plot_bode, plot_burn_margins, plot_nyquist, plot_root_locus
    from rocket_env.config import load_rocket
    from rocket_env.jsonio import to_json, write_json
    from rocket_env.linear.margins import loop_margins, sample_rate_check
    from rocket_env.linear.rocket_model import linear_model, nominal_model, tilt_response

    rocket = load_rocket(args.rocket, args.set)
    if not (math.isfinite(args.t) and args.t >= 0.0):
        raise ValueError(f"--t {args.t}: allowed: a time >= 0 s")
    model = nominal_model(rocket)  # the compiled model, built once for everything below
    lm = linear_model(model, args.t, servo_delay=not args.no_servo_delay)
    op = lm.point
    np.set_printoptions(precision=5, suppress=False, linewidth=120)
    print(f"{rocket.name}: linear model at t = {op.t_s:g} s (nominal flight: calm air, no misalignment, the PID)")
    print(f"  operating point: u {op.u_m_s:.3f} m/s, altitude {op.altitude_m:.2f} m, thrust {op.thrust_n:.2f} N, "
          f"mass {op.mass_kg:.4f} kg, Iy {op.iy_kg_m2:.5f} kg m2, CG {op.cg_m:.4f} m, CP {op.cp_m:.4f} m, "
          f"Mach {op.mach:.3f}")
    print(f"  states: {', '.join(lm.state_names)}; input: actuator command (rad); outputs: theta, Q")
    for label, m in (("A", lm.A), ("B", lm.B), ("C", lm.C), ("D", lm.D)):
        print(f"  {label} =\n{textwrap.indent(np.array2string(m), '    ')}")
    print(f"  open-loop poles (continuous): {_fmt_poles(lm.poles())}")
    print(f"  zeros (command -> theta):     {_fmt_poles(lm.zeros())}")
    check = tilt_response(model, args.t, dtheta_rad=math.radians(0.3), horizon_s=0.2)
    k = len(check["t_s"]) - 1
    nonlin, lin = math.degrees(check["dtheta_rad"][k]), math.degrees(check["linear_dtheta_rad"][k])
    print(f"  check against the simulator (0.3 deg tilt, 0.2 s, command held): dtheta {nonlin:.4f} deg nonlinear"
          f" vs {lin:.4f} deg linear")

    name, gains, make_loop, sweep = _controller(args, rocket, model)
    loop = make_loop(lm)
    mg = loop_margins(loop)
    rates = {"controller": 1.0 / rocket.simulation.controller_dt_s, "servo": 1.0 / rocket.actuator.servo_period_s}
    xo = mg.max_crossover_hz if math.isfinite(mg.max_crossover_hz) else mg.crossover_hz
    rate_check = sample_rate_check(xo, rates) if math.isfinite(xo) else {}
    print(f"\nloop with the {name} (broken at the actuator command, ZOH at {rocket.simulation.controller_dt_s:g} s"
          f"{', servo latch delay as Pade' if not args.no_servo_delay else ''})")
    verdict = "STABLE" if mg.stable else "UNSTABLE"
    nyq = "agrees" if mg.nyquist_agrees else "DISAGREES"
    print(f"  closed loop: {verdict} (Nyquist {nyq}; open-loop unstable poles {mg.open_loop_unstable})")
    print(f"  phase margin {mg.phase_margin_deg:.2f} deg at {mg.crossover_hz:.3f} Hz; gain margin "
          f"+{mg.gain_margin_db:.2f} dB / {mg.gain_margin_lower_db:.2f} dB (the loop gain may rise or fall by these);"
          f" delay margin {mg.delay_margin_s * 1e3:.1f} ms")
    print(f"  least-damped closed-loop pole: wn {mg.least_damped_wn_rad_s:.3g} rad/s, zeta {mg.least_damped_zeta:.3f}")
    for rname, r in rate_check.items():
        print(f"  {rname} rate {r['rate_hz']:g} Hz = {r['ratio']:.1f} x crossover: {r['status']}"
              + (" (" + "; ".join(r["warnings"]) + ")" if r.get("warnings") else ""))
    across: list[dict[str, Any]] = []
    burn = None
    if args.across_burn is not None:
        import time

        from rocket_env.linear.burn_margins import burn_plant

        if args.across_burn < 0:
            raise ValueError(f"--across-burn {args.across_burn}: allowed: a number of table rows >= 0")
        plant = burn_plant(model, args.burn_spacing, through_tail_off=args.through_tail_off,
                           servo_delay=not args.no_servo_delay)
        t0 = time.perf_counter()
        burn = sweep(plant)
        sweep_s = time.perf_counter() - t0
        across = _burn_rows(burn, args.across_burn)
        _print_burn(burn, plant.times, across, plant.build_s, sweep_s)
    if args.plot and args.plot != "none":
        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        paths = [plot_bode(loop, out / "bode.png"), plot_nyquist(loop, out / "nyquist.png"),
                 plot_root_locus(loop, out / "root_locus.png")]
        if burn is not None:
            paths.append(plot_burn_margins(burn, out / "burn_margins.png", times=plant.times,
                                           title=f"{rocket.name}: {name}, loop broken at the actuator command"))
        print(f"\nplots: {', '.join(str(p) for p in paths)}")
    if args.json:
        ad, bd, c, d = lm.discrete()
        doc: dict[str, Any] = {
            "rocket": rocket.name, "t_s": op.t_s, "operating_point": op.__dict__, "state_names": list(lm.state_names),
            "A": lm.A.tolist(), "B": lm.B.tolist(), "C": lm.C.tolist(), "D": lm.D.tolist(),
            "Ad": ad.tolist(), "Bd": bd.tolist(), "controller_dt_s": lm.controller_dt_s,
            "open_loop_poles": _cplx(lm.poles()), "discrete_open_loop_poles": _cplx(lm.poles(discrete=True)),
            "zeros_theta": _cplx(lm.zeros()), "controller": {"name": name, **gains},
            "closed_loop_poles": _cplx(mg.closed_loop_poles), "stable": mg.stable,
            "phase_margin_deg": mg.phase_margin_deg, "gain_margin_db": mg.gain_margin_db,
            "gain_margin_lower_db": mg.gain_margin_lower_db, "crossover_hz": mg.crossover_hz,
            "delay_margin_s": mg.delay_margin_s, "margins": mg.as_dict(), "sample_rate": rate_check,
            "across_burn": across,
            "burn_margins": None if burn is None else {"check_times": plant.times.as_dict(), **burn.as_dict()},
            "tilt_check": {k2: v.tolist() for k2, v in check.items()},
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        write_json(args.json, to_json(doc, default=str))
        print(f"json: {args.json}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("linearize", help="linear model, loop margins and plots at a time of the burn")
    p.add_argument("rocket", nargs="?", default=None, help="rocket .toml file or built-in name (default: tvc)")
    p.add_argument("--t", type=float, default=1.0, help="time of the nominal flight, s (default 1.0)")
    for flag in ("kp", "ki", "kd", "k_damping"):
        p.add_argument(f"--{flag.replace('_', '-')}", dest=flag, type=float,
                       help=f"PID {flag} (rad/rad units, before the reduction; default: the rocket file's)")
    p.add_argument("--lqr", action="store_true", help="analyse the scheduled LQR (with its observer) instead")
    p.add_argument("--robust", action="store_true", help="analyse the robust LMI gain (with the observer) instead")
    p.add_argument("--integral-weight", dest="integral_weight", type=float, default=0.0,
                   help="LQR integral-state weight (default 0: none)")
    p.add_argument("--no-servo-delay", dest="no_servo_delay", action="store_true",
                   help="leave the servo latch's hold delay out of the model")
    p.add_argument("--across-burn", dest="across_burn", type=int, nargs="?", const=0, default=None, metavar="N",
                   help="also check the margins along the burn, lift-off to the start of tail-off (every <= 25 "
                        "ms, the thrust peak, the steepest thrust change, the tail-off start) and print the "
                        "minima with their times; N: list N of the check times as a table (default: the times "
                        "of the minima)")
    p.add_argument("--burn-spacing", dest="burn_spacing", type=float, default=0.025, metavar="S",
                   help="largest gap between the burn check times, s (default 0.025)")
    p.add_argument("--through-tail-off", dest="through_tail_off", action="store_true",
                   help="run the burn check on through the motor's tail-off to burnout")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE", help="override a rocket-file field")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--plot", metavar="DIR|none", help="write bode.png, nyquist.png and root_locus.png here "
                   "(default and none: no plots)")
    p.set_defaults(func=cmd_linearize)
