"""Rocket files (TOML) -> validated SI dataclasses, ``--set`` overrides and setpoint programs."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rocket_env.config import (
    DEFAULT_ROCKET,
    ROCKETS_DIR,
    RocketFileError,
    Setpoint,
    apply_overrides,
    builtin_rockets,
    load_rocket,
    parse_setpoint,
    rocket_from_dict,
)
from rocket_env.config.motor import BUILTIN_MOTOR_DIR

TVC = (ROCKETS_DIR / "tvc.toml").read_text(encoding="utf-8")
ACTIVE = (ROCKETS_DIR / "active_fins.toml").read_text(encoding="utf-8")
PASSIVE = (ROCKETS_DIR / "passive.toml").read_text(encoding="utf-8")


def edit(text: str, old: str, new: str) -> str:
    """``text`` with the one occurrence of ``old`` replaced (fails loudly if the file changed)."""
    assert text.count(old) == 1, f"{old!r} occurs {text.count(old)} times in the template"
    return text.replace(old, new, 1)


def drop_section(text: str, header: str) -> str:
    """``text`` without the TOML section that starts at the line ``header`` (up to the next one)."""
    out = re.sub(rf"^{re.escape(header)}[^\n]*\n(?:(?!\[)[^\n]*\n)*", "", text, count=1, flags=re.M)
    assert out != text, header
    return out


def write(tmp_path: Path, text: str, name: str = "rocket.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_text(tmp_path: Path, text: str):
    return load_rocket(write(tmp_path, text))


def error_of(tmp_path: Path, text: str, *fragments: str) -> str:
    """Load ``text`` from a file, expect RocketFileError naming the file and every fragment."""
    path = write(tmp_path, text)
    with pytest.raises(RocketFileError) as info:
        load_rocket(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"
    return msg


def assert_stations(actual, expected) -> None:
    """Body stations are a tuple of (x_m, diameter_m) float tuples equal to ``expected`` in SI."""
    assert isinstance(actual, tuple) and all(isinstance(st, tuple) and len(st) == 2 for st in actual), actual
    np.testing.assert_allclose(np.array(actual), np.array(expected), rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# The built-in rockets
# ---------------------------------------------------------------------------------------------


def test_builtin_rockets_listed():
    assert builtin_rockets() == ["active_fins", "passive", "tvc"]
    for name in builtin_rockets():
        assert load_rocket(name).source == str(ROCKETS_DIR / f"{name}.toml")


def test_tvc_rocket_holds_si_values():
    r = load_rocket("tvc")
    assert r.name == "TVC demo (66 mm, Estes F15)"
    assert r.body.nose_shape == "ogive"
    assert_stations(r.body.stations_m, ((0.2, 0.066), (1.0, 0.066)))
    assert r.body.nose_length_m == pytest.approx(0.2)
    assert r.body.length_m == pytest.approx(1.0)
    assert r.body.max_diameter_m == pytest.approx(0.066)
    assert r.fins == ()
    assert r.control_fins is None

    m = r.mass
    assert (m.liftoff_kg, m.burnout_kg) == (0.65, 0.60)
    assert (m.iy_liftoff_kg_m2, m.iy_burnout_kg_m2) == (0.0662, 0.0601)
    assert (m.cg_liftoff_m, m.cg_burnout_m) == (0.55, 0.51)

    assert r.motor.motor.name == "F15"
    assert r.motor.motor.manufacturer == "Estes"
    assert r.motor.motor.burn_time_s == pytest.approx(3.45, abs=1e-9)
    assert r.motor.mount_m == pytest.approx(0.90)
    assert r.motor.thrust_scale == 1.0
    assert r.motor.ignition_delay_s == 0.0

    a = r.actuator
    assert a.kind == "tvc"
    assert a.max_angle_rad == pytest.approx(math.radians(10), rel=1e-12)
    assert a.misalignment_rad == pytest.approx(math.radians(2), rel=1e-12)
    assert a.servo_resolution_rad == pytest.approx(math.radians(1), rel=1e-12)
    assert (a.reduction, a.servo_period_s, a.servo_compensation) == (5.0, 0.02, 2.1)

    assert r.aero.surface_roughness_m == pytest.approx(60e-6, rel=1e-12)
    assert r.aero.cd0 is None and r.aero.cd_mach is None
    env = r.environment
    assert (env.wind_speed_m_s, env.gust_sd_m_s, env.gust_period_s) == (2.0, 0.1, 0.1)
    assert env.rail_angle_rad == 0.0 and env.gravity_m_s2 == 9.80665

    s = r.simulation
    assert (s.physics_dt_s, s.controller_dt_s, s.duration_s, s.integrator) == (0.001, 0.01, 10.0, "rk4")
    assert s.substeps == 10
    assert s.tumble_angle_rad == pytest.approx(math.pi / 2, rel=1e-12)

    c = r.controller
    assert (c.kp, c.ki, c.kd, c.reference_thrust_n, c.setpoint) == (0.6, 0.05, 0.2, 30.0, "zero")


def test_default_rocket_is_tvc():
    assert DEFAULT_ROCKET == ROCKETS_DIR / "tvc.toml"
    assert load_rocket() == load_rocket("tvc")
    assert load_rocket(None).source == str(DEFAULT_ROCKET)


def test_active_fins_rocket():
    r = load_rocket("active_fins")
    assert [f.name for f in r.fins] == ["tail", "canards"]
    tail, canards = r.fins
    assert (tail.role, tail.attached, tail.count) == ("stabilisation", True, 4)
    assert (canards.role, canards.attached, canards.count) == ("control", False, 4)
    assert r.control_fins is canards
    assert tail.span_m == pytest.approx(0.047) and canards.span_m == pytest.approx(0.037)
    assert tail.root_le_m + tail.root_chord_m == pytest.approx(r.body.length_m)

    assert r.actuator.kind == "fin"
    assert r.actuator.max_angle_rad == pytest.approx(math.radians(30), rel=1e-12)
    assert r.actuator.reduction == 1.0
    assert r.actuator.misalignment_rad == pytest.approx(math.radians(0.1), rel=1e-12)

    # no burnout values in the file: they default to the liftoff values
    m = r.mass
    assert m.burnout_kg == m.liftoff_kg == 1.0
    assert m.iy_burnout_kg_m2 == m.iy_liftoff_kg_m2 == 0.0662
    assert m.cg_burnout_m == m.cg_liftoff_m == 0.55

    assert r.motor.motor.name == "G12"
    assert r.motor.mount_m == pytest.approx(1.0)
    assert r.simulation.duration_s == 15.0
    assert (r.controller.kp, r.controller.ki, r.controller.kd) == (3.0, 0.5, 0.3)


def test_passive_rocket():
    r = load_rocket("passive")
    assert r.actuator.kind == "none"
    assert len(r.fins) == 1 and r.fins[0].name == "tail" and r.fins[0].role == "stabilisation"
    assert r.control_fins is None
    assert_stations(r.body.stations_m, ((0.2, 0.05), (1.0, 0.05)))
    assert r.motor.motor.name == "F15"
    assert r.motor.mount_m == pytest.approx(r.body.length_m)  # no mount_m: defaults to the body end
    assert (r.mass.liftoff_kg, r.mass.burnout_kg) == (0.452, 0.390)


# ---------------------------------------------------------------------------------------------
# Units
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("spelling", ["span_mm = 47", "span_m = 0.047", "span_cm = 4.7", "span = 0.047"])
def test_length_suffixes_are_equivalent(tmp_path, spelling):
    r = load_text(tmp_path, edit(ACTIVE, "span_m = 0.047", spelling))
    assert r.fins[0].span_m == pytest.approx(0.047, rel=1e-12)
    assert r.fins[1].span_m == pytest.approx(0.037, rel=1e-12)


@pytest.mark.parametrize(
    "spelling",
    [
        "stations_mm = [[200, 66], [1000, 66]]",
        "stations_cm = [[20, 6.6], [100, 6.6]]",
        "stations_m = [[0.2, 0.066], [1.0, 0.066]]",
        "stations = [[0.2, 0.066], [1.0, 0.066]]",
    ],
)
def test_station_suffixes_are_equivalent(tmp_path, spelling):
    r = load_text(tmp_path, edit(TVC, "stations_mm = [[200, 66], [1000, 66]]", spelling))
    assert_stations(r.body.stations_m, ((0.2, 0.066), (1.0, 0.066)))


@pytest.mark.parametrize(
    "spelling", ["max_angle_deg = 10", f"max_angle_rad = {math.radians(10)!r}", "max_angle = 10"]
)
def test_angle_suffixes_are_equivalent(tmp_path, spelling):
    r = load_text(tmp_path, edit(TVC, "max_angle_deg = 10", spelling))
    assert r.actuator.max_angle_rad == pytest.approx(math.radians(10), rel=1e-12)


def test_other_units(tmp_path):
    text = edit(TVC, "cg_liftoff_m = 0.55", "cg_liftoff_mm = 550")
    text = edit(text, "mount_m = 0.90", "mount_cm = 85")
    text = edit(text, "misalignment_deg = 2", "misalignment_rad = -0.01")
    text = edit(text, "surface_roughness_mm = 0.06", "surface_roughness = 0.0001")
    r = load_text(tmp_path, text)
    assert r.mass.cg_liftoff_m == pytest.approx(0.55, rel=1e-12)
    assert r.motor.mount_m == pytest.approx(0.85, rel=1e-12)
    assert r.actuator.misalignment_rad == -0.01
    assert r.aero.surface_roughness_m == pytest.approx(1e-4, rel=1e-12)


def test_unit_implied_short_names(tmp_path):
    """``wind_speed`` for ``wind_speed_m_s``: a key whose unit is fixed may drop its unit."""
    text = edit(TVC, "wind_speed_m_s = 2.0", "wind_speed = 3.5")
    text = edit(text, "liftoff_kg = 0.65", "liftoff = 0.7")
    r = load_text(tmp_path, text)
    assert r.environment.wind_speed_m_s == 3.5
    assert r.mass.liftoff_kg == 0.7


@pytest.mark.parametrize(
    "old, twice, fragments",
    [
        ("span_m = 0.047", "span_m = 0.047\nspan_mm = 47", ("[fins.", "span_mm", "47", "given twice", "span_m")),
        ("span_m = 0.047", "span_m = 0.047\nspan = 0.047", ("[fins.", "span", "given twice", "span_m")),
        ("max_angle_deg = 30", "max_angle_deg = 30\nmax_angle_rad = 0.5", ("[actuator]", "max_angle_rad", "0.5",
                                                                         "given twice", "max_angle_deg")),
        ("wind_speed_m_s = 2.0", "wind_speed_m_s = 2.0\nwind_speed = 2.0", ("[environment]", "wind_speed",
                                                                           "given twice", "wind_speed_m_s")),
    ],
)
def test_key_given_twice_is_an_error(tmp_path, old, twice, fragments):
    error_of(tmp_path, edit(ACTIVE, old, twice), *fragments)


# ---------------------------------------------------------------------------------------------
# Bad files: every one names the file, the section and field, the value and what is allowed
# ---------------------------------------------------------------------------------------------

STATIONS = "stations_mm = [[200, 66], [1000, 66]]"

BAD_FILES = {
    "negative mass": (TVC, "liftoff_kg = 0.65", "liftoff_kg = -0.65", ("[mass]", "liftoff_kg = -0.65", ">= 0.01")),
    "zero mass": (TVC, "liftoff_kg = 0.65", "liftoff_kg = 0", ("[mass]", "liftoff_kg = 0:", ">= 0.01")),
    "zero inertia": (TVC, "iy_liftoff_kg_m2 = 0.0662", "iy_liftoff_kg_m2 = 0.0",
                     ("[mass]", "iy_liftoff_kg_m2 = 0.0", "> 0")),
    "burnout heavier": (TVC, "burnout_kg = 0.60", "burnout_kg = 0.70",
                        ("[mass]", "burnout_kg = 0.7", "<= liftoff_kg", "0.65")),
    "cg at body end": (TVC, "cg_liftoff_m = 0.55", "cg_liftoff_m = 1.0",
                       ("[mass]", "cg_liftoff_m = 1.0", "0 < x_cg < 1 m")),
    "cg aft of body": (TVC, "cg_burnout_m = 0.51", "cg_burnout_m = 1.2",
                       ("[mass]", "cg_burnout_m = 1.2", "0 < x_cg < 1 m")),
    "cg at nose tip": (TVC, "cg_liftoff_m = 0.55", "cg_liftoff_m = 0", ("[mass]", "cg_liftoff_m = 0", "> 0")),
    "cg ahead of nose": (TVC, "cg_burnout_m = 0.51", "cg_burnout_mm = -10",
                         ("[mass]", "cg_burnout_mm = -10", "> 0")),
    "fin zero span": (ACTIVE, "span_m = 0.047", "span_m = 0", ("[fins.", "span_m = 0", "> 0")),
    "fin negative root chord": (ACTIVE, "root_chord_m = 0.20", "root_chord_m = -0.2",
                                ("[fins.", "root_chord_m = -0.2", "> 0")),
    "fin past body end": (ACTIVE, "root_chord_m = 0.20", "root_chord_m = 0.25",
                          ("[fins.tail]", "root_chord", "0.25", "<= body length 1 m")),
    "fin count fraction": (ACTIVE, "count = 4\nattached = true", "count = 2.5\nattached = true",
                           ("[fins.", "count = 2.5", "whole number")),
    "fin count too many": (ACTIVE, "count = 4\nattached = true", "count = 9\nattached = true",
                           ("[fins.", "count = 9", "<= 8")),
    "unknown key": (TVC, "liftoff_kg = 0.65", "liftoff_kg = 0.65\nwet_kg = 1",
                    ("[mass]", "wet_kg = 1", "unknown key", "liftoff_kg", "burnout_kg", "iy_liftoff_kg_m2",
                     "cg_liftoff_m|cm|mm")),
    "unknown key in fins": (ACTIVE, "span_m = 0.047", "span_m = 0.047\nsweep_deg = 30",
                            ("[fins.", "sweep_deg = 30", "unknown key", "root_chord_m|cm|mm", "span_m|cm|mm")),
    "unknown section": (TVC, "[rocket]", "[parachute]\ncd = 1.5\n\n[rocket]",
                        ("[parachute]", "unknown section", "body", "mass", "environment", "controller")),
    "string for number": (TVC, "liftoff_kg = 0.65", 'liftoff_kg = "0.65"',
                          ("[mass]", "liftoff_kg = '0.65'", "must be a number")),
    "number for bool": (TVC, "stop_on_tumble = false", "stop_on_tumble = 0",
                        ("[simulation]", "stop_on_tumble = 0", "true or false")),
    "bool for number": (TVC, "kp = 0.6", "kp = true", ("[controller]", "kp = True", "must be a number")),
    "number for string": (TVC, 'integrator = "rk4"', "integrator = 4",
                          ("[simulation]", "integrator = 4", "'rk4', 'seed'")),
    "nan": (TVC, "liftoff_kg = 0.65", "liftoff_kg = nan", ("[mass]", "liftoff_kg = nan", "finite")),
    "inf": (TVC, "liftoff_kg = 0.65", "liftoff_kg = inf", ("[mass]", "liftoff_kg = inf", "finite")),
    "minus inf": (TVC, "kd = 0.2", "kd = -inf", ("[controller]", "kd = -inf", "finite")),
    "nan station": (TVC, STATIONS, "stations_mm = [[200, 66], [nan, 66]]", ("[body]", "stations_mm", "nan",
                                                                           "finite")),
    "equal stations": (TVC, STATIONS, "stations_m = [[0.2, 0.066], [0.2, 0.066]]",
                       ("[body]", "stations_m = [0.2, 0.066]", "strictly increasing")),
    "decreasing stations": (TVC, STATIONS, "stations_m = [[0.5, 0.066], [0.3, 0.066], [1.0, 0.066]]",
                            ("[body]", "stations_m = [0.3, 0.066]", "strictly increasing", "0.5 m")),
    "station at tip": (TVC, STATIONS, "stations_m = [[0, 0.066], [1.0, 0.066]]",
                       ("[body]", "stations_m", "[0, 0.066]", "x > 0")),
    "zero diameter": (TVC, STATIONS, "stations_m = [[0.2, 0.066], [1.0, 0]]",
                      ("[body]", "stations_m = [1.0, 0", "diameter must be > 0")),
    "empty stations": (TVC, STATIONS, "stations_m = []", ("[body]", "stations_m = []", "non-empty list")),
    "station not a pair": (TVC, STATIONS, "stations_m = [[0.2, 0.066, 1], [1.0, 0.066]]",
                           ("[body]", "stations_m = [0.2, 0.066, 1]", "pair")),
    "missing liftoff mass": (TVC, "liftoff_kg = 0.65\n", "", ("[mass]", "liftoff_kg", "required", ">= 0.01")),
    "missing nose shape": (TVC, 'nose_shape = "ogive"', "", ("[body]", "nose_shape", "required", "'ogive'")),
    "missing fin span": (ACTIVE, "span_m = 0.047\n", "", ("[fins.", "span_m|cm|mm", "required", "> 0")),
    "motor not found": (TVC, 'file = "Estes_F15"', 'file = "no_such_motor.eng"',
                        ("[motor]", "file = 'no_such_motor.eng'", "not found", "Estes_F15", "AeroTech_G12")),
    "mount aft of body": (TVC, "mount_m = 0.90", "mount_m = 1.1", ("[motor]", "mount", "1.1", "<= 1 m")),
    "controller dt not a multiple": (TVC, "controller_dt_s = 0.01", "controller_dt_s = 0.0125",
                                     ("[simulation]", "controller_dt_s = 0.0125", "whole multiple",
                                      "physics_dt_s (0.001 s)")),
    "controller dt shorter than physics": (TVC, "controller_dt_s = 0.01", "controller_dt_s = 0.0005",
                                           ("[simulation]", "controller_dt_s = 0.0005", "whole multiple")),
    "unknown nose shape": (TVC, 'nose_shape = "ogive"', 'nose_shape = "biconic"',
                           ("[body]", "nose_shape = 'biconic'", "one of 'ogive', 'cone'")),
    "unknown actuator kind": (TVC, 'kind = "tvc"', 'kind = "gimbal"',
                              ("[actuator]", "kind = 'gimbal'", "'tvc', 'fin', 'none'")),
    "fin actuator without control fins": (TVC, 'kind = "tvc"', 'kind = "fin"',
                                          ("[actuator]", "kind = 'fin'", "role = 'control'", "found 0")),
    "two control fin sets": (ACTIVE, 'role = "stabilisation"', 'role = "control"',
                             ("[actuator]", "kind = 'fin'", "exactly one", "found 2")),
    "control fins with tvc": (ACTIVE, 'kind = "fin"', 'kind = "tvc"',
                              ("[actuator]", "kind = 'tvc'", "needs kind = 'fin'")),
    "control fins with none": (ACTIVE, 'kind = "fin"', 'kind = "none"',
                               ("[actuator]", "kind = 'none'", "needs kind = 'fin'")),
    "servo travel": (TVC, "reduction = 5", "reduction = 20",
                     ("[actuator]", "reduction = 20", "<= 180 deg")),
    "bad setpoint numbers": (TVC, 'setpoint = "zero"', 'setpoint = "step:abc@1"',
                             ("[controller]", "setpoint = 'step:abc@1'", "must be numbers", "step:10@0.5")),
    "bad setpoint kind": (TVC, 'setpoint = "zero"', 'setpoint = "jump:1@2"',
                          ("[controller]", "setpoint = 'jump:1@2'", "'zero', 'step:DEG@T' or 'ramp:DEG_PER_S@T'")),
    "cd0 and cd_mach": (TVC, "# cd0 = 0.45", "cd0 = 0.45\ncd_mach = [[0.0, 0.45], [0.3, 0.46]]",
                        ("[aero]", "cd_mach", "either cd0 or cd_mach")),
    "invalid toml": (TVC, "liftoff_kg = 0.65", "liftoff_kg = = 0.65", ("not valid TOML", "line 14")),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_file_raises_with_context(tmp_path, case):
    template, old, new, fragments = BAD_FILES[case]
    error_of(tmp_path, edit(template, old, new), *fragments)


def test_station_error_shows_the_value_as_written(tmp_path):
    error_of(tmp_path, edit(TVC, STATIONS, "stations_mm = [[200, 66], [200, 66]]"), "stations_mm = [200, 66]")


@pytest.mark.parametrize("header", ["[body]", "[mass]", "[motor]"])
def test_missing_required_section(tmp_path, header):
    error_of(tmp_path, drop_section(TVC, header), header, "required section is missing")


def test_missing_optional_sections_take_defaults(tmp_path):
    text = TVC
    for header in ("[aero]", "[environment]", "[simulation]", "[controller]", "[rocket]"):
        text = drop_section(text, header)
    r = load_text(tmp_path, text)
    assert r.name == "rocket"  # the file's stem
    assert r.environment.wind_speed_m_s == 0.0 and r.environment.gust_sd_m_s == 0.0
    assert r.simulation.physics_dt_s == 0.001 and r.simulation.integrator == "rk4"
    assert r.controller.setpoint == "zero"


def test_motor_file_relative_to_rocket_file(tmp_path, monkeypatch):
    folder = tmp_path / "rockets"
    folder.mkdir()
    (folder / "my_f15.eng").write_text((BUILTIN_MOTOR_DIR / "Estes_F15.eng").read_text())
    rocket = write(folder, edit(TVC, 'file = "Estes_F15"', 'file = "my_f15.eng"'))
    monkeypatch.chdir(tmp_path)  # the motor path is resolved against the rocket file, not the cwd
    r = load_rocket(rocket)
    assert Path(r.motor.motor.source).resolve() == (folder / "my_f15.eng").resolve()
    assert r.motor.motor.burn_time_s == pytest.approx(3.45, abs=1e-9)


def test_malformed_motor_file(tmp_path, monkeypatch):
    folder = tmp_path / "rockets"
    folder.mkdir()
    (folder / "bad.eng").write_text("F15 29 114 0-4-6-8 0.0600 0.1030 Estes\n   0.1 abc\n   0.2 5\n")
    rocket = write(folder, edit(TVC, 'file = "Estes_F15"', 'file = "bad.eng"'))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(RocketFileError) as info:
        load_rocket(rocket)
    msg = str(info.value)
    for frag in (str(rocket), "[motor]", "file = 'bad.eng'", "bad.eng line 2", "abc"):
        assert frag in msg, msg


def test_rocket_from_dict():
    raw = tomllib.loads(TVC)
    assert rocket_from_dict(raw, source="raw") == replace(load_rocket("tvc"), source="raw")


@pytest.mark.parametrize(("keys", "value", "match"), [
    (("mass", "liftoff_kg"), float("nan"), r"raw: \[mass\] liftoff_kg = nan: must be finite"),  # not from TOML
    (("aero",), 3, r"raw: \[aero\] = 3: must be a table"),
    (("fins",), {"name": "tail"}, r"fins = .*must be an array of tables"),
], ids=["nan", "section_not_a_table", "fins_not_an_array"])
def test_rocket_from_dict_validates_what_a_dict_can_hold(keys, value, match):
    """A dict can hold what a TOML file cannot (NaN, a number for a section): checked all the same."""
    raw = tomllib.loads(TVC)
    table = raw
    for key in keys[:-1]:
        table = table[key]
    table[keys[-1]] = value
    with pytest.raises(RocketFileError, match=match):
        rocket_from_dict(raw, source="raw")


def test_fin_set_names_must_be_unique(tmp_path):
    error_of(tmp_path, edit(ACTIVE, 'name = "canards"', 'name = "tail"'), "[[fins]] name", "unique")


# ---------------------------------------------------------------------------------------------
# --set overrides
# ---------------------------------------------------------------------------------------------


def test_override_unit_implied_names():
    r = load_rocket("tvc", ["environment.wind_speed=0", "environment.gust_sd=0", "actuator.misalignment=0"])
    assert r.environment.wind_speed_m_s == 0.0
    assert r.environment.gust_sd_m_s == 0.0
    assert r.actuator.misalignment_rad == 0.0
    assert r.environment.gust_period_s == 0.1  # untouched
    assert r.source == f"{ROCKETS_DIR / 'tvc.toml'} (with --set overrides)"


def test_override_replaces_other_unit_spellings():
    raw = tomllib.loads(TVC)
    out = apply_overrides(raw, ["body.stations_mm=[[200,66],[1200,66]]", "motor.mount_mm=850"])
    assert out["body"]["stations_mm"] == [[200, 66], [1200, 66]]
    assert "mount_m" not in out["motor"] and out["motor"]["mount_mm"] == 850
    assert raw["motor"]["mount_m"] == 0.90  # the input tables are not modified

    r = load_rocket("tvc", ["body.stations_mm=[[200,66],[1200,66]]", "motor.mount_mm=850"])
    assert_stations(r.body.stations_m, ((0.2, 0.066), (1.2, 0.066)))
    assert r.body.length_m == pytest.approx(1.2)
    assert r.motor.mount_m == pytest.approx(0.85, rel=1e-12)


def test_override_in_another_unit_replaces_the_file_key():
    r = load_rocket("tvc", ["body.stations_m=[[0.25, 0.05], [1.1, 0.05]]", "actuator.max_angle_rad=0.1"])
    assert r.body.stations_m == ((0.25, 0.05), (1.1, 0.05))
    assert r.actuator.max_angle_rad == 0.1
    # the last override of a field wins, whatever its unit
    assert load_rocket("tvc", ["motor.mount_m=0.8", "motor.mount_cm=85"]).motor.mount_m == pytest.approx(0.85)


def test_override_fin_set_by_name_and_index():
    r = load_rocket("active_fins", ["fins.tail.span_mm=50"])
    assert r.fins[0].span_m == pytest.approx(0.050, rel=1e-12)
    assert r.fins[1].span_m == pytest.approx(0.037, rel=1e-12)
    r = load_rocket("active_fins", ["fins.1.span_cm=3", "fins.canards.count=2"])
    assert r.fins[1].span_m == pytest.approx(0.03, rel=1e-12) and r.fins[1].count == 2
    assert r.fins[0].span_m == pytest.approx(0.047, rel=1e-12)


def test_override_mapping_and_strings():
    r = load_rocket("tvc", {"environment.wind_speed_m_s": 1.5, "controller.setpoint": "step:10@0.5"})
    assert r.environment.wind_speed_m_s == 1.5
    assert r.controller.setpoint == "step:10@0.5"
    r = load_rocket("tvc", ['controller.setpoint="ramp:5@1"', "body.nose_shape=cone", "rocket.name=X"])
    assert (r.controller.setpoint, r.body.nose_shape, r.name) == ("ramp:5@1", "cone", "X")
    # a section the file lacks is created
    assert load_rocket("passive", ["aero.cd0=0.5"]).aero.cd0 == 0.5


@pytest.mark.parametrize(
    "override, fragments",
    [
        ("mass.liftoff_kg=-1", ("[mass]", "liftoff_kg = -1", ">= 0.01")),
        ("mass.liftoff_kg=abc", ("[mass]", "liftoff_kg = 'abc'", "must be a number")),
        ("mass.liftoff_kg=nan", ("[mass]", "liftoff_kg = nan", "finite")),
        ("mass.burnout_kg=0.7", ("[mass]", "burnout_kg = 0.7", "<= liftoff_kg")),
        ("body.stations_mm=[[200,66],[100,66]]", ("[body]", "stations_mm", "strictly increasing")),
        ("simulation.stop_on_tumble=1", ("[simulation]", "stop_on_tumble = 1", "true or false")),
        ("simulation.controller_dt_s=0.0015", ("[simulation]", "controller_dt_s = 0.0015", "whole multiple")),
        ("actuator.kind=fin", ("[actuator]", "kind = 'fin'", "role = 'control'")),
        ("controller.setpoint=step", ("[controller]", "setpoint = 'step'", "'zero'")),
        ("mass.wet_kg=1", ("[mass]", "wet_kg = 1", "unknown key", "liftoff_kg")),
    ],
)
def test_bad_override_value_is_validated_like_the_file(override, fragments):
    with pytest.raises(RocketFileError) as info:
        load_rocket("tvc", [override])
    msg = str(info.value)
    assert f"{ROCKETS_DIR / 'tvc.toml'} (with --set overrides)" in msg
    for frag in fragments:
        assert frag in msg, msg


@pytest.mark.parametrize(
    "override, fragment",
    [
        ("parachute.cd=1", "--set parachute.cd: expected SECTION.FIELD"),
        ("mass=1", "--set mass: expected SECTION.FIELD"),
        ("mass.liftoff.kg=1", "--set mass.liftoff.kg: expected SECTION.FIELD"),
        ("fins.span_m=0.05", "--set fins.span_m: expected SECTION.FIELD"),
        ("fins.nosuch.span_m=0.05", "no fin set 'nosuch'"),
        ("fins.7.span_m=0.05", "no fin set '7'"),
        ("mass.liftoff_kg", "expected SECTION.FIELD=VALUE"),
        ("=1", "expected SECTION.FIELD"),
    ],
)
def test_malformed_override(override, fragment):
    with pytest.raises(RocketFileError, match=re.escape(fragment)):
        load_rocket("active_fins", [override])


def test_override_lists_sections_and_fin_sets():
    with pytest.raises(RocketFileError) as info:
        load_rocket("active_fins", ["parachute.cd=1"])
    assert "environment" in str(info.value) and "fins.NAME.FIELD" in str(info.value)
    with pytest.raises(RocketFileError) as info:
        load_rocket("active_fins", ["fins.nosuch.span_m=0.05"])
    assert "tail" in str(info.value) and "canards" in str(info.value)


def test_overrides_do_not_touch_the_file(tmp_path):
    path = write(tmp_path, TVC)
    before = path.read_bytes()
    mtime = path.stat().st_mtime_ns
    r = load_rocket(path, ["mass.liftoff_kg=0.7", "motor.mount_mm=850", "environment.wind_speed=0"])
    assert (r.mass.liftoff_kg, r.environment.wind_speed_m_s) == (0.7, 0.0)
    assert path.read_bytes() == before and path.stat().st_mtime_ns == mtime
    r = load_rocket(path)
    assert (r.mass.liftoff_kg, r.motor.mount_m, r.environment.wind_speed_m_s) == (0.65, 0.90, 2.0)
    assert r.source == str(path)


def test_no_overrides_same_as_none():
    assert load_rocket("tvc", []) == load_rocket("tvc") == load_rocket("tvc", None)


# ---------------------------------------------------------------------------------------------
# Setpoint programs
# ---------------------------------------------------------------------------------------------


def test_parse_setpoint():
    assert parse_setpoint("zero") == Setpoint() == Setpoint("zero", 0.0, 0.0)
    assert parse_setpoint(" Zero ") == Setpoint()
    assert parse_setpoint("0").kind == "zero"
    s = parse_setpoint("step:10@0.5")
    assert s.kind == "step" and s.t_s == 0.5
    assert s.value == pytest.approx(math.radians(10), rel=1e-12)
    r = parse_setpoint("ramp:15@0.5")
    assert r.kind == "ramp" and r.t_s == 0.5
    assert r.value == pytest.approx(math.radians(15), rel=1e-12)
    assert parse_setpoint("step:-5@0").t_s == 0.0
    assert parse_setpoint("step:-5@0").value == pytest.approx(math.radians(-5), rel=1e-12)
    assert s.describe() == "step 10 deg at 0.5 s"
    assert r.describe() == "ramp 15 deg/s at 0.5 s"
    assert Setpoint().describe() == "zero"


@pytest.mark.parametrize(
    "text", ["step", "step:", "step:abc@1", "step:10@x", "jump:1@2", "step:10@-1", "ramp:5@-0.1", "step:inf@1",
             "step:nan@1", "step:10@inf", "step:10", "ramp:5@", "step:200@1", "ramp:600@1", "step:10@1e5"],
)
def test_parse_setpoint_errors(text):
    with pytest.raises(ValueError) as info:
        parse_setpoint(text)
    assert "\n" not in str(info.value)


def test_setpoint_without_time_names_the_format():
    with pytest.raises(ValueError, match=r"'step:10': the input time @T is missing; allowed: 'step:DEG@T'"):
        parse_setpoint("step:10")


def test_setpoint_at():
    step = parse_setpoint("step:10@0.5")
    assert step.at(0.0) == 0.0 and step.at(0.49) == 0.0
    assert step.at(0.5) == pytest.approx(math.radians(10), rel=1e-12)
    assert step.at(3.0) == pytest.approx(math.radians(10), rel=1e-12)
    assert isinstance(step.at(1.0), float)

    ramp = parse_setpoint("ramp:15@0.5")
    assert ramp.at(0.2) == 0.0 and ramp.at(0.5) == 0.0
    assert ramp.at(2.5) == pytest.approx(math.radians(15) * 2.0, rel=1e-12)

    t = np.linspace(0.0, 2.0, 201)
    np.testing.assert_allclose(step.at(t), np.where(t >= 0.5, math.radians(10), 0.0), rtol=1e-12)
    np.testing.assert_allclose(ramp.at(t), np.where(t >= 0.5, math.radians(15) * (t - 0.5), 0.0), rtol=1e-12,
                               atol=1e-15)
    assert step.at(t).shape == t.shape
    zero = parse_setpoint("zero").at(t)
    assert zero.shape == t.shape and not zero.any()
    assert parse_setpoint("zero").at(1.0) == 0.0


# ---------------------------------------------------------------------------------------------
# Built-in names and missing files
# ---------------------------------------------------------------------------------------------


def test_builtin_name_resolution():
    assert load_rocket("active_fins").actuator.kind == "fin"
    assert load_rocket("active_fins.toml").source == str(ROCKETS_DIR / "active_fins.toml")


def test_local_file_wins_over_builtin_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path, edit(PASSIVE, "liftoff_kg = 0.452", "liftoff_kg = 0.5"), name="passive.toml")
    assert load_rocket("passive.toml").mass.liftoff_kg == 0.5
    assert load_rocket("passive").mass.liftoff_kg == 0.452


@pytest.mark.parametrize("name", ["no_such_rocket.toml", "no_such_rocket", "missing/dir/tvc.toml"])
def test_missing_rocket_file_lists_builtins(tmp_path, name):
    path = tmp_path / name
    with pytest.raises(RocketFileError) as info:
        load_rocket(path)
    msg = str(info.value)
    assert str(path) in msg and "not found" in msg
    for builtin in ("active_fins", "passive", "tvc"):
        assert builtin in msg


def test_set_finds_an_unnamed_fin_set_by_its_default_name(tmp_path):
    text = Path(load_rocket("passive").source).read_text().replace('name = "tail"\n', "")
    path = write(tmp_path, text)
    r = load_rocket(path, ["fins.fins0.span_mm=30"])
    assert r.fins[0].name == "fins0" and r.fins[0].span_m == pytest.approx(0.030)


# -- untrusted files: one-line errors naming the file, never a traceback; plausibility limits --------------------


def one_line_error(path: Path, overrides: list[str] | None = None) -> str:
    with pytest.raises(RocketFileError) as info:
        load_rocket(path, overrides)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


def test_non_utf8_bytes_name_the_file(tmp_path):
    path = tmp_path / "rocket.toml"
    path.write_bytes(TVC.encode() + b"\n# \xff\xfe\n")
    assert "not UTF-8" in one_line_error(path)


def test_a_310_digit_integer_is_out_of_range(tmp_path):
    msg = one_line_error(write(tmp_path, edit(TVC, "liftoff_kg = 0.65", "liftoff_kg = " + "9" * 310)))
    assert "liftoff_kg" in msg and "out of range" in msg and len(msg) < 300


def test_fins_that_are_not_tables(tmp_path):
    assert "fins = [1]: must be an array of tables" in one_line_error(write(tmp_path, "fins = [1]\n" + TVC))


def test_a_300_character_motor_file_name(tmp_path):
    text = edit(TVC, 'file = "Estes_F15"', 'file = "' + "a" * 300 + '.eng"')
    msg = one_line_error(write(tmp_path, text))
    assert "[motor] file" in msg and "not a usable file name" in msg and len(msg) < 400


def test_a_300_character_rocket_file_name():
    with pytest.raises(RocketFileError, match="not a usable file name"):
        load_rocket("/tmp/" + "r" * 300 + ".toml")


@pytest.mark.parametrize(("old", "new", "fragment"), [
    ("tip_chord_m = 0.04", "tip_chord_m = 5e236",
     "tip_chord_m = 5e+236: out of range; allowed: a finite number in [0, 1] m"),
    ("span_m = 0.027", "span_m = 5e-324", "span_m = 5e-324: out of range"),
    ("span_m = 0.027", "span_m = 3.0", "(at most 5 body diameters)"),
    ("tip_le_offset_m = 0.02", "tip_le_offset_m = 7.7e8", "tip_le_offset_m = 770000000.0: out of range"),
    ("root_le_m = 0.93", "root_le_m = 0.05", "(behind the nose)"),
    ("thickness_m = 0.003", "thickness_m = 0.1", "thickness_m = 0.1: out of range"),
    ("stations_mm = [[200, 50], [1000, 50]]", "stations_m = [[200, 50], [1000, 66]]", "body length_m"),
    ("stations_mm = [[200, 50], [1000, 50]]", "stations_mm = [[200, 50], [1000, 900]]", "body diameter_m"),
    ("liftoff_kg = 0.452", "liftoff_kg = 452", "liftoff_kg = 452: out of range"),
    ("iy_liftoff_kg_m2 = 0.0662", "iy_liftoff_kg_m2 = 6.62", "at most mass x (length^2 + diameter^2) / 4"),
])
def test_implausible_rockets_are_refused(tmp_path, old, new, fragment):
    assert fragment in one_line_error(write(tmp_path, edit(PASSIVE, old, new)))


def test_mount_unit_slip_is_caught(tmp_path):
    msg = one_line_error(write(tmp_path, edit(TVC, "mount_m = 0.90", "mount_mm = 0.90")))
    assert "[motor] mount" in msg and "0.2 m <= x_t <= 1 m" in msg


@pytest.mark.parametrize(("override", "fragment"), [
    ("motor.ignition_delay_s=1e39", "ignition_delay_s = 1e+39: out of range; allowed: a number >= 0 and <= 10"),
    ("motor.thrust_scale=10", None),  # an F15 at x10 still peaks under the thrust limit
    ("environment.wind_speed_m_s=-100", "wind_speed_m_s = -100: out of range"),
    ("mass.cg_liftoff_m=5", "CG must lie inside the body"),
])
def test_set_overrides_meet_the_same_limits(override, fragment):
    if fragment is None:
        load_rocket("tvc", [override])
        return
    with pytest.raises(RocketFileError) as info:
        load_rocket("tvc", [override])
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_every_builtin_rocket_is_plausible():
    for name in builtin_rockets():
        load_rocket(name)


def test_a_gust_period_too_short_to_tabulate_is_refused():
    """Found by the reader fuzz: gust_period_s = 1e-300 was accepted and the flight's gust table
    (duration / period samples) overflowed numpy ("Maximum allowed dimension exceeded")."""
    with pytest.raises(ValueError, match=r"gust_period_s = 1e-300: out of range; allowed: a number >= 0.001"):
        load_rocket("tvc", ["environment.gust_period_s=1e-300"])
