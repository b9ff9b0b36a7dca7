"""Fly one flight of the default TVC rocket through the Python API and plot it (no notebook).

Matplotlib's object API only (``matplotlib.figure.Figure``, no pyplot and no ``matplotlib.use``):
the figure is drawn and saved without touching the process's backend, so the same code runs in a
script, a notebook or a server.

    python examples/plot_flight.py [--out flight.png] [--duration 6] [--wind 2] [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from rocket_env.config import load_rocket
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.sim import simulate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="flight.png", help="PNG to write (default flight.png)")
    ap.add_argument("--duration", type=float, default=6.0, help="flight time, s (the small-budget flag; default 6)")
    ap.add_argument("--wind", type=float, default=2.0, help="mean wind, m/s toward +Z (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the gusts (default 0)")
    args = ap.parse_args(argv)

    rocket = load_rocket("tvc", [f"environment.wind_speed_m_s={args.wind}", f"simulation.duration_s={args.duration}"])
    flight = simulate(rocket, SeedPID.for_rocket(rocket), rng=np.random.default_rng(args.seed))
    t = flight.channel("t_s", 0)
    events = flight.event_times(0)
    burn_end = events.get("burnout", float(t[-1]))

    fig = Figure(figsize=(8, 6), layout="constrained")
    ax_att, ax_alt = fig.subplots(2, 1, sharex=True)
    ax_att.plot(t, np.degrees(flight.channel("theta_rad", 0)), label="pitch theta")
    ax_att.plot(t, np.degrees(flight.channel("actuator_rad", 0)), label="TVC mount angle")
    ax_att.axvspan(events.get("liftoff", 0.0), burn_end, color="0.9", label="powered flight")
    ax_att.set_ylim(-12, 12)  # the burn's few degrees; after burnout the finless rocket tumbles off-scale
    ax_att.set_ylabel("deg")
    ax_att.legend(loc="upper left")
    ax_alt.plot(t, flight.channel("altitude_m", 0), color="tab:green", label="altitude")
    ax_alt.set_ylabel("altitude (m)")
    ax_alt.set_xlabel("time (s)")
    ax_thrust = ax_alt.twinx()
    ax_thrust.plot(t, flight.channel("thrust_n", 0), color="tab:red", label="thrust")
    ax_thrust.set_ylabel("thrust (N)")
    lines = ax_alt.get_lines() + ax_thrust.get_lines()
    ax_alt.legend(lines, [line.get_label() for line in lines], loc="upper left")
    fig.suptitle(f"{rocket.name}: seed PID, {args.wind:g} m/s wind")

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    summary = flight.summary(0)
    theta_burn_rad = summary["max_abs_theta_burn_rad"]
    assert isinstance(theta_burn_rad, float)
    top = (f"apogee {summary['apogee_m']:.1f} m at {summary['apogee_time_s']:.2f} s" if "apogee" in events
           else f"highest point so far {summary['apogee_m']:.1f} m (the flight ended before apogee)")
    print(f"{top}; max |theta| in the burn {np.degrees(theta_burn_rad):.2f} deg; wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
