"""rocket_env.validate: each validator returns the value normalised or raises one line naming the
field, the value and what is allowed, in the three message styles the project uses."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rocket_env import validate
from rocket_env.validate import (
    boolean,
    error,
    finite,
    in_range,
    integer,
    nonnegative,
    number_or_range,
    one_of,
    positive,
)

NOT_NUMBERS = [True, False, np.bool_(True), "1.0", None, [1.0], (1.0,), 1j, np.array([1.0]), object()]


def test_message_styles():
    assert str(error("tau_s", 0.0, "a finite number > 0", "out of range")) == (
        "tau_s = 0.0: out of range; allowed: a finite number > 0")
    assert str(error("tau_s", 0.0, "a finite number > 0")) == "tau_s = 0.0; allowed: a finite number > 0"
    assert str(error("tau_s", 0.0, "x", "out of range", style="plain")) == "tau_s = 0.0; allowed: x"
    assert str(error("tau_s", 0.0, "x", "out of range", style="colon")) == "tau_s = 0.0: allowed: x"
    with pytest.raises(ValueError, match="style = 'loud'; allowed: reason, plain, colon"):
        error("a", 1, "x", style="loud")


@pytest.mark.parametrize(("call", "message"), [
    (lambda: positive("tau_s", 0.0), r"^tau_s = 0\.0: out of range; allowed: a finite number > 0$"),
    (lambda: positive("tol", 1.0, below=1.0, style="colon"), r"^tol = 1\.0: allowed: a finite number > 0 and < 1$"),
    (lambda: positive("x", "a"), r"^x = 'a': not a number; allowed: a finite number > 0$"),
    (lambda: nonnegative("sd", math.nan), r"^sd = nan: not finite; allowed: a finite number >= 0$"),
    (lambda: nonnegative("sd", -1, allowed="a number >= 0 (g)"),
     r"^sd = -1: out of range; allowed: a number >= 0 \(g\)$"),
    (lambda: finite("x", math.inf), r"^x = inf: not finite; allowed: a finite number$"),
    (lambda: in_range("g", 1.5, 0.0, 1.0, lo_open=True),
     r"^g = 1\.5: out of range; allowed: a finite number in \(0, 1\]$"),
    (lambda: in_range("g", -2.0, hi=-3.0, hi_open=True), r"allowed: a finite number < -3$"),
    (lambda: integer("n", 1.0, lo=1), r"^n = 1\.0: not an integer; allowed: an integer >= 1$"),
    (lambda: integer("n", 101, 0, 100, style="plain"), r"^n = 101; allowed: an integer in \[0, 100\]$"),
    (lambda: integer("n", True), r"^n = True: not an integer; allowed: an integer$"),
    (lambda: integer("n", 5, hi=4), r"allowed: an integer <= 4$"),
    (lambda: boolean("b", 1), r"^b = 1: not a bool; allowed: true or false$"),
    (lambda: one_of("task", "jump", ("hold", "track"), style="plain"), r"^task = 'jump'; allowed: hold, track$"),
    (lambda: one_of("a", np.zeros(2), ("x",)), r"not one of the options; allowed: x$"),
    (lambda: number_or_range("w", (3.0, 1.0), style="plain"), r"^w = \(3\.0, 1\.0\); allowed: finite numbers with low"),
    (lambda: number_or_range("w", -1.0, 0.0, 50.0, style="plain"), r"^w = -1\.0; allowed: values in \[0, 50\]$"),
    (lambda: number_or_range("w", "ab"),
     r"^w = 'ab': not a number or pair; allowed: a number or a \(low, high\) pair$"),
    (lambda: number_or_range("w", (1.0, 2.0, 3.0)), r"a number or a \(low, high\) pair$"),
    (lambda: number_or_range("w", (True, 2.0)), r"a number or a \(low, high\) pair$"),
])
def test_bad_values_raise_one_line_naming_field_value_and_allowed(call, message):
    with pytest.raises(ValueError, match=message) as exc:
        call()
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("bad", NOT_NUMBERS)
def test_bools_strings_and_containers_are_not_numbers(bad):
    with pytest.raises(ValueError, match="not a number"):
        finite("x", bad)


def test_numpy_values_are_accepted_and_normalised():
    assert positive("x", np.float32(0.5)) == 0.5 and type(positive("x", np.float64(0.5))) is float
    assert finite("x", np.array(2.0)) == 2.0  # a 0-d array
    assert integer("n", np.int64(3), lo=0) == 3 and type(integer("n", np.uint8(3))) is int
    assert boolean("b", np.bool_(False)) is False
    assert number_or_range("w", np.float64(2.0)) == (2.0, 2.0)
    assert number_or_range("w", np.array([1, 2])) == (1.0, 2.0)


def test_one_of_returns_the_value():
    assert one_of("k", "rk4", ("rk4", "seed")) == "rk4"
    assert one_of("k", 2, range(3)) == 2


finite_floats = st.floats(allow_nan=False, allow_infinity=False)
any_floats = st.floats(allow_nan=True, allow_infinity=True)


@given(any_floats)
def test_finite_accepts_exactly_the_finite_floats(x):
    if math.isfinite(x):
        assert finite("x", x) == x
    else:
        with pytest.raises(ValueError, match=r"^x = .*: not finite; allowed: a finite number$"):
            finite("x", x)


@given(any_floats)
def test_positive_and_nonnegative_agree_with_the_comparison(x):
    ok_pos, ok_nonneg = math.isfinite(x) and x > 0, math.isfinite(x) and x >= 0
    for fn, ok in ((positive, ok_pos), (nonnegative, ok_nonneg)):
        if ok:
            assert fn("x", x) == x
        else:
            with pytest.raises(ValueError, match=r"^x = "):
                fn("x", x)


@given(any_floats, finite_floats, finite_floats, st.booleans(), st.booleans())
def test_in_range_agrees_with_the_interval(x, a, b, lo_open, hi_open):
    lo, hi = min(a, b), max(a, b)
    inside = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if inside:
        assert in_range("x", x, lo, hi, lo_open=lo_open, hi_open=hi_open) == x
    else:
        with pytest.raises(ValueError) as exc:
            in_range("x", x, lo, hi, lo_open=lo_open, hi_open=hi_open)
        assert str(exc.value).startswith(f"x = {x!r}: ") and "; allowed: a finite number in " in str(exc.value)


@given(st.integers(), st.integers(-50, 50), st.integers(-50, 50))
def test_integer_agrees_with_the_bounds(n, a, b):
    lo, hi = min(a, b), max(a, b)
    if lo <= n <= hi:
        assert integer("n", n, lo, hi) == n
    else:
        with pytest.raises(ValueError, match=rf"^n = {n}: out of range; allowed: an integer in \[{lo}, {hi}\]$"):
            integer("n", n, lo, hi)


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_integral_floats_are_not_integers(x):
    with pytest.raises(ValueError, match="not an integer"):
        integer("n", x)


@given(st.one_of(finite_floats, st.tuples(finite_floats, finite_floats)))
def test_number_or_range_returns_an_ordered_pair_or_says_why(value):
    low, high = (value, value) if isinstance(value, float) else value
    if low <= high:
        assert number_or_range("w", value) == (low, high)
    else:
        with pytest.raises(ValueError, match="allowed: finite numbers with low <= high"):
            number_or_range("w", value)


@given(st.text(max_size=8), st.lists(st.text(max_size=3), max_size=4))
def test_one_of_agrees_with_membership(value, options):
    if value in options:
        assert one_of("k", value, options) == value
    else:
        with pytest.raises(ValueError, match=r"^k = .*: not one of the options; allowed: "):
            one_of("k", value, options)


def test_every_public_name_is_documented():
    for name in validate.__all__:
        obj = getattr(validate, name)
        if callable(obj) and not isinstance(obj, type) and name[0].islower():
            assert obj.__doc__, name


# -- plausibility limits ------------------------------------------------------------------------------------------


def test_plausible_states_the_range_in_the_given_unit():
    assert validate.plausible("length", 900.0, "length_m", scale=1e-3, unit="mm") == 900.0
    with pytest.raises(ValueError, match=r"^mount = 0.9: out of range; allowed: a finite number in \[100, 10000\] mm$"):
        validate.plausible("mount", 0.9, "length_m", scale=1e-3, unit="mm")
    with pytest.raises(ValueError, match="not finite"):
        validate.plausible("m", math.inf, "mass_kg")
    with pytest.raises(ValueError, match="out of range"):
        validate.plausible("m", 1e308, "mass_kg", scale=1e10)  # overflows to inf once scaled


@given(st.floats(allow_nan=False), st.sampled_from(sorted(validate.PLAUSIBLE)))
def test_plausible_agrees_with_the_table(value, quantity):
    lo, hi = validate.PLAUSIBLE[quantity]
    if lo <= value <= hi:
        assert validate.plausible("x", value, quantity) == value
    else:
        with pytest.raises(ValueError, match=r"^x = .*; allowed: a finite number in \["):
            validate.plausible("x", value, quantity)


def test_cg_inertia_and_fin_checks():
    assert validate.check_cg("cg", 0.5, 1.0) == 0.5
    with pytest.raises(ValueError, match=r"inside the body, 0 < x_cg < 1 m"):
        validate.check_cg("cg", 1.0, 1.0)
    assert validate.check_inertia("iy", 0.06, 0.65, 1.0, 0.066) == 0.06
    with pytest.raises(ValueError, match=r"at most mass x \(length\^2 \+ diameter\^2\) / 4"):
        validate.check_inertia("iy", 0.2, 0.65, 1.0, 0.066)
    fin = {"root_le_m": 0.9, "root_chord_m": 0.07, "tip_chord_m": 0.04, "tip_le_offset_m": 0.02, "span_m": 0.03,
           "thickness_m": 0.003}
    validate.check_fin("fin", fin, 0.2, 1.0, 0.05)
    for key, bad in (("root_le_m", 0.05), ("span_m", 5e-324), ("span_m", 0.3), ("tip_chord_m", 5e236),
                     ("tip_le_offset_m", -2.0), ("thickness_m", 0.08)):
        with pytest.raises(ValueError, match=rf"^fin {key} = .*: out of range; allowed: "):
            validate.check_fin("fin", {**fin, key: bad}, 0.2, 1.0, 0.05)


def test_check_body():
    validate.check_body("body", [(0.2, 0.066), (1.0, 0.066)])
    for stations, fragment in (
        ([(0.2, 6.6e-302), (1.0, 0.066)], "diameter_m of station 0"),
        ([(0.01, 0.066), (1.0, 0.066)], "nose length_m (first station x)"),
        ([(0.2, 0.066), (0.2 + 1e-9, 0.066), (1.0, 0.066)], "x_m of station 1"),
        ([(0.2, 0.066), (1000.0, 0.066)], "length_m (last station x)"),
        ([(0.2, 0.066), (1.0, 0.9)], "diameter_m (largest station)"),
    ):
        with pytest.raises(ValueError, match=rf"^body {re.escape(fragment)} = .*: out of range; allowed: "):
            validate.check_body("body", stations)


def test_env_and_rocket_values_found_by_review_are_one_line_errors():
    from rocket_env.config import load_rocket
    from rocket_env.envs.registration import ENV_KWARGS
    from rocket_env.envs.task import make_task

    hold = ENV_KWARGS["TVCHold-v0"]
    cases = [
        (dict(hold, randomize="mass_scale"), r"^randomize = 'mass_scale'; allowed: a mapping of"),
        (dict(hold, physics_dt_s=1e-9), r"^physics_dt_s = 1e-09.*allowed"),
        (dict(hold, max_time_s=1e9), r"^max_time_s = 1000000000.0.*allowed"),
        (dict(hold, after_burnout_s=1e300), r"^after_burnout_s = 1e\+300.*allowed"),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match) as exc:
            make_task(**kwargs)
        assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match=r"reduction = 1e-300.*allowed"):
        load_rocket("tvc", ["actuator.reduction=1e-300"])
