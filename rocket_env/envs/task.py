"""What an episode is: the rocket, the setpoint program, the randomised conditions, the sensors,
the end of the episode and the cost weights. One validated :class:`Task` drives the
scalar env, the native vector env and the SB3 adapter alike, and :class:`EpisodeSampler` is the one
place where an episode's random draws are made, so that every env flavour draws the same numbers
in the same order from the same Generator.
"""

from __future__ import annotations

import difflib
import functools
import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from rocket_env.config import (
    AERO_MODELS,
    Rocket,
    Setpoint,
    load_rocket,
    merge_overrides,
    parse_setpoint,
    rocket_digest,
    with_changes,
)
from rocket_env.envs.cost import CostWeights
from rocket_env.flight_computer.sensors import SensorSpec
from rocket_env.jsonio import digest
from rocket_env.physics.model import RocketModel, build_model
from rocket_env.physics.params import (
    P_CG0,
    P_CG1,
    P_GUST_PERIOD,
    P_I0,
    P_I1,
    P_M0,
    P_M1,
    P_MISALIGN,
    P_Q0,
    P_RHO_SCALE,
    P_SCOMP,
    P_THETA0,
    P_THRUST_SCALE,
    P_WIND,
)
from rocket_env.sim.simulate import gust_sample_count
from rocket_env.validate import (
    PLAUSIBLE,
    check_cg,
    check_inertia,
    error,
    in_range,
    integer,
    nonnegative,
    number_or_range,
    one_of,
)

TASKS = ("hold", "track")
EPISODE_ENDS = ("burnout", "apogee")
SETPOINT_KINDS = ("zero", "step", "ramp")
SP_CODE = {"zero": 0.0, "step": 1.0, "ramp": 2.0}

# Domain-randomisation knobs, drawn uniformly from (low, high) at every reset, in this order.
RANDOMIZABLE = (
    "mass_scale",  # x liftoff and burnout mass
    "inertia_scale",  # x liftoff and burnout pitch inertia
    "cg_offset_m",  # + liftoff and burnout CG (m, aft positive)
    "thrust_scale",  # x the rocket file's thrust scale
    "misalignment_rad",  # replaces the motor misalignment (rad)
    "servo_compensation_scale",  # x servo compensation (servo speed, S0-ACT-5)
    "air_density_scale",  # x ISA density
    "theta0_rad",  # initial tilt on the pad (rad)
    "q0_rad_s",  # initial pitch rate (rad/s; ignored on a rail)
)

# A robustness preset (the Monte-Carlo spread a builder should expect of a real flight).
ROBUST_RANDOMIZATION: dict[str, tuple[float, float]] = {
    "mass_scale": (0.95, 1.05),
    "inertia_scale": (0.9, 1.1),
    "cg_offset_m": (-0.01, 0.01),
    "thrust_scale": (0.95, 1.05),
    "misalignment_rad": (math.radians(-2.0), math.radians(2.0)),
    "servo_compensation_scale": (0.8, 1.2),
    "theta0_rad": (math.radians(-2.0), math.radians(2.0)),
    "q0_rad_s": (-0.05, 0.05),
}



