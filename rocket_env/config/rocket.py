"""Rocket description files (TOML) and the validated, typed configuration they produce.

Files may give lengths in m, cm or mm and angles in deg or rad, by the key's suffix
(``root_chord_mm = 200``, ``max_angle_deg = 10``); a key without a suffix takes metres for a
length and degrees for an angle. The config objects hold SI units and radians only, and every
field name carries its unit. Every bad value raises :class:`RocketFileError` naming the file,
the field, the value and what is allowed.

The format is documented with a full example in the README and in ``data/rockets/tvc.toml``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, NoReturn, TypedDict

import numpy as np
from numpy.typing import ArrayLike

from rocket_env import validate
from rocket_env.config.motor import Motor, MotorFileError, load_motor

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
ROCKETS_DIR = DATA_DIR / "rockets"
DEFAULT_ROCKET = ROCKETS_DIR / "tvc.toml"


class RocketFileError(ValueError):
    """A rocket file (or a ``--set`` override) holds a value that is not allowed."""


# ---------------------------------------------------------------------------------------------
# Typed configuration (SI units, radians)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Body:
    """Axisymmetric body (S0-GEO-1): a nose, then frustums and cylinders.

    ``stations_m`` lists ``(x_m, diameter_m)`` from the nose tip, positive aft (S0-CONV-4); the
    first station is the nose shoulder, so the nose length is ``stations_m[0][0]``. ``nose_shape``
    is one of :data:`NOSE_SHAPES`; ``nose_parameter`` the shape parameter of the ogive, power,
    parabolic and Haack series (OpenRocket's ``shapeparameter``; None: the shape's default, see
    :func:`nose_radius`).
    """

    nose_shape: str
    stations_m: tuple[tuple[float, float], ...]
    nose_parameter: float | None = None

    @property
    def nose_length_m(self) -> float:
        return self.stations_m[0][0]

    @property
    def length_m(self) -> float:
        return self.stations_m[-1][0]

    @property
    def max_diameter_m(self) -> float:
        """Reference diameter d (m): the largest body diameter (S0-EOM-2)."""
        return max(d for _, d in self.stations_m)

    def radius_at(self, x_m: float) -> float:
        """Body radius (m) at station ``x_m`` (m from the nose tip): :func:`radius_profile` of this body."""
        return float(radius_profile(self.nose_shape, self.stations_m, x_m, self.nose_parameter))


NOSE_SHAPES = ("ogive", "cone", "ellipsoid", "power", "parabolic", "haack")
"""Nose shapes of :class:`Body`: OpenRocket's ``Transition.Shape`` family (``cone`` is its "conical")."""

NOSE_PARAMETER_DEFAULT = {"ogive": 1.0, "cone": 0.0, "ellipsoid": 0.0, "power": 0.5, "parabolic": 1.0, "haack": 0.0}
"""Shape parameter a nose takes when none is given (OpenRocket's defaults: tangent ogive, 1/2 power,
full parabola, LD-Haack / Von Karman)."""

NOSE_PARAMETER_RANGE = {"ogive": (0.0, 1.0), "cone": (0.0, 1.0), "ellipsoid": (0.0, 1.0), "power": (0.0, 1.0),
                        "parabolic": (0.0, 1.0), "haack": (0.0, 1.0 / 3.0)}
"""Allowed shape parameters per nose shape (closed ranges; a power nose needs a parameter > 0)."""


def nose_radius(shape: str, parameter: float | None, length_m: float, radius_m: float, x_m: ArrayLike) -> np.ndarray:
    """Radius (m) of a nose of ``length_m`` and base radius ``radius_m`` at ``x_m`` (0 <= x <= length).

    The formulas of OpenRocket's ``Transition.Shape.getRadius`` (core/rocketcomponent/Transition.java):
    ``cone`` r = R x / L; ``ogive`` the circular arc through the tip and the shoulder whose
    parameter p is the fraction of an extended tangent ogive used (p = 1 tangent, p < 1 a secant
    ogive, exact; p < 0.001 a cone; a nose shorter than its radius is scaled as OpenRocket does);
    ``ellipsoid`` a half ellipse; ``power`` R (x/L)^p; ``parabolic`` R (2x/L - p (x/L)^2)/(2 - p);
    ``haack`` R sqrt((theta - sin(2 theta)/2 + p sin^3 theta)/pi), theta = acos(1 - 2x/L).
    """
    x = np.clip(np.asarray(x_m, dtype=float), 0.0, length_m)
    p = NOSE_PARAMETER_DEFAULT[shape] if parameter is None else float(parameter)
    big_r, big_l = radius_m, length_m
    if shape == "cone" or (shape == "ogive" and p < 0.001):
        return big_r * x / big_l
    if shape == "ogive":
        if big_l < big_r:
            x = x * big_r / big_l
            big_l = big_r
        if p == 1.0:  # tangent ogive: the arc of radius rho tangent at the shoulder, in the seed's form
            rho = (big_r * big_r + big_l * big_l) / (2.0 * big_r)
            return np.sqrt(np.maximum(rho * rho - (big_l - x) ** 2, 0.0)) + big_r - rho
        rc = math.sqrt((big_l ** 2 + big_r ** 2) * (((2.0 - p) * big_l) ** 2 + (p * big_r) ** 2)
                       / (4.0 * (p * big_r) ** 2))
        lc = big_l / p
        y0 = math.sqrt(max(rc * rc - lc * lc, 0.0))
        return np.sqrt(np.maximum(rc * rc - (lc - x) ** 2, 0.0)) - y0
    if shape == "ellipsoid":
        xs = x * big_r / big_l
        return np.sqrt(np.maximum(2.0 * big_r * xs - xs * xs, 0.0))
    if shape == "power":
        if p <= 1e-5:
            return np.where(x <= 1e-5, 0.0, big_r)
        return big_r * (x / big_l) ** p
    if shape == "parabolic":
        return big_r * ((2.0 * x / big_l - p * (x / big_l) ** 2) / (2.0 - p))
    if shape == "haack":
        theta = np.arccos(np.clip(1.0 - 2.0 * x / big_l, -1.0, 1.0))
        return big_r * np.sqrt(np.maximum((theta - np.sin(2.0 * theta) / 2.0 + p * np.sin(theta) ** 3) / math.pi,
                                          0.0))
    raise ValueError(f"nose shape {shape!r}; allowed: {', '.join(NOSE_SHAPES)}")


