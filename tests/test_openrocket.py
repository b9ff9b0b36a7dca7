"""OpenRocket import (rocket_env.config.openrocket), the nose shapes it needs, and multi-motor RASP files.

Real inputs: OpenRocket's own example designs and its RASAero motor list, read at run time from
``$ROCKET_ENV_OPENROCKET_DIR`` or ``<repo>/../shared/openrocket`` (GPL-3.0 files, not copied into the
project); the tests on them skip, saying why, where the folder is absent. Synthetic designs written
here (small rocket.ork XML documents of our own) cover the importer everywhere.
"""

from __future__ import annotations

import io
import math
import os
import zipfile
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiments.cli import main
from rocket_env.config import Body, load_rocket
from rocket_env.config.motor import MotorFileError, find_motor, read_eng, read_eng_all
from rocket_env.config.openrocket import (
    OPENROCKET_DEFAULTS,
    OrkFileError,
    import_ork,
    rocket_from_ork,
    write_rocket_toml,
)
from rocket_env.config.rocket import NOSE_SHAPES, nose_radius, radius_profile
from rocket_env.physics.body import (
    KIND_FRUSTUM,
    KIND_OGIVE,
    OGIVE_CENTROID_FACTOR,
    OGIVE_PLAN_AREA_FACTOR,
    body_components,
    nose_properties,
)
from rocket_env.sim import simulate

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("ROCKET_ENV_OPENROCKET_DIR", REPO.parent / "shared" / "openrocket"))
LIBRARY = SHARED / "RASAero_Motors.eng"
needs_shared = pytest.mark.skipif(
    not (SHARED / "A simple model rocket.ork").is_file() or not LIBRARY.is_file(),
    reason=f"OpenRocket example designs not found in {SHARED} (set ROCKET_ENV_OPENROCKET_DIR)",
)


def design(name: str) -> Path:
    return SHARED / f"{name}.ork"


# ---------------------------------------------------------------------------------------------
# Synthetic designs
# ---------------------------------------------------------------------------------------------

CONFIG = "c0ffee00-0000-0000-0000-000000000001"
CARDBOARD = '<material type="bulk" density="680.0">Cardboard</material>'


def motor_mount(maker: str = "Estes", designation: str = "D12", overhang: float = 0.0) -> str:
    return (f"<motormount><overhang>{overhang}</overhang><motor configid=\"{CONFIG}\"><manufacturer>{maker}"
            f"</manufacturer><designation>{designation}</designation><length>0.07</length></motor></motormount>")


def nose(shape: str = "ogive", param: float = 1.0, length: float = 0.15, radius: str = "0.02",
         thickness: str = "0.002", extra: str = "") -> str:
    return (f"<nosecone><name>Nose</name>{CARDBOARD}<length>{length}</length><thickness>{thickness}</thickness>"
            f"<shape>{shape}</shape><shapeparameter>{param}</shapeparameter><aftradius>{radius}</aftradius>"
            f"{extra}</nosecone>")


def tube(inner: str, length: float = 0.5, radius: str = "auto 0.02", name: str = "Body", extra: str = "") -> str:
    return (f"<bodytube><name>{name}</name>{CARDBOARD}<length>{length}</length><thickness>0.001</thickness>"
            f"<radius>{radius}</radius>{extra}<subcomponents>{inner}</subcomponents></bodytube>")


def trapezoid(name: str = "Fins", count: int = 4, offset: float = 0.0, extra: str = "") -> str:
    return (f"<trapezoidfinset><name>{name}</name><fincount>{count}</fincount><axialoffset method=\"bottom\">"
            f"{offset}</axialoffset>{CARDBOARD}<thickness>0.003</thickness><cant>0.0</cant><rootchord>0.08"
            f"</rootchord><tipchord>0.04</tipchord><sweeplength>0.03</sweeplength><height>0.05</height>{extra}"
            "</trapezoidfinset>")


def mount_tube(designation: str = "D12", overhang: float = 0.0) -> str:
    return (f"<innertube><name>Mount</name><axialoffset method=\"bottom\">0.0</axialoffset>{CARDBOARD}"
            f"<length>0.1</length><outerradius>0.0125</outerradius><thickness>0.0005</thickness>"
            f"<clusterconfiguration>single</clusterconfiguration>{motor_mount('Estes', designation, overhang)}"
            "</innertube>")


def document(stages: str, version: str = "1.10") -> str:
    return (f"<?xml version='1.0' encoding='utf-8'?><openrocket version=\"{version}\" creator=\"test\"><rocket>"
            f"<name>Synthetic</name><motorconfiguration configid=\"{CONFIG}\" default=\"true\"><stage number=\"0\" "
            f"active=\"true\"/></motorconfiguration><subcomponents>{stages}</subcomponents></rocket></openrocket>")


def stage(parts: str, name: str = "Sustainer") -> str:
    return f"<stage><name>{name}</name><subcomponents>{parts}</subcomponents></stage>"


def basic_parts(fins: str | None = None, nose_xml: str | None = None, inner_extra: str = "") -> str:
    return (nose_xml or nose()) + tube((fins if fins is not None else trapezoid()) + mount_tube() + inner_extra)


def write_ork(path: Path, xml: str | bytes) -> Path:
    data = xml.encode() if isinstance(xml, str) else xml
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("rocket.ork", data)
    path.write_bytes(buf.getvalue())
    return path


@pytest.fixture
def basic(tmp_path: Path) -> Path:
    return write_ork(tmp_path / "basic.ork", document(stage(basic_parts())))


# ---------------------------------------------------------------------------------------------
# Nose shapes
# ---------------------------------------------------------------------------------------------


