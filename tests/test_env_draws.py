"""Episode draws: drawing many rows at once gives each row the numbers of a reset of that row alone,
the very numbers of one Generator call per value."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rocket_env.envs.core import RocketBatch
from rocket_env.envs.task import RANDOMIZABLE, SP_CODE, EpisodeSampler, draw_episode, gust_samples, make_task
from rocket_env.physics.params import (
    P_CG0,
    P_CG1,
    P_GUST_PERIOD,
    P_I0,
    P_I1,
    P_M0,
    P_M1,
    P_MISALIGN,
    P_Q0,
    P_RHO_SCALE,
    P_SCOMP,
    P_THETA0,
    P_THRUST_SCALE,
    P_WIND,
)

EVERY_KNOB = {"mass_scale": (0.9, 1.1), "inertia_scale": (0.9, 1.1), "cg_offset_m": (-0.01, 0.01),
              "thrust_scale": (0.8, 0.8), "misalignment_rad": (-0.02, 0.02), "servo_compensation_scale": (0.8, 1.2),
              "air_density_scale": (0.9, 1.1), "theta0_rad": (-0.03, 0.03), "q0_rad_s": (-0.05, 0.05)}
TASKS = {
    "hold": dict(rocket="tvc", wind_speed_m_s=(0.0, 4.0), randomize={"theta0_rad": (-0.03, 0.03)}),
    "everything": dict(rocket="tvc", task="track", setpoint="random", setpoint_kinds=("zero", "step", "ramp"),
                       max_time_s=0.5, wind_speed_m_s=(1.0, 3.0), gust_sd_m_s=(0.0, 1.5), randomize=EVERY_KNOB,
                       gyro_noise_sd_rad_s=0.01, accel_noise_sd_g=0.02, gyro_bias_sd_rad_s=0.005),
    "fixed": dict(rocket="active_fins", task="track", setpoint="step:5@0.2", max_time_s=0.3, wind_speed_m_s=2.0,
                  gust_sd_m_s=0.5),
}
_COLUMNS = {"mass_scale": ("*", (P_M0, P_M1)), "inertia_scale": ("*", (P_I0, P_I1)),
            "cg_offset_m": ("+", (P_CG0, P_CG1)), "thrust_scale": ("*", (P_THRUST_SCALE,)),
            "misalignment_rad": ("=", (P_MISALIGN,)),
            "servo_compensation_scale": ("*", (P_SCOMP,)), "air_density_scale": ("*", (P_RHO_SCALE,)),
            "theta0_rad": ("=", (P_THETA0,)), "q0_rad_s": ("=", (P_Q0,))}


def _one_call_per_value(rng, task):
    """The draws as one Generator call per value: the reference the block draws must equal."""
    p = task.model.params.copy()
    for key in RANDOMIZABLE:
        if key in task.randomize:
            v = float(rng.uniform(*task.randomize[key]))
            op, cols = _COLUMNS[key]
            for c in cols:
                p[c] = p[c] * v if op == "*" else p[c] + v if op == "+" else v
    lo, hi = task.wind_speed_m_s
    p[P_WIND] = float(rng.uniform(lo, hi)) if hi > lo else lo
    lo, hi = task.gust_sd_m_s
    gust_sd = float(rng.uniform(lo, hi)) if hi > lo else lo
    if task.setpoint is not None:
        sp = (SP_CODE[task.setpoint.kind], task.setpoint.value, task.setpoint.t_s)
    else:
        kind = task.setpoint_kinds[int(rng.integers(len(task.setpoint_kinds)))]
        magnitude = float(rng.uniform(*(task.setpoint_step_rad if kind == "step" else task.setpoint_ramp_rad_s)))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        t0 = float(rng.uniform(*task.setpoint_time_s))
        sp = (SP_CODE[kind], 0.0 if kind == "zero" else sign * magnitude, t0)
    k = gust_samples(task)
    gusts = rng.standard_normal(k) * gust_sd if gust_sd > 0.0 else np.zeros(k)
    bias = float(rng.normal(0.0, task.gyro_bias_sd_rad_s)) if task.gyro_bias_sd_rad_s > 0.0 else 0.0
    noise = rng.standard_normal((task.episode_ticks + 1, 4)) if np.any(task.noise_sd > 0.0) else None
    p[P_GUST_PERIOD] = task.gust_period_s
    return p, gusts, sp, bias, noise


@pytest.mark.parametrize("name", list(TASKS))
def test_block_draws_equal_one_call_per_value_row_by_row(name):
    task = make_task(**TASKS[name])
    n = 40
    block = EpisodeSampler(task).draw([np.random.default_rng(100 + i) for i in range(n)])
    for i in range(n):
        p, gusts, sp, bias, noise = _one_call_per_value(np.random.default_rng(100 + i), task)
        np.testing.assert_array_equal(block.params[i], p)
        np.testing.assert_array_equal(block.gusts[i], gusts)
        assert tuple(block.setpoints[i].tolist()) == sp
        assert block.gyro_bias_rad_s[i] == bias
        if noise is None:
            assert block.noise is None
        else:
            np.testing.assert_array_equal(block.noise[i], noise)
        one = draw_episode(np.random.default_rng(100 + i), task)
        np.testing.assert_array_equal(one.params, p)
        assert one.setpoint == sp and one.gyro_bias_rad_s == bias


def test_batch_reset_of_many_rows_equals_resets_one_row_at_a_time():
    task = make_task(**TASKS["everything"])
    other = make_task(**dict(TASKS["everything"], max_time_s=0.8, setpoint="ramp:3@0.1"))
    n = 7
    tasks = [task, other, task, other, other, task, task]
    together, alone = RocketBatch(task, n), RocketBatch(task, n)
    together.reset_rows(np.arange(n), [np.random.default_rng(i) for i in range(n)], tasks)
    for i in range(n):
        alone.reset_rows([i], [np.random.default_rng(i)], [tasks[i]])
    for name in ("params", "states", "events", "ep", "est", "hist", "obs", "obs64", "out"):
        np.testing.assert_array_equal(getattr(together, name), getattr(alone, name), err_msg=name)
    for i in range(n):  # the gusts and noise each row's episode reads
        k, t = gust_samples(tasks[i]), tasks[i].episode_ticks + 1
        np.testing.assert_array_equal(together.gusts[i, :k], alone.gusts[i, :k])
        np.testing.assert_array_equal(together.noise[i, :t], alone.noise[i, :t])
    assert not math.isnan(float(together.obs.sum()))