@dataclass(frozen=True)
class Task:
    """A validated episode definition (SI units, radians). Build it with :func:`make_task`."""

    name: str
    rocket: Rocket
    task: str
    setpoint: Setpoint | None  # None: drawn per episode
    setpoint_kinds: tuple[str, ...]
    setpoint_step_rad: tuple[float, float]  # magnitude range of a drawn step (sign drawn too)
    setpoint_ramp_rad_s: tuple[float, float]  # magnitude range of a drawn ramp rate
    setpoint_time_s: tuple[float, float]  # range of the drawn input time
    episode_end: str
    after_burnout_s: float
    max_time_s: float
    wind_speed_m_s: tuple[float, float]
    gust_sd_m_s: tuple[float, float]
    randomize: dict[str, tuple[float, float]]
    attitude_noise_sd_rad: float
    gyro_noise_sd_rad_s: float
    gyro_bias_sd_rad_s: float
    accel_noise_sd_g: float
    sensor_latency_steps: int
    cost_weights: CostWeights
    model: RocketModel = field(repr=False, compare=False)
    estimator: int = 0  # rocket_env.flight_computer.estimators EST_*: 0 = the true attitude (+ attitude noise)
    estimator_params: np.ndarray = field(default_factory=lambda: np.zeros(12), repr=False, compare=False)

    @property
    def controller_dt_s(self) -> float:
        return self.rocket.simulation.controller_dt_s

    @property
    def episode_time_s(self) -> float:
        """Time limit (s): burnout + ``after_burnout_s`` for ``burnout`` tasks, ``max_time_s`` for
        ``apogee`` tasks (which normally end earlier, at apogee)."""
        if self.episode_end == "burnout":
            m = self.rocket.motor
            return min(m.burnout_s + self.after_burnout_s, self.max_time_s)
        return self.max_time_s

    @property
    def episode_ticks(self) -> int:
        return int(round(self.episode_time_s / self.controller_dt_s))

    @property
    def noise_sd(self) -> np.ndarray:
        """(attitude rad, gyro rad/s, accel x g, accel z g) white-noise SDs, in the sensor model's order
        (:attr:`rocket_env.flight_computer.sensors.SensorSpec.sense_noise_sd`)."""
        return SensorSpec(attitude_noise_sd_rad=self.attitude_noise_sd_rad,
                          gyro_noise_sd_rad_s=self.gyro_noise_sd_rad_s,
                          accel_noise_sd_g=self.accel_noise_sd_g).sense_noise_sd

    @property
    def gust_period_s(self) -> float:
        return self.rocket.environment.gust_period_s


_RANDOM_LIMITS = {
    "mass_scale": (0.1, 10.0), "inertia_scale": (0.1, 10.0), "cg_offset_m": (-10.0, 10.0),
    "thrust_scale": (0.0, 10.0), "misalignment_rad": (-math.pi / 4, math.pi / 4),
    "servo_compensation_scale": (0.05, 20.0), "air_density_scale": (0.0, 10.0),
    "theta0_rad": (-math.pi / 2, math.pi / 2), "q0_rad_s": (-50.0, 50.0),
}


F = TypeVar("F", bound=Callable[..., Any])


def _known_kwargs(fn: F) -> F:
    """``fn`` refusing an unknown keyword argument with a one-line ValueError that lists the allowed
    names (and the closest one), where Python would raise a bare TypeError."""
    allowed = tuple(inspect.signature(fn).parameters)

    @functools.wraps(fn)
    def checked(*args: Any, **kwargs: Any) -> Any:
        unknown = [k for k in kwargs if k not in allowed]
        if unknown:
            close = difflib.get_close_matches(unknown[0], allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"{fn.__name__}: unknown keyword argument {unknown[0]!r}{hint}; allowed: "
                             f"{', '.join(allowed)}")
        return fn(*args, **kwargs)

    return checked  # type: ignore[return-value]


