"""Motor thrust-curve files and curve evaluation (S0-RUN-2)."""

from __future__ import annotations

import os
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest

from rocket_env.config.motor import (
    BUILTIN_MOTOR_DIR,
    Motor,
    MotorFileError,
    builtin_motors,
    load_motor,
    read_eng,
    read_motor,
    read_thrustcurve_csv,
)

ROOT = Path(__file__).resolve().parents[1]
BUILTINS = [
    "AeroTech_E15W",
    "AeroTech_G12",
    "AeroTech_I366R",
    "Cesaroni_30795O25000-P",
    "Estes_D12",
    "Estes_F15",
]

# /work/shared/motors/README.md: burn time (s), total impulse (N s), peak thrust (N), as printed.
README_TABLE = {
    "AeroTech_E15W": ("1.758", "34.7", "34.7"),
    "AeroTech_G12": ("13.06", "142.0", "33.8"),
    "AeroTech_I366R": ("1.535", "539.3", "485.4"),
    "Cesaroni_30795O25000-P": ("1.32", "30908", "26282"),
    "Estes_D12": ("1.65", "16.84", "29.73"),
    "Estes_F15": ("3.45", "49.61", "25.26"),
}

# Header figures of the shipped .eng files (sources in each file's comments): name, maker,
# diameter m, length m, delays, propellant kg, total kg. G12: no published figures were found.
HEADERS = {
    "AeroTech_E15W": ("E15W", "AeroTech", 0.024, 0.065, "4-6-7-8-10", 0.0162, 0.049),
    "AeroTech_G12": ("G12", "AeroTech", 0.029, 0.0, "", None, None),
    "AeroTech_I366R": ("I366R", "AeroTech", 0.038, 0.299, "4-6-8-10", 0.300, 0.5555),
    "Cesaroni_30795O25000-P": ("30795O25000-P", "Cesaroni", 0.132, 1.407, "P", 14.705, 23.558),
    "Estes_D12": ("D12", "Estes", 0.024, 0.070, "0-3-5-7", 0.0211, 0.0426),
    "Estes_F15": ("F15", "Estes", 0.029, 0.114, "0-4-6-8", 0.0600, 0.1030),
}


def _shared_csv_dir() -> Path | None:
    """The thrustcurve.org CSV exports the .eng files were converted from, if this checkout has them."""
    env = os.environ.get("ROCKET_ENV_MOTOR_CSV_DIR")
    for cand in ([Path(env)] if env else []) + [
        ROOT / "shared" / "motors",
        ROOT.parent / "shared" / "motors",
    ]:
        if (cand / "Estes_D12.csv").is_file():
            return cand
    return None


CSV_DIR = _shared_csv_dir()
needs_csv = pytest.mark.skipif(
    CSV_DIR is None, reason="thrustcurve.org CSV exports (shared/motors) not present"
)


@pytest.fixture(params=BUILTINS)
def motor(request: pytest.FixtureRequest) -> Motor:
    return load_motor(request.param)


def _dense_times(m: Motor, per_segment: int = 7) -> np.ndarray:
    """Table times plus interior points of every segment, plus points outside the burn."""
    t = m.time_s
    inner = [t[i] + (t[i + 1] - t[i]) * np.arange(1, per_segment) / per_segment for i in range(t.size - 1)]
    return np.sort(np.concatenate([t, *inner, [-1.0, -1e-9, t[-1] + 1e-9, t[-1] + 5.0]]))


def _within_readme_rounding(value: float, printed: str) -> bool:
    """``value`` rounds to ``printed`` (half a unit of its last digit). The 0.1 % slack covers the
    README's 30 908 N s for the O25000, whose trapezoid sum is 30 907.49995 (double-rounded)."""
    exponent = Decimal(printed.replace(" ", "")).as_tuple().exponent
    assert isinstance(exponent, int)
    half_unit = 0.5 * 10.0**exponent
    return abs(value - float(printed)) <= half_unit * 1.001


# ---------------------------------------------------------------------------------------------
# Shipped motors
# ---------------------------------------------------------------------------------------------


