"""Compiled kernels that advance N rockets by whole flight-computer periods (S0-INT-2, S0-ACT-7).

Inside each period every rocket takes ``n_sub`` physics steps of ``dt``: one servo step (latch on
its own period, quantise, Tustin), the gust held, then one RK4 (or seed-scheme) step of the rigid
body, then the events. Rockets are independent rows: each kernel is compiled once, serially
over its rows and without the GIL, and its ``*_parallel`` face runs it on row chunks from worker
threads on all cores (:mod:`rocket_env.threads`). A rocket whose state becomes non-finite keeps its
last finite state and stops, with the ``nonfinite`` event; :func:`hold_in_range` is the env's
guard on top of that, for states that stay finite but leave the physical range.

Two kinds of kernel: :func:`advance_serial` advances a batch by one flight-computer period under
commands set from Python (the generic closed loop of :func:`~rocket_env.sim.simulate`), and
:func:`fly_serial` flies each rocket's whole flight under a compiled control law
(:mod:`rocket_env.sim.laws`: the built-in controllers), with no Python per tick.

The kernels take bundles: :class:`SimRows` (the per-rocket arrays, one row per rocket),
:class:`StepOptions` (the physics step and the stopping rules), the design's
:class:`~rocket_env.physics.tables.AeroTables`, and for whole flights the
:class:`~rocket_env.sim.laws.ControlLaw`, a :class:`FlightClock` and a :class:`FlightLog`; each as
the NamedTuple or as the plain tuple of its fields.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from rocket_env.physics.atmosphere import isa
from rocket_env.physics.constants import CRASH_ALTITUDE_M, MACH_LIMIT, PAD_RELEASE_ALTITUDE_M
from rocket_env.physics.dynamics import ForceResult, forces, rk4_step, seed_step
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
from rocket_env.physics.tables import AeroTables
from rocket_env.sim.laws import LAW_PER_ROW, ControlLaw, law_command, own_setpoint
from rocket_env.sim.state import (
    E_APOGEE,
    E_BURNOUT,
    E_CRASH,
    E_LIFTOFF,
    E_MACH,
    E_NONFINITE,
    E_RAIL_EXIT,
    E_TUMBLE,
    RANGE_POSITION_M,
    RANGE_Q_RAD_S,
    RANGE_SPEED_M_S,
    RANGE_THETA_RAD,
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
from rocket_env.threads import rows_of, run_rows

MIN_ISA_SOUND_SPEED_M_S = 295.0  # the ISA minimum, 11-20 km (295.07 m/s)


class StepOptions(NamedTuple):
    """How the kernels step a flight: fixed for the whole flight (or episode)."""

    dt_s: float  # physics step
    integrator: int  # INTEGRATORS: 0 RK4, 1 the seed's scheme
    stop_on_tumble: bool  # a rocket stops at the tumble event
    stop_at_apogee: bool  # a rocket stops at apogee


class SimRows(NamedTuple):
    """The per-rocket arrays of a batch of N rockets, one row each; the kernels update them in place."""

    states: np.ndarray  # (N, N_STATE) state rows (S_*)
    params: np.ndarray  # (N, N_PARAMS) parameter rows (P_*)
    gusts: np.ndarray  # (N, K) gust sequences (m/s), one sample per gust period
    cmds: np.ndarray  # (N,) actuator commands (rad, before the reduction), held over the period
    winds: np.ndarray  # (N,) mean wind (m/s toward +Z)
    events: np.ndarray  # (N, N_EVENTS) event times (s), -1 until they happen
    log: np.ndarray  # (N, N_LOG) the logged row at the end of the period (written when logging)


@njit(cache=True, _nrt=False)
def wind_at(t: float, p: np.ndarray, gust: np.ndarray, wind: float) -> float:
    """Mean wind + the gust held over its period at time ``t`` (m/s toward +Z, S0-WIND-1)."""
    gi = int(t / p[P_GUST_PERIOD] + 1e-9)
    return wind + gust[min(gi, gust.shape[0] - 1)]


@njit(cache=True, _nrt=False)
def actuator_angle(st: np.ndarray, p: np.ndarray) -> float:
    """Mount or fin angle (rad): servo position / N_red, stopped at the travel limit even when the
    servo overshoots; zero without an actuator."""
    if p[P_MODE] == MODE_NONE:
        return 0.0
    return min(max(st[S_SPOS] / p[P_NRED], -p[P_DMAX]), p[P_DMAX])


@njit(cache=True, inline="always")  # inlined: one compiled layer less in the kernels that call it
def state_forces(t_s: float, st: np.ndarray, p: np.ndarray, wind_m_s: float, tables: AeroTables) -> ForceResult:
    """The force model on one simulator state row: :func:`~rocket_env.physics.dynamics.forces` at
    the row's position, velocity, attitude, actuator angle and pad / rail flags.

    Parameters
    ----------
    t_s : sim time (s).
    st : the state row (``S_*``).
    p : the rocket's parameter row (``P_*``).
    wind_m_s : the total horizontal wind at ``t_s`` (m/s toward +Z), gust included (:func:`wind_at`).
    tables : the design's shared tables.

    Returns
    -------
    ForceResult
        Accelerations and diagnostics, by name.
    """
    return forces(t_s, st[S_X], st[S_Z], st[S_VX], st[S_VZ], st[S_TH], st[S_Q], actuator_angle(st, p), wind_m_s,
                  st[S_ONPAD] > 0.0, st[S_ONRAIL] > 0.0, p, tables)


@njit(cache=True, _nrt=False)
def _pin(v: float, bound: float) -> float:
    """``v`` held inside [-bound, bound]; NaN -> 0."""
    if v != v:
        return 0.0
    return min(max(v, -bound), bound)


@njit(cache=True, _nrt=False)
def hold_in_range(st: np.ndarray) -> bool:
    """True when the row's position, velocity, pitch angle and rate are finite and inside the
    physical range (:data:`rocket_env.sim.state.RANGE_POSITION_M` and its siblings). Otherwise
    pins each of them to the range (NaN to 0), so every value derived from the row stays finite,
    and returns False: the row has left physics (a numerical blow-up) and is to be stopped."""
    if (abs(st[S_X]) <= RANGE_POSITION_M and abs(st[S_Z]) <= RANGE_POSITION_M and abs(st[S_VX]) <= RANGE_SPEED_M_S
            and abs(st[S_VZ]) <= RANGE_SPEED_M_S and abs(st[S_TH]) <= RANGE_THETA_RAD
            and abs(st[S_Q]) <= RANGE_Q_RAD_S):
        return True  # (a NaN fails its comparison)
    st[S_X] = _pin(st[S_X], RANGE_POSITION_M)
    st[S_Z] = _pin(st[S_Z], RANGE_POSITION_M)
    st[S_VX] = _pin(st[S_VX], RANGE_SPEED_M_S)
    st[S_VZ] = _pin(st[S_VZ], RANGE_SPEED_M_S)
    st[S_TH] = _pin(st[S_TH], RANGE_THETA_RAD)
    st[S_Q] = _pin(st[S_Q], RANGE_Q_RAD_S)
    return False


@njit(cache=True, _nrt=False)
def advance_rocket(st: np.ndarray, p: np.ndarray, gust: np.ndarray, ev: np.ndarray, cmd: float, wind: float,
                   step0: int, n_sub: int, opts: StepOptions, tables: AeroTables, y: np.ndarray,
                   prev: np.ndarray) -> None:
    """Advance one rocket by ``n_sub`` physics steps from step ``step0`` (S0-INT-2 order: servo,
    forces, integrate), under command ``cmd`` (rad) and mean wind ``wind`` (m/s); ``st`` and
    ``ev`` are updated in place, ``y`` (6,) and ``prev`` (3,) are scratch."""
    dt = opts.dt_s
    integrator = opts.integrator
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
            rk4_step(t, dt, y, actuator, w_total, on_pad, on_rail, p, tables)
        else:
            prev[0], prev[1], prev[2] = st[S_PAXB], st[S_PAZB], st[S_PQD]
            seed_step(t, dt, y, prev, actuator, w_total, on_pad, on_rail, p, tables)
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
                if opts.stop_at_apogee:
                    st[S_ACTIVE] = 0.0
                    return
            if ev[E_TUMBLE] < 0.0 and ev[E_APOGEE] < 0.0 and abs(st[S_TH]) > p[P_TUMBLE]:
                ev[E_TUMBLE] = t_new
                if opts.stop_on_tumble:
                    st[S_ACTIVE] = 0.0
                    return
            if st[S_X] < CRASH_ALTITUDE_M:
                ev[E_CRASH] = t_new
                st[S_ACTIVE] = 0.0
                return


@njit(cache=True, _nrt=False)
def log_row(st: np.ndarray, p: np.ndarray, gust: np.ndarray, cmd: float, t: float, wind: float, tables: AeroTables,
            out: np.ndarray) -> None:
    """One logged row (LOG_CHANNELS) from the state at time ``t`` into ``out``."""
    w_total = wind_at(t, p, gust, wind)
    r = state_forces(t, st, p, w_total, tables)
    out[0] = t
    out[1] = st[S_TH]
    out[2] = st[S_Q]
    out[3] = r.alpha_rad
    out[4] = actuator_angle(st, p)
    out[5] = cmd
    out[6] = st[S_SPOS]
    out[7] = st[S_X]
    out[8] = st[S_Z]
    out[9] = st[S_VX]
    out[10] = st[S_VZ]
    out[11] = math.hypot(st[S_VX], st[S_VZ] - w_total)
    out[12] = r.mach
    out[13] = r.thrust_n
    out[14] = r.cn
    out[15] = r.ca
    out[16] = r.cm
    out[17] = r.x_cp_m
    out[18] = r.mass_kg
    out[19] = r.iy_kg_m2
    out[20] = r.x_cg_m
    out[21] = w_total
    out[22] = r.q_dyn_pa


@njit(cache=True, inline="always")  # inlined: the body of advance_serial's loop
def _advance_row(rows: SimRows, i: int, step0: int, n_sub: int, do_log: bool, opts: StepOptions,
                 tables: AeroTables, y: np.ndarray, prev: np.ndarray) -> None:
    """Row ``i`` of the batch: advance it when active, then log it when asked."""
    st, p, gust = rows.states[i], rows.params[i], rows.gusts[i]
    if st[S_ACTIVE] > 0.0:
        advance_rocket(st, p, gust, rows.events[i], rows.cmds[i], rows.winds[i], step0, n_sub, opts, tables, y,
                       prev)
    if do_log:
        log_row(st, p, gust, rows.cmds[i], (step0 + n_sub) * opts.dt_s, rows.winds[i], tables, rows.log[i])


@njit(cache=True, nogil=True)
def advance_serial(rows: SimRows | tuple, step0: int, n_sub: int, do_log: bool, opts: StepOptions | tuple,
                   tables: AeroTables | tuple) -> None:
    """Advance every active rocket of the batch by ``n_sub`` physics steps from step ``step0`` on
    one thread, and write each row's log to ``rows.log`` when ``do_log``.

    Parameters
    ----------
    rows : the batch's per-rocket arrays, updated in place.
    step0 : index of the first physics step (its time is ``step0 * opts.dt_s``).
    n_sub : physics steps to take (0 only logs).
    do_log : write the logged row of each rocket at the end of the period.
    opts : the physics step and the stopping rules.
    tables : the design's shared tables.

    Each bundle may also be given as the plain tuple of its fields (``tuple(rows)``): numba types
    a plain tuple argument in a fraction of the time it takes for a NamedTuple, which a caller
    stepping once per flight-computer period notices (:func:`~rocket_env.sim.simulate.simulate`
    passes plain tuples).
    """
    rows, opts, tables = SimRows(*rows), StepOptions(*opts), AeroTables(*tables)
    y = np.empty(6)
    prev = np.empty(3)
    for i in range(rows.states.shape[0]):
        _advance_row(rows, i, step0, n_sub, do_log, opts, tables, y, prev)


def advance_parallel(rows: SimRows | tuple, step0: int, n_sub: int, do_log: bool, opts: StepOptions | tuple,
                     tables: AeroTables | tuple) -> None:
    """As :func:`advance_serial`, rockets shared over all cores: the same compiled kernel on
    contiguous row chunks, one worker thread each (:func:`rocket_env.threads.run_rows`)."""
    cut = tuple(rows)
    run_rows(lambda a, b: advance_serial(rows_of(cut, a, b), step0, n_sub, do_log, opts, tables), cut[0].shape[0])


PARALLEL_MIN_BATCH = 64  # rows per period-step call below which the hand-off to the worker threads (about
# 0.2 ms a call, measured with the vector env) costs more than sharing the rows saves


# --- whole flights in closed loop: the built-in control laws inside the kernel ---------------------------


class FlightLog(NamedTuple):
    """What :func:`fly_serial` / :func:`fly_parallel` write per rocket (updated in place)."""

    log: np.ndarray  # (N, T+1, N_LOG) the logged rows: the start, then the end of every tick; (N, 1, N_LOG) unused
    active_ticks: np.ndarray  # (N,) int64: ticks each rocket flew (was active at the tick's start)
    bad_command_s: np.ndarray  # (N,) time (s) the law gave a non-finite command (the rocket stops), -1 none


class FlightClock(NamedTuple):
    """The flight computer's clock and what to record, for a whole flight."""

    n_ticks: int  # flight-computer periods to fly
    controller_dt_s: float  # flight-computer period
    substeps: int  # physics steps per period
    do_log: bool  # write the log