def test_tangent_ogive_and_cone_rows_are_the_seeds() -> None:
    st_ = ((0.2, 0.066), (1.0, 0.066))
    ogive = body_components("ogive", st_)
    assert ogive[0].tolist() == [0.0, 0.2, 0.0, 0.033, KIND_OGIVE, OGIVE_PLAN_AREA_FACTOR * 0.2 * 0.066,
                                 OGIVE_CENTROID_FACTOR * 0.2, math.pi * 0.033 * 0.033]
    assert np.array_equal(body_components("ogive", st_, 1.0), ogive)
    cone = body_components("cone", st_)
    assert cone[0, 4] == KIND_FRUSTUM and cone[0, 6] == pytest.approx(2.0 / 3.0 * 0.2, rel=1e-15)
    x = np.linspace(0.0, 1.0, 101)
    assert np.array_equal(radius_profile("ogive", st_, x), radius_profile("ogive", st_, x, 1.0))


@pytest.mark.parametrize("shape,param", [("ogive", 0.5), ("ogive", 1.0), ("cone", None), ("ellipsoid", None),
                                         ("power", 0.3), ("power", 0.75), ("parabolic", 0.5), ("parabolic", 1.0),
                                         ("haack", 0.0), ("haack", 1.0 / 3.0)])
def test_nose_shapes_meet_the_shoulder_and_integrate(shape: str, param: float | None) -> None:
    ln, rn = 0.3, 0.05
    assert float(nose_radius(shape, param, ln, rn, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert float(nose_radius(shape, param, ln, rn, ln)) == pytest.approx(rn, rel=1e-9)
    x = np.linspace(0.0, ln, 2_000_001)
    r = nose_radius(shape, param, ln, rn, x)
    plan, centroid, volume, cp = nose_properties(shape, param, ln, rn)
    assert plan == pytest.approx(np.trapezoid(2 * r, x), rel=1e-5)
    assert centroid == pytest.approx(np.trapezoid(2 * r * x, x) / np.trapezoid(2 * r, x), rel=1e-5)
    assert volume == pytest.approx(np.trapezoid(np.pi * r * r, x), rel=1e-5)
    assert cp == pytest.approx(ln - volume / (math.pi * rn * rn), rel=1e-12)


def test_nose_closed_forms() -> None:
    """Exact figures: cone CP 2/3 L and volume pi R^2 L / 3, ellipsoid volume 2/3 pi R^2 L, a
    power-1/2 nose plan area 4/3 R L, a full parabola volume pi R^2 L 8/15, the tangent ogive CP
    near the seed's 0.4625 L."""
    ln, rn = 0.3, 0.05
    _, _, v, cp = nose_properties("cone", None, ln, rn)
    assert (v, cp) == (pytest.approx(math.pi * rn ** 2 * ln / 3, rel=1e-10), pytest.approx(2 * ln / 3, rel=1e-10))
    assert nose_properties("ellipsoid", None, ln, rn)[2] == pytest.approx(2 / 3 * math.pi * rn ** 2 * ln, rel=1e-8)
    assert nose_properties("power", 0.5, ln, rn)[0] == pytest.approx(4 / 3 * rn * ln, rel=1e-8)
    assert nose_properties("parabolic", 1.0, ln, rn)[2] == pytest.approx(8 / 15 * math.pi * rn ** 2 * ln, rel=1e-8)
    assert nose_properties("ogive", 1.0, ln, rn)[3] / ln == pytest.approx(0.4625, abs=0.002)


def test_secant_ogive_is_an_arc_between_cone_and_tangent_ogive() -> None:
    ln, rn = 0.3, 0.05
    x = np.linspace(0.0, ln, 301)
    cone, secant, tangent = (nose_radius(s, p, ln, rn, x) for s, p in (("cone", None), ("ogive", 0.5),
                                                                       ("ogive", 1.0)))
    assert np.all(cone <= secant + 1e-12) and np.all(secant <= tangent + 1e-12)
    # a circle: every point at one distance from one centre (on the axis' normal through x = L/p)
    rc = math.sqrt((ln**2 + rn**2) * ((1.5 * ln) ** 2 + (0.5 * rn) ** 2) / (4 * (0.5 * rn) ** 2))
    y0 = math.sqrt(rc**2 - (ln / 0.5) ** 2)
    assert np.allclose((x - ln / 0.5) ** 2 + (secant + y0) ** 2, rc**2, rtol=1e-12)


@pytest.mark.parametrize("ln,rn", [(0.3, 0.05), (0.2, 0.033), (0.03, 0.05)])
def test_tangent_ogive_is_openrockets_arc(ln: float, rn: float) -> None:
    """The tangent ogive (written in the seed's form) is OpenRocket's ogive arc at parameter 1,
    a nose shorter than its radius scaled as OpenRocket does (at length = radius the tip radius is
    a difference of near-equal squares: within 1e-7 R); the body profile's nose is it."""
    x = np.linspace(0.0, ln, 401)
    big_l, xs = max(ln, rn), x * max(ln, rn) / ln
    rc = math.sqrt((big_l**2 + rn**2) * (big_l**2 + rn**2) / (4 * rn**2))
    arc = np.sqrt(np.maximum(rc**2 - (big_l - xs) ** 2, 0.0)) - math.sqrt(max(rc**2 - big_l**2, 0.0))
    assert np.allclose(nose_radius("ogive", 1.0, ln, rn, x), arc, rtol=0.0, atol=1e-7 * rn)
    assert float(nose_radius("ogive", None, ln, rn, 0.0)) == pytest.approx(0.0, abs=1e-7 * rn)
    st_ = ((ln, 2 * rn), (ln + 0.5, 2 * rn))
    for shape, param in [(s, None) for s in NOSE_SHAPES] + [("ogive", 0.4), ("power", 0.4), ("parabolic", 0.4)]:
        assert np.array_equal(radius_profile(shape, st_, x, param), nose_radius(shape, param, ln, rn, x))


def test_new_nose_shapes_in_a_rocket_file(tmp_path: Path) -> None:
    for shape in NOSE_SHAPES:
        r = load_rocket("passive", [f'body.nose_shape="{shape}"'] + (["body.nose_parameter=0.3"]
                                                                      if shape != "haack" else []))
        assert r.body.nose_shape == shape
    with pytest.raises(ValueError, match=r"nose_parameter = 0.5: out of range for a haack nose"):
        load_rocket("passive", ['body.nose_shape="haack"', "body.nose_parameter=0.5"])
    b = Body("haack", ((0.2, 0.066), (1.0, 0.066)), 0.0)
    assert b.radius_at(0.2) == pytest.approx(0.033)


# ---------------------------------------------------------------------------------------------
# Multi-motor RASP files and the motor lookup
# ---------------------------------------------------------------------------------------------

LIB_TEXT = """; a library of three
D9W 24 70 4-7 0.0101 0.045 AT
0.1 13.7
1.9 0
;
; second
B6-0 18 70 0 0.0056 0.0156 ES
0.05 5
0.8 0
I59WN-P 38 232 P 0.272 0.487 AT
0.1 60
8.0 0
"""


def test_multi_motor_files(tmp_path: Path) -> None:
    lib = tmp_path / "lib.eng"
    lib.write_text(LIB_TEXT)
    motors = read_eng_all(lib)
    assert [(m.name, m.delays, m.manufacturer) for m in motors] == [("D9W", "4-7", "AT"), ("B6-0", "0", "ES"),
                                                                    ("I59WN-P", "P", "AT")]
    with pytest.raises(MotorFileError, match="only one motor entry per file"):
        read_eng(lib)
    assert find_motor("Estes", "B6", (lib,)).name == "B6-0"  # delay suffix
    assert find_motor("Estes Industries", "B6-0", (lib,)).name == "B6-0"
    assert find_motor("AeroTech", "I59WN", (lib,)).name == "I59WN-P"
    assert find_motor("AeroTech", "D9", (lib,)).name == "D9W"  # common name
    assert find_motor("Estes", "F15", (lib,)).source.endswith("Estes_F15.eng")  # the built-in motors next
    with pytest.raises(MotorFileError, match=r"motor Estes D9W not found .*--motor"):
        find_motor("Estes", "D9W", (lib,))  # the maker matters


def test_a_faulty_library_entry_is_skipped_only_when_asked(tmp_path: Path) -> None:
    lib = tmp_path / "lib.eng"
    lib.write_text(LIB_TEXT.replace("1.9 0", "0.05 0"))
    with pytest.raises(MotorFileError, match="line 4"):
        read_eng_all(lib)
    errors: list[str] = []
    assert [m.name for m in read_eng_all(lib, errors)] == ["B6-0", "I59WN-P"] and len(errors) == 1


@needs_shared
def test_the_rasaero_library() -> None:
    errors: list[str] = []
    motors = read_eng_all(LIBRARY, errors)
    assert len(motors) > 850 and all("\n" not in e for e in errors)
    for maker, designation, name, total_kg in (("Estes", "A8", "A8", 0.01635), ("Estes", "C6", "C6", 0.0231),
                                               ("AeroTech", "F50T", "F50T", 0.0849),
                                               ("AeroTech", "H148R", "H148R", 0.30912),
                                               ("AeroTech", "I59WN-P", "I59WN-P", 0.487)):
        m = find_motor(maker, designation, (LIBRARY,))
        assert (m.name, m.total_mass_kg) == (name, total_kg)


# ---------------------------------------------------------------------------------------------
# The six example designs
# ---------------------------------------------------------------------------------------------

# (design, stage) -> body length, diameter, nose length (m), fin root, tip, sweep, span (m), fin count,
# fin root LE (m), motor; read by hand from each rocket.ork: the external components' <length>s add
# up to the body length, <radius>/<aftradius> x 2 is the diameter, <fincount> of the fin sets (the
# ARC design's three one-fin sets at 0/120/-120 deg make one set of 3), the fins' <axialoffset
# method="bottom"> puts the root LE at the end of their tube - rootchord + offset, and the default
# configuration's <designation>.
EXPECTED = {
    ("A simple model rocket", None): (0.1 + 0.3, 0.025, 0.1, 0.0508, 0.0508, 0.0254, 0.03, 3, 0.4 - 0.0508, "C6"),
    ("3D printable nose cone and fins", None): (0.1 + 0.15239999999999998 + 0.07619999999999999, 0.0247904, 0.1,
                                                0.0508, 0.0508, 0.0254, 0.03, 3, 0.3286 - 0.0508, "B6-0"),
    ("ARC payload rocket", None): (0.17779999999999999 + 0.12699999999999906 + 0.762, 0.0563118,
                                   0.17779999999999999, 0.0754, 0.024600000000000007, 0.025, 0.05539999999999999, 3,
                                   1.0668 - 0.0754 - 0.00635, "F50T"),
    ("Chute release", None): (0.24764999999999998 + 2 * 0.3937, 0.0635, 0.24764999999999998, 0.13419328, 0.13419328,
                              0.06709664, 0.07924799999999999, 3, 1.03505 - 0.13419328, "G80T"),
    ("Two stage high power rocket", 0): (0.32385 + 0.0762 + 0.4318 + 0.0254 + 0.381 + 0.1778, 0.1016, 0.32385,
                                         0.14605, 0.0762, 0.0381, 0.1524, 3, 1.41605 - 0.14605 - 0.00635, "H148R"),
}


@needs_shared
@pytest.mark.parametrize("name,stage_n", list(EXPECTED))
def test_example_design_geometry(name: str, stage_n: int | None) -> None:
    length, dia, ln, cr, ct, sweep, span, count, le, motor = EXPECTED[(name, stage_n)]
    r = rocket_from_ork(design(name), motor_files=(LIBRARY,), stage=stage_n)
    assert r.body.length_m == pytest.approx(length, abs=1e-9)
    assert r.body.max_diameter_m == pytest.approx(dia, abs=1e-9)
    assert r.body.nose_length_m == pytest.approx(ln, abs=1e-12) and r.body.nose_shape == "ogive"
    (f,) = r.fins
    assert (f.root_chord_m, f.tip_chord_m, f.tip_le_offset_m, f.span_m, f.count) == pytest.approx(
        (cr, ct, sweep, span, count), abs=1e-6)
    assert f.root_le_m == pytest.approx(le, abs=1e-9)
    assert r.motor.motor.name == motor
    assert r.actuator.kind == "none"
    env = r.environment
    assert (env.rail_length_m, env.wind_speed_m_s, env.gust_sd_m_s, env.site_altitude_m) == (
        OPENROCKET_DEFAULTS["rail_length_m"], 2.0, 0.2, 0.0)


@needs_shared
def test_simple_model_rocket_masses() -> None:
    """Each component's mass from its XML by hand: density x the volume of its shape."""
    imp = import_ork(design("A simple model rocket"), motor_files=(LIBRARY,))
    by_name: dict[str, float] = {}
    for p in imp.parts:
        by_name[p.name] = by_name.get(p.name, 0.0) + p.mass_kg
    pi = math.pi
    expected = {
        "Body tube": 680.0 * pi * (0.0125**2 - 0.0115**2) * 0.3,  # cardboard shell, thickness 1 mm
        "Parachute": pi * 0.3**2 / 4 * 0.067 + 6 * 0.3 * 0.0018,  # canopy x ripstop + 6 lines x 0.3 m
        "Shock cord": 0.4 * 0.0018,  # cord length x line density
        "Wadding": 0.002,  # <mass>
        "Launch lug": 680.0 * pi * (0.0035**2 - 0.0025**2) * 0.035,
        # area x thickness x 3 fins x 0.99 (<crosssection>rounded, OpenRocket's FinSet.CrossSection)
        "Trapezoidal fin set": 680.0 * 0.0508 * 0.03 * 0.002 * 3 * 0.99,
        "Centering ring": 2 * 680.0 * pi * (0.0115**2 - 0.0095**2) * 0.002,  # auto radii: tube ID, mount OD
        "Inner Tube": 680.0 * pi * (0.0095**2 - 0.009**2) * 0.075,
        "Engine block": 680.0 * pi * (0.009**2 - 0.006**2) * 0.005,  # auto OD: the mount's ID
        "Nose cone shoulder": 1050.0 * pi * (0.0115**2 - 0.0095**2) * 0.02,
        "Nose cone shoulder cap": 1050.0 * pi * 0.0095**2 * 0.002,
    }
    for key, kg in expected.items():
        assert by_name[key] == pytest.approx(kg, rel=1e-9), key
    # the 2 mm polystyrene ogive shell: between the shell of its cone and of its cylinder
    assert 1050 * pi * (0.0125**2 - 0.0105**2) * 0.1 / 3 < by_name["Nose cone"] < 1050 * pi * (
        0.0125**2 - 0.0105**2) * 0.1
    r = imp.rocket()
    c6 = find_motor("Estes", "C6", (LIBRARY,))
    assert c6.total_mass_kg is not None
    assert r.mass.liftoff_kg == pytest.approx(imp.dry_mass_kg + c6.total_mass_kg, rel=1e-12)
    assert r.mass.liftoff_kg - r.mass.burnout_kg == pytest.approx(c6.propellant_mass_kg, rel=1e-12)
    assert imp.dry_mass_kg == pytest.approx(sum(expected.values()) + by_name["Nose cone"], rel=1e-12)
    assert r.mass.cg_burnout_m < r.mass.cg_liftoff_m < r.body.length_m
    assert r.motor.mount_m == pytest.approx(0.4)  # nozzle 8 mm past the tube end: put at the body end
    assert any("8 mm" in n or "0.0080 m" in n for n in imp.notes)


@needs_shared
def test_overridden_masses_in_a_design() -> None:
    imp = import_ork(design("Chute release"), motor_files=(LIBRARY,))
    chute = [p for p in imp.parts if p.name.startswith("Opened Elliptical Parachute")]
    assert [p.mass_kg for p in chute] == [0.08788352]  # <overridemass>, subcomponents not overridden
    (tabs,) = [p for p in imp.parts if p.name == "Trapezoidal fin set tabs"]
    # <tabheight> x <tablength> x <thickness> x 3 fins x 0.99 (rounded) x plywood 630 kg/m^3, its centre
    # at the root chord's middle + <tabposition relativeto="center">
    assert tabs.mass_kg == pytest.approx(630.0 * 0.017678400000000004 * 0.1195832 * 0.0047625 * 3 * 0.99)
    assert tabs.x_m == pytest.approx(1.03505 - 0.13419328 / 2 - 0.0022199600000000347)
    buttons = [p for p in imp.parts if p.name == "Rail Button"]
    assert sum(p.mass_kg for p in buttons) == pytest.approx(0.002865)  # both instances


@needs_shared
def test_unsupported_designs_say_why() -> None:
    with pytest.raises(OrkFileError) as e:
        import_ork(design("Tube fin rocket"), motor_files=(LIBRARY,))
    msg = str(e.value)
    assert "\n" not in msg and "'Tube fin set' (tubefinset)" in msg and "allowed:" in msg
    with pytest.raises(OrkFileError) as e:
        import_ork(design("Two stage high power rocket"), motor_files=(LIBRARY,))
    assert "motors in 2 stages" in str(e.value) and "--stage" in str(e.value)
    full = import_ork(design("Two stage high power rocket"), motor_files=(LIBRARY,), stage=1).rocket()
    assert full.body.length_m == pytest.approx(1.41605 + 0.0762 + 0.381 + 0.1778, abs=1e-9)
    assert len(full.fins) == 2
    assert full.mass.liftoff_kg > 2 * 0.30912  # both H148R motors on board


@needs_shared
def test_config_picks_the_motor() -> None:
    r = rocket_from_ork(design("A simple model rocket"), config="da326836", motor_files=(LIBRARY,))
    assert r.motor.motor.name == "A8"
    with pytest.raises(OrkFileError, match="--config 'nope' matches 0 configurations; allowed: "):
        rocket_from_ork(design("A simple model rocket"), config="nope", motor_files=(LIBRARY,))


@needs_shared
@pytest.mark.parametrize("name,stage_n", list(EXPECTED) + [("Two stage high power rocket", 1)])
def test_example_designs_fly(tmp_path: Path, name: str, stage_n: int | None) -> None:
    imp = import_ork(design(name), motor_files=(LIBRARY,), stage=stage_n)
    toml, _ = write_rocket_toml(imp, tmp_path / "r.toml")
    rocket = load_rocket(toml)
    s: dict[str, Any] = simulate(rocket, None, n=1, rng=np.random.default_rng(0)).summary(0)
    assert s["apogee_m"] > 30.0 and s["stop_reason"] == "apogee"
    assert s["max_abs_theta_burn_rad"] < math.radians(20)  # stable: weathercocks into the 2 m/s wind only


# ---------------------------------------------------------------------------------------------
# Synthetic designs: the mapping
# ---------------------------------------------------------------------------------------------


def test_written_toml_reads_back_to_the_same_rocket(basic: Path, tmp_path: Path) -> None:
    imp = import_ork(basic)
    toml, eng = write_rocket_toml(imp, tmp_path / "out" / "basic.toml")
    assert eng.is_file() and "OpenRocket" in toml.read_text()
    a, b = imp.rocket(), load_rocket(toml)
    for section in ("body", "fins", "mass", "actuator", "aero", "environment", "simulation", "controller"):
        assert getattr(a, section) == getattr(b, section), section
    assert a.motor.mount_m == b.motor.mount_m
    assert np.array_equal(a.motor.motor.time_s, b.motor.motor.time_s)
    assert np.array_equal(a.motor.motor.thrust_n, b.motor.motor.thrust_n)
    assert (a.motor.motor.total_mass_kg, a.motor.motor.propellant_mass_kg) == (
        b.motor.motor.total_mass_kg, b.motor.motor.propellant_mass_kg)


def test_basic_synthetic_design(basic: Path) -> None:
    imp = import_ork(basic)
    r = imp.rocket()
    assert r.body.stations_m == ((0.15, 0.04), (0.65, 0.04))
    (f,) = r.fins
    assert (f.root_le_m, f.root_chord_m, f.tip_chord_m, f.tip_le_offset_m, f.span_m, f.count) == pytest.approx(
        (0.57, 0.08, 0.04, 0.03, 0.05, 4))
    d12 = find_motor("Estes", "D12")
    assert r.motor.motor.name == d12.name and r.motor.mount_m == pytest.approx(0.65)
    fins = [p for p in imp.parts if p.name == "Fins"]
    assert fins[0].mass_kg == pytest.approx(680.0 * 0.5 * (0.08 + 0.04) * 0.05 * 0.003 * 4)
    # trapezoid centroid from the root LE: (cr^2 + cr ct + ct^2 + s (cr + 2 ct)) / (3 (cr + ct))
    xc = (0.08**2 + 0.08 * 0.04 + 0.04**2 + 0.03 * (0.08 + 2 * 0.04)) / (3 * 0.12)
    assert fins[0].x_m == pytest.approx(0.57 + xc)


def _trapezoid_centroid(cr: float, ct: float, s: float, h: float) -> tuple[float, float, float]:
    area = 0.5 * (cr + ct) * h
    xc = (cr**2 + cr * ct + ct**2 + s * (cr + 2 * ct)) / (3 * (cr + ct))
    yc = h * (cr + 2 * ct) / (3 * (cr + ct))
    return area, xc, yc


def test_elliptical_fins_as_the_equivalent_trapezoid(tmp_path: Path) -> None:
    def ellipse(offset: float) -> str:
        return ("<ellipticalfinset><name>Ell</name><fincount>3</fincount><axialoffset method=\"bottom\">"
                f"{offset}</axialoffset>{CARDBOARD}<thickness>0.003</thickness><rootchord>0.1</rootchord>"
                "<height>0.06</height></ellipticalfinset>")

    r = rocket_from_ork(write_ork(tmp_path / "e.ork", document(stage(basic_parts(ellipse(-0.02))))))
    (f,) = r.fins
    area, xc, yc = _trapezoid_centroid(f.root_chord_m, f.tip_chord_m, f.tip_le_offset_m, f.span_m)
    assert f.span_m == pytest.approx(0.06)
    assert area == pytest.approx(math.pi * 0.1 * 0.06 / 4, rel=1e-5)  # the ellipse's area
    assert yc == pytest.approx(4 * 0.06 / (3 * math.pi), rel=1e-5)  # a half ellipse's centroid
    assert f.root_le_m + xc == pytest.approx(0.65 - 0.02 - 0.05, rel=1e-9)  # mid root chord, by symmetry
    # flush with the body end, the longer equivalent root moves forward onto the body, and says so
    imp = import_ork(write_ork(tmp_path / "e0.ork", document(stage(basic_parts(ellipse(0.0))))))
    (g,) = imp.rocket().fins
    assert g.root_le_m + g.root_chord_m == pytest.approx(0.65)
    assert any("mm forward to end at the body end" in n for n in imp.notes)


def test_freeform_fins_as_the_equivalent_trapezoid(tmp_path: Path) -> None:
    pts = [(0.0, 0.0), (0.04, 0.05), (0.07, 0.05), (0.09, 0.02), (0.1, 0.0)]
    points = "".join(f'<point x="{x}" y="{y}"/>' for x, y in pts)
    fins = (f"<freeformfinset><name>Free</name><fincount>4</fincount><axialoffset method=\"bottom\">-0.03"
            f"</axialoffset>{CARDBOARD}<thickness>0.003</thickness><finpoints>{points}</finpoints>"
            "</freeformfinset>")
    imp = import_ork(write_ork(tmp_path / "f.ork", document(stage(basic_parts(fins)))))
    (f,) = imp.rocket().fins
    x, y = np.array(pts).T
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    a = 0.5 * cross.sum()
    cx, cy = ((x + x1) * cross).sum() / (6 * a), ((y + y1) * cross).sum() / (6 * a)
    area, xc, yc = _trapezoid_centroid(f.root_chord_m, f.tip_chord_m, f.tip_le_offset_m, f.span_m)
    assert (area, f.root_le_m + xc, yc, f.span_m) == pytest.approx((abs(a), 0.65 - 0.03 - 0.1 + cx, cy, 0.05),
                                                                    rel=1e-9)
    assert any("free-form" in n for n in imp.notes)


def test_freeform_fins_are_placed_by_their_root_chord_as_openrocket_does(tmp_path: Path) -> None:
    # OpenRocket's default free-form outline: a trapezoid whose tip overhangs the root's trailing
    # edge. A fin set is placed by its root chord (the last point's x), so positioned "bottom" it
    # must sit where the same trapezoid does, not one overhang further forward.
    pts = [(0.0, 0.0), (0.025, 0.05), (0.105, 0.05), (0.08, 0.0)]
    points = "".join(f'<point x="{x}" y="{y}"/>' for x, y in pts)
    free = (f"<freeformfinset><name>Fins</name><fincount>4</fincount><axialoffset method=\"bottom\">0.0"
            f"</axialoffset>{CARDBOARD}<thickness>0.003</thickness><finpoints>{points}</finpoints>"
            "</freeformfinset>")
    trap = trapezoid().replace("<tipchord>0.04</tipchord><sweeplength>0.03</sweeplength>",
                               "<tipchord>0.08</tipchord><sweeplength>0.025</sweeplength>")
    (f_free,) = rocket_from_ork(write_ork(tmp_path / "f.ork", document(stage(basic_parts(free))))).fins
    (f_trap,) = rocket_from_ork(write_ork(tmp_path / "t.ork", document(stage(basic_parts(trap))))).fins
    assert f_free.root_le_m == pytest.approx(f_trap.root_le_m, abs=1e-9)
    assert (f_free.root_chord_m, f_free.tip_chord_m, f_free.tip_le_offset_m, f_free.span_m) == pytest.approx(
        (f_trap.root_chord_m, f_trap.tip_chord_m, f_trap.tip_le_offset_m, f_trap.span_m), abs=1e-9)


def test_a_fin_on_the_nose_takes_the_true_nose_radius(tmp_path: Path) -> None:
    """The fin root radius of the fins' mass (their roll-averaged radial spread) is the body
    profile's at mid-root, the radius the physics takes: on a tangent ogive, not the cone's."""
    ogive = nose(length=0.3, extra=f"<subcomponents>{trapezoid()}</subcomponents>")
    imp = import_ork(write_ork(tmp_path / "n.ork", document(stage(basic_parts("", ogive)))))
    (f,) = imp.rocket().fins
    assert f.root_le_m + f.root_chord_m == pytest.approx(0.3)
    (part,) = [p for p in imp.parts if p.name == "Fins"]
    area, _, yc = _trapezoid_centroid(0.08, 0.04, 0.03, 0.05)
    r_root = math.sqrt(2.0 * (part.iy_kg_m2 / part.mass_kg - (area / 0.05) ** 2 / 12.0 - 0.05**2 / 36.0)) - yc
    mid = f.root_le_m + 0.5 * f.root_chord_m
    assert r_root == pytest.approx(imp.rocket().body.radius_at(mid), rel=1e-9)
    assert r_root > 0.02 * mid / 0.3 + 1e-3  # well outside the cone through the same tip and shoulder


def test_noses_transitions_and_auto_radii(tmp_path: Path) -> None:
    transition = (f"<transition><name>Boattail</name>{CARDBOARD}<length>0.05</length><thickness>0.001</thickness>"
                  "<shape>conical</shape><foreradius>auto</foreradius><aftradius>0.015</aftradius></transition>")
    parts = (nose("haack", 0.0, radius="auto 0.02") + tube(trapezoid() + mount_tube(), radius="0.02")
             + transition)
    r = rocket_from_ork(write_ork(tmp_path / "t.ork", document(stage(parts))))
    assert r.body.nose_shape == "haack" and r.body.nose_parameter == 0.0
    assert np.allclose(r.body.stations_m, ((0.15, 0.04), (0.65, 0.04), (0.70, 0.03)), rtol=0, atol=1e-12)
    for shape, ours in (("conical", "cone"), ("ellipsoid", "ellipsoid"), ("power", "power"),
                        ("parabolic", "parabolic")):
        xml = document(stage(basic_parts(nose_xml=nose(shape, 0.5))))
        assert rocket_from_ork(write_ork(tmp_path / f"{shape}.ork", xml)).body.nose_shape == ours


def test_identical_fin_sets_merge_and_cant_is_noted(tmp_path: Path) -> None:
    fins = "".join(trapezoid(f"F{i}", 1, extra=f"<angleoffset method=\"relative\">{a}</angleoffset>")
                   for i, a in enumerate((0, 120, 240)))
    fins = fins.replace("<cant>0.0</cant>", "<cant>1.5</cant>", 1)
    imp = import_ork(write_ork(tmp_path / "m.ork", document(stage(basic_parts(fins)))))
    (f,) = imp.rocket().fins
    assert f.count == 3
    assert any("cant 1.5 deg ignored" in n for n in imp.notes)


def test_mass_and_cg_overrides(tmp_path: Path) -> None:
    wad = ("<masscomponent><name>Payload</name><axialoffset method=\"top\">0.1</axialoffset>"
           "<packedlength>0.05</packedlength><packedradius>0.01</packedradius><mass>0.1</mass></masscomponent>")
    base = import_ork(write_ork(tmp_path / "a.ork", document(stage(basic_parts(inner_extra=wad)))))
    body_kg = sum(p.mass_kg for p in base.parts if p.name == "Body")
    sub = ("<overridemass>0.5</overridemass><overridesubcomponentsmass>true</overridesubcomponentsmass>"
           "<overridecg>0.2</overridecg><overridesubcomponentscg>true</overridesubcomponentscg>")
    whole = import_ork(write_ork(tmp_path / "b.ork", document(stage(
        nose() + tube(trapezoid() + mount_tube() + wad, extra=sub)))))
    nose_kg = sum(p.mass_kg for p in base.parts if p.name.startswith("Nose"))
    assert whole.dry_mass_kg == pytest.approx(nose_kg + 0.5)  # the tube and all it holds weigh 0.5 kg
    (tube_part,) = [p for p in whole.parts if p.name == "Body"]
    assert tube_part.x_m == pytest.approx(0.15 + 0.2)  # overridecg: from the tube's fore end
    own = "<overridemass>0.05</overridemass><overridesubcomponentsmass>false</overridesubcomponentsmass>"
    only = import_ork(write_ork(tmp_path / "c.ork", document(stage(
        nose() + tube(trapezoid() + mount_tube() + wad, extra=own)))))
    assert only.dry_mass_kg == pytest.approx(base.dry_mass_kg - body_kg + 0.05)


@pytest.mark.parametrize("inner,problem", [
    ("<podset><name>Pod</name></podset>", "'Pod' (podset): pods are not supported"),
    ("<parallelstage><name>Strap-on</name></parallelstage>", "'Strap-on' (parallelstage): parallel boosters"),
    ("<tubefinset><name>TF</name></tubefinset>", "'TF' (tubefinset): tube fins"),
    (mount_tube().replace("single", "3-ring"), "'Mount' (innertube): a clustered inner tube"),
    ("<widget><name>W</name></widget>", "'W' (widget): component kind <widget> is not supported"),
])
def test_unsupported_components(tmp_path: Path, inner: str, problem: str) -> None:
    xml = document(stage(nose() + tube(trapezoid() + inner + (mount_tube() if "innertube" not in inner else ""))))
    with pytest.raises(OrkFileError) as e:
        import_ork(write_ork(tmp_path / "u.ork", xml))
    assert problem in str(e.value) and "\n" not in str(e.value) and str(e.value).startswith("u.ork: ")


@pytest.mark.parametrize("data,problem", [
    (b"<openrocket version='1.10'><rocket>", "not well-formed XML"),
    (b"PK\x03\x04garbage", "not a readable zip archive"),
    (b"<?xml version='1.0'?><!DOCTYPE x [<!ENTITY a 'aaaa'>]><openrocket version='1.10'/>", "DOCTYPE or ENTITY"),
    (b"<rocket/>", "root element <rocket>"),
    (b"<openrocket version='0.9'/>", "format 1.x"),
    (b"<openrocket version='1.10'><rocket><subcomponents/></rocket></openrocket>", "no stages"),
])
def test_bad_documents(tmp_path: Path, data: bytes, problem: str) -> None:
    p = tmp_path / "bad.ork"
    p.write_bytes(data)
    with pytest.raises(OrkFileError, match=problem):
        import_ork(p)
    with pytest.raises(OrkFileError, match=problem):
        import_ork(write_ork(tmp_path / "zipped.ork", data)) if data[:2] != b"PK" else (_ for _ in ()).throw(
            OrkFileError(problem))


@pytest.mark.parametrize("data", [b"", b"hello", b"\x00\x01binary"])
def test_a_file_that_is_no_design_says_what_is_allowed(tmp_path: Path, data: bytes) -> None:
    p = tmp_path / "notork.ork"
    p.write_bytes(data)
    with pytest.raises(OrkFileError) as e:
        import_ork(p)
    msg = str(e.value)
    assert "neither a zip or gzip archive nor XML" in msg and "allowed: an OpenRocket .ork file" in msg
    assert "\n" not in msg


def test_zip_without_a_document(tmp_path: Path) -> None:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("readme.txt", "x")
    (tmp_path / "z.ork").write_bytes(buf.getvalue())
    with pytest.raises(OrkFileError, match="no rocket.ork document"):
        import_ork(tmp_path / "z.ork")


def test_cli_import(basic: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.toml"
    assert main(["import", str(basic), "-o", str(out)]) == 0
    assert "static margin" in capsys.readouterr().out and load_rocket(out).fins[0].count == 4
    assert main(["import", str(tmp_path / "missing.ork")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rocket-env import: error: missing.ork: cannot be read") and "\n" not in err


# ---------------------------------------------------------------------------------------------
# Fuzz: any mutation gives a rocket or a one-line OrkFileError
# ---------------------------------------------------------------------------------------------

VALID = document(stage(basic_parts(inner_extra=(
    "<launchlug><name>Lug</name><axialoffset method=\"middle\">0.0</axialoffset>" + CARDBOARD
    + "<radius>0.003</radius><length>0.03</length><thickness>0.0005</thickness></launchlug>"
    "<parachute><name>Chute</name><axialoffset method=\"top\">0.02</axialoffset><packedlength>0.04</packedlength>"
    "<packedradius>auto 0.01</packedradius><material type=\"surface\" density=\"0.05\">Nylon</material>"
    "<diameter>0.4</diameter><linecount>6</linecount><linelength>0.3</linelength></parachute>"))))
TOKENS = ("", "auto", "-1", "0", "1e308", "nan", "inf", "-0.0", "abc", "auto -5", "1e-300", "3", "0.5", "\u00e9",
          "a\nb\"c\\d\u00a0\t#", "&#10;]]\n[x]")


OUTCOMES: Counter[str] = Counter()


def _check(path: Path, write: bool = False) -> None:
    try:
        imp = import_ork(path)
        r = imp.rocket()
    except OrkFileError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(path.name)
        OUTCOMES[str(exc).split(": ")[1][:24]] += 1
        return
    OUTCOMES["rocket"] += 1
    assert r.mass.liftoff_kg > 0.0 and r.body.length_m > 0.0
    if write:  # whatever names and numbers came in, the written file reads back to the same rocket
        toml, _ = write_rocket_toml(imp, path.with_suffix(".toml"))
        back = load_rocket(toml)
        assert (back.body, back.fins, back.mass, back.name) == (r.body, r.fins, r.mass, r.name)


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_mutated_documents(tmp_path: Path, data: st.DataObject) -> None:
    text = VALID
    for _ in range(data.draw(st.integers(1, 3))):
        kind = data.draw(st.sampled_from(["value", "drop", "truncate", "attr"]))
        if kind == "value":  # replace one element's text
            starts = [i for i in range(len(text)) if text.startswith(">", i) and i + 1 < len(text)
                      and text[i + 1] not in "<"]
            if starts:
                i = data.draw(st.sampled_from(starts)) + 1
                j = text.find("<", i)
                text = text[:i] + data.draw(st.sampled_from(TOKENS)) + (text[j:] if j >= 0 else "")
        elif kind == "drop":  # delete one leaf element
            tags = sorted({t.split(">")[0].split()[0] for t in text.split("<")[1:] if t and t[0] not in "/?!"})
            tag = data.draw(st.sampled_from(tags))
            a = text.find(f"<{tag}")
            b = text.find(f"</{tag}>", a)
            if a >= 0 and b >= 0:
                text = text[:a] + text[b + len(tag) + 3:]
        elif kind == "truncate":
            text = text[: data.draw(st.integers(0, len(text)))]
        else:  # an attribute value
            for key in ("density", "method", "configid", "version", "default"):
                if data.draw(st.booleans()) and f'{key}="' in text:
                    a = text.index(f'{key}="') + len(key) + 2
                    b = text.find('"', a)
                    text = text[:a] + data.draw(st.sampled_from(TOKENS)) + (text[b:] if b >= 0 else "")
    _check(write_ork(tmp_path / "fuzz.ork", text), write=True)


def test_fuzz_reaches_the_importer() -> None:
    """The mutations above are not all stopped by the XML parser: some give rockets, some errors
    of the mapping (counts printed with ``pytest -s``)."""
    print(dict(OUTCOMES))
    if sum(OUTCOMES.values()) < 100:
        pytest.skip("run with the fuzz tests above")
    assert OUTCOMES["rocket"] >= 10
    assert sum(v for k, v in OUTCOMES.items() if k.startswith("component")) >= 10


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.binary(max_size=400))
def test_fuzz_random_bytes(tmp_path: Path, blob: bytes) -> None:
    p = tmp_path / "blob.ork"
    p.write_bytes(blob)
    _check(p)
    _check(write_ork(tmp_path / "blobzip.ork", blob))


@needs_shared
def test_an_imported_design_in_the_env(tmp_path: Path) -> None:
    """An imported design with a TVC mount added is an env's rocket like any other."""
    import gymnasium as gym

    from rocket_env.envs import register_envs

    register_envs()
    toml, _ = write_rocket_toml(import_ork(design("Chute release"), motor_files=(LIBRARY,)), tmp_path / "c.toml")
    env = gym.make("RocketEnv/TVCHold-v0", rocket=str(toml), overrides=['actuator.kind="tvc"'])
    obs, _ = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, reward, term, trunc, _ = env.step(np.zeros(env.action_space.shape))
        done, steps = term or trunc, steps + 1
        assert np.all(np.isfinite(obs)) and math.isfinite(float(reward))
    assert steps > 100  # flew to burnout + 0.5 s at 100 Hz (burn 1.41 s)


def test_names_with_quotes_and_newlines_survive_the_toml(tmp_path: Path) -> None:
    nasty = 'Fins "A" \\ [x]\n[[fins]]\nname = "evil"'
    xml = document(stage(basic_parts(trapezoid(nasty.replace("\n", "&#10;"))))).replace(
        "<name>Synthetic</name>", "<name>R&#10;[rocket]</name>")
    imp = import_ork(write_ork(tmp_path / "n.ork", xml))
    toml, _ = write_rocket_toml(imp, tmp_path / "n.toml")
    back = load_rocket(toml)
    assert [f.name for f in back.fins] == [nasty] and back.name.startswith("R\n[rocket]")


def test_drag_items_become_protuberance_tables(basic: Path, tmp_path: Path) -> None:
    """Launch lugs and rail buttons are written as [[protuberance]] tables (drag in the "extended"
    aerodynamics) and read back as the same items."""
    lug = ("<launchlug><name>Lug</name><instancecount>2</instancecount><axialoffset method=\"top\">0.1"
           f"</axialoffset>{CARDBOARD}<radius>0.004</radius><length>0.03</length><thickness>0.0005</thickness>"
           "</launchlug>")
    path = write_ork(tmp_path / "lug.ork", document(stage(basic_parts(inner_extra=lug))))
    imp = import_ork(path)
    assert imp.protuberances == [{"name": "Lug", "kind": "launch_lug", "station_m": pytest.approx(0.25),
                                  "length_m": 0.03, "outer_diameter_m": 0.008, "inner_diameter_m": 0.007,
                                  "count": 2}]
    assert imp.raw["protuberance"] == imp.protuberances
    toml, _ = write_rocket_toml(imp, tmp_path / "a.toml")
    text = toml.read_text()
    assert "\n[[protuberance]]" in text and 'kind = "launch_lug"' in text and "# [[protuberance]]" not in text
    (lug_back,) = load_rocket(toml).protuberances
    assert (lug_back.kind, lug_back.count) == ("launch_lug", 2)
    assert lug_back.station_m == pytest.approx(0.25) and lug_back.outer_diameter_m == pytest.approx(0.008)
