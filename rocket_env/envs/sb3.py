"""A stable-baselines3 ``VecEnv`` over the batched core: PPO and SAC train on N rockets at once,
without sub-processes or N Python env objects.

Two training set-ups beyond one task (``rocket-env train --scenarios``, ``--residual``):

- **A scenario mixture** (``scenarios``): every episode is drawn from a scenario set
  (:class:`rocket_env.envs.scenarios.TrainingMixture`: scenario k with probability w_k / sum w,
  a fresh seed that is never a validation seed), so a policy trains on what it is scored on.
  The ended episode's ``info`` names its ``scenario`` (index into the set) and ``episode_seed``.
- **Residual control** (``base_controller``, ``residual_scale``): a built-in controller (the seed
  PID, or any controller with a compiled law) flies every row inside the compiled step and the
  action adds ``residual_scale`` x a bounded correction (a fraction of full travel): the row's
  command / delta_max is cmd_base / delta_max + residual_scale a, clipped to [-1, 1]. Zero actions
  fly the base controller's own episodes.

SB3 semantics: episodes reset within the step; the last observation of an ended episode is in
``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` is True when it
ended by the time limit. ``seed(s)`` seeds sub-env i with ``s + i`` at the next ``reset()``,
exactly as SB3's ``DummyVecEnv`` seeds its envs, so the adapter equals the native vector env in
``SameStep`` autoreset mode, row for row.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from rocket_env.envs.core import EP_COST, EP_FAILED, EP_TICK, OBS_DIM, OUT_NAMES, RocketBatch, check_actions
from rocket_env.envs.scenarios import ScenarioSet, TrainingMixture
from rocket_env.envs.task import make_task

if TYPE_CHECKING:  # the renderer is imported only when frames are asked for (keeps env start-up light)
    from rocket_env.envs.rendering import BatchRenderer
    from rocket_env.sim import CompiledController


class RocketSB3VecEnv(VecEnv):
    """N rockets of one task as an SB3 ``VecEnv`` (spaces, reward and episode end as
    :class:`rocket_env.envs.RocketEnv`).

    ``info_keys``: which per-step ``info`` entries to fill for every sub-env (``OUT_NAMES``;
    ``"all"`` for every one). By default only ended episodes carry info (terminal observation,
    ``TimeLimit.truncated``, ``episode_cost``, ``failure``), which keeps large batches fast.
    """

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, render_size: tuple[int, int] = (400, 400),
                 parallel: bool | None = None, info_keys: Sequence[str] | str = (),
                 scenarios: ScenarioSet | None = None, base_controller: CompiledController | None = None,
                 residual_scale: float = 0.0, **task_kwargs: Any):
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode = {render_mode!r}; allowed for the SB3 adapter: None, 'rgb_array'")
        self.mixture: TrainingMixture | None = None
        if scenarios is not None:
            if task_kwargs:
                raise ValueError(f"scenarios and task kwargs {sorted(task_kwargs)}: a scenario set names its own "
                                 "tasks; give one or the other")
            self.mixture = TrainingMixture(scenarios)
            self.task = self.mixture.base_task  # the longest: the observation bounds cover every task
        else:
            self.task = make_task(task_kwargs.pop("name", "custom"), **task_kwargs)
        self.batch = RocketBatch(self.task, num_envs, parallel=parallel)
        self.base_controller = base_controller
        if base_controller is not None:
            ticks = self.task.episode_ticks  # a mixture's task is its longest
            law = base_controller.compiled_law(num_envs, np.arange(ticks + 1) * self.task.controller_dt_s)
            if law is None:
                raise ValueError(f"base_controller {type(base_controller).__name__}: no compiled law in this "
                                 "configuration; allowed: a built-in controller the kernels fly (the seed PID, "
                                 "state feedback, MPC)")
            self.batch.set_base_law(law, residual_scale)
        elif residual_scale:
            raise ValueError(f"residual_scale = {residual_scale!r} without a base_controller; allowed: 0")
        self._mix_rng: np.random.Generator | None = None
        self.row_scenario = np.full(num_envs, -1, dtype=np.int64)  # each row's scenario (mixture), -1 none
        self.row_seed = np.full(num_envs, -1, dtype=np.int64)  # each row's episode seed (mixture)
        keys = list(OUT_NAMES) if info_keys == "all" else list(info_keys)
        unknown = [k for k in keys if k not in OUT_NAMES]
        if unknown:
            raise ValueError(f"info_keys {unknown} unknown; allowed: {', '.join(OUT_NAMES)} or 'all'")
        self._info_names = keys
        self._info_index = np.array([OUT_NAMES.index(k) for k in keys], dtype=np.int64)  # their columns of out
        self.render_mode = render_mode
        self.render_size = render_size
        lo, hi = self.batch.low.astype(np.float32), self.batch.high.astype(np.float32)
        obs_space = spaces.Box(lo, hi, shape=(OBS_DIM,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._rngs: list[np.random.Generator] | None = None
        self._actions: np.ndarray | None = None
        self._renderer: BatchRenderer | None = None  # made by the first get_images()
        super().__init__(self.batch.n, obs_space, act_space)

    # -- the VecEnv interface -------------------------------------------------------------------------
    def reset(self):
        n = self.num_envs
        if self.mixture is not None:
            given = [int(s) for s in self._seeds if s is not None]
            if self._mix_rng is None or given:  # seed(s): one stream for the whole mixture
                self._mix_rng = np.random.default_rng(given or None)
            self._rngs = [self._mix_rng] * n  # placeholders: every reset draws fresh episode Generators
        elif self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in self._seeds]
        else:
            for i, s in enumerate(self._seeds):
                if s is not None:
                    self._rngs[i] = seeding.np_random(s)[0]
        rows = np.arange(n)
        self._reset_rows(rows)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(n)]
        return self.batch.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_actions(actions, self.num_envs)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(); call step(actions)")
        if self._rngs is None:
            raise RuntimeError("step() before reset(); call reset() first")
        b = self.batch
        b.step(self._actions)
        self._actions = None
        rewards = b.reward.astype(np.float32)
        terminated, truncated = b.terminated, b.truncated
        dones = terminated | truncated
        infos: list[dict[str, Any]]
        if self._info_names:  # one tolist() of the chosen columns, then one dict per row
            names = self._info_names
            infos = [dict(zip(names, values, strict=True)) for values in b.out[:, self._info_index].tolist()]
        else:
            infos = [{} for _ in range(self.num_envs)]
        rows = np.flatnonzero(dones)
        if rows.size:  # the ended rows' values in a few whole-array reads, then plain Python per row
            ended = rows.tolist()
            final_obs = b.obs[rows]
            time_limit = (truncated[rows] & ~terminated[rows]).tolist()
            ep = b.ep[rows]
            costs, ticks, failed = ep[:, EP_COST].tolist(), ep[:, EP_TICK].tolist(), (ep[:, EP_FAILED] > 0.0).tolist()
            for j, row in enumerate(ended):
                info = infos[row]
                info["terminal_observation"] = final_obs[j].copy()
                info["TimeLimit.truncated"] = time_limit[j]
                info["episode_cost"] = costs[j]
                info["episode_steps"] = int(ticks[j])
                info["failure"] = failed[j]
                if self.mixture is not None:
                    info["scenario"] = int(self.row_scenario[row])
                    info["episode_seed"] = int(self.row_seed[row])
            self._reset_rows(rows)
        return b.obs.copy(), rewards, dones, infos

    def _reset_rows(self, rows: np.ndarray) -> None:
        """New episodes in ``rows``: each row's own Generator, or drawn from the scenario mixture (a
        scenario and a fresh seed per episode, reset exactly as a scalar env of that task and seed)."""
        if self.mixture is None:
            assert self._rngs is not None
            self.batch.reset_rows(rows, [self._rngs[i] for i in rows.tolist()])
            return
        assert self._mix_rng is not None
        which, seeds = self.mixture.draw(self._mix_rng, rows.shape[0])
        self.row_scenario[rows], self.row_seed[rows] = which, seeds
        self.batch.reset_rows(rows, [seeding.np_random(int(s))[0] for s in seeds.tolist()],
                              [self.mixture.task(k) for k in which.tolist()])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        from rocket_env.envs.rendering import BatchRenderer

        if self._renderer is None:
            self._renderer = BatchRenderer(self.batch, self.render_size, round(1.0 / self.task.controller_dt_s))
        return [self._renderer.frame(i) for i in range(self.num_envs)]

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attributes are shared by every sub-env (one task), so each index gets the same value."""
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if indices is not None and len(self._indices(indices)) != self.num_envs:
            raise ValueError("set_attr: every sub-env shares one task; set attributes for all envs (indices=None)")
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def seed_rows(self, seeds: Iterable[int | None]) -> None:
        """Seeds for the next ``reset()``, one per sub-env (``seed(s)`` gives ``s + i``)."""
        seeds = list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed_rows: {len(seeds)} seeds for {self.num_envs} envs")
        self._seeds = seeds


def make_sb3_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None, **kwargs: Any) -> RocketSB3VecEnv:
    """The SB3 adapter for a registered id (its registered kwargs, updated by ``kwargs``), seeded
    ``seed + i`` at the first reset."""
    spec = gym.spec(env_id)
    merged = dict(spec.kwargs)
    merged.update(kwargs)
    env = RocketSB3VecEnv(num_envs=n_envs, **merged)
    if seed is not None:
        env.seed(seed)
    return env
