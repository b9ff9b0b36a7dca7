"""Software in the loop: an external flight program flies the simulated rocket (S0-SITL-1).

:func:`run_sitl` flies one rocket with :class:`SitlController`, which samples the sensors at each
flight-computer tick, exchanges them with the program through the line protocol
(:mod:`rocket_env.sitl.protocol`) or a Python flight module (:mod:`rocket_env.sitl.python_flight`)
and returns the program's servo command as the actuator command. The protocol's table, sensor
values, modes and errors are documented in :mod:`rocket_env.sitl.protocol`.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rocket_env.config import Rocket, with_changes
from rocket_env.flight_computer.sensors import SensorSpec, sense
from rocket_env.physics.constants import PAD_RELEASE_ALTITUDE_M
from rocket_env.physics.model import RocketModel, build_model
from rocket_env.physics.params import (
    MODE_NONE,
    P_GUST_PERIOD,
    P_MODE,
    P_NRED,
    P_RAIL_LEN,
    P_WIND,
)
from rocket_env.sim import Flight, TrueState
from rocket_env.sim.state import N_STATE, S_ONPAD, S_ONRAIL, S_Q, S_SPOS, S_TH, S_VX, S_VZ, S_X
from rocket_env.sitl.errors import MAX_LINE_BYTES, MAX_LOG_BYTES, MAX_PLOT_POINTS
from rocket_env.sitl.protocol import (
    MODES,
    FlightLink,
    LineProgram,
    SensorSample,
    SitlError,
    SitlRecord,
)
from rocket_env.sitl.transports import LineTransport, ProcessTransport

SITL_SENSOR_FIELDS = ("attitude_noise_sd_rad", "gyro_noise_sd_rad_s", "accel_noise_sd_g", "baro_noise_sd_m")
"""The :class:`SensorSpec` fields the SITL flies: white noise on the ``R2`` attitude, the gyro, the
accelerometer and the altitude, drawn at every tick (S0-SITL-1)."""


def sitl_sensor_spec(noise: SensorSpec | None) -> SensorSpec:
    """The SITL's sensors as a :class:`SensorSpec` (None: no noise), checked to be what the SITL flies.

    The SITL samples its sensors with :func:`~rocket_env.flight_computer.sensors.sense` at every
    tick, without bias and at the env core's full scales, so only :data:`SITL_SENSOR_FIELDS` may
    differ from ``SensorSpec()``; any other field raises a one-line error naming it."""
    if noise is None:
        return SensorSpec()
    if not isinstance(noise, SensorSpec):
        raise ValueError(f"SITL: noise = {noise!r}; allowed: a rocket_env.flight_computer.sensors.SensorSpec or None")
    plain = SensorSpec()
    for f in dataclasses.fields(noise):
        v, allowed = getattr(noise, f.name), getattr(plain, f.name)
        if f.name not in SITL_SENSOR_FIELDS and v != allowed:
            raise ValueError(f"SITL: noise.{f.name} = {v!r}; allowed: {allowed!r} (the SITL draws white noise at "
                             f"every tick, at the env core's full scales, for {', '.join(SITL_SENSOR_FIELDS)} only)")
    return noise


class _ParachuteStop(Exception):
    def __init__(self, tick: int):
        self.tick = tick


class SitlController:
    """Controller (protocol of :func:`rocket_env.sim.simulate`, N = 1) whose commands come from a
    flight program (S0-SITL-1): at each flight-computer tick it samples the sensors from the true
    state and exchanges them for the program's servo command, which it converts to the mount or
    fin angle the simulator takes (servo angle / N_red, S0-CTRL-6, S0-ACT-9).

    ``p`` is the rocket's parameter row and ``gusts`` the gust sequence the simulation flies
    (:func:`run_sitl` reproduces it from a copy of the Generator), so the accelerometer sees the
    same wind as the physics.
    """

    def __init__(self, link: FlightLink, model: RocketModel, p: np.ndarray, gusts: np.ndarray,
                 noise: SensorSpec | None = None, noise_rng: np.random.Generator | None = None,
                 mode: str = "lockstep"):
        if mode not in MODES:
            raise ValueError(f"SITL: mode = {mode!r}; allowed: {', '.join(MODES)}")
        self.noise = sitl_sensor_spec(noise)
        if self.noise.has_noise and noise_rng is None:
            raise ValueError("SITL: sensor noise is on, so pass noise_rng=np.random.default_rng(seed)")
        if mode == "realtime" and not isinstance(link, LineProgram):
            raise ValueError("SITL: realtime mode needs a line-protocol program (a Python flight module runs in "
                             "simulated time only)")
        self.link, self.model, self.mode = link, model, mode
        self.p = np.ascontiguousarray(p, dtype=np.float64)
        self.gust = np.ascontiguousarray(gusts, dtype=np.float64)
        self.noise_rng = noise_rng
        self.sd = self.noise.sense_noise_sd
        self.nred = float(self.p[P_NRED])
        self.period_s = model.rocket.simulation.controller_dt_s
        self.reset(1)

    def reset(self, n: int) -> None:
        if n != 1:
            raise ValueError(f"SITL flies one rocket at a time (n = {n})")
        self.tick = 0
        self.on_pad = True
        self.on_rail = self.p[P_RAIL_LEN] > 0.0
        self.rows: list[tuple[float, ...]] = []  # t, sensed theta, q, acc x, acc z, alt, wind, servo cmd, chute
        self.commands: list[float] = []  # actuator command (rad, before the reduction) per tick
        self.latest: SensorSample | None = None
        self.t0_wall: float | None = None
        self.max_lag_s = 0.0

    def sample(self, obs: TrueState) -> tuple[SensorSample, float]:
        """The sensor sample at this tick (and the wind it saw), from the true state (S0-SITL-1)."""
        from rocket_env.sim.kernel import wind_at

        x = float(obs.altitude_m[0])
        th = float(obs.theta_rad[0])
        # the pad and rail flags, as the kernel clears them (S0-RUN-1): on the rail the rocket moves
        # along its fixed axis, so its distance from the pad is x / cos(theta)
        if self.on_rail and x / max(math.cos(th), 1e-12) >= self.p[P_RAIL_LEN]:
            self.on_rail = False
            self.on_pad = False
        if self.on_pad and x > PAD_RELEASE_ALTITUDE_M:
            self.on_pad = False
        st = np.zeros(N_STATE)
        st[S_X], st[S_VX], st[S_VZ], st[S_TH], st[S_Q] = x, obs.vx_m_s[0], obs.vz_m_s[0], th, obs.q_rad_s[0]
        st[S_SPOS] = float(obs.actuator_rad[0]) * self.nred if self.p[P_MODE] != MODE_NONE else 0.0
        st[S_ONPAD], st[S_ONRAIL] = float(self.on_pad), float(self.on_rail)
        if self.noise.has_noise:
            assert self.noise_rng is not None  # __init__ requires a Generator when the noise is on
            nz = self.noise_rng.standard_normal(5)
        else:
            nz = np.zeros(5)
        h = np.empty(4)
        sense(st, self.p, self.gust, float(obs.t_s), nz[:4], self.sd, 0.0, self.model.tables, h)
        alt = x + self.noise.baro_noise_sd_m * nz[4]
        wind = float(wind_at(float(obs.t_s), self.p, self.gust, float(self.p[P_WIND])))
        return SensorSample(float(obs.t_s), float(h[0]), float(h[1]), float(h[2]), float(h[3]), alt), wind

    def act(self, obs: TrueState) -> np.ndarray:
        """Sample, exchange with the program, return the actuator command (rad, before the reduction)."""
        tick = self.tick
        t = float(obs.t_s)
        if self.mode == "realtime":
            now = time.monotonic()
            if self.t0_wall is None:
                self.t0_wall = now - t
            deadline = self.t0_wall + t
            self.max_lag_s = max(self.max_lag_s, now - deadline)
            assert isinstance(self.link, LineProgram)  # __init__ allows realtime for line programs only
            servo_rad, chute = self.link.serve_until(deadline, tick, t, self.latest)
            sample, wind = self.sample(obs)
            self.latest = sample
        else:
            sample, wind = self.sample(obs)
            servo_rad, chute = self.link.exchange(tick, sample)
        self.rows.append((t, sample.theta_rad, sample.q_rad_s, sample.acc_x_g, sample.acc_z_g, sample.altitude_m,
                          wind, servo_rad, float(chute)))
        self.tick += 1
        if chute:
            raise _ParachuteStop(tick)
        cmd = servo_rad / self.nred  # servo angle -> mount / fin angle (S0-ACT-9)
        self.commands.append(cmd)
        return np.array([cmd])


class _Replay:
    """The commands a SITL flight received, flown again to rebuild the flight up to a stop."""

    def __init__(self, commands: Sequence[float]):
        self.commands = list(commands)
        self.k = 0

    def reset(self, n: int) -> None:
        self.k = 0

    def act(self, obs: TrueState) -> np.ndarray:
        c = self.commands[self.k]
        self.k += 1
        return np.array([c])


# --- results and the runner ---------------------------------------------------------------------

SENSOR_COLUMNS = ("t_s", "theta_rad", "q_rad_s", "acc_x_g", "acc_z_g", "altitude_m", "wind_m_s", "servo_cmd_rad",
                  "parachute")


@dataclass
class SitlResult:
    """A SITL flight: the simulator's :class:`~rocket_env.sim.Flight`, what the program was sent and
    answered at each tick (``ticks``: SENSOR_COLUMNS, SI), its plotted variables and log lines."""

    flight: Flight | None
    rocket: Rocket
    program: str
    mode: str
    period_s: float
    stop_reason: str
    ticks: dict[str, np.ndarray]
    plots: dict[str, tuple[np.ndarray, np.ndarray]]
    log: list[str]
    exit_code: int | None = None
    stderr_tail: str = ""
    max_lag_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The flight summary (:meth:`Flight.summary`) with the SITL stop reason."""
        if self.flight is None:
            return {"stop_reason": self.stop_reason}
        s = self.flight.summary(0)
        s["stop_reason"] = self.stop_reason
        return s


