"""Run folders and saved policies: where ``rocket-env train`` puts what, and how a saved policy is found.

A run folder (:mod:`agents.train` writes it, :class:`agents.policy.PolicyController` reads it)::

    config.json, config.toml      the merged config
    progress.csv, eval.csv        the logs
    checkpoints/step_NNNNNNNNNN/  a policy folder every checkpoint_every steps
    best/                         the policy folder with the lowest evaluation mean cost so far
    model.zip, vecnormalize.pkl, policy.json     the final policy (the run folder is a policy folder too)

A policy folder holds ``model.zip`` (the SB3 model), ``vecnormalize.pkl`` (the observation
statistics), ``policy.json`` (what :class:`~agents.policy.PolicyController` needs: algo, env,
max_angle_rad, num_timesteps, ...) and, for SAC, ``replay_buffer.pkl``. A ``policy.json`` always
names a complete model: every folder is written elsewhere first (:func:`write_policy_dir`).
This module imports neither torch nor SB3.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from agents.config import ConfigError
from rocket_env.jsonio import write_json

POLICY_FORMAT = 1  # the version of policy.json's layout
CHECKPOINTS = "checkpoints"
BEST = "best"
MODEL, VECNORMALIZE, REPLAY_BUFFER, POLICY_META = "model.zip", "vecnormalize.pkl", "replay_buffer.pkl", "policy.json"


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
    """The ``policy.json`` of a policy folder."""
    return json.loads((Path(policy_dir) / POLICY_META).read_text())


def latest_policy_dir(run_dir: str | Path) -> Path:
    """The newest complete policy of a run: the final one if the run finished after its newest
    checkpoint, else the newest checkpoint."""
    d = Path(run_dir)
    candidates = checkpoint_dirs(d)
    if (d / POLICY_META).is_file():
        candidates.append(d)
    if not candidates:
        raise ConfigError(f"{d}: no saved policy (no {MODEL} + {POLICY_META}, no finished checkpoint in "
                          f"{CHECKPOINTS}/)")
    return max(candidates, key=lambda p: (read_policy_meta(p)["num_timesteps"], p == d))


def write_policy_dir(dest: Path, model: Any, vecnormalize: Any, meta: dict[str, Any],
                     replay_buffer: bool = False, in_place: bool = False) -> None:
    """Save model + VecNormalize + policy.json into ``dest`` atomically: written to a temporary
    folder, then renamed over ``dest``; ``in_place`` (the final policy, in the run folder itself)
    moves file by file instead, policy.json last, so a policy.json always names a complete model.

    Parameters
    ----------
    dest : the policy folder
    model : the SB3 model (``save``, and ``save_replay_buffer`` when ``replay_buffer``)
    vecnormalize : its ``VecNormalize`` wrapper, or None
    meta : the content of policy.json
    replay_buffer : also save the model's replay buffer (SAC)
    in_place : ``dest`` is a run folder holding other files (see above)
    """
    dest.mkdir(parents=True, exist_ok=True) if in_place else dest.parent.mkdir(parents=True, exist_ok=True)
    parent = dest if in_place else dest.parent
    tmp = parent / f".tmp_{dest.name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    model.save(tmp / MODEL)
    if vecnormalize is not None:
        vecnormalize.save(str(tmp / VECNORMALIZE))
    if replay_buffer and hasattr(model, "save_replay_buffer"):
        model.save_replay_buffer(tmp / REPLAY_BUFFER)
    write_json(tmp / POLICY_META, meta, end="\n")
    if in_place:
        (dest / POLICY_META).unlink(missing_ok=True)
        for name in (MODEL, VECNORMALIZE, REPLAY_BUFFER, POLICY_META):
            if (tmp / name).exists():
                os.replace(tmp / name, dest / name)
        shutil.rmtree(tmp, ignore_errors=True)
        return
    old = parent / f".old_{dest.name}_{os.getpid()}"
    if dest.exists():
        os.replace(dest, old)
    os.replace(tmp, dest)
    shutil.rmtree(old, ignore_errors=True)


__all__ = ["BEST", "CHECKPOINTS", "MODEL", "POLICY_FORMAT", "POLICY_META", "REPLAY_BUFFER", "VECNORMALIZE",
           "checkpoint_dir", "checkpoint_dirs", "latest_policy_dir", "read_policy_meta", "write_policy_dir"]