def randomize_limits(r: Rocket, mass_scale_low: float | None = None) -> dict[str, tuple[float, float]]:
    """The widest randomisation range of every knob (``RANDOMIZABLE``) that :func:`make_task`
    accepts for rocket ``r``, each knob on its own: the global limits narrowed to what keeps a drawn
    rocket plausible (mass, pitch inertia at either mass extreme, the CG inside the body, the peak
    thrust). For soak tests and users who want "as wide as allowed". ``mass_scale_low``: the lowest
    mass scale that will be drawn (default: the widest allowed), which bounds the pitch inertia."""
    out = dict(_RANDOM_LIMITS)
    m, length, diameter = r.mass, r.body.length_m, r.body.max_diameter_m
    (m_lo, m_hi), (g_lo, g_hi) = PLAUSIBLE["mass_kg"], out["mass_scale"]
    out["mass_scale"] = (max(g_lo, m_lo / m.burnout_kg), min(g_hi, m_hi / m.liftoff_kg))
    i_lo, i_hi = PLAUSIBLE["inertia_kg_m2"]
    low = out["mass_scale"][0] if mass_scale_low is None else max(out["mass_scale"][0], float(mass_scale_low))
    tops = [min(i_hi, kg * low * (length**2 + diameter**2) / 4.0) / iy
            for iy, kg in ((m.iy_liftoff_kg_m2, m.liftoff_kg), (m.iy_burnout_kg_m2, m.burnout_kg))]
    lows = [i_lo / iy for iy in (m.iy_liftoff_kg_m2, m.iy_burnout_kg_m2)]
    out["inertia_scale"] = (max(out["inertia_scale"][0], *lows), min(out["inertia_scale"][1], *tops))
    cgs = (m.cg_liftoff_m, m.cg_burnout_m)
    inside = 1e-6 * length  # check_cg's bounds are open
    out["cg_offset_m"] = (max(out["cg_offset_m"][0], -min(cgs) + inside),
                          min(out["cg_offset_m"][1], length - max(cgs) - inside))
    peak = r.motor.motor.peak_thrust_n * r.motor.thrust_scale
    out["thrust_scale"] = (out["thrust_scale"][0], min(out["thrust_scale"][1], PLAUSIBLE["thrust_n"][1] / peak))
    return out


def _check_randomize(r: Rocket, rand: Mapping[str, tuple[float, float]]) -> None:
    """Randomisation ranges that keep every drawn rocket within the plausibility limits of
    :data:`rocket_env.validate.PLAUSIBLE`: masses and inertias in range, the CG inside the body, the
    scaled peak thrust within the thrust limit."""
    m, length, diameter = r.mass, r.body.length_m, r.body.max_diameter_m
    mass_lo, mass_hi = rand.get("mass_scale", (1.0, 1.0))
    if "mass_scale" in rand:
        lo, hi = PLAUSIBLE["mass_kg"]
        in_range("randomize['mass_scale'] (x liftoff mass)", m.liftoff_kg * mass_hi, hi=hi,
                 allowed=f"scales keeping the mass in [{lo:g}, {hi:g}] kg: high <= {hi / m.liftoff_kg:.4g}")
        in_range("randomize['mass_scale'] (x burnout mass)", m.burnout_kg * mass_lo, lo=lo,
                 allowed=f"scales keeping the mass in [{lo:g}, {hi:g}] kg: low >= {lo / m.burnout_kg:.4g}")
    if "inertia_scale" in rand:
        i_lo, i_hi = rand["inertia_scale"]
        for iy, kg in ((m.iy_liftoff_kg_m2, m.liftoff_kg), (m.iy_burnout_kg_m2, m.burnout_kg)):
            # the two scales are drawn independently: the high inertia may meet the low mass
            check_inertia("randomize['inertia_scale'] (x high pitch inertia)", iy * i_hi, kg * mass_lo, length,
                          diameter, style="plain")
            check_inertia("randomize['inertia_scale'] (x low pitch inertia)", iy * i_lo, kg * mass_lo, length,
                          diameter, style="plain")
    if "cg_offset_m" in rand:
        lo, hi = rand["cg_offset_m"]
        cgs = (m.cg_liftoff_m, m.cg_burnout_m)
        allowed = (f"offsets keeping the CG inside the body, ({-min(cgs):.4g}, {length - max(cgs):.4g}) m "
                   "for this rocket")
        for cg in cgs:
            for off in (lo, hi):
                try:
                    check_cg("randomize['cg_offset_m']", cg + off, length)
                except ValueError:
                    raise error("randomize['cg_offset_m']", (lo, hi), allowed, style="plain") from None
    if "thrust_scale" in rand:
        top = PLAUSIBLE["thrust_n"][1]
        peak = r.motor.motor.peak_thrust_n * r.motor.thrust_scale
        if peak * rand["thrust_scale"][1] > top:
            raise error("randomize['thrust_scale']", rand["thrust_scale"],
                        f"scales keeping the peak thrust <= {top:g} N: high <= {top / peak:.4g}", style="plain")


