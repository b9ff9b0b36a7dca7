"""Robustness curves on a tiny configuration: structure, common episodes, the nominal point shared
by the axes, equivalence with a direct rollout, the plot."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments.robustness import NOMINAL, START_RANDOMIZATION, plot_robustness, robustness_curves
from rocket_env.envs.registration import ENV_KWARGS
from rocket_env.envs.rollout import rollout
from rocket_env.envs.task import make_task
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.jsonio import to_json

SEED = 7


@pytest.fixture(scope="module")
def tiny_curves(tvc_rocket):
    pid = SeedPID.for_rocket(tvc_rocket)
    ctrls = [("PID a", pid), ("PID b", SeedPID.for_rocket(tvc_rocket)), ("weak PID", SeedPID.for_rocket(
        tvc_rocket, kp=0.2, ki=0.0, kd=0.05))]
    return robustness_curves(tvc_rocket, ctrls, episodes_per_point=2, seed=SEED,
                             axes=("misalignment_deg", "mass_inertia_scale"),
                             values={"misalignment_deg": [0.0, 3.0], "mass_inertia_scale": [1.0, 1.3]})


def test_curves_are_json_safe_and_shaped(tiny_curves):
    c = tiny_curves
    json.dumps(to_json(c), allow_nan=False)
    assert [a["name"] for a in c["axes"]] == ["misalignment_deg", "mass_inertia_scale"]
    assert c["seeds"] == [SEED, SEED + 1] and c["tasks"] == ["hold", "step"]
    # 3 distinct conditions (the nominal point is on both axes) x 2 tasks x 2 episodes
    assert c["episodes_per_controller"] == 3 * 2 * 2
    for axis in c["axes"]:
        assert len(axis["values"]) == 2 and set(axis["controllers"]) == {"PID a", "PID b", "weak PID"}
        for per_task in axis["controllers"].values():
            for d in per_task.values():
                assert len(d["mean_cost"]) == len(d["failure_rate"]) == len(d["cost_ci95"]) == 2
                for (lo, hi), m in zip(d["cost_ci95"], d["mean_cost"], strict=True):
                    assert lo <= m <= hi
                for (lo, hi), f in zip(d["failure_ci95"], d["failure_rate"], strict=True):
                    assert 0.0 <= lo <= f <= hi <= 1.0


def test_every_controller_sees_the_same_episodes(tiny_curves):
    for axis in tiny_curves["axes"]:
        assert axis["controllers"]["PID a"] == axis["controllers"]["PID b"]  # same controller, same numbers
        assert axis["controllers"]["PID a"] != axis["controllers"]["weak PID"]
    mis, mass = tiny_curves["axes"]
    for name in ("PID a", "weak PID"):  # the nominal point of both axes is one set of episodes
        for kind in ("hold", "step"):
            assert mis["controllers"][name][kind]["mean_cost"][0] == mass["controllers"][name][kind]["mean_cost"][0]


def test_a_point_is_a_direct_rollout_of_its_conditions(tiny_curves, tvc_rocket):
    rand = {k: v for k, v in NOMINAL.items() if k not in ("wind_speed_m_s", "gust_sd_m_s")}
    rand["misalignment_rad"] = math.radians(3.0)
    task = make_task(**dict(ENV_KWARGS["TVCHold-v0"], rocket=tvc_rocket, wind_speed_m_s=0.0, gust_sd_m_s=0.0,
                            randomize={**rand, **START_RANDOMIZATION}))
    ro = rollout(task, SeedPID.for_rocket(tvc_rocket), [SEED, SEED + 1])
    d = tiny_curves["axes"][0]["controllers"]["PID a"]["hold"]
    assert d["mean_cost"][1] == pytest.approx(float(np.mean(ro.episode_cost)), rel=1e-12)
    assert d["failure_rate"][1] == float(np.mean(ro.failed))
    # the misalignment costs the hold something (the nominal hold only corrects the start)
    assert d["mean_cost"][1] > d["mean_cost"][0]


def test_bad_arguments_are_named(tvc_rocket):
    pid = [("PID", SeedPID.for_rocket(tvc_rocket))]
    with pytest.raises(ValueError, match="episodes_per_point"):
        robustness_curves(tvc_rocket, pid, episodes_per_point=0)
    with pytest.raises(ValueError, match="axis"):
        robustness_curves(tvc_rocket, pid, values={"gravity": [1.0]})
    with pytest.raises(ValueError, match="tasks"):
        robustness_curves(tvc_rocket, pid, tasks=("loop",))


def test_plot_writes_one_column_per_axis(tiny_curves, tmp_path):
    p = plot_robustness(tiny_curves, tmp_path / "robustness.png")
    assert p.stat().st_size > 1000


def test_servo_axis_reports_the_servo_speed_of_each_value(tvc_rocket):
    c = robustness_curves(tvc_rocket, [("PID", SeedPID.for_rocket(tvc_rocket))], episodes_per_point=1,
                          axes=("servo_compensation_scale",), values={"servo_compensation_scale": [0.5, 1.0, 2.0]},
                          tasks=("hold",))
    axis = c["axes"][0]
    rise, slew = axis["servo_rise_time_2deg_ms"], axis["servo_slew_rate_deg_s"]
    assert rise[0] < rise[1] < rise[2]  # a larger compensation is a slower servo
    assert slew[0] >= slew[1] >= slew[2] > 0.0
    assert list(axis["controllers"]["PID"]) == ["hold"]
