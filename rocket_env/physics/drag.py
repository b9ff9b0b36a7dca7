"""Axial force: zero-lift drag as in Niskanen / OpenRocket and its angle-of-attack multiplier (S0-DRAG-1..4)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# S0-DRAG-4: C_A = C_D0 * factor(|alpha|).
AXIAL_FACTOR_ALPHA_RAD = np.radians(np.array([0.0, 17.0, 70.0, 90.0, 110.0, 163.0, 180.0]))
AXIAL_FACTOR = np.array([1.0, 1.3, 0.0978, 0.0, -0.0978, -1.3, -1.0])

FRUSTUM_PRESSURE_CD = 0.8  # 0.8 sin^2(phi) per frustum (S0-DRAG-3)
BACKWARDS_BASE_CD = 1.0  # the aft face leads when |alpha| > 90 deg (S0-DRAG-3)


@njit(cache=True)
def skin_friction_cf(reynolds: float, roughness_ratio: float, mach: float) -> float:
    """Skin-friction coefficient C_f (S0-DRAG-1/2); ``roughness_ratio`` = R_s / L."""
    re_crit = 51.0 * roughness_ratio ** -1.039
    if reynolds < 1.0e5:
        cf = 1.48e-2
    elif reynolds < re_crit:
        d = 1.5 * math.log(reynolds) - 5.6
        cf = 1.0 / (d * d)
    else:
        cf = 0.032 * roughness_ratio ** 0.2
    return cf * (1.0 - 0.1 * mach * mach)


@njit(cache=True)
def subsonic_base_cd(mach: float) -> float:
    """Base-drag coefficient on the base area below Mach 1: 0.12 + 0.13 M^2 (S0-DRAG-3)."""
    return 0.12 + 0.13 * mach * mach


@njit(cache=True)
def body_cd0(reynolds: float, mach: float, roughness_ratio: float, friction_area_factor: float,
             pressure_cd: float, base_area_ratio: float, backwards: bool) -> float:
    """Zero-lift drag coefficient of the body on A_ref (S0-DRAG-2/3).

    ``friction_area_factor`` = (1 + 1/(2 f_B)) A_wet/A_ref, ``pressure_cd`` = sum of 0.8 sin^2(phi)
    |dA|/A_ref over frustums, ``base_area_ratio`` = A_base/A_ref.
    """
    cd = skin_friction_cf(reynolds, roughness_ratio, mach) * friction_area_factor + pressure_cd
    if backwards:
        return cd + BACKWARDS_BASE_CD * base_area_ratio
    return cd + subsonic_base_cd(mach) * base_area_ratio


def drag_geometry(components: np.ndarray, wetted_area_m2: float, length_m: float, diameter_m: float,
                  a_ref_m2: float) -> tuple[float, float, float]:
    """(friction_area_factor, pressure_cd, base_area_ratio) of the body (S0-DRAG-2/3); components
    as from :func:`rocket_env.physics.body.body_components`."""
    fineness = length_m / diameter_m
    friction = (1.0 + 1.0 / (2.0 * fineness)) * wetted_area_m2 / a_ref_m2
    pressure = 0.0
    for x0, x1, r0, r1, kind, *_ in components:
        if kind == 0.0:  # ogive nose: no pressure drag
            continue
        phi = math.atan((r1 - r0) / (x1 - x0))
        pressure += FRUSTUM_PRESSURE_CD * math.sin(phi) ** 2 * abs(math.pi * (r1 * r1 - r0 * r0)) / a_ref_m2
    r_base = components[-1, 3]
    return friction, pressure, math.pi * r_base * r_base / a_ref_m2
