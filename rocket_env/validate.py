"""Input validators: each checks one value and returns it normalised, or raises a one-line
ValueError naming the field, the value and what is allowed.

The message is ``"NAME = VALUE: REASON; allowed: ALLOWED"`` (``style="reason"``, the default), e.g.
``"tau_s = 0.0: out of range; allowed: a finite number > 0"``. Modules whose messages have always
left the reason out keep their wording with ``style="plain"`` (``"NAME = VALUE; allowed: ..."``)
or ``style="colon"`` (``"NAME = VALUE: allowed: ..."``, the linear package). ``allowed`` replaces
the default description of what is allowed (to add a unit, say). ``name`` is free text: put the
context in it (``"kalman_params: tau_s"``, ``"config.toml: [run] n_envs"``).

A number is a real Python or numpy number (or a 0-d numpy array of one), never a bool or a
string. A base module: it imports nothing of the project.

The physical plausibility limits (:data:`PLAUSIBLE`, :func:`plausible`, :func:`check_body`,
:func:`check_cg`, :func:`check_inertia`, :func:`check_fin`) live here too, so that the rocket and
motor readers, ``--set`` overrides, env kwargs and randomisation ranges all hold a rocket to the same
bounds.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from typing import Any, Literal, TypeVar

Style = Literal["reason", "plain", "colon"]
STYLES = ("reason", "plain", "colon")

T = TypeVar("T")


def error(name: str, value: Any, allowed: str, reason: str | None = None, style: Style = "reason") -> ValueError:
    """The ValueError for a bad ``value`` of field ``name`` (to raise; for checks no validator covers).

    Parameters
    ----------
    name
        The field, with any context (``"bounds for kp"``).
    value
        The bad value, written with ``repr``.
    allowed
        What is allowed, in words.
    reason
        What is wrong with it (``"out of range"``), written with ``style="reason"``.
    style
        ``"reason"``: ``NAME = VALUE: REASON; allowed: ALLOWED`` (no reason: ``NAME = VALUE; allowed:
        ...``); ``"plain"``: ``NAME = VALUE; allowed: ALLOWED``; ``"colon"``: ``NAME = VALUE:
        allowed: ALLOWED``.

    Returns
    -------
    ValueError
        With the one-line message.
    """
    if style not in STYLES:
        raise ValueError(f"style = {style!r}; allowed: {', '.join(STYLES)}")
    head = f"{name} = {value!r}"
    if style == "reason" and reason:
        return ValueError(f"{head}: {reason}; allowed: {allowed}")
    return ValueError(f"{head}{': ' if style == 'colon' else '; '}allowed: {allowed}")


def _dtype_kind(value: Any) -> str:
    """The numpy dtype kind of a numpy scalar or 0-d array ("b", "i", "u", "f", ...), else ""."""
    if getattr(value, "ndim", None) != 0:
        return ""
    return str(getattr(getattr(value, "dtype", None), "kind", ""))


def _number(value: Any) -> float | None:
    """``value`` as a float if it is a real number (not a bool), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Real):  # int, float, numpy integers and floats (numpy bools are not Real)
        return float(value)
    if _dtype_kind(value) in ("i", "u", "f"):
        return float(value)  # a 0-d numpy array
    return None


def _bound_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return ""


def in_range(name: str, value: Any, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
             hi_open: bool = False, allowed: str | None = None, style: Style = "reason") -> float:
    """A finite number within [``lo``, ``hi``] (either end open with ``lo_open``/``hi_open``; None: no bound).

    Parameters
    ----------
    name, value
        The field and its value.
    lo, hi
        The bounds (None: unbounded on that side).
    lo_open, hi_open
        Exclude the bound itself.
    allowed, style
        See :func:`error`; by default ``allowed`` is e.g. ``"a finite number in (0, 1]"``.

    Returns
    -------
    float
        ``value`` as a float.
    """
    bounds = _bound_text(lo, hi, lo_open, hi_open)
    text = allowed if allowed is not None else "a finite number" + (f" {bounds}" if bounds else "")
    v = _number(value)
    if v is None:
        raise error(name, value, text, "not a number", style)
    if not math.isfinite(v):
        raise error(name, value, text, "not finite", style)
    if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and (v >= hi if hi_open else v > hi)):
        raise error(name, value, text, "out of range", style)
    return v


