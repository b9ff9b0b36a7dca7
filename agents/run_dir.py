"""Run folders and saved policies: where ``rocket-env train`` puts what, and how a saved policy is found.

A run folder (:mod:`agents.train` writes it, :class:`agents.policy.PolicyController` reads it)::

    config.json, config.toml      the merged config
    progress.csv, eval.csv        the logs
    checkpoints/step_NNNNNNNNNN/  a policy folder every checkpoint_every steps
    best/                         the policy folder with the lowest evaluation mean cost so far
    policy.json, actor.pt, training.pt, training.json[, replay_buffer.npz]
                                  the final policy (the run folder is a policy folder too)

A policy folder holds data only, nothing whose loading runs code (no pickle):

- ``policy.json``: what :class:`~agents.policy.PolicyController` needs: algo, env, max_angle_rad,
  num_timesteps, ..., the actor's layout (``actor``: observation and action sizes, hidden layer
  sizes, activation, action bounds) and the observation statistics it normalises with
  (``obs_normalization``: mean, var, epsilon, clip_obs, norm_obs; null: raw observations), as
  JSON numbers;
- ``actor.pt``: the deterministic actor's tensors, a plain dict (``torch.load(weights_only=True)``);
  policy.json + actor.pt is all a deployed policy needs (:mod:`agents.actor`);
- ``training.pt``, ``training.json``: what ``--resume`` continues from (:mod:`agents.train_state`:
  every network's and optimiser's state, the step and episode counters, the full VecNormalize
  running statistics);
- ``replay_buffer.npz`` (SAC, the newest checkpoint and the final policy only): the replay buffer's
  arrays (``np.load(allow_pickle=False)``).

Folders written by earlier versions (SB3's ``model.zip``, ``vecnormalize.pkl``,
``replay_buffer.pkl``: pickles, whose loading can run any code) are read only when the caller
trusts them (:func:`pickle_refusal`). A ``policy.json`` always names a complete policy: every
folder is written elsewhere first (:func:`write_policy_dir`). This module imports neither torch
nor SB3 (writing a folder imports :mod:`agents.actor` and :mod:`agents.train_state`).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from agents.config import ConfigError
from rocket_env.jsonio import write_json

POLICY_FORMAT = 2  # the version of policy.json's layout (1: the pickled model.zip + vecnormalize.pkl)
CHECKPOINTS = "checkpoints"
BEST = "best"
POLICY_META, ACTOR = "policy.json", "actor.pt"
TRAINING_WEIGHTS, TRAINING_STATE, REPLAY_BUFFER = "training.pt", "training.json", "replay_buffer.npz"
POLICY_FILES = (ACTOR, TRAINING_WEIGHTS, TRAINING_STATE, REPLAY_BUFFER, POLICY_META)  # policy.json last
# the pickle-based files of format 1 (and of SB3's own save / save_replay_buffer)
PICKLE_MODEL, PICKLE_VECNORMALIZE, PICKLE_REPLAY_BUFFER = "model.zip", "vecnormalize.pkl", "replay_buffer.pkl"
_PICKLE_SUFFIXES = (".zip", ".pkl", ".pickle")


def checkpoint_dir(run_dir: str | Path, num_timesteps: int) -> Path:
    """The folder of the checkpoint taken after ``num_timesteps`` steps."""
    return Path(run_dir) / CHECKPOINTS / f"step_{int(num_timesteps):010d}"


def checkpoint_dirs(run_dir: str | Path) -> list[Path]:
    """The run's finished checkpoints, oldest first."""
    d = Path(run_dir) / CHECKPOINTS
    if not d.is_dir():
        return []
    found = [p for p in d.iterdir() if p.is_dir() and p.name.startswith("step_") and (p / POLICY_META).is_file()]
    return sorted(found, key=lambda p: int(p.name[5:]))


def read_policy_meta(policy_dir: str | Path) -> dict[str, Any]:
    """The ``policy.json`` of a policy folder (a one-line ConfigError when it is missing or broken)."""
    path = Path(policy_dir) / POLICY_META
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: missing (every policy folder holds a policy.json)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not readable JSON ({type(exc).__name__}: {' '.join(str(exc).split())})"
                          ) from None
    if not isinstance(meta, dict):
        raise ConfigError(f"{path}: a JSON {type(meta).__name__}; allowed: an object (the policy's meta)")
    if not isinstance(meta.get("num_timesteps"), int) or isinstance(meta.get("num_timesteps"), bool):
        raise ConfigError(f"{path}: num_timesteps = {meta.get('num_timesteps')!r}; allowed: an integer")
    return meta


