"""The MPC baseline (tuners.mpc) and its compiled QP solver (rocket_env.sim.qp).

The compiled ADMM solves the same QP cvxpy solves (posed there uncondensed, states as variables)
on random states with and without active travel and rate constraints; without active constraints
the MPC is the LQR it is built on (same weights, terminal cost the Riccati solution); the fused
and per-tick MPC flights agree; the flown commands respect the travel and the rate limit; the
default rate limit is the simulator's own servo slew; the default rocket flies its validation
episodes under the MPC without failure.
"""

from __future__ import annotations

import numpy as np
import pytest
from fixtures.rockets import CALM

from rocket_env.config import load_rocket, with_changes
from rocket_env.envs.rollout import rollout
from rocket_env.envs.task import make_task
from rocket_env.sim import simulate
from rocket_env.sim.laws import LAW_MPC
from rocket_env.sim.qp import QPSettings
from tuners.lqr import design_lqr
from tuners.mpc import design_mpc, servo_slew_rate_rad_s

MATCH_RAD = 1e-6  # the compiled solver and cvxpy agree to this on every command of the horizon
VERIFY = QPSettings(eps_abs=1e-9, eps_rel=1e-9, max_iter=20000)  # solver settings for the equivalence checks
TIGHT = QPSettings(eps_abs=1e-7, eps_rel=1e-7, max_iter=4000)  # every solve polished: exact, so both paths agree
INTEGRAL_WEIGHT = 1.0
# random design states: a spread of each state's size in flight (theta rad, Q rad/s, w m/s, mount
# angle rad, its rate rad/s, the servo-delay state, the integral rad s), times a log-uniform factor
STATE_SPREAD = {"theta_rad": 0.2, "q_rad_s": 1.0, "w_m_s": 3.0, "actuator_rad": 0.1, "actuator_rate_rad_s": 2.0,
                "servo_delay_state": 0.01}
Z_SPREAD = 0.1
PER_POINT = 40  # random states per schedule point (every other point)


@pytest.fixture(scope="module")
def design(tvc_rocket):
    return design_mpc(design_lqr(tvc_rocket, integral_weight=INTEGRAL_WEIGHT), rocket=tvc_rocket)


def _compiled(ctrl, point, x0, u_prev_rad, settings):
    """The compiled solver on schedule point ``point``'s QP: the whole command sequence (rad)."""
    lin = ctrl.linear
    return ctrl.solve(lin.times_s[point] + lin.ignition_delay_s, x0, u_prev_rad, settings)


def test_compiled_solver_matches_cvxpy_on_random_states(design):
    rng = np.random.default_rng(11)
    s = design.schedule
    spread = np.array([STATE_SPREAD[name] for name in s.state_names] + [Z_SPREAD])
    umax, du = s.max_angle_rad, design.rate_limit_rad_s * s.period_s
    ctrl = design.controller()
    worst, travel, rate, free, polished = 0.0, 0, 0, 0, []
    points = range(0, design.A.shape[0], 2)
    for point in points:
        pb = design.cvxpy_problem(point)
        for _ in range(PER_POINT):
            x0 = rng.normal(size=design.n_design) * spread * 10.0 ** rng.uniform(-1.5, 0.3)
            # the last command: anywhere in the travel, or (as in a smooth flight) near this tick's
            # unconstrained command
            u_free = -np.linalg.solve(design.H[point], design.F[point] @ x0)[0]
            u_prev = rng.uniform(-umax, umax) if rng.uniform() < 0.5 else np.clip(u_free + 0.5 * du * rng.normal(),
                                                                                   -umax, umax)
            pb.x0.value, pb.u_prev.value = x0, u_prev
            pb.problem.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
            assert pb.problem.status == "optimal"
            ref = pb.u.value
            u, _ = _compiled(ctrl, point, x0, u_prev, VERIFY)
            worst = max(worst, float(np.max(np.abs(u - ref))))
            at_travel = np.abs(ref) >= umax - 1e-7
            at_rate = np.abs(np.diff(np.concatenate([[u_prev], ref]))) >= du - 1e-7
            travel += bool(at_travel.any())
            rate += bool(at_rate.any())
            free += not (at_travel.any() or at_rate.any())
            # the flight settings: a polished answer is the exact optimum
            u_fast, ok = _compiled(ctrl, point, x0, u_prev, design.settings)
            polished.append(ok)
            if ok:
                assert np.max(np.abs(u_fast - ref)) <= MATCH_RAD
    n = PER_POINT * len(points)
    assert n >= 100
    assert worst <= MATCH_RAD
    assert travel >= 0.3 * n and rate >= 0.3 * n and free >= 0.05 * n  # both kinds tested, and none
    assert np.mean(polished) >= 0.9


