"""Dispersion sets: the Monte-Carlo spread of a flight that ``rocket-env sweep`` flies N times.

A dispersion file (TOML; degrees at this edge, like rocket and scenario files: ``misalignment_deg`` is
read and checked in degrees, its errors in degrees, and kept in radians) gives each dispersed quantity
a distribution; what it does not name flies the rocket file's value. The keys are exactly these
(:data:`FILE_KEYS`; any other is refused)::

    name = "default"
    description = "what a builder should expect of a real flight"
    wind_speed_m_s = { uniform = [0.0, 5.0] }   # mean wind speed (m/s)
    wind_direction = "random"                   # downrange (+Z, default), uprange, or random sign
    gust_sd_m_s = { uniform = [0.0, 0.3] }
    mass_scale = { normal = [1.0, 0.02] }       # [mean, sd]
    inertia_scale = { normal = [1.0, 0.05] }
    cg_offset_m = { normal = [0.0, 0.005] }
    misalignment_deg = { normal = [0.0, 1.0] }
    thrust_scale = { normal = [1.0, 0.03] }
    ignition_delay_offset_s = { uniform = [0.0, 0.1] }
    servo_compensation_scale = { normal = [1.0, 0.1] }

A value is a number (fixed: nothing is drawn), ``{ normal = [mean, sd] }`` or
``{ uniform = [low, high] }``. The knobs shared with the env's randomisation (mass, inertia, CG,
thrust, misalignment, servo speed) change the parameter row exactly as a task's ``randomize`` does
(:func:`rocket_env.envs.task.apply_knob`: scales multiply, offsets add, the misalignment replaces the
rocket file's); ``ignition_delay_offset_s`` adds to the motor's ignition delay; the wind blows at the
drawn speed toward +Z (``downrange``), -Z (``uprange``) or either with probability 1/2
(``random``). Every drawn value is held to the plausible range of the rocket
(:func:`rocket_env.envs.task.randomize_limits`, :data:`rocket_env.validate.PLAUSIBLE`): a uniform
range or a normal's mean outside it is refused; a normal's draws are held to mean +- 4 sd and to that
range (clipped to the edge: the inertia's range is taken at the lowest mass drawn).

Flight i's numbers come from its own Generator, ``default_rng(SeedSequence(seed, spawn_key=(i,)))``,
in :data:`DISPERSED` order (one draw per random knob), then the wind sign (``random``), then its
gust sequence (one standard normal per gust period x the drawn gust SD, when that is > 0): a flight
is the same whichever batch, chunk or machine flies it.

The built-in sets live in ``rocket_env/data/dispersions/`` (``default``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import Rocket, find_data_file
from rocket_env.envs.task import KNOB_COLUMNS, apply_knob, randomize_limits
from rocket_env.physics.params import P_GUST_PERIOD, P_IGN_DELAY, P_WIND, PARAM_NAMES
from rocket_env.validate import PLAUSIBLE, error, one_of

DISPERSIONS_DIR = Path(__file__).resolve().parents[1] / "data" / "dispersions"  # the built-in sets
# the dispersed quantities, in the order each flight draws them (SI names: the file's _deg keys become _rad)
DISPERSED = ("wind_speed_m_s", "gust_sd_m_s", "mass_scale", "inertia_scale", "cg_offset_m", "misalignment_rad",
             "thrust_scale", "ignition_delay_offset_s", "servo_compensation_scale")
WIND_DIRECTIONS = ("downrange", "uprange", "random")
# the dispersed quantities that are the env's randomisation knobs (applied by apply_knob)
_KNOBS = tuple(k for k in DISPERSED if k in KNOB_COLUMNS)
# the keys a file may hold (the documented ones: degrees at the edge, so misalignment_deg, not _rad)
FILE_KEYS = ("name", "description", "wind_direction",
             *(k[:-4] + "_deg" if k.endswith("_rad") else k for k in DISPERSED))
_KINDS = ("normal", "uniform")
NORMAL_TAIL_SD = 4.0  # a normal's draws are held to mean +- 4 sd (a 6e-5 tail), then to the plausible range


@dataclass(frozen=True)
class Distribution:
    """One dispersed quantity: ``fixed`` (a), ``normal`` (a = mean, b = sd) or ``uniform`` (a = low,
    b = high), drawn values held to [lo, hi] (SI units)."""

    kind: str
    a: float
    b: float
    lo: float
    hi: float

    @property
    def random(self) -> bool:
        """Whether a flight draws a number for it (a fixed value or a zero spread draws nothing)."""
        if self.kind == "normal":
            return self.b > 0.0
        return self.kind == "uniform" and self.b > self.a

    @property
    def lowest(self) -> float:
        """The lowest value drawn: a normal's draws are held to mean +- 4 sd and to [lo, hi]."""
        return max(self.a - NORMAL_TAIL_SD * self.b, self.lo) if self.kind == "normal" else self.a

    @property
    def highest(self) -> float:
        """The highest value drawn (see :attr:`lowest`)."""
        if self.kind == "normal":
            return min(self.a + NORMAL_TAIL_SD * self.b, self.hi)
        return self.b if self.kind == "uniform" else self.a

    def draw(self, rng: np.random.Generator) -> float:
        """One value from ``rng`` (nothing drawn when not :attr:`random`)."""
        if not self.random:
            return self.a
        if self.kind == "normal":
            return min(max(float(rng.normal(self.a, self.b)), self.lowest), self.highest)
        return float(rng.uniform(self.a, self.b))

    def as_dict(self) -> dict[str, Any]:
        if self.kind == "fixed":
            return {"fixed": self.a}
        return {self.kind: [self.a, self.b]}


