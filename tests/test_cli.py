"""End-to-end runs of the ``rocket-env`` command line (``experiments.cli.main``)."""

from __future__ import annotations

import csv
import json
import math
import re

import numpy as np
import pytest
from fixtures.rockets import CALM_SET_ARGS

from experiments.cli import main

# every series key ends in its unit; these few are dimensionless coefficients
UNIT_SUFFIXES = ("_s", "_deg", "_deg_s", "_m", "_m_s", "_n", "_kg", "_kg_m2", "_pa")
DIMENSIONLESS = {"mach", "cn", "ca", "cm"}
REQUIRED_SERIES = (
    "t_s", "theta_deg", "q_deg_s", "alpha_deg", "actuator_deg", "actuator_cmd_deg", "altitude_m", "downrange_m",
    "thrust_n", "cp_m", "cg_m", "mass_kg", "iy_kg_m2", "setpoint_deg",
)


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    """Run every command in a scratch folder, so that no default output lands in the checkout."""
    monkeypatch.chdir(tmp_path)


def fly(capsys, tmp_path, *args: str, name: str = "flight.json") -> tuple[str, dict]:
    """Run ``fly ARGS --json J --plot none``; return stdout and the parsed JSON."""
    path = tmp_path / name
    rc = main(["fly", *args, "--json", str(path), "--plot", "none"])
    out = capsys.readouterr().out
    assert rc == 0, out
    return out, json.loads(path.read_text())


def series(doc: dict, key: str) -> np.ndarray:
    return np.asarray(doc["series"][key], dtype=float)


def static_margin(out: str) -> float:
    m = re.search(r"static margin at liftoff: ([+-]\d+\.\d+) cal", out)
    assert m, out
    return float(m.group(1))


# ---------------------------------------------------------------------------------------------
# fly
# ---------------------------------------------------------------------------------------------


