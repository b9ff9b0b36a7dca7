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


__all__ = ["STYLES", "Style", "boolean", "error", "finite", "in_range", "integer", "nonnegative", "number_or_range",
           "one_of", "positive"]
