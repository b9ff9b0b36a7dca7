"""Env soak: every face (scalar, vector, SB3, the compiled closed loop) under randomisation at its
allowed limits, extreme kwargs and random / bang-bang / out-of-range actions never emits a
non-finite observation, reward or info value, and every observation lies inside the observation
space. A row whose state leaves the physical range ends as a failure with the bounded penalty.

The default run soaks about 10^5 env steps; ``-m slow`` adds 10^7.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import rocket_env  # noqa: F401  (registers the ids)
from rocket_env.envs import ENV_IDS, RocketSB3VecEnv
from rocket_env.envs.core import observation_bounds
from rocket_env.envs.registration import ENV_KWARGS
from rocket_env.envs.rollout import rollout
from rocket_env.envs.task import RANDOMIZABLE, make_task, randomize_limits
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.physics.params import P_CG0, P_CG1, P_I0, P_I1
from rocket_env.sim.state import E_NONFINITE

CASE_NAMES = ("full", "high", "low", "wild", "coarse")


def case_kwargs(env_id: str, case: str) -> dict:
    """The env kwargs of a soak case for ``env_id``: randomisation over the widest ranges make_task
    accepts for its rocket (``randomize_limits``), every knob at its upper or lower limit, or that
    plus everything else at its accepted extreme (winds, gusts, noise, latency, an estimator), or a
    coarse clock (RK4 far past its stable step)."""
    rocket = make_task(**ENV_KWARGS[env_id.split("/")[1]]).rocket
    limits = randomize_limits(rocket)
    assert set(limits) == set(RANDOMIZABLE)
    full = dict(randomize=limits)
    return {
        "full": full,
        "high": dict(randomize={k: (hi, hi) for k, (_, hi) in limits.items()}),
        "low": dict(randomize={k: (lo, lo) for k, (lo, _) in limits.items()}),
        "wild": dict(full, wind_speed_m_s=(-30.0, 30.0), gust_sd_m_s=(0.0, 20.0), attitude_noise_sd_rad=1e3,
                     gyro_noise_sd_rad_s=1e3, gyro_bias_sd_rad_s=1e3, accel_noise_sd_g=1e3, sensor_latency_steps=5,
                     attitude_estimator="complementary"),
        "coarse": dict(full, physics_dt_s=0.01, controller_dt_s=0.05),  # the coarsest clock make_task accepts
    }[case]


def _actions(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """(n,) actions of pattern k % 4: uniform in [-1, 1], bang-bang +-1, far outside (clipped), alternating."""
    kind = k % 4
    if kind == 0:
        return rng.uniform(-1.0, 1.0, n)
    if kind == 1:
        return rng.choice([-1.0, 1.0], n)
    if kind == 2:
        return rng.choice([-1e6, 1e6], n)
    return np.full(n, 1.0 if (k // 4) % 2 else -1.0)


def _finite_in_box(obs: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(rows,) True where an observation row is finite and inside [lo, hi]."""
    obs = np.atleast_2d(obs)
    return np.all(np.isfinite(obs) & (obs >= lo) & (obs <= hi), axis=1)


def _finite_info(info: dict) -> bool:
    for key, v in info.items():
        if key.startswith("_") or key in ("final_obs", "final_info"):
            continue
        arr = np.asarray(v)
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            return False
    return True


