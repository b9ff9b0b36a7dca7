"""The batched env core: N rockets, one flight-computer period per step, in one compiled call.

A step of row i: clip the action to [-1, 1], command the actuator a x delta_max (mount or fin
angle, before the reduction), advance the rocket by the period's physics substeps with the servo
latch exactly as :func:`rocket_env.sim.simulate` flies it, then take the flight computer's sensor
sample, build the observation, the shared cost (:mod:`rocket_env.envs.cost`) and the end flags. The
scalar env is this core with N = 1; the vector env and the SB3 adapter use it with N rows, so all
three are the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from rocket_env.envs.cost import N_COST, failure_cost, stage_cost
from rocket_env.envs.task import Task, draw_episode, gust_samples
from rocket_env.flight_computer.estimators import N_EST_STATE, estimator_init, estimator_rate, estimator_step
from rocket_env.flight_computer.sensors import ACCEL_FULL_SCALE_G, GYRO_FULL_SCALE_RAD_S, sense
from rocket_env.physics.dynamics import motor_state
from rocket_env.physics.params import P_DMAX, P_IGN_DELAY, P_RAIL_ANGLE, P_WIND
from rocket_env.sim.kernel import PARALLEL_MIN_BATCH, actuator_angle, advance_rocket, wind_at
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

# --- scalar settings passed to the kernel -----------------------------------------------------------
(CF_DT, CF_NSUB, CF_CDT, CF_INTEG, CF_APOGEE, CF_EST) = range(6)
N_CF = 6


@njit(cache=True)
def setpoint_at(kind: float, value: float, t0: float, t: float) -> tuple[float, float]:
    """(theta_sp rad, d theta_sp/dt rad/s) of a zero / step / ramp program (S0-CTRL-1)."""
    if t < t0 or kind == 0.0:
        return 0.0, 0.0
    if kind == 1.0:
        return value, 0.0
    return value * (t - t0), value


@njit(cache=True)
def _observe(st, p, p_nom, gust, ep, noise, sd, hist, est, est_p, tick, first, cf, comps, fins, mq, mt, mf, mi, cdm,
             max_thrust, lo, hi, obs, h):
    """Sensor sample of tick ``tick``, latency ring, the attitude estimator (when one is set: it
    sees only the delayed gyro and accelerometer samples), error integral and the observation row."""
    t = tick * cf[CF_NSUB] * cf[CF_DT]
    k = min(tick, noise.shape[0] - 1)
    sense(st, p, gust, t, noise[k], sd, ep[EP_BIAS], comps, fins, mq, mt, mf, mi, cdm, h)
    n_ring = hist.shape[0]
    if first:
        for j in range(n_ring):
            for c in range(4):
                hist[j, c] = h[c]
    else:
        for c in range(4):
            hist[tick % n_ring, c] = h[c]
    m = hist[(tick + 1) % n_ring]  # the sample of tick - latency (the reset sample before that)
    kind = int(cf[CF_EST])
    if kind == 0:  # the true attitude (+ noise) and the raw gyro
        theta_fc, rate_fc = m[0], m[1]
    else:
        if first:  # on the pad: the rail angle the flight computer is told, levelled by the accelerometer
            estimator_init(kind, est, est_p, p_nom[P_RAIL_ANGLE], m[1], m[2], m[3])
            theta_fc = est[0]
        else:
            theta_fc = estimator_step(kind, est, est_p, m[1], m[2], m[3], cf[CF_CDT])
        rate_fc = estimator_rate(kind, est, m[1])
    sp, sp_rate = setpoint_at(ep[EP_SPK], ep[EP_SPV], ep[EP_SPT], t)
    e = sp - theta_fc
    if first:
        ep[EP_INT] = 0.0
    else:
        ep[EP_INT] = min(max(ep[EP_INT] + 0.5 * (ep[EP_EPREV] + e) * cf[CF_CDT], -ERROR_INTEGRAL_LIMIT),
                         ERROR_INTEGRAL_LIMIT)
    ep[EP_EPREV] = e
    thrust_nom, _ = motor_state(t, p_nom, mt, mf, mi)
    obs[O_ERR] = e
    obs[O_GYRO] = rate_fc
    obs[O_SP] = sp
    obs[O_SPRATE] = sp_rate
    obs[O_INT] = ep[EP_INT]
    obs[O_LAST] = ep[EP_LAST]
    obs[O_TIME] = t - p_nom[P_IGN_DELAY]
    obs[O_THRUST] = thrust_nom / max_thrust
    obs[O_AX] = m[2]
    obs[O_AZ] = m[3]
    for j in range(obs.shape[0]):
        obs[j] = min(max(obs[j], lo[j]), hi[j])


@njit(cache=True)
def _step_row(st, p, p_nom, gust, ev, ep, noise, sd, hist, est, est_p, a, obs, out, cf, w, comps, fins, mq, mt, mf, mi,
              cdm, max_thrust, lo, hi, y, prev, h):
    """One flight-computer period of one rocket (see the module docstring)."""
    if ep[EP_DONE] > 0.0:
        return
    a = min(max(a, -1.0), 1.0)
    a_prev = ep[EP_LAST]
    tick = int(ep[EP_TICK])
    n_sub = int(cf[CF_NSUB])
    if st[S_ACTIVE] > 0.0:
        advance_rocket(st, p, gust, a * p[P_DMAX], tick * n_sub, n_sub, cf[CF_DT], int(cf[CF_INTEG]), p[P_WIND],
                        comps, fins, mq, mt, mf, mi, cdm, ev, y, prev, True, cf[CF_APOGEE] > 0.0)
    tick += 1
    ep[EP_TICK] = tick
    ep[EP_LAST] = a
    t = tick * n_sub * cf[CF_DT]
    sp, _ = setpoint_at(ep[EP_SPK], ep[EP_SPV], ep[EP_SPT], t)
    total = stage_cost(sp - st[S_TH], st[S_Q], a, a_prev, cf[CF_CDT], w, out)
    failed = ev[E_TUMBLE] >= 0.0 or ev[E_CRASH] >= 0.0 or ev[E_NONFINITE] >= 0.0
    limit = ep[EP_LIMIT]
    out[N_COST - 1] = 0.0
    if failed:
        out[N_COST - 1] = failure_cost((limit - tick) * cf[CF_CDT], limit * cf[CF_CDT], w)
        total += out[N_COST - 1]
    out[OUT_COST] = total
    ep[EP_COST] += total
    for j in range(N_COST):
        ep[EP_SUM0 + j] += out[j]
    terminated = failed or (cf[CF_APOGEE] > 0.0 and ev[E_APOGEE] >= 0.0)
    truncated = (not terminated) and tick >= limit
    ep[EP_FAILED] = 1.0 if failed else 0.0
    ep[EP_TERM] = 1.0 if terminated else 0.0
    ep[EP_TRUNC] = 1.0 if truncated else 0.0
    if terminated or truncated:
        ep[EP_DONE] = 1.0
    _observe(st, p, p_nom, gust, ep, noise, sd, hist, est, est_p, tick, False, cf, comps, fins, mq, mt, mf, mi, cdm,
             max_thrust, lo, hi, obs, h)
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


@njit(cache=True)
def step_serial(states, params, p_nom, gusts, events, ep, noise, sd, hist, est, est_p, actions, obs, out, cf, w, comps,
                fins, mq, mt, mf, mi, cdm, max_thrust, lo, hi):
    """Step every row on one thread."""
    y = np.empty(6)
    prev = np.empty(3)
    h = np.empty(4)
    for i in range(states.shape[0]):
        _step_row(states[i], params[i], p_nom, gusts[i], events[i], ep[i], noise[i], sd, hist[i], est[i], est_p,
                  actions[i], obs[i], out[i], cf, w, comps, fins, mq, mt, mf, mi, cdm, max_thrust, lo, hi, y, prev, h)


@njit(cache=True, parallel=True)
def step_parallel(states, params, p_nom, gusts, events, ep, noise, sd, hist, est, est_p, actions, obs, out, cf, w,
                  comps, fins, mq, mt, mf, mi, cdm, max_thrust, lo, hi):
    """As :func:`step_serial`, rows shared over all cores."""
    for i in prange(states.shape[0]):
        y = np.empty(6)
        prev = np.empty(3)
        h = np.empty(4)
        _step_row(states[i], params[i], p_nom, gusts[i], events[i], ep[i], noise[i], sd, hist[i], est[i], est_p,
                  actions[i], obs[i], out[i], cf, w, comps, fins, mq, mt, mf, mi, cdm, max_thrust, lo, hi, y, prev, h)


@njit(cache=True)
def reset_rows_kernel(rows, states, params, p_nom, gusts, ep, noise, sd, hist, est, est_p, obs, out, cf, comps, fins,
                      mq, mt, mf, mi, cdm, max_thrust, lo, hi):
    """Initial sensor sample and observation of the rows just reset."""
    h = np.empty(4)
    for i in rows:
        _observe(states[i], params[i], p_nom, gusts[i], ep[i], noise[i], sd, hist[i], est[i], est_p, 0, True, cf, comps,
                 fins, mq, mt, mf, mi, cdm, max_thrust, lo, hi, obs[i], h)
        sp, _ = setpoint_at(ep[i, EP_SPK], ep[i, EP_SPV], ep[i, EP_SPT], 0.0)
        for j in range(N_COST + 1):
            out[i, j] = 0.0
        _true_state(states[i], params[i], gusts[i], 0.0, sp, out[i])


def observation_bounds(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """Finite (low, high) bounds of the observation (float64; the spaces use float32)."""
    two_pi = 2.0 * math.pi
    gyro = GYRO_FULL_SCALE_RAD_S
    acc = ACCEL_FULL_SCALE_G
    ign = task.rocket.motor.ignition_delay_s
    t_hi = task.episode_time_s + 1.0
    lo = np.array([-two_pi, -gyro, -two_pi, -two_pi, -ERROR_INTEGRAL_LIMIT, -1.0, -ign, 0.0, -acc, -acc])
    hi = np.array([two_pi, gyro, two_pi, two_pi, ERROR_INTEGRAL_LIMIT, 1.0, t_hi - ign, 1.0, acc, acc])
    # stored as float32 in the spaces: keep the float64 clip inside the float32 box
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
        self.cf = np.zeros(N_CF)
        self.cf[CF_DT] = sim.physics_dt_s
        self.cf[CF_NSUB] = sim.substeps
        self.cf[CF_CDT] = sim.controller_dt_s
        self.cf[CF_INTEG] = INTEGRATORS[sim.integrator]
        self.cf[CF_APOGEE] = 1.0 if task.episode_end == "apogee" else 0.0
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
        self.cf[CF_EST] = task.estimator
        self.est = np.zeros((n, N_EST_STATE))
        self.est_p = np.ascontiguousarray(task.estimator_params, dtype=np.float64)
        self.obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        self.obs64 = np.zeros((n, OBS_DIM))
        self.out = np.zeros((n, N_OUT))
        parallel = self.n >= PARALLEL_MIN_BATCH if parallel is None else parallel
        self._kernel = step_parallel if parallel else step_serial
        m = model
        self._tables = (m.components, m.fins, m.pitch_damping, m.motor_t, m.motor_f, m.motor_impulse, m.cd_mach)

    # -- rows -------------------------------------------------------------------------------------
    def reset_rows(self, rows: np.ndarray | list[int], rngs: list[np.random.Generator],
                   tasks: list[Task] | None = None) -> None:
        """Start a new episode in each of ``rows``, drawing from ``rngs[k]`` for ``rows[k]`` (and
        from ``tasks[k]``'s distributions and time limit when given: see :func:`rollout`)."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        for k, i in enumerate(rows):
            task = self.task if tasks is None else tasks[k]
            d = draw_episode(rngs[k], task)
            self.params[i] = d.params
            self._fit("gusts", d.gusts.shape[0])
            self.gusts[i, : d.gusts.shape[0]] = d.gusts
            self.gusts[i, d.gusts.shape[0]:] = d.gusts[-1]
            if d.noise is not None:
                self._fit("noise", d.noise.shape[0])
                self.noise[i, : d.noise.shape[0]] = d.noise
                self.noise[i, d.noise.shape[0]:] = 0.0
            self.events[i] = -1.0
            self.est[i] = 0.0
            self.states[i] = initial_states(d.params[None, :])[0]
            ep = self.ep[i]
            ep[:] = 0.0
            ep[EP_LIMIT] = task.episode_ticks
            ep[EP_SPK], ep[EP_SPV], ep[EP_SPT] = d.setpoint
            ep[EP_BIAS] = d.gyro_bias_rad_s
        reset_rows_kernel(rows, self.states, self.params, self.p_nom, self.gusts, self.ep, self.noise, self.sd,
                          self.hist, self.est, self.est_p, self.obs64, self.out, self.cf, *self._tables,
                          self.max_thrust_n, self.low, self.high)
        self.obs[rows] = self.obs64[rows]

    def _fit(self, name: str, length: int) -> None:
        """Grow a per-row table along axis 1 when a task's episode needs more samples."""
        arr = getattr(self, name)
        if arr.shape[1] < length:
            pad = [(0, 0), (0, length - arr.shape[1])] + [(0, 0)] * (arr.ndim - 2)
            setattr(self, name, np.pad(arr, pad, mode="edge"))

    def step(self, actions: np.ndarray) -> None:
        """Advance every row that is not done by one flight-computer period under ``actions`` (N,)
        (checked finite float64: :func:`check_actions`); fills ``obs``, ``out`` and the flags."""
        self.step_rows(actions)
        self.obs[:] = self.obs64

    def step_rows(self, actions: np.ndarray) -> None:
        """:meth:`step` without refreshing the float32 ``obs`` (``obs64`` holds the result)."""
        self._kernel(self.states, self.params, self.p_nom, self.gusts, self.events, self.ep, self.noise, self.sd,
                     self.hist, self.est, self.est_p, actions, self.obs64, self.out, self.cf, self.w, *self._tables,
                     self.max_thrust_n, self.low, self.high)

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


__all__ = ["OBS_DIM", "OBS_NAMES", "OUT_NAMES", "RocketBatch", "check_actions", "info_dict", "setpoint_at"]