def test_builtin_list() -> None:
    assert builtin_motors() == sorted(BUILTINS, key=str.lower)
    for stem in BUILTINS:
        assert (BUILTIN_MOTOR_DIR / f"{stem}.eng").is_file()


@pytest.mark.parametrize("stem", BUILTINS)
def test_eng_header_figures(stem: str) -> None:
    m = read_eng(BUILTIN_MOTOR_DIR / f"{stem}.eng")
    name, maker, dia, length, delays, prop, total = HEADERS[stem]
    assert (m.name, m.manufacturer, m.delays) == (name, maker, delays)
    assert m.diameter_m == pytest.approx(dia, abs=1e-12)
    assert m.length_m == pytest.approx(length, abs=1e-12)
    assert m.propellant_mass_kg == (None if prop is None else pytest.approx(prop, abs=1e-12))
    assert m.total_mass_kg == (None if total is None else pytest.approx(total, abs=1e-12))
    assert m.source == str(BUILTIN_MOTOR_DIR / f"{stem}.eng")


@pytest.mark.parametrize("stem", BUILTINS)
def test_readme_table(stem: str) -> None:
    m = load_motor(stem)
    burn, impulse, peak = README_TABLE[stem]
    assert _within_readme_rounding(m.burn_time_s, burn)
    assert _within_readme_rounding(m.total_impulse_ns, impulse)
    assert _within_readme_rounding(m.peak_thrust_n, peak)
    assert m.average_thrust_n == pytest.approx(m.total_impulse_ns / m.burn_time_s)


@needs_csv
@pytest.mark.parametrize("stem", BUILTINS)
def test_eng_and_csv_agree(stem: str) -> None:
    assert CSV_DIR is not None
    eng = read_eng(BUILTIN_MOTOR_DIR / f"{stem}.eng")
    csv_ = read_thrustcurve_csv(CSV_DIR / f"{stem}.csv")
    assert (csv_.name, csv_.manufacturer) == (eng.name, eng.manufacturer)
    np.testing.assert_array_equal(eng.time_s, csv_.time_s)
    np.testing.assert_array_equal(eng.thrust_n, csv_.thrust_n)
    np.testing.assert_array_equal(eng.cumulative_impulse_table(), csv_.cumulative_impulse_table())
    assert (csv_.diameter_m, csv_.length_m, csv_.delays) == (0.0, 0.0, "")
    assert csv_.propellant_mass_kg is None and csv_.total_mass_kg is None
    assert load_motor(CSV_DIR / f"{stem}.csv").total_impulse_ns == eng.total_impulse_ns


