"""A trained policy as a :class:`rocket_env.sim.Controller`: the rollout harness, the benchmark and
the envs fly it like the PID or the LQR.

A policy is an actor and an observation normaliser (:mod:`agents.actor`). It sees the env's
observation vector (``SensedState.features``, exactly what the env returns), normalised with the
statistics saved with it (never updated while flying), and acts deterministically. Its normalised
action a in [-1, 1] becomes the command a x max_angle_rad (mount or fin angle before the
reduction, rad) of the rocket it was trained on.

Two faces share that path: in memory during training (the SB3 model and its live
``VecNormalize``), and loaded from a policy folder (:mod:`agents.run_dir`): ``policy.json`` +
``actor.pt`` rebuilt as plain torch modules and numpy, acting to the bit as the SB3 model did,
with no SB3 object and nothing unpickled. A folder in the old pickle-based format (SB3's
``model.zip``, ``vecnormalize.pkl``) loads only when the caller trusts it (``trust_pickle``).
"""

from __future__ import annotations

import math
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np

from agents.actor import ObsNormalizer, SB3Actor, TorchActor, set_torch_threads
from agents.config import ConfigError
from agents.residual import ResidualBase, base_from_meta
from agents.run_dir import (
    ACTOR,
    PICKLE_MODEL,
    PICKLE_VECNORMALIZE,
    POLICY_FORMAT,
    POLICY_META,
    checkpoint_dirs,
    latest_policy_dir,
    pickle_files,
    pickle_refusal,
    read_policy_meta,
)

if TYPE_CHECKING:
    from rocket_env.sim import SensedState, TrueState


class Actor(Protocol):
    """Deterministic actions (N, action_dim) for normalised observations (N, obs_dim), float32."""

    obs_dim: int

    def __call__(self, x: np.ndarray) -> np.ndarray: ...


Normalizer = Callable[[np.ndarray], np.ndarray]


REFERENCE_DIR = Path(__file__).resolve().parent / "reference"  # the policies shipped with the package


def reference_policy(scenarios: str = "tvc_default") -> Path | None:
    """The shipped reference policy folder for the built-in scenario set ``scenarios`` (trained by
    ``python -m experiments.rl_benchmark --export-reference``: policy.json + actor.pt), or None."""
    found = sorted(p for p in REFERENCE_DIR.glob(f"{scenarios}_*") if (p / POLICY_META).is_file())
    return found[0] if found else None


