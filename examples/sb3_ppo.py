"""Train stable-baselines3 PPO on the TVC hold task, then score it on held-out seeds.

The SB3 adapter (``rocket_env.envs.make_sb3_vec_env``: N rockets in one batched simulation, an SB3
``VecEnv`` without sub-processes) under SB3's ``VecNormalize``. SB3's own
``make_vec_env("RocketEnv/TVCHold-v0", n_envs=N)`` works too (N scalar envs in a ``DummyVecEnv``),
only slower. ``--total-timesteps`` is the small-budget flag; about 1M steps make a policy worth
flying (``rocket-env train`` is the full training set-up: evaluations, checkpoints, policies).

    python examples/sb3_ppo.py [--total-timesteps 200000] [--num-envs 32] [--seed 0] [--eval-episodes 32]
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

import rocket_env  # noqa: F401  (registers the RocketEnv/... ids)
from rocket_env.envs import make_sb3_vec_env

ENV_ID = "RocketEnv/TVCHold-v0"


def mean_episode_cost(model: PPO, train_env: VecNormalize, episodes: int, seed: int) -> tuple[float, float]:
    """Mean episode cost (the env's reward is minus the cost) and failure rate of the deterministic
    policy, over ``episodes`` fresh episodes seeded ``seed, seed + 1, ...``, one per sub-env."""
    env = VecNormalize(make_sb3_vec_env(ENV_ID, n_envs=episodes, seed=seed), training=False, norm_reward=False)
    env.obs_rms = train_env.obs_rms  # the observation statistics the policy was trained with
    obs: Any = env.reset()
    cost = np.zeros(episodes)
    failed = np.zeros(episodes, dtype=bool)
    running = np.ones(episodes, dtype=bool)
    while running.any():
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, done, infos = env.step(action)
        cost[running] -= reward[running]
        for i in np.flatnonzero(done & running):
            failed[i] = bool(infos[i].get("failure", False))
        running &= ~done  # each sub-env's first episode only (the adapter resets ended rows itself)
    return float(cost.mean()), float(failed.mean())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--total-timesteps", type=int, default=200_000, help="env steps (the small-budget flag)")
    ap.add_argument("--num-envs", type=int, default=32, help="rockets flown at once (default 32)")
    ap.add_argument("--n-steps", type=int, default=128, help="steps per env per PPO rollout (default 128)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-episodes", type=int, default=32, help="held-out episodes to score (default 32)")
    args = ap.parse_args(argv)

    env = VecNormalize(make_sb3_vec_env(ENV_ID, n_envs=args.num_envs, seed=args.seed), gamma=0.99)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=min(256, args.n_steps * args.num_envs),
                seed=args.seed, verbose=0)
    model.learn(total_timesteps=args.total_timesteps)
    cost, failure_rate = mean_episode_cost(model, env, args.eval_episodes, seed=10_000 + args.seed)
    print(f"PPO, {model.num_timesteps} steps on {args.num_envs} envs: mean episode cost {cost:.3f} "
          f"over {args.eval_episodes} held-out episodes, {100 * failure_rate:.0f} % failed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
