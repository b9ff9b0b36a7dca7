"""Batched rollouts of controllers through the env core (the harness of tuners and benchmarks)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rocket_env.envs import RocketEnv
from rocket_env.envs.registration import ENV_KWARGS
from rocket_env.envs.rollout import rollout, step_response_metrics
from rocket_env.envs.task import make_task
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.sim import SensedState

TRACK = dict(ENV_KWARGS["TVCTrack-v0"], gyro_noise_sd_rad_s=0.01, max_time_s=1.5)


@pytest.fixture(scope="module")
def noisy_track_task():
    """The TVC tracking task with a noisy gyro, cut at 1.5 s."""
    return make_task(**TRACK)


def test_rollout_rows_equal_scalar_envs_with_the_same_seed(noisy_track_task):
    task = noisy_track_task
    seeds = [3, 17, 99]
    ro = rollout(task, SeedPID.for_rocket(task.rocket), seeds)
    for row, seed in enumerate(seeds):
        env = RocketEnv(**TRACK)
        pid = SeedPID.for_rocket(task.rocket)
        pid.reset(1)
        env.reset(seed=seed)
        b = env.batch
        thetas, k = [b.out[0, 7]], 0
        while True:
            t = k * task.controller_dt_s
            o = b.obs64[0]
            obs = SensedState(t_s=t, theta_rad=np.array([o[2] - o[0]]), q_rad_s=np.array([o[1]]), actuator_rad=None,
                              active=None, setpoint_rad=np.array([o[2]]))
            a = pid.act(obs) / task.rocket.actuator.max_angle_rad
            _, _, te, tr, info = env.step(a)
            thetas.append(info["theta_rad"])
            k += 1
            if te or tr:
                break
        assert ro.steps[row] == len(thetas) - 1
        np.testing.assert_array_equal(ro.theta_rad[row, : len(thetas)], thetas)
        assert ro.episode_cost[row] == info["episode_cost"]
        assert ro.cost_components[row].sum() == pytest.approx(info["episode_cost"], rel=1e-12)


def test_per_row_gains_equal_separate_rollouts(noisy_track_task):
    task = noisy_track_task
    seeds = [1, 2]
    both = rollout(task, SeedPID.for_rocket(task.rocket, kp=np.array([0.4, 0.9]), kd=np.array([0.1, 0.25])), seeds)
    for k, (kp, kd) in enumerate([(0.4, 0.1), (0.9, 0.25)]):
        one = rollout(task, SeedPID.for_rocket(task.rocket, kp=kp, kd=kd), [seeds[k]])
        np.testing.assert_array_equal(both.theta_rad[k, : one.theta_rad.shape[1]], one.theta_rad[0])
        assert both.episode_cost[k] == one.episode_cost[0]


def test_rows_may_fly_different_tasks_of_one_rocket(hold_task, fins_track_task):
    base = hold_task
    step = make_task(**dict(ENV_KWARGS["TVCTrack-v0"], setpoint="step:10@0.5", max_time_s=1.0))
    ro = rollout(base, SeedPID.for_rocket(base.rocket), [0, 0], tasks=[base, step])
    assert ro.steps[0] == base.episode_ticks and ro.steps[1] == 100
    np.testing.assert_allclose(ro.setpoint_program[1], [1.0, math.radians(10), 0.5])
    assert ro.setpoint_rad[1, 60] == pytest.approx(math.radians(10)) and ro.setpoint_rad[0, 60] == 0.0
    m = ro.metrics(1)
    assert 0.0 <= m["overshoot_pct"] < 100.0 and 0.0 < m["rise_time_s"] < 0.5
    with pytest.raises(ValueError, match="differs"):
        rollout(base, SeedPID.for_rocket(base.rocket), [0], tasks=[fins_track_task])


def test_step_response_metrics_of_a_first_order_lag():
    tau, dt = 0.2, 0.001
    t = np.arange(0.0, 3.0, dt)
    y = np.where(t >= 0.5, 1.0 - np.exp(-(t - 0.5) / tau), 0.0) * 0.3
    m = step_response_metrics(t, y, 0.3, 0.5)
    assert m["overshoot_pct"] == 0.0
    assert m["rise_time_s"] == pytest.approx(tau * math.log(9.0), abs=2 * dt)
    assert m["settling_time_s"] == pytest.approx(tau * math.log(20.0), abs=2 * dt)
    y2 = y * 1.2  # never settles on 0.3: overshoot 20 %, settling NaN
    m2 = step_response_metrics(t, y2, 0.3, 0.5)
    assert m2["overshoot_pct"] == pytest.approx(20.0, abs=1e-3) and math.isnan(m2["settling_time_s"])


def test_non_finite_controller_output_is_an_error(noisy_track_task):
    task = noisy_track_task

    class Bad:
        def reset(self, n):
            pass

        def act(self, obs):
            return np.full(obs.theta_rad.shape, np.nan)

    with pytest.raises(ValueError, match="non-finite commands"):
        rollout(task, Bad(), [0])