def _as_link(program: Any, timeout_s: float, startup_timeout_s: float, max_line_bytes: int) -> FlightLink:
    import types

    if isinstance(program, LineProgram):
        return program
    if isinstance(program, types.ModuleType) or hasattr(program, "setup") or hasattr(program, "loop"):
        from rocket_env.sitl.python_flight import PythonFlight

        return PythonFlight(program)  # checks setup(api) / loop(api)
    if hasattr(program, "open") and hasattr(program, "exchange"):
        return program
    if hasattr(program, "send") and hasattr(program, "recv"):
        return LineProgram(program, timeout_s, startup_timeout_s)
    if isinstance(program, str | os.PathLike):
        program = [program]
    if isinstance(program, Sequence):
        return LineProgram(ProcessTransport(program, max_line_bytes=max_line_bytes), timeout_s, startup_timeout_s)
    raise TypeError(f"SITL: cannot fly {program!r}: give a command line (list of str), a LineTransport, "
                    "or a flight module with setup()/loop()")


def _with_period(rocket: Rocket, period_s: float | None) -> Rocket:
    """The rocket flown at the program's own loop period (lock-step), checked against the physics step."""
    sim = rocket.simulation
    if period_s is None or abs(period_s - sim.controller_dt_s) <= 1e-12:
        return rocket
    ratio = period_s / sim.physics_dt_s
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise SitlError(f"SITL: the program's loop period {period_s * 1e6:g} us is not a whole multiple of the "
                        f"physics step {sim.physics_dt_s * 1e6:g} us", "handshake")
    return with_changes(rocket, simulation={"controller_dt_s": period_s})