@njit(cache=True, _nrt=False)
def _fly_row(rows: SimRows, law: ControlLaw, i: int, clock: FlightClock, out: FlightLog, opts: StepOptions,
             tables: AeroTables, y: np.ndarray, prev: np.ndarray) -> None:
    """Row ``i``'s whole flight: at each tick the law's command from the true attitude and rate
    and its own setpoint program, then the period's physics steps and the log row; after the
    rocket stops, its last log row repeats to the end (as :func:`~rocket_env.sim.simulate` logs)."""
    st, p, gust, ev = rows.states[i], rows.params[i], rows.gusts[i], rows.events[i]
    wind = rows.winds[i]
    n_sub = clock.substeps
    log = out.log[i]
    last = 0
    for tick in range(clock.n_ticks):
        if st[S_ACTIVE] <= 0.0:
            break
        t = tick * clock.controller_dt_s
        cmd = law_command(law, i, tick, t, st[S_TH], st[S_Q], own_setpoint(law, tick), 0.0)
        if not math.isfinite(cmd):
            out.bad_command_s[i] = t
            break
        rows.cmds[i] = cmd
        if tick == 0 and clock.do_log:
            log_row(st, p, gust, cmd, 0.0, wind, tables, log[0])
        step0 = tick * n_sub
        advance_rocket(st, p, gust, ev, cmd, wind, step0, n_sub, opts, tables, y, prev)
        last = tick + 1
        if clock.do_log:
            log_row(st, p, gust, cmd, (step0 + n_sub) * opts.dt_s, wind, tables, log[last])
    out.active_ticks[i] = last
    if clock.do_log:
        for k in range(last + 1, log.shape[0]):
            for c in range(log.shape[1]):
                log[k, c] = log[last, c]


