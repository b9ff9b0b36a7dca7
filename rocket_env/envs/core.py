"""The batched env core: N rockets, one flight-computer period per step, in one compiled call.

A step of row i: clip the action to [-1, 1], command the actuator a x delta_max (mount or fin
angle, before the reduction), advance the rocket by the period's physics substeps with the servo
latch exactly as :func:`rocket_env.sim.simulate` flies it, then take the flight computer's sensor
sample, build the observation, the shared cost (:mod:`rocket_env.envs.cost`) and the end flags. A
row whose state goes non-finite or leaves the physical range (:func:`rocket_env.sim.kernel.hold_in_range`)
ends there as a failure, its state held at the range's edge, so that the observation (NaN-free,
clipped to its finite box), the reward and the true state stay finite whatever the inputs. The
scalar env is this core with N = 1; the vector env and the SB3 adapter use it with N rows, so all
three are the same numbers.

:meth:`RocketBatch.fly` runs the same step inside one compiled call for every row's whole episode,
under a compiled control law (:mod:`rocket_env.sim.laws`, the built-in controllers):
:func:`~rocket_env.envs.rollout.rollout`, the tuners and ``bench`` fly the seed PID and the state
feedback that way, with no Python per tick. The kernels are compiled serially and without the GIL;
their ``*_parallel`` faces share the rows over the cores from worker threads
(:mod:`rocket_env.threads`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from rocket_env.envs.cost import N_COST, failure_cost, stage_cost
from rocket_env.envs.task import EpisodeSampler, Task, gust_samples
from rocket_env.flight_computer.estimators import N_EST_STATE, estimator_init, estimator_rate, estimator_step
from rocket_env.flight_computer.sensors import ACCEL_FULL_SCALE_G, GYRO_FULL_SCALE_RAD_S, sense
from rocket_env.physics.dynamics import motor_state
from rocket_env.physics.params import P_DMAX, P_IGN_DELAY, P_RAIL_ANGLE, P_WIND
from rocket_env.physics.tables import AeroTables
from rocket_env.sim.kernel import (
    PARALLEL_MIN_BATCH,
    StepOptions,
    actuator_angle,
    advance_rocket,
    hold_in_range,
    wind_at,
)
from rocket_env.sim.laws import LAW_PER_ROW, ControlLaw, law_command
from rocket_env.sim.state import (
    E_APOGEE,
    E_CRASH,
    E_NONFINITE,
    E_TUMBLE,
    INTEGRATORS,
    N_EVENTS,
    N_STATE,
    S_ACTIVE,
    S_Q,
    S_TH,
    S_VX,
    S_VZ,
    S_X,
    initial_states,
)
from rocket_env.threads import rows_of, run_rows

# --- observation (float32), see the env docstring table --------------------------------------------
OBS_NAMES = (
    "attitude_error_rad",  # setpoint - sensed attitude
    "gyro_rad_s",  # sensed pitch rate
    "setpoint_rad",
    "setpoint_rate_rad_s",
    "error_integral_rad_s",  # trapezoidal integral of the sensed attitude error, clipped
    "last_action",  # the previous normalised command
    "time_since_ignition_s",
    "thrust_fraction",  # the nominal thrust curve at this time / its peak (known to the flight computer)
    "accel_x_g",  # sensed specific force along the body axis (g)
    "accel_z_g",  # sensed specific force along body z (g)
)
OBS_DIM = len(OBS_NAMES)
# The pitch plane's mirror symmetry: reflecting a flight about the vertical (attitude, rate, setpoint,
# wind, misalignment, command -> their negatives) flips the sign of these features (-1) and keeps the
# others (+1: time, thrust, axial acceleration). A controller that is odd in the -1 features flies the
# mirrored flight with the mirrored commands, and commands nothing when they are all zero.
OBS_MIRROR_SIGNS = (-1.0, -1.0, -1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, -1.0)
(O_ERR, O_GYRO, O_SP, O_SPRATE, O_INT, O_LAST, O_TIME, O_THRUST, O_AX, O_AZ) = range(OBS_DIM)
ERROR_INTEGRAL_LIMIT = 1.0  # rad s

# --- per-row episode bookkeeping (float64 columns) -------------------------------------------------
EP_NAMES = ("tick", "ticks_limit", "sp_kind", "sp_value", "sp_t0", "gyro_bias", "last_action", "integral",
            "err_prev", "done", "terminated", "truncated", "failed", "episode_cost", "sum_attitude", "sum_rate",
            "sum_actuator", "sum_actuator_rate", "sum_failure")
(EP_TICK, EP_LIMIT, EP_SPK, EP_SPV, EP_SPT, EP_BIAS, EP_LAST, EP_INT, EP_EPREV, EP_DONE, EP_TERM, EP_TRUNC,
 EP_FAILED, EP_COST, EP_SUM0) = range(len(EP_NAMES) - N_COST + 1)
N_EP = len(EP_NAMES)

# --- per-step outputs (float64 columns): cost components, then the true state for `info` -----------
OUT_NAMES = ("cost_attitude", "cost_rate", "cost_actuator", "cost_actuator_rate", "cost_failure", "cost",
             "t_s", "theta_rad", "q_rad_s", "setpoint_rad", "actuator_rad", "altitude_m", "airspeed_m_s")
(OUT_COST, OUT_T, OUT_TH, OUT_Q, OUT_SP, OUT_ACT, OUT_ALT, OUT_V) = (N_COST, N_COST + 1, N_COST + 2, N_COST + 3,
                                                                     N_COST + 4, N_COST + 5, N_COST + 6, N_COST + 7)
N_OUT = len(OUT_NAMES)



# --- the bundles the compiled step takes -----------------------------------------------------------
class EnvOptions(NamedTuple):
    """How the env core steps an episode: fixed for the batch."""

    dt_s: float  # physics step
    substeps: int  # physics steps per flight-computer period
    controller_dt_s: float  # flight-computer period
    integrator: int  # INTEGRATORS: 0 RK4, 1 the seed's scheme
    stop_at_apogee: bool  # the episode ends at apogee
    estimator: int  # attitude estimator kind (0: the true attitude + noise)


class EnvRows(NamedTuple):
    """The per-row arrays of a :class:`RocketBatch` (N rows each); the kernels update them in place."""

    states: np.ndarray  # (N, N_STATE) simulator state rows
    params: np.ndarray  # (N, N_PARAMS) this episode's parameter rows
    gusts: np.ndarray  # (N, K) gust sequences (m/s)
    events: np.ndarray  # (N, N_EVENTS) event times (s), -1 until they happen
    ep: np.ndarray  # (N, N_EP) episode bookkeeping (EP_*)
    noise: np.ndarray  # (N, T, 4) standard-normal sensor draws per tick
    hist: np.ndarray  # (N, latency + 1, 4) ring of sensor samples (the latency)
    est: np.ndarray  # (N, N_EST_STATE) attitude-estimator states
    obs: np.ndarray  # (N, OBS_DIM) float64 observations
    out: np.ndarray  # (N, N_OUT) cost components and the true state


class EnvConstants(NamedTuple):
    """What the step reads and never writes, shared by every row."""

    p_nom: np.ndarray  # (N_PARAMS,) the nominal parameter row (what the flight computer knows)
    noise_sd: np.ndarray  # (4,) sensor noise SDs: attitude rad, gyro rad/s, accel x g, accel z g
    est_params: np.ndarray  # the attitude estimator's parameters
    cost_weights: np.ndarray  # the cost weights (rocket_env.envs.cost)
    max_thrust_n: float  # peak of the nominal thrust curve
    obs_low: np.ndarray  # (OBS_DIM,) observation clip bounds
    obs_high: np.ndarray


@njit(cache=True)
def setpoint_at(kind: float, value: float, t0: float, t: float) -> tuple[float, float]:
    """(theta_sp rad, d theta_sp/dt rad/s) of a zero / step / ramp program (S0-CTRL-1)."""
    if t < t0 or kind == 0.0:
        return 0.0, 0.0
    if kind == 1.0:
        return value, 0.0
    return value * (t - t0), value


# _nrt=False (here and on _step_row): the row bodies allocate nothing and every array they see is held by
# their caller, so numba's reference counting of each array passed in (about 30 atomic increments and
# decrements per call) is dropped; the numbers are the same
@njit(cache=True, _nrt=False)
def _observe(rows: EnvRows, i: int, tick: int, first: bool, opts: EnvOptions, consts: EnvConstants,
             tables: AeroTables, h: np.ndarray) -> None:
    """Sensor sample of row ``i`` at tick ``tick``, latency ring, the attitude estimator (when one
    is set: it sees only the delayed gyro and accelerometer samples), error integral and the
    observation row. ``h`` (4,) is scratch."""
    st, ep, noise, hist, est, obs = rows.states[i], rows.ep[i], rows.noise[i], rows.hist[i], rows.est[i], rows.obs[i]
    p_nom, est_p, lo, hi = consts.p_nom, consts.est_params, consts.obs_low, consts.obs_high
    cdt = opts.controller_dt_s
    t = tick * opts.substeps * opts.dt_s
    k = min(tick, noise.shape[0] - 1)
    sense(st, rows.params[i], rows.gusts[i], t, noise[k], consts.noise_sd, ep[EP_BIAS], tables, h)
    n_ring = hist.shape[0]
    if first:
        for j in range(n_ring):
            for c in range(4):
                hist[j, c] = h[c]
    else:
        for c in range(4):
            hist[tick % n_ring, c] = h[c]
    m = hist[(tick + 1) % n_ring]  # the sample of tick - latency (the reset sample before that)
    kind = opts.estimator
    if kind == 0:  # the true attitude (+ noise) and the raw gyro
        theta_fc, rate_fc = m[0], m[1]
    else:
        if first:  # on the pad: the rail angle the flight computer is told, levelled by the accelerometer
            estimator_init(kind, est, est_p, p_nom[P_RAIL_ANGLE], m[1], m[2], m[3])
            theta_fc = est[0]
        else:
            theta_fc = estimator_step(kind, est, est_p, m[1], m[2], m[3], cdt)
        rate_fc = estimator_rate(kind, est, m[1])
    sp, sp_rate = setpoint_at(ep[EP_SPK], ep[EP_SPV], ep[EP_SPT], t)
    e = sp - theta_fc
    if first:
        ep[EP_INT] = 0.0
    else:
        ep[EP_INT] = min(max(ep[EP_INT] + 0.5 * (ep[EP_EPREV] + e) * cdt, -ERROR_INTEGRAL_LIMIT),
                         ERROR_INTEGRAL_LIMIT)
    ep[EP_EPREV] = e
    thrust_nom, _ = motor_state(t, p_nom, tables)
    obs[O_ERR] = e
    obs[O_GYRO] = rate_fc
    obs[O_SP] = sp
    obs[O_SPRATE] = sp_rate
    obs[O_INT] = ep[EP_INT]
    obs[O_LAST] = ep[EP_LAST]
    obs[O_TIME] = t - p_nom[P_IGN_DELAY]
    obs[O_THRUST] = thrust_nom / consts.max_thrust_n
    obs[O_AX] = m[2]
    obs[O_AZ] = m[3]
    for j in range(obs.shape[0]):
        v = obs[j]
        if v != v:  # NaN passes min/max: a sensor value of a broken row becomes 0, then the clip
            v = 0.0
        obs[j] = min(max(v, lo[j]), hi[j])


@njit(cache=True, _nrt=False)  # see _observe
def _step_row(rows: EnvRows, i: int, a: float, opts: EnvOptions, consts: EnvConstants, tables: AeroTables,
              y: np.ndarray, prev: np.ndarray, h: np.ndarray) -> None:
    """One flight-computer period of row ``i`` under action ``a`` (see the module docstring); the
    body of both step kernels. ``y`` (6,), ``prev`` (3,) and ``h`` (4,) are scratch."""
    st, p, gust, ev, ep, out = rows.states[i], rows.params[i], rows.gusts[i], rows.events[i], rows.ep[i], rows.out[i]
    w = consts.cost_weights
    cdt = opts.controller_dt_s
    if ep[EP_DONE] > 0.0:
        return
    a = min(max(a, -1.0), 1.0)
    a_prev = ep[EP_LAST]
    tick = int(ep[EP_TICK])
    n_sub = opts.substeps
    broke = False
    if st[S_ACTIVE] > 0.0:
        step_opts = StepOptions(opts.dt_s, opts.integrator, True, opts.stop_at_apogee)
        advance_rocket(st, p, gust, ev, a * p[P_DMAX], p[P_WIND], tick * n_sub, n_sub, step_opts, tables, y, prev)
        broke = not hold_in_range(st)
    tick += 1
    ep[EP_TICK] = tick
    ep[EP_LAST] = a
    t = tick * n_sub * opts.dt_s
    sp, _ = setpoint_at(ep[EP_SPK], ep[EP_SPV], ep[EP_SPT], t)
    if broke:  # left the physical range: a failure, scored by the failure penalty alone (the state is no flight's)
        st[S_ACTIVE] = 0.0
        if ev[E_NONFINITE] < 0.0:
            ev[E_NONFINITE] = t
        for j in range(N_COST - 1):
            out[j] = 0.0
        total = 0.0
    else:
        total = stage_cost(sp - st[S_TH], st[S_Q], a, a_prev, cdt, w, out)
    failed = ev[E_TUMBLE] >= 0.0 or ev[E_CRASH] >= 0.0 or ev[E_NONFINITE] >= 0.0
    limit = ep[EP_LIMIT]
    out[N_COST - 1] = 0.0
    if failed:
        out[N_COST - 1] = failure_cost((limit - tick) * cdt, limit * cdt, w)
        total += out[N_COST - 1]
    out[OUT_COST] = total
    ep[EP_COST] += total
    for j in range(N_COST):
        ep[EP_SUM0 + j] += out[j]
    terminated = failed or (opts.stop_at_apogee and ev[E_APOGEE] >= 0.0)
    truncated = (not terminated) and tick >= limit
    ep[EP_FAILED] = 1.0 if failed else 0.0
    ep[EP_TERM] = 1.0 if terminated else 0.0
    ep[EP_TRUNC] = 1.0 if truncated else 0.0
    if terminated or truncated:
        ep[EP_DONE] = 1.0
    _observe(rows, i, tick, False, opts, consts, tables, h)
    _true_state(st, p, gust, t, sp, out)


@njit(cache=True)
def _true_state(st, p, gust, t, sp, out):
    out[OUT_T] = t
    out[OUT_TH] = st[S_TH]
    out[OUT_Q] = st[S_Q]
    out[OUT_SP] = sp
    out[OUT_ACT] = actuator_angle(st, p)
    out[OUT_ALT] = st[S_X]
    out[OUT_V] = math.hypot(st[S_VX], st[S_VZ] - wind_at(t, p, gust, p[P_WIND]))


@njit(cache=True, nogil=True)
def step_serial(rows: EnvRows, actions: np.ndarray, opts: EnvOptions, consts: EnvConstants,
                tables: AeroTables) -> None:
    """Step every row by one flight-computer period under ``actions`` (N,), on one thread.

    Each bundle may also be given as the plain tuple of its fields, as :class:`RocketBatch` passes
    them: numba types a plain tuple argument faster than a NamedTuple, on every step."""
    rows, opts, consts, tables = EnvRows(*rows), EnvOptions(*opts), EnvConstants(*consts), AeroTables(*tables)
    y = np.empty(6)
    prev = np.empty(3)
    h = np.empty(4)
    for i in range(rows.states.shape[0]):
        _step_row(rows, i, actions[i], opts, consts, tables, y, prev, h)


def step_parallel(rows: EnvRows | tuple, actions: np.ndarray, opts: EnvOptions | tuple, consts: EnvConstants | tuple,
                  tables: AeroTables | tuple) -> None:
    """As :func:`step_serial`, rows shared over all cores: the same compiled kernel on contiguous
    row chunks, one worker thread each (:func:`rocket_env.threads.run_rows`)."""
    cut = tuple(rows)
    run_rows(lambda a, b: step_serial(rows_of(cut, a, b), actions[a:b], opts, consts, tables), cut[0].shape[0])


@njit(cache=True, _nrt=False)
def _row_law_command(law: ControlLaw, i: int, tick: int, t_s: float, obs: np.ndarray) -> float:
    """The law's command for row ``i`` at tick ``tick`` from what the flight computer sees: the sensed
    attitude (setpoint - observed error), the observed gyro, the row's setpoint and its rate as the
    float32 observation holds it. The one place both the fused flight and the residual step ask it."""
    sp = obs[O_SP]
    return law_command(law, i, tick, t_s, sp - obs[O_ERR], obs[O_GYRO], sp, float(np.float32(obs[O_SPRATE])))


@njit(cache=True, nogil=True)
def step_residual_serial(rows: EnvRows, actions: np.ndarray, base: ControlLaw, scale: float, bad_command_s: np.ndarray,
                         opts: EnvOptions, consts: EnvConstants, tables: AeroTables) -> None:
    """Step every row by one flight-computer period under the compiled ``base`` law's command plus
    ``scale`` x ``actions`` (N,) (residual control): the action of row i is cmd_i / delta_max +
    scale a_i, clipped to [-1, 1]. The base law sees what it sees in :func:`fly_episodes_serial`
    at the same tick, so zero actions fly exactly the base controller's episodes. A non-finite
    base command is recorded in ``bad_command_s`` (time, s) and replaced by 0. Bundles as for
    :func:`step_serial`."""
    rows, base = EnvRows(*rows), ControlLaw(*base)
    opts, consts, tables = EnvOptions(*opts), EnvConstants(*consts), AeroTables(*tables)
    y = np.empty(6)
    prev = np.empty(3)
    h = np.empty(4)
    for i in range(rows.states.shape[0]):
        ep, obs = rows.ep[i], rows.obs[i]
        if ep[EP_DONE] > 0.0:
            continue
        tick = int(ep[EP_TICK])
        t = tick * opts.controller_dt_s
        cmd = _row_law_command(base, i, tick, t, obs)
        if not math.isfinite(cmd):
            bad_command_s[i] = t
            cmd = 0.0
        _step_row(rows, i, cmd / rows.params[i, P_DMAX] + scale * actions[i], opts, consts, tables, y, prev, h)


def step_residual_parallel(rows: EnvRows | tuple, actions: np.ndarray, base: ControlLaw | tuple, scale: float,
                           bad_command_s: np.ndarray, opts: EnvOptions | tuple, consts: EnvConstants | tuple,
                           tables: AeroTables | tuple) -> None:
    """As :func:`step_residual_serial`, rows shared over all cores (:func:`rocket_env.threads.run_rows`)."""
    cut, law = tuple(rows), tuple(base)

    def run(a: int, b: int) -> None:
        step_residual_serial(rows_of(cut, a, b), actions[a:b], rows_of(law, a, b, LAW_PER_ROW), scale,
                             bad_command_s[a:b], opts, consts, tables)

    run_rows(run, cut[0].shape[0])


@njit(cache=True)
def reset_rows_kernel(reset: np.ndarray, rows: EnvRows, opts: EnvOptions, consts: EnvConstants,
                      tables: AeroTables) -> None:
    """Initial sensor sample and observation of the rows ``reset`` (indices) just reset (bundles as
    for :func:`step_serial`)."""
    rows, opts, consts, tables = EnvRows(*rows), EnvOptions(*opts), EnvConstants(*consts), AeroTables(*tables)
    h = np.empty(4)
    for i in reset:
        _observe(rows, i, 0, True, opts, consts, tables, h)
        ep = rows.ep[i]
        sp, _ = setpoint_at(ep[EP_SPK], ep[EP_SPV], ep[EP_SPT], 0.0)
        for j in range(N_COST + 1):
            rows.out[i, j] = 0.0
        _true_state(rows.states[i], rows.params[i], rows.gusts[i], 0.0, sp, rows.out[i])


# --- whole episodes in closed loop: a compiled control law flies every row ---------------------------
LOG_ROWS = ("theta_rad", "q_rad_s", "setpoint_rad", "actuator_rad", "action")  # EpisodeLog.logs rows
(L_TH, L_Q, L_SP, L_ACT, L_ACTION) = range(len(LOG_ROWS))


class EpisodeClock(NamedTuple):
    """How many ticks to fly at most, the flight computer's period and whether to log."""

    max_ticks: int
    controller_dt_s: float
    do_log: bool


