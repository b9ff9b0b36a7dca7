"""Fixed-step simulation of N rockets at once under a flight-computer callback.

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

import numpy as np

from rocket_env.config import Rocket
from rocket_env.physics.model import RocketModel, build_model
from rocket_env.physics.params import P_GUST_PERIOD, P_NRED, P_WIND
from rocket_env.sim.controller import TrueState, TrueStateController
from rocket_env.sim.kernel import (
    PARALLEL_MIN_BATCH,
    FlightClock,
    FlightLog,
    SimRows,
    StepOptions,
    advance_parallel,
    advance_serial,
    fly_parallel,
    fly_serial,
)
from rocket_env.sim.laws import ControlLaw, raise_on_bad_commands, zero_law
from rocket_env.sim.state import (
    EVENT_NAMES,
    INTEGRATORS,
    LOG_INDEX,
    N_EVENTS,
    N_LOG,
    S_ACTIVE,
    S_Q,
    S_SPOS,
    S_TH,
    S_VX,
    S_VZ,
    S_X,
    initial_states,
)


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
        c = self.log[..., LOG_INDEX[name]]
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


def gust_sample_count(duration_s: float, period_s: float) -> int:
    """Gust values a flight of ``duration_s`` needs: one per gust period ``period_s`` from t = 0,
    with margin (S0-WIND-1/2); the length of every gust sequence drawn for the kernels."""
    return int(math.ceil(duration_s / period_s)) + 2


def draw_gusts(rng: np.random.Generator, n: int, duration_s: float, period_s: float, sd_m_s) -> np.ndarray:
    """Gust sequences (N, K): N(0, sd) redrawn every ``period_s`` (S0-WIND-1/2), from the caller's Generator."""
    k = gust_sample_count(duration_s, period_s)
    sd = np.broadcast_to(np.asarray(sd_m_s, dtype=np.float64), (n,))
    return rng.standard_normal((n, k)) * sd[:, None]