@dataclass
class Dispersion:
    """A validated dispersion set for one rocket (module docstring); ``source``: its file."""

    name: str
    rocket: Rocket = field(repr=False)
    knobs: dict[str, Distribution]  # by DISPERSED name, in DISPERSED order; absent: the rocket file's value
    wind_direction: str = "downrange"
    description: str = ""
    source: str = "<code>"

    def describe(self) -> dict[str, Any]:
        """The set as plain data (what a sweep's manifest records and compares on resume)."""
        return {"name": self.name, "wind_direction": self.wind_direction,
                "knobs": {k: d.as_dict() for k, d in self.knobs.items()}}

    def draw(self, seed: int, flights: range, gust_samples: int, base: np.ndarray) -> FlightDraws:
        """The draws of flights ``flights`` (indices into the sweep) of a sweep seeded ``seed``.

        Parameters
        ----------
        seed : the sweep's seed (flight i draws from ``SeedSequence(seed, spawn_key=(i,))``)
        flights : the flights' indices
        gust_samples : gust values per flight (one per gust period, with margin)
        base : (N_PARAMS,) the rocket's parameter row

        Returns
        -------
        FlightDraws
        """
        n = len(flights)
        values = {k: np.empty(n) for k in self.knobs}
        sign = np.ones(n)
        gusts = np.zeros((n, gust_samples))
        fixed_sign = -1.0 if self.wind_direction == "uprange" else 1.0
        gust_sd0 = float(self.rocket.environment.gust_sd_m_s)  # when the set does not disperse it
        for j, i in enumerate(flights):
            rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(i),)))
            for k, d in self.knobs.items():
                values[k][j] = d.draw(rng)
            sign[j] = (1.0 if rng.random() < 0.5 else -1.0) if self.wind_direction == "random" else fixed_sign
            sd = values["gust_sd_m_s"][j] if "gust_sd_m_s" in values else gust_sd0
            if sd > 0.0:
                gusts[j] = rng.standard_normal(gust_samples) * sd
        p = np.tile(base, (n, 1))
        for k in _KNOBS:
            if k in values:
                apply_knob(p, k, values[k])
        speed = values.get("wind_speed_m_s", np.full(n, abs(float(self.rocket.environment.wind_speed_m_s))))
        if "wind_speed_m_s" in values or self.wind_direction != "downrange":
            p[:, P_WIND] = speed * sign
        if "ignition_delay_offset_s" in values:
            p[:, P_IGN_DELAY] += values["ignition_delay_offset_s"]
        drawn = dict(values)
        drawn["wind_m_s"] = p[:, P_WIND].copy()  # signed: toward +Z is positive
        return FlightDraws(params=p, gusts=gusts, drawn=drawn)


@dataclass
class FlightDraws:
    """What a batch of dispersed flights flies: parameter rows (n, N_PARAMS), gust sequences (n, K)
    m/s, and the drawn values by name (n,) each (SI; ``wind_m_s`` signed)."""

    params: np.ndarray
    gusts: np.ndarray
    drawn: dict[str, np.ndarray]

    def param_columns(self, base: np.ndarray) -> dict[str, np.ndarray]:
        """The parameter columns that differ from ``base`` in some row, by name (for
        :func:`rocket_env.sim.simulate`'s ``params``)."""
        changed = np.flatnonzero(np.any(self.params != base[None, :], axis=0))
        return {PARAM_NAMES[c]: self.params[:, c].copy() for c in changed if c != P_GUST_PERIOD}


def knob_limits(rocket: Rocket, mass_scale_low: float | None = None) -> dict[str, tuple[float, float]]:
    """The range every drawn value of ``rocket`` is held to, by :data:`DISPERSED` name
    (``mass_scale_low``: the lowest mass scale drawn, which bounds the inertia scale)."""
    lim = randomize_limits(rocket, mass_scale_low)
    out = {k: lim[k] for k in _KNOBS}
    out["wind_speed_m_s"] = (0.0, PLAUSIBLE["wind_speed_m_s"][1])
    out["gust_sd_m_s"] = PLAUSIBLE["gust_sd_m_s"]
    out["ignition_delay_offset_s"] = (-float(rocket.motor.ignition_delay_s), 10.0)
    return {k: out[k] for k in DISPERSED}