def soak_scalar(env_id: str, kwargs: dict, steps: int, seed: int = 0) -> tuple[int, int]:
    """(steps, bad steps) of the scalar env; a bad step has a non-finite or out-of-box output."""
    env = gym.make(env_id, disable_env_checker=True, **kwargs)
    space = env.observation_space
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    bad = 0 if space.contains(obs) and np.all(np.isfinite(obs)) and _finite_info(info) else 1
    for k in range(steps):
        obs, r, te, tr, info = env.step(_actions(rng, 1, k // 50).astype(np.float32))
        if not (space.contains(obs) and np.all(np.isfinite(obs)) and math.isfinite(r) and _finite_info(info)):
            bad += 1
        if te or tr:
            obs, info = env.reset()
    env.close()
    return steps, bad


def soak_vector(env_id: str, kwargs: dict, n: int, steps: int, seed: int = 0) -> tuple[int, int]:
    """(env steps, bad env steps) of the vector env with ``n`` rows, ``steps`` vector steps."""
    env = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    space = env.single_observation_space
    lo, hi = space.low, space.high
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    bad = int(np.sum(~_finite_in_box(obs, lo, hi)))
    for k in range(steps):
        obs, r, te, tr, info = env.step(_actions(rng, n, k // 20).reshape(n, 1).astype(np.float32))
        ok = _finite_in_box(obs, lo, hi) & np.isfinite(r)
        if not _finite_info(info):
            ok[:] = False
        bad += int(np.sum(~ok))
    env.close()
    return n * steps, bad


def soak_sb3(env_id: str, kwargs: dict, n: int, steps: int, seed: int = 0) -> tuple[int, int]:
    """(env steps, bad env steps) of the SB3 adapter, every info key filled."""
    env = RocketSB3VecEnv(num_envs=n, info_keys="all", **{**ENV_KWARGS[env_id.split("/")[1]], **kwargs})
    lo, hi = env.observation_space.low, env.observation_space.high
    rng = np.random.default_rng(seed)
    env.seed(seed)
    obs = env.reset()
    bad = int(np.sum(~_finite_in_box(obs, lo, hi)))
    for k in range(steps):
        obs, r, dones, infos = env.step(_actions(rng, n, k // 20).reshape(n, 1).astype(np.float32))
        ok = _finite_in_box(obs, lo, hi) & np.isfinite(r)
        for i, info in enumerate(infos):
            term = info.get("terminal_observation")
            if term is not None and not _finite_in_box(term, lo, hi)[0]:
                ok[i] = False
            if not _finite_info({key: v for key, v in info.items() if key != "terminal_observation"}):
                ok[i] = False
        bad += int(np.sum(~ok))
    env.close()
    return n * steps, bad


# --- the default run: about 10^5 env steps --------------------------------------------------------------
@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("case", ["full", "wild", "coarse"])
def test_scalar_env_soak_is_finite_and_inside_the_box(env_id, case):
    steps, bad = soak_scalar(env_id, case_kwargs(env_id, case), 1500,
                             seed=10 * ENV_IDS.index(env_id) + CASE_NAMES.index(case))
    assert bad == 0, f"{bad} of {steps} steps non-finite or outside the box"


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("case", CASE_NAMES)
def test_vector_env_soak_is_finite_and_inside_the_box(env_id, case):
    steps, bad = soak_vector(env_id, case_kwargs(env_id, case), 64, 60, seed=7)
    assert bad == 0, f"{bad} of {steps} env steps non-finite or outside the box"


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_adapter_soak_is_finite_and_inside_the_box(env_id):
    steps, bad = soak_sb3(env_id, case_kwargs(env_id, "full"), 64, 100, seed=3)
    assert bad == 0, f"{bad} of {steps} env steps non-finite or outside the box"


def test_sb3_residual_soak_is_finite_and_inside_the_box():
    """Residual control over the compiled seed PID (the same step, its guard included)."""
    kwargs = {**ENV_KWARGS["FinsTrack-v0"], **case_kwargs("RocketEnv/FinsTrack-v0", "full")}
    task = make_task(**kwargs)
    env = RocketSB3VecEnv(num_envs=64, base_controller=SeedPID.for_rocket(task.rocket), residual_scale=1.0, **kwargs)
    lo, hi = env.observation_space.low, env.observation_space.high
    rng = np.random.default_rng(5)
    env.seed(5)
    obs = env.reset()
    bad = int(np.sum(~_finite_in_box(obs, lo, hi)))
    for k in range(100):
        obs, r, _, _ = env.step(_actions(rng, 64, k // 20).reshape(64, 1).astype(np.float32))
        bad += int(np.sum(~(_finite_in_box(obs, lo, hi) & np.isfinite(r))))
    assert bad == 0


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_compiled_closed_loop_soak_is_finite(env_id):
    """RocketBatch.fly (the fused rollouts) shares the step and its guard."""
    task = make_task(**{**ENV_KWARGS[env_id.split("/")[1]], **case_kwargs(env_id, "full")})
    ro = rollout(task, SeedPID.for_rocket(task.rocket), seeds=range(64))
    assert np.all(np.isfinite(ro.episode_cost)) and np.all(np.isfinite(ro.cost_components))
    for log in (ro.theta_rad, ro.q_rad_s, ro.setpoint_rad, ro.actuator_rad, ro.action):
        assert np.all(np.isfinite(log))


def test_a_cg_far_outside_the_body_ends_as_a_bounded_failure():
    """make_task refuses a CG outside the body; the env guards itself anyway: the active-fin rocket
    with its CG put 10 m aft in its drawn parameters (past every input check) and a tenth of its
    inertia diverges numerically within a period, and the row ends there as a failure (the
    nonfinite event) scored by the bounded failure penalty alone, every output finite."""
    with pytest.raises(ValueError, match=r"randomize\['cg_offset_m'\] = \(10.0, 10.0\); allowed: offsets keeping"):
        make_task(**{**ENV_KWARGS["FinsTrack-v0"], "randomize": {"cg_offset_m": (10.0, 10.0)}})
    env = gym.make("RocketEnv/FinsTrack-v0", disable_env_checker=True)
    batch = env.unwrapped.batch
    w_fail = env.unwrapped.task.cost_weights.failure
    for seed in range(4):
        env.reset(seed=seed)
        batch.params[0, P_CG0] += 10.0
        batch.params[0, P_CG1] += 10.0
        batch.params[0, P_I0] *= 0.1
        batch.params[0, P_I1] *= 0.1
        done = False
        while not done:
            obs, r, te, tr, info = env.step(np.array([1.0], dtype=np.float32))
            assert env.observation_space.contains(obs) and np.all(np.isfinite(obs)) and math.isfinite(r)
            done = te or tr
        assert te and info["failure"] and batch.events[0, E_NONFINITE] >= 0.0
        assert w_fail <= -r <= 2.0 * w_fail and -r == info["cost_failure"]  # the penalty alone
        assert all(math.isfinite(v) for v in info.values() if isinstance(v, float))
        assert math.isfinite(info["episode_cost"]) and info["episode_cost"] < 2.0 * w_fail + 100.0


def test_an_ignition_delay_beyond_float32_gives_a_finite_box():
    """The reader bounds the ignition delay; the observation box stays finite even for one past float32."""
    with pytest.raises(ValueError, match="ignition_delay_s"):
        make_task(**ENV_KWARGS["TVCHold-v0"], overrides=["motor.ignition_delay_s=1e39"])
    task = SimpleNamespace(rocket=SimpleNamespace(motor=SimpleNamespace(ignition_delay_s=1e39)), episode_time_s=4.0)
    lo, hi = observation_bounds(task)
    assert np.all(np.isfinite(lo.astype(np.float32))) and np.all(np.isfinite(hi.astype(np.float32)))
    assert np.all(lo <= hi)


# --- 10^7 env steps --------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_env_long_soak(env_id):
    """About 3.3 x 10^6 env steps per id (10^7 over the three), every case."""
    total = bad = 0
    for k, case in enumerate(CASE_NAMES):
        s, b = soak_vector(env_id, case_kwargs(env_id, case), 1024, 652, seed=100 + k)
        total, bad = total + s, bad + b
    assert total >= 3_330_000
    assert bad == 0, f"{bad} of {total} env steps non-finite or outside the box"
