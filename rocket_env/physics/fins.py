"""Fin aerodynamics (S0-FIN-1..12): NACA-0009 full-range section data, Diederich's method,
attached/detached aspect ratio and fin-body interference.

Geometry is computed once in Python (:func:`fin_geometry`); :func:`fin_coefficients_model` on a
fin-table row is the compiled per-substep term (:func:`fin_coefficients` is the seed's model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from rocket_env.physics.constants import DETACHED_AR_FACTOR, FIN_CN_ALPHA_0

# S0-FIN-2: C_l of the NACA-0009 with the stall removed (deg : C_l). Symmetry about 90 deg is
# enforced exactly by mirroring the 0-90 deg half, C_l(180 - a) = -C_l(a) (S0-FIN-2 [REC]).
_CL_HALF_DEG = np.array([0.0, 7.83, 41.54, 52.36, 62.74, 90.0])
_CL_HALF = np.array([0.0, 0.7739, 1.1043, 1.0261, 0.8087, 0.0])
CL_ALPHA_RAD = np.radians(np.concatenate([_CL_HALF_DEG, 180.0 - _CL_HALF_DEG[-2::-1]]))
CL_VALUE = np.concatenate([_CL_HALF, -_CL_HALF[-2::-1]])

# S0-FIN-3: C_d (deg : C_d), as digitised (both ends ~0.001).
_CD_DEG = np.array([0.0, 10.61, 22.82, 43.80, 63.59, 77.40, 88.63, 102.66, 112.30, 124.36, 135.21, 142.45,
                    152.91, 161.55, 169.18, 174.20, 179.62, 180.0])
CD_ALPHA_RAD = np.radians(_CD_DEG)
CD_VALUE = np.array([0.0010, 0.1132, 0.3267, 1.0540, 1.5608, 1.7624, 1.8075, 1.7606, 1.5891, 1.3457, 1.0581,
                     0.8183, 0.4785, 0.2629, 0.1393, 0.0556, 0.0120, 0.0009])

# Columns of the fin table built by rocket_env.physics.model from fin_geometry(). The aerodynamic
# model (rocket_env.physics.aero_extended) is folded into them at build time, so the per-substep
# arithmetic is the seed's in both models: F_AR and F_KTB carry the section-slope scale s of the
# model (aspect ratio / s and K_T(B) s: Diederich's C_Na(s c, A) = s C_Na(c, A / s); s = 1 in the
# seed's model), F_PG_COS the cosine in the compressibility factor (the sweep's in the seed's
# model, 1 for Prandtl-Glauert) and F_BETA2_FLOOR the floor on 1 - M^2 F_PG_COS^2 (a guard in the
# seed's model, 1 - 0.8^2 to hold Prandtl-Glauert at Mach 0.8).
F_XCP, F_SCALE, F_AR, F_COS_SWEEP, F_KTB, F_IS_CONTROL, F_PG_COS, F_BETA2_FLOOR = range(8)
N_FIN_COLS = 8
SEED_BETA2_FLOOR = 1e-6  # the seed's guard on 1 - M^2 cos^2(sweep) (S0-FIN-8)


@njit(cache=True, _nrt=False)
def interp_table(x: float, xs: np.ndarray, ys: np.ndarray) -> float:
    """Linear interpolation in an increasing table, end values held."""
    n = xs.shape[0]
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    i = 1
    while xs[i] < x:
        i += 1
    x0 = xs[i - 1]
    return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - x0) / (xs[i] - x0)


@njit(cache=True)
def section_coefficients(alpha_abs_rad: float) -> tuple[float, float, float, float]:
    """2-D (C_l, C_d, C_n, C_a) at |alpha| in [0, pi] (S0-FIN-2..4, eq 2.12; C_a does not change sign)."""
    cl = interp_table(alpha_abs_rad, CL_ALPHA_RAD, CL_VALUE)
    cd = interp_table(alpha_abs_rad, CD_ALPHA_RAD, CD_VALUE)
    s = math.sin(alpha_abs_rad)
    c = math.cos(alpha_abs_rad)
    return cl, cd, cl * c + cd * s, -cl * s + cd * c


@njit(cache=True)
def diederich_cn_alpha(cn_alpha_2d: float, aspect_ratio: float, cos_sweep: float, mach: float) -> float:
    """3-D normal-force slope (1/rad) by Diederich's method, eqs 2.17-2.20 with eq 2.18 corrected:
    C_Na = F / (F sqrt(1 + 4/F^2) + 2) C_na,c cos(sweep)   (S0-FIN-8)."""
    return diederich_cn_alpha_pg(cn_alpha_2d, aspect_ratio, cos_sweep, mach, cos_sweep, SEED_BETA2_FLOOR)


@njit(cache=True)
def diederich_cn_alpha_pg(cn_alpha_2d: float, aspect_ratio: float, cos_sweep: float, mach: float, pg_cos: float,
                          beta2_floor: float) -> float:
    """:func:`diederich_cn_alpha` with the compressibility factor 1/sqrt(max(1 - M^2 pg_cos^2,
    beta2_floor)): ``pg_cos = cos_sweep`` and :data:`SEED_BETA2_FLOOR` is the seed's (S0-FIN-8),
    ``pg_cos = 1`` and a floor of 1 - 0.8^2 is Prandtl-Glauert held at Mach 0.8 as RocketPy applies
    it (``AeroSurface._beta``). The formula is Diederich's planform correlation as Barrowman 1967,
    OpenRocket ``FinSetCalc`` and RocketPy ``Fins.evaluate_single_fin_lift_coefficient`` write it."""
    cna_c = cn_alpha_2d / math.sqrt(max(1.0 - mach * mach * pg_cos * pg_cos, beta2_floor))
    if cna_c <= 0.0:
        return 0.0
    eta = cna_c / (2.0 * math.pi)
    f = aspect_ratio / (eta * cos_sweep)
    return f / (f * math.sqrt(1.0 + 4.0 / (f * f)) + 2.0) * cna_c * cos_sweep


@njit(cache=True)
def fin_coefficients(alpha_rad: float, aspect_ratio: float, cos_sweep: float, mach: float) -> tuple[float, float]:
    """Normal and axial coefficient of one fin set on its own area, per unit of (count/2) A_fin.

    C_N = -sign(alpha) C_Na(|alpha|) |alpha| with the secant slope C_n/|alpha| (eq 2.13, 5.65 /rad
    at alpha = 0) through Diederich (S0-FIN-5, -8, -11); a positive alpha gives a negative C_N
    (S0-CONV-6). C_a is the 2-D value with no 3-D correction (S0-FIN-9).
    """
    return fin_coefficients_model(alpha_rad, aspect_ratio, cos_sweep, mach, cos_sweep, SEED_BETA2_FLOOR)


@njit(cache=True)
def fin_coefficients_model(alpha_rad: float, aspect_ratio: float, cos_sweep: float, mach: float, pg_cos: float,
                           beta2_floor: float) -> tuple[float, float]:
    """:func:`fin_coefficients` with the fin table's compressibility columns (``F_PG_COS``,
    ``F_BETA2_FLOOR``) through :func:`diederich_cn_alpha_pg`; the seed's model is
    ``(cos_sweep, SEED_BETA2_FLOOR)``. A section-slope scale is in ``aspect_ratio`` and the
    caller's interference factor (see the fin-table columns)."""
    a = abs(alpha_rad)
    if a > math.pi:
        a = 2.0 * math.pi - a
    _, _, cn, ca = section_coefficients(a)
    slope = cn / a if a > 1e-9 else FIN_CN_ALPHA_0
    cn3 = diederich_cn_alpha_pg(slope, aspect_ratio, cos_sweep, mach, pg_cos, beta2_floor) * a
    return (-cn3 if alpha_rad > 0.0 else cn3), ca