@_known_kwargs
def make_task(
    name: str = "custom",
    *,
    rocket: str | Path | Rocket | None = None,
    overrides: Mapping[str, Any] | list[str] | None = None,
    motor: str | None = None,
    task: str = "hold",
    setpoint: str | Setpoint | None = "zero",
    setpoint_kinds: tuple[str, ...] | list[str] = ("step", "ramp"),
    setpoint_step_rad: tuple[float, float] | float = (math.radians(3.0), math.radians(12.0)),
    setpoint_ramp_rad_s: tuple[float, float] | float = (math.radians(3.0), math.radians(10.0)),
    setpoint_time_s: tuple[float, float] | float = (0.3, 1.0),
    episode_end: str = "burnout",
    after_burnout_s: float = 0.5,
    max_time_s: float | None = None,
    wind_speed_m_s: tuple[float, float] | float | None = None,
    gust_sd_m_s: tuple[float, float] | float | None = None,
    randomize: Mapping[str, tuple[float, float] | float] | None = None,
    attitude_noise_sd_rad: float = 0.0,
    gyro_noise_sd_rad_s: float = 0.0,
    gyro_bias_sd_rad_s: float = 0.0,
    accel_noise_sd_g: float = 0.0,
    sensor_latency_steps: int = 0,
    physics_dt_s: float | None = None,
    controller_dt_s: float | None = None,
    integrator: str | None = None,
    aero_model: str | None = None,
    cost_weights: CostWeights | Mapping[str, float] | None = None,
    attitude_estimator: str = "true",
    estimator_params: np.ndarray | None = None,
) -> Task:
    """Validate the env kwargs into a :class:`Task` (every error names the kwarg, the value and
    what is allowed).

    ``rocket``: a rocket file, a built-in name or a loaded :class:`Rocket` (None: the default TVC
    rocket); ``overrides``: ``SECTION.FIELD=VALUE`` strings as the CLI's ``--set``; ``motor``: a
    built-in motor or motor file replacing the rocket's. ``setpoint``: a program (``"zero"``,
    ``"step:DEG@T"``, ``"ramp:DEG_PER_S@T"``, degrees as in rocket files) or ``"random"`` / None
    to draw one per episode from ``setpoint_kinds`` with magnitudes (rad, rad/s) and input time
    (s) uniform in the given ranges and a random sign. ``wind_speed_m_s`` / ``gust_sd_m_s``: a
    value or a (low, high) range drawn per episode (None: the rocket file's). ``randomize``: a
    mapping of :data:`RANDOMIZABLE` names to (low, high) ranges. Sensor noise SDs are white noise
    per flight-computer sample; the gyro bias is drawn once per episode; ``sensor_latency_steps``
    delays every sensed value by whole controller periods. ``attitude_estimator``: where the
    flight computer's attitude comes from: ``"true"`` (the true pitch angle + attitude noise),
    or an estimator fed only by the sensed gyro and accelerometer (:mod:`rocket_env.flight_computer.estimators`:
    ``"gyro"`` integration, ``"complementary"``, ``"kalman"``); ``estimator_params`` replaces its
    default parameter row. With an estimator the observation's gyro is its bias-corrected rate.
    ``aero_model``: the aerodynamic model, ``"seed"`` or ``"extended"`` (None: the rocket file's
    ``[aero] model``).
    """
    one_of("task", task, TASKS, style="plain")
    one_of("episode_end", episode_end, EPISODE_ENDS, style="plain")
    if isinstance(overrides, str | bytes) or not (overrides is None or isinstance(overrides, Mapping | Sequence)):
        raise error("overrides", overrides, "a list of 'SECTION.FIELD=VALUE' strings or a mapping of them",
                    style="plain")
    over = dict(overrides) if isinstance(overrides, Mapping) else {}
    over_list = list(overrides) if overrides is not None and not isinstance(overrides, Mapping) else []
    if motor is not None:
        over["motor.file"] = str(motor)
    if isinstance(rocket, Rocket):
        if over or over_list:
            raise ValueError("overrides/motor need a rocket file or built-in name, not a loaded Rocket; "
                             "use rocket_env.config.with_changes on the Rocket instead")
        r = rocket
    else:
        merged = merge_overrides(over_list, over)
        r = load_rocket(rocket, overrides=merged or None)
    sim_changes: dict[str, Any] = {}
    # the clock within the rocket file's [simulation] limits (rocket_env.config.rocket)
    if physics_dt_s is not None:
        sim_changes["physics_dt_s"] = in_range("physics_dt_s", physics_dt_s, 1e-6, 0.01, style="plain")
    if controller_dt_s is not None:
        sim_changes["controller_dt_s"] = in_range("controller_dt_s", controller_dt_s, 1e-5, 1.0, style="plain")
    if integrator is not None:
        sim_changes["integrator"] = one_of("integrator", integrator, ("rk4", "seed"), style="plain")
    if sim_changes:
        r = with_changes(r, simulation=sim_changes)
    if aero_model is not None:  # "seed" or "extended" (rocket_env.physics.aero_extended)
        r = with_changes(r, aero={"model": one_of("aero_model", aero_model, AERO_MODELS, style="plain")})
    sim = r.simulation
    ratio = sim.controller_dt_s / sim.physics_dt_s
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise ValueError(f"controller_dt_s = {sim.controller_dt_s:g} must be a whole multiple of physics_dt_s = "
                         f"{sim.physics_dt_s:g}")
    if r.actuator.kind == "none":
        raise ValueError(f"rocket {r.name!r} has no actuator (actuator.kind = 'none'); the envs need tvc or fin")

    sp: Setpoint | None
    if setpoint is None or (isinstance(setpoint, str) and setpoint.strip().lower() == "random"):
        sp = None
    elif isinstance(setpoint, Setpoint):
        sp = setpoint
    elif isinstance(setpoint, str):
        try:
            sp = parse_setpoint(setpoint)
        except ValueError as exc:
            raise ValueError(f"setpoint = {setpoint!r}: {exc}; or 'random'") from None
    else:
        raise ValueError(f"setpoint = {setpoint!r}; allowed: 'zero', 'step:DEG@T', 'ramp:DEG_PER_S@T', 'random'")
    if task == "hold" and sp is not None and sp.kind != "zero":
        raise ValueError(f"setpoint = {setpoint!r} with task = 'hold'; a hold flies setpoint 'zero' (use task='track')")
    if task == "hold" and sp is None:
        raise ValueError("setpoint = 'random' with task = 'hold'; a hold flies setpoint 'zero' (use task='track')")
    kinds = tuple(setpoint_kinds)
    if not kinds or any(k not in SETPOINT_KINDS for k in kinds):
        raise ValueError(f"setpoint_kinds = {setpoint_kinds!r}; allowed: a non-empty subset of {SETPOINT_KINDS}")

    env = r.environment
    wind = number_or_range("wind_speed_m_s", env.wind_speed_m_s if wind_speed_m_s is None else wind_speed_m_s,
                           *PLAUSIBLE["wind_speed_m_s"], style="plain")
    gust = number_or_range("gust_sd_m_s", env.gust_sd_m_s if gust_sd_m_s is None else gust_sd_m_s,
                           *PLAUSIBLE["gust_sd_m_s"], style="plain")
    rand: dict[str, tuple[float, float]] = {}
    if randomize is not None and not isinstance(randomize, Mapping):
        raise error("randomize", randomize, f"a mapping of {', '.join(RANDOMIZABLE)} to a number or a (low, high) "
                    "pair", style="plain")
    for key, value in (randomize or {}).items():
        if key not in RANDOMIZABLE:
            raise ValueError(f"randomize key {key!r}; allowed: {', '.join(RANDOMIZABLE)} "
                             "(wind and gusts: the wind_speed_m_s and gust_sd_m_s kwargs)")
        rand[key] = number_or_range(f"randomize[{key!r}]", value, *_RANDOM_LIMITS[key], style="plain")
    _check_randomize(r, rand)
    latency = integer("sensor_latency_steps", sensor_latency_steps, 0, 100, style="plain")
    t_max = sim.duration_s if max_time_s is None else in_range("max_time_s", max_time_s, 0.0, 600.0, lo_open=True,
                                                                 style="plain")
    from rocket_env.flight_computer.estimators import N_EST_PARAM, default_params, estimator_code

    try:
        est_kind = estimator_code(attitude_estimator)
    except ValueError as exc:
        raise ValueError(f"attitude_estimator = {attitude_estimator!r}: {exc}") from None
    if estimator_params is None:
        est_row = default_params(est_kind)
    else:
        est_row = np.asarray(estimator_params, dtype=float).reshape(-1)
        if est_row.shape != (N_EST_PARAM,) or not np.all(np.isfinite(est_row)):
            raise ValueError(f"estimator_params: shape {est_row.shape}; allowed: {N_EST_PARAM} finite numbers "
                             "(build them with rocket_env.flight_computer.estimators.*_params)")
    return Task(
        name=name, rocket=r, task=task, setpoint=sp, setpoint_kinds=kinds,
        setpoint_step_rad=number_or_range("setpoint_step_rad", setpoint_step_rad, 0.0, math.pi, style="plain"),
        setpoint_ramp_rad_s=number_or_range("setpoint_ramp_rad_s", setpoint_ramp_rad_s, 0.0, 10.0, style="plain"),
        setpoint_time_s=number_or_range("setpoint_time_s", setpoint_time_s, 0.0, 1e4, style="plain"),
        episode_end=episode_end,
        after_burnout_s=in_range("after_burnout_s", after_burnout_s, 0.0, 600.0, style="plain"),
        max_time_s=t_max,
        wind_speed_m_s=wind, gust_sd_m_s=gust, randomize=rand,
        attitude_noise_sd_rad=nonnegative("attitude_noise_sd_rad", attitude_noise_sd_rad, style="plain"),
        gyro_noise_sd_rad_s=nonnegative("gyro_noise_sd_rad_s", gyro_noise_sd_rad_s, style="plain"),
        gyro_bias_sd_rad_s=nonnegative("gyro_bias_sd_rad_s", gyro_bias_sd_rad_s, style="plain"),
        accel_noise_sd_g=nonnegative("accel_noise_sd_g", accel_noise_sd_g, style="plain"),
        sensor_latency_steps=latency, cost_weights=CostWeights.from_any(
            dict(cost_weights) if isinstance(cost_weights, Mapping) else cost_weights),
        model=build_model(r), estimator=est_kind, estimator_params=est_row,
    )