class EpisodeLog(NamedTuple):
    """What :func:`fly_episodes_serial` / :func:`fly_episodes_parallel` write (in place)."""

    logs: np.ndarray  # (N, 5, T+1) LOG_ROWS at each tick's end (column 0: the reset), or (N, 5, 1) unused
    bad_command_s: np.ndarray  # (N,) time (s) the law gave a non-finite command (the row stops), -1 none


@njit(cache=True)
def _fly_episode(rows: EnvRows, law: ControlLaw, i: int, clock: EpisodeClock, out: EpisodeLog, opts: EnvOptions,
                 consts: EnvConstants, tables: AeroTables, y: np.ndarray, prev: np.ndarray, h: np.ndarray) -> None:
    """Row ``i``'s episode from its reset to its end under the law, each tick exactly as
    :func:`~rocket_env.envs.rollout.rollout` flies a controller: the law sees the sensed attitude
    (setpoint - observed error), the observed gyro, the row's setpoint and its rate (as the float32
    observation holds it); its command / delta_max is the action. After the end the last logged
    values repeat."""
    ep, obs, res, p = rows.ep[i], rows.obs[i], rows.out[i], rows.params[i]
    logs = out.logs
    dmax = p[P_DMAX]
    k = 0
    while k < clock.max_ticks and ep[EP_DONE] == 0.0:
        t = k * clock.controller_dt_s
        cmd = _row_law_command(law, i, k, t, obs)
        if not math.isfinite(cmd):
            out.bad_command_s[i] = t
            break
        k += 1
        a = cmd / dmax
        _step_row(rows, i, a, opts, consts, tables, y, prev, h)
        if clock.do_log:
            logs[i, L_TH, k] = res[OUT_TH]
            logs[i, L_Q, k] = res[OUT_Q]
            logs[i, L_SP, k] = res[OUT_SP]
            logs[i, L_ACT, k] = res[OUT_ACT]
            logs[i, L_ACTION, k] = min(max(a, -1.0), 1.0)
    if clock.do_log:
        for j in range(k + 1, logs.shape[2]):
            for c in range(logs.shape[1]):
                logs[i, c, j] = logs[i, c, k]


