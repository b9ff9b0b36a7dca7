"""PID tuning: the searches find known optima, resume without re-flying, reproduce from
the seed; the objective flies candidates x scenarios in one batch; the CLI end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from experiments.cli import main
from rocket_env.envs.scenarios import load_scenarios, scenario_path, scenario_set_from_dict, weighted_score
from tuners.objective import Objective
from tuners.search import bayes_search, grid_search, pattern_search
from tuners.tune import default_bounds

TINY = str(scenario_path("tiny"))

# A linear pitch plant, theta'' = b u, sampled at 10 ms, under u = -(kp theta + kd Q): the optimal
# (kp, kd) for the cost sum dt (w theta^2 + r u^2) from a unit tilt is the discrete LQR gain.
DT, B_GAIN, W_THETA, R_U = 0.01, 80.0, 400.0, 0.4
AD = np.array([[1.0, DT], [0.0, 1.0]])
BD = np.array([[0.5 * B_GAIN * DT**2], [B_GAIN * DT]])
QD = DT * np.diag([W_THETA, 0.0])
RD = np.array([[DT * R_U]])


def linear_cost(x: np.ndarray) -> dict[str, np.ndarray]:
    out = []
    for kp, kd in np.atleast_2d(x):
        k = np.array([[kp, kd]])
        acl = AD - BD @ k
        if np.max(np.abs(np.linalg.eigvals(acl))) >= 1.0:
            out.append(1e3)
            continue
        p = solve_discrete_lyapunov(acl.T, QD + k.T @ RD @ k)
        out.append(float(p[0, 0]))
    return {"cost": np.array(out)}


def lqr_optimum() -> np.ndarray:
    p = solve_discrete_are(AD, BD, QD, RD)
    return np.linalg.solve(RD + BD.T @ p @ BD, BD.T @ p @ AD)[0]


BOUNDS = [(0.5, 50.0), (0.05, 5.0)]


@pytest.mark.slow
def test_grid_and_bayes_find_the_lqr_gains_of_a_linear_pitch_plant():
    k_opt = lqr_optimum()
    best_cost = linear_cost(k_opt)["cost"][0]
    g = grid_search(linear_cost, BOUNDS, 400, ("kp", "kd"), progress=False)
    gx, gc = g.best()
    b = bayes_search(linear_cost, BOUNDS, 60, ("kp", "kd"), seed=1, progress=False)
    bx, bc = b.best()
    for x, c in ((gx, gc), (bx, bc)):
        assert c == pytest.approx(best_cost, rel=0.01)
        np.testing.assert_allclose(x, k_opt, rtol=0.1)
    assert g.n <= 400 and b.n == 60  # the grid's pattern stops once its span is below the tolerance


class Counting:
    def __init__(self, fail_after: int | None = None):
        self.calls = 0
        self.flown = 0
        self.fail_after = fail_after

    def __call__(self, x):
        if self.fail_after is not None and self.calls >= self.fail_after:
            raise KeyboardInterrupt("killed")
        self.calls += 1
        self.flown += np.atleast_2d(x).shape[0]
        return linear_cost(x)


@pytest.mark.parametrize("method", ["grid", "grid-compass", "grid-full", "pattern",
                                    pytest.param("bayes", marks=pytest.mark.slow)])
def test_a_killed_search_resumes_without_reflying_and_ends_the_same(tmp_path, method):
    def run(evaluate, folder):
        if method.startswith("grid"):
            poll = method.removeprefix("grid-") if "-" in method else "staged"
            return grid_search(evaluate, BOUNDS, 60, ("kp", "kd"), folder=folder, progress=False, poll=poll)
        if method == "pattern":  # a start far from the optimum: the kill lands while the pattern travels
            return pattern_search(evaluate, BOUNDS, 60, ("kp", "kd"), (0.6, 4.0), 0.3, folder=folder, progress=False)
        return bayes_search(evaluate, BOUNDS, 40, ("kp", "kd"), seed=3, q=4, folder=folder, progress=False)

    whole = run(Counting(), tmp_path / "whole")
    first = Counting(fail_after=3)
    with pytest.raises(KeyboardInterrupt):
        run(first, tmp_path / "cut")
    second = Counting()
    resumed = run(second, tmp_path / "cut")
    assert first.flown + second.flown == resumed.n == whole.n  # nothing flown twice
    np.testing.assert_allclose(resumed.x, whole.x, rtol=1e-9)
    assert resumed.best()[1] == whole.best()[1]
    again = Counting()
    run(again, tmp_path / "cut")
    assert again.flown == 0  # a finished search re-flies nothing


def log_bowl(centre: np.ndarray, weights: np.ndarray):
    def cost(x: np.ndarray) -> dict[str, np.ndarray]:
        return {"cost": np.sum(weights * (np.log(np.atleast_2d(x)) - centre) ** 2, axis=1)}

    return cost


@pytest.mark.parametrize("poll", ["staged", "compass", "full"])
def test_the_pattern_travels_at_its_span_and_refines_where_it_stops(poll):
    # an optimum 12 spans from the start on the longest axis: a span shrunk every round (x2) could
    # travel 2 spans in all, so reaching it needs the span kept while the incumbent moves
    centre, span = np.array([2.0, -1.0, 0.5]), 0.5
    start = np.exp([-3.0, 3.0, -3.0])
    bounds = [(math.exp(-4.0), math.exp(4.0))] * 3
    h = pattern_search(log_bowl(centre, np.array([1.0, 3.0, 0.5])), bounds, 1000, ("a", "b", "c"), start, span,
                       progress=False, poll=poll)
    u = np.log(np.array(h.x))
    assert np.max(np.abs(u[np.argmin(h.cost)] - centre)) < 2e-3
    travelled = np.max(np.abs(u - np.log(start)), axis=0)
    assert np.max(travelled) > 10 * span
    # the first moves keep the span: the early evaluations lie on the start's lattice of spacing `span`
    steps = (u[: 6 * len(centre)] - np.log(start)) / span
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert h.best()[1] < 1e-5 and h.n < 1000  # it stopped at its tolerance, not at the budget


def test_the_grid_patterns_poll_is_clipped_to_the_bounds_and_finds_an_optimum_on_one():
    # the optimum sits on the upper kd bound: the pattern's points never leave the box, and it ends there
    lo, hi = np.log([b[0] for b in BOUNDS]), np.log([b[1] for b in BOUNDS])
    centre = np.array([0.3 * lo[0] + 0.7 * hi[0], hi[1] + 1.0])
    h = grid_search(log_bowl(centre, np.ones(2)), BOUNDS, 200, ("kp", "kd"), progress=False)
    u = np.log(np.array(h.x))
    assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
    np.testing.assert_allclose(np.log(h.best()[0]), [centre[0], hi[1]], atol=2e-3)
    with pytest.raises(ValueError, match="poll = 'diagonal'"):
        grid_search(linear_cost, BOUNDS, 20, ("kp", "kd"), progress=False, poll="diagonal")


@pytest.mark.slow
def test_bayes_is_reproducible_from_its_seed():
    a = bayes_search(linear_cost, BOUNDS, 24, ("kp", "kd"), seed=7, progress=False)
    b = bayes_search(linear_cost, BOUNDS, 24, ("kp", "kd"), seed=7, progress=False)
    c = bayes_search(linear_cost, BOUNDS, 24, ("kp", "kd"), seed=8, progress=False)
    assert a.x == b.x and a.cost == b.cost and a.x != c.x


def test_resume_with_other_settings_is_refused(tmp_path):
    grid_search(linear_cost, BOUNDS, 9, ("kp", "kd"), folder=tmp_path, progress=False, meta={"seed": 0})
    with pytest.raises(ValueError, match=r"other settings \(seed: 0 -> 1\)"):
        grid_search(linear_cost, BOUNDS, 9, ("kp", "kd"), folder=tmp_path, progress=False, meta={"seed": 1})


@pytest.mark.parametrize("bounds", [[(0.0, 1.0), (0.1, 1.0)], [(2.0, 1.0), (0.1, 1.0)], [(0.1, math.inf), (0.1, 1.0)]])
def test_bad_bounds_are_refused(bounds):
    with pytest.raises(ValueError, match="bounds for kp"):
        grid_search(linear_cost, bounds, 9, ("kp", "kd"), progress=False)


def test_objective_flies_candidates_by_scenarios_in_one_batch_and_matches_single_flights(tvc_rocket):
    rocket = tvc_rocket
    scen = load_scenarios(TINY)
    ob = Objective(rocket, scen)
    x = np.array([[0.6, 0.05, 0.2], [2.0, 0.2, 0.4]])
    both = ob.evaluate(x)
    for g in range(2):
        one = ob.evaluate(x[g : g + 1])
        assert one.cost[0] == both.cost[g]
        np.testing.assert_array_equal(one.scenario_cost[0], both.scenario_cost[g])
    assert both.scenario_cost.shape == (2, 2) and np.all(both.failure_rate == 0.0)
    with pytest.raises(ValueError, match="tuned pid parameters"):
        Objective(rocket, scen, names=("kp", "gain"))


def test_one_scenario_weighted_score_for_the_tuners_and_evaluate(tvc_rocket):
    from agents.evaluate import evaluate_controller
    from rocket_env.flight_computer.controllers import SeedPID

    rocket = tvc_rocket
    scen = load_scenarios(TINY)
    scen.scenarios[1].weight = 3.0
    x = np.array([[0.6, 0.05, 0.2]])
    ev = Objective(rocket, scen, split="validation").evaluate(x)
    res = evaluate_controller(SeedPID.for_rocket(rocket, kp=0.6, ki=0.05, kd=0.2), scen)
    per = np.array([sc["mean_cost"] for sc in res["scenarios"]])
    np.testing.assert_allclose(ev.scenario_cost[0], per, rtol=1e-12)
    assert res["mean_cost"] == scen.score(per) == weighted_score(per, [1.0, 3.0])
    assert res["mean_cost"] == pytest.approx((per[0] + 3.0 * per[1]) / 4.0, rel=1e-14)
    assert ev.shared_cost[0] == pytest.approx(res["mean_cost"], rel=1e-12)


def test_built_in_scenario_sets_by_name_and_by_the_rockets_actuator(fins_rocket):
    assert scenario_path("tiny") == scenario_path("tiny.toml") and scenario_path("tiny").is_file()
    assert scenario_path(None).name == "tvc_default.toml"
    assert scenario_path(None, fins_rocket).name == "fins_step.toml"
    with pytest.raises(ValueError, match=r"--scenarios nope: not a file nor a built-in set \(fins_step, tiny"):
        scenario_path("nope")


def test_scenario_seeds_for_tuning_and_validation_never_meet():
    scen = load_scenarios(scenario_path("tvc_default"))
    assert not set(scen.seeds("tune")) & set(scen.seeds("validation"))
    raw = {"tune_seed0": 0, "validation_seed0": 10, "scenario": [{"env": "TVCHold-v0"}]}
    with pytest.raises(ValueError, match="too close"):
        scenario_set_from_dict(raw)
    with pytest.raises(ValueError, match="env = 'Nope'"):
        scenario_set_from_dict({"scenario": [{"env": "Nope"}]})
    with pytest.raises(ValueError, match="unknown key"):
        scenario_set_from_dict({"scenario": [{"env": "TVCHold-v0", "episode": 3}]})
    with pytest.raises(ValueError, match="wind_speed_m_s"):
        scenario_set_from_dict({"scenario": [{"env": "TVCHold-v0", "kwargs": {"wind_speed_m_s": [3, 1]}}]})


def test_default_bounds_come_from_the_lqr_scale_and_hold_the_seed_gains(tvc_rocket):
    b = default_bounds(tvc_rocket, ("kp", "ki", "kd"))
    assert b["kp"][0] < 0.6 < b["kp"][1] and b["kd"][0] < 0.2 < b["kd"][1] and b["ki"][0] < 0.05 < b["ki"][1]


def test_cli_tune_end_to_end_and_resume(tmp_path, capsys):
    out = tmp_path / "tune"
    rc = main(["tune", "--method", "grid", "--budget", "8", "--scenarios", TINY, "--out", str(out), "--quiet",
               "--no-landscape"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "gains (flight-computer convention" in text and "validation cost" in text
    doc = json.loads((out / "result.json").read_text())
    for key in ("gains", "validation_cost", "baseline_cost", "evaluations", "wall_time_s", "phase_margin_deg",
                "gain_margin_db"):
        assert key in doc, key
    assert set(doc["gains"]) >= {"kp", "ki", "kd", "k_damping", "k_all", "reduction"}
    assert doc["evaluations"] == 8 and 0.0 <= doc["validation_pass_rate"] <= 1.0
    assert len(doc["validation"]["scenarios"]) == 2
    for name in ("responses.png", "convergence.png", "margins.png"):
        assert (out / name).stat().st_size > 1000
    lines = (out / "evaluations.jsonl").read_text().splitlines()
    rc = main(["tune", "--method", "grid", "--budget", "8", "--scenarios", TINY, "--resume", str(out), "--quiet",
               "--no-plots"])
    assert rc == 0 and (out / "evaluations.jsonl").read_text().splitlines() == lines  # nothing re-flown
    assert main(["tune", "--scenarios", "nope", "--quiet"]) == 2
    assert main(["tune", "--bounds", "kp=1", "--scenarios", TINY, "--quiet"]) == 2


def test_cli_tune_set_changes_every_flight_not_only_the_margin_model(tmp_path):
    """--set is the rocket the tuning and validation flights fly (and the margins are checked on)."""
    costs = {}
    for label, extra in (("nominal", []), ("slow servo", ["--set", "actuator.servo_compensation=3"]),
                         ("extended", ["--set", "aero.model=extended"])):
        out = tmp_path / label
        assert main(["tune", "--method", "grid", "--budget", "2", "--scenarios", TINY, "--out", str(out), "--quiet",
                     "--no-plots", "--no-margin-constraints", *extra]) == 0
        doc = json.loads((out / "result.json").read_text())
        costs[label] = (doc["validation_cost"], doc["baseline_cost"])
    assert costs["slow servo"][1] != costs["nominal"][1] and costs["extended"][1] != costs["nominal"][1]


def test_cli_tune_resume_of_another_rocket_is_refused(tmp_path, capsys):
    out = tmp_path / "tune"
    base = ["tune", "--method", "grid", "--budget", "2", "--scenarios", TINY, "--quiet", "--no-plots",
            "--no-margin-constraints"]
    assert main([*base, "--out", str(out)]) == 0
    capsys.readouterr()
    assert main([*base, "--resume", str(out), "--set", "actuator.servo_compensation=3"]) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "rocket_digest" in err and "scenarios_digest" in err


def test_scenario_override_mappings_keep_their_types():
    """A scenario's own overrides as a TOML table keep a boolean a boolean, with or without --set."""
    raw = {"scenario": [{"name": "no damping", "env": "TVCHold-v0", "episodes": 1, "validation_episodes": 1,
                         "kwargs": {"overrides": {"aero.body_pitch_damping": False}}}]}
    for extra in (None, ["actuator.servo_compensation=3"]):
        (sc,) = scenario_set_from_dict(raw, overrides=extra).scenarios
        assert sc.task.rocket.aero.body_pitch_damping is False


