"""Body aerodynamics: extended Barrowman per component (S0-BODY-1..3) and pitch damping (S0-BODY-4/5).

Geometry is computed once in Python (:func:`body_components`, :func:`pitch_damping_table`); the
compiled per-substep terms are :func:`barrowman_cn` and :func:`galejs_cn`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rocket_env.config.rocket import nose_radius
from rocket_env.physics.constants import CROSSFLOW_CD

OGIVE_PLAN_AREA_FACTOR = 2.0 / 3.0  # plan area = (2/3) l d (S0-GEO-1)
OGIVE_CENTROID_FACTOR = 0.4625  # planform centroid = 0.4625 l from the tip (S0-GEO-1)

# Columns of the component table built by body_components().
C_X_FORE, C_X_AFT, C_R_FORE, C_R_AFT, C_KIND, C_PLAN, C_XC, C_DA = range(8)
N_COMPONENT_COLS = 8
# kind "ogive" is every curved nose (one row, not split at the CG, no frustum pressure drag)
KIND_OGIVE, KIND_FRUSTUM = 0.0, 1.0


def nose_properties(shape: str, parameter: float | None, length_m: float, radius_m: float,
                    n_panels: int = 400) -> tuple[float, float, float, float]:
    """Plan area (m^2), planform centroid (m from the tip), volume (m^3) and Barrowman CP (m from
    the tip) of a nose of :func:`rocket_env.config.rocket.nose_radius` (S0-GEO-1/2, eq 2.6).

    Numerical: 8-point Gauss-Legendre on ``n_panels`` panels graded as x = L s^2 toward the tip,
    where the power and Haack profiles have an infinite slope. The Barrowman CP of a nose from
    radius 0 to R is x = L - V / (pi R^2) (Barrowman's X = (L A(L) - V) / (A(L) - A(0))): 2/3 L
    for a cone, 0.4643 L for a tangent ogive of fineness 4.
    """
    gx, gw = np.polynomial.legendre.leggauss(8)
    s = np.linspace(0.0, 1.0, n_panels + 1)
    lo, hi = s[:-1, None], s[1:, None]
    u = 0.5 * (hi - lo) * gx + 0.5 * (hi + lo)
    w = 0.5 * (hi - lo) * gw
    x = length_m * u * u
    wx = w * 2.0 * length_m * u  # dx = 2 L s ds
    r = nose_radius(shape, parameter, length_m, radius_m, x)
    plan = float(np.sum(wx * 2.0 * r))
    centroid = float(np.sum(wx * 2.0 * r * x)) / plan if plan > 0.0 else 0.5 * length_m
    volume = float(np.sum(wx * math.pi * r * r))
    cp = length_m - volume / (math.pi * radius_m * radius_m)
    return plan, centroid, volume, cp


def frustum_properties(x0: float, x1: float, r0: float, r1: float) -> tuple[float, float, float]:
    """Plan area (m^2), planform centroid station (m) and wetted area (m^2) of a frustum (S0-GEO-1)."""
    length = x1 - x0
    plan = length * (r0 + r1)
    centroid = x0 + (length * (2.0 * r1 + r0) / (3.0 * (r0 + r1)) if r0 + r1 > 0.0 else 0.5 * length)
    wetted = math.pi * (r0 + r1) * math.hypot(r1 - r0, length)
    return plan, centroid, wetted


def body_components(nose_shape: str, stations_m: tuple[tuple[float, float], ...],
                    nose_parameter: float | None = None) -> np.ndarray:
    """Component table (n, 8) of the body: nose then one frustum/cylinder per station pair.

    Columns: fore and aft station (m), fore and aft radius (m), kind (0 curved nose, 1 frustum; a
    cone nose is a frustum from radius 0), plan area (m^2), CP station (m; a frustum's planform
    centroid, S0-GEO-2; the tangent ogive's 0.4625 l, S0-GEO-1) and the Barrowman area change
    A_aft - A_fore (m^2, eq 2.6). The tangent ogive and the cone rows are the seed's; the other
    noses (secant ogive, ellipsoid, power, parabolic, Haack) take their numerical plan area and
    their Barrowman CP (:func:`nose_properties`), the station the seed's ogive row stands for.
    """
    ln, dn = stations_m[0]
    rows = []
    rn = dn / 2.0
    tangent_ogive = nose_shape == "ogive" and (nose_parameter is None or nose_parameter == 1.0)
    if nose_shape == "cone":
        kind = KIND_FRUSTUM
        plan, xc, _ = frustum_properties(0.0, ln, 0.0, rn)
    elif tangent_ogive:
        kind, plan, xc = KIND_OGIVE, OGIVE_PLAN_AREA_FACTOR * ln * dn, OGIVE_CENTROID_FACTOR * ln
    else:
        kind = KIND_OGIVE
        plan, _, _, xc = nose_properties(nose_shape, nose_parameter, ln, rn)
    rows.append([0.0, ln, 0.0, rn, kind, plan, xc, math.pi * rn * rn])
    for (x0, d0), (x1, d1) in zip(stations_m, stations_m[1:], strict=False):
        r0, r1 = d0 / 2.0, d1 / 2.0
        plan, xc, _ = frustum_properties(x0, x1, r0, r1)
        rows.append([x0, x1, r0, r1, KIND_FRUSTUM, plan, xc, math.pi * (r1 * r1 - r0 * r0)])
    return np.array(rows, dtype=np.float64)


@njit(cache=True)
def barrowman_cn(d_area_m2: float, a_ref_m2: float, alpha_abs_rad: float) -> float:
    """Barrowman normal-force coefficient of one component, eq 2.6 with sin(alpha) (S0-BODY-1)."""
    return 2.0 * d_area_m2 / a_ref_m2 * math.sin(alpha_abs_rad)


@njit(cache=True)
def galejs_cn(k: float, plan_area_m2: float, a_ref_m2: float, alpha_abs_rad: float) -> float:
    """Galejs body-lift term K (A_plan/A_ref) sin^2(alpha), eq 2.7 (S0-BODY-2)."""
    s = math.sin(alpha_abs_rad)
    return k * plan_area_m2 / a_ref_m2 * s * s


@njit(cache=True, _nrt=False)
def split_component(comp: np.ndarray, i: int, x_cut: float) -> tuple[float, float, float, float, float, float]:
    """Split frustum ``i`` at ``x_cut`` (the CG, footnote 3 / S0-A.4 step 1).

    Returns (plan_fore, xc_fore, dA_fore, plan_aft, xc_aft, dA_aft).
    """
    x0 = comp[i, 0]
    x1 = comp[i, 1]
    r0 = comp[i, 2]
    r1 = comp[i, 3]
    rc = r0 + (r1 - r0) * (x_cut - x0) / (x1 - x0)
    la = x_cut - x0
    lb = x1 - x_cut
    pa = la * (r0 + rc)
    pb = lb * (rc + r1)
    xa = x0 + (la * (2.0 * rc + r0) / (3.0 * (r0 + rc)) if r0 + rc > 0.0 else 0.5 * la)
    xb = x_cut + (lb * (2.0 * r1 + rc) / (3.0 * (rc + r1)) if rc + r1 > 0.0 else 0.5 * lb)
    return pa, xa, math.pi * (rc * rc - r0 * r0), pb, xb, math.pi * (r1 * r1 - rc * rc)


def pitch_damping_coefficient(radius, x_cg_m, length_m: float, n_panels: int = 200) -> np.ndarray:
    """M_Q = integral of 1.1 r(x) |x - x_cg|^3 dx over the body (m^5), S0-BODY-4 [REC].

    ``radius`` is a vectorised r(x) (m); ``x_cg_m`` a station or an array of them. For a cylinder
    from the CG to a distance l this is eq 2.11, 0.275 r l^4 (test vector A.18). Composite
    8-point Gauss-Legendre on each side of the CG, where the integrand has a kink.
    """
    gx, gw = np.polynomial.legendre.leggauss(8)
    cg = np.atleast_1d(np.asarray(x_cg_m, dtype=float))
    total = np.zeros_like(cg)
    u = np.linspace(0.0, 1.0, n_panels + 1)
    for a, b in ((np.zeros_like(cg), cg), (cg, np.full_like(cg, length_m))):
        edges = a[:, None] + (b - a)[:, None] * u[None, :]
        lo, hi = edges[:, :-1, None], edges[:, 1:, None]
        x = 0.5 * (hi - lo) * gx + 0.5 * (hi + lo)
        w = 0.5 * (hi - lo) * gw
        total += np.sum(w * radius(x) * np.abs(x - cg[:, None, None]) ** 3, axis=(1, 2))
    out = CROSSFLOW_CD * total
    return out if np.ndim(x_cg_m) else float(out[0])


def pitch_damping_table(radius, length_m: float, n_points: int = 257) -> np.ndarray:
    """M_Q (m^5) tabulated against x_cg over [0, L], shape (n_points, 2). The compiled code
    interpolates it, since the CG moves during the burn and differs across a batch."""
    xs = np.linspace(0.0, length_m, n_points)
    return np.column_stack([xs, pitch_damping_coefficient(radius, xs, length_m)])