@njit(cache=True, nogil=True)
def fly_episodes_serial(rows: EnvRows | tuple, law: ControlLaw | tuple, clock: EpisodeClock | tuple,
                        out: EpisodeLog | tuple, opts: EnvOptions | tuple, consts: EnvConstants | tuple,
                        tables: AeroTables | tuple) -> None:
    """Fly every row (just reset) to its episode's end under the compiled control ``law`` (one
    state row per env row), on one thread; bundles as for :func:`step_serial`."""
    rows, law, clock, out = EnvRows(*rows), ControlLaw(*law), EpisodeClock(*clock), EpisodeLog(*out)
    opts, consts, tables = EnvOptions(*opts), EnvConstants(*consts), AeroTables(*tables)
    y = np.empty(6)
    prev = np.empty(3)
    h = np.empty(4)
    for i in range(rows.states.shape[0]):
        _fly_episode(rows, law, i, clock, out, opts, consts, tables, y, prev, h)


def fly_episodes_parallel(rows: EnvRows | tuple, law: ControlLaw | tuple, clock: EpisodeClock | tuple,
                          out: EpisodeLog | tuple, opts: EnvOptions | tuple, consts: EnvConstants | tuple,
                          tables: AeroTables | tuple) -> None:
    """As :func:`fly_episodes_serial`, rows shared over all cores: each worker thread flies chunks
    of whole episodes with no synchronisation per tick; several chunks per thread, so episodes of
    different lengths balance (:func:`rocket_env.threads.run_rows`)."""
    r, lw, o = tuple(rows), tuple(law), tuple(out)

    def run(a: int, b: int) -> None:
        fly_episodes_serial(rows_of(r, a, b), rows_of(lw, a, b, LAW_PER_ROW), clock, rows_of(o, a, b), opts, consts,
                            tables)

    run_rows(run, r[0].shape[0], chunks_per_thread=EPISODE_CHUNKS_PER_THREAD)