@needs_csv
@pytest.mark.parametrize("stem", BUILTINS)
def test_impulse_is_readme_trapezoid(stem: str) -> None:
    """The README's method: trapezoid rule on the CSV rows with (0, 0) prepended."""
    assert CSV_DIR is not None
    rows = [ln.split(",") for ln in (CSV_DIR / f"{stem}.csv").read_text().splitlines()[5:] if ln.strip()]
    t, f = np.array(rows, dtype=float).T
    if t[0] > 0.0:
        t, f = np.r_[0.0, t], np.r_[0.0, f]
    assert load_motor(stem).total_impulse_ns == pytest.approx(np.trapezoid(f, t), rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Curve rule and invariants
# ---------------------------------------------------------------------------------------------


def test_table_invariants(motor: Motor) -> None:
    for arr in (motor.time_s, motor.thrust_n, motor.cumulative_impulse_table()):
        assert arr.dtype == np.float64
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[0] = 1.0
    assert motor.time_s[0] == 0.0
    assert np.all(np.diff(motor.time_s) > 0.0)
    assert np.all(motor.thrust_n >= 0.0)
    assert motor.time_s.shape == motor.thrust_n.shape == motor.cumulative_impulse_table().shape
    assert motor.burn_time_s == motor.time_s[-1]
    assert motor.thrust_n[-1] == 0.0  # all six shipped curves end at zero thrust


def test_first_row_rule() -> None:
    e15 = load_motor("E15W")  # the file's first row is at t = 0 with 0.0290422 N: kept
    assert (e15.time_s[0], e15.thrust_n[0]) == (0.0, 0.0290422)
    assert e15.time_s.size == 32
    d12 = load_motor("D12")  # first row at t = 0.049 s: (0, 0) prepended
    assert (d12.time_s[:2].tolist(), d12.thrust_n[:2].tolist()) == ([0.0, 0.049], [0.0, 2.569])
    assert d12.time_s.size == 21


def test_thrust_zero_outside_burn(motor: Motor) -> None:
    outside = np.array([-100.0, -1.0, -1e-12, motor.burn_time_s + 1e-12, motor.burn_time_s + 1.0, 1e9])
    np.testing.assert_array_equal(motor.thrust(outside), 0.0)
    assert motor.thrust(-0.5) == 0.0
    assert motor.thrust(motor.burn_time_s + 0.5) == 0.0


def test_thrust_interpolates_table_exactly(motor: Motor) -> None:
    np.testing.assert_array_equal(motor.thrust(motor.time_s), motor.thrust_n)
    mid = 0.5 * (motor.time_s[1:] + motor.time_s[:-1])
    np.testing.assert_allclose(
        motor.thrust(mid), 0.5 * (motor.thrust_n[1:] + motor.thrust_n[:-1]), rtol=1e-12
    )
    # No hidden floor: the last segment falls linearly to exactly zero at burnout.
    t0, t1 = motor.time_s[-2], motor.time_s[-1]
    assert motor.thrust(t0 + 0.25 * (t1 - t0)) == pytest.approx(0.75 * motor.thrust_n[-2], rel=1e-12)


def test_last_row_not_zero_steps_to_zero(tmp_path: Path) -> None:
    path = tmp_path / "step.eng"
    path.write_text("; test\nS1 10 50 P 0.001 0.002 Test\n0.5 2.0\n1.0 4.0\n")
    m = read_eng(path)
    assert m.burn_time_s == 1.0
    assert m.thrust(1.0) == 4.0 and m.thrust(1.0 + 1e-9) == 0.0
    assert m.total_impulse_ns == pytest.approx(0.5 * 0.5 * 2.0 + 0.5 * (2.0 + 4.0) * 0.5)


def test_impulse_exact(motor: Motor) -> None:
    assert motor.impulse(motor.burn_time_s) == motor.total_impulse_ns
    assert motor.impulse(motor.burn_time_s + 10.0) == motor.total_impulse_ns
    assert motor.impulse(0.0) == 0.0 and motor.impulse(-3.0) == 0.0
    table = motor.cumulative_impulse_table()
    np.testing.assert_array_equal(motor.impulse(motor.time_s), table)
    assert table[0] == 0.0 and table[-1] == motor.total_impulse_ns
    np.testing.assert_allclose(
        np.diff(table), 0.5 * (motor.thrust_n[1:] + motor.thrust_n[:-1]) * np.diff(motor.time_s)
    )
    # Against an independent fine trapezoid sum (exact for a piecewise-linear curve on a grid that
    # holds every table point).
    t = _dense_times(motor)
    t_in = t[(t >= 0.0) & (t <= motor.burn_time_s)]
    ref = np.concatenate(
        [[0.0], np.cumsum(0.5 * (motor.thrust(t_in)[1:] + motor.thrust(t_in)[:-1]) * np.diff(t_in))]
    )
    np.testing.assert_allclose(motor.impulse(t_in), ref, rtol=1e-11, atol=1e-12 * motor.total_impulse_ns)
    # Inside a segment: the quadratic formula the compiled core uses.
    k = motor.time_s.size // 2
    t0, t1, f0, f1 = motor.time_s[k], motor.time_s[k + 1], motor.thrust_n[k], motor.thrust_n[k + 1]
    tm = t0 + 0.3 * (t1 - t0)
    fm = f0 + (f1 - f0) * 0.3
    assert motor.impulse(tm) == pytest.approx(table[k] + 0.5 * (f0 + fm) * (tm - t0), rel=1e-13)


def test_burnt_fraction(motor: Motor) -> None:
    t = _dense_times(motor)
    frac = motor.burnt_fraction(t)
    assert np.all(np.diff(frac) >= 0.0)
    assert frac.min() == 0.0 and frac.max() == 1.0
    assert motor.burnt_fraction(0.0) == 0.0
    assert motor.burnt_fraction(motor.burn_time_s) == 1.0
    assert motor.burnt_fraction(motor.burn_time_s + 1.0) == 1.0
    np.testing.assert_allclose(frac, motor.impulse(t) / motor.total_impulse_ns)


@pytest.mark.parametrize("method", ["thrust", "impulse", "burnt_fraction"])
def test_scalar_and_vector_agree(motor: Motor, method: str) -> None:
    fn = getattr(motor, method)
    t = _dense_times(motor, per_segment=3)
    vec = fn(t)
    assert isinstance(vec, np.ndarray) and vec.shape == t.shape
    scal = np.array([fn(float(x)) for x in t])
    assert all(isinstance(fn(float(x)), float) for x in t[:3])
    np.testing.assert_array_equal(vec, scal)
    grid = t[: 2 * (t.size // 2)].reshape(2, -1)
    np.testing.assert_array_equal(fn(grid), vec[: grid.size].reshape(grid.shape))
    np.testing.assert_array_equal(fn(list(t[:4])), vec[:4])


def test_motor_equality_and_repr() -> None:
    a, b = load_motor("F15"), load_motor("Estes_F15")
    assert a == b and hash(a) == hash(b)
    assert a != load_motor("D12")
    assert "F15" in repr(a) and "49.61" in repr(a)


def test_motor_constructor_validates() -> None:
    kw = dict(
        name="X",
        manufacturer="T",
        diameter_m=0.0,
        length_m=0.0,
        delays="",
        propellant_mass_kg=None,
        total_mass_kg=None,
        source="inline",
    )
    m = Motor(time_s=np.array([0.5, 1.0]), thrust_n=np.array([2.0, 0.0]), **kw)
    assert m.time_s.tolist() == [0.0, 0.5, 1.0]  # (0, 0) prepended
    with pytest.raises(MotorFileError, match="inline.*-1.0 N is negative"):
        Motor(time_s=np.array([0.5, 1.0]), thrust_n=np.array([-1.0, 0.0]), **kw)
    with pytest.raises(MotorFileError, match="strictly increasing"):
        Motor(time_s=np.array([0.5, 0.5]), thrust_n=np.array([1.0, 0.0]), **kw)
    with pytest.raises(MotorFileError, match="positive total impulse"):
        Motor(time_s=np.array([0.5, 1.0]), thrust_n=np.array([0.0, 0.0]), **kw)
    with pytest.raises(MotorFileError, match="exceeds total mass"):
        Motor(
            time_s=np.array([0.5, 1.0]),
            thrust_n=np.array([1.0, 0.0]),
            **{**kw, "propellant_mass_kg": 2.0, "total_mass_kg": 1.0},
        )


# ---------------------------------------------------------------------------------------------
# Readers: good and unknown-figure files
# ---------------------------------------------------------------------------------------------


def test_eng_unknown_header_fields(tmp_path: Path) -> None:
    path = tmp_path / "Unknown_U1.eng"
    path.write_text("; all figures unknown\nU1 - - - - - Acme\n0.1 5\n0.2 0\n;\n")
    m = read_eng(path)
    assert (m.diameter_m, m.length_m, m.delays, m.propellant_mass_kg, m.total_mass_kg) == (
        0.0,
        0.0,
        "",
        None,
        None,
    )
    assert (m.name, m.manufacturer) == ("U1", "Acme")


def test_eng_units_and_delays(tmp_path: Path) -> None:
    path = tmp_path / "u.eng"
    path.write_text("U2 24 70 6-10-14-P .0125 .0242 Acme\n   0.1 5\n   0.2 0\n")
    m = read_eng(path)
    assert (m.diameter_m, m.length_m, m.delays) == (0.024, 0.070, "6-10-14-P")
    assert (m.propellant_mass_kg, m.total_mass_kg) == (0.0125, 0.0242)


def test_csv_reader_self_contained(tmp_path: Path) -> None:
    eng = load_motor("D12")
    rows = "\n".join(
        f"{float(t)!r},{float(f)!r}" for t, f in zip(eng.time_s[1:], eng.thrust_n[1:], strict=True)
    )
    path = tmp_path / "Estes_D12.csv"
    path.write_text(
        '"motor:","Estes D12"\n"contributor:","test"\n"details:","https://example.invalid/"\n\n'
        f'"Time (s)","Thrust (N)"\n{rows}\n'
    )
    m = read_thrustcurve_csv(path)
    assert (m.name, m.manufacturer) == ("D12", "Estes")
    np.testing.assert_array_equal(m.time_s, eng.time_s)
    np.testing.assert_array_equal(m.thrust_n, eng.thrust_n)
    assert read_motor(path) == m


# ---------------------------------------------------------------------------------------------
# Malformed files
# ---------------------------------------------------------------------------------------------

def _malformed_message(path: Path, text: str, read, needles: list[str]) -> str:
    """Write ``text`` to ``path``, expect ``read(path)`` to raise MotorFileError naming the file
    and every needle; the message."""
    path.write_text(text)
    with pytest.raises(MotorFileError) as exc:
        read(path)
    msg = str(exc.value)
    assert path.name in msg
    for needle in needles:
        assert needle in msg, (needle, msg)
    return msg


GOOD_HEADER = "T1 24 70 3-5-7 0.010 0.030 Test"
ENG_CASES = {
    "no_rows": ("; only a header\n" + GOOD_HEADER + "\n;\n", ["no data rows", "line 2"]),
    "not_numbers": (GOOD_HEADER + "\n0.1 10\n0.2 abc\n", ["'0.2 abc'", "line 3", "two numbers"]),
    "three_numbers": (GOOD_HEADER + "\n0.1 10 7\n0.2 0\n", ["'0.1 10 7'", "line 2"]),
    "negative_thrust": (
        GOOD_HEADER + "\n0.1 5\n0.2 -3.0\n0.3 0\n",
        ["thrust -3.0 N is negative", "line 3", ">= 0"],
    ),
    "repeated_time": (
        GOOD_HEADER + "\n0.1 5\n0.1 4\n0.3 0\n",
        ["time 0.1 s", "line 3", "strictly increasing"],
    ),
    "decreasing_time": (
        GOOD_HEADER + "\n0.2 5\n0.15 4\n0.3 0\n",
        ["time 0.15 s", "line 3", "strictly increasing"],
    ),
    "negative_time": (GOOD_HEADER + "\n-0.1 5\n0.3 0\n", ["time -0.1 s is negative", "line 2"]),
    "header_6_fields": ("T1 24 70 3-5-7 0.010 0.030\n0.1 5\n0.2 0\n", ["6 fields", "line 1", "exactly 7"]),
    "header_8_fields": ("T1 24 70 3-5-7 0.010 0.030 Estes Industries\n0.1 5\n", ["8 fields", "exactly 7"]),
    "diameter_text": ("T1 abc 70 3-5-7 0.010 0.030 Test\n0.1 5\n0.2 0\n", ["diameter 'abc'", "line 1"]),
    "length_text": ("T1 24 7O 3-5-7 0.010 0.030 Test\n0.1 5\n0.2 0\n", ["length '7O'", "line 1"]),
    "propellant_text": ("T1 24 70 3-5-7 ten 0.030 Test\n0.1 5\n0.2 0\n", ["propellant mass 'ten'"]),
    "total_text": ("T1 24 70 3-5-7 0.010 heavy Test\n0.1 5\n0.2 0\n", ["total mass 'heavy'"]),
    "negative_diameter": (
        "T1 -24 70 3-5-7 0.010 0.030 Test\n0.1 5\n0.2 0\n",
        ["diameter -24 mm is negative"],
    ),
    "negative_propellant": (
        "T1 24 70 3-5-7 -0.01 0.030 Test\n0.1 5\n0.2 0\n",
        ["propellant mass -0.01 kg", "negative"],
    ),
    "negative_total": (
        "T1 24 70 3-5-7 0.010 -0.030 Test\n0.1 5\n0.2 0\n",
        ["total mass -0.030 kg", "negative"],
    ),
    "propellant_over_total": (
        "T1 24 70 3-5-7 0.05 0.04 Test\n0.1 5\n0.2 0\n",
        ["propellant mass 0.05 kg", "total mass 0.04 kg"],
    ),
    "nan_thrust": (GOOD_HEADER + "\n0.1 nan\n0.2 0\n", ["thrust 'nan'", "line 2", "not finite"]),
    "inf_time": (GOOD_HEADER + "\n0.1 5\ninf 0\n", ["time 'inf'", "line 3", "not finite"]),
    "nan_mass": ("T1 24 70 3-5-7 nan 0.030 Test\n0.1 5\n0.2 0\n", ["propellant mass 'nan'", "not finite"]),
    "all_zero": (
        GOOD_HEADER + "\n0.1 0\n0.2 0.0\n0.3 0\n",
        ["every thrust value is 0 N", "positive total impulse"],
    ),
    "bad_delays": ("T1 24 70 3-x 0.010 0.030 Test\n0.1 5\n0.2 0\n", ["delays '3-x'", "line 1"]),
    "no_header": ("; nothing but comments\n;\n", ["no header line"]),
    "two_entries": (
        GOOD_HEADER + "\n0.1 5\n0.2 0\n;\nT2 24 70 P 0.01 0.03 Test\n0.1 5\n",
        ["line 5", "one motor entry"],
    ),
}


@pytest.mark.parametrize("case", sorted(ENG_CASES))
def test_malformed_eng(tmp_path: Path, case: str) -> None:
    text, needles = ENG_CASES[case]
    path = tmp_path / f"Bad_{case}.eng"
    msg = _malformed_message(path, text, read_eng, needles)
    assert str(path) in msg
    with pytest.raises(MotorFileError):  # the same through load_motor
        load_motor(path)


CSV_HEAD = '"motor:","Test T1"\n"contributor:","x"\n\n"Time (s)","Thrust (N)"\n'
CSV_CASES = {
    "no_rows": (CSV_HEAD, ["no data rows", "line 4"]),
    "not_numbers": (CSV_HEAD + "0.1,5\n0.2,x\n", ["'0.2,x'", "line 6"]),
    "three_fields": (CSV_HEAD + "0.1,5,1\n", ["'0.1,5,1'", "line 5", "two numbers"]),
    "negative_thrust": (CSV_HEAD + "0.1,-2.5\n0.2,0\n", ["thrust -2.5 N is negative", "line 5"]),
    "repeated_time": (CSV_HEAD + "0.1,5\n0.1,0\n", ["time 0.1 s", "strictly increasing", "line 6"]),
    "nan_time": (CSV_HEAD + "nan,5\n0.2,0\n", ["time 'nan'", "not finite"]),
    "all_zero": (CSV_HEAD + "0.1,0\n0.2,0\n", ["every thrust value is 0 N"]),
    "no_column_header": ('"motor:","Test T1"\n0.1,5\n', ["'0.1,5'", "line 2", "column header"]),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_malformed_csv(tmp_path: Path, case: str) -> None:
    text, needles = CSV_CASES[case]
    _malformed_message(tmp_path / f"Bad_{case}.csv", text, read_thrustcurve_csv, needles)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(MotorFileError, match="file not found"):
        read_eng(tmp_path / "missing.eng")
    binary = tmp_path / "binary.eng"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(MotorFileError, match="binary.eng"):
        read_eng(binary)
    txt = tmp_path / "curve.txt"
    txt.write_text(GOOD_HEADER + "\n0.1 5\n")
    with pytest.raises(MotorFileError, match=r"curve\.txt.*'\.txt' not supported.*\.eng.*\.csv"):
        load_motor(txt)


# ---------------------------------------------------------------------------------------------
# Name resolution
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "stem"),
    [
        ("Estes_F15", "Estes_F15"),
        ("Estes F15", "Estes_F15"),
        ("estes f15", "Estes_F15"),
        ("F15", "Estes_F15"),
        ("f15", "Estes_F15"),
        ("Estes_F15.eng", "Estes_F15"),
        ("ESTES_F15.ENG", "Estes_F15"),
        ("D12", "Estes_D12"),
        ("AeroTech E15W", "AeroTech_E15W"),
        ("E15", "AeroTech_E15W"),
        ("G12", "AeroTech_G12"),
        ("i366r", "AeroTech_I366R"),
        ("O25000", "Cesaroni_30795O25000-P"),
        ("Cesaroni O25000", "Cesaroni_30795O25000-P"),
        ("30795O25000-P", "Cesaroni_30795O25000-P"),
        ("Cesaroni_30795O25000-P", "Cesaroni_30795O25000-P"),
    ],
)
def test_builtin_name_resolution(spec: str, stem: str) -> None:
    assert load_motor(spec).source == str(BUILTIN_MOTOR_DIR / f"{stem}.eng")


def test_paths_and_base_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "rockets").mkdir()
    own = tmp_path / "rockets" / "Mine_M1.eng"
    own.write_text("M1 29 100 P 0.05 0.1 Me\n0.1 50\n1.0 0\n")
    assert load_motor(own).name == "M1"  # absolute path
    assert load_motor("Mine_M1.eng", base_dir=tmp_path / "rockets").name == "M1"
    assert load_motor(Path("rockets/Mine_M1.eng"), base_dir=tmp_path).name == "M1"
    monkeypatch.chdir(tmp_path / "rockets")
    assert load_motor("Mine_M1.eng").name == "M1"  # relative to the current directory
    # A file next to the rocket file wins over a built-in of the same name.
    shadow = tmp_path / "rockets" / "Estes_F15.eng"
    shadow.write_text("F15 29 114 0 0.06 0.1 Shadow\n0.1 10\n1.0 0\n")
    assert load_motor("Estes_F15.eng", base_dir=tmp_path / "rockets").manufacturer == "Shadow"
    assert load_motor("Estes_F15.eng", base_dir=tmp_path).manufacturer == "Estes"


def test_missing_motor_error(tmp_path: Path) -> None:
    with pytest.raises(MotorFileError) as exc:
        load_motor("Nonexistent_Z9.eng", base_dir=tmp_path)
    msg = str(exc.value)
    assert str(tmp_path / "Nonexistent_Z9.eng") in msg
    assert str(BUILTIN_MOTOR_DIR / "Nonexistent_Z9.eng") in msg
    for stem in BUILTINS:
        assert stem in msg
    with pytest.raises(MotorFileError, match="built-in motors: AeroTech_E15W"):
        load_motor("Z9")
    with pytest.raises(MotorFileError, match="not found"):
        load_motor(tmp_path / "absent.eng")
    with pytest.raises(MotorFileError, match="empty"):
        load_motor("  ")


# -- plausibility limits and untrusted names ---------------------------------------------------------------------

_HEADER = "F15 29 114 0-4-6 0.06 0.101 Estes\n"


@pytest.mark.parametrize(("text", "fragment"), [
    (_HEADER + "0.1 1e308\n0.2 0\n", "thrust 1e308 N is out of range; allowed: 0 <= thrust <= 50000 N"),
    (_HEADER + "0.1 10\n90 0\n", "time 90 s is out of range; allowed: 0 <= time <= 60 s"),
    ("F15 2900 114 0-4-6 0.06 0.101 Estes\n0.1 10\n0.2 0\n", "diameter 2900 mm is out of range"),
    ("F15 29 114e3 0-4-6 0.06 0.101 Estes\n0.1 10\n0.2 0\n", "length 114e3 mm is out of range"),
    ("F15 29 114 0-4-6 0.06 1010 Estes\n0.1 10\n0.2 0\n", "total mass 1010 kg is out of range"),
])
def test_implausible_motor_files_are_refused(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "m.eng"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(MotorFileError) as info:
        read_eng(path)
    assert fragment in str(info.value) and str(path) in str(info.value) and "\n" not in str(info.value)


def test_non_utf8_motor_file(tmp_path: Path) -> None:
    path = tmp_path / "m.eng"
    path.write_bytes(_HEADER.encode() + b"0.1 \xff\n")
    with pytest.raises(MotorFileError, match="not UTF-8"):
        read_eng(path)


def test_a_300_character_motor_name() -> None:
    with pytest.raises(MotorFileError, match=r"not a usable file name") as info:
        load_motor("m" * 300 + ".eng")
    assert len(str(info.value)) < 300