def run_sitl(
    rocket: Rocket | RocketModel,
    program: Sequence[str] | LineTransport | FlightLink | Any,
    *,
    rng: np.random.Generator | None = None,
    noise: SensorSpec | None = None,
    noise_rng: np.random.Generator | None = None,
    mode: str = "lockstep",
    timeout_s: float = 5.0,
    startup_timeout_s: float = 10.0,
    duration_s: float | None = None,
    params: dict[str, Any] | None = None,
    max_line_bytes: int = MAX_LINE_BYTES,
    max_log_bytes: int = MAX_LOG_BYTES,
    max_plot_points: int = MAX_PLOT_POINTS,
) -> SitlResult:
    """Fly ``rocket`` with a flight program in the loop (S0-SITL-1); see the module docstring.

    ``program``: a command line (``["./flight_sitl"]``), a :class:`LineTransport` (e.g.
    :class:`SerialTransport`), or a Python flight module / object with ``setup(api)`` and
    ``loop(api)`` (:mod:`rocket_env.sitl.python_flight`). ``rng`` seeds the gusts exactly as
    :func:`~rocket_env.sim.simulate` (the same Generator state flies the same flight with the
    Python PID); ``noise`` (a :class:`SensorSpec`, checked by :func:`sitl_sensor_spec`) and
    ``noise_rng`` add sensor noise. ``timeout_s`` bounds every wait on the program, for a line
    and for it to take a reply; ``max_line_bytes`` (one line from a command-line program),
    ``max_log_bytes`` (its log text) and ``max_plot_points`` bound what it may send. Raises
    :class:`SitlError` (with ``err.flight`` kept up to the failure) when the program misbehaves;
    a command-line program is then ended at once, with every process it started.
    """
    from rocket_env.sim import draw_gusts, simulate

    if mode not in MODES:
        raise ValueError(f"SITL: mode = {mode!r}; allowed: {', '.join(MODES)}")
    noise = sitl_sensor_spec(noise)  # before the program starts
    for name, v in (("max_line_bytes", max_line_bytes), ("max_log_bytes", max_log_bytes),
                    ("max_plot_points", max_plot_points)):
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise ValueError(f"SITL: {name} = {v!r}; allowed: a whole number > 0")
    base = rocket.rocket if isinstance(rocket, RocketModel) else rocket
    if base.actuator.kind == "none":
        raise ValueError(f"SITL: rocket {base.name!r} has no actuator (actuator.kind = 'none') to fly")
    link = _as_link(program, timeout_s, startup_timeout_s, max_line_bytes)
    record = SitlRecord(max_log_bytes=max_log_bytes, max_plot_points=max_plot_points)
    ctl: SitlController | None = None
    flight: Flight | None = None
    flown: Rocket = base
    period = base.simulation.controller_dt_s
    try:
        try:
            declared = link.open(record)
            if mode == "lockstep":
                flown = _with_period(base, declared)
            model = rocket if isinstance(rocket, RocketModel) and flown is base else build_model(flown)
            period = flown.simulation.controller_dt_s
            duration = flown.simulation.duration_s if duration_s is None else float(duration_s)
            p = model.batch_params(1, **(params or {}))
            sd = flown.environment.gust_sd_m_s
            replay_rng = copy.deepcopy(rng)
            gusts = np.zeros(1)
            if sd > 0.0:
                if rng is None:
                    raise ValueError("SITL: gusts are on (gust SD > 0), so pass rng=np.random.default_rng(seed)")
                # the gusts simulate() will draw, drawn from a copy of the same Generator state
                gusts = draw_gusts(copy.deepcopy(rng), 1, duration, float(p[0, P_GUST_PERIOD]), sd)[0]
            ctl = SitlController(link, model, p[0], gusts, noise, noise_rng, mode)
            stop = "duration"
            try:
                flight = simulate(model, ctl, n=1, rng=rng, params=params, duration_s=duration)
                stop = flight.stop_reason(0)
            except _ParachuteStop as chute:
                flight = _replay(model, ctl, chute.tick, replay_rng, params)
                stop = "parachute"
        except SitlError as err:
            err.flight = None
            if ctl is not None and ctl.commands:
                err.flight = _replay(model, ctl, len(ctl.commands), replay_rng, params)
            err.result = _result(err.flight, flown, link, mode, period, "error: " + err.kind, ctl, record)
            raise
    finally:
        failing = sys.exc_info()[1] is not None  # a failed flight stops the program at once
        exit_code = link.close(grace_s=0.0) if failing and isinstance(link, LineProgram) else link.close()
        if err_result := getattr(sys.exc_info()[1], "result", None):
            _finish(err_result, link, exit_code)
    return _finish(_result(flight, flown, link, mode, period, stop, ctl, record), link, exit_code)