def radius_profile(nose_shape: str, stations_m: tuple[tuple[float, float], ...], x_m: ArrayLike,
                   nose_parameter: float | None = None) -> np.ndarray:
    """Body radius (m) at stations ``x_m`` (m from the nose tip, scalar or array), S0-GEO-1.

    The nose (:func:`nose_radius`; a tangent ogive for ``nose_shape`` "ogive" without a parameter
    or with parameter 1) up to the shoulder ``stations_m[0]``, then linear between the
    ``(x_m, diameter_m)`` stations; 0 ahead of the tip and aft of the last station.
    The one body profile: the physics (pitch damping, wetted area, fin root radius), the config's
    checks and the drawings all read it.
    """
    x = np.asarray(x_m, dtype=float)
    ln, dn = stations_m[0]
    rn = dn / 2.0
    xs = np.array([s[0] for s in stations_m])
    rs = np.array([s[1] for s in stations_m]) / 2.0
    aft = np.interp(x, xs, rs)
    nose = nose_radius(nose_shape, nose_parameter, ln, rn, x)
    r = np.where(x <= ln, nose, aft)
    return np.where((x < 0.0) | (x > xs[-1]), 0.0, np.maximum(r, 0.0))


@dataclass(frozen=True)
class FinSet:
    """A set of identical trapezoidal fins (S0-GEO-3), ``role`` ``stabilisation`` or ``control``."""

    name: str
    role: str
    root_le_m: float
    root_chord_m: float
    tip_le_offset_m: float
    tip_chord_m: float
    span_m: float
    thickness_m: float
    count: int
    attached: bool


@dataclass(frozen=True)
class MassProperties:
    """Mass, pitch inertia and CG at liftoff and burnout, linear in burnt propellant (S0-SCOPE-4)."""

    liftoff_kg: float
    burnout_kg: float
    iy_liftoff_kg_m2: float
    iy_burnout_kg_m2: float
    cg_liftoff_m: float
    cg_burnout_m: float


@dataclass(frozen=True)
class MotorConfig:
    """The motor, its mount station x_t (m from the nose tip) and a thrust scale factor."""

    motor: Motor
    mount_m: float
    thrust_scale: float
    ignition_delay_s: float = 0.0

    @property
    def burnout_s(self) -> float:
        """Nominal burnout (s after launch): the ignition delay plus the motor's burn time."""
        return self.ignition_delay_s + self.motor.burn_time_s


@dataclass(frozen=True)
class Actuator:
    """TVC mount or control fins driven by a hobby servo (S0-ACT-*, S0-CTRL-6).

    ``kind``: ``tvc``, ``fin`` or ``none``. Angles are of the mount or fin (after the reduction),
    except ``servo_resolution_rad`` which is of the servo horn.
    """

    kind: str
    max_angle_rad: float
    reduction: float
    servo_resolution_rad: float
    servo_period_s: float
    servo_compensation: float
    misalignment_rad: float


@dataclass(frozen=True)
class Aero:
    """Switches and constants of the aerodynamic model (S0-BODY-2/4/5, S0-DRAG).

    ``model``: ``"seed"`` (the seed's specification, the default) or ``"extended"`` (body lift at
    the planform centroid, slender-body sin(alpha)cos(alpha), thin-airfoil fin slope with
    mid-chord sweep, Prandtl-Glauert scaling, fin friction and protuberance drag; see
    docs/aero_extended.md and :mod:`rocket_env.physics.aero_extended`).
    """

    model: str = "seed"
    body_pitch_damping: bool = True
    pitch_damping_scale: float = 0.2
    galejs_k: float = 1.1
    surface_roughness_m: float = 60e-6
    cd0: float | None = None
    cd_mach: tuple[tuple[float, float], ...] | None = None


AERO_MODELS = ("seed", "extended")  # the values of [aero] model
PROTUBERANCE_KINDS = ("launch_lug", "rail_button")


@dataclass(frozen=True)
class Protuberance:
    """A launch lug or rail button(s) on the body: drag only, applied by the ``extended`` aero model.

    ``station_m``: fore end (m from the nose tip); ``length_m``: lug length or button height (m);
    diameters in m (``inner_diameter_m`` 0 for a rail button); ``count`` identical ones.
    """

    name: str
    kind: str
    station_m: float
    length_m: float
    outer_diameter_m: float
    inner_diameter_m: float
    count: int


@dataclass(frozen=True)
class Environment:
    """Wind (S0-WIND), site, launch rail (S0-RUN-1) and gravity (S0-EOM-5).

    ``air_density_scale`` multiplies the ISA density (0 switches the air off, for checks against
    the vacuum trajectory; other values model a hot or high site crudely).
    """

    wind_speed_m_s: float = 0.0
    gust_sd_m_s: float = 0.0
    gust_period_s: float = 0.1
    site_altitude_m: float = 0.0
    rail_length_m: float = 0.0
    rail_angle_rad: float = 0.0
    gravity_m_s2: float = 9.80665
    air_density_scale: float = 1.0


@dataclass(frozen=True)
class Simulation:
    """Clock and stop rules: physics step inside the flight-computer period (S0-INT-2, S0-CTRL-8)."""

    physics_dt_s: float = 0.001
    controller_dt_s: float = 0.01
    duration_s: float = 10.0
    integrator: str = "rk4"
    tumble_angle_rad: float = math.pi / 2
    stop_on_tumble: bool = False
    stop_at_apogee: bool = False

    @property
    def substeps(self) -> int:
        """Physics steps per flight-computer period."""
        return int(round(self.controller_dt_s / self.physics_dt_s))