EPISODE_CHUNKS_PER_THREAD = 8  # episodes differ in length: hand them out in smaller chunks


def observation_bounds(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """Finite (low, high) bounds of the observation (float64; the spaces use float32)."""
    two_pi = 2.0 * math.pi
    gyro = GYRO_FULL_SCALE_RAD_S
    acc = ACCEL_FULL_SCALE_G
    ign = task.rocket.motor.ignition_delay_s
    t_hi = task.episode_time_s + 1.0
    lo = np.array([-two_pi, -gyro, -two_pi, -two_pi, -ERROR_INTEGRAL_LIMIT, -1.0, -ign, 0.0, -acc, -acc])
    hi = np.array([two_pi, gyro, two_pi, two_pi, ERROR_INTEGRAL_LIMIT, 1.0, t_hi - ign, 1.0, acc, acc])
    # stored as float32 in the spaces: keep the float64 clip inside the float32 box, and the box finite
    # (an ignition delay beyond float32's range would give an infinite time bound)
    f32 = float(np.finfo(np.float32).max)
    lo, hi = np.clip(lo, -f32, f32), np.clip(hi, -f32, f32)
    return lo.astype(np.float32).astype(np.float64), hi.astype(np.float32).astype(np.float64)


class RocketBatch:
    """N independent rockets of one :class:`Task`, stepped together (the engine of every env).

    Rows are reset individually (:meth:`reset_rows`) from the caller's Generators; :meth:`step`
    advances every row that is not done and leaves the results in ``obs`` (N, OBS_DIM) float32,
    ``out`` (N, N_OUT) (cost components and true state), ``terminated``/``truncated`` (N,) bool.
    """

    def __init__(self, task: Task, n: int, parallel: bool | None = None):
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"num_envs = {n!r}; allowed: an integer >= 1")
        self.task = task
        self.n = int(n)
        model = task.model
        self.model = model
        sim = task.rocket.simulation
        self.p_nom = model.params.copy()
        self.max_thrust_n = float(np.max(model.motor_f)) * task.rocket.motor.thrust_scale
        if not self.max_thrust_n > 0.0:
            raise ValueError(f"motor {task.rocket.motor.motor.name!r} has no positive thrust")
        self.opts = EnvOptions(
            dt_s=float(sim.physics_dt_s), substeps=int(sim.substeps), controller_dt_s=float(sim.controller_dt_s),
            integrator=INTEGRATORS[sim.integrator], stop_at_apogee=task.episode_end == "apogee",
            estimator=int(task.estimator),
        )
        self.w = task.cost_weights.as_array()
        self.sd = task.noise_sd
        self.low, self.high = observation_bounds(task)
        n_noise = task.episode_ticks + 1 if np.any(self.sd > 0.0) else 1
        self.states = np.zeros((n, N_STATE))
        self.params = np.tile(self.p_nom, (n, 1))
        self.gusts = np.zeros((n, gust_samples(task)))
        self.events = np.full((n, N_EVENTS), -1.0)
        self.ep = np.zeros((n, N_EP))
        self.ep[:, EP_DONE] = 1.0  # nothing to step before the first reset
        self.noise = np.zeros((n, n_noise, 4))
        self.hist = np.zeros((n, task.sensor_latency_steps + 1, 4))
        self.est = np.zeros((n, N_EST_STATE))
        self.est_p = np.ascontiguousarray(task.estimator_params, dtype=np.float64)
        self.obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        self.obs64 = np.zeros((n, OBS_DIM))
        self.out = np.zeros((n, N_OUT))
        parallel = self.n >= PARALLEL_MIN_BATCH if parallel is None else parallel
        self._kernel = step_parallel if parallel else step_serial
        self._residual_kernel = step_residual_parallel if parallel else step_residual_serial
        self.base_law: ControlLaw | None = None  # residual control: see set_base_law
        self.residual_scale = 0.0
        self._bad_command_s = np.full(n, -1.0)
        self._sampler = EpisodeSampler(task)  # the batch's own task is drawn at every reset: worked out once
        self.consts = EnvConstants(
            p_nom=self.p_nom, noise_sd=self.sd, est_params=self.est_p, cost_weights=self.w,
            max_thrust_n=self.max_thrust_n, obs_low=self.low, obs_high=self.high,
        )
        self._bundle()

    def _bundle(self) -> None:
        """The kernels' bundles as plain tuples (faster to pass, see :func:`step_serial`); rebuilt by
        :meth:`_fit` when a per-row array is replaced."""
        rows = EnvRows(
            states=self.states, params=self.params, gusts=self.gusts, events=self.events, ep=self.ep,
            noise=self.noise, hist=self.hist, est=self.est, obs=self.obs64, out=self.out,
        )
        self._rows, self._opts, self._consts = tuple(rows), tuple(self.opts), tuple(self.consts)
        self._tables = tuple(self.model.tables)

    # -- rows -------------------------------------------------------------------------------------
    def reset_rows(self, rows: np.ndarray | list[int], rngs: list[np.random.Generator],
                   tasks: list[Task] | None = None) -> None:
        """Start a new episode in each of ``rows``, drawing from ``rngs[k]`` for ``rows[k]`` (and
        from ``tasks[k]``'s distributions and time limit when given: see :func:`rollout`).

        The rows of one task are drawn together (:class:`EpisodeSampler`) and written in whole
        blocks; each Generator gives the numbers a reset of its row alone would."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        if tasks is None:
            draws = [(rows, self.task, self._sampler.draw([rngs[k] for k in range(rows.shape[0])]))]
        else:
            draws = [(rows[ks], task, self._sampler_for(task).draw([rngs[k] for k in ks]))
                     for task, ks in self._task_groups(rows, rngs, tasks)]
        for _, _, d in draws:  # grow the tables first: every row past its own draws is then filled alike
            self._fit("gusts", d.gusts.shape[1])
            if d.noise is not None:
                self._fit("noise", d.noise.shape[1])
        for idx, task, d in draws:
            n_gust = d.gusts.shape[1]
            self.params[idx] = d.params
            self.gusts[idx, :n_gust] = d.gusts
            if n_gust < self.gusts.shape[1]:
                self.gusts[idx, n_gust:] = d.gusts[:, -1:]
            if d.noise is not None:
                n_noise = d.noise.shape[1]
                self.noise[idx, :n_noise] = d.noise
                if n_noise < self.noise.shape[1]:
                    self.noise[idx, n_noise:] = 0.0
            self.events[idx] = -1.0
            self.est[idx] = 0.0
            self.states[idx] = initial_states(d.params)
            ep = np.zeros((idx.shape[0], N_EP))
            ep[:, EP_LIMIT] = task.episode_ticks
            ep[:, EP_SPK:EP_SPT + 1] = d.setpoints
            ep[:, EP_BIAS] = d.gyro_bias_rad_s
            self.ep[idx] = ep
        if self.base_law is not None:
            self.base_law.state[rows] = 0.0  # a fresh controller state for each new episode
        reset_rows_kernel(rows, self._rows, self._opts, self._consts, self._tables)
        self.obs[rows] = self.obs64[rows]

    def set_base_law(self, law: ControlLaw | None, residual_scale: float = 0.0) -> None:
        """Residual control: from now on :meth:`step` flies the compiled ``law`` (one state row per
        env row, reset with each row) and adds ``residual_scale`` x the action, the action of row i
        being cmd_i / delta_max + residual_scale a_i (:func:`step_residual_serial`). None: plain
        actions again."""
        if law is not None:
            if law.state.shape[0] != self.n or law.row_params.shape[0] != self.n:
                raise ValueError(f"base law has {law.state.shape[0]} state rows for {self.n} env rows; allowed: one "
                                 "per row")
            if not (math.isfinite(residual_scale) and residual_scale >= 0.0):
                raise ValueError(f"residual_scale = {residual_scale!r}; allowed: a finite number >= 0 (a fraction of "
                                 "full travel)")
        self.base_law = law
        self.residual_scale = float(residual_scale)

    def _sampler_for(self, task: Task) -> EpisodeSampler:
        return self._sampler if task is self.task else EpisodeSampler(task)

    def _task_groups(self, rows: np.ndarray, rngs: list[np.random.Generator],
                     tasks: list[Task]) -> list[tuple[Task, list[int]]]:
        """(task, positions k in ``rows``) groups of :meth:`reset_rows`: one per task when the rows
        and the Generators are all distinct (then the order of the draws across rows cannot
        matter), else one per run of equal consecutive tasks, so a shared Generator is drawn in
        row order."""
        n = rows.shape[0]
        groups: dict[int, tuple[Task, list[int]]] = {}
        runs: list[tuple[Task, list[int]]] = []
        distinct = len({id(rngs[k]) for k in range(n)}) == n and len(set(rows.tolist())) == n
        for k in range(n):
            task = tasks[k]
            if distinct:
                groups.setdefault(id(task), (task, []))[1].append(k)
            elif runs and runs[-1][0] is task:
                runs[-1][1].append(k)
            else:
                runs.append((task, [k]))
        return list(groups.values()) if distinct else runs

    def _fit(self, name: str, length: int) -> None:
        """Grow a per-row table along axis 1 when a task's episode needs more samples."""
        arr = getattr(self, name)
        if arr.shape[1] < length:
            pad = [(0, 0), (0, length - arr.shape[1])] + [(0, 0)] * (arr.ndim - 2)
            setattr(self, name, np.pad(arr, pad, mode="edge"))
            self._bundle()

    def step(self, actions: np.ndarray) -> None:
        """Advance every row that is not done by one flight-computer period under ``actions`` (N,)
        (checked finite float64: :func:`check_actions`); fills ``obs``, ``out`` and the flags."""
        self.step_rows(actions)
        self.obs[:] = self.obs64

    def fly(self, law: ControlLaw, max_ticks: int, log: bool = True,
            parallel: bool = True) -> EpisodeLog:
        """Fly every row, just reset, to its episode's end under the compiled control ``law`` (one
        state row per env row) in one compiled call; returns the per-tick log (``log``) and the
        non-finite command record. The rows end as :meth:`step` would leave them."""
        n = self.n
        out = EpisodeLog(logs=np.zeros((n, len(LOG_ROWS), max_ticks + 1 if log else 1)),
                         bad_command_s=np.full(n, -1.0))
        if log:
            res = self.out
            out.logs[:, L_TH, 0], out.logs[:, L_Q, 0] = res[:, OUT_TH], res[:, OUT_Q]
            out.logs[:, L_SP, 0], out.logs[:, L_ACT, 0] = res[:, OUT_SP], res[:, OUT_ACT]
        clock = EpisodeClock(max_ticks=int(max_ticks), controller_dt_s=float(self.task.controller_dt_s),
                             do_log=bool(log))
        kernel = fly_episodes_parallel if parallel else fly_episodes_serial
        kernel(self._rows, tuple(law), tuple(clock), tuple(out), self._opts, self._consts, self._tables)
        self.obs[:] = self.obs64
        return out

    def step_rows(self, actions: np.ndarray) -> None:
        """:meth:`step` without refreshing the float32 ``obs`` (``obs64`` holds the result)."""
        if self.base_law is None:
            self._kernel(self._rows, actions, self._opts, self._consts, self._tables)
            return
        bad = self._bad_command_s
        self._residual_kernel(self._rows, actions, tuple(self.base_law), self.residual_scale, bad, self._opts,
                              self._consts, self._tables)
        if np.any(bad >= 0.0):
            rows = np.flatnonzero(bad >= 0.0)
            t = float(bad[rows[0]])
            bad[:] = -1.0
            raise ValueError(f"the base controller gave non-finite commands for rows {rows[:10].tolist()} at "
                             f"t={t:g} s; commands must be finite angles in rad")

    # -- views ------------------------------------------------------------------------------------
    @property
    def terminated(self) -> np.ndarray:
        return self.ep[:, EP_TERM] > 0.0

    @property
    def truncated(self) -> np.ndarray:
        return self.ep[:, EP_TRUNC] > 0.0

    @property
    def done(self) -> np.ndarray:
        return self.ep[:, EP_DONE] > 0.0

    @property
    def component_totals(self) -> np.ndarray:
        """(N, N_COST) episode sums of the cost components (COST_COMPONENTS order)."""
        return self.ep[:, EP_SUM0:EP_SUM0 + N_COST]

    @property
    def reward(self) -> np.ndarray:
        return -self.out[:, OUT_COST]