def finite(name: str, value: Any, *, allowed: str | None = None, style: Style = "reason") -> float:
    """A finite number, as a float (see :func:`in_range`)."""
    return in_range(name, value, allowed=allowed, style=style)


def positive(name: str, value: Any, *, below: float | None = None, allowed: str | None = None,
             style: Style = "reason") -> float:
    """A finite number > 0 (and < ``below`` when given), as a float; by default ``allowed`` is
    ``"a finite number > 0"`` or ``"a finite number > 0 and < BELOW"`` (see :func:`in_range`)."""
    text = allowed if allowed is not None else "a finite number > 0" + ("" if below is None else f" and < {below:g}")
    return in_range(name, value, 0.0, below, lo_open=True, hi_open=True, allowed=text, style=style)


def nonnegative(name: str, value: Any, *, allowed: str | None = None, style: Style = "reason") -> float:
    """A finite number >= 0, as a float (see :func:`in_range`)."""
    return in_range(name, value, 0.0, allowed=allowed, style=style)


def integer(name: str, value: Any, lo: int | None = None, hi: int | None = None, *, allowed: str | None = None,
            style: Style = "reason") -> int:
    """A Python or numpy integer (not a bool, not an integral float) in [``lo``, ``hi``], as an int.

    By default ``allowed`` is ``"an integer"``, ``"an integer >= LO"``, ``"an integer <= HI"`` or
    ``"an integer in [LO, HI]"``; see :func:`error` for ``style``.
    """
    bounds = _bound_text(lo, hi, False, False)
    text = allowed if allowed is not None else "an integer" + (f" {bounds}" if bounds else "")
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise error(name, value, text, "not an integer", style)
    number = int(value)  # exact for any Integral; numbers.Integral itself declares no comparison operators
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        raise error(name, value, text, "out of range", style)
    return number


def boolean(name: str, value: Any, *, allowed: str | None = None, style: Style = "reason") -> bool:
    """A bool (Python or numpy), as a bool; 0/1 and strings are not. ``allowed`` defaults to
    ``"true or false"``."""
    if not (isinstance(value, bool) or _dtype_kind(value) == "b"):
        raise error(name, value, allowed if allowed is not None else "true or false", "not a bool", style)
    return bool(value)


def one_of(name: str, value: T, options: Iterable[Any], *, allowed: str | None = None,
           style: Style = "reason") -> T:
    """``value`` if it equals one of ``options``; by default ``allowed`` lists them, comma-separated."""
    opts = tuple(options)
    try:
        ok = any(value == o for o in opts)
    except (TypeError, ValueError):  # e.g. an array compared with a string
        ok = False
    if not ok:
        raise error(name, value, allowed if allowed is not None else ", ".join(str(o) for o in opts),
                    "not one of the options", style)
    return value


def number_or_range(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, *,
                    style: Style = "reason") -> tuple[float, float]:
    """A fixed number or a (low, high) pair, finite, low <= high, inside [``lo``, ``hi``]:
    returned as (low, high) floats (a number ``v`` as (v, v)).

    The messages say what is allowed at the step that failed: ``"a number or a (low, high) pair"``,
    ``"finite numbers with low <= high"``, ``"values in [LO, HI]"``; see :func:`error` for ``style``.
    """
    v = _number(value)
    if v is not None:
        low = high = v
    else:
        try:
            low, high = (_float_item(x) for x in value)
        except (TypeError, ValueError):
            raise error(name, value, "a number or a (low, high) pair", "not a number or pair", style) from None
    if not (math.isfinite(low) and math.isfinite(high)) or low > high:
        raise error(name, value, "finite numbers with low <= high", "not finite or low > high", style)
    if low < lo or high > hi:
        raise error(name, value, f"values in [{lo:g}, {hi:g}]", "out of range", style)
    return low, high


