"""Equations of motion of one rocket in the pitch plane (S0-EOM-1..6, S0-INT-1..3), compiled.

State of one rocket, global frame G (X up, Z downrange, S0-CONV-1): ``X, Z`` (m), ``VX, VZ``
(m/s), ``theta`` (rad from the vertical, positive tilts the nose toward -Z, S0-CONV-3), ``Q``
(rad/s). Forces are computed in the body frame (x toward the nose, z transverse) and rotated to
G, which is the seed's transform scheme without Coriolis terms (S0-INT-3 [REC]).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from rocket_env.physics.atmosphere import isa
from rocket_env.physics.body import barrowman_cn, galejs_cn, split_component
from rocket_env.physics.constants import MACH_FLOOR, V2_EPS
from rocket_env.physics.drag import AXIAL_FACTOR, AXIAL_FACTOR_ALPHA_RAD, body_cd0
from rocket_env.physics.fins import fin_coefficients_model, interp_table
from rocket_env.physics.params import (
    CD_COMPUTED,
    CD_CONSTANT,
    MODE_FIN,
    P_AERO_EXT,
    P_AREF,
    P_BASE_RATIO,
    P_CD0,
    P_CD_MODE,
    P_CG0,
    P_CG1,
    P_D,
    P_DAMP_SCALE,
    P_FRIC,
    P_G,
    P_GALEJS,
    P_I0,
    P_I1,
    P_IGN_DELAY,
    P_IMPULSE,
    P_L,
    P_M0,
    P_M1,
    P_MISALIGN,
    P_MODE,
    P_PRESS_CD,
    P_RHO_SCALE,
    P_ROUGH,
    P_SITE_ALT,
    P_STATIC_CP,
    P_THRUST_SCALE,
    P_XT,
)
from rocket_env.physics.tables import AeroTables


class AeroCoefficients(NamedTuple):
    """What :func:`aerodynamics` returns: the total coefficients of one rocket at one instant."""

    cn: float  # normal-force coefficient C_N (body z, on A_ref)
    ca: float  # axial-force coefficient C_A (toward the tail)
    cm: float  # pitching-moment coefficient C_M about the CG (on A_ref d)
    cn_x_m: float  # sum of C_N,i x_i (m): its ratio to cn is the centre of pressure
    alpha_rad: float  # angle of attack at the CG


class ForceResult(NamedTuple):
    """What :func:`forces` returns: accelerations and diagnostics of one rocket at one instant."""

    a_x_m_s2: float  # acceleration along global X (up)
    a_z_m_s2: float  # acceleration along global Z (downrange)
    q_dot_rad_s2: float  # pitch acceleration
    a_xb_m_s2: float  # acceleration along body x (toward the nose), gravity included
    a_zb_m_s2: float  # acceleration along body z, gravity included
    cn: float  # normal-force coefficient C_N
    ca: float  # axial-force coefficient C_A
    cm: float  # pitching-moment coefficient about the CG
    x_cp_m: float  # centre of pressure (m from the nose tip; the static CP when C_N is ~0)
    alpha_rad: float  # angle of attack at the CG
    thrust_n: float
    mass_kg: float
    iy_kg_m2: float  # pitch moment of inertia about the CG
    x_cg_m: float  # CG station (m from the nose tip)
    mach: float
    q_dyn_pa: float  # dynamic pressure 1/2 rho V^2


@njit(cache=True, _nrt=False)
def motor_state(t_s: float, p: np.ndarray, tables: AeroTables) -> tuple[float, float]:
    """(thrust N, burnt fraction) at sim time ``t_s``: linear interpolation in time since ignition,
    zero before ignition and after burnout (S0-RUN-2), propellant burnt in proportion to impulse."""
    mt, mf, mi = tables.motor_t, tables.motor_f, tables.motor_impulse
    tm = t_s - p[P_IGN_DELAY]
    n = mt.shape[0]
    if tm < 0.0:
        return 0.0, 0.0
    if tm > mt[n - 1]:
        return 0.0, 1.0
    i = 1
    while mt[i] < tm:
        i += 1
    h = mt[i] - mt[i - 1]
    s = (tm - mt[i - 1]) / h
    f0 = mf[i - 1]
    f = f0 + (mf[i] - f0) * s
    impulse = mi[i - 1] + 0.5 * (f0 + f) * (tm - mt[i - 1])
    return f * p[P_THRUST_SCALE], min(impulse / p[P_IMPULSE], 1.0)


@njit(cache=True, _nrt=False)
def _piece(u: float, w: float, q: float, x_c: float, x_cg: float, v2: float, plan: float, d_area: float,
           p: np.ndarray) -> float:
    """C_N of one body piece at its own local angle of attack (S0-BODY-1..3, procedure steps 5-7, 11).

    In the extended aerodynamic model the Barrowman term is the slender-body 2 dA/A_ref sin(a) cos(a)
    (rocket_env.physics.aero_extended); the seed's is 2 dA/A_ref sin(a) (S0-BODY-1). Neither scales
    it with Mach: slender-body theory's body slope does not depend on it (OpenRocket
    SymmetricComponentCalc and RocketPy NoseCone do the same).
    """
    wi = w + q * (x_c - x_cg)
    ai = math.atan2(wi, u)
    aa = abs(ai)
    cnb = barrowman_cn(d_area, p[P_AREF], aa)
    if p[P_AERO_EXT] != 0.0:
        cnb *= math.cos(aa)
    cn = cnb + galejs_cn(p[P_GALEJS], plan, p[P_AREF], aa)
    cn *= (u * u + wi * wi + V2_EPS) / (v2 + V2_EPS)  # V_i^2 / V_cg^2 on both terms (S0-BODY-3 [REC])
    return -cn if ai > 0.0 else cn


@njit(cache=True, _nrt=False)
def aerodynamics(u: float, w: float, q: float, delta_fin: float, x_cg: float, mach: float, rho: float, mu: float,
                 p: np.ndarray, tables: AeroTables) -> AeroCoefficients:
    """Total coefficients (C_N, C_A, C_M about the CG, sum of C_N,i x_i, alpha) for body-frame
    airspeed (u, w) m/s, pitch rate ``q`` rad/s, control-fin angle ``delta_fin`` rad, CG ``x_cg``
    m, air density ``rho`` kg/m^3 and viscosity ``mu`` Pa s.

    Procedure steps 5-16 of seed 000 §2.2: per-component local AoA including pitch rate, the
    component holding the CG split in two, Barrowman + Galejs, fins by Diederich with
    interference, the control fin's rotation into C_N and C_A, V^2 scaling, C_M = sum C_N,i
    (x_i - x_cg)/d with no CP division (S0-FIN-12 [REC]), body C_A from C_D0 (S0-DRAG).
    """
    return _aerodynamics(u, w, q, delta_fin, x_cg, mach, rho, mu, p, tables.components, tables.fins, tables.cd_mach,
                         tables.protuberance_cd)


@njit(cache=True, _nrt=False)
def _aerodynamics(u: float, w: float, q: float, delta_fin: float, x_cg: float, mach: float, rho: float, mu: float,
                  p: np.ndarray, comps: np.ndarray, fins: np.ndarray, cdm: np.ndarray,
                  prot: np.ndarray) -> AeroCoefficients:
    """:func:`aerodynamics` on the four tables it reads. :func:`forces` calls this one directly:
    four times per RK4 step, and the compiled call passing arrays costs less than the bundle.

    The aerodynamic model (seed or extended, ``P_AERO_EXT``) is in the data: the component and
    fin tables' rows and columns, the friction factor and the protuberance table
    (rocket_env.physics.aero_extended); the tests on it here are one per body piece (the
    sin(a)cos(a) term) and one per call (the protuberance table).
    """
    v2 = u * u + w * w
    cn = 0.0
    cn_x = 0.0
    ca = 0.0
    for i in range(comps.shape[0]):
        if comps[i, 4] == 1.0 and comps[i, 0] < x_cg < comps[i, 1]:
            pa, xa, da, pb, xb, db = split_component(comps, i, x_cg)
            c1 = _piece(u, w, q, xa, x_cg, v2, pa, da, p)
            c2 = _piece(u, w, q, xb, x_cg, v2, pb, db, p)
            cn += c1 + c2
            cn_x += c1 * xa + c2 * xb
        else:
            c = _piece(u, w, q, comps[i, 6], x_cg, v2, comps[i, 5], comps[i, 7], p)
            cn += c
            cn_x += c * comps[i, 6]
    for i in range(fins.shape[0]):
        xf = fins[i, 0]
        wi = w + q * (xf - x_cg)
        ai = math.atan2(wi, u)
        is_control = fins[i, 5] == 1.0
        if is_control:
            ai -= delta_fin  # S0-CONV-8: alpha_fin = alpha_local - delta
            if ai > math.pi:
                ai -= 2.0 * math.pi
            elif ai < -math.pi:
                ai += 2.0 * math.pi
        cnf, caf = fin_coefficients_model(ai, fins[i, 2], fins[i, 3], mach, fins[i, 6], fins[i, 7])
        cnf *= fins[i, 1] * fins[i, 4] * (u * u + wi * wi + V2_EPS) / (v2 + V2_EPS)  # S0-FIN-9..11
        ca += caf * fins[i, 1]
        if is_control:  # procedure step 10
            ca += cnf * math.sin(delta_fin)
            cnf *= math.cos(delta_fin)
        cn += cnf
        cn_x += cnf * xf
    alpha = math.atan2(w, u)
    mode = p[P_CD_MODE]
    if mode == CD_COMPUTED:
        speed = math.sqrt(v2)
        re = rho * speed * p[P_L] / mu
        cd0 = body_cd0(re, mach, p[P_ROUGH], p[P_FRIC], p[P_PRESS_CD], p[P_BASE_RATIO], abs(alpha) > 0.5 * math.pi)
        if prot.shape[0] > 1:  # launch lugs and rail buttons (extended model only)
            cd0 += interp_table(mach, prot[:, 0], prot[:, 1])
    elif mode == CD_CONSTANT:
        cd0 = p[P_CD0]
    else:
        cd0 = interp_table(mach, cdm[:, 0], cdm[:, 1])
    ca += cd0 * interp_table(abs(alpha), AXIAL_FACTOR_ALPHA_RAD, AXIAL_FACTOR)
    cm = (cn_x - cn * x_cg) / p[P_D]
    return AeroCoefficients(cn, ca, cm, cn_x, alpha)


@njit(cache=True, _nrt=False)
def forces(t_s: float, x: float, z: float, vx: float, vz: float, theta: float, q: float, actuator: float,
           wind: float, on_pad: bool, on_rail: bool, p: np.ndarray, tables: AeroTables) -> ForceResult:
    """Accelerations and diagnostics of one rocket (eq 2.3, S0-EOM-2..6, S0-RUN-1).

    Parameters
    ----------
    t_s : sim time (s).
    x, z, vx, vz, theta, q : the rigid-body state (m, m/s, rad, rad/s; see the module docstring).
    actuator : the TVC mount angle or the control-fin angle (rad, after the reduction).
    wind : the horizontal wind toward +Z (m/s).
    on_pad, on_rail : held on the pad / guided by the rail.
    p : the rocket's parameter row (``P_*``).
    tables : the design's shared tables.

    Returns
    -------
    ForceResult
        Global and body accelerations, pitch acceleration and the diagnostics, by name.
    """
    mq = tables.pitch_damping  # looked up here, not in the branch below: the compiled code runs faster
    thrust, burnt = motor_state(t_s, p, tables)
    mass = p[P_M0] + (p[P_M1] - p[P_M0]) * burnt  # S0-SCOPE-4 [REC]: linear in burnt propellant
    iy = p[P_I0] + (p[P_I1] - p[P_I0]) * burnt
    x_cg = p[P_CG0] + (p[P_CG1] - p[P_CG0]) * burnt
    _, _, rho, a_sound, mu = isa(x + p[P_SITE_ALT])
    rho *= p[P_RHO_SCALE]
    c = math.cos(theta)
    s = math.sin(theta)
    # v_air = v_B - R_G^B (0, W)  (S0-CONV-6), with R_G^B = [[c, -s], [s, c]]
    vzr = vz - wind
    u = c * vx - s * vzr
    w = s * vx + c * vzr
    v2 = u * u + w * w
    mach = max(math.sqrt(v2) / a_sound, MACH_FLOOR)
    if p[P_MODE] == MODE_FIN:
        delta_thrust = p[P_MISALIGN]  # S0-SCOPE-2: only the fixed misalignment in fin mode
        delta_fin = actuator
    else:
        delta_thrust = actuator + p[P_MISALIGN]
        delta_fin = 0.0
    cn, ca, cm, cn_x, alpha = _aerodynamics(u, w, q, delta_fin, x_cg, mach, rho, mu, p, tables.components,
                                            tables.fins, tables.cd_mach, tables.protuberance_cd)
    x_cp = cn_x / cn if abs(cn) > 1e-9 else p[P_STATIC_CP]
    qdyn = 0.5 * rho * v2
    qs = qdyn * p[P_AREF]
    g = p[P_G]
    fx = thrust * math.cos(delta_thrust) - mass * g * c - qs * ca
    fz = thrust * math.sin(delta_thrust) - mass * g * s + qs * cn
    my = thrust * math.sin(delta_thrust) * (p[P_XT] - x_cg) + qs * p[P_D] * cm
    if p[P_DAMP_SCALE] > 0.0:  # S0-BODY-4/5, S0-EOM-3: -0.2 rho Q|Q| M_Q
        my -= p[P_DAMP_SCALE] * rho * q * abs(q) * interp_table(x_cg, mq[:, 0], mq[:, 1])
    axb = fx / mass
    azb = fz / mass
    qdot = my / iy
    if on_pad and thrust < mass * g:  # S0-RUN-1: held on the pad until thrust exceeds weight
        axb = 0.0
        azb = 0.0
        qdot = 0.0
    elif on_rail:  # the rail takes the transverse force and the moment
        azb = 0.0
        qdot = 0.0
        if axb < 0.0 and vx * c - vz * s <= 0.0:
            axb = 0.0
    # R_B^G = [[c, s], [-s, c]] maps body accelerations to global (eq 2.2)
    return ForceResult(c * axb + s * azb, -s * axb + c * azb, qdot, axb, azb, cn, ca, cm, x_cp, alpha, thrust, mass,
                       iy, x_cg, mach, qdyn)


@njit(cache=True, _nrt=False)
def rk4_step(t_s: float, dt: float, y: np.ndarray, actuator: float, wind: float, on_pad: bool, on_rail: bool,
             p: np.ndarray, tables: AeroTables) -> None:
    """Classical RK4 over one physics step of ``dt`` s with actuator angle (rad) and wind (m/s)
    held, in place on ``y = [X, Z, VX, VZ, theta, Q]``."""
    x, z, vx, vz, th, q = y[0], y[1], y[2], y[3], y[4], y[5]
    h = 0.5 * dt
    k1 = forces(t_s, x, z, vx, vz, th, q, actuator, wind, on_pad, on_rail, p, tables)
    vx2, vz2, q2 = vx + h * k1.a_x_m_s2, vz + h * k1.a_z_m_s2, q + h * k1.q_dot_rad_s2
    k2 = forces(t_s + h, x + h * vx, z + h * vz, vx2, vz2, th + h * q, q2, actuator, wind, on_pad, on_rail, p,
                tables)
    vx3, vz3, q3 = vx + h * k2.a_x_m_s2, vz + h * k2.a_z_m_s2, q + h * k2.q_dot_rad_s2
    k3 = forces(t_s + h, x + h * vx2, z + h * vz2, vx3, vz3, th + h * q2, q3, actuator, wind, on_pad, on_rail, p,
                tables)
    vx4, vz4, q4 = vx + dt * k3.a_x_m_s2, vz + dt * k3.a_z_m_s2, q + dt * k3.q_dot_rad_s2
    k4 = forces(t_s + dt, x + dt * vx3, z + dt * vz3, vx4, vz4, th + dt * q3, q4, actuator, wind, on_pad, on_rail, p,
                tables)
    w6 = dt / 6.0
    y[0] = x + w6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4)
    y[1] = z + w6 * (vz + 2.0 * vz2 + 2.0 * vz3 + vz4)
    y[2] = vx + w6 * (k1.a_x_m_s2 + 2.0 * k2.a_x_m_s2 + 2.0 * k3.a_x_m_s2 + k4.a_x_m_s2)
    y[3] = vz + w6 * (k1.a_z_m_s2 + 2.0 * k2.a_z_m_s2 + 2.0 * k3.a_z_m_s2 + k4.a_z_m_s2)
    y[4] = th + w6 * (q + 2.0 * q2 + 2.0 * q3 + q4)
    y[5] = q + w6 * (k1.q_dot_rad_s2 + 2.0 * k2.q_dot_rad_s2 + 2.0 * k3.q_dot_rad_s2 + k4.q_dot_rad_s2)


@njit(cache=True, _nrt=False)
def seed_step(t_s: float, dt: float, y: np.ndarray, prev: np.ndarray, actuator: float, wind: float, on_pad: bool,
              on_rail: bool, p: np.ndarray, tables: AeroTables) -> None:
    """The seed's own scheme (S0-INT-2 steps 3-6): trapezoids over this and the previous step's
    accelerations, the velocity rotated into the new body frame and back. ``prev`` holds the
    previous (a_xb, a_zb, Qdot) and is updated in place."""
    x, z, vx, vz, th, q = y[0], y[1], y[2], y[3], y[4], y[5]
    k = forces(t_s, x, z, vx, vz, th, q, actuator, wind, on_pad, on_rail, p, tables)
    axb, azb, qdot = k.a_xb_m_s2, k.a_zb_m_s2, k.q_dot_rad_s2
    q_new = q + 0.5 * dt * (prev[2] + qdot)
    th_new = th + 0.5 * dt * (q + q_new)
    c = math.cos(th_new)
    s = math.sin(th_new)
    ub = c * vx - s * vz + 0.5 * dt * (prev[0] + axb)
    wb = s * vx + c * vz + 0.5 * dt * (prev[1] + azb)
    vx_new = c * ub + s * wb
    vz_new = -s * ub + c * wb
    y[0] = x + 0.5 * dt * (vx + vx_new)
    y[1] = z + 0.5 * dt * (vz + vz_new)
    y[2], y[3], y[4], y[5] = vx_new, vz_new, th_new, q_new
    prev[0], prev[1], prev[2] = axb, azb, qdot