def check_actions(actions: np.ndarray, n: int) -> np.ndarray:
    """Actions as a contiguous float64 (n,) array; a clear error for a wrong shape or NaN/inf."""
    a = np.asarray(actions, dtype=np.float64)
    if a.size != n:
        raise ValueError(f"action has {a.size} value(s) (shape {a.shape}); expected {n} (one per rocket, in [-1, 1])")
    a = np.ascontiguousarray(a.reshape(n))
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.isfinite(a))
        raise ValueError(f"action holds non-finite values {a[bad[:5]].tolist()} at index {bad[:10].tolist()}; "
                         "allowed: finite numbers in [-1, 1] (values outside are clipped)")
    return a


def info_dict(batch: RocketBatch, i: int) -> dict[str, float | bool]:
    """The scalar env's ``info``: cost components, the true state (not for policies) and episode totals."""
    info: dict[str, float | bool] = dict(zip(OUT_NAMES, batch.out[i].tolist(), strict=True))
    ep = batch.ep[i]
    info["episode_cost"] = float(ep[EP_COST])
    info["failure"] = bool(ep[EP_FAILED] > 0.0)
    return info


__all__ = ["LOG_ROWS", "OBS_DIM", "OBS_MIRROR_SIGNS", "OBS_NAMES", "OUT_NAMES", "EpisodeLog", "RocketBatch",
           "check_actions", "info_dict", "setpoint_at"]