def _float_item(x: Any) -> float:
    v = _number(x)
    if v is None:
        raise TypeError("not a number")
    return v




# ---------------------------------------------------------------------------------------------
# Physical plausibility: what a model or high-power rocket can have
# ---------------------------------------------------------------------------------------------

PLAUSIBLE: dict[str, tuple[float, float]] = {
    "length_m": (0.1, 10.0),
    "diameter_m": (0.01, 0.5),
    "mass_kg": (0.01, 100.0),
    "inertia_kg_m2": (1e-7, 1000.0),
    "fin_size_m": (0.001, 10.0),
    "fin_thickness_m": (0.0, 0.05),
    "thrust_n": (0.0, 50_000.0),
    "burn_time_s": (0.0, 60.0),
    "ignition_delay_s": (0.0, 10.0),
    "motor_diameter_m": (0.0, 0.5),
    "motor_length_m": (0.0, 5.0),
    "motor_mass_kg": (0.0, 100.0),
    "wind_speed_m_s": (-30.0, 30.0),
    "gust_sd_m_s": (0.0, 20.0),
}
"""Limits (SI units) on what a model or high-power rocket can have, shared by the rocket and motor
readers, ``--set`` overrides, env kwargs and randomisation ranges:

* ``length_m`` 0.1-10 m (body length), ``diameter_m`` 10 mm-0.5 m (body diameter; :func:`check_body`
  holds the stations to a body's shape);
* ``mass_kg`` 10 g-100 kg (liftoff and burnout mass), ``inertia_kg_m2`` 1e-7-1000 kg m2 (pitch inertia
  about the CG; :func:`check_inertia` also bounds it by the body's length);
* ``fin_size_m`` 1 mm-10 m (chords and span; :func:`check_fin` also bounds them by the body),
  ``fin_thickness_m`` 0-50 mm;
* ``thrust_n`` 0-50 kN (a thrust-curve row, also after the thrust scale: an O motor's peak is ~30 kN),
  ``burn_time_s`` 0-60 s (the last thrust-curve time), ``ignition_delay_s`` 0-10 s;
* ``motor_diameter_m`` 0-0.5 m, ``motor_length_m`` 0-5 m, ``motor_mass_kg`` 0-100 kg (catalogue data,
  0 meaning unknown);
* ``wind_speed_m_s`` -30 to 30 m/s (aft positive; nobody launches in a gale), ``gust_sd_m_s`` 0-20 m/s.
"""


def plausible(name: str, value: Any, quantity: str, *, scale: float = 1.0, unit: str = "",
              style: Style = "reason") -> float:
    """``value`` if ``value * scale`` lies within the :data:`PLAUSIBLE` limits of ``quantity``.

    ``scale`` converts the value to SI (0.001 for a value in mm) and ``unit`` names the value's unit,
    so that the message states the range in the unit the value was written in.

    Returns
    -------
    float
        ``value`` (not scaled) as a float.
    """
    lo, hi = PLAUSIBLE[quantity]
    shown = f"a finite number in [{lo / scale:g}, {hi / scale:g}]" + (f" {unit}" if unit else "")
    v = in_range(name, value, allowed=shown, style=style)
    if not lo <= v * scale <= hi:
        raise error(name, value, shown, "out of range", style)
    return v