@dataclass
class EpisodeDraw:
    """Everything random about one episode of one rocket."""

    params: np.ndarray  # (N_PARAMS,) parameter row
    gusts: np.ndarray  # (K,) m/s, held over the gust period
    setpoint: tuple[float, float, float]  # (kind code, value rad or rad/s, input time s)
    gyro_bias_rad_s: float
    noise: np.ndarray | None  # (episode_ticks + 1, 4) standard normals, None without sensor noise


@dataclass
class EpisodeDraws:
    """Everything random about the episodes of n rockets of one task (row k drawn from the k-th
    Generator; each row as :class:`EpisodeDraw`)."""

    params: np.ndarray  # (n, N_PARAMS) parameter rows
    gusts: np.ndarray  # (n, K) m/s, held over the gust period
    setpoints: np.ndarray  # (n, 3) (kind code, value rad or rad/s, input time s)
    gyro_bias_rad_s: np.ndarray  # (n,)
    noise: np.ndarray | None  # (n, episode_ticks + 1, 4) standard normals, None without sensor noise


def gust_samples(task: Task) -> int:
    """Length of one episode's gust sequence (one value per gust period, with margin)."""
    return gust_sample_count(task.episode_time_s, task.gust_period_s)


# how each randomisation knob changes the parameter row: multiply ("*"), add ("+") or replace ("=") columns
KNOB_COLUMNS: dict[str, tuple[str, tuple[int, ...]]] = {
    "mass_scale": ("*", (P_M0, P_M1)),
    "inertia_scale": ("*", (P_I0, P_I1)),
    "cg_offset_m": ("+", (P_CG0, P_CG1)),
    "thrust_scale": ("*", (P_THRUST_SCALE,)),
    "misalignment_rad": ("=", (P_MISALIGN,)),
    "servo_compensation_scale": ("*", (P_SCOMP,)),
    "air_density_scale": ("*", (P_RHO_SCALE,)),
    "theta0_rad": ("=", (P_THETA0,)),
    "q0_rad_s": ("=", (P_Q0,)),
}


