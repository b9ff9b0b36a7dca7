"""Reference numbers from RocketPy for the extended aerodynamic model's tests (tests/data/rocketpy_reference.json).

Builds rockets of ours in RocketPy (same body, fins, mass, motor thrust curve, drag curve, launch
rail; no wind, ISA, constant gravity) and writes RocketPy's total C_N-alpha and CP at small angle
of attack and its apogee. RocketPy is an optional dependency (``pip install rocket-env[validate]``)
and is imported only here, inside :func:`reference`.

The drag curve both codes fly is our extended model's C_A(Mach) at zero angle of attack in the ISA
at the site (:func:`drag_curve`): RocketPy takes it as ``power_off_drag`` and ``power_on_drag``,
our flight as ``[aero] cd_mach`` (less the fins' 2-D section C_A, which our model adds on top).

Rockets: ``passive`` as it is; ``active_fins`` with its canards attached (RocketPy has no
detached-fin aspect ratio) at zero deflection and no misalignment; OpenRocket's example "A simple
model rocket" (three fins and a launch lug) as ``rocket-env import`` reads it, from the OpenRocket
example designs in ``$ROCKET_ENV_OPENROCKET_DIR`` or ``<repo>/../shared/openrocket`` (GPL-3.0 files,
read where they are, never copied into the project).

    python -m experiments.validate_rocketpy [-o tests/data/rocketpy_reference.json]
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import Rocket, load_rocket
from rocket_env.jsonio import write_json
from rocket_env.physics.atmosphere import isa
from rocket_env.physics.dynamics import aerodynamics
from rocket_env.physics.fins import CD_VALUE, F_SCALE
from rocket_env.physics.model import RocketModel, build_model
from rocket_env.physics.params import P_CG0
from rocket_env.sim.simulate import simulate

FIXTURE = Path(__file__).resolve().parents[1] / "tests" / "data" / "rocketpy_reference.json"
MACHS = (0.1, 0.2, 0.3)  # where C_N-alpha and CP are compared
DRAG_MACH = tuple(round(m, 3) for m in np.arange(0.0, 1.2001, 0.02))
RAIL_LENGTH_M = 1.0
# rail angles from the vertical: the active-fins rocket is statically unstable without its
# controller (CP 5 mm ahead of the CG), so only its vertical flight is a comparison of the codes
RAIL_ANGLES_DEG = {"passive": (0.0, 5.0), "active_fins": (0.0,), "ork_simple_model_rocket": (0.0, 5.0)}
OPENROCKET_DIR = Path(os.environ.get("ROCKET_ENV_OPENROCKET_DIR",
                                    Path(__file__).resolve().parents[2] / "shared" / "openrocket"))
ORK_DESIGN, ORK_MOTORS = "A simple model rocket.ork", "RASAero_Motors.eng"
ORK_CASE = "ork_simple_model_rocket"
_ork_files: dict[str, str] = {}
# case -> (rocket file or built-in name, overrides)
CASES: dict[str, tuple[str, list[str]]] = {
    "passive": ("passive", []),
    "active_fins": ("active_fins", ["fins.canards.attached=true", "actuator.misalignment_deg=0"]),
    ORK_CASE: ("", []),  # imported on first use: ork_rocket_file()
}
COMMON = ["environment.wind_speed_m_s=0", "environment.gust_sd_m_s=0"]


def ork_available() -> bool:
    """Whether the OpenRocket example design of the imported case is where :data:`OPENROCKET_DIR` says."""
    return (OPENROCKET_DIR / ORK_DESIGN).is_file() and (OPENROCKET_DIR / ORK_MOTORS).is_file()


def ork_rocket_file() -> str:
    """The imported case's rocket file: the example design imported once per process into a temporary folder."""
    if "toml" not in _ork_files:
        from rocket_env.config.openrocket import import_ork, write_rocket_toml

        if not ork_available():
            raise FileNotFoundError(f"{OPENROCKET_DIR / ORK_DESIGN}: not found; allowed: set "
                                    "ROCKET_ENV_OPENROCKET_DIR to the folder of OpenRocket's example designs")
        imp = import_ork(OPENROCKET_DIR / ORK_DESIGN, motor_files=(OPENROCKET_DIR / ORK_MOTORS,))
        out = Path(tempfile.mkdtemp(prefix="rocket-env-ork-")) / "simple_model_rocket.toml"
        _ork_files["toml"] = str(write_rocket_toml(imp, out)[0])
    return _ork_files["toml"]