def test_fly_default_rocket_json_and_plots(capsys, tmp_path):
    j, d = tmp_path / "out" / "f.json", tmp_path / "plots"
    rc = main(["fly", "--json", str(j), "--plot", str(d)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    out = captured.out
    assert re.search(r"^apogee\s+: \d+\.\d m at \d+\.\d\d s$", out, re.M), out
    events = re.search(r"^events\s+: (.*); stopped by (\w+) at [\d.]+ s$", out, re.M)
    assert events, out
    assert re.search(r"\bliftoff [\d.]+ s\b", events.group(1)) and re.search(r"\bapogee [\d.]+ s\b", events.group(1))
    assert "static margin at liftoff:" in out
    assert "TVC demo" in out and "F15, burn 3.45 s" in out

    doc = json.loads(j.read_text())
    for key in ("apogee_m", "apogee_time_s", "max_abs_theta_burn_deg", "max_abs_actuator_deg", "static_margin_cal",
                "events_s", "stop_reason", "series"):
        assert key in doc, key
    assert doc["stop_reason"] == events.group(2) == "duration"
    assert {"liftoff", "burnout", "apogee"} <= set(doc["events_s"])
    assert doc["static_margin_cal"] < 0.0

    s = doc["series"]
    for key in REQUIRED_SERIES:
        assert key in s, key
    for key in s:
        assert key in DIMENSIONLESS or key.endswith(UNIT_SUFFIXES), f"series key {key!r} carries no unit"
        assert not key.endswith(("_rad", "_rad_s")), f"{key!r}: radians must be converted to degrees at the edge"
    n = len(s["t_s"])
    assert n > 100
    for key, vals in s.items():
        assert len(vals) == n, key
        assert all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals), key
        assert np.all(np.isfinite(vals)), key

    # the summary figures agree with the series (and are in degrees, like the series)
    t, theta = series(doc, "t_s"), series(doc, "theta_deg")
    alt = series(doc, "altitude_m")
    assert doc["apogee_m"] == pytest.approx(alt.max())
    assert doc["apogee_time_s"] == pytest.approx(t[np.argmax(alt)])
    burn = t <= doc["events_s"]["burnout"] + 1e-9
    assert doc["max_abs_theta_burn_deg"] == pytest.approx(np.abs(theta[burn]).max())
    assert doc["max_abs_actuator_deg"] == pytest.approx(np.abs(series(doc, "actuator_deg")).max())
    assert f"{doc['apogee_m']:.1f} m" in out
    assert series(doc, "mass_kg")[0] == pytest.approx(0.65) and series(doc, "mass_kg")[-1] == pytest.approx(0.60)
    assert series(doc, "cg_m")[0] == pytest.approx(0.55) and series(doc, "cg_m")[-1] == pytest.approx(0.51)

    assert (d / "flight.png").stat().st_size > 0
    with open(d / "flight.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == list(s)
    assert len(rows) - 1 == n
    assert [float(v) for v in rows[1 + n // 2]] == pytest.approx([s[k][n // 2] for k in s])


def test_fly_passive_has_positive_static_margin(capsys, tmp_path):
    rc = main(["fly", "passive", "--plot", "none"])
    out = capsys.readouterr().out
    assert rc == 0
    assert static_margin(out) > 0.5
    assert "unstable" not in out
    assert "controller" not in out  # no actuator, no controller line
    assert not (tmp_path / "out").exists()


def test_fly_tvc_is_unstable_without_control(capsys):
    rc = main(["fly", "tvc", "--plot", "none"])
    out = capsys.readouterr().out
    assert rc == 0
    assert static_margin(out) < 0.0
    assert "unstable without control" in out


def test_fly_step_setpoint(capsys, tmp_path):
    out, doc = fly(capsys, tmp_path, "--setpoint", "step:10@0.5", "--kp", "0.6", "--kd", "0.2")
    assert "setpoint step 10 deg at 0.5 s" in out and "kp=0.6" in out and "kd=0.2" in out
    t, sp, theta = series(doc, "t_s"), series(doc, "setpoint_deg"), series(doc, "theta_deg")
    assert np.all(sp[t < 0.5 - 1e-9] == 0.0)
    assert np.allclose(sp[t >= 0.5 - 1e-9], 10.0, rtol=0, atol=1e-12)
    # before the step the controller holds the rocket near vertical (wind and a 2 deg misalignment)
    assert np.abs(theta[t < 0.5]).max() < 3.0
    # it then pitches over to the setpoint: the seed PID reaches ~9 deg at 0.8 s, peaks ~12.6 deg at 1.5 s
    # and is 12.0 deg at 2.0 s, so 3 deg around 10 passes while 'did not follow' or 'diverged' fails
    at = {tt: theta[np.argmin(np.abs(t - tt))] for tt in (1.0, 2.0, 3.0)}
    assert abs(at[2.0] - 10.0) < 3.0, at
    assert all(abs(v - 10.0) < 4.0 for v in at.values()), at

    # the same flight without the step stays near 0 at 2.0 s: the tolerance above tells them apart
    _, zero = fly(capsys, tmp_path, "--kp", "0.6", "--kd", "0.2", name="zero.json")
    tz = series(zero, "t_s")
    assert abs(series(zero, "theta_deg")[np.argmin(np.abs(tz - 2.0))]) < 3.0
    assert np.all(series(zero, "setpoint_deg") == 0.0)


def test_fly_calm_air_no_misalignment_flies_straight_up(capsys, tmp_path):
    out, doc = fly(capsys, tmp_path, *CALM_SET_ARGS)
    assert "with --set overrides" in out
    t, theta, down = series(doc, "t_s"), series(doc, "theta_deg"), series(doc, "downrange_m")
    burn = t <= doc["events_s"]["burnout"] + 1e-9
    assert burn.sum() > 300
    assert np.all(theta[burn] == 0.0)
    assert np.all(series(doc, "actuator_deg")[burn] == 0.0)
    ascent = t <= doc["apogee_time_s"]
    assert np.all(down[ascent] == 0.0)
    assert doc["max_abs_theta_burn_deg"] == 0.0
    # after apogee the tail-first descent picks up round-off (sin(pi) != 0 in the body normal force):
    # far below anything physical, but not exactly zero
    assert np.abs(theta).max() < 1e-12 and np.abs(down).max() < 1e-12
    assert np.all(series(doc, "wind_m_s") == 0.0)


def test_fly_seed_reproducible_and_gusts_vary(capsys, tmp_path):
    _, a = fly(capsys, tmp_path, "--seed", "3", name="a.json")
    _, b = fly(capsys, tmp_path, "--seed", "3", name="b.json")
    _, c = fly(capsys, tmp_path, "--seed", "4", name="c.json")
    assert a["series"] == b["series"]
    assert {k: v for k, v in a.items() if k != "series"} == {k: v for k, v in b.items() if k != "series"}
    assert a["seed"] == 3 and c["seed"] == 4
    assert not np.array_equal(series(a, "wind_m_s"), series(c, "wind_m_s"))
    assert np.abs(series(a, "theta_deg") - series(c, "theta_deg")).max() > 0.01


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------


def test_fly_bad_override_returns_2(capsys, tmp_path):
    rc = main(["fly", "--set", "mass.liftoff_kg=-1", "--json", str(tmp_path / "j.json"), "--plot", "none"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "liftoff_kg" in err and "-1" in err and ">= 0.01" in err
    assert err.startswith("rocket-env fly: error:")
    assert not (tmp_path / "j.json").exists()


@pytest.mark.parametrize(("args", "fragments"), [
    (["fly", "does_not_exist.toml", "--plot", "none"], ("does_not_exist.toml", "not found", "active_fins", "passive",
                                                        "tvc")),
    (["fly", "--setpoint", "jump:1@2", "--plot", "none"], ("setpoint", "jump:1@2")),
    (["servo-test", "--deg", "-5"], ("--deg", "-5")),
], ids=["fly_missing_rocket_file", "fly_bad_setpoint", "servo_test_bad_step"])
def test_bad_input_returns_2_and_names_it(capsys, args, fragments):
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2
    for fragment in fragments:
        assert fragment in err, fragment


# ---------------------------------------------------------------------------------------------
# servo-test and perf
# ---------------------------------------------------------------------------------------------


def test_servo_test(capsys, tmp_path):
    png, j = tmp_path / "servo.png", tmp_path / "servo.json"
    rc = main(["servo-test", "--deg", "30", "--compensation", "1.45", "--plot", str(png), "--json", str(j)])
    out = capsys.readouterr().out
    assert rc == 0
    m = re.search(r"10-90% rise\s+: (\d+\.\d+) s", out)
    assert m, out
    doc = json.loads(j.read_text())
    assert float(m.group(1)) == pytest.approx(doc["rise_time_s"], abs=1e-4)
    # reference regression: 0.052 s rise, 0.5-2.4 % overshoot
    assert 0.045 <= doc["rise_time_s"] <= 0.06
    assert 0.0 <= doc["overshoot_pct"] <= 3.0
    assert doc["step_deg"] == 30.0 and doc["compensation"] == 1.45
    assert 0.0 < doc["first_move_s"] < 0.05
    assert png.stat().st_size > 0


def test_perf_quick(capsys, tmp_path):
    j = tmp_path / "perf.json"
    rc = main(["perf", "physics", "--quick", "--no-startup", "--batch", "64", "--json", str(j)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "substeps/s" in out
    doc = json.loads(j.read_text())
    # speed figures belong to the benchmark, not to the tests: only check they are measured
    for key in ("single_substeps_per_s", "batch_substeps_per_s", "simulate_substeps_per_s"):
        assert math.isfinite(doc[key]) and doc[key] > 0.0, key
    assert doc["batch_size"] == 64
    fig = doc["figures"]
    assert fig["simulate_substeps_per_s"] == doc["simulate_substeps_per_s"] and fig["cold_start_s"] is None
    assert [t["name"] for t in doc["targets"]] == ["simulate / single rocket substeps", "cold start (s)"]
    assert "targets" in out


def test_perf_env_quick(capsys, tmp_path):
    j = tmp_path / "perf_env.json"
    rc = main(["perf", "env", "--quick", "--batch", "16", "--json", str(j)])
    out = capsys.readouterr().out
    assert rc == 0 and "CartPole" in out and "vector env" in out
    doc = json.loads(j.read_text())
    for key in ("scalar_steps_per_s", "vector_env_steps_per_s", "cartpole_steps_per_s", "sb3_vec_env_steps_per_s"):
        assert math.isfinite(doc[key]) and doc[key] > 0.0, key
    assert doc["vector_num_envs"] == 16
    assert doc["scalar_over_cartpole"] == doc["scalar_steps_per_s"] / doc["cartpole_steps_per_s"]
    assert doc["figures"]["sb3_env_steps_per_s"] == doc["sb3_vec_env_steps_per_s"]
    assert [t["name"] for t in doc["targets"]] == ["SB3 / vector env steps"]


@pytest.mark.slow
def test_perf_all_quick_writes_every_figure_and_target(capsys, tmp_path):
    from experiments.perf import FIGURE_KEYS, TARGETS

    j = tmp_path / "perf_all.json"
    rc = main(["perf", "all", "--quick", "--batch", "16", "--json", str(j)])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(j.read_text())
    assert {"physics", "env", "tuner", "processes"} <= set(doc)  # the nested sections stay
    fig = doc["figures"]
    assert set(FIGURE_KEYS) <= set(fig)
    for key in FIGURE_KEYS:
        if key == "cold_start_s":  # --quick skips the empty-cache compile
            assert fig[key] is None
        else:
            assert isinstance(fig[key], float) and math.isfinite(fig[key]) and fig[key] > 0.0, key
    assert fig["objective_env_steps_per_s"] == doc["tuner"]["tuner_env_steps_per_s"]
    assert len(fig["load_average"]) == 2 and all(x >= 0.0 for x in fig["load_average"])
    assert fig["cpu_count"] >= 1
    assert [t["name"] for t in doc["targets"]] == [t[0] for t in TARGETS]
    for t in doc["targets"]:
        assert set(t) == {"name", "value", "op", "target", "met"}
        assert t["met"] is None if t["name"] == "cold start (s)" else isinstance(t["met"], bool)
        assert t["name"] in out
    assert "fly --plot none" in out and "CartPole" in out
