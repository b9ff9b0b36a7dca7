"""A trained policy as a :class:`rocket_env.sim.Controller`: the rollout harness, the benchmark and
the envs fly it like the PID or the LQR.

The policy sees the env's observation vector (``SensedState.features``, exactly what the env
returns), normalised with the statistics saved with the model (never updated while flying), and
acts deterministically. Its normalised action a in [-1, 1] becomes the command a x max_angle_rad
(mount or fin angle before the reduction, rad) of the rocket it was trained on.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.config import ConfigError
from agents.residual import ResidualBase, base_from_meta
from agents.run_dir import MODEL, POLICY_META, VECNORMALIZE, latest_policy_dir, read_policy_meta

if TYPE_CHECKING:
    from rocket_env.sim import SensedState, TrueState


class PolicyController:
    """A deterministic SB3 policy flown as a Controller (``reset(n)``, ``act(obs) -> rad``).

    Build it with :meth:`load` from a run folder, a checkpoint or ``best/``; or directly from an
    in-memory ``model`` and its ``VecNormalize`` (``vecnormalize`` None: raw observations).
    ``policy(obs_vector)`` gives the env action for a gymnasium env (e.g. ``record_episode``).
    """

    def __init__(self, model: Any, vecnormalize: Any, max_angle_rad: float, meta: dict[str, Any] | None = None,
                 residual: ResidualBase | None = None):
        if not (np.isfinite(max_angle_rad) and max_angle_rad > 0.0):
            raise ValueError(f"max_angle_rad = {max_angle_rad!r}; allowed: a finite angle > 0 (rad)")
        self.model = model
        self.vecnormalize = vecnormalize
        self.max_angle_rad = float(max_angle_rad)
        self.meta = dict(meta or {})
        self.source: Path | None = None
        # a residual policy (agents.residual): its action corrects this base controller's command
        self.residual = residual if residual is not None else base_from_meta(self.meta)

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", torch_threads: int | None = 1) -> PolicyController:
        """Load a saved policy: a folder with ``model.zip``, ``vecnormalize.pkl`` and ``policy.json``
        (a ``checkpoints/step_N`` or ``best``), or a run folder: its newest policy, the final one
        or, for a killed run, the newest checkpoint.

        ``torch_threads``: sets torch's (process-wide) intra-op threads; one thread is the fastest
        for these small nets, many times so on a busy machine (None: leave torch's setting)."""
        import torch
        from stable_baselines3 import PPO, SAC
        from stable_baselines3.common.base_class import BaseAlgorithm

        if torch_threads is not None:
            torch.set_num_threads(int(torch_threads))

        p = Path(path)
        if not p.is_dir():
            raise ConfigError(f"policy {str(path)!r}: not a folder; give a run folder, a checkpoint or best/")
        # a run folder gives its newest policy (a resumed run killed midway: its newest checkpoint)
        d = latest_policy_dir(p) if (p / "config.json").is_file() or not (p / POLICY_META).is_file() else p
        meta = read_policy_meta(d)
        algo = meta.get("algo")
        classes: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
        if algo not in classes:
            raise ConfigError(f"{d / POLICY_META}: algo = {algo!r}; allowed: {', '.join(classes)}")
        if not (d / MODEL).is_file():
            raise ConfigError(f"{d}: {MODEL} is missing")
        model = classes[algo].load(d / MODEL, device=device)
        vn = None
        if (d / VECNORMALIZE).is_file():
            with open(d / VECNORMALIZE, "rb") as fh:
                vn = pickle.load(fh)  # noqa: S301 (our own file); used only to normalise, never stepped
            vn.training = False
            vn.norm_reward = False
        pc = cls(model, vn, float(meta["max_angle_rad"]), meta)
        pc.source = d
        return pc

    # -- the Controller protocol ---------------------------------------------------------------------
    def reset(self, n: int) -> None:
        """A residual policy's base controller starts afresh; the policy itself is memoryless (its
        memory is in the observation)."""
        if self.residual is not None:
            self.residual.reset(n)

    def act(self, obs: SensedState | TrueState) -> np.ndarray:
        """Commands (rad, shape (N,)) for a batch :class:`~rocket_env.sim.SensedState` flown through the
        env core (a ``TrueState`` from ``simulate`` has no observation vector: an error); rows that
        are not ``active`` get 0."""
        features = getattr(obs, "features", None)  # a TrueState has none
        if features is None:
            raise ValueError("PolicyController needs the env's observation vector (SensedState.features), which "
                             "only the env core provides: fly it with rocket_env.envs.rollout.rollout(task, policy, "
                             "seeds) or through a RocketEnv, not with plain rocket_env.sim.simulate")
        a = self.actions(features)
        if self.residual is not None:  # cmd_base + scale x a x delta_max (agents.residual)
            cmd = self.residual.command(obs) + self.residual.spec.scale * a.astype(np.float64) * self.max_angle_rad
        else:
            cmd = a.astype(np.float64) * self.max_angle_rad
        active = getattr(obs, "active", None)
        if active is not None:
            cmd = np.where(np.asarray(active, dtype=bool), cmd, 0.0)
        return cmd

    # -- env use -------------------------------------------------------------------------------------
    def actions(self, features: np.ndarray) -> np.ndarray:
        """Normalised actions in [-1, 1], shape (N,), for observations (N, OBS_DIM) as the env returns them."""
        x = np.asarray(features, dtype=np.float32)
        if x.ndim != 2:
            raise ValueError(f"features of shape {x.shape}; allowed: (N, {self.model.observation_space.shape[0]})")
        if self.vecnormalize is not None:
            x = self.vecnormalize.normalize_obs(x)
        a, _ = self.model.predict(x, deterministic=True)
        return np.clip(np.asarray(a, dtype=np.float32).reshape(x.shape[0]), -1.0, 1.0)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The env action (shape (1,) float32) for one observation vector, or (N, 1) for N of them."""
        x = np.asarray(observation, dtype=np.float32)
        a = self.actions(x.reshape(1, -1) if x.ndim == 1 else x)
        return a.reshape(1) if x.ndim == 1 else a.reshape(-1, 1)


__all__ = ["PolicyController"]