def apply_knob(params: np.ndarray, knob: str, values: np.ndarray) -> None:
    """Change the parameter rows ``params`` (n, N_PARAMS) in place by one randomisation knob's
    values (n,) (:data:`RANDOMIZABLE`; :data:`KNOB_COLUMNS` says which columns it scales, offsets or
    replaces): the one place a drawn knob becomes physics, for the env's episodes and the
    Monte-Carlo sweeps (:mod:`rocket_env.envs.dispersion`) alike."""
    op, columns = KNOB_COLUMNS[knob]
    for c in columns:
        if op == "*":
            params[:, c] *= values
        elif op == "+":
            params[:, c] += values
        else:
            params[:, c] = values


class EpisodeSampler:
    """Draws the episodes of one task (:meth:`draw`), with everything about the task that the
    draws need worked out once, here: a batch that resets rows at every step keeps one per task."""

    def __init__(self, task: Task):
        self.task = task
        self.knobs = list(enumerate(k for k in RANDOMIZABLE if k in task.randomize))
        lows = [task.randomize[key][0] for key in RANDOMIZABLE if key in task.randomize]
        highs = [task.randomize[key][1] for key in RANDOMIZABLE if key in task.randomize]
        self.wind_lo, wind_hi = task.wind_speed_m_s
        self.gust_lo, gust_hi = task.gust_sd_m_s
        self.draw_wind, self.draw_gust = wind_hi > self.wind_lo, gust_hi > self.gust_lo
        self.wind_column = len(lows)  # the wind's column of the uniforms (when drawn)
        if self.draw_wind:
            lows.append(self.wind_lo)
            highs.append(wind_hi)
        if self.draw_gust:
            lows.append(self.gust_lo)
            highs.append(gust_hi)
        self.gust_span = gust_hi - self.gust_lo
        self.n_uniform = len(lows)
        self.low = np.array(lows, dtype=np.float64)
        self.span = np.array(highs, dtype=np.float64) - self.low
        self.n_gust = gust_samples(task)
        self.n_noise = task.episode_ticks + 1
        self.noisy = bool(np.any(task.noise_sd > 0.0))
        self.bias_sd = task.gyro_bias_sd_rad_s
        sp = task.setpoint
        self.fixed_setpoint = None if sp is None else (SP_CODE[sp.kind], sp.value, sp.t_s)
        self.base_params = task.model.params[None, :]
        self.gust_period_s = task.gust_period_s

    def draw(self, rngs: Sequence[np.random.Generator]) -> EpisodeDraws:
        """The episodes of ``len(rngs)`` rockets, row k from ``rngs[k]``, always in the same order
        from one Generator: randomised parameters (:data:`RANDOMIZABLE` order), wind, gust SD,
        setpoint, gusts, gyro bias, sensor noise. Draws whose range is empty consume nothing: fixed
        values are used. Row k does not depend on the other rows: it equals ``draw_episode(rngs[k], task)``."""
        task = self.task
        n = len(rngs)
        unit = np.empty((n, self.n_uniform))  # the Generators' doubles in [0, 1) behind the uniforms
        gusts = np.zeros((n, self.n_gust))
        setpoints = np.empty((n, 3))
        bias = np.zeros(n)
        noise = np.empty((n, self.n_noise, 4)) if self.noisy else None
        if self.fixed_setpoint is not None:
            setpoints[:] = self.fixed_setpoint
        draw_gust, gust_lo, gust_span, bias_sd = self.draw_gust, self.gust_lo, self.gust_span, self.bias_sd
        kinds = task.setpoint_kinds
        for k, rng in enumerate(rngs):
            if self.n_uniform:
                rng.random(out=unit[k])
            if self.fixed_setpoint is None:
                kind = kinds[int(rng.integers(len(kinds)))]
                rng_range = task.setpoint_step_rad if kind == "step" else task.setpoint_ramp_rad_s
                magnitude = float(rng.uniform(*rng_range))
                sign = 1.0 if rng.random() < 0.5 else -1.0
                t0 = float(rng.uniform(*task.setpoint_time_s))
                setpoints[k] = (SP_CODE[kind], 0.0 if kind == "zero" else sign * magnitude, t0)
            gust_sd = gust_lo + gust_span * float(unit[k, -1]) if draw_gust else gust_lo
            if gust_sd > 0.0:
                rng.standard_normal(out=gusts[k])
            if bias_sd > 0.0:
                bias[k] = rng.normal(0.0, bias_sd)
            if noise is not None:
                rng.standard_normal(out=noise[k])
        # Generator.uniform(low, high) is low + (high - low) x its next double: the same numbers, in whole columns
        uniforms = self.low + self.span * unit
        p = self.base_params.repeat(n, axis=0)
        for j, knob in self.knobs:
            apply_knob(p, knob, uniforms[:, j])
        p[:, P_WIND] = uniforms[:, self.wind_column] if self.draw_wind else self.wind_lo
        if draw_gust:
            gusts *= uniforms[:, -1:]
        elif gust_lo > 0.0:
            gusts *= gust_lo
        p[:, P_GUST_PERIOD] = self.gust_period_s
        return EpisodeDraws(params=p, gusts=gusts, setpoints=setpoints, gyro_bias_rad_s=bias, noise=noise)