def _number(where: str, value: Any, allowed: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise error(where, value, allowed, style="plain")
    return float(value)


def _distribution(where: str, value: Any, lo: float, hi: float) -> Distribution:
    """A distribution read from its file value and held to [lo, hi], both in the key's unit (degrees for
    a ``_deg`` key); one-line errors name ``where`` and show the value as written."""
    span = f"[{lo + 0.0:.6g}, {hi + 0.0:.6g}]"  # + 0.0: a -0 edge prints as 0
    shapes = "a number, { normal = [mean, sd] } or { uniform = [low, high] }"
    if not isinstance(value, Mapping):
        v = _number(where, value, shapes)
        if not lo <= v <= hi:
            raise error(where, value, f"a value in {span}", style="plain")
        return Distribution("fixed", v, v, lo, hi)
    if len(value) != 1 or next(iter(value)) not in _KINDS:
        raise error(where, dict(value), shapes, style="plain")
    kind, pair = next(iter(value.items()))
    if not isinstance(pair, list) or len(pair) != 2:
        raise error(f"{where}.{kind}", pair, "two numbers, " + ("[mean, sd]" if kind == "normal" else "[low, high]"),
                    style="plain")
    a, b = (_number(f"{where}.{kind}", x, "finite numbers") for x in pair)
    if kind == "normal":
        if b < 0.0:
            raise error(f"{where}.normal sd", b, "a number >= 0", style="plain")
        if not lo <= a <= hi:
            raise error(f"{where}.normal mean", a, f"a mean in {span} (draws are clipped to it)", style="plain")
    else:
        if not (lo <= a <= b <= hi):
            raise error(f"{where}.uniform", [a, b], f"low <= high, both in {span}", style="plain")
    return Distribution(kind, a, b, lo, hi)


def dispersion_from_dict(raw: Mapping[str, Any], rocket: Rocket, source: str = "<dict>") -> Dispersion:
    """Validate a parsed dispersion file for ``rocket`` (module docstring)."""
    si = dict(raw)
    unknown = [k for k in si if k not in FILE_KEYS]
    if unknown:
        raise ValueError(f"{source}: unknown key {unknown[0]!r}; allowed: {', '.join(FILE_KEYS)}")
    knobs: dict[str, Distribution] = {}
    if "mass_scale" in si:  # first: its lowest draw bounds the inertia scale
        knobs["mass_scale"] = _distribution(f"{source}: mass_scale", si["mass_scale"],
                                            *knob_limits(rocket)["mass_scale"])
    limits = knob_limits(rocket, knobs["mass_scale"].lowest if knobs else 1.0)
    for key in DISPERSED:
        if key == "mass_scale":
            continue
        if key.endswith("_rad"):  # read and checked in degrees (the file's unit), kept in radians
            shown = key[:-4] + "_deg"
            if shown in si:
                lo, hi = limits[key]
                d = _distribution(f"{source}: {shown}", si[shown], math.degrees(lo), math.degrees(hi))
                knobs[key] = Distribution(d.kind, math.radians(d.a), math.radians(d.b), lo, hi)
        elif key in si:
            knobs[key] = _distribution(f"{source}: {key}", si[key], *limits[key])
    knobs = {k: knobs[k] for k in DISPERSED if k in knobs}
    direction = one_of(f"{source}: wind_direction", si.get("wind_direction", "downrange"), WIND_DIRECTIONS,
                       style="plain")
    return Dispersion(name=str(si.get("name", Path(source).stem)), rocket=rocket, knobs=knobs,
                      wind_direction=str(direction), description=str(si.get("description", "")), source=source)


def dispersion_path(name: str | Path) -> Path:
    """The dispersion file that ``--dispersion NAME`` names: a file, else a built-in set's name
    (with or without ``.toml``); a one-line ValueError names the built-in sets when there is none."""
    found = find_data_file(name, DISPERSIONS_DIR)
    if found is not None:
        return found
    known = ", ".join(sorted(q.stem for q in DISPERSIONS_DIR.glob("*.toml")))
    raise ValueError(f"--dispersion {name}: not a file nor a built-in set; allowed: a TOML file or {known}")


def load_dispersion(name: str | Path, rocket: Rocket) -> Dispersion:
    """Read a dispersion file, or a built-in set by name (:func:`dispersion_path`), for ``rocket``."""
    p = dispersion_path(name)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: cannot read it ({exc.__class__.__name__}: {exc})") from None
    return dispersion_from_dict(raw, rocket, source=str(p))


__all__ = ["DISPERSED", "DISPERSIONS_DIR", "FILE_KEYS", "WIND_DIRECTIONS", "Dispersion", "Distribution", "FlightDraws",
           "dispersion_from_dict", "dispersion_path", "knob_limits", "load_dispersion"]