def case_rocket(name: str, model: str = "extended", extra: list[str] | None = None) -> Rocket:
    """The rocket of case ``name`` as compared with RocketPy, in aerodynamic model ``model``."""
    file, overrides = CASES[name]
    file = ork_rocket_file() if name == ORK_CASE else file
    return load_rocket(file, overrides=overrides + COMMON + [f"aero.model={model}"] + (extra or []))


def _at_site(rocket: Rocket) -> tuple[RocketModel, float, float, float]:
    """(the rocket's model, ISA density kg/m^3, speed of sound m/s, viscosity Pa s at the site)."""
    _, _, rho, a_sound, mu = isa(rocket.environment.site_altitude_m)
    return build_model(rocket), rho, a_sound, mu


def normal_slope(rocket: Rocket, mach: float, alpha_rad: float = 1e-6) -> tuple[float, float]:
    """(total C_N-alpha 1/rad, CP m from the nose tip) of our compiled aerodynamics at small alpha,
    about the liftoff CG."""
    m, rho, a_sound, mu = _at_site(rocket)
    v = mach * a_sound
    res = aerodynamics(v * math.cos(alpha_rad), v * math.sin(alpha_rad), 0.0, 0.0, float(m.params[P_CG0]), mach, rho,
                       mu, m.params, m.tables)
    return -res.cn / alpha_rad, res.cn_x_m / res.cn


def drag_curve(rocket: Rocket) -> tuple[list[list[float]], float]:
    """(rows [Mach, C_A] of our model at zero alpha in the ISA at the site, the fins' section C_A)."""
    m, rho, a_sound, mu = _at_site(rocket)
    rows = []
    for mach in DRAG_MACH:
        mm = max(mach, 0.01)
        res = aerodynamics(mm * a_sound, 0.0, 0.0, 0.0, float(m.params[P_CG0]), mm, rho, mu, m.params, m.tables)
        rows.append([float(mach), float(res.ca)])
    fin_ca = float(np.sum(m.fins[:, F_SCALE]) * CD_VALUE[0])
    return rows, fin_ca


def our_apogee(name: str, rail_angle_deg: float, model: str) -> float:
    """Apogee (m above the site) of case ``name``'s flight in ``model`` with the drag curve of
    :func:`drag_curve` (the extended model's)."""
    rows, fin_ca = drag_curve(case_rocket(name, "extended"))
    table = "[" + ",".join(f"[{mach:g},{cd - fin_ca:.10g}]" for mach, cd in rows) + "]"
    r = case_rocket(name, model, [f"aero.cd_mach={table}", f"environment.rail_length_m={RAIL_LENGTH_M}",
                                               f"environment.rail_angle_deg={rail_angle_deg}",
                                               "simulation.stop_at_apogee=true", "simulation.duration_s=60"])
    apogee = simulate(r).summary()["apogee_m"]
    assert isinstance(apogee, float)
    return apogee