def check_body(name: str, stations_m: Iterable[tuple[float, float]], style: Style = "reason") -> None:
    """Body stations ``(x_m, diameter_m)`` from the nose tip (the first is the nose shoulder) that make a
    rocket body: its length and largest diameter within :data:`PLAUSIBLE`, the nose at least half a
    diameter long, every station at least 1 mm aft of the one before and at least a tenth of the
    largest diameter wide (and 1 mm)."""
    rows = [(float(x), float(d)) for x, d in stations_m]
    length, d_max = rows[-1][0], max(d for _, d in rows)
    plausible(f"{name} length_m (last station x)", length, "length_m", unit="m", style=style)
    plausible(f"{name} diameter_m (largest station)", d_max, "diameter_m", unit="m", style=style)
    in_range(f"{name} nose length_m (first station x)", rows[0][0], 0.5 * d_max, allowed=(
        f"a finite number >= {0.5 * d_max:.4g} m (half the largest diameter)"), style=style)
    d_min = max(0.001, 0.1 * d_max)
    for i, (x, d) in enumerate(rows):
        in_range(f"{name} diameter_m of station {i}", d, d_min, allowed=(
            f"a finite number >= {d_min:.4g} m (a tenth of the largest diameter, and 1 mm)"), style=style)
        if i:
            in_range(f"{name} x_m of station {i}", x - rows[i - 1][0], 0.001, allowed=(
                f"at least 1 mm aft of station {i - 1} (x = {rows[i - 1][0]:g} m)"), style=style)


def check_cg(name: str, cg_m: float, body_length_m: float, style: Style = "reason") -> float:
    """A CG station (m from the nose tip) inside the body: 0 < x_cg < body length."""
    return in_range(name, cg_m, 0.0, body_length_m, lo_open=True, hi_open=True,
                    allowed=f"inside the body, 0 < x_cg < {body_length_m:g} m", style=style)


def check_inertia(name: str, iy_kg_m2: float, mass_kg: float, length_m: float, diameter_m: float,
                  style: Style = "reason") -> float:
    """A pitch inertia about the CG no larger than the body allows: at most
    ``mass (length^2 + diameter^2) / 4`` (all the mass at the two ends of the body), and within
    :data:`PLAUSIBLE` ``inertia_kg_m2``."""
    lo, hi = PLAUSIBLE["inertia_kg_m2"]
    top = min(hi, mass_kg * (length_m**2 + diameter_m**2) / 4.0)
    return in_range(name, iy_kg_m2, lo, top, allowed=(
        f"a finite number in [{lo:g}, {top:.4g}] kg m2 (at most mass x (length^2 + diameter^2) / 4 for "
        f"{mass_kg:g} kg over {length_m:g} m)"), style=style)


def check_fin(name: str, values: dict[str, float], nose_length_m: float, body_length_m: float,
              body_diameter_m: float, style: Style = "reason") -> None:
    """A trapezoidal fin set sized relative to the body: root LE behind the nose tip by at least
    half the nose (``root_le_m``), chords and the tip offset no longer than the body, the span at most
    5 body diameters, the thickness at most the root chord. ``values`` holds the fin's SI fields."""
    checks = (
        ("root_le_m", 0.5 * nose_length_m, body_length_m, "behind the nose"),
        ("root_chord_m", PLAUSIBLE["fin_size_m"][0], body_length_m, "no longer than the body"),
        ("tip_chord_m", 0.0, body_length_m, "no longer than the body"),
        ("tip_le_offset_m", -body_length_m, body_length_m, "within a body length of the root LE"),
        ("span_m", PLAUSIBLE["fin_size_m"][0], 5.0 * body_diameter_m, "at most 5 body diameters"),
        ("thickness_m", 0.0, min(PLAUSIBLE["fin_thickness_m"][1], values["root_chord_m"]),
         "at most the root chord and 50 mm"),
    )
    for key, lo, hi, why in checks:
        in_range(f"{name} {key}", values[key], lo, hi, allowed=f"a finite number in [{lo:.4g}, {hi:.4g}] m ({why})",
                 style=style)


__all__ = ["PLAUSIBLE", "STYLES", "Style", "boolean", "check_body", "check_cg", "check_fin", "check_inertia", "error",
           "finite", "in_range", "integer", "nonnegative", "number_or_range", "one_of", "plausible", "positive"]