def test_scenario_overrides_follow_the_scenarios_own():
    plain = load_scenarios("tiny")
    slow = load_scenarios("tiny", overrides=["actuator.servo_compensation=3"])
    for a, b in zip(plain.scenarios, slow.scenarios, strict=True):
        assert b.task.rocket.actuator.servo_compensation == 3.0 != a.task.rocket.actuator.servo_compensation
    with pytest.raises(ValueError, match="allowed: a list of 'SECTION.FIELD=VALUE' strings"):
        load_scenarios("tiny", overrides="actuator.servo_compensation=3")


def _sweep(pm, gm, gm_low, stable=True):
    from rocket_env.linear.burn_margins import BurnMargins

    n = len(pm)
    return BurnMargins.from_arrays(np.linspace(0.2, 3.0, n), np.full(n, stable), np.array(pm, float),
                                   np.array(gm, float), np.array(gm_low, float), np.full(n, 0.05),
                                   np.full(n, 2.0), np.zeros(n, bool))


def test_margin_penalty_bounds_phase_and_gain_margin_both_ways():
    from tuners.objective import CONSTRAINT_PENALTY, DEFAULT_CONSTRAINTS, margin_penalty

    ok = _sweep([40.0, 35.0], [9.0, 7.0], [-12.0, -7.0])
    assert margin_penalty(ok, DEFAULT_CONSTRAINTS) == 0.0
    # each shortfall counts relative to its limit: PM 5 deg short of 30, GM up 1 dB short, GM down 2 dB short of -6
    bad = _sweep([25.0, 35.0], [9.0, 5.0], [-12.0, -4.0])
    want = CONSTRAINT_PENALTY * (5.0 / 30.0 + 1.0 / 6.0 + 2.0 / 6.0)
    assert margin_penalty(bad, DEFAULT_CONSTRAINTS) == pytest.approx(want)
    # no lower gain limit (a stable open loop) and no upper one pass; unstable anywhere costs the most
    assert margin_penalty(_sweep([40.0], [np.inf], [-np.inf]), DEFAULT_CONSTRAINTS) == 0.0
    worst = margin_penalty(_sweep([40.0], [9.0], [-12.0], stable=False), DEFAULT_CONSTRAINTS)
    assert worst == pytest.approx(CONSTRAINT_PENALTY * (31.0 / 30.0 + 2 * 7.0 / 6.0))