class PolicyController:
    """A deterministic policy flown as a Controller (``reset(n)``, ``act(obs) -> rad``): an actor
    after an observation normaliser.

    Build it with :meth:`load` from a run folder, a checkpoint or ``best/``; or directly from an
    in-memory SB3 ``model`` and its ``VecNormalize`` (``vecnormalize`` None: raw observations);
    or with :meth:`from_actor` from any actor and normaliser. ``policy(obs_vector)`` gives the env
    action for a gymnasium env (e.g. ``record_episode``).
    """

    def __init__(self, model: Any, vecnormalize: Any, max_angle_rad: float, meta: dict[str, Any] | None = None,
                 residual: ResidualBase | None = None):
        self._setup(SB3Actor(model), None if vecnormalize is None else vecnormalize.normalize_obs, max_angle_rad,
                    meta, residual)
        self.model = model
        self.vecnormalize = vecnormalize

    @classmethod
    def from_actor(cls, actor: Actor, normalizer: Normalizer | None, max_angle_rad: float,
                   meta: dict[str, Any] | None = None) -> PolicyController:
        """A policy of ``actor`` after ``normalizer`` (None: raw observations); no SB3 model."""
        pc = cls.__new__(cls)
        pc._setup(actor, normalizer, max_angle_rad, meta)
        pc.model = pc.vecnormalize = None
        return pc

    def _setup(self, actor: Actor, normalizer: Normalizer | None, max_angle_rad: float,
               meta: dict[str, Any] | None, residual: ResidualBase | None = None) -> None:
        try:
            angle = float(max_angle_rad)
        except (TypeError, ValueError):
            angle = math.nan
        if not (math.isfinite(angle) and angle > 0.0):
            raise ValueError(f"max_angle_rad = {max_angle_rad!r}; allowed: a finite angle > 0 (rad)")
        self.actor = actor
        self.normalizer = normalizer
        self.max_angle_rad = angle
        self.meta = dict(meta or {})
        self.source: Path | None = None
        # a residual policy (agents.residual): its action corrects this base controller's command
        self.residual = residual if residual is not None else base_from_meta(self.meta)

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu", torch_threads: int | None = 1,
             trust_pickle: bool = False) -> PolicyController:
        """Load a saved policy: a policy folder (``policy.json`` + ``actor.pt``: a
        ``checkpoints/step_N`` or ``best``), or a run folder: its newest policy, the final one or,
        for a killed run, the newest checkpoint.

        A folder in the old pickle-based format (``model.zip``, ``vecnormalize.pkl``, no
        ``actor.pt``) is refused (a ConfigError) unless ``trust_pickle``: loading a pickle can run
        any code, so pass it only for a folder you trust. A folder with ``actor.pt`` loads from
        its safe files alone, whatever else lies beside them.

        ``torch_threads``: sets torch's (process-wide) intra-op threads; one thread is the fastest
        for these small nets, many times so on a busy machine (None: leave torch's setting)."""
        p = Path(path)
        if not p.is_dir():
            raise ConfigError(f"policy {str(path)!r}: not a folder; give a run folder, a checkpoint or best/")
        if (p / "config.json").is_file() or not (p / POLICY_META).is_file():
            # a run folder gives its newest policy (a resumed run killed midway: its newest checkpoint)
            bare = not (p / POLICY_META).is_file() and not checkpoint_dirs(p)
            if bare and pickle_files(p) and not trust_pickle:  # e.g. a folder with an SB3 model.zip only
                raise pickle_refusal(p, pickle_files(p))
            d = latest_policy_dir(p)
        else:
            d = p
        if not (d / ACTOR).is_file():
            found = pickle_files(d)
            if found and not trust_pickle:
                raise pickle_refusal(d, found)
            if not found:
                raise ConfigError(f"{d / ACTOR}: missing (a policy folder holds {POLICY_META} and {ACTOR})")

        if torch_threads is not None:
            set_torch_threads(int(torch_threads))
        meta = read_policy_meta(d)
        where = str(d / POLICY_META)
        max_angle = meta.get("max_angle_rad")
        if not (isinstance(max_angle, int | float) and not isinstance(max_angle, bool) and math.isfinite(max_angle)
                and max_angle > 0):
            raise ConfigError(f"{where}: max_angle_rad = {max_angle!r}; allowed: a finite angle > 0 (rad)")
        if (d / ACTOR).is_file():
            pc = cls._load_safe(d, meta, device)
        else:
            pc = cls._load_pickled(d, meta, device)
        pc.source = d
        return pc

    @classmethod
    def _load_safe(cls, d: Path, meta: dict[str, Any], device: str) -> PolicyController:
        where = str(d / POLICY_META)
        if meta.get("format") != POLICY_FORMAT:
            raise ConfigError(f"{where}: format = {meta.get('format')!r}; allowed: {POLICY_FORMAT} (policy.json + "
                              f"{ACTOR}, the layout this version writes and reads)")
        actor = TorchActor.load(d / ACTOR, meta.get("algo"), meta.get("actor"), where, device)
        norm = meta.get("obs_normalization")
        normalizer = None if norm is None else ObsNormalizer.from_json(norm, where, actor.obs_dim)
        return cls.from_actor(actor, normalizer, float(meta["max_angle_rad"]), meta)

    @classmethod
    def _load_pickled(cls, d: Path, meta: dict[str, Any], device: str) -> PolicyController:
        """The old format, for a trusted folder: SB3's ``model.zip`` and the pickled ``VecNormalize``."""
        from stable_baselines3 import PPO, SAC
        from stable_baselines3.common.base_class import BaseAlgorithm

        algo = meta.get("algo")
        classes: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}
        if algo not in classes:
            raise ConfigError(f"{d / POLICY_META}: algo = {algo!r}; allowed: {', '.join(classes)}")
        if not (d / PICKLE_MODEL).is_file():
            raise ConfigError(f"{d}: neither {ACTOR} nor {PICKLE_MODEL}; a policy folder holds {POLICY_META} and "
                              f"{ACTOR}")
        model = classes[algo].load(d / PICKLE_MODEL, device=device)
        vn = None
        if (d / PICKLE_VECNORMALIZE).is_file():
            with open(d / PICKLE_VECNORMALIZE, "rb") as fh:
                vn = pickle.load(fh)  # noqa: S301 (trusted by the caller); used only to normalise, never stepped
            vn.training = False
            vn.norm_reward = False
        return cls(model, vn, float(meta["max_angle_rad"]), meta)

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
            cmd = (self.residual.command(cast("SensedState", obs))
                   + self.residual.spec.scale * a.astype(np.float64) * self.max_angle_rad)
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
        if x.ndim != 2 or x.shape[1] != self.actor.obs_dim:
            raise ValueError(f"features of shape {x.shape}; allowed: (N, {self.actor.obs_dim})")
        if self.normalizer is not None:
            x = self.normalizer(x)
        a = self.actor(x)
        return np.clip(np.asarray(a, dtype=np.float32).reshape(x.shape[0]), -1.0, 1.0)

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        """The env action (shape (1,) float32) for one observation vector, or (N, 1) for N of them."""
        if self.residual is not None:
            raise ValueError("a residual policy's action corrects its base controller's command, which a plain env "
                             "does not fly: fly it with rocket_env.envs.rollout.rollout (or act()), or in an env "
                             "made with base_controller= and residual_scale= (rocket_env.envs.sb3)")
        x = np.asarray(observation, dtype=np.float32)
        a = self.actions(x.reshape(1, -1) if x.ndim == 1 else x)
        return a.reshape(1) if x.ndim == 1 else a.reshape(-1, 1)


__all__ = ["REFERENCE_DIR", "Actor", "Normalizer", "PolicyController", "reference_policy"]