@dataclass(frozen=True)
class ControllerConfig:
    """The seed PID's settings (S0-CTRL-1..9); radians in and out, output before the reduction."""

    kp: float = 0.4
    ki: float = 0.0
    kd: float = 0.136
    k_all: float = 1.0
    k_damping: float = 0.0
    anti_windup: bool = True
    derivative_on: str = "error"
    torque_controller: bool = False
    reference_thrust_n: float = 28.0
    setpoint: str = "zero"


@dataclass(frozen=True)
class Rocket:
    """One rocket with its motor, actuator, environment and simulation settings."""

    name: str
    body: Body
    fins: tuple[FinSet, ...]
    mass: MassProperties
    motor: MotorConfig
    actuator: Actuator
    aero: Aero
    environment: Environment
    simulation: Simulation
    controller: ControllerConfig
    source: str = "<memory>"
    protuberances: tuple[Protuberance, ...] = ()

    @property
    def control_fins(self) -> FinSet | None:
        return next((f for f in self.fins if f.role == "control"), None)


# ---------------------------------------------------------------------------------------------
# Schema: file keys, units and limits
# ---------------------------------------------------------------------------------------------

_UNITS: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "angle": {"deg": math.pi / 180.0, "rad": 1.0},
}
_DEFAULT_UNIT = {"length": "m", "angle": "deg"}


