"""Compiled kernels that advance N rockets by whole flight-computer periods (S0-INT-2, S0-ACT-7).

Inside each period every rocket takes ``n_sub`` physics steps of ``dt``: one servo step (latch on
its own period, quantise, Tustin), the gust held, then one RK4 (or seed-scheme) step of the rigid
body, then the events. Rockets are independent rows; the parallel kernel shares them over all
cores. A rocket whose state becomes non-finite keeps its last finite state and stops, with the
``nonfinite`` event.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from rocket_env.physics.atmosphere import isa
from rocket_env.physics.constants import CRASH_ALTITUDE_M, MACH_LIMIT, PAD_RELEASE_ALTITUDE_M
from rocket_env.physics.dynamics import forces, motor_state, rk4_step, seed_step
from rocket_env.physics.params import (
    MODE_NONE,
    P_BURN_TIME,
    P_DMAX,
    P_GUST_PERIOD,
    P_IGN_DELAY,
    P_MODE,
    P_NRED,
    P_RAIL_LEN,
    P_SCOMP,
    P_SITE_ALT,
    P_SPERIOD,
    P_SRES,
    P_TUMBLE,
)
from rocket_env.physics.servo import quantise, servo_latch_due, servo_step
from rocket_env.sim.state import (
    E_APOGEE,
    E_BURNOUT,
    E_CRASH,
    E_LIFTOFF,
    E_MACH,
    E_NONFINITE,
    E_RAIL_EXIT,
    E_TUMBLE,
    S_ACTIVE,
    S_LIFTED,
    S_MAXALT,
    S_ONPAD,
    S_ONRAIL,
    S_PAXB,
    S_PAZB,
    S_PQD,
    S_Q,
    S_SCMD,
    S_SPOS,
    S_SRATE,
    S_STLAST,
    S_SX0,
    S_SX1,
    S_TH,
    S_VX,
    S_VZ,
    S_X,
    S_Z,
)

MIN_ISA_SOUND_SPEED_M_S = 295.0  # the ISA minimum, 11-20 km (295.07 m/s)


@njit(cache=True)
def wind_at(t: float, p: np.ndarray, gust: np.ndarray, wind: float) -> float:
    """Mean wind + the gust held over its period at time ``t`` (m/s toward +Z, S0-WIND-1)."""
    gi = int(t / p[P_GUST_PERIOD] + 1e-9)
    return wind + gust[min(gi, gust.shape[0] - 1)]


@njit(cache=True)
def actuator_angle(st: np.ndarray, p: np.ndarray) -> float:
    """Mount or fin angle (rad): servo position / N_red, stopped at the travel limit even when the
    servo overshoots; zero without an actuator."""
    if p[P_MODE] == MODE_NONE:
        return 0.0
    return min(max(st[S_SPOS] / p[P_NRED], -p[P_DMAX]), p[P_DMAX])


@njit(cache=True)
def advance_rocket(st: np.ndarray, p: np.ndarray, gust: np.ndarray, cmd: float, step0: int, n_sub: int, dt: float,
                    integrator: int, wind: float, comps: np.ndarray, fins: np.ndarray, mq: np.ndarray,
                    mt: np.ndarray, mf: np.ndarray, mi: np.ndarray, cdm: np.ndarray, ev: np.ndarray,
                    y: np.ndarray, prev: np.ndarray, stop_on_tumble: bool, stop_at_apogee: bool) -> None:
    """Advance one rocket by ``n_sub`` physics steps (S0-INT-2 order: servo, forces, integrate)."""
    nred = p[P_NRED]
    has_servo = p[P_MODE] != MODE_NONE
    servo_limit = p[P_DMAX] * nred
    for k in range(n_sub):
        t = (step0 + k) * dt
        # 1. servo: latch (own period + 1 ms, quantised, travel-limited), then Tustin (S0-ACT-4..7)
        if has_servo:
            if servo_latch_due(t, st[S_STLAST], p[P_SPERIOD]):
                c = min(max(cmd * nred, -servo_limit), servo_limit)
                st[S_SCMD] = quantise(c, p[P_SRES])
                st[S_STLAST] = t
            x0, x1, pos, rate = servo_step(st[S_SX0], st[S_SX1], st[S_SPOS], st[S_SCMD], p[P_SCOMP], dt)
            st[S_SX0], st[S_SX1], st[S_SPOS], st[S_SRATE] = x0, x1, pos, rate
        actuator = actuator_angle(st, p)
        # 2. gust held over the step (S0-WIND-1)
        w_total = wind_at(t, p, gust, wind)
        # 3. integrate
        for j in range(6):
            y[j] = st[j]
        on_pad = st[S_ONPAD] > 0.0
        on_rail = st[S_ONRAIL] > 0.0
        if integrator == 0:
            rk4_step(t, dt, y, actuator, w_total, on_pad, on_rail, p, comps, fins, mq, mt, mf, mi, cdm)
        else:
            prev[0], prev[1], prev[2] = st[S_PAXB], st[S_PAZB], st[S_PQD]
            seed_step(t, dt, y, prev, actuator, w_total, on_pad, on_rail, p, comps, fins, mq, mt, mf, mi, cdm)
        t_new = t + dt
        finite = True
        for j in range(6):
            if not math.isfinite(y[j]):
                finite = False
        if not finite:
            ev[E_NONFINITE] = t_new
            st[S_ACTIVE] = 0.0
            return
        vx_old = st[S_VX]
        moved = y[0] != st[S_X] or y[1] != st[S_Z]
        for j in range(6):
            st[j] = y[j]
        if integrator == 1:
            st[S_PAXB], st[S_PAZB], st[S_PQD] = prev[0], prev[1], prev[2]
        # 4. events (S0-RUN-1/3, S0-SCOPE-3)
        if st[S_LIFTED] == 0.0 and moved:
            st[S_LIFTED] = 1.0
            ev[E_LIFTOFF] = t
        if st[S_ONPAD] > 0.0 and st[S_X] > PAD_RELEASE_ALTITUDE_M:
            st[S_ONPAD] = 0.0
        if st[S_ONRAIL] > 0.0 and math.hypot(st[S_X], st[S_Z]) >= p[P_RAIL_LEN]:
            st[S_ONRAIL] = 0.0
            st[S_ONPAD] = 0.0
            ev[E_RAIL_EXIT] = t_new
        if ev[E_BURNOUT] < 0.0 and t_new >= p[P_IGN_DELAY] + p[P_BURN_TIME]:
            ev[E_BURNOUT] = t_new
        if st[S_X] > st[S_MAXALT]:
            st[S_MAXALT] = st[S_X]
        if st[S_LIFTED] > 0.0:
            if ev[E_MACH] < 0.0:
                airspeed = math.hypot(st[S_VX], st[S_VZ] - w_total)
                # the atmosphere is only consulted once the speed could be near the limit
                if airspeed > MACH_LIMIT * MIN_ISA_SOUND_SPEED_M_S and airspeed > MACH_LIMIT * isa(
                        st[S_X] + p[P_SITE_ALT])[3]:
                    ev[E_MACH] = t_new
            if ev[E_APOGEE] < 0.0 and vx_old > 0.0 and st[S_VX] <= 0.0:
                ev[E_APOGEE] = t_new
                if stop_at_apogee:
                    st[S_ACTIVE] = 0.0
                    return
            if ev[E_TUMBLE] < 0.0 and ev[E_APOGEE] < 0.0 and abs(st[S_TH]) > p[P_TUMBLE]:
                ev[E_TUMBLE] = t_new
                if stop_on_tumble:
                    st[S_ACTIVE] = 0.0
                    return
            if st[S_X] < CRASH_ALTITUDE_M:
                ev[E_CRASH] = t_new
                st[S_ACTIVE] = 0.0
                return


@njit(cache=True)
def log_row(st: np.ndarray, p: np.ndarray, gust: np.ndarray, cmd: float, t: float, wind: float,
             comps: np.ndarray, fins: np.ndarray, mq: np.ndarray, mt: np.ndarray, mf: np.ndarray, mi: np.ndarray,
             cdm: np.ndarray, out: np.ndarray) -> None:
    """One logged row (LOG_CHANNELS) from the state at time ``t``."""
    w_total = wind_at(t, p, gust, wind)
    actuator = actuator_angle(st, p)
    r = forces(t, st[S_X], st[S_Z], st[S_VX], st[S_VZ], st[S_TH], st[S_Q], actuator, w_total,
               st[S_ONPAD] > 0.0, st[S_ONRAIL] > 0.0, p, comps, fins, mq, mt, mf, mi, cdm)
    thrust, _ = motor_state(t, p, mt, mf, mi)
    out[0] = t
    out[1] = st[S_TH]
    out[2] = st[S_Q]
    out[3] = r[9]
    out[4] = actuator
    out[5] = cmd
    out[6] = st[S_SPOS]
    out[7] = st[S_X]
    out[8] = st[S_Z]
    out[9] = st[S_VX]
    out[10] = st[S_VZ]
    out[11] = math.hypot(st[S_VX], st[S_VZ] - w_total)
    out[12] = r[14]
    out[13] = thrust
    out[14] = r[5]
    out[15] = r[6]
    out[16] = r[7]
    out[17] = r[8]
    out[18] = r[11]
    out[19] = r[12]
    out[20] = r[13]
    out[21] = w_total
    out[22] = r[15]


@njit(cache=True)
def advance_serial(states, params, gusts, cmds, step0, n_sub, dt, integrator, winds, comps, fins, mq, mt, mf, mi,
                   cdm, events, log_out, do_log, stop_on_tumble, stop_at_apogee):
    """Advance every active rocket of the batch by ``n_sub`` steps on one thread."""
    y = np.empty(6)
    prev = np.empty(3)
    t_end = (step0 + n_sub) * dt
    for i in range(states.shape[0]):
        if states[i, S_ACTIVE] > 0.0:
            advance_rocket(states[i], params[i], gusts[i], cmds[i], step0, n_sub, dt, integrator, winds[i], comps,
                            fins, mq, mt, mf, mi, cdm, events[i], y, prev, stop_on_tumble, stop_at_apogee)
        if do_log:
            log_row(states[i], params[i], gusts[i], cmds[i], t_end, winds[i], comps, fins, mq, mt, mf, mi, cdm,
                     log_out[i])


@njit(cache=True, parallel=True)
def advance_parallel(states, params, gusts, cmds, step0, n_sub, dt, integrator, winds, comps, fins, mq, mt, mf, mi,
                     cdm, events, log_out, do_log, stop_on_tumble, stop_at_apogee):
    """As :func:`advance_serial`, rockets shared over all cores."""
    t_end = (step0 + n_sub) * dt
    for i in prange(states.shape[0]):
        y = np.empty(6)
        prev = np.empty(3)
        if states[i, S_ACTIVE] > 0.0:
            advance_rocket(states[i], params[i], gusts[i], cmds[i], step0, n_sub, dt, integrator, winds[i], comps,
                            fins, mq, mt, mf, mi, cdm, events[i], y, prev, stop_on_tumble, stop_at_apogee)
        if do_log:
            log_row(states[i], params[i], gusts[i], cmds[i], t_end, winds[i], comps, fins, mq, mt, mf, mi, cdm,
                     log_out[i])


PARALLEL_MIN_BATCH = 8  # below this the thread start-up costs more than it saves

