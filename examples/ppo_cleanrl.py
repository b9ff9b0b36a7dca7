"""Single-file PPO in plain PyTorch on ``gymnasium.make_vec`` (CleanRL's ppo_continuous_action, for
the Gymnasium 1.x vector API).

``gymnasium.make_vec("RocketEnv/TVCHold-v0", num_envs=N)`` is the package's native vector env: N
rockets in one batched simulation. Gymnasium 1.x vector envs reset an ended sub-env on the *next*
``step()`` by default (``env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP``): the step that
follows an episode's end ignores its action and returns the new episode's first observation with
reward 0. Code written for the old same-step semantics (CleanRL's as published) learns from those
non-transitions; here they are masked out of the advantages and the loss, and since the observation
after an ended step is then the episode's true last observation, a time-limit truncation
bootstraps from it. (Gymnasium's vector observation wrappers, ``NormalizeObservation`` here, accept
only the NextStep and Disabled modes.)

    python examples/ppo_cleanrl.py [--total-timesteps 300000] [--num-envs 32] [--num-steps 128] [--seed 0]

On the defaults the mean episode return rises from about -300 (the untrained policy tumbles the
rocket) to about -70 in 300k steps, about 40 s on two cores; ``rocket-env train`` is the full set-up.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import nn
from torch.distributions.normal import Normal

import rocket_env  # noqa: F401  (registers the RocketEnv/... ids)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env-id", default="RocketEnv/TVCHold-v0")
    ap.add_argument("--total-timesteps", type=int, default=300_000, help="env steps (the small-budget flag)")
    ap.add_argument("--num-envs", type=int, default=32)
    ap.add_argument("--num-steps", type=int, default=128, help="steps per env per rollout")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--learning-rate", type=float, default=3e-4)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--gae-lambda", type=float, default=0.95)
    ap.add_argument("--num-minibatches", type=int, default=8)
    ap.add_argument("--update-epochs", type=int, default=10)
    ap.add_argument("--clip-coef", type=float, default=0.1)
    ap.add_argument("--ent-coef", type=float, default=0.0)
    ap.add_argument("--vf-coef", type=float, default=0.5)
    ap.add_argument("--max-grad-norm", type=float, default=0.5)
    return ap.parse_args(argv)


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int):
        super().__init__()
        self.critic = nn.Sequential(layer_init(nn.Linear(obs_dim, 64)), nn.Tanh(), layer_init(nn.Linear(64, 64)),
                                    nn.Tanh(), layer_init(nn.Linear(64, 1), std=1.0))
        self.actor_mean = nn.Sequential(layer_init(nn.Linear(obs_dim, 64)), nn.Tanh(), layer_init(nn.Linear(64, 64)),
                                        nn.Tanh(), layer_init(nn.Linear(64, act_dim), std=0.01))
        self.actor_logstd = nn.Parameter(torch.full((1, act_dim), -1.0))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x).squeeze(-1)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        mean = self.actor_mean(x)
        dist = Normal(mean, self.actor_logstd.expand_as(mean).exp())
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), self.get_value(x)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)  # small networks: threads cost more than they save
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs)
    if envs.metadata.get("autoreset_mode") != AutoresetMode.NEXT_STEP:
        raise SystemExit(f"autoreset_mode = {envs.metadata.get('autoreset_mode')}; this script is written for NextStep")
    # as CleanRL: episode statistics of the raw rewards, then normalised observations and rewards
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    envs = gym.wrappers.vector.NormalizeReward(envs, gamma=args.gamma)
    envs = gym.wrappers.vector.ClipReward(envs, -10.0, 10.0)
    n, t_len = args.num_envs, args.num_steps
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    assert isinstance(obs_space, gym.spaces.Box) and isinstance(act_space, gym.spaces.Box)
    obs_dim, act_dim = obs_space.shape[0], act_space.shape[0]
    batch_size = n * t_len
    minibatch_size = max(1, batch_size // args.num_minibatches)
    iterations = max(1, args.total_timesteps // batch_size)

    agent = Agent(obs_dim, act_dim)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    obs = torch.zeros((t_len, n, obs_dim))
    actions = torch.zeros((t_len, n, act_dim))
    logprobs = torch.zeros((t_len, n))
    rewards = torch.zeros((t_len, n))
    values = torch.zeros((t_len, n))
    next_values = torch.zeros((t_len, n))  # value of the observation that follows, within the episode
    terminated = torch.zeros((t_len, n))  # the episode ended for good: no bootstrap
    ended = torch.zeros((t_len, n))  # terminated or truncated: the advantage does not run on
    valid = torch.ones((t_len, n))  # 0 for NextStep's reset steps (no transition of any episode)

    next_obs_np, _ = envs.reset(seed=args.seed)
    next_obs = torch.as_tensor(next_obs_np, dtype=torch.float32)
    reset_next = np.zeros(n, dtype=bool)  # NextStep: these sub-envs reset on the coming step
    finished_returns: list[float] = []
    start = time.perf_counter()
    for iteration in range(1, iterations + 1):
        frac = 1.0 - (iteration - 1.0) / iterations
        optimizer.param_groups[0]["lr"] = frac * args.learning_rate
        for step in range(t_len):
            obs[step] = next_obs
            valid[step] = torch.as_tensor(~reset_next, dtype=torch.float32)
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
            values[step], actions[step], logprobs[step] = value, action, logprob
            # the env clips actions to its Box(-1, 1); the stored action is the sampled one
            next_obs_np, reward, term, trunc, info = envs.step(action.numpy())
            done = term | trunc
            rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
            terminated[step] = torch.as_tensor(term, dtype=torch.float32)
            ended[step] = torch.as_tensor(done, dtype=torch.float32)
            next_obs = torch.as_tensor(next_obs_np, dtype=torch.float32)
            with torch.no_grad():  # NextStep: after an ended step, next_obs is that episode's last observation
                next_values[step] = agent.get_value(next_obs)
            if "episode" in info:  # RecordEpisodeStatistics: the raw return of each episode that ended
                finished_returns.extend(float(r) for r in info["episode"]["r"][info["_episode"]])
            reset_next = done

        with torch.no_grad():  # GAE, the chain cut at every episode end and at reset steps
            advantages = torch.zeros_like(rewards)
            last = torch.zeros(n)
            for t in reversed(range(t_len)):
                delta = rewards[t] + args.gamma * next_values[t] * (1.0 - terminated[t]) - values[t]
                last = (delta + args.gamma * args.gae_lambda * (1.0 - ended[t]) * last) * valid[t]
                advantages[t] = last
            returns = advantages + values

        b_obs, b_actions = obs.reshape(-1, obs_dim), actions.reshape(-1, act_dim)
        b_logprobs, b_adv, b_returns = logprobs.reshape(-1), advantages.reshape(-1), returns.reshape(-1)
        keep = np.flatnonzero(valid.reshape(-1).numpy() > 0)  # only real transitions enter the loss
        for _ in range(args.update_epochs):
            order = rng.permutation(keep)
            for lo in range(0, order.size, minibatch_size):
                mb = torch.as_tensor(order[lo: lo + minibatch_size])
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb], b_actions[mb])
                ratio = (newlogprob - b_logprobs[mb]).exp()
                mb_adv = b_adv[mb]
                mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std(unbiased=False) + 1e-8)
                pg_loss = torch.max(-mb_adv * ratio,
                                    -mb_adv * torch.clamp(ratio, 1 - args.clip_coef, 1 + args.clip_coef)).mean()
                v_loss = 0.5 * ((newvalue - b_returns[mb]) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

        recent = finished_returns[-100:]
        mean_return = f"{np.mean(recent):.3f}" if recent else "-"
        print(f"iteration {iteration}/{iterations}: {iteration * batch_size} steps, "
              f"{len(finished_returns)} episodes, mean return (last 100) {mean_return}, "
              f"{iteration * batch_size / (time.perf_counter() - start):.0f} steps/s", flush=True)
    envs.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