@dataclass(frozen=True)
class _Key:
    """One file key: ``base`` (+ unit suffix for lengths/angles), its kind and its allowed range."""

    base: str
    attr: str
    kind: str = "float"  # float | int | bool | str | length | angle | pairs
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    required: bool = False
    pair_kinds: tuple[str, str] = ("length", "length")  # unit kind of the two columns

    def allowed(self, unit: str = "") -> str:
        """What is allowed, with limits shown in ``unit`` (the unit the file used for this key)."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        scale = _UNITS[self.kind][unit] if self.kind in _UNITS and unit else 1.0
        shown = unit if self.kind in _UNITS and unit else ("m" if self.kind == "length" else "rad"
                                                            if self.kind == "angle" else "")
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo / scale:g}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi / scale:g}")
        return ("a number " + " and ".join(parts) + (f" {shown}" if shown else "")) if parts else f"a {self.kind}"


def _k(base: str, attr: str | None = None, **kw: Any) -> _Key:
    return _Key(base=base, attr=attr or base, **kw)


class _Bounds(TypedDict, total=False):
    """Range keywords of :class:`_Key` shared by many keys (typed, so ``**`` cannot fill ``attr``)."""

    lo: float
    lo_open: bool


_POS: _Bounds = {"lo": 0.0, "lo_open": True}
_NONNEG: _Bounds = {"lo": 0.0}

_SCHEMA: dict[str, tuple[_Key, ...]] = {
    "rocket": (_k("name", kind="str"),),
    "body": (
        _k("nose_shape", kind="str", choices=NOSE_SHAPES, required=True),
        _k("nose_parameter", lo=0.0, hi=1.0),
        _k("stations", "stations_m", kind="pairs", required=True),
    ),
    "mass": (
        _k("liftoff_kg", required=True, lo=validate.PLAUSIBLE["mass_kg"][0], hi=validate.PLAUSIBLE["mass_kg"][1]),
        _k("burnout_kg", lo=validate.PLAUSIBLE["mass_kg"][0], hi=validate.PLAUSIBLE["mass_kg"][1]),
        _k("iy_liftoff_kg_m2", required=True, **_POS),
        _k("iy_burnout_kg_m2", **_POS),
        _k("cg_liftoff", "cg_liftoff_m", kind="length", required=True, **_POS),
        _k("cg_burnout", "cg_burnout_m", kind="length", **_POS),
    ),
    "motor": (
        _k("file", kind="str", required=True),
        _k("mount", "mount_m", kind="length", **_POS),
        _k("thrust_scale", lo=0.0, lo_open=True, hi=10.0),
        _k("ignition_delay_s", lo=validate.PLAUSIBLE["ignition_delay_s"][0],
           hi=validate.PLAUSIBLE["ignition_delay_s"][1]),
    ),
    "fins": (
        _k("name", kind="str"),
        _k("role", kind="str", choices=("stabilisation", "control"), required=True),
        _k("root_le", "root_le_m", kind="length", required=True, **_NONNEG),
        _k("root_chord", "root_chord_m", kind="length", required=True, **_POS),
        _k("tip_le_offset", "tip_le_offset_m", kind="length", required=True),
        _k("tip_chord", "tip_chord_m", kind="length", required=True, **_NONNEG),
        _k("span", "span_m", kind="length", required=True, **_POS),
        _k("thickness", "thickness_m", kind="length", **_NONNEG),
        _k("count", kind="int", lo=1, hi=8),
        _k("attached", kind="bool"),
    ),
    "actuator": (
        _k("kind", kind="str", choices=("tvc", "fin", "none")),
        _k("max_angle", "max_angle_rad", kind="angle", lo=0.0, lo_open=True, hi=math.pi / 2),
        _k("reduction", lo=0.1, hi=100.0),  # servo angle / mount or fin angle: a linkage, not a gearbox
        _k("servo_resolution", "servo_resolution_rad", kind="angle", lo=0.0, hi=math.radians(10)),
        _k("servo_period_s", lo=0.0, lo_open=True, hi=1.0),
        _k("servo_compensation", lo=0.0, lo_open=True, hi=10.0),
        _k("misalignment", "misalignment_rad", kind="angle", lo=-math.radians(10), hi=math.radians(10)),
    ),
    "aero": (
        _k("model", kind="str", choices=AERO_MODELS),
        _k("body_pitch_damping", kind="bool"),
        _k("pitch_damping_scale", lo=0.0, hi=10.0),
        _k("galejs_k", lo=0.0, hi=3.0),
        _k("surface_roughness", "surface_roughness_m", kind="length", lo=0.0, lo_open=True, hi=0.01),
        _k("cd0", lo=0.0, lo_open=True, hi=5.0),
        _k("cd_mach", kind="pairs", pair_kinds=("float", "float")),
    ),
    "protuberance": (
        _k("name", kind="str"),
        _k("kind", kind="str", choices=PROTUBERANCE_KINDS, required=True),
        _k("station", "station_m", kind="length", required=True, **_NONNEG),
        _k("length", "length_m", kind="length", required=True, lo=0.0, lo_open=True, hi=1.0),
        _k("outer_diameter", "outer_diameter_m", kind="length", required=True, lo=0.0, lo_open=True, hi=0.2),
        _k("inner_diameter", "inner_diameter_m", kind="length", lo=0.0, hi=0.2),
        _k("count", kind="int", lo=1, hi=8),
    ),
    "environment": (
        _k("wind_speed_m_s", lo=validate.PLAUSIBLE["wind_speed_m_s"][0], hi=validate.PLAUSIBLE["wind_speed_m_s"][1]),
        _k("gust_sd_m_s", lo=validate.PLAUSIBLE["gust_sd_m_s"][0], hi=validate.PLAUSIBLE["gust_sd_m_s"][1]),
        _k("gust_period_s", lo=1e-3, hi=10.0),  # gusts >= 1 ms long: the gust table stays bounded
        _k("site_altitude", "site_altitude_m", kind="length", lo=-400.0, hi=20000.0),
        _k("rail_length", "rail_length_m", kind="length", lo=0.0, hi=20.0),
        _k("rail_angle", "rail_angle_rad", kind="angle", lo=-math.radians(30), hi=math.radians(30)),
        _k("gravity_m_s2", lo=0.0, lo_open=True, hi=30.0),
        _k("air_density_scale", lo=0.0, hi=10.0),
    ),
    "simulation": (
        _k("physics_dt_s", lo=1e-6, hi=0.01),
        _k("controller_dt_s", lo=1e-5, hi=1.0),
        _k("duration_s", lo=0.0, lo_open=True, hi=600.0),
        _k("integrator", kind="str", choices=("rk4", "seed")),
        _k("tumble_angle", "tumble_angle_rad", kind="angle", lo=0.0, lo_open=True, hi=4 * math.pi),
        _k("stop_on_tumble", kind="bool"),
        _k("stop_at_apogee", kind="bool"),
    ),
    "controller": (
        _k("kp"),
        _k("ki"),
        _k("kd"),
        _k("k_all"),
        _k("k_damping"),
        _k("anti_windup", kind="bool"),
        _k("derivative_on", kind="str", choices=("error", "measurement")),
        _k("torque_controller", kind="bool"),
        _k("reference_thrust_n", **_POS),
        _k("setpoint", kind="str"),
    ),
}


def _keys_of(spec: _Key) -> tuple[str, ...]:
    """All file spellings of one key (``span``, ``span_m``, ``span_cm``, ``span_mm``)."""
    unit_kind = spec.kind if spec.kind in _UNITS else (spec.pair_kinds[0] if spec.kind == "pairs" else "")
    if unit_kind in _UNITS:
        return (spec.base,) + tuple(f"{spec.base}_{u}" for u in _UNITS[unit_kind])
    for suffix in _FIXED_UNIT_SUFFIXES:  # ``wind_speed`` for ``wind_speed_m_s``: the unit is implied
        if spec.base.endswith(suffix):
            return (spec.base, spec.base[: -len(suffix)])
    return (spec.base,)


_FIXED_UNIT_SUFFIXES = ("_kg_m2", "_m_s2", "_m_s", "_kg", "_s", "_n")


class _Reader:
    """Reads one section's table against its schema, raising RocketFileError with context."""

    def __init__(self, source: str, section: str, table: Mapping[str, Any], label: str | None = None):
        self.source, self.section, self.table = source, label or section, table
        specs = _SCHEMA[section]
        spelled = {k: s for s in specs for k in _keys_of(s)}
        for key in table:
            if key not in spelled:
                allowed = ", ".join(s.base + _suffix_hint(s) for s in specs)
                self.fail(key, table[key], f"unknown key; allowed keys in [{section}] are: {allowed}")
        self.values: dict[str, Any] = {}
        for spec in specs:
            present = [k for k in _keys_of(spec) if k in table]
            if len(present) > 1:
                self.fail(present[1], table[present[1]], f"given twice (also as {present[0]!r})")
            if present:
                self.values[spec.attr] = self.convert(spec, present[0], table[present[0]])
            elif spec.required:
                self.fail(spec.base + _suffix_hint(spec), "<missing>", f"required; {spec.allowed()}")

    def fail(self, key: str, value: Any, allowed: str) -> NoReturn:
        raise RocketFileError(f"{self.source}: [{self.section}] {key} = {value!r}: {allowed}")

    def check(self, check: Any, *args: Any, **kwargs: Any) -> Any:
        """Run a :mod:`rocket_env.validate` check, its ValueError raised as a RocketFileError with the
        file and section."""
        try:
            return check(*args, **kwargs)
        except ValueError as exc:
            problem = str(exc)
        raise RocketFileError(f"{self.source}: [{self.section}] {problem}")

    def convert(self, spec: _Key, key: str, value: Any) -> Any:
        if spec.kind == "str":
            if not isinstance(value, str):
                self.fail(key, value, f"must be a string; {spec.allowed()}")
            value = value.strip()
            if spec.choices and value.lower() not in spec.choices:
                self.fail(key, value, spec.allowed())
            return value.lower() if spec.choices else value
        if spec.kind == "bool":
            if not isinstance(value, bool):
                self.fail(key, value, "must be true or false")
            return value
        if spec.kind == "pairs":
            return self.pairs(spec, key, value)
        scale = _unit_scale(spec, key)
        number = self.number(key, value, integer=spec.kind == "int")
        self.check_range(spec, key, value, number * scale)
        return int(number) if spec.kind == "int" else number * scale

    def number(self, key: str, value: Any, integer: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, value, "must be a number")
        try:
            number = float(value)
        except OverflowError:  # an integer of hundreds of digits
            self.fail(key, _short(value), "out of range; allowed: a finite number")
        if not math.isfinite(number):
            self.fail(key, value, "must be finite")
        if integer and int(value) != value:
            self.fail(key, value, "must be a whole number")
        return number

    def check_range(self, spec: _Key, key: str, raw: Any, si: float) -> None:
        lo_bad = spec.lo is not None and (si <= spec.lo if spec.lo_open else si < spec.lo)
        hi_bad = spec.hi is not None and (si >= spec.hi if spec.hi_open else si > spec.hi)
        if lo_bad or hi_bad:
            unit = (key[len(spec.base) + 1:] if key != spec.base else _DEFAULT_UNIT[spec.kind]) if (
                spec.kind in _UNITS) else ""
            self.fail(key, raw, f"out of range; allowed: {spec.allowed(unit)}")

    def pairs(self, spec: _Key, key: str, value: Any) -> tuple[tuple[float, float], ...]:
        if not isinstance(value, list) or not value:
            self.fail(key, value, "must be a non-empty list of [a, b] pairs")
        # both columns share one unit: lengths for body stations, plain numbers for C_D(Mach)
        scale = _unit_scale(_Key(spec.base, spec.attr, kind=spec.pair_kinds[0]), key)
        out = []
        for item in value:
            if not isinstance(item, list) or len(item) != 2:
                self.fail(key, item, "each entry must be a pair [a, b]")
            a, b = (self.number(key, v) for v in item)
            out.append((a * scale, b * scale))
        return tuple(out)

    def build(self, cls: type, **extra: Any) -> Any:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in self.values.items() if k in names}, **extra)