def simulate(
    rocket_or_model: Rocket | RocketModel,
    controller: TrueStateController | Callable[[TrueState], np.ndarray] | None = None,
    n: int = 1,
    rng: np.random.Generator | None = None,
    params: dict[str, np.ndarray | float] | None = None,
    gust_sd_m_s: np.ndarray | float | None = None,
    duration_s: float | None = None,
    log: bool = True,
    parallel: bool | None = None,
    fused: bool | None = None,
    gusts: np.ndarray | None = None,
) -> Flight:
    """Fly ``n`` rockets of one design at once.

    ``controller`` is called every flight-computer period with a :class:`TrueState` and returns
    the actuator commands (rad); None flies with a zero command. A built-in controller (one with
    a ``compiled_law``, :class:`~rocket_env.sim.controller.CompiledController`: the seed PID, the
    state feedback) and None are flown inside the compiled kernel, each rocket's whole flight in
    one call (``fused``: None = whenever possible, False = always the generic per-tick loop, True
    = require it); the two paths give the same flight. ``params`` replaces per-rocket
    parameters by name (``rocket_env.physics.model.PARAM_NAMES``: mass, inertia, CG, thrust scale,
    wind, misalignment, servo compensation, initial tilt ``theta0_rad`` and rate ``q0_rad_s``, ...).
    Gusts are drawn from ``rng`` (a seeded Generator; required when the gust SD is non-zero), or
    given: ``gusts`` (N, K) m/s, one value per gust period from t = 0 (the last one held), drawn by
    the caller (a Monte-Carlo sweep draws each flight's from that flight's own Generator).
    """
    model = rocket_or_model if isinstance(rocket_or_model, RocketModel) else build_model(rocket_or_model)
    if fused is not None and not isinstance(fused, bool):
        raise ValueError(f"simulate(): fused = {fused!r}; allowed: None, True, False")
    rocket = model.rocket
    sim = rocket.simulation
    dt = sim.physics_dt_s
    n_sub = sim.substeps
    duration = sim.duration_s if duration_s is None else float(duration_s)
    n_ticks = int(round(duration / sim.controller_dt_s))
    p = model.batch_params(n, **(params or {}))
    sd = rocket.environment.gust_sd_m_s if gust_sd_m_s is None else gust_sd_m_s
    if gusts is not None:
        gusts = np.ascontiguousarray(gusts, dtype=np.float64)
        if gusts.ndim != 2 or gusts.shape[0] != n or gusts.shape[1] < 1 or not np.all(np.isfinite(gusts)):
            raise ValueError(f"simulate(): gusts of shape {gusts.shape}; allowed: finite (n, K) = ({n}, K >= 1) m/s")
    elif np.any(np.asarray(sd) > 0.0):
        if rng is None:
            raise ValueError("simulate(): gusts are on (gust SD > 0), so pass rng=np.random.default_rng(seed)")
        gusts = draw_gusts(rng, n, duration, float(np.min(p[:, P_GUST_PERIOD])), sd)
    else:
        gusts = np.zeros((n, 1))
    states = initial_states(p)
    events = np.full((n, N_EVENTS), -1.0)
    winds = np.ascontiguousarray(p[:, P_WIND])
    tick_buf = np.zeros((n, N_LOG))
    step_opts = StepOptions(dt_s=float(dt), integrator=INTEGRATORS[sim.integrator],
                            stop_on_tumble=bool(sim.stop_on_tumble), stop_at_apogee=bool(sim.stop_at_apogee))
    cmds = np.zeros(n)
    # the bundles as plain tuples: numba types those faster, once per tick (see advance_serial)
    rows = tuple(SimRows(states=states, params=p, gusts=gusts, cmds=cmds, winds=winds, events=events, log=tick_buf))
    opts = tuple(step_opts)
    tables = tuple(model.tables)
    meta = {"stop_on_tumble": sim.stop_on_tumble, "stop_at_apogee": sim.stop_at_apogee, "duration_s": duration}
    law = compiled_law(controller, n, np.arange(n_ticks) * sim.controller_dt_s, fused)
    meta["fused"] = law is not None
    if law is not None:
        flown = FlightLog(log=np.zeros((n, n_ticks + 1 if log else 1, N_LOG)), active_ticks=np.zeros(n, np.int64),
                          bad_command_s=np.full(n, -1.0))
        clock = FlightClock(n_ticks=n_ticks, controller_dt_s=float(sim.controller_dt_s), substeps=int(n_sub),
                            do_log=bool(log))
        fly = fly_serial if parallel is False else fly_parallel  # one whole-flight call: threads cost nothing
        fly(rows, tuple(law), tuple(clock), tuple(flown), opts, tables)
        raise_on_bad_commands(flown.bad_command_s)
        ticks = flown.active_ticks
        if not log:
            return Flight(model=model, log=flown.log[:, :0], events=events, final_state=states, params=p,
                          n_ticks=ticks, meta=meta)
        length = int(np.max(ticks)) + 1 if n_ticks > 0 else 1
        return Flight(model=model, log=flown.log[:, :length], events=events, final_state=states, params=p,
                      n_ticks=np.minimum(ticks + 1, length), meta=meta)
    kernel = advance_parallel if (parallel if parallel is not None else n >= PARALLEL_MIN_BATCH) else advance_serial
    act = _as_act(controller, n)
    log_buf = np.zeros((n, n_ticks + 1, N_LOG))
    active_ticks = np.zeros(n, dtype=np.int64)
    for tick in range(n_ticks):
        t = tick * sim.controller_dt_s
        active = states[:, S_ACTIVE] > 0.0
        if act is not None:
            obs = TrueState(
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
            cmds[active] = out[active]  # a stopped rocket keeps its last command
        if tick == 0 and log:
            kernel(rows, 0, 0, True, opts, tables)
            log_buf[:, 0] = tick_buf
        kernel(rows, tick * n_sub, n_sub, bool(log), opts, tables)
        active_ticks += active
        if log:
            log_buf[:, tick + 1] = np.where(active[:, None], tick_buf, log_buf[:, tick])
        if not np.any(states[:, S_ACTIVE] > 0.0):
            log_buf = log_buf[:, : tick + 2]
            break
    return Flight(
        model=model, log=log_buf if log else log_buf[:, :0], events=events, final_state=states, params=p,
        n_ticks=np.minimum(active_ticks + 1, log_buf.shape[1]) if log else active_ticks, meta=meta,
    )


def compiled_law(controller: object, n: int, tick_times_s: np.ndarray, fused: bool | None = None) -> ControlLaw | None:
    """The compiled law that flies ``controller`` on ``n`` rockets at the flight-computer ticks
    ``tick_times_s`` (s), or None for the generic per-tick path.

    None (no controller) is the zero law; an object with ``compiled_law`` gives its own (or None
    when this configuration has none). ``fused`` False always answers None; True refuses a
    controller without a compiled law.
    """
    if fused is False:
        return None
    if controller is None:
        return zero_law(n)
    make = getattr(controller, "compiled_law", None)
    law = make(n, np.ascontiguousarray(tick_times_s, dtype=np.float64)) if callable(make) else None
    if law is None and fused:
        raise ValueError(f"fused = True, but {type(controller).__name__} has no compiled law; allowed: a built-in "
                         "controller (SeedPID, StateFeedbackController) or None, or fused = None / False")
    return law


def _as_act(controller, n: int):
    if controller is None:
        return None
    if hasattr(controller, "act"):
        if hasattr(controller, "reset"):
            controller.reset(n)
        return controller.act
    return controller