def pickle_files(policy_dir: str | Path) -> list[str]:
    """The names of the pickle-based files in a folder (``*.zip``, ``*.pkl``, ``*.pickle``: SB3's
    ``model.zip``, ``vecnormalize.pkl``, ``replay_buffer.pkl``, ...), sorted."""
    d = Path(policy_dir)
    if not d.is_dir():
        return []
    return sorted(p.name for p in d.iterdir() if p.is_file() and p.suffix.lower() in _PICKLE_SUFFIXES)


def pickle_refusal(policy_dir: str | Path, files: list[str]) -> ConfigError:
    """The one-line error for a policy folder in the pickle-based format (no ``actor.pt`` /
    ``training.pt`` beside its ``files``)."""
    one = len(files) == 1
    return ConfigError(f"{policy_dir}: {', '.join(files)} {'is a pickle' if one else 'are pickles'} (an old or "
                       f"SB3-saved policy folder) and loading {'it' if one else 'them'} can run arbitrary code; pass "
                       "--trust-pickle (trust_pickle=True) only for a folder you trust, or load a folder in the "
                       f"safe format ({POLICY_META} + {ACTOR})")


def latest_policy_dir(run_dir: str | Path) -> Path:
    """The newest complete policy of a run: the final one if the run finished after its newest
    checkpoint, else the newest checkpoint."""
    d = Path(run_dir)
    candidates = checkpoint_dirs(d)
    if (d / POLICY_META).is_file():
        candidates.append(d)
    if not candidates:
        raise ConfigError(f"{d}: no saved policy (no {POLICY_META}, no finished checkpoint in {CHECKPOINTS}/)")
    return max(candidates, key=lambda p: (read_policy_meta(p)["num_timesteps"], p == d))


def write_policy_dir(dest: Path, model: Any, vecnormalize: Any, meta: dict[str, Any],
                     replay_buffer: bool = False, in_place: bool = False) -> None:
    """Save a policy folder (module docstring) into ``dest`` atomically: written to a temporary
    folder, then renamed over ``dest``; ``in_place`` (the final policy, in the run folder itself)
    moves file by file instead, policy.json last, so a policy.json always names a complete policy.

    Parameters
    ----------
    dest : the policy folder
    model : the SB3 model (PPO or SAC ``MlpPolicy``)
    vecnormalize : its ``VecNormalize`` wrapper, or None
    meta : the policy's meta; policy.json adds the actor's layout and the observation statistics
    replay_buffer : also save the model's replay buffer (SAC)
    in_place : ``dest`` is a run folder holding other files (see above); its older policy files
        (and a format-1 policy's pickles) are replaced
    """
    from agents.actor import ObsNormalizer, export_actor, save_actor_tensors
    from agents.train_state import save_training_state

    spec, tensors = export_actor(model)
    normalizes = vecnormalize is not None and vecnormalize.norm_obs
    normalization = ObsNormalizer.from_vecnormalize(vecnormalize).to_json() if normalizes else None
    dest.mkdir(parents=True, exist_ok=True) if in_place else dest.parent.mkdir(parents=True, exist_ok=True)
    parent = dest if in_place else dest.parent
    tmp = parent / f".tmp_{dest.name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    save_actor_tensors(tmp / ACTOR, tensors)
    with_buffer = replay_buffer and getattr(model, "replay_buffer", None) is not None
    save_training_state(model, vecnormalize, tmp / TRAINING_WEIGHTS, tmp / TRAINING_STATE,
                        tmp / REPLAY_BUFFER if with_buffer else None)
    write_json(tmp / POLICY_META, dict(meta, actor=spec, obs_normalization=normalization), end="\n")
    if in_place:
        (dest / POLICY_META).unlink(missing_ok=True)
        for name in (PICKLE_MODEL, PICKLE_VECNORMALIZE, PICKLE_REPLAY_BUFFER):  # a format-1 final policy's
            (dest / name).unlink(missing_ok=True)
        for name in POLICY_FILES:
            if (tmp / name).exists():
                os.replace(tmp / name, dest / name)
            elif name != POLICY_META:
                (dest / name).unlink(missing_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        return
    old = parent / f".old_{dest.name}_{os.getpid()}"
    if dest.exists():
        os.replace(dest, old)
    os.replace(tmp, dest)
    shutil.rmtree(old, ignore_errors=True)


__all__ = ["ACTOR", "BEST", "CHECKPOINTS", "PICKLE_MODEL", "PICKLE_REPLAY_BUFFER", "PICKLE_VECNORMALIZE",
           "POLICY_FILES", "POLICY_FORMAT", "POLICY_META", "REPLAY_BUFFER", "TRAINING_STATE", "TRAINING_WEIGHTS",
           "checkpoint_dir", "checkpoint_dirs", "latest_policy_dir", "pickle_files", "pickle_refusal",
           "read_policy_meta", "write_policy_dir"]