def test_unconstrained_mpc_is_the_lqr(design):
    s = design.schedule
    k, k_i = design.gains()
    np.testing.assert_allclose(k, s.K, rtol=1e-9, atol=1e-12 * np.abs(s.K).max())
    np.testing.assert_allclose(k_i, s.k_i, rtol=1e-9)
    # small states: no constraint active, the first command is -K x - k_i z (the polish is exact)
    rng = np.random.default_rng(3)
    ctrl = design.controller()
    spread = np.array([STATE_SPREAD[name] for name in s.state_names] + [Z_SPREAD]) * 1e-3
    for point in range(design.A.shape[0]):
        x0 = rng.normal(size=design.n_design) * spread
        u, ok = _compiled(ctrl, point, x0, 0.0, ctrl.settings)
        lqr = -(s.K[point] @ x0[:-1]) - s.k_i[point] * x0[-1]
        assert ok and abs(u[0] - lqr) <= 1e-9 * abs(lqr)


def test_unconstrained_mpc_flies_the_lqr_flight():
    # one schedule point (between points the MPC interpolates H and F, the LQR its gains), no rate
    # limit, a flight whose LQR commands stay inside the travel: the same flight
    rocket = load_rocket("tvc", CALM)
    d = design_mpc(design_lqr(rocket, times_s=[1.0], integral_weight=INTEGRAL_WEIGHT), rate_limit_rad_s=np.inf)
    kw = dict(n=3, params={"theta0_rad": np.array([-0.01, 0.005, 0.02])}, duration_s=3.0)
    mpc = simulate(rocket, d.controller(), rng=np.random.default_rng(1), **kw)
    lqr = simulate(rocket, d.linear_equivalent(), rng=np.random.default_rng(1), **kw)
    assert np.max(np.abs(lqr.channel("actuator_cmd_rad"))) < rocket.actuator.max_angle_rad
    np.testing.assert_allclose(mpc.channel("actuator_cmd_rad"), lqr.channel("actuator_cmd_rad"), rtol=0, atol=1e-12)
    np.testing.assert_allclose(mpc.channel("theta_rad"), lqr.channel("theta_rad"), rtol=0, atol=1e-12)