def _finish(res: SitlResult, link: FlightLink, exit_code: int | None) -> SitlResult:
    res.exit_code = exit_code
    if isinstance(link, LineProgram) and isinstance(link.transport, ProcessTransport):
        res.stderr_tail = link.transport.stderr_tail
    return res


def _replay(model: RocketModel, ctl: SitlController, ticks: int, rng: np.random.Generator | None,
            params: dict[str, Any] | None) -> Flight | None:
    """The flight up to tick ``ticks`` (the state at t = ticks x period), flown again with the
    commands the program sent; bit-identical to the interrupted run."""
    from rocket_env.sim import simulate

    if ticks <= 0:
        return None
    return simulate(model, _Replay(ctl.commands[:ticks]), n=1, rng=rng, params=params,
                    duration_s=ticks * model.rocket.simulation.controller_dt_s)


def _result(flight: Flight | None, rocket: Rocket, link: FlightLink, mode: str, period: float, stop: str,
            ctl: SitlController | None, record: SitlRecord) -> SitlResult:
    rows = np.array(ctl.rows, dtype=np.float64).reshape(-1, len(SENSOR_COLUMNS)) if ctl is not None else \
        np.zeros((0, len(SENSOR_COLUMNS)))
    ticks = {name: rows[:, j].copy() for j, name in enumerate(SENSOR_COLUMNS)}
    plots = {k: (np.array(ts), np.array(vs)) for k, (ts, vs) in record.plots.items()}
    return SitlResult(flight=flight, rocket=rocket, program=link.description, mode=mode, period_s=period,
                      stop_reason=stop, ticks=ticks, plots=plots, log=list(record.log),
                      max_lag_s=ctl.max_lag_s if ctl is not None else 0.0)

__all__ = ["SENSOR_COLUMNS", "SITL_SENSOR_FIELDS", "SitlController", "SitlResult", "run_sitl", "sitl_sensor_spec"]
