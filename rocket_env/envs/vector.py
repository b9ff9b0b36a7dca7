"""The native Gymnasium vector env: N rockets in one batched simulation, no sub-processes.

Registered as every id's ``vector_entry_point``, so ``gymnasium.make_vec(id, num_envs=N)`` builds
it. Sub-env i draws from its own Generator seeded ``seed + i`` (as ``SyncVectorEnv`` seeds its
envs), so it reproduces a scalar env reset with ``seed + i`` step for step.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rocket_env.envs.core import EP_COST, EP_FAILED, OBS_DIM, OUT_NAMES, RocketBatch, check_actions
from rocket_env.envs.registration import TASK_SPEC
from rocket_env.envs.task import make_task

if TYPE_CHECKING:  # the renderer is imported only when frames are asked for (keeps env start-up light)
    from rocket_env.envs.rendering import BatchRenderer

_MODES = {m.value: m for m in AutoresetMode}


def _autoreset_mode(value: AutoresetMode | str) -> AutoresetMode:
    if isinstance(value, AutoresetMode):
        return value
    for m in AutoresetMode:
        if str(value).lower() in (m.value.lower(), m.name.lower()):
            return m
    raise ValueError(f"autoreset_mode = {value!r}; allowed: {', '.join(_MODES)} (or gymnasium.vector.AutoresetMode)")


def seed_list(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """Per-sub-env seeds: ``seed + i`` for an int, the list itself, or all None."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed list has {len(seeds)} entries for {n} envs")
    return seeds


class RocketVectorEnv(VectorEnv):
    """N independent rockets of one task, stepped together (see :class:`rocket_env.envs.RocketEnv`
    for the spaces, reward and episode end; ``info`` holds the same keys as arrays, each with its
    ``_key`` mask).

    ``autoreset_mode``: ``NextStep`` (Gymnasium's default: the step after an episode ends resets
    that sub-env, returning its first observation with reward 0), ``SameStep`` (reset within the
    step; the last observation and info go to ``info["final_obs"]`` / ``info["final_info"]``) or
    ``Disabled`` (reset sub-envs with ``reset(options={"reset_mask": mask})``).
    ``parallel`` shares the rows over the cores (default: from PARALLEL_MIN_BATCH = 64 envs).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50, "autoreset_mode": AutoresetMode.NEXT_STEP}
    spec = TASK_SPEC  # what Gymnasium gave, with the task's own time limit in steps

    def __init__(self, num_envs: int = 1, autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, render_size: tuple[int, int] = (400, 400),
                 parallel: bool | None = None, **task_kwargs: Any):
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode = {render_mode!r}; allowed for the vector env: None, 'rgb_array'")
        self.task = make_task(task_kwargs.pop("name", "custom"), **task_kwargs)
        self.batch = RocketBatch(self.task, num_envs, parallel=parallel)
        self.num_envs = self.batch.n
        mode = _autoreset_mode(autoreset_mode)
        self.metadata = dict(self.metadata, autoreset_mode=mode, render_fps=round(1.0 / self.task.controller_dt_s))
        self.autoreset_mode = mode
        lo, hi = self.batch.low.astype(np.float32), self.batch.high.astype(np.float32)
        self.single_observation_space = spaces.Box(lo, hi, shape=(OBS_DIM,), dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self.render_size = render_size
        self._rngs: list[np.random.Generator] | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._renderer: BatchRenderer | None = None  # made by the first render()

    # -- seeding ----------------------------------------------------------------------------------
    def _seed_rows(self, seed, rows: np.ndarray) -> None:
        seeds = seed_list(seed, self.num_envs)
        if self._rngs is None:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            self._np_random, self._np_random_seed = self._rngs[0], seeds[0]
            return
        for i in rows:
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        if seeds[0] is not None:
            self._np_random, self._np_random_seed = self._rngs[0], seeds[0]

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-env (or those in ``options["reset_mask"]``); returns (obs, info)."""
        mask = np.ones(self.num_envs, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
            if mask.shape != (self.num_envs,):
                raise ValueError(f"options['reset_mask'] has shape {mask.shape}; expected ({self.num_envs},)")
        rows = np.flatnonzero(mask)
        self._seed_rows(seed, rows)
        assert self._rngs is not None  # _seed_rows makes them on the first reset
        self.batch.reset_rows(rows, [self._rngs[i] for i in rows])
        self._autoreset[rows] = False
        return self.batch.obs.copy(), self._info()

    def step(self, actions):
        b = self.batch
        a = check_actions(actions, self.num_envs)
        mode = self.autoreset_mode
        # the batch's reward / terminated / truncated properties make new arrays on every call: no copies needed
        if mode is AutoresetMode.NEXT_STEP:
            b.step(a)  # rows that ended last step are done and not stepped
            rows = np.flatnonzero(self._autoreset)
            if rows.size:
                b.reset_rows(rows, [self._rngs[i] for i in rows.tolist()])
            rewards = b.reward
            terminated, truncated = b.terminated, b.truncated
            if rows.size:
                rewards[rows] = 0.0
                terminated[rows] = False
                truncated[rows] = False
            self._autoreset = terminated | truncated
            return b.obs.copy(), rewards, terminated, truncated, self._info()
        if mode is AutoresetMode.SAME_STEP:
            b.step(a)
            terminated, truncated = b.terminated, b.truncated
            rewards = b.reward
            ended = terminated | truncated
            info = self._info()
            rows = np.flatnonzero(ended)
            if rows.size:
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in rows:
                    final_obs[i] = b.obs[i].copy()
                final_info = {k: v.copy() for k, v in info.items()}
                for k in list(final_info):
                    if k.startswith("_"):
                        final_info[k] = ended.copy()
                b.reset_rows(rows, [self._rngs[i] for i in rows.tolist()])
                info = self._info()
                info["final_obs"], info["_final_obs"] = final_obs, ended
                info["final_info"], info["_final_info"] = final_info, ended
            return b.obs.copy(), rewards, terminated, truncated, info
        # DISABLED: ended rows stay ended until reset(options={"reset_mask": ...})
        was_done = b.done
        b.step(a)
        rewards = b.reward
        terminated, truncated = b.terminated, b.truncated
        rewards[was_done] = 0.0
        return b.obs.copy(), rewards, terminated, truncated, self._info()

    def _info(self) -> dict[str, np.ndarray]:
        b = self.batch
        info: dict[str, np.ndarray] = {}
        everyone = np.ones(self.num_envs, dtype=bool)
        columns = b.out.T.copy()  # one copy; each entry is one of its contiguous rows
        for k, name in enumerate(OUT_NAMES):
            info[name] = columns[k]
            info["_" + name] = everyone
        info["episode_cost"] = b.ep[:, EP_COST].copy()
        info["_episode_cost"] = everyone
        info["failure"] = b.ep[:, EP_FAILED] > 0.0
        info["_failure"] = everyone
        return info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One rgb_array frame per sub-env (keep num_envs small when rendering)."""
        if self.render_mode is None:
            return None
        from rocket_env.envs.rendering import BatchRenderer

        if self._renderer is None:
            self._renderer = BatchRenderer(self.batch, self.render_size, self.metadata["render_fps"])
        return tuple(self._renderer.frame(i) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_vector_env(num_envs: int = 1, **kwargs: Any) -> RocketVectorEnv:
    """The ``vector_entry_point`` of the registered ids (``gymnasium.make_vec``)."""
    # the task's own time limit is the only one (a spec re-made from env.spec carries the same count)
    kwargs.pop("max_episode_steps", None)
    return RocketVectorEnv(num_envs=num_envs, **kwargs)