def draw_episode(rng: np.random.Generator, task: Task) -> EpisodeDraw:
    """One episode's random draws from the caller's Generator (:meth:`EpisodeSampler.draw` of one
    row: the one place where an episode's numbers are drawn)."""
    d = EpisodeSampler(task).draw([rng])
    kind, value, t0 = d.setpoints[0].tolist()
    return EpisodeDraw(params=d.params[0], gusts=d.gusts[0], setpoint=(kind, value, t0),
                       gyro_bias_rad_s=float(d.gyro_bias_rad_s[0]), noise=None if d.noise is None else d.noise[0])


def check_compatible(base: Task, other: Task) -> None:
    """Whether ``other``'s episodes can share a batch with ``base``'s (the same rocket, clock, episode end,
    sensors, estimator and cost weights: what every row of a :class:`~rocket_env.envs.core.RocketBatch`
    shares); a ValueError says what differs."""
    same = (
        other.rocket == base.rocket and other.episode_end == base.episode_end
        and np.array_equal(other.noise_sd, base.noise_sd) and other.gyro_bias_sd_rad_s == base.gyro_bias_sd_rad_s
        and other.sensor_latency_steps == base.sensor_latency_steps and other.cost_weights == base.cost_weights
        and other.gust_period_s == base.gust_period_s and other.estimator == base.estimator
        and np.array_equal(other.estimator_params, base.estimator_params)
    )
    if not same:
        raise ValueError(f"task {other.name!r} differs from {base.name!r} in the rocket, clock, episode end, "
                         "sensors or cost weights, so they cannot share one batch (fly or train them apart)")


def task_digest(task: Task) -> str:
    """A short stable digest (16 hex digits) of what a task flies: its rocket
    (:func:`~rocket_env.config.rocket_digest`), the episode program, the randomisation, the sensors
    and the cost weights. Checkpoints compare it, so a resumed search never mixes two tasks."""
    parts: dict[str, Any] = {f.name: getattr(task, f.name) for f in fields(task)
                             if f.name not in ("rocket", "model", "name")}
    parts["rocket"] = rocket_digest(task.rocket)
    return digest(parts)


__all__ = [
    "EPISODE_ENDS", "KNOB_COLUMNS", "EpisodeDraw", "EpisodeDraws", "EpisodeSampler", "RANDOMIZABLE",
    "ROBUST_RANDOMIZATION", "TASKS",
    "Task", "apply_knob", "check_compatible", "draw_episode", "make_task", "randomize_limits", "task_digest",
]