def test_fused_mpc_flight_and_rollout_equal_the_per_tick_ones(design):
    ctrl = design_mpc(design.schedule, rate_limit_rad_s=design.rate_limit_rad_s, settings=TIGHT).controller()
    rocket = load_rocket(None)
    theta0 = np.linspace(-0.03, 0.04, 3)
    flights = [simulate(rocket, ctrl, n=3, rng=np.random.default_rng(7), params={"theta0_rad": theta0},
                        fused=fused) for fused in (True, False)]
    a, b = flights
    assert a.meta["fused"] and not b.meta["fused"]
    np.testing.assert_array_equal(a.n_ticks, b.n_ticks)
    np.testing.assert_array_equal(a.events, b.events)
    np.testing.assert_allclose(a.log, b.log, rtol=0.0, atol=1e-9)
    assert np.max(np.abs(a.channel("theta_rad") - b.channel("theta_rad"))) <= 1e-12
    task = make_task(rocket="tvc", task="track", setpoint="random")
    seeds = list(range(8))
    ra, rb = (rollout(task, ctrl, seeds, fused=fused) for fused in (True, False))
    stats = ctrl.solver_stats()  # the per-tick path's
    assert ra.meta["fused"] and not rb.meta["fused"]
    np.testing.assert_array_equal(ra.steps, rb.steps)
    np.testing.assert_array_equal(ra.failed, rb.failed)
    assert np.max(np.abs(ra.theta_rad - rb.theta_rad)) <= 1e-12
    np.testing.assert_allclose(ra.action, rb.action, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(ra.episode_cost, rb.episode_cost, rtol=1e-12)
    assert stats["solves"] > 0 and stats["polished_fraction"] == 1.0
    law = ctrl.compiled_law(2, np.zeros(1))
    assert law.kind == LAW_MPC and law.state.shape[0] == 2


def test_flown_mpc_commands_respect_the_travel_and_the_rate_limit(design):
    # a 10 deg step: the LQR would swing from one end of the travel to the other in a period
    task = make_task(rocket="tvc", task="track", setpoint="step:10@0.5")
    ro = rollout(task, design.controller(), list(range(4)))
    du = design.rate_limit_rad_s * task.controller_dt_s / task.rocket.actuator.max_angle_rad  # action units
    steps = np.diff(ro.action, axis=1)
    assert np.max(np.abs(ro.action)) <= 1.0
    assert np.max(np.abs(steps)) <= du * (1.0 + 1e-9)
    assert np.max(np.abs(steps)) >= 0.99 * du  # and it is the binding limit on this step
    assert np.max(np.abs(ro.action)) >= 1.0 - 1e-9  # so is the travel


def test_the_default_rate_limit_is_the_servo_full_travel_slew(tvc_rocket):
    # measured independently: the simulator's servo moving the mount from -max to +max, logged
    # every physics step; the mean slew over 10-90 % of the move
    rocket = with_changes(tvc_rocket, simulation={"controller_dt_s": tvc_rocket.simulation.physics_dt_s})
    umax = rocket.actuator.max_angle_rad
    t_flip = 0.5

    class FullTravel:
        def reset(self, n):
            pass

        def act(self, obs):
            return np.full(obs.theta_rad.shape[0], umax if obs.t_s >= t_flip else -umax)

    fl = simulate(rocket, FullTravel(), n=1, rng=np.random.default_rng(0), duration_s=1.0)
    t, act = fl.channel("t_s")[0], fl.channel("actuator_rad")[0]
    after = t >= t_flip
    t, act = t[after], act[after]
    t10, t90 = (np.interp(lvl, act, t) for lvl in (-umax + 0.2 * umax, -umax + 1.8 * umax))
    measured = 1.6 * umax / (t90 - t10)
    assert servo_slew_rate_rad_s(rocket) == pytest.approx(measured, rel=0.05)
    d = design_mpc(design_lqr(rocket, n_points=2), rocket=rocket)
    assert d.rate_limit_rad_s == servo_slew_rate_rad_s(rocket)


def test_bad_designs_are_refused(tvc_rocket):
    s = design_lqr(tvc_rocket, n_points=2)
    with pytest.raises(ValueError, match="rate_limit_rad_s = None needs rocket="):
        design_mpc(s)
    with pytest.raises(ValueError, match="horizon = 0"):
        design_mpc(s, horizon=0, rocket=tvc_rocket)
    with pytest.raises(ValueError, match=r"rate_limit_rad_s = -1\.0"):
        design_mpc(s, rate_limit_rad_s=-1.0)
    with pytest.raises(ValueError, match="alpha = 2.5"):
        design_mpc(s, rocket=tvc_rocket, settings=QPSettings(alpha=2.5)).controller()


@pytest.mark.slow
def test_the_default_rocket_flies_its_validation_episodes_under_the_mpc():
    from rocket_env.envs.scenarios import load_scenarios, scenario_path

    rocket = load_rocket(None)
    scen = load_scenarios(scenario_path(None, rocket), rocket=None)
    tasks, seeds, _ = scen.rows("validation")
    ctrl = design_mpc(design_lqr(rocket, integral_weight=INTEGRAL_WEIGHT), rocket=rocket).controller()
    ro = rollout(tasks[0], ctrl, seeds, tasks=tasks, logs=False)
    assert not np.any(ro.failed)
    assert ctrl.solver_stats()["solves"] > 0
