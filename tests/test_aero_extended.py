"""The aerodynamic model switch: "seed" unchanged, "extended" against RocketPy's reference numbers."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import rocket_env.envs  # noqa: F401  (registers the env ids)
from experiments import validate_rocketpy as vr
from rocket_env.config import RocketFileError, load_rocket, rocket_from_dict
from rocket_env.envs.scenarios import scenario_set_from_dict
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.physics import aero_extended as ext
from rocket_env.physics.dynamics import aerodynamics
from rocket_env.physics.model import build_model
from rocket_env.sim.simulate import simulate

DATA = Path(__file__).parent / "data"
REF = json.loads((DATA / "rocketpy_reference.json").read_text())


def _seed_hash(name: str, integrator: str) -> str:
    """The flight hashed as tests/data/seed_flight_hashes.json was (the code before the switch existed)."""
    r = load_rocket(name)
    ctrl = None if r.actuator.kind == "none" else SeedPID.for_rocket(r)
    rr = load_rocket(name, overrides=[f"simulation.integrator={integrator}", "environment.gust_sd_m_s=0.3"])
    f = simulate(rr, ctrl, n=2, rng=np.random.default_rng(5), params={"theta0_rad": np.array([0.02, -0.05])})
    return hashlib.sha256(np.ascontiguousarray(f.log).tobytes() + f.final_state.tobytes()).hexdigest()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["passive", "active_fins", "tvc"])
@pytest.mark.parametrize("integrator", ["rk4", "seed"])
def test_seed_model_flights_are_bit_for_bit_those_before_the_switch(name, integrator):
    import platform

    import numba

    stored = json.loads((DATA / "seed_flight_hashes.json").read_text())
    here = {"machine": platform.machine(), "system": platform.system(), "numba": numba.__version__,
            "numpy": np.__version__, "python": platform.python_version()}
    if here != stored["platform"]:  # other libm / compiler: the bits may differ, the physics not
        pytest.skip(f"hashes were taken on {stored['platform']}, this is {here}")
    assert _seed_hash(name, integrator) == stored["hashes"][f"{name}/{integrator}"]


def test_seed_is_the_default_and_explicit_seed_is_the_same_model():
    r = load_rocket("passive")
    assert r.aero.model == "seed"
    a, b = build_model(r), build_model(load_rocket("passive", overrides=["aero.model=seed"]))
    assert np.array_equal(a.params, b.params) and np.array_equal(a.components, b.components)
    assert np.array_equal(a.fins, b.fins) and np.array_equal(a.protuberance_cd, b.protuberance_cd)


def test_bad_model_is_a_one_line_error():
    with pytest.raises(RocketFileError, match=r"\[aero\] model = 'fancy': one of 'seed', 'extended'"):
        load_rocket("passive", overrides=["aero.model=fancy"])


def test_env_and_scenario_take_the_model():
    env = gymnasium.make("RocketEnv/TVCHold-v0", aero_model="extended")
    assert env.unwrapped.task.rocket.aero.model == "extended"
    env.close()
    with pytest.raises(ValueError, match="aero_model = 'x'; allowed: seed, extended"):
        gymnasium.make("RocketEnv/TVCHold-v0", aero_model="x")
    sset = scenario_set_from_dict({"name": "t", "scenario": [
        {"env": "RocketEnv/TVCHold-v0", "episodes": 1, "validation_episodes": 1, "kwargs": {"aero_model": "extended"}},
        {"env": "RocketEnv/TVCHold-v0", "episodes": 1, "validation_episodes": 1}]})
    assert [sc.task.rocket.aero.model for sc in sset.scenarios] == ["extended", "seed"]


def _with_lug(model: str, kind: str = "launch_lug") -> dict:
    import tomllib

    from rocket_env.config import ROCKETS_DIR

    raw = tomllib.loads((ROCKETS_DIR / "passive.toml").read_text())
    raw["aero"] = {"model": model}
    raw["protuberance"] = [{"name": "lug", "kind": kind, "station_m": 0.55, "length_m": 0.05,
                            "outer_diameter_m": 0.008, "inner_diameter_m": 0.007 if kind == "launch_lug" else 0.0,
                            "count": 1 if kind == "launch_lug" else 2}]
    return raw


def _ca(rocket, mach: float = 0.2) -> float:
    m = build_model(rocket)
    v = mach * 340.294
    return aerodynamics(v, 0.0, 0.0, 0.0, m.params[4], mach, 1.225, 1.789e-5, m.params, m.tables).ca


def test_protuberances_are_read_in_both_models_and_add_drag_only_in_extended():
    base = rocket_from_dict(_with_lug("seed") | {"protuberance": []})
    seed = rocket_from_dict(_with_lug("seed"))
    assert seed.protuberances[0].kind == "launch_lug" and seed.protuberances[0].length_m == 0.05
    assert _ca(seed) == _ca(base)
    lug = rocket_from_dict(_with_lug("extended"))
    no_lug = rocket_from_dict(_with_lug("extended") | {"protuberance": []})
    d_lug = _ca(lug) - _ca(no_lug)
    # OpenRocket TubeCalc: 0.7 (C_stag + C_base) over the ring plus the bore's friction, on A_ref
    ring = math.pi * (0.004 ** 2 - 0.0035 ** 2) / (math.pi * 0.025 ** 2)
    assert 0.7 * (ext.stagnation_cd(0.2) + ext.base_cd(0.2)) * ring < d_lug < 2.0 * 0.7 * 1.2 * ring
    buttons = rocket_from_dict(_with_lug("extended", "rail_button"))
    assert _ca(buttons) > _ca(no_lug)


@pytest.mark.parametrize("change, allowed", [
    ({"kind": "pylon"}, "one of 'launch_lug', 'rail_button'"),
    ({"inner_diameter_m": 0.009}, "inner < outer"),
    ({"length_m": 0.0}, "> 0"),
    ({"station_m": 5.0}, "station"),
])
def test_bad_protuberance_is_a_one_line_error(change, allowed):
    raw = _with_lug("extended")
    raw["protuberance"][0].update(change)
    with pytest.raises(RocketFileError, match=r"\[protuberance\.lug\]") as err:
        rocket_from_dict(raw)
    assert allowed in str(err.value) and "\n" not in str(err.value)


def test_extended_fin_friction_and_every_fin_set_drag():
    seed = load_rocket("active_fins")
    extd = load_rocket("active_fins", overrides=["aero.model=extended"])
    d_fric = build_model(extd).params[25] - build_model(seed).params[25]  # P_FRIC
    assert d_fric == pytest.approx(ext.fin_friction_area(seed.fins, math.pi * 0.033 ** 2))
    one_set = load_rocket("active_fins", overrides=["aero.model=extended", "actuator.kind=none",
                                                    "fins.canards.role=stabilisation"])
    assert _ca(extd) > _ca(seed)
    # both fin sets' friction counts: dropping the canards' area lowers the factor by their share
    both = ext.fin_friction_area(one_set.fins, 1.0)
    assert both > ext.fin_friction_area(one_set.fins[:1], 1.0) > 0.0


def test_extended_nose_rows_sit_at_the_barrowman_cp_and_the_planform_centroid():
    m = build_model(load_rocket("passive", overrides=["aero.model=extended"]))
    barrowman, lift = m.components[0], m.components[1]
    # tangent ogive l = 0.2 m, d = 0.05 m: CP l - V/A (RocketPy NoseCone k = 0.466 near this fineness)
    assert barrowman[6] / 0.2 == pytest.approx(0.464, abs=0.003) and barrowman[5] == 0.0
    assert lift[6] / 0.2 == pytest.approx(0.624, abs=0.003) and lift[7] == 0.0
    assert lift[5] == pytest.approx(2.0 / 3.0 * 0.2 * 0.05, rel=0.01)


def test_extended_fin_columns_fold_the_thin_airfoil_slope_and_the_mach_hold():
    # the fin table carries the slope scale s in F_AR (A / s) and F_KTB (K_T(B) s) and the Mach-0.8
    # hold as a beta^2 floor; flown, that is Diederich with slope s c, min(M, 0.8) and the geometry's A
    from rocket_env.physics import fins as fm

    m = build_model(load_rocket("passive", overrides=["aero.model=extended"]))
    row, g = m.fins[0], m.fin_geometry[0]
    s = ext.SECTION_SLOPE_SCALE
    assert row[fm.F_AR] * s == pytest.approx(g.aspect_ratio, rel=1e-15)
    assert row[fm.F_KTB] / s == pytest.approx(g.k_tb, rel=1e-15)
    cs = row[fm.F_COS_SWEEP]
    for a in (0.01, 0.1, 0.5, 1.2):
        for mach in (0.1, 0.5, 0.79, 0.9, 1.5):
            _, _, cn2, _ = fm.section_coefficients(a)
            mm = min(mach, ext.PG_MACH_CAP)
            cna_c = cn2 / a * s / math.sqrt(1.0 - mm * mm)
            f = g.aspect_ratio / (cna_c / (2.0 * math.pi) * cs)
            want = f / (f * math.sqrt(1.0 + 4.0 / (f * f)) + 2.0) * cna_c * cs * a * g.k_tb
            cn, _ = fm.fin_coefficients_model(a, row[fm.F_AR], cs, mach, row[fm.F_PG_COS], row[fm.F_BETA2_FLOOR])
            assert -cn * row[fm.F_KTB] == pytest.approx(want, rel=1e-12), (a, mach)


def _case(name: str) -> str:
    if name == vr.ORK_CASE and not vr.ork_available():
        pytest.skip(f"OpenRocket example designs not found in {vr.OPENROCKET_DIR} (set ROCKET_ENV_OPENROCKET_DIR)")
    return name


@pytest.mark.parametrize("name", sorted(REF["cases"]))
def test_extended_normal_slope_and_cp_match_rocketpy(name):
    ref = REF["cases"][_case(name)]
    rocket = vr.case_rocket(name, "extended")
    for mach in vr.MACHS:
        cna, cp = vr.normal_slope(rocket, mach)
        assert cna == pytest.approx(ref["cn_alpha"][f"{mach:g}"], rel=0.01), mach
        assert cp == pytest.approx(ref["cp_m"][f"{mach:g}"], abs=0.002), mach


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(REF["cases"]))
def test_extended_apogee_matches_rocketpy_with_the_same_drag_curve(name):
    ref = REF["cases"][_case(name)]
    rocket = vr.case_rocket(name, "extended")
    assert np.allclose(ref["drag_curve"], vr.drag_curve(rocket)[0], rtol=1e-9, atol=0.0)
    for angle, apogee in ref["apogee_m"].items():
        assert vr.our_apogee(name, float(angle), "extended") == pytest.approx(apogee, rel=0.005), angle


def test_seed_model_fins_are_below_rocketpy_as_the_issue_says():
    # the seed's 5.65/rad section slope and quarter-chord sweep: the extended model is what closes the gap
    ref = REF["cases"]["passive"]["cn_alpha"]["0.1"]
    seed, _ = vr.normal_slope(vr.case_rocket("passive", "seed"), 0.1)
    extd, _ = vr.normal_slope(vr.case_rocket("passive", "extended"), 0.1)
    assert seed < 0.99 * ref and abs(extd / ref - 1.0) < 0.001


def test_linear_layer_follows_the_model():
    from rocket_env.linear.rocket_model import linear_model

    seed = linear_model(load_rocket("active_fins"), 1.0)
    extd = linear_model(load_rocket("active_fins", overrides=["aero.model=extended"]), 1.0)
    a_s, a_e = np.asarray(seed.A), np.asarray(extd.A)
    assert a_s.shape == a_e.shape and not np.allclose(a_s, a_e)


def test_extended_flights_stay_finite_through_large_angles():
    # a tumbling passive rocket in wind: every fin and body angle up to 180 deg goes through the extended terms
    r = load_rocket("passive", overrides=["aero.model=extended", "environment.wind_speed_m_s=8"])
    f = simulate(r, n=3, rng=np.random.default_rng(1), params={"theta0_rad": np.array([0.0, 1.5, 3.0])})
    assert np.all(np.isfinite(f.log)) and np.all(np.isfinite(f.final_state))
    alpha = np.abs(f.channel("alpha_rad"))
    assert alpha[:, 20:].max() > math.radians(45.0)  # in flight, not only on the pad
    # in calm air the models differ by the extended drag terms only (C_A +6 % at Mach 0.2): ~2 % of apogee
    calm = ["environment.wind_speed_m_s=0", "environment.gust_sd_m_s=0"]
    seed = simulate(load_rocket("passive", overrides=calm)).summary()["apogee_m"]
    extd = simulate(load_rocket("passive", overrides=calm + ["aero.model=extended"])).summary()["apogee_m"]
    assert 0.97 * seed < extd < 0.995 * seed
