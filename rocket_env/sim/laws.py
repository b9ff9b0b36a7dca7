"""Control laws the compiled kernels fly in closed loop: the built-in flight-computer controllers
as one bundle of arrays, so a whole flight (or episode) runs without Python per controller tick.

A law is a :class:`ControlLaw` bundle (a NamedTuple of arrays, or the plain tuple of its fields):

========== ============ =================================================================================
field      shape        meaning
========== ============ =================================================================================
kind       int          ``LAW_ZERO`` (no command), ``LAW_PID``, ``LAW_STATE_FEEDBACK`` or ``LAW_MPC``
row_params (N, N_ROW)   per-rocket gains (PID: ``R_KP`` ... ``R_KDAMP``); one row per rocket of the batch
consts     (C,)         shared settings and tables, laid out per kind (``PID_*``; ``SF_*`` + the schedule;
                        ``SF_*``, ``MPC_*`` + the schedule and the condensed QPs)
per_tick   (T, 2)       at flight-computer tick k: the law's own setpoint program (rad, ``TICK_SETPOINT``)
                        and the thrust the flight computer knows, floored (N, ``TICK_THRUST``)
state      (N, N_STATE) per-rocket law state (``PS_*`` / ``SS_*`` / ``SS_*`` + ``MS_*``), updated in place;
                        starts as built
========== ============ =================================================================================

:func:`law_command` is the law at one tick of one rocket. The Python classes in
:mod:`rocket_env.flight_computer.controllers` build these bundles (``compiled_law``) and keep a
numpy implementation of the same law, flown by the generic path and used as the test oracle: the
fused and generic flights agree to 1e-12 rad (the MPC's while every QP solve is polished, i.e.
exact; an unpolished answer differs between the paths by up to the solver's tolerance). The laws
are here, below the flight-computer layer, because the kernels of :mod:`rocket_env.sim` and
:mod:`rocket_env.envs` call them.

The PID (seed 000 Fig 2.15, S0-CTRL-2..7): e = (theta_sp - theta) k_all; derivative on the error
with the actual period (or on the measurement -theta k_all); trapezoidal integral with conditional
integration and the first saturation (S0-CTRL-4); u = out - k_damping Q and the second saturation
(S0-CTRL-5); x N_red (S0-CTRL-6); optionally x T_ref / T and the third saturation (S0-CTRL-7). The
command returned is u_servo / N_red: the mount or fin angle before the reduction.

The state feedback: a current-estimator observer on the gain-scheduled discrete model (predict with
the last command, correct with theta and Q), u = -K (x_hat - x_ref) - k_i z, clipped, with
conditional integration of z (the integral of theta - r); the schedule interpolated linearly in time
since ignition. The reference x_ref = (r, r', 0, ...) is the setpoint and its rate, or with the
prefilter on (natural frequency w > 0) the state of a critically damped second-order filter with rate
feed-forward, r'' = w^2 (sp - r) + 2 w (sp_rate - r'), started at the first tick at (sp, sp_rate) and
stepped once per period exactly (:func:`prefilter_matrix`): over the period ending at the tick the
setpoint is taken as the line through the tick's (sp, sp_rate), so a ramp is followed with no lag at
the ticks and a step enters as a jump the filter shapes (no command spike).

State-feedback ``consts``: the header ``SF_*`` (``SF_M`` schedule points, ``SF_N`` model states, travel,
period, ignition delay, the prefilter's w and its 2x2 transition matrix ``SF_PF00`` ...), then the
tables of :func:`sf_offsets`: times (m), K (m n), Ad (m n n), Bd (m n), C (2 n), L (m n 2), k_i (m).
State row: ``SS_STARTED``, ``SS_Z`` (integral, rad s), ``SS_UPREV`` (last command, rad), ``SS_R``,
``SS_RDOT`` (the prefilter's reference, rad and rad/s), then x_hat (n) from ``SF_STATE0``, then scratch (n).

The model-predictive controller (MPC): the same observer, prefilter and integral, and at each tick
the condensed QP of the linear MPC on the design state x0 = (x_hat - x_ref [, z]), minimise
1/2 v' H v + (F x0)' v over the horizon's commands v in units of the travel, subject to |v_k| <= 1
and |v_k - v_{k-1}| <= du (the rate limit times the period, over the travel; v_{-1} the command
sent last period),
solved by :func:`rocket_env.sim.qp.solve_qp` warm-started from the last tick's solution; the first
command is flown. H and F are interpolated in time as the other tables are. z is held while the
first command is at the travel limit (to ``MPC_SAT_TOL``) and integrating would push further.
MPC ``consts``: the state-feedback header, then ``MPC_HORIZON``, ``MPC_NA`` (design states: n, +1 with
the integral), ``MPC_DU``, the QP settings from ``MPC_QP`` (``QP_*``), then the tables of
:func:`mpc_offsets`: times (m), Ad (m n n), Bd (m n), C (2 n), L (m n 2), k_i (m, the linear
equivalent's, for the integrator's sign), H (m N N), F (m N n_a). State row: ``SS_*``, then
``MS_ITERS``, ``MS_SOLVES``, ``MS_POLISHED`` (running totals: ADMM iterations, solves, polished
solves), then from ``MPC_STATE0`` the parts of :func:`mpc_state_offsets`: x_hat (n), scratch (n), x0
(n_a), H (N N), f (N), the solver's work row (:func:`rocket_env.sim.qp.qp_work_size`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from rocket_env.sim.qp import QP_SETTINGS, QW_POLISHED, qp_first_command, qp_shift, qp_work_size, solve_qp

LAW_ZERO, LAW_PID, LAW_STATE_FEEDBACK, LAW_MPC = 0, 1, 2, 3

TICK_SETPOINT, TICK_THRUST = 0, 1  # per_tick columns
N_TICK_COLS = 2

# PID: per-rocket gains (row_params columns), shared settings (consts) and state columns
R_KP, R_KI, R_KD, R_KALL, R_KDAMP = range(5)
PID_ROW = 5
(PID_DMAX, PID_RED, PID_ANTI_WINDUP, PID_D_ON_MEAS, PID_TORQUE, PID_TREF, PID_PERIOD) = range(7)
PID_CONSTS = 7
PS_INTEGRAL, PS_EPREV, PS_MEASPREV, PS_HAS_MEAS, PS_TPREV, PS_STARTED = range(6)
PID_STATE = 6

# State feedback: consts header, then times (m), K (m n), Ad (m n n), Bd (m n), C (2 n), L (m n 2), k_i (m)
SF_M, SF_N, SF_DMAX, SF_PERIOD, SF_IGN, SF_PF_W, SF_PF00, SF_PF01, SF_PF10, SF_PF11 = range(10)
SF_HEADER = 10
SS_STARTED, SS_Z, SS_UPREV, SS_R, SS_RDOT = range(5)  # then x_hat (n), then scratch (n)
SF_STATE0 = 5

# MPC: the state-feedback header, then its own; state: SS_*, then its solver statistics, then MPC_STATE0
MPC_HORIZON, MPC_NA, MPC_DU = SF_HEADER, SF_HEADER + 1, SF_HEADER + 2
MPC_QP = SF_HEADER + 3  # QP_SETTINGS values
MPC_HEADER = MPC_QP + QP_SETTINGS
MS_ITERS, MS_SOLVES, MS_POLISHED = SF_STATE0, SF_STATE0 + 1, SF_STATE0 + 2
MPC_STATE0 = SF_STATE0 + 3
MPC_SAT_TOL = 1e-6  # the first command counts as at the travel limit within this fraction of it


class ControlLaw(NamedTuple):
    """A built-in controller as the compiled kernels fly it (module docstring)."""

    kind: int
    row_params: np.ndarray  # (N, N_ROW) float64
    consts: np.ndarray  # (C,) float64
    per_tick: np.ndarray  # (T, N_TICK_COLS) float64
    state: np.ndarray  # (N, N_STATE) float64


LAW_PER_ROW = (False, True, False, False, True)  # the ControlLaw fields with one row per rocket: cut per chunk


def raise_on_bad_commands(bad_command_s: np.ndarray, row0: int = 0, rows: str = "rockets") -> None:
    """The per-tick path's error for a non-finite command, from a compiled flight's record (time
    of each row's non-finite command, -1 none; rows numbered from ``row0``)."""
    bad = np.flatnonzero(bad_command_s >= 0.0)
    if bad.size:
        t = float(np.min(bad_command_s[bad]))
        which = bad[bad_command_s[bad] == t] + row0
        raise ValueError(f"controller returned non-finite commands for {rows} {which[:10].tolist()} at t={t:g} s; "
                         "commands must be finite angles in rad")


def zero_law(n: int) -> ControlLaw:
    """No command: the actuator held at zero (what :func:`~rocket_env.sim.simulate` flies without a controller)."""
    return ControlLaw(kind=LAW_ZERO, row_params=np.zeros((n, 1)), consts=np.zeros(1),
                      per_tick=np.zeros((1, N_TICK_COLS)), state=np.zeros((n, 1)))


@njit(cache=True)
def sf_offsets(m: int, n: int) -> tuple[int, int, int, int, int, int, int, int]:
    """Start of each table in a state-feedback law's ``consts``: times, K, Ad, Bd, C, L, k_i, end."""
    o_t = SF_HEADER
    o_k = o_t + m
    o_a = o_k + m * n
    o_b = o_a + m * n * n
    o_c = o_b + m * n
    o_l = o_c + 2 * n
    o_i = o_l + m * n * 2
    return o_t, o_k, o_a, o_b, o_c, o_l, o_i, o_i + m


def prefilter_matrix(omega_rad_s: float, dt_s: float) -> np.ndarray:
    """Transition matrix over one period ``dt_s`` of the prefilter's tracking error (r - sp, r' - sp_rate)
    while the setpoint moves on a line: e'' = -w^2 e - 2 w e', exactly e^{-w t} [[1 + w t, t],
    [-w^2 t, 1 - w t]] (2, 2). ``omega_rad_s`` = 0 is the identity (no filter)."""
    w, t = float(omega_rad_s), float(dt_s)
    if not (np.isfinite(w) and w >= 0.0):
        raise ValueError(f"prefilter_rad_s = {omega_rad_s!r}; allowed: a number >= 0 (0: no prefilter)")
    e = np.exp(-w * t)
    return np.array([[e * (1.0 + w * t), e * t], [-e * w * w * t, e * (1.0 - w * t)]])


@njit(cache=True)
def mpc_offsets(m: int, n: int, hz: int, na: int) -> tuple[int, int, int, int, int, int, int, int, int]:
    """Start of each table in an MPC law's ``consts`` (``m`` points, ``n`` model states, horizon ``hz``,
    ``na`` design states): times, Ad, Bd, C, L, k_i, H, F, end."""
    o_t = MPC_HEADER
    o_a = o_t + m
    o_b = o_a + m * n * n
    o_c = o_b + m * n
    o_l = o_c + 2 * n
    o_i = o_l + m * n * 2
    o_h = o_i + m
    o_f = o_h + m * hz * hz
    return o_t, o_a, o_b, o_c, o_l, o_i, o_h, o_f, o_f + m * hz * na


@njit(cache=True)
def mpc_state_offsets(n: int, hz: int, na: int) -> tuple[int, int, int, int, int, int]:
    """Start of each part of an MPC law's state row: x_hat (n; then n scratch), x0 (na), H (hz hz),
    f (hz), the QP work row, end."""
    o_x = MPC_STATE0
    o_x0 = o_x + 2 * n
    o_h = o_x0 + na
    o_f = o_h + hz * hz
    o_w = o_f + hz
    return o_x, o_x0, o_h, o_f, o_w, o_w + qp_work_size(hz)


@njit(cache=True)
def _clip(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(cache=True)
def _sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True, _nrt=False)
def pid_command(g: np.ndarray, c: np.ndarray, s: np.ndarray, t_s: float, theta_rad: float, q_rad_s: float,
                sp_rad: float, thrust_n: float) -> float:
    """The seed PID at one tick (module docstring): gains ``g`` (R_*), settings ``c`` (PID_*),
    state ``s`` (PS_*, updated); returns the actuator angle before the reduction (rad)."""
    tp = c[PID_PERIOD] if s[PS_STARTED] == 0.0 else t_s - s[PS_TPREV]
    kp, ki, kd, k_all = g[R_KP], g[R_KI], g[R_KD], g[R_KALL]
    e = (sp_rad - theta_rad) * k_all
    if c[PID_D_ON_MEAS] == 0.0:
        de = (e - s[PS_EPREV]) / tp
    else:
        meas = -theta_rad * k_all
        de = 0.0 if s[PS_HAS_MEAS] == 0.0 else (meas - s[PS_MEASPREV]) / tp
        s[PS_MEASPREV] = meas
        s[PS_HAS_MEAS] = 1.0
    dmax = c[PID_DMAX]
    out = kp * e + ki * s[PS_INTEGRAL] + kd * de
    if c[PID_ANTI_WINDUP] != 0.0:  # conditional integration, then the first saturation (S0-CTRL-4)
        if abs(out) < dmax:
            s[PS_INTEGRAL] = s[PS_INTEGRAL] + 0.5 * (s[PS_EPREV] + e) * tp
            out = kp * e + ki * s[PS_INTEGRAL] + kd * de
        out = _clip(out, -dmax, dmax)
    else:
        s[PS_INTEGRAL] = s[PS_INTEGRAL] + 0.5 * (s[PS_EPREV] + e) * tp
        out = kp * e + ki * s[PS_INTEGRAL] + kd * de
    u = _clip(out - g[R_KDAMP] * q_rad_s, -dmax, dmax)  # second saturation (S0-CTRL-5)
    red = c[PID_RED]
    u_servo = u * red  # S0-CTRL-6
    if c[PID_TORQUE] != 0.0:  # S0-CTRL-7, third saturation; the thrust is already floored
        u_servo = _clip(u_servo * c[PID_TREF] / thrust_n, -dmax * red, dmax * red)
    s[PS_EPREV] = e
    s[PS_TPREV] = t_s
    s[PS_STARTED] = 1.0
    return u_servo / red


@njit(cache=True, _nrt=False)
def schedule_point(c: np.ndarray, o_t: int, m: int, t_s: float) -> tuple[int, float]:
    """Schedule point j and fraction f of the time ``t_s`` since ignition in the ``m`` times at
    ``c[o_t:]``: tables are (1 - f) T_j + f T_{j+1}; held outside the schedule."""
    if m == 1 or t_s <= c[o_t]:
        return 0, 0.0
    if t_s >= c[o_t + m - 1]:
        return m - 2, 1.0
    j = int(np.searchsorted(c[o_t:o_t + m], t_s)) - 1
    return j, (t_s - c[o_t + j]) / (c[o_t + j + 1] - c[o_t + j])


@njit(cache=True, _nrt=False)
def observe(c: np.ndarray, o_a: int, o_b: int, o_c: int, o_l: int, m: int, n: int, j: int, f: float, s: np.ndarray,
            o_x: int, theta_rad: float, q_rad_s: float) -> None:
    """The current-estimator observer at one tick: predict x_hat (``s[o_x:o_x + n]``) with the
    command sent last period (``s[SS_UPREV]``; at the first tick start from the measurement), then
    correct with y = (theta, Q); Ad, Bd, C, L tables at the offsets given; ``s[o_x + n:o_x + 2 n]`` is scratch."""
    single = m == 1
    x = s[o_x:o_x + n]
    pred = s[o_x + n:o_x + 2 * n]
    u_prev = s[SS_UPREV]
    if s[SS_STARTED] != 0.0:  # predict with the command sent last period
        for r in range(n):
            acc = 0.0
            for k in range(n):
                a0 = c[o_a + (j * n + r) * n + k]
                a_rk = a0 if single else (1.0 - f) * a0 + f * c[o_a + ((j + 1) * n + r) * n + k]
                acc += x[k] * a_rk
            b0 = c[o_b + j * n + r]
            b_r = b0 if single else (1.0 - f) * b0 + f * c[o_b + (j + 1) * n + r]
            pred[r] = acc + u_prev * b_r
    else:
        for r in range(n):
            pred[r] = 0.0
        pred[0], pred[1] = theta_rad, q_rad_s
    # correct with the measurement y = (theta, Q)
    i0 = theta_rad
    i1 = q_rad_s
    y0 = 0.0
    y1 = 0.0
    for k in range(n):
        y0 += pred[k] * c[o_c + k]
        y1 += pred[k] * c[o_c + n + k]
    i0 -= y0
    i1 -= y1
    for r in range(n):
        l0a = c[o_l + (j * n + r) * 2]
        l1a = c[o_l + (j * n + r) * 2 + 1]
        if single:
            l0, l1 = l0a, l1a
        else:
            l0 = (1.0 - f) * l0a + f * c[o_l + ((j + 1) * n + r) * 2]
            l1 = (1.0 - f) * l1a + f * c[o_l + ((j + 1) * n + r) * 2 + 1]
        x[r] = pred[r] + (i0 * l0 + i1 * l1)


@njit(cache=True, _nrt=False)
def prefilter_reference(c: np.ndarray, s: np.ndarray, sp_rad: float, sp_rate_rad_s: float) -> tuple[float, float]:
    """The reference (r rad, r' rad/s) at this tick (module docstring): the setpoint and its rate
    with the prefilter off (``c[SF_PF_W]`` = 0), else the filter stepped one period from its last
    state (``s[SS_R]``, ``s[SS_RDOT]``, updated) or started at (sp, sp_rate) at the first tick."""
    if c[SF_PF_W] <= 0.0:
        return sp_rad, sp_rate_rad_s
    if s[SS_STARTED] == 0.0:
        r, rd = sp_rad, sp_rate_rad_s
    else:
        e0 = s[SS_R] - (sp_rad - sp_rate_rad_s * c[SF_PERIOD])
        e1 = s[SS_RDOT] - sp_rate_rad_s
        r = sp_rad + (c[SF_PF00] * e0 + c[SF_PF01] * e1)
        rd = sp_rate_rad_s + (c[SF_PF10] * e0 + c[SF_PF11] * e1)
    s[SS_R] = r
    s[SS_RDOT] = rd
    return r, rd


@njit(cache=True, _nrt=False)
def sf_command(c: np.ndarray, s: np.ndarray, t_s: float, theta_rad: float, q_rad_s: float, sp_rad: float,
               sp_rate_rad_s: float) -> float:
    """The scheduled state feedback with its observer at one tick (module docstring): tables in
    ``c``, state ``s`` (SS_*, x_hat, scratch; updated); returns the actuator angle (rad)."""
    m, n = int(c[SF_M]), int(c[SF_N])
    o_t, o_k, o_a, o_b, o_c, o_l, o_i, _ = sf_offsets(m, n)
    single = m == 1
    j, f = schedule_point(c, o_t, m, t_s - c[SF_IGN])
    observe(c, o_a, o_b, o_c, o_l, m, n, j, f, s, SF_STATE0, theta_rad, q_rad_s)
    r, rd = prefilter_reference(c, s, sp_rad, sp_rate_rad_s)
    x = s[SF_STATE0:SF_STATE0 + n]
    # u = -K (x_hat - x_ref) - k_i z
    acc = 0.0
    for k in range(n):
        k0 = c[o_k + j * n + k]
        kk = k0 if single else (1.0 - f) * k0 + f * c[o_k + (j + 1) * n + k]
        xe = x[k]
        if k == 0:
            xe = xe - r
        elif k == 1:
            xe = xe - rd
        acc += xe * kk
    ki0 = c[o_i + j]
    k_i = ki0 if single else (1.0 - f) * ki0 + f * c[o_i + j + 1]
    u_raw = -acc - k_i * s[SS_Z]
    dmax = c[SF_DMAX]
    u = _clip(u_raw, -dmax, dmax)
    dz = (theta_rad - r) * c[SF_PERIOD]
    # conditional integration: hold z while saturated and integrating would push further
    pushing = abs(u_raw) >= dmax and _sign(-k_i * dz) == _sign(u_raw)
    if not pushing:
        s[SS_Z] = s[SS_Z] + dz
    s[SS_UPREV] = u
    s[SS_STARTED] = 1.0
    return u


@njit(cache=True, _nrt=False)
def mpc_command(c: np.ndarray, s: np.ndarray, t_s: float, theta_rad: float, q_rad_s: float, sp_rad: float,
                sp_rate_rad_s: float) -> float:
    """The model-predictive controller at one tick (module docstring): tables in ``c``, state
    ``s`` (updated); returns the actuator angle (rad)."""
    m, n = int(c[SF_M]), int(c[SF_N])
    hz, na = int(c[MPC_HORIZON]), int(c[MPC_NA])
    o_t, o_a, o_b, o_c, o_l, o_i, o_h, o_f, _ = mpc_offsets(m, n, hz, na)
    o_x, o_x0, o_hb, o_fb, o_w, end = mpc_state_offsets(n, hz, na)
    single = m == 1
    j, f = schedule_point(c, o_t, m, t_s - c[SF_IGN])
    observe(c, o_a, o_b, o_c, o_l, m, n, j, f, s, o_x, theta_rad, q_rad_s)
    r, rd = prefilter_reference(c, s, sp_rad, sp_rate_rad_s)
    for k in range(n):  # the design state: deviation from the reference, then the integral
        xe = s[o_x + k]
        if k == 0:
            xe = xe - r
        elif k == 1:
            xe = xe - rd
        s[o_x0 + k] = xe
    if na > n:
        s[o_x0 + n] = s[SS_Z]
    hh = hz * hz
    for i in range(hh):  # H and f = F x0 at this time
        h0 = c[o_h + j * hh + i]
        s[o_hb + i] = h0 if single else (1.0 - f) * h0 + f * c[o_h + (j + 1) * hh + i]
    for i in range(hz):
        acc = 0.0
        for k in range(na):
            f0 = c[o_f + (j * hz + i) * na + k]
            fik = f0 if single else (1.0 - f) * f0 + f * c[o_f + ((j + 1) * hz + i) * na + k]
            acc += fik * s[o_x0 + k]
        s[o_fb + i] = acc
    dmax = c[SF_DMAX]
    du = c[MPC_DU]
    w = s[o_w:end]
    if s[SS_STARTED] != 0.0:
        qp_shift(w, hz)
    u_prev = s[SS_UPREV] / dmax
    it = solve_qp(s[o_hb:o_hb + hh], s[o_fb:o_fb + hz], hz, 1.0, du, u_prev, c[MPC_QP:MPC_QP + QP_SETTINGS], w)
    v = qp_first_command(w, hz, 1.0, du, u_prev)
    s[MS_ITERS] += it
    s[MS_SOLVES] += 1.0
    s[MS_POLISHED] += w[QW_POLISHED]
    ki0 = c[o_i + j]
    k_i = ki0 if single else (1.0 - f) * ki0 + f * c[o_i + j + 1]
    dz = (theta_rad - r) * c[SF_PERIOD]
    # conditional integration: hold z while at the travel limit and integrating would push further
    pushing = abs(v) >= 1.0 - MPC_SAT_TOL and _sign(-k_i * dz) == _sign(v)
    if not pushing:
        s[SS_Z] = s[SS_Z] + dz
    u = v * dmax
    s[SS_UPREV] = u
    s[SS_STARTED] = 1.0
    return u


@njit(cache=True, _nrt=False)
def law_command(law: ControlLaw, i: int, tick: int, t_s: float, theta_rad: float, q_rad_s: float, sp_rad: float,
                sp_rate_rad_s: float) -> float:
    """The command of rocket ``i`` at flight-computer tick ``tick`` (time ``t_s``): the actuator
    angle before the reduction (rad), from the sensed (or true) attitude and rate, the setpoint and
    its rate. Updates the law's state row ``i``."""
    if law.kind == LAW_PID:
        k = min(tick, law.per_tick.shape[0] - 1)
        return pid_command(law.row_params[i], law.consts, law.state[i], t_s, theta_rad, q_rad_s, sp_rad,
                           law.per_tick[k, TICK_THRUST])
    if law.kind == LAW_STATE_FEEDBACK:
        return sf_command(law.consts, law.state[i], t_s, theta_rad, q_rad_s, sp_rad, sp_rate_rad_s)
    if law.kind == LAW_MPC:
        return mpc_command(law.consts, law.state[i], t_s, theta_rad, q_rad_s, sp_rad, sp_rate_rad_s)
    return 0.0


@njit(cache=True)
def law_commands(law: ControlLaw, tick: int, t_s: float, theta_rad: np.ndarray, q_rad_s: np.ndarray,
                 sp_rad: np.ndarray, sp_rate_rad_s: np.ndarray, out: np.ndarray) -> None:
    """:func:`law_command` of every rocket at one tick, into ``out`` (N,): the law flown tick by
    tick from Python (a residual policy's base controller) with the compiled code itself."""
    for i in range(out.shape[0]):
        out[i] = law_command(law, i, tick, t_s, theta_rad[i], q_rad_s[i], sp_rad[i], sp_rate_rad_s[i])


@njit(cache=True, _nrt=False)
def own_setpoint(law: ControlLaw, tick: int) -> float:
    """The law's own setpoint program at tick ``tick`` (rad): what it flies when nobody gives it one."""
    return law.per_tick[min(tick, law.per_tick.shape[0] - 1), TICK_SETPOINT]


__all__ = ["LAW_MPC", "LAW_PER_ROW", "LAW_PID", "LAW_STATE_FEEDBACK", "LAW_ZERO", "MPC_SAT_TOL", "ControlLaw",
           "law_command", "law_commands", "mpc_command", "mpc_offsets", "mpc_state_offsets", "observe", "own_setpoint",
           "prefilter_matrix", "prefilter_reference", "raise_on_bad_commands", "schedule_point", "sf_offsets",
           "zero_law"]
