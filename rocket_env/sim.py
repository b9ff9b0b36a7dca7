"""Fixed-step simulation of N rockets at once under a flight-computer callback (issue 2 §5).

The clock (S0-INT-2, S0-CTRL-8, S0-ACT-7): the flight computer runs every ``controller_dt_s``;
inside each period the compiled kernel advances every rocket by ``substeps`` physics steps of
``physics_dt_s``, each one servo step (latch on its own period, quantise, Tustin) then one RK4 (or
seed-scheme) step of the rigid body with the actuator angle and gust held. Rockets are independent
rows; the batch kernel runs them in parallel on all cores.

Nothing non-finite leaves the simulator: a rocket whose state becomes non-finite is restored to its
last finite state and stopped, with the ``nonfinite`` event.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit, prange

from rocket_env.config import Rocket
from rocket_env.physics.atmosphere import isa
from rocket_env.physics.constants import CRASH_ALTITUDE_M, MACH_LIMIT, PAD_RELEASE_ALTITUDE_M
from rocket_env.physics.dynamics import forces, motor_state, rk4_step, seed_step
from rocket_env.physics.model import (
    MODE_NONE,
    P_BURN_TIME,
    P_DMAX,
    P_GUST_PERIOD,
    P_IGN_DELAY,
    P_MODE,
    P_NRED,
    P_Q0,
    P_RAIL_ANGLE,
    P_RAIL_LEN,
    P_SCOMP,
    P_SITE_ALT,
    P_SPERIOD,
    P_SRES,
    P_THETA0,
    P_TUMBLE,
    P_WIND,
    RocketModel,
    build_model,
)
from rocket_env.physics.servo import quantise, servo_latch_due, servo_step

# --- state row of one rocket ---------------------------------------------------------------------
STATE_NAMES = (
    "x_m", "z_m", "vx_m_s", "vz_m_s", "theta_rad", "q_rad_s", "servo_x0", "servo_x1", "servo_pos_rad",
    "servo_rate_rad_s", "servo_cmd_rad", "servo_t_last_s", "on_pad", "on_rail", "active", "max_alt_m",
    "prev_axb", "prev_azb", "prev_qdot", "lifted_off",
)
(S_X, S_Z, S_VX, S_VZ, S_TH, S_Q, S_SX0, S_SX1, S_SPOS, S_SRATE, S_SCMD, S_STLAST, S_ONPAD, S_ONRAIL,
 S_ACTIVE, S_MAXALT, S_PAXB, S_PAZB, S_PQD, S_LIFTED) = range(len(STATE_NAMES))
N_STATE = len(STATE_NAMES)

EVENT_NAMES = ("liftoff", "rail_exit", "burnout", "mach_limit", "tumble", "apogee", "crash", "nonfinite")
(E_LIFTOFF, E_RAIL_EXIT, E_BURNOUT, E_MACH, E_TUMBLE, E_APOGEE, E_CRASH, E_NONFINITE) = range(len(EVENT_NAMES))
N_EVENTS = len(EVENT_NAMES)
STOPPING_EVENTS = ("crash", "nonfinite")

# --- logged channels (one row per flight-computer period) -----------------------------------------
LOG_CHANNELS = (
    "t_s", "theta_rad", "q_rad_s", "alpha_rad", "actuator_rad", "actuator_cmd_rad", "servo_rad",
    "altitude_m", "downrange_m", "vx_m_s", "vz_m_s", "airspeed_m_s", "mach", "thrust_n", "cn", "ca", "cm",
    "cp_m", "mass_kg", "iy_kg_m2", "cg_m", "wind_m_s", "dynamic_pressure_pa",
)
N_LOG = len(LOG_CHANNELS)
_L = {name: i for i, name in enumerate(LOG_CHANNELS)}

MIN_ISA_SOUND_SPEED_M_S = 295.0  # the ISA minimum, 11-20 km (295.07 m/s)

INTEGRATORS = {"rk4": 0, "seed": 1}


@njit(cache=True)
def _wind_at(t: float, p: np.ndarray, gust: np.ndarray, wind: float) -> float:
    """Mean wind + the gust held over its period at time ``t`` (m/s toward +Z, S0-WIND-1)."""
    gi = int(t / p[P_GUST_PERIOD] + 1e-9)
    return wind + gust[min(gi, gust.shape[0] - 1)]


@njit(cache=True)
def _actuator_angle(st: np.ndarray, p: np.ndarray) -> float:
    """Mount or fin angle (rad): servo position / N_red, stopped at the travel limit even when the
    servo overshoots; zero without an actuator."""
    if p[P_MODE] == MODE_NONE:
        return 0.0
    return min(max(st[S_SPOS] / p[P_NRED], -p[P_DMAX]), p[P_DMAX])


@njit(cache=True)
def _advance_rocket(st: np.ndarray, p: np.ndarray, gust: np.ndarray, cmd: float, step0: int, n_sub: int, dt: float,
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
        actuator = _actuator_angle(st, p)
        # 2. gust held over the step (S0-WIND-1)
        w_total = _wind_at(t, p, gust, wind)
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
def _log_row(st: np.ndarray, p: np.ndarray, gust: np.ndarray, cmd: float, t: float, wind: float,
             comps: np.ndarray, fins: np.ndarray, mq: np.ndarray, mt: np.ndarray, mf: np.ndarray, mi: np.ndarray,
             cdm: np.ndarray, out: np.ndarray) -> None:
    """One logged row (LOG_CHANNELS) from the state at time ``t``."""
    w_total = _wind_at(t, p, gust, wind)
    actuator = _actuator_angle(st, p)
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
            _advance_rocket(states[i], params[i], gusts[i], cmds[i], step0, n_sub, dt, integrator, winds[i], comps,
                            fins, mq, mt, mf, mi, cdm, events[i], y, prev, stop_on_tumble, stop_at_apogee)
        if do_log:
            _log_row(states[i], params[i], gusts[i], cmds[i], t_end, winds[i], comps, fins, mq, mt, mf, mi, cdm,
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
            _advance_rocket(states[i], params[i], gusts[i], cmds[i], step0, n_sub, dt, integrator, winds[i], comps,
                            fins, mq, mt, mf, mi, cdm, events[i], y, prev, stop_on_tumble, stop_at_apogee)
        if do_log:
            _log_row(states[i], params[i], gusts[i], cmds[i], t_end, winds[i], comps, fins, mq, mt, mf, mi, cdm,
                     log_out[i])


PARALLEL_MIN_BATCH = 8  # below this the thread start-up costs more than it saves


# --- Python-side driver --------------------------------------------------------------------------


@dataclass
class Observation:
    """What the flight computer sees at one tick, batched over N rockets (S0-CTRL-2).

    :func:`simulate` passes the true states. Flown through the env core
    (:func:`rocket_env.envs.rollout.rollout`), ``theta_rad`` and ``q_rad_s`` are the sensed
    attitude and gyro rate, ``setpoint_rad`` is each rocket's own setpoint program at ``t_s``
    (controllers use it instead of their own program when it is given) and ``features`` is the
    env's observation vector (N, OBS_DIM), for learned policies. The velocity fields are zero
    there: a flight computer does not know them.
    """

    t_s: float
    theta_rad: np.ndarray
    q_rad_s: np.ndarray
    altitude_m: np.ndarray
    vx_m_s: np.ndarray
    vz_m_s: np.ndarray
    actuator_rad: np.ndarray
    active: np.ndarray
    setpoint_rad: np.ndarray | None = None
    features: np.ndarray | None = None


class Controller(Protocol):
    """Anything that flies the rocket: ``reset`` before a flight, ``act`` at every flight-computer tick
    returning the actuator command (rad, mount or fin angle before the reduction), shape (N,)."""

    def reset(self, n: int) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...


@dataclass
class Flight:
    """Result of :func:`simulate`: the log (N, n_ticks, channels), events and the final state."""

    model: RocketModel
    log: np.ndarray
    events: np.ndarray
    final_state: np.ndarray
    params: np.ndarray
    n_ticks: np.ndarray  # ticks each rocket was active for (rows after that repeat the final state)
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.log.shape[0]

    def channel(self, name: str, i: int | None = None) -> np.ndarray:
        """A logged channel, (N, T) or (T,) for rocket ``i``, trimmed to its active ticks."""
        c = self.log[..., _L[name]]
        if i is None:
            return c
        return c[i, : self.n_ticks[i]]

    def event_times(self, i: int = 0) -> dict[str, float]:
        """Events of rocket ``i``: name -> time (s), only those that happened."""
        return {name: float(self.events[i, k]) for k, name in enumerate(EVENT_NAMES) if self.events[i, k] >= 0.0}

    def summary(self, i: int = 0) -> dict[str, float | str | dict[str, float]]:
        """Flight summary of rocket ``i`` in SI units: apogee and its time, max |theta| during the
        burn, max actuator angle, max speed and Mach, events and the stop reason."""
        t = self.channel("t_s", i)
        alt = self.channel("altitude_m", i)
        theta = self.channel("theta_rad", i)
        ev = self.event_times(i)
        k_apo = int(np.argmax(alt))
        burn_end = ev.get("burnout", float(t[-1]))
        in_burn = (t >= ev.get("liftoff", 0.0)) & (t <= burn_end)
        return {
            "apogee_m": float(alt[k_apo]),
            "apogee_time_s": float(t[k_apo]),
            "max_abs_theta_burn_rad": float(np.max(np.abs(theta[in_burn]))) if np.any(in_burn) else 0.0,
            "max_abs_actuator_rad": float(np.max(np.abs(self.channel("actuator_rad", i)))),
            "max_airspeed_m_s": float(np.max(self.channel("airspeed_m_s", i))),
            "max_mach": float(np.max(self.channel("mach", i))),
            "downrange_at_apogee_m": float(self.channel("downrange_m", i)[k_apo]),
            "flight_time_s": float(t[-1]),
            "events_s": ev,
            "stop_reason": self.stop_reason(i),
        }

    def stop_reason(self, i: int = 0) -> str:
        ev = self.event_times(i)
        for name in ("nonfinite", "crash"):
            if name in ev:
                return name
        if self.meta.get("stop_on_tumble") and "tumble" in ev:
            return "tumble"
        if self.meta.get("stop_at_apogee") and "apogee" in ev:
            return "apogee"
        return "duration"


def draw_gusts(rng: np.random.Generator, n: int, duration_s: float, period_s: float, sd_m_s) -> np.ndarray:
    """Gust sequences (N, K): N(0, sd) redrawn every ``period_s`` (S0-WIND-1/2), from the caller's Generator."""
    k = int(math.ceil(duration_s / period_s)) + 2
    sd = np.broadcast_to(np.asarray(sd_m_s, dtype=np.float64), (n,))
    return rng.standard_normal((n, k)) * sd[:, None]


