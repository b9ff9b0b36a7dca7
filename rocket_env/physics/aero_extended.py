"""Geometry of the ``extended`` aerodynamic model (``[aero] model = "extended"``), computed once in Python.

The seed's specification (seed 000, S0-BODY / S0-FIN / S0-DRAG) stays the default model; the
extended model changes it where the specification is weak, following Barrowman's method as
OpenRocket (Niskanen 2009/2013, ``SymmetricComponentCalc``, ``FinSetCalc``, ``TubeCalc``,
``RailButtonCalc``) and RocketPy (``NoseCone``, ``Fins.evaluate_single_fin_lift_coefficient``)
implement it. docs/aero_extended.md gives the equations side by side with the seed's.

Everything here is a table or a coefficient that :func:`rocket_env.physics.model.build_model`
puts into the design's bundle, so the compiled per-substep code reads the model from data and
the ``seed`` path runs the same arithmetic as before:

* the nose row of the component table becomes two rows: the Barrowman (potential) term at the
  Barrowman CP ``l - V/A_base`` (OpenRocket ``SymmetricComponentCalc``; RocketPy
  ``NoseCone.k = 1 - V/(A l)``), and the Galejs body-lift term at the nose's planform centroid
  (0.624 l for the tangent ogive of fineness 4; the seed puts both at 0.4625 l), with the plan
  area integrated from the profile;
* the fin table's columns (:data:`rocket_env.physics.fins.F_AR`, ``F_KTB``, ``F_COS_SWEEP``,
  ``F_PG_COS``, ``F_BETA2_FLOOR``): the thin-airfoil section slope 2 pi (the scale
  :data:`SECTION_SLOPE_SCALE` folded into the aspect ratio and interference columns),
  Prandtl-Glauert 1/beta held at Mach 0.8 (RocketPy ``AeroSurface._beta``) and the mid-chord
  sweep (Barrowman 1967 / RocketPy ``gamma_c``);
* the friction area factor with the fins' wetted area (OpenRocket ``FinSetCalc.calculateFrictionCD``:
  C_f (1 + 2 t / MAC) 2 A_fin per fin);
* a Mach -> C_D table of the launch lugs and rail buttons (OpenRocket ``TubeCalc`` /
  ``RailButtonCalc``), evaluated in the ISA at the launch site.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from rocket_env.physics.atmosphere import isa
from rocket_env.physics.body import C_DA, C_KIND, C_PLAN, C_XC, KIND_OGIVE, nose_properties
from rocket_env.physics.drag import subsonic_base_cd
from rocket_env.physics.fins import CL_ALPHA_RAD, CL_VALUE

PG_MACH_CAP = 0.8  # beta = sqrt(1 - M^2) held at M = 0.8 above it (RocketPy AeroSurface._beta, Barrowman 1979)
THIN_AIRFOIL_SLOPE = 2.0 * math.pi  # 2-D lift slope of a thin airfoil, 1/rad
TABLE_SLOPE_0 = float(CL_VALUE[1] / CL_ALPHA_RAD[1])  # the NACA-0009 table's initial slope, 5.663 /rad (S0-FIN-5)
# The extended model scales the seed's full-range section secant slope by this constant, so the
# slope at alpha -> 0 is the thin-airfoil 2 pi and the shape over the full range is the table's.
SECTION_SLOPE_SCALE = THIN_AIRFOIL_SLOPE / TABLE_SLOPE_0
PG_BETA2_FLOOR = 1.0 - PG_MACH_CAP * PG_MACH_CAP  # beta^2 floor that holds beta at its Mach-0.8 value

# OpenRocket RailButtonCalc: C_D of a circular cylinder against Mach (Gowen & Perkins, NACA TN 2960, fig 7)
_BUTTON_MACH = np.array([0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 1.0, 1.6, 2.0, 2.8, 100.0])
_BUTTON_CD = np.array([1.2, 1.22, 1.25, 1.3, 1.4, 1.5, 1.6, 2.1, 1.5, 1.45, 1.33, 1.33])
PROTUBERANCE_MACH = np.round(np.arange(0.0, 3.0001, 0.05), 10)  # grid of the protuberance C_D table


def extended_components(components: np.ndarray, nose_shape: str, nose_parameter: float | None) -> np.ndarray:
    """The component table of the extended model: the nose row split into its Barrowman row (the
    area change at the CP ``l - V/A_base``, no plan area) and its body-lift row (plan area and
    planform centroid from the profile, no area change), both from
    :func:`rocket_env.physics.body.nose_properties` of the nose ``nose_shape`` / ``nose_parameter``.
    Both keep kind "ogive" (never split at the CG); the other rows are the seed's.
    """
    nose = components[0]
    plan, centroid, _, cp = nose_properties(nose_shape, nose_parameter, float(nose[1]), float(nose[3]))
    barrowman = nose.copy()
    barrowman[C_KIND], barrowman[C_PLAN], barrowman[C_XC] = KIND_OGIVE, 0.0, cp
    lift = nose.copy()
    lift[C_KIND], lift[C_PLAN], lift[C_XC], lift[C_DA] = KIND_OGIVE, plan, centroid, 0.0
    return np.ascontiguousarray(np.vstack([barrowman, lift, components[1:]]))


def midchord_sweep_rad(root_chord_m: float, tip_le_offset_m: float, tip_chord_m: float, span_m: float) -> float:
    """Sweep of the mid-chord line (rad), Barrowman 1967 / RocketPy ``gamma_c`` / OpenRocket ``FinSetCalc``."""
    return math.atan((tip_le_offset_m + 0.5 * tip_chord_m - 0.5 * root_chord_m) / span_m)


def mac_length_m(root_chord_m: float, tip_chord_m: float) -> float:
    """Mean aerodynamic chord (m) of a trapezoidal fin: (2/3)(c_r + c_t - c_r c_t / (c_r + c_t))."""
    cr, ct = root_chord_m, tip_chord_m
    return 2.0 / 3.0 * (cr + ct - cr * ct / (cr + ct))


def fin_friction_area(fins: Sequence, a_ref_m2: float) -> float:
    """Fin skin-friction area factor on A_ref: sum over fin sets of count (1 + 2 t/MAC) 2 A_fin / A_ref
    (both faces), multiplied by the body's C_f like the body's own factor (OpenRocket
    ``FinSetCalc.calculateFrictionCD``, Niskanen 2009 eq 3.85)."""
    total = 0.0
    for f in fins:
        area = 0.5 * (f.root_chord_m + f.tip_chord_m) * f.span_m
        total += f.count * (1.0 + 2.0 * f.thickness_m / mac_length_m(f.root_chord_m, f.tip_chord_m)) * 2.0 * area
    return total / a_ref_m2


def stagnation_cd(mach: float) -> float:
    """Stagnation-pressure C_D of a blunt face (OpenRocket ``BarrowmanCalculator.calculateStagnationCD``)."""
    if mach <= 1.0:
        pressure = 1.0 + mach * mach / 4.0 + mach ** 4 / 40.0
    else:
        pressure = 1.84 - 0.76 / mach ** 2 + 0.166 / mach ** 4 + 0.035 / mach ** 6
    return 0.85 * pressure


def base_cd(mach: float) -> float:
    """Base-drag C_D (OpenRocket ``BarrowmanCalculator.calculateBaseCD``): the seed's subsonic term
    (:func:`rocket_env.physics.drag.subsonic_base_cd`), 0.25 / M above Mach 1."""
    return subsonic_base_cd(mach) if mach <= 1.0 else 0.25 / mach


def protuberance_cd(protuberances: Sequence, a_ref_m2: float, roughness_m: float, site_altitude_m: float,
                    mach: float) -> float:
    """Zero-lift C_D (on A_ref) of all launch lugs and rail buttons at ``mach`` in the ISA at the site.

    Launch lug (OpenRocket ``TubeCalc``): 0.7 (C_D,stag + C_D,base) over the lug's frontal ring plus
    the bore's Darcy friction f L/D (Swamee-Jain f, roughness ``roughness_m``) over the bore area.
    Rail button (OpenRocket ``RailButtonCalc``): the cylinder C_D of Gowen & Perkins at the mean
    Mach over the button in the body's boundary layer (thickness 0.37 x / Re_x^0.2 at its station),
    times C_D,stag, over height x outer diameter (the notch is not modelled).
    """
    if mach <= 0.0 or not protuberances:
        return 0.0
    _, _, rho, a_sound, mu = isa(site_altitude_m)
    v = mach * a_sound
    nu = mu / rho
    stag, base = stagnation_cd(mach), base_cd(mach)
    total = 0.0
    for pr in protuberances:
        r_out, r_in = 0.5 * pr.outer_diameter_m, 0.5 * pr.inner_diameter_m
        if pr.kind == "launch_lug":
            inner = math.pi * r_in * r_in
            frontal = math.pi * r_out * r_out - inner
            tube = 0.0
            if inner > 1e-12:
                d_in = 2.0 * r_in
                re = v * d_in / nu
                f = 0.25 / math.log10(roughness_m / (3.7 * d_in) + 5.74 / re ** 0.9) ** 2
                tube = f * pr.length_m / d_in
            cd = (tube * inner + 0.7 * (stag + base) * frontal) / a_ref_m2
        else:
            h = pr.length_m
            x = max(pr.station_m, 1e-3)
            delta = 0.37 * x / (v * x / nu) ** 0.2
            m_eff = (h - 0.5 * delta) * mach / h if h > delta else 0.5 * h / delta * mach
            cyl = float(np.interp(m_eff, _BUTTON_MACH, _BUTTON_CD)) * m_eff * m_eff / (mach * mach)
            cd = cyl * stag * h * pr.outer_diameter_m / a_ref_m2
        total += pr.count * cd
    return total


def protuberance_cd_table(protuberances: Sequence, a_ref_m2: float, roughness_m: float,
                          site_altitude_m: float) -> np.ndarray:
    """(n, 2) Mach -> protuberance C_D on :data:`PROTUBERANCE_MACH` (one zero row when there are none)."""
    if not protuberances:
        return np.zeros((1, 2))
    cds = [protuberance_cd(protuberances, a_ref_m2, roughness_m, site_altitude_m, float(m)) for m in PROTUBERANCE_MACH]
    return np.column_stack([PROTUBERANCE_MACH, cds])


__all__ = [
    "PG_BETA2_FLOOR", "PG_MACH_CAP", "PROTUBERANCE_MACH", "SECTION_SLOPE_SCALE", "THIN_AIRFOIL_SLOPE", "base_cd",
    "extended_components", "fin_friction_area", "mac_length_m", "midchord_sweep_rad", "protuberance_cd",
    "protuberance_cd_table", "stagnation_cd",
]