def test_the_margin_constraint_checks_the_burn_densely_and_catches_the_thrust_peak(tvc_rocket):
    from tuners.objective import margin_penalty

    margins_only = {"min_phase_margin_deg": 30.0, "min_gain_margin_db": 6.0}
    ob = Objective(tvc_rocket, load_scenarios(TINY), constraints=margins_only)
    bm = ob.burn_margins(np.array([0.8534, 0.7299, 0.1564]))  # gains tuned with margins at six burn times only
    assert bm.t_s.size > 100 and np.max(np.diff(bm.t_s)) <= 0.025 + 1e-9
    assert 0.35 <= bm.min_phase_margin_t_s <= 0.575 and bm.min_phase_margin_deg < 30.0
    assert ob.evaluate(np.array([[0.8534, 0.7299, 0.1564]])).penalty[0] == pytest.approx(
        margin_penalty(bm, margins_only))


def test_lqr_family_candidates_fly_the_design_they_name(tvc_rocket):
    from rocket_env.envs.rollout import rollout
    from tuners.families import LQRFamily
    from tuners.lqr import design_lqr

    scen = load_scenarios(TINY)
    ob = Objective(tvc_rocket, scen, family="lqr")
    assert isinstance(ob.family, LQRFamily) and ob.names[0] == "actuator_weight"
    x = np.array([[5.0, 1e-3, 10.0, 1e-6, 20.0]])
    ev = ob.evaluate(x)
    sched = design_lqr(tvc_rocket, actuator_weight=5.0, actuator_rate_weight=1e-3, integral_weight=10.0,
                       observer_recovery_rad2=1e-6, prefilter_rad_s=20.0)
    tasks, seeds, index = scen.rows("tune")
    ro = rollout(tasks[0], sched.controller(), seeds, tasks=tasks)
    per = [ro.episode_cost[np.asarray(index) == k].mean() for k in range(len(scen.scenarios))]
    assert ev.shared_cost[0] == pytest.approx(float(scen.score(np.array(per))), rel=1e-12)
    assert ev.cost[0] >= ev.shared_cost[0]
    with pytest.raises(ValueError, match="tuned lqr parameters"):
        Objective(tvc_rocket, scen, family="lqr", names=("kp",))