def simulate(
    rocket_or_model: Rocket | RocketModel,
    controller: Controller | Callable[[Observation], np.ndarray] | None = None,
    n: int = 1,
    rng: np.random.Generator | None = None,
    params: dict[str, np.ndarray | float] | None = None,
    gust_sd_m_s: np.ndarray | float | None = None,
    duration_s: float | None = None,
    log: bool = True,
    parallel: bool | None = None,
) -> Flight:
    """Fly ``n`` rockets of one design at once (issue 2 §5).

    ``controller`` is called every flight-computer period with an :class:`Observation` and returns
    the actuator commands (rad); None flies with a zero command. ``params`` replaces per-rocket
    parameters by name (``rocket_env.physics.model.PARAM_NAMES``: mass, inertia, CG, thrust scale,
    wind, misalignment, servo compensation, initial tilt ``theta0_rad`` and rate ``q0_rad_s``, ...).
    Gusts are drawn from ``rng`` (a seeded Generator; required when the gust SD is non-zero).
    """
    model = rocket_or_model if isinstance(rocket_or_model, RocketModel) else build_model(rocket_or_model)
    rocket = model.rocket
    sim = rocket.simulation
    dt = sim.physics_dt_s
    n_sub = sim.substeps
    duration = sim.duration_s if duration_s is None else float(duration_s)
    n_ticks = int(round(duration / sim.controller_dt_s))
    p = model.batch_params(n, **(params or {}))
    sd = rocket.environment.gust_sd_m_s if gust_sd_m_s is None else gust_sd_m_s
    if np.any(np.asarray(sd) > 0.0):
        if rng is None:
            raise ValueError("simulate(): gusts are on (gust SD > 0), so pass rng=np.random.default_rng(seed)")
        gusts = draw_gusts(rng, n, duration, float(np.min(p[:, P_GUST_PERIOD])), sd)
    else:
        gusts = np.zeros((n, 1))
    states = initial_states(p)
    events = np.full((n, N_EVENTS), -1.0)
    winds = np.ascontiguousarray(p[:, P_WIND])
    log_buf = np.zeros((n, n_ticks + 1, N_LOG))
    tick_buf = np.zeros((n, N_LOG))
    active_ticks = np.zeros(n, dtype=np.int64)
    kernel = advance_parallel if (parallel if parallel is not None else n >= PARALLEL_MIN_BATCH) else advance_serial
    integrator = INTEGRATORS[sim.integrator]
    act = _as_act(controller, n)
    cmds = np.zeros(n)
    for tick in range(n_ticks):
        t = tick * sim.controller_dt_s
        active = states[:, S_ACTIVE] > 0.0
        if act is not None:
            obs = Observation(
                t_s=t, theta_rad=states[:, S_TH].copy(), q_rad_s=states[:, S_Q].copy(),
                altitude_m=states[:, S_X].copy(), vx_m_s=states[:, S_VX].copy(), vz_m_s=states[:, S_VZ].copy(),
                actuator_rad=states[:, S_SPOS] / p[:, P_NRED], active=active,
            )
            out = np.asarray(act(obs), dtype=np.float64).reshape(-1)
            if out.shape[0] != n:
                raise ValueError(f"controller returned {out.shape[0]} commands for {n} rockets")
            if not np.all(np.isfinite(out[active])):
                bad = np.flatnonzero(~np.isfinite(out) & active)
                raise ValueError(
                    f"controller returned non-finite commands {out[bad[:5]].tolist()} for rockets "
                    f"{bad[:10].tolist()} at t={t:g} s; commands must be finite angles in rad"
                )
            cmds = np.where(active, out, cmds)
        if tick == 0 and log:
            kernel(states, p, gusts, cmds, 0, 0, dt, integrator, winds, model.components, model.fins,
                   model.pitch_damping, model.motor_t, model.motor_f, model.motor_impulse, model.cd_mach, events,
                   tick_buf, True, sim.stop_on_tumble, sim.stop_at_apogee)
            log_buf[:, 0] = tick_buf
        kernel(states, p, gusts, cmds, tick * n_sub, n_sub, dt, integrator, winds, model.components, model.fins,
               model.pitch_damping, model.motor_t, model.motor_f, model.motor_impulse, model.cd_mach, events, tick_buf,
               log, sim.stop_on_tumble, sim.stop_at_apogee)
        active_ticks += active
        if log:
            log_buf[:, tick + 1] = np.where(active[:, None], tick_buf, log_buf[:, tick])
        if not np.any(states[:, S_ACTIVE] > 0.0):
            log_buf = log_buf[:, : tick + 2]
            break
    return Flight(
        model=model, log=log_buf if log else log_buf[:, :0], events=events, final_state=states, params=p,
        n_ticks=np.minimum(active_ticks + 1, log_buf.shape[1]) if log else active_ticks,
        meta={"stop_on_tumble": sim.stop_on_tumble, "stop_at_apogee": sim.stop_at_apogee, "duration_s": duration},
    )


def initial_states(params: np.ndarray) -> np.ndarray:
    """Rockets on the pad (or rail) at t = 0, tilted by the rail angle + theta0 (S0-INT-4, S0-RUN-1)."""
    n = params.shape[0]
    st = np.zeros((n, N_STATE))
    on_rail = params[:, P_RAIL_LEN] > 0.0
    st[:, S_TH] = params[:, P_RAIL_ANGLE] + params[:, P_THETA0]
    st[:, S_Q] = np.where(on_rail, 0.0, params[:, P_Q0])
    st[:, S_ONPAD] = 1.0
    st[:, S_ONRAIL] = on_rail
    st[:, S_ACTIVE] = 1.0
    return st


def _as_act(controller, n: int):
    if controller is None:
        return None
    if hasattr(controller, "act"):
        if hasattr(controller, "reset"):
            controller.reset(n)
        return controller.act
    return controller