def reference(name: str) -> dict[str, Any]:
    """RocketPy's numbers for case ``name`` (imports rocketpy)."""
    import rocketpy

    r = case_rocket(name)
    b, ms = r.body, r.mass
    radius = 0.5 * b.max_diameter_m
    length = b.length_m
    rows, _ = drag_curve(r)
    env = rocketpy.Environment(gravity=r.environment.gravity_m_s2, elevation=r.environment.site_altitude_m,
                               max_expected_height=5000.0)
    motor = r.motor.motor
    mount = r.motor.mount_m
    prop = max(ms.liftoff_kg - ms.burnout_kg, 1e-5)  # RocketPy needs some propellant
    dry = ms.liftoff_kg - prop
    # propellant CG so that the liftoff CG is ours (the dry CG is our burnout CG)
    x_prop = (ms.cg_liftoff_m * ms.liftoff_kg - ms.cg_burnout_m * dry) / prop
    thrust = np.column_stack([motor.time_s, motor.thrust_n * r.motor.thrust_scale])
    rp_motor = rocketpy.GenericMotor(
        thrust_source=thrust.tolist(), burn_time=float(motor.time_s[-1]), chamber_radius=0.9 * radius,
        chamber_height=0.1, chamber_position=mount - x_prop, propellant_initial_mass=prop, nozzle_radius=0.3 * radius,
        dry_mass=0.0, center_of_dry_mass_position=0.0, nozzle_position=0.0, interpolation_method="linear",
    )
    rocket = rocketpy.Rocket(radius=radius, mass=dry, inertia=(ms.iy_burnout_kg_m2, ms.iy_burnout_kg_m2, 1e-4),
                             power_off_drag=rows, power_on_drag=rows, center_of_mass_without_motor=ms.cg_burnout_m,
                             coordinate_system_orientation="nose_to_tail")
    rocket.add_motor(rp_motor, position=mount)
    rocket.add_nose(length=b.nose_length_m, kind="tangent" if b.nose_shape == "ogive" else "conical", position=0.0)
    for f in r.fins:
        r_t = b.radius_at(f.root_le_m + 0.5 * f.root_chord_m)
        rocket.add_trapezoidal_fins(n=f.count, root_chord=f.root_chord_m, tip_chord=f.tip_chord_m, span=f.span_m,
                                    position=f.root_le_m, sweep_length=f.tip_le_offset_m, radius=r_t, name=f.name)
    out: dict[str, Any] = {"cn_alpha": {}, "cp_m": {}, "apogee_m": {}}
    for mach in MACHS:
        out["cn_alpha"][f"{mach:g}"] = float(rocket.total_lift_coeff_der(mach))
        out["cp_m"][f"{mach:g}"] = float(rocket.cp_position(mach))
    for angle in RAIL_ANGLES_DEG[name]:
        flight = rocketpy.Flight(rocket=rocket, environment=env, rail_length=RAIL_LENGTH_M, inclination=90.0 - angle,
                                 heading=0.0, terminate_on_apogee=True, max_time_step=0.01, rtol=1e-8)
        out["apogee_m"][f"{angle:g}"] = float(flight.apogee - env.elevation)
    out["drag_curve"] = rows
    out["length_m"] = length
    return out


def ours(name: str) -> dict[str, Any]:
    """Our numbers for case ``name`` in both aerodynamic models (for the README table)."""
    out: dict[str, Any] = {}
    for model in ("seed", "extended"):
        r = case_rocket(name, model)
        cna, cp = {}, {}
        for mach in MACHS:
            cna[f"{mach:g}"], cp[f"{mach:g}"] = normal_slope(r, mach)
        rows, _ = drag_curve(r)
        out[model] = {"cn_alpha": cna, "cp_m": cp, "ca_mach_0.2": next(cd for mach, cd in rows if mach == 0.2),
                      "apogee_m": {f"{a:g}": our_apogee(name, a, model) for a in RAIL_ANGLES_DEG[name]}}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=FIXTURE)
    args = ap.parse_args(argv)
    data: dict[str, Any] = {
        "rocketpy_version": importlib.metadata.version("rocketpy"), "date": datetime.date.today().isoformat(),
        "note": "RocketPy reference for tests/test_aero_extended.py; written by experiments/validate_rocketpy.py",
        "rail_length_m": RAIL_LENGTH_M, "cases": {}, "ours": {},
    }
    for name in CASES:
        data["cases"][name] = reference(name)
        data["ours"][name] = ours(name)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.output, data, end="\n")
    for name in CASES:
        ref, mine = data["cases"][name], data["ours"][name]
        print(f"{name}: RocketPy CNa {ref['cn_alpha']} CP {ref['cp_m']} apogee {ref['apogee_m']}")
        for model in ("seed", "extended"):
            print(f"  {model}: CNa {mine[model]['cn_alpha']} CP {mine[model]['cp_m']} apogee {mine[model]['apogee_m']}")


if __name__ == "__main__":
    main()