def test_limit_cycle_check_flies_10_and_20_deg_steps_on_tuning_seeds_and_penalises_ringing(tvc_rocket):
    from rocket_env.envs.scenarios import scenario_path
    from tuners.objective import CONSTRAINT_PENALTY, STEP_CHECK_DEG

    scen = load_scenarios(scenario_path(None, tvc_rocket))
    ob = Objective(tvc_rocket, scen, constraints={"max_final_p2p_deg": 0.5})
    tasks, seeds = ob.step_check_rows()
    sizes = sorted({round(np.degrees(t.setpoint.value)) for t in tasks})
    assert sizes == sorted(STEP_CHECK_DEG) and set(seeds) <= set(scen.seeds("tune"))
    x = np.array([[0.6, 0.05, 0.2], [0.8534, 0.7299, 0.1564]])  # the seed's gains ring after the step
    p2p = ob.final_p2p_deg(x)
    assert p2p[0] > 2.0 and np.all(np.isfinite(p2p))
    ev = ob.evaluate(x)
    np.testing.assert_allclose(ev.penalty, CONSTRAINT_PENALTY * np.maximum(p2p - 0.5, 0.0) / 0.5, rtol=1e-12)
    from rocket_env.envs.scenarios import scenario_set_from_dict

    hold_only = scenario_set_from_dict({"name": "holds", "scenario": [  # no step: nothing to check
        {"name": "hold", "env": "RocketEnv/TVCHold-v0", "episodes": 1, "validation_episodes": 1}]})
    assert Objective(tvc_rocket, hold_only).step_check_rows() is None
    assert np.all(np.isnan(Objective(tvc_rocket, hold_only).final_p2p_deg(x)))


