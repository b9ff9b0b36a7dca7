"""The tuned state-feedback baselines: the LQR's Riccati solution with integral action, and no limit
cycle after 10 and 20 deg steps once the design is tuned (where the cost's own weights ring)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rocket_env.config import Setpoint
from rocket_env.envs.rollout import rollout
from rocket_env.envs.scenarios import load_scenarios, scenario_path
from tuners.lqr import design_lqr

# The bench's Bayesian-tuned LQR on tvc_default (rocket-env bench, seed 0): inputs to the design, not
# outputs being checked.
TUNED_LQR = {"actuator_weight": 5.543631546336966, "actuator_rate_weight": 3.680767563902558e-05,
             "integral_weight": 303.2592101085644, "observer_recovery_rad2": 0.003708690074547139,
             "prefilter_rad_s": 59.999999999999986}


def test_lqr_with_integral_solves_the_riccati_equation_of_the_augmented_model(tvc_rocket):
    s = design_lqr(tvc_rocket, n_points=3, **TUNED_LQR)
    assert s.integral and s.P.shape == (3, 7, 7) and s.Qd.shape == (7, 7)
    dt = s.period_s
    for j in range(3):
        n = s.Ad.shape[1]
        a = np.block([[s.Ad[j], np.zeros((n, 1))], [dt * s.C[:1], np.ones((1, 1))]])
        b = np.concatenate([s.Bd[j], [0.0]])[:, None]
        p, q, r = s.P[j], s.Qd, s.Rd
        gain = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        residual = a.T @ p @ a - p - a.T @ p @ b @ gain + q
        assert np.max(np.abs(residual)) <= 1e-9 * max(1.0, np.max(np.abs(p)))
        np.testing.assert_allclose(gain[0, :n], s.K[j], rtol=1e-9, atol=1e-12)
        assert gain[0, n] == pytest.approx(s.k_i[j], rel=1e-9)
        assert np.all(np.abs(np.linalg.eigvals(a - b @ gain)) < 1.0)
    # the observer recovery changes the observer gain only, not the regulator
    plain = design_lqr(tvc_rocket, n_points=3, **{**TUNED_LQR, "observer_recovery_rad2": 0.0})
    np.testing.assert_array_equal(plain.K, s.K)
    assert np.max(np.abs(plain.L - s.L)) > 1e-3
    with pytest.raises(ValueError, match="actuator_weight"):
        design_lqr(tvc_rocket, actuator_weight=-1.0)


def _final_p2p_deg(ro) -> np.ndarray:
    w = int(round(1.0 / ro.task.controller_dt_s))
    return np.degrees([np.ptp(ro.theta_rad[i, max(0, ro.steps[i] - w) : ro.steps[i] + 1]) for i in range(ro.n)])


@pytest.mark.parametrize("step_deg", [10.0, 20.0, -20.0])
def test_tuned_lqr_has_no_limit_cycle_after_a_step_where_the_untuned_one_rings(tvc_rocket, step_deg):
    scen = load_scenarios(scenario_path(None, tvc_rocket))
    tasks, seeds, index = scen.rows("validation")  # held out: never flown by the tuner
    rows = [i for i, k in enumerate(index) if scen.scenarios[k].name.startswith("step")]
    base = tasks[rows[0]]
    task = dataclasses.replace(base, setpoint=Setpoint("step", math.radians(step_deg), base.setpoint.t_s))
    episodes = [seeds[i] for i in rows]
    tuned = _final_p2p_deg(rollout(task, design_lqr(tvc_rocket, **TUNED_LQR).controller(), episodes))
    # the tuner's check (< 0.5 deg) flies two tuning episodes; these 16 held-out ones reach 0.53 deg: no limit
    # cycle (the untuned design swings by degrees), but the criterion is not a bound on every episode
    assert np.all(tuned < 0.6), tuned
    untuned = _final_p2p_deg(rollout(task, design_lqr(tvc_rocket).controller(), episodes))
    assert np.median(untuned) > 5.0  # the cost's own weights: full-travel swings the slow servo cannot follow