@dataclass(frozen=True)
class FinGeometry:
    """Derived planform of one fin set (S0-GEO-3..5, S0-FIN-6/7/10), SI units."""

    area_m2: float
    aspect_ratio: float
    aspect_ratio_attached: float
    cp_m: float
    mac_span_m: float
    sweep_rad: float
    k_tb: float
    body_radius_m: float


def fin_geometry(root_le_m: float, root_chord_m: float, tip_le_offset_m: float, tip_chord_m: float,
                 span_m: float, attached: bool, body_radius_m: float) -> FinGeometry:
    """Fin area, aspect ratio (eq 2.14, 2.16), MAC quarter-chord CP (S0-GEO-4), quarter-chord
    sweep (S0-GEO-5) and interference factor K_T(B) = 1 + r_t/(b + r_t) (eq 2.23, attached only)."""
    cr, ct, xs, b = root_chord_m, tip_chord_m, tip_le_offset_m, span_m
    area = 0.5 * (cr + ct) * b
    ar_att = 2.0 * b * b / area
    x_f = root_le_m + xs / 3.0 * (cr + 2.0 * ct) / (cr + ct) + (cr * cr + ct * ct + cr * ct) / (6.0 * (cr + ct))
    sweep = math.atan(((xs + 0.25 * ct) - 0.25 * cr) / b)
    return FinGeometry(
        area_m2=area,
        aspect_ratio=ar_att if attached else DETACHED_AR_FACTOR * ar_att,
        aspect_ratio_attached=ar_att,
        cp_m=x_f,
        mac_span_m=b / 3.0 * (cr + 2.0 * ct) / (cr + ct),
        sweep_rad=sweep,
        k_tb=1.0 + body_radius_m / (b + body_radius_m) if attached else 1.0,
        body_radius_m=body_radius_m,
    )