class _Shown:
    """A value cut short for a message: its ``repr`` is the given text."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def _short(value: Any) -> Any:
    """``value``, or when its ``repr`` is over 60 characters (a 300-digit number, a 300-character
    file name) a stand-in whose ``repr`` is the first 40 and the length."""
    text = repr(value)
    return value if len(text) <= 60 else _Shown(f"{text[:40]}...({len(text)} characters)")


def _suffix_hint(spec: _Key) -> str:
    kind = spec.kind if spec.kind in _UNITS else (spec.pair_kinds[0] if spec.kind == "pairs" else "")
    return "_" + "|".join(_UNITS[kind]) if kind in _UNITS else ""


def _unit_scale(spec: _Key, key: str) -> float:
    if spec.kind not in _UNITS:
        return 1.0
    suffix = key[len(spec.base) + 1 :] if key != spec.base else _DEFAULT_UNIT[spec.kind]
    return _UNITS[spec.kind][suffix]


# ---------------------------------------------------------------------------------------------
# Loading and cross-field validation
# ---------------------------------------------------------------------------------------------


def load_rocket(path: str | Path | None = None, overrides: Mapping[str, Any] | list[str] | None = None) -> Rocket:
    """Read and validate a rocket file (the built-in default ``tvc.toml`` when ``path`` is None).

    ``path`` may also name a built-in rocket (``"active_fins"``). ``overrides`` are
    ``SECTION.FIELD=VALUE`` strings (as the CLI's ``--set``) or a mapping of them, applied to the
    file's tables before validation so that they are checked exactly like the file.
    """
    file = resolve_rocket_path(path)
    if file.suffix.lower() == ".ork":
        raise RocketFileError(f"{file}: an OpenRocket design, not a rocket file; allowed: a rocket TOML file "
                              f"(convert the design with: rocket-env import {file.name!r} -o rocket.toml)")
    try:
        raw = tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise RocketFileError(f"{file}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise RocketFileError(f"{file}: not UTF-8 text (byte {exc.start}); allowed: a UTF-8 TOML file") from None
    except (OSError, RecursionError) as exc:  # unreadable; a nesting too deep for the TOML parser
        raise RocketFileError(f"{file}: cannot be read ({type(exc).__name__}: {exc})") from None
    source = str(file)
    if overrides:
        raw = apply_overrides(raw, overrides, source)
        source += " (with --set overrides)"
    return rocket_from_dict(raw, source=source, base_dir=file.parent)


def builtin_rockets() -> list[str]:
    return sorted(p.stem for p in ROCKETS_DIR.glob("*.toml"))


def resolve_rocket_path(path: str | Path | None) -> Path:
    if path is None:
        return DEFAULT_ROCKET
    p = Path(path)
    builtin = ROCKETS_DIR / (p.name if p.suffix == ".toml" else p.name + ".toml")
    try:
        if p.is_file():
            return p
        if p.parent == Path(".") and builtin.is_file():  # a bare name, not a missing path
            return builtin
    except (OSError, ValueError) as exc:  # a name too long for the file system, a NUL byte
        raise RocketFileError(f"{_short(str(path))!r}: not a usable file name ({exc})") from None
    raise RocketFileError(
        f"{path}: rocket file not found; give a path to a .toml file or a built-in rocket "
        f"({', '.join(builtin_rockets())})"
    )


def merge_overrides(*parts: Mapping[str, Any] | Sequence[str] | None) -> dict[str, Any]:
    """Overrides from several places (each a mapping, or ``SECTION.FIELD=VALUE`` strings as the
    CLI's ``--set``) as one mapping for :func:`apply_overrides`, later parts winning. Values keep
    their types (a mapping's ``False`` stays a bool); strings are parsed when applied."""
    out: dict[str, Any] = {}
    for part in parts:
        if part is None:
            continue
        items = part.items() if isinstance(part, Mapping) else (_split_override(s) for s in part)
        for key, value in items:
            out.pop(key, None)  # a later setting of a key also comes later in the order
            out[key] = value
    return out


def apply_overrides(
    raw: dict[str, Any], overrides: Mapping[str, Any] | list[str], source: str = "--set"
) -> dict[str, Any]:
    """Return a copy of the raw tables with ``SECTION.FIELD=VALUE`` overrides applied.

    ``fins.NAME.FIELD`` or ``fins.INDEX.FIELD`` address one fin set. A key given in another unit
    than the file's replaces it (``--set body.stations_mm=...`` drops ``stations_m``).
    """
    import copy

    out = copy.deepcopy(raw)
    items = overrides.items() if isinstance(overrides, Mapping) else (_split_override(s) for s in overrides)
    for dotted, value in items:
        if isinstance(value, str):
            value = _parse_value(value)
        parts = dotted.split(".")
        if len(parts) == 3 and parts[0] == "fins":
            fins = out.get("fins", [])
            table = _find_fin(fins, parts[1], dotted)
            key = parts[2]
        elif len(parts) == 2 and parts[0] in _SCHEMA and parts[0] not in _ARRAY_SECTIONS:
            table = out.setdefault(parts[0], {})
            key = parts[1]
        else:
            raise RocketFileError(
                f"{source}: --set {dotted}: expected SECTION.FIELD (sections: "
                f"{', '.join(s for s in _SCHEMA if s not in _ARRAY_SECTIONS)}) or fins.NAME.FIELD"
            )
        section = "fins" if parts[0] == "fins" else parts[0]
        spec = next((s for s in _SCHEMA[section] if key in _keys_of(s)), None)
        if spec is not None:
            for other in _keys_of(spec):
                table.pop(other, None)
        table[key] = value
    return out


_ARRAY_SECTIONS = ("fins", "protuberance")  # arrays of tables, not addressed by SECTION.FIELD


def _split_override(text: str) -> tuple[str, str]:
    if "=" not in text:
        raise RocketFileError(f"--set {text!r}: expected SECTION.FIELD=VALUE")
    key, value = text.split("=", 1)
    return key.strip(), value.strip()


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _find_fin(fins: list[dict[str, Any]], ident: str, dotted: str) -> dict[str, Any]:
    if ident.isdigit() and int(ident) < len(fins):
        return fins[int(ident)]
    for i, f in enumerate(fins):
        if _fin_name(f, i) == ident:
            return f
    names = [_fin_name(f, i) for i, f in enumerate(fins)]
    raise RocketFileError(f"--set {dotted}: no fin set {ident!r}; fin sets are {names}")


def rocket_from_dict(raw: Mapping[str, Any], source: str = "<dict>", base_dir: Path | None = None,
                     motor: Motor | None = None) -> Rocket:
    """Validate the raw TOML tables of a rocket file and build the typed :class:`Rocket`.

    ``motor``: a motor already read (e.g. one entry of a multi-motor library); ``[motor] file``
    then only names it and is not read.
    """
    for section in raw:
        if section not in _SCHEMA:
            raise RocketFileError(
                f"{source}: [{section}]: unknown section; allowed: {', '.join(_SCHEMA)}"
            )

    def table(name: str, required: bool = False) -> Mapping[str, Any]:
        t = raw.get(name)
        if t is None:
            if required:
                raise RocketFileError(f"{source}: [{name}]: required section is missing")
            return {}
        if not isinstance(t, Mapping):
            raise RocketFileError(f"{source}: [{name}] = {t!r}: must be a table")
        return t

    name = _Reader(source, "rocket", table("rocket")).values.get("name", Path(source).stem)
    body = _body(_Reader(source, "body", table("body", True)))
    mass = _mass(_Reader(source, "mass", table("mass", True)), body)
    fins_raw = raw.get("fins", [])
    if not isinstance(fins_raw, list) or not all(isinstance(f, Mapping) for f in fins_raw):
        raise RocketFileError(f"{source}: fins = {_short(fins_raw)!r}: must be an array of tables [[fins]]")
    fins = tuple(
        _fins(_Reader(source, "fins", f, label=f"fins.{_fin_name(f, i)}"), body, i) for i, f in enumerate(fins_raw)
    )
    if len({f.name for f in fins}) != len(fins):
        raise RocketFileError(f"{source}: [[fins]] name: fin-set names must be unique, got {[f.name for f in fins]}")
    motor_cfg = _motor(_Reader(source, "motor", table("motor", True)), body, base_dir, motor)
    actuator = _actuator(_Reader(source, "actuator", table("actuator")), fins)
    aero = _aero(_Reader(source, "aero", table("aero")))
    protuberances = _protuberances(source, raw.get("protuberance", []), body)
    env = _Reader(source, "environment", table("environment")).build(Environment)
    sim = _simulation(_Reader(source, "simulation", table("simulation")))
    ctrl = _controller(_Reader(source, "controller", table("controller")))
    return Rocket(
        name=name, body=body, fins=fins, mass=mass, motor=motor_cfg, actuator=actuator, aero=aero,
        environment=env, simulation=sim, controller=ctrl, source=source, protuberances=protuberances,
    )


def _protuberances(source: str, raw: Any, body: Body) -> tuple[Protuberance, ...]:
    """The ``[[protuberance]]`` tables: launch lugs and rail buttons on the body."""
    if not isinstance(raw, list) or not all(isinstance(t, Mapping) for t in raw):
        raise RocketFileError(f"{source}: protuberance = {_short(raw)!r}: must be an array of tables "
                              "[[protuberance]]")
    out = []
    for i, t in enumerate(raw):
        name = t.get("name") if isinstance(t.get("name"), str) and t.get("name") else f"protuberance{i}"
        r = _Reader(source, "protuberance", t, label=f"protuberance.{name}")
        v = r.values
        v["name"] = name
        v.setdefault("count", 1)
        v.setdefault("inner_diameter_m", 0.0)
        if v["kind"] == "rail_button" and v["inner_diameter_m"] != 0.0:
            r.fail("inner_diameter", v["inner_diameter_m"], "a rail button has no bore; allowed: 0")
        if v["inner_diameter_m"] >= v["outer_diameter_m"]:
            r.fail("inner_diameter", v["inner_diameter_m"],
                   f"out of range; allowed: 0 <= inner < outer diameter ({v['outer_diameter_m']:g} m)")
        if v["station_m"] + v["length_m"] > body.length_m + 1e-9 and v["kind"] == "launch_lug":
            r.fail("station", v["station_m"], f"out of range; allowed: the lug on the body, station + length "
                   f"<= {body.length_m:g} m")
        if v["station_m"] > body.length_m:
            r.fail("station", v["station_m"], f"out of range; allowed: 0 <= station <= {body.length_m:g} m")
        out.append(r.build(Protuberance))
    return tuple(out)


def _body(r: _Reader) -> Body:
    stations = r.values["stations_m"]
    key = next(k for s in _SCHEMA["body"] if s.base == "stations" for k in _keys_of(s) if k in r.table)
    x_prev = 0.0
    for (x, d), written in zip(stations, r.table[key], strict=True):
        if x <= x_prev:
            r.fail(key, written, f"stations must have strictly increasing x > 0 (previous x = {x_prev:g} m)")
        if d <= 0.0:
            r.fail(key, written, "diameter must be > 0")
        x_prev = x
    shape, param = r.values["nose_shape"], r.values.get("nose_parameter")
    if param is not None:
        lo, hi = NOSE_PARAMETER_RANGE[shape]
        if not lo <= param <= hi or (shape == "power" and param <= 0.0):
            r.fail("nose_parameter", param, f"out of range for a {shape} nose; allowed: "
                   f"{'0 < p' if shape == 'power' else f'{lo:g} <= p'} <= {hi:.4g}")
    body = Body(nose_shape=shape, stations_m=stations, nose_parameter=param)
    r.check(validate.check_body, "body", stations)
    return body


def _mass(r: _Reader, body: Body) -> MassProperties:
    v = r.values
    v.setdefault("burnout_kg", v["liftoff_kg"])
    v.setdefault("iy_burnout_kg_m2", v["iy_liftoff_kg_m2"])
    v.setdefault("cg_burnout_m", v["cg_liftoff_m"])
    if v["burnout_kg"] > v["liftoff_kg"]:
        r.fail("burnout_kg", v["burnout_kg"], f"must be <= liftoff_kg ({v['liftoff_kg']:g} kg)")
    for key in ("cg_liftoff_m", "cg_burnout_m"):
        if not 0.0 < v[key] < body.length_m:
            r.fail(key, v[key], f"CG must lie inside the body, 0 < x_cg < {body.length_m:g} m")
    for key, kg in (("iy_liftoff_kg_m2", v["liftoff_kg"]), ("iy_burnout_kg_m2", v["burnout_kg"])):
        r.check(validate.check_inertia, key, v[key], kg, body.length_m, body.max_diameter_m)
    return r.build(MassProperties)


def _fin_name(table: Any, index: int) -> str:
    """A fin set's name: its ``name`` key, or ``fins<index>`` (also how ``--set fins.NAME.FIELD`` finds it)."""
    name = table.get("name") if isinstance(table, Mapping) else None
    return name if isinstance(name, str) and name else f"fins{index}"


def _fins(r: _Reader, body: Body, index: int) -> FinSet:
    v = r.values
    v.setdefault("name", f"fins{index}")
    v.setdefault("thickness_m", 0.003)
    v.setdefault("count", 4)
    v.setdefault("attached", True)
    if v["root_le_m"] + v["root_chord_m"] > body.length_m + 1e-9:
        r.fail("root_chord", v["root_chord_m"], f"root LE + root chord must be <= body length {body.length_m:g} m")
    if v["tip_le_offset_m"] + v["tip_chord_m"] <= 0.0:
        r.fail("tip_le_offset", v["tip_le_offset_m"], "tip trailing edge must lie aft of the root LE")
    if body.radius_at(v["root_le_m"] + 0.5 * v["root_chord_m"]) <= 0.0:
        r.fail("root_le", v["root_le_m"], "fin root must sit on the body")
    r.check(validate.check_fin, "fin", v, body.nose_length_m, body.length_m, body.max_diameter_m)
    return r.build(FinSet)


def _motor(r: _Reader, body: Body, base_dir: Path | None, given: Motor | None = None) -> MotorConfig:
    v = r.values
    try:
        motor, problem = (given if given is not None else load_motor(v["file"], base_dir=base_dir)), ""
    except MotorFileError as exc:
        motor, problem = None, str(exc)
    if problem:  # outside the except block, so the error is not chained to the reader's
        r.fail("file", _short(v["file"]), problem)
    assert motor is not None  # problem is empty only when load_motor returned a Motor
    v.setdefault("mount_m", body.length_m)
    v.setdefault("thrust_scale", 1.0)
    if not body.nose_length_m <= v["mount_m"] <= body.length_m + 1e-9:
        r.fail("mount", v["mount_m"], f"out of range; allowed: a motor mount inside the body behind the nose, "
               f"{body.nose_length_m:g} m <= x_t <= {body.length_m:g} m")
    thrust_max = validate.PLAUSIBLE["thrust_n"][1]
    if motor.peak_thrust_n * v["thrust_scale"] > thrust_max:
        r.fail("thrust_scale", v["thrust_scale"], f"out of range; allowed: peak thrust x thrust_scale <= "
               f"{thrust_max:g} N (the motor peaks at {motor.peak_thrust_n:g} N)")
    return MotorConfig(
        motor=motor, mount_m=v["mount_m"], thrust_scale=v["thrust_scale"],
        ignition_delay_s=v.get("ignition_delay_s", 0.0),
    )


def _actuator(r: _Reader, fins: tuple[FinSet, ...]) -> Actuator:
    v = r.values
    kind = v.get("kind", "none")
    defaults = {
        "max_angle_rad": math.radians(10.0 if kind == "tvc" else 30.0),
        "reduction": 5.0 if kind == "tvc" else 1.0,
        "servo_resolution_rad": math.radians(1.0),
        "servo_period_s": 0.02,
        "servo_compensation": 2.1 if kind == "tvc" else 1.45,
        "misalignment_rad": 0.0,
    }
    for key, val in defaults.items():
        v.setdefault(key, val)
    v["kind"] = kind
    n_control = sum(f.role == "control" for f in fins)
    if kind == "fin" and n_control != 1:
        r.fail("kind", kind, f"'fin' needs exactly one [[fins]] set with role = 'control' (found {n_control})")
    if kind != "fin" and n_control:
        r.fail("kind", kind, "a control fin set needs kind = 'fin'")
    if v["max_angle_rad"] * v["reduction"] > math.pi:
        r.fail("reduction", v["reduction"], "max_angle x reduction must be <= 180 deg of servo travel")
    return r.build(Actuator)


def _aero(r: _Reader) -> Aero:
    v = r.values
    if "cd0" in v and "cd_mach" in v:
        r.fail("cd_mach", v["cd_mach"], "give either cd0 or cd_mach, not both")
    table = v.get("cd_mach")
    if table is not None:
        m_prev = -1.0
        for mach, cd in table:
            if mach <= m_prev or mach < 0.0 or not 0.0 < cd < 5.0:
                r.fail("cd_mach", [mach, cd], "rows are [Mach, C_D] with Mach >= 0 increasing and 0 < C_D < 5")
            m_prev = mach
    return r.build(Aero)


def _simulation(r: _Reader) -> Simulation:
    sim = r.build(Simulation)
    ratio = sim.controller_dt_s / sim.physics_dt_s
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        r.fail(
            "controller_dt_s", sim.controller_dt_s,
            f"must be a whole multiple of physics_dt_s ({sim.physics_dt_s:g} s)",
        )
    return sim


def _controller(r: _Reader) -> ControllerConfig:
    cfg = r.build(ControllerConfig)
    try:
        parse_setpoint(cfg.setpoint)
    except ValueError as exc:
        r.fail("setpoint", cfg.setpoint, str(exc))
    return cfg


# ---------------------------------------------------------------------------------------------
# Setpoint programs (S0-CTRL-1), written in degrees at the edge
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Setpoint:
    """Pitch setpoint program (S0-CTRL-1): ``zero``, ``step`` (rad) or ``ramp`` (rad/s) from ``t_s``."""

    kind: str = "zero"
    value: float = 0.0
    t_s: float = 0.0

    def at(self, t_s: Any) -> Any:
        """θ_sp (rad) at time ``t_s`` (s, scalar or array); zero before the input time."""
        import numpy as np

        t = np.asarray(t_s, dtype=float)
        on = t >= self.t_s
        if self.kind == "step":
            out = np.where(on, self.value, 0.0)
        elif self.kind == "ramp":
            out = np.where(on, self.value * (t - self.t_s), 0.0)
        else:
            out = np.zeros_like(t)
        return float(out) if out.ndim == 0 else out

    def describe(self) -> str:
        if self.kind == "zero":
            return "zero"
        unit = "deg" if self.kind == "step" else "deg/s"
        return f"{self.kind} {math.degrees(self.value):g} {unit} at {self.t_s:g} s"


def parse_setpoint(text: str) -> Setpoint:
    """Parse ``zero``, ``step:DEG@T`` or ``ramp:DEG_PER_S@T`` (degrees at the edge, radians inside).

    The input time ``@T`` (s since launch) is required: a step or ramp from launch is ``@0``. A step
    is at most 180 deg, a ramp at most 573 deg/s (10 rad/s), the time 0 to 10^4 s.
    """
    s = text.strip().lower()
    if s in ("zero", "0", ""):
        return Setpoint()
    kind, _, rest = s.partition(":")
    if kind not in ("step", "ramp") or not rest:
        raise ValueError("setpoint must be 'zero', 'step:DEG@T' or 'ramp:DEG_PER_S@T' (e.g. step:10@0.5)")
    amount, at, when = rest.partition("@")
    if not at or not when.strip():
        unit = "DEG" if kind == "step" else "DEG_PER_S"
        raise ValueError(f"setpoint {text!r}: the input time @T is missing; allowed: '{kind}:{unit}@T' with T in s "
                         f"(e.g. {kind}:10@0.5, @0 from launch)")
    try:
        value = math.radians(float(amount))
        t_s = float(when)
    except ValueError:
        raise ValueError(f"setpoint {text!r}: amount and time must be numbers (e.g. step:10@0.5)") from None
    top = math.pi if kind == "step" else 10.0
    if not (math.isfinite(value) and math.isfinite(t_s)) or not 0.0 <= t_s <= 1e4 or abs(value) > top:
        raise ValueError(f"setpoint {text!r}: out of range; allowed: an amount of at most "
                         f"{math.degrees(top):.4g} {'deg' if kind == 'step' else 'deg/s'} and a time in [0, 10000] s")
    return Setpoint(kind=kind, value=value, t_s=t_s)


def find_data_file(name: str | Path, folder: Path) -> Path | None:
    """``name`` itself when it is a file, else the built-in ``folder/NAME.toml`` (``name`` a bare
    name, with or without ``.toml``), else None: how ``--scenarios`` and ``--dispersion`` find a set."""
    p = Path(name)
    if p.is_file():
        return p
    builtin = folder / (p.name if p.suffix == ".toml" else p.name + ".toml")
    return builtin if p.parent == Path(".") and builtin.is_file() else None


def rocket_digest(rocket: Rocket) -> str:
    """A short stable digest (16 hex digits) of everything a rocket flies with: the physics,
    the motor curve, the actuator, environment, clock and controller settings (not the file name
    it came from). Checkpoints and sweep manifests compare it, so that a resumed job never mixes
    results of two different rockets."""
    import dataclasses

    from rocket_env.jsonio import digest

    raw = dataclasses.asdict(rocket)
    raw.pop("source", None)
    raw["motor"]["motor"].pop("source", None)
    return digest(raw)


def with_changes(rocket: Rocket, **sections: Mapping[str, Any]) -> Rocket:
    """Copy of ``rocket`` with fields of its sections replaced (already SI), e.g.
    ``with_changes(r, environment={"wind_speed_m_s": 0.0})``. Values are not re-validated."""
    changes: dict[str, Any] = {}
    for name, values in sections.items():
        changes[name] = replace(getattr(rocket, name), **values)
    return replace(rocket, **changes)


__all__ = [
    "DATA_DIR", "ROCKETS_DIR", "resolve_rocket_path",
    "NOSE_PARAMETER_DEFAULT", "NOSE_PARAMETER_RANGE", "NOSE_SHAPES", "nose_radius",
    "AERO_MODELS", "Actuator", "Aero", "Body", "PROTUBERANCE_KINDS", "Protuberance",
    "ControllerConfig", "DEFAULT_ROCKET", "Environment", "FinSet",
    "MassProperties", "MotorConfig", "Rocket", "RocketFileError", "Setpoint", "Simulation",
    "apply_overrides", "builtin_rockets", "find_data_file", "load_rocket", "merge_overrides", "parse_setpoint",
    "radius_profile", "rocket_digest", "rocket_from_dict",
    "with_changes",
]