@njit(cache=True, nogil=True)
def fly_serial(rows: SimRows | tuple, law: ControlLaw | tuple, clock: FlightClock | tuple, out: FlightLog | tuple,
               opts: StepOptions | tuple, tables: AeroTables | tuple) -> None:
    """Fly every rocket of the batch for its whole flight under the compiled control ``law``, on
    one thread.

    Parameters
    ----------
    rows : the batch's per-rocket arrays (``cmds`` ends as each rocket's last command), updated in place.
    law : the control law, one state row per rocket (:mod:`rocket_env.sim.laws`).
    clock : ticks to fly, the flight-computer period, substeps and whether to log.
    out : the log, ticks flown and non-finite-command times, written in place.
    opts : the physics step and the stopping rules.
    tables : the design's shared tables.

    Each bundle may be the NamedTuple or the plain tuple of its fields.
    """
    rows, law, clock = SimRows(*rows), ControlLaw(*law), FlightClock(*clock)
    out, opts, tables = FlightLog(*out), StepOptions(*opts), AeroTables(*tables)
    y = np.empty(6)
    prev = np.empty(3)
    for i in range(rows.states.shape[0]):
        _fly_row(rows, law, i, clock, out, opts, tables, y, prev)


def fly_parallel(rows: SimRows | tuple, law: ControlLaw | tuple, clock: FlightClock | tuple, out: FlightLog | tuple,
                 opts: StepOptions | tuple, tables: AeroTables | tuple) -> None:
    """As :func:`fly_serial`, rockets shared over all cores: each worker thread flies chunks of
    rockets, whole flights with no synchronisation per tick; several chunks per thread, so flights
    of different lengths balance (:func:`rocket_env.threads.run_rows`)."""
    r, lw, o = tuple(rows), tuple(law), tuple(out)

    def run(a: int, b: int) -> None:
        fly_serial(rows_of(r, a, b), rows_of(lw, a, b, LAW_PER_ROW), clock, rows_of(o, a, b), opts, tables)

    run_rows(run, r[0].shape[0], chunks_per_thread=FLIGHT_CHUNKS_PER_THREAD)


FLIGHT_CHUNKS_PER_THREAD = 8  # whole flights differ in length: hand them out in smaller chunks
