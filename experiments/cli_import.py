"""``rocket-env import``: an OpenRocket design (``.ork``) written as a rocket file.

The design is read by :mod:`rocket_env.config.openrocket`; the written TOML (and the motor's
single-motor ``.eng`` beside it) is what ``fly``, ``tune`` and the envs take.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from rocket_env.config import load_rocket


def cmd_import(args: argparse.Namespace) -> int:
    from rocket_env.config.openrocket import import_ork, write_rocket_toml
    from rocket_env.physics.model import build_model, static_margin_calibers

    imp = import_ork(args.file, config=args.config, motor_files=tuple(args.motor or ()), stage=args.stage)
    out = Path(args.output) if args.output else Path(Path(args.file).stem.replace(" ", "_") + ".toml")
    try:
        toml_path, eng_path = write_rocket_toml(imp, out)
    except OSError as exc:
        raise ValueError(f"{out}: cannot be written ({type(exc).__name__}: {exc.strerror or exc})") from None
    rocket = load_rocket(toml_path)  # read back as every command will read it
    model = build_model(rocket)
    b, m = rocket.body, rocket.mass
    print(f"design      : {Path(args.file).name} -> {toml_path} (motor curve {eng_path.name})")
    print(f"rocket      : {rocket.name}")
    print(f"body        : {rocket.body.nose_shape} nose {b.nose_length_m * 1000:.1f} mm, "
          f"length {b.length_m * 1000:.1f} mm, "
          f"diameter {b.max_diameter_m * 1000:.1f} mm")
    for f in rocket.fins:
        print(f"fins        : {f.name}: {f.count} x root {f.root_chord_m * 1000:.1f} mm, "
              f"tip {f.tip_chord_m * 1000:.1f} mm, "
              f"span {f.span_m * 1000:.1f} mm at {f.root_le_m * 1000:.1f} mm")
    print(f"mass        : {imp.dry_mass_kg * 1000:.1f} g without the motor; liftoff {m.liftoff_kg * 1000:.1f} g "
          f"(CG {m.cg_liftoff_m * 1000:.1f} mm, Iy {m.iy_liftoff_kg_m2:.4g} kg m^2), "
          f"burnout {m.burnout_kg * 1000:.1f} g")
    mo = rocket.motor.motor
    print(f"motor       : {mo.manufacturer} {mo.name}, {mo.total_impulse_ns:.1f} N s over {mo.burn_time_s:.2f} s, "
          f"nozzle at {rocket.motor.mount_m * 1000:.1f} mm")
    margin = static_margin_calibers(model)
    print(f"static margin at liftoff: {margin:+.2f} cal{'  -- unstable' if margin < 0 else ''}")
    print(f"launch      : OpenRocket defaults: rod {rocket.environment.rail_length_m:g} m at "
          f"{math.degrees(rocket.environment.rail_angle_rad):g} deg, wind {rocket.environment.wind_speed_m_s:g} m/s "
          f"(gust SD {rocket.environment.gust_sd_m_s:g} m/s), site {rocket.environment.site_altitude_m:g} m, ISA")
    for n in imp.notes:
        print(f"note        : {n}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``import`` sub-command."""
    ip = subparsers.add_parser("import", help="turn an OpenRocket design (.ork) into a rocket file")
    ip.add_argument("file", metavar="FILE.ork", help="the OpenRocket design")
    ip.add_argument("--config", metavar="ID",
                    help="motor configuration id or a unique prefix of it (default: the design's default)")
    ip.add_argument("--motor", action="append", metavar="FILE.eng",
                    help="RASP .eng (several motors each) or thrustcurve .csv file to find the motor in, before the "
                         "built-in motors (repeatable)")
    ip.add_argument("--stage", type=int, metavar="N",
                    help="multi-stage designs: fly stages 0..N (0 = the top) as one rigid rocket on stage N's motor, "
                         "the motors above carried unburnt")
    ip.add_argument("-o", "--output", metavar="rocket.toml",
                    help="rocket file to write (default: the design's name .toml here); the motor's .eng goes beside")
    ip.set_defaults(func=cmd_import)
