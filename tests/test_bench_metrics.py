"""The bench's figures: episode metrics on hand-made logs, the burn / post-burnout split of the
episode cost, CVaR of the scenario-weighted set, the bench row and its tables, the stress set."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from experiments.bench_metrics import (
    EXPERIMENT_SCENARIOS_DIR,
    STRESS_SCENARIOS,
    TABLE_COLUMNS,
    controller_row,
    episode_probabilities,
    markdown_table,
    resolve_scenarios,
    scenario_table,
    weighted_cvar,
)
from rocket_env.envs.cost import C_FAIL, N_COST, trajectory_cost
from rocket_env.envs.metrics import (
    ATTITUDE_ERROR_LIMIT_RAD,
    EPISODE_METRICS,
    SERVO_RATE_LIMIT_FRACTION,
    episode_metrics,
    servo_slew_rate_rad_s,
    stage_costs,
)
from rocket_env.envs.registration import ENV_KWARGS
from rocket_env.envs.rollout import Rollout, rollout
from rocket_env.envs.scenarios import (
    Scenario,
    ScenarioSet,
    load_scenarios,
    scenario_means,
    weighted_score,
)
from rocket_env.envs.task import make_task
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.sim.state import E_BURNOUT, N_EVENTS

T = 10  # ticks of the hand-made rollout
FAIL_PENALTY = 50.0


def _hand_rollout(task) -> Rollout:
    """Three hand-made episodes of T ticks at the task's period:

    row 0: a hold (setpoint 0), burnout at tick 5, 12 deg off at ticks 3-4, a full-travel command
        at ticks 3-4, one actuator move at the slew rate (tick 2) and one at half of it (tick 3);
    row 1: a 0.1 rad step at t = 0 that settles (within 5 % from tick 3), ends at tick 6, no burnout;
    row 2: the same step that never settles, fails at its last tick (after burnout at tick 5).
    """
    dt = task.controller_dt_s
    slew = servo_slew_rate_rad_s(task.rocket)
    n = 3
    theta = np.zeros((n, T + 1))
    sp = np.zeros((n, T + 1))
    q = np.zeros((n, T + 1))
    act = np.zeros((n, T + 1))
    a = np.zeros((n, T + 1))
    theta[0, 3:5] = math.radians(12.0)
    q[0, 1:] = 0.1
    a[0] = [0.0, 0.5, -0.5, 1.0, 1.0, 0.05, 0.05, 0.0, 0.0, 0.0, 0.0]
    act[0, 2:] = slew * dt  # tick 2: at the slew rate
    act[0, 3:] += 0.5 * slew * dt  # tick 3: half of it
    sp[1:, 1:] = 0.1
    theta[1] = [0.0, 0.05, 0.09, 0.098, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]
    a[1, 1:] = 0.3
    theta[2] = np.linspace(0.0, 0.08, T + 1)
    a[2, 1:] = -0.2
    steps = np.array([T, 6, T])
    for c in range(7, T + 1):  # after its end a row repeats its last values
        for arr in (theta, sp, q, act, a):
            arr[1, c] = arr[1, 6]
    events = -np.ones((n, N_EVENTS))
    events[[0, 2], E_BURNOUT] = 5 * dt
    failed = np.array([False, False, True])
    comps = np.zeros((n, N_COST))
    cost = np.zeros(n)
    for i in range(n):
        k = steps[i]
        tc = trajectory_cost(theta[i, 1 : k + 1], q[i, 1 : k + 1], sp[i, 1 : k + 1], a[i, 1 : k + 1], dt,
                             task.cost_weights)
        comps[i, :4] = [tc["attitude"], tc["rate"], tc["actuator"], tc["actuator_rate"]]
        comps[i, C_FAIL] = FAIL_PENALTY if failed[i] else 0.0
        cost[i] = tc["total"] + comps[i, C_FAIL]
    return Rollout(
        task=task, t_s=np.arange(T + 1) * dt, theta_rad=theta, q_rad_s=q, setpoint_rad=sp, actuator_rad=act,
        action=a, steps=steps, episode_cost=cost, cost_components=comps, failed=failed, terminated=failed.copy(),
        events=events, setpoint_program=np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [1.0, 0.1, 0.0]]),
    )


@pytest.fixture(scope="module")
def hand(hold_task):
    return _hand_rollout(hold_task)


def test_episode_metrics_of_hand_made_logs(hand):
    dt = hand.task.controller_dt_s
    m = episode_metrics(hand)
    assert list(m) == list(EPISODE_METRICS)
    assert all(v.shape == (3,) for v in m.values())
    np.testing.assert_array_equal(m["success"], [True, True, False])
    # row 0: two ticks 12 deg off (limit 10 deg), two saturated, TV 0.5+1+1.5+0.95+0.05, effort sum a^2 dt
    assert m["time_attitude_error_over_limit_s"][0] == pytest.approx(2 * dt)
    assert m["attitude_limit_violated"].tolist() == [True, False, False]
    assert ATTITUDE_ERROR_LIMIT_RAD < m["max_abs_attitude_error_rad"][0] == pytest.approx(math.radians(12.0))
    assert m["attitude_rmse_rad"][0] == pytest.approx(math.radians(12.0) * math.sqrt(2 / T))
    assert m["time_in_saturation_s"][0] == pytest.approx(2 * dt)
    assert m["total_variation"][0] == pytest.approx(4.0)
    assert m["control_effort_s"][0] == pytest.approx(dt * (0.25 + 0.25 + 1.0 + 1.0 + 0.0025 + 0.0025))
    # the actuator: one tick at the slew rate, one at half of it (below SERVO_RATE_LIMIT_FRACTION)
    slew = servo_slew_rate_rad_s(hand.task.rocket)
    assert SERVO_RATE_LIMIT_FRACTION > 0.5
    assert m["max_actuator_rate_rad_s"][0] == pytest.approx(slew)
    assert m["time_at_servo_rate_limit_s"][0] == pytest.approx(dt)
    # commanded changes of 0.5, 1, 1.5 and 0.95 of travel in one period are faster than the servo; 0.05 is not
    dmax = hand.task.rocket.actuator.max_angle_rad
    assert 0.05 * dmax / dt < slew < 0.5 * dmax / dt
    assert m["time_command_rate_over_slew_s"][0] == pytest.approx(4 * dt)
    # row 1 ends at tick 6: what its logs repeat after that is not counted
    assert m["duration_s"][1] == pytest.approx(6 * dt)
    assert m["control_effort_s"][1] == pytest.approx(6 * dt * 0.09)
    assert m["total_variation"][1] == pytest.approx(0.3)
    # step rows: the settled one counts with its settling time, the other is not settled (not dropped)
    assert math.isnan(m["settled"][0]) and m["settled"][1] == 1.0 and m["settled"][2] == 0.0
    assert m["settling_time_s"][1] == pytest.approx(3 * dt) and math.isnan(m["settling_time_s"][2])


def test_rollout_metrics_row_is_the_episode_metrics_row(hand):
    m = episode_metrics(hand)
    for i in range(hand.n):
        row = hand.metrics(i)
        assert list(row) == list(EPISODE_METRICS)
        for key, v in row.items():
            assert (math.isnan(v) and math.isnan(m[key][i])) or v == m[key][i], key
    every = hand.all_metrics()
    for i in range(hand.n):
        one = hand.metrics(i)
        assert all(every[i][k] == one[k] or (math.isnan(every[i][k]) and math.isnan(one[k])) for k in one)


def test_burn_and_post_burnout_parts_of_hand_made_episodes(hand):
    """The parts are the shared cost's numpy twin over the ticks before / after burnout; the
    failure penalty belongs to the tick it happened at (row 2: after burnout)."""
    dt, w = hand.task.controller_dt_s, hand.task.cost_weights
    m = episode_metrics(hand)
    np.testing.assert_allclose(m["burn_cost"] + m["post_burnout_cost"], hand.episode_cost, rtol=1e-12)
    for i in (0, 2):
        burn = trajectory_cost(hand.theta_rad[i, 1:6], hand.q_rad_s[i, 1:6], hand.setpoint_rad[i, 1:6],
                               hand.action[i, 1:6], dt, w)["total"]
        assert m["burn_cost"][i] == pytest.approx(burn, rel=1e-12)
    assert m["post_burnout_cost"][2] > FAIL_PENALTY
    assert m["post_burnout_cost"][1] == 0.0  # no burnout event: the motor's nominal burnout, after the end
    assert m["burnout_s"][1] == pytest.approx(hand.task.rocket.motor.ignition_delay_s
                                              + hand.task.rocket.motor.motor.burn_time_s)


def test_burn_split_sums_to_the_episode_cost_in_flown_rollouts(hold_task):
    """Burn + post-burnout = the kernel's episode cost to 1e-9 (relative), over episodes that do not
    fail, fail during the burn and fail after burnout."""
    long_hold = make_task(**dict(ENV_KWARGS["TVCHold-v0"], after_burnout_s=3.0, wind_speed_m_s=0.0))
    good = rollout(hold_task, SeedPID.for_rocket(hold_task.rocket), list(range(4)))
    bad = rollout(long_hold, SeedPID.for_rocket(long_hold.rocket, kp=-0.3, ki=0.05, kd=0.2), list(range(8)))
    saw = set()
    for ro in (good, bad):
        m = episode_metrics(ro)
        np.testing.assert_allclose(m["burn_cost"] + m["post_burnout_cost"], ro.episode_cost, rtol=1e-9, atol=0)
        # the recomputed stage costs are the kernel's continuous cost components
        cont = stage_costs(ro).sum(axis=1)
        np.testing.assert_allclose(cont, ro.cost_components[:, :C_FAIL].sum(axis=1), rtol=1e-9)
        end = ro.t_s[ro.steps]
        for i in range(ro.n):
            if not ro.failed[i]:
                saw.add("none")
            elif end[i] <= m["burnout_s"][i]:
                saw.add("burn")
                assert m["burn_cost"][i] >= ro.cost_components[i, C_FAIL] > 0.0
            else:
                saw.add("post")
                assert m["post_burnout_cost"][i] >= ro.cost_components[i, C_FAIL] > 0.0
    assert saw == {"none", "burn", "post"}  # every case was flown


def test_weighted_cvar_of_a_hand_made_set():
    # scenario A (weight 1): costs 1, 10; scenario B (weight 1): costs 2, 3, 4, 5
    cost = np.array([1.0, 10.0, 2.0, 3.0, 4.0, 5.0])
    p = episode_probabilities(np.array([0, 0, 1, 1, 1, 1]), np.array([1.0, 1.0]))
    np.testing.assert_allclose(p, [0.25, 0.25, 0.125, 0.125, 0.125, 0.125])
    assert weighted_cvar(cost, p, 0.1) == pytest.approx(10.0)  # the 10 % tail lies in the worst episode
    assert weighted_cvar(cost, p, 0.3) == pytest.approx((10.0 * 0.25 + 5.0 * 0.05) / 0.3)
    assert weighted_cvar(cost, p, 1.0) == pytest.approx(0.5 * 5.5 + 0.5 * 3.5)  # CVaR_1 = the weighted mean
    # a heavier scenario B: its episodes weigh more
    p2 = episode_probabilities(np.array([0, 0, 1, 1, 1, 1]), np.array([1.0, 3.0]))
    assert p2.sum() == pytest.approx(1.0) and p2[2] == pytest.approx(0.75 / 4)
    assert weighted_cvar(cost, p2, 0.2) == pytest.approx((10.0 * 0.125 + 5.0 * 0.075) / 0.2)
    with pytest.raises(ValueError, match="alpha"):
        weighted_cvar(cost, p, 0.0)


def _set(task, names_eps: list[tuple[str, int, float]]) -> ScenarioSet:
    return ScenarioSet(name="hand", scenarios=[
        Scenario(name=nm, env_id="RocketEnv/TVCHold-v0", kwargs={}, task=task, tune_seeds=[],
                 validation_seeds=list(range(k)), weight=w) for nm, k, w in names_eps])


def test_controller_row_keeps_the_weighted_mean_and_adds_the_figures(hold_task, track_task):
    scen = load_scenarios(resolve_scenarios("tiny"))
    tasks, seeds, index = scen.rows("validation")
    ro = rollout(tasks[0], SeedPID.for_rocket(tasks[0].rocket), seeds, tasks=tasks)
    row = controller_row("seed PID", ro, scen, index, {"gains": {"kp": 1.0}, "tuning_evaluations": 8})
    idx = np.asarray(index)
    # exactly the tuners' score (and what the bench has always reported)
    assert row["mean_cost"] == float(weighted_score(scenario_means(ro.episode_cost, idx, 2), scen.weights))
    p = episode_probabilities(idx, scen.weights)
    assert row["mean_cost"] == pytest.approx(float(p @ ro.episode_cost), rel=1e-12)
    assert row["burn_cost"] + row["post_burnout_cost"] == pytest.approx(row["mean_cost"], rel=1e-9)
    assert row["cvar10_cost"] >= row["mean_cost"] and row["worst_cost"] == float(ro.episode_cost.max())
    assert row["worst_cost"] >= row["cvar10_cost"]
    assert row["success_rate"] == 1.0 - row["failure_rate"]
    assert row["episode_costs"] == ro.episode_cost.tolist() and row["episodes"] == ro.n
    assert row["gains"] == {"kp": 1.0} and row["tuning_evaluations"] == 8
    per = row["per_scenario"]
    assert [s["name"] for s in per] == [sc.name for sc in scen.scenarios]
    for k, s in enumerate(per):
        assert s["mean_cost"] == pytest.approx(float(ro.episode_cost[idx == k].mean()))
        assert s["episodes"] == int(np.sum(idx == k)) and "cvar10_cost" in s and "settled_fraction" in s
    assert math.isnan(per[0]["settled_fraction"]) and 0.0 <= per[1]["settled_fraction"] <= 1.0
    for key in ("attitude_rmse_rad", "max_deflection_rad", "time_in_saturation_s", "overshoot_pct",
                "settling_time_s", "rise_time_s", "scenarios", "control_effort_s", "total_variation",
                "time_attitude_error_over_limit_s", "time_at_servo_rate_limit_s", "peak_actuator_rate_rad_s"):
        assert key in row


def test_controller_row_settling_counts_the_unsettled(hand):
    scen = _set(hand.task, [("hold", 1, 1.0), ("steps", 2, 1.0)])
    row = controller_row("hand", hand, scen, [0, 1, 1], None)
    assert row["step_episodes"] == 2 and row["settled_fraction"] == 0.5
    assert row["settling_time_s"] == pytest.approx(3 * hand.task.controller_dt_s)  # the mean over settled ones
    assert row["failure_rate"] == pytest.approx(1 / 3)
    # weights: scenario "hold" holds half the mass with one episode
    assert row["mean_cost"] == pytest.approx(0.5 * hand.episode_cost[0] + 0.25 * hand.episode_cost[1:].sum())
    with pytest.raises(ValueError, match="scenario_index"):
        controller_row("hand", hand, scen, [0, 1], None)


def test_tables_show_the_engineers_columns_and_missing_rows(hand):
    scen = _set(hand.task, [("hold", 1, 1.0), ("steps", 2, 1.0)])
    row = controller_row("PID", hand, scen, [0, 1, 1], {"tuning_evaluations": 48, "tuning_wall_time_s": 12.0})
    rows = [row, {"name": "RL policy", "available": False, "why": "none trained"}]
    table = markdown_table(rows)
    lines = table.splitlines()
    assert lines[0] == "| " + " | ".join(TABLE_COLUMNS) + " |"
    assert all(line.count("|") == len(TABLE_COLUMNS) + 1 for line in lines)
    assert "| PID | " in table and "| 67 % |" in table and "| 48 / 12 s |" in table and "50 %" in table
    assert "| RL policy | n/a: none trained |" in table
    st = scenario_table(rows)
    assert st.splitlines()[0] == "| controller | hold | steps |"
    assert "(50 % failed)" in st


def test_stress_set_ships_loads_and_is_never_tuned_on(tvc_rocket):
    path = resolve_scenarios(STRESS_SCENARIOS)
    assert path == EXPERIMENT_SCENARIOS_DIR / "tvc_stress.toml"
    assert resolve_scenarios(str(path)) == path and resolve_scenarios("tvc_stress.toml") == path
    by_path = load_scenarios(path)
    assert by_path.name == "tvc-stress" and len(by_path.scenarios) >= 6
    assert by_path.seeds("tune") == []  # nothing to tune on
    default = load_scenarios(resolve_scenarios(None, tvc_rocket))
    assert not set(by_path.seeds("validation")) & set(default.seeds("validation") + default.seeds("tune"))
    steps = [sc.task.setpoint for sc in by_path.scenarios if sc.task.setpoint and sc.task.setpoint.kind == "step"]
    assert any(abs(abs(s.value) - math.radians(20.0)) < 1e-12 for s in steps)
    assert any(s.value < 0 for s in steps)
    assert any(sc.task.setpoint and sc.task.setpoint.kind == "ramp" for sc in by_path.scenarios)
    # shipped with the package: the experiments package's data globs match the file
    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    globs = pyproject["tool"]["setuptools"]["package-data"]["experiments"]
    root = EXPERIMENT_SCENARIOS_DIR.parent
    assert any(path in set(root.glob(g)) for g in globs)


def test_seed_pid_flies_one_episode_of_each_stress_scenario(tvc_rocket):
    scen = load_scenarios(resolve_scenarios(STRESS_SCENARIOS))
    tasks = [sc.task for sc in scen.scenarios]
    seeds = [sc.validation_seeds[0] for sc in scen.scenarios]
    ro = rollout(tasks[0], SeedPID.for_rocket(tvc_rocket), seeds, tasks=tasks)
    assert np.all(np.isfinite(ro.episode_cost)) and np.all(ro.episode_cost > 0.0)
    assert np.all(ro.steps > 0)
    row = controller_row("seed PID", ro, scen, np.arange(len(tasks)), None)
    assert len(row["per_scenario"]) == len(tasks)