def test_pid_family_keeps_the_rockets_structure_unless_the_torque_controller_is_chosen(tvc_rocket):
    from tuners.families import PIDFamily

    x = np.array([0.5, 0.2, 0.1])
    assert PIDFamily(tvc_rocket).scalar_controller(x).torque_controller is tvc_rocket.controller.torque_controller
    on = PIDFamily(tvc_rocket, torque_controller=True)
    assert on.scalar_controller(x).torque_controller and on.controller(np.vstack([x, x])).torque_controller
    assert on.values(x) == {**on.fixed, "kp": 0.5, "ki": 0.2, "kd": 0.1}


def test_a_nan_margin_is_not_a_margin_met():
    from tuners.objective import DEFAULT_CONSTRAINTS, margin_penalty

    assert margin_penalty(_sweep([np.nan, 40.0], [9.0, 9.0], [-9.0, -9.0]), DEFAULT_CONSTRAINTS) > 0.0
    assert margin_penalty(_sweep([40.0, 40.0], [9.0, np.nan], [-9.0, -9.0]), DEFAULT_CONSTRAINTS) > 0.0


def test_lqr_designs_are_kept_per_full_parameter_set_not_per_searched_vector(tvc_rocket):
    from tuners.families import LQRFamily

    fam = LQRFamily(tvc_rocket, names=("actuator_weight",))
    x = np.array([3.0])
    a = fam.schedule(x)
    assert fam.schedule(x) is a  # kept for the candidate's flights, checks and margins
    fam.fixed["integral_weight"] = 500.0  # as tune.score() sets the unsearched parameters
    b = fam.schedule(x)
    assert b is not a and b.integral and not a.integral
