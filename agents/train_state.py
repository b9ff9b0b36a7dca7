"""A model's training state in files whose loading runs no code, for ``rocket-env train --resume``.

- ``training.pt``: ``{"params": model.get_parameters(), "pytorch_variables": {...}}``: the state
  dicts SB3 itself saves (policy and optimisers; SAC's entropy-coefficient optimiser) and SB3's
  other torch variables (``_get_torch_save_params``: SAC's ``log_ent_coef`` or
  ``ent_coef_tensor``), ``torch.save``-d and read back with ``torch.load(weights_only=True)``;
- ``training.json``: the model's counters (steps, updates, episodes, the progress fraction and the
  recent-episode buffers the log's means are taken over) and the ``VecNormalize`` running
  statistics (observation and return mean / var / count and the :mod:`agents.normalize` window,
  clip values, gamma, epsilon, norm flags), as JSON numbers (float64 round-trips exactly);
- ``replay_buffer.npz`` (SAC): the replay buffer's arrays, position and fill flag, read with
  ``np.load(allow_pickle=False)``.

:func:`restore_training_state` puts them into a model and a ``VecNormalize`` built afresh from the
run's config (the constructor call of a new run), which then train on as the saved ones would
have. This module imports SB3 (import it where SB3 is used).
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.save_util import recursive_getattr, recursive_setattr

from agents.actor import load_tensor_file
from agents.config import ConfigError
from agents.normalize import MirroredRunningMeanStd, WindowedRunningMeanStd
from rocket_env.jsonio import write_json

TRAINING_STATE_FORMAT = 1
# the model attributes a resumed run continues from (SB3 saves them in model.zip's data)
_COUNTERS = ("num_timesteps", "_n_updates", "_episode_num", "_current_progress_remaining")
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
_SCALAR_KINDS = "biuf"  # numpy scalars kept in the episode buffers: bool, int, uint, float


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:300]}{'...' if len(text) > 300 else ''}"


# --- JSON of the episode buffers' values (numpy scalars keep their dtype) ------------------------------


def _scalar_to_json(v: Any) -> Any:
    if isinstance(v, np.generic):
        if v.dtype.kind not in _SCALAR_KINDS:
            raise ValueError(f"episode info value {v!r}: allowed: numbers and bools")
        return {"dtype": v.dtype.name, "value": v.item()}
    if v is None or isinstance(v, bool | int | float | str):
        return v
    raise ValueError(f"episode info value of type {type(v).__name__}: allowed: numbers, bools, strings")


def _scalar_from_json(v: Any, where: str) -> Any:
    if isinstance(v, Mapping):
        try:
            dtype = np.dtype(str(v["dtype"]))
            if dtype.kind not in _SCALAR_KINDS:
                raise ValueError(dtype.name)
            return dtype.type(v["value"])
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ConfigError(f"{where}: episode info value {v!r} ({_one_line(exc)}); allowed: "
                              '{"dtype": a numpy number type, "value": a number}') from None
    if v is None or isinstance(v, bool | int | float | str):
        return v
    raise ConfigError(f"{where}: episode info value {v!r}; allowed: a number, bool, string or typed number")


def _buffer_to_json(buf: Any) -> list[Any] | None:
    if buf is None:
        return None
    return [{k: _scalar_to_json(x) for k, x in e.items()} if isinstance(e, Mapping) else _scalar_to_json(e)
            for e in buf]


def _buffer_from_json(doc: Any, maxlen: int, where: str) -> deque[Any] | None:
    if doc is None:
        return None
    if not isinstance(doc, list):
        raise ConfigError(f"{where}: an episode buffer is {type(doc).__name__}; allowed: a list or null")
    return deque(({str(k): _scalar_from_json(x, where) for k, x in e.items()} if isinstance(e, Mapping)
                  else _scalar_from_json(e, where) for e in doc), maxlen=maxlen)


# --- VecNormalize ------------------------------------------------------------------------------------


def _rms_to_json(rms: Any) -> dict[str, Any]:
    if isinstance(rms, Mapping) or not isinstance(rms, RunningMeanStd):
        raise ValueError(f"VecNormalize statistics of type {type(rms).__name__}; allowed: one RunningMeanStd "
                         "(a Box observation space)")
    window = rms.window if isinstance(rms, WindowedRunningMeanStd) and math.isfinite(rms.window) else None
    signs = np.where(rms.odd, -1.0, 1.0).tolist() if isinstance(rms, MirroredRunningMeanStd) else None
    return {"mean": np.asarray(rms.mean, dtype=np.float64).tolist(), "var": np.asarray(rms.var, dtype=np.float64)
            .tolist(), "shape": list(np.shape(rms.mean)), "count": float(rms.count), "window": window,
            "mirror_signs": signs}


def _rms_from_json(doc: Any, shape: tuple[int, ...], where: str, name: str) -> RunningMeanStd:
    if not isinstance(doc, Mapping) or not {"mean", "var", "count", "window"} <= set(doc):
        raise ConfigError(f"{where}: vecnormalize.{name} must be a table with mean, var, count, window")
    try:
        mean = np.array(doc["mean"], dtype=np.float64).reshape(shape)
        var = np.array(doc["var"], dtype=np.float64).reshape(shape)
        count = float(doc["count"])
        window = None if doc["window"] is None else float(doc["window"])
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: vecnormalize.{name} ({_one_line(exc)}); allowed: mean and var of shape "
                          f"{shape}, a count and a window (or null)") from None
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0) and math.isfinite(count)
            and count > 0 and (window is None or window > 0)):
        raise ConfigError(f"{where}: vecnormalize.{name}: mean, var, count or window out of range (finite, var >= 0, "
                          "count > 0, window > 0 or null)")
    signs = doc.get("mirror_signs")
    if signs is not None and not (isinstance(signs, list) and len(signs) == int(np.prod(shape))
                                  and all(v in (1, -1) and not isinstance(v, bool) for v in signs)):
        raise ConfigError(f"{where}: vecnormalize.{name}.mirror_signs = {signs!r}; allowed: null or one +1 / -1 per "
                          "feature")
    rms: RunningMeanStd
    if signs is not None:  # mirrored statistics (agents.normalize): the odd features stay centred on resume
        rms = MirroredRunningMeanStd(shape=shape, window=math.inf if window is None else window, signs=signs)
    elif window is None:
        rms = RunningMeanStd(shape=shape)
    else:
        rms = WindowedRunningMeanStd(shape=shape, window=window)
    rms.mean, rms.var, rms.count = mean, var, count
    return rms


def vecnormalize_state(vecnormalize: Any) -> dict[str, Any]:
    """The running statistics and settings of an SB3 ``VecNormalize`` as JSON data."""
    return {"norm_obs": bool(vecnormalize.norm_obs), "norm_reward": bool(vecnormalize.norm_reward),
            "clip_obs": float(vecnormalize.clip_obs), "clip_reward": float(vecnormalize.clip_reward),
            "gamma": float(vecnormalize.gamma), "epsilon": float(vecnormalize.epsilon),
            "obs_rms": _rms_to_json(vecnormalize.obs_rms) if vecnormalize.norm_obs else None,  # else SB3 has none
            "ret_rms": _rms_to_json(vecnormalize.ret_rms)}


def set_vecnormalize_state(vecnormalize: Any, doc: Any, where: str) -> None:
    """Put :func:`vecnormalize_state`'s data back into a ``VecNormalize`` (``where``: the file, for errors)."""
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{where}: vecnormalize = {doc!r}; allowed: a table")
    flags = {"norm_obs": bool, "norm_reward": bool, "clip_obs": float, "clip_reward": float, "gamma": float,
             "epsilon": float}
    for key, kind in flags.items():
        v = doc.get(key)
        ok = isinstance(v, bool) if kind is bool else (isinstance(v, int | float) and not isinstance(v, bool)
                                                       and math.isfinite(v) and v > 0)
        if not ok:
            raise ConfigError(f"{where}: vecnormalize.{key} = {v!r}; allowed: "
                              + ("true or false" if kind is bool else "a finite number > 0"))
    obs_shape = tuple(vecnormalize.observation_space.shape)
    if doc["norm_obs"] != bool(vecnormalize.norm_obs):
        raise ConfigError(f"{where}: vecnormalize.norm_obs = {doc['norm_obs']!r}, but the run's [normalize] obs = "
                          f"{bool(vecnormalize.norm_obs)!r}")
    obs_rms = _rms_from_json(doc.get("obs_rms"), obs_shape, where, "obs_rms") if doc["norm_obs"] else None
    ret_rms = _rms_from_json(doc.get("ret_rms"), (), where, "ret_rms")
    for key, kind in flags.items():
        setattr(vecnormalize, key, kind(doc[key]))
    if obs_rms is not None:
        vecnormalize.obs_rms = obs_rms
    vecnormalize.ret_rms = ret_rms


# --- save and restore --------------------------------------------------------------------------------


def save_training_state(model: Any, vecnormalize: Any, weights_path: Path, state_path: Path,
                        replay_buffer_path: Path | None = None) -> None:
    """Write ``training.pt``, ``training.json`` and, with ``replay_buffer_path``, the model's replay
    buffer (module docstring)."""
    import torch

    state_dicts, variables = model._get_torch_save_params()
    params = model.get_parameters()
    assert set(params) == set(state_dicts)
    pytorch_variables = {name: recursive_getattr(model, name).detach().clone() for name in variables}
    torch.save({"params": params, "pytorch_variables": pytorch_variables}, weights_path)
    doc: dict[str, Any] = {"format": TRAINING_STATE_FORMAT, "algo": type(model).__name__.lower()}
    doc.update({name.lstrip("_"): getattr(model, name) for name in _COUNTERS})
    doc["ep_info_buffer"] = _buffer_to_json(model.ep_info_buffer)
    doc["ep_success_buffer"] = _buffer_to_json(model.ep_success_buffer)
    doc["vecnormalize"] = None if vecnormalize is None else vecnormalize_state(vecnormalize)
    write_json(state_path, doc, end="\n")
    if replay_buffer_path is not None:
        rb = model.replay_buffer
        arrays = {name: getattr(rb, name) for name in _BUFFER_ARRAYS if getattr(rb, name, None) is not None}
        with open(replay_buffer_path, "wb") as fh:
            np.savez(fh, **arrays, pos=np.asarray(rb.pos, dtype=np.int64), full=np.asarray(rb.full, dtype=bool))


def read_training_state(state_path: Path) -> dict[str, Any]:
    """``training.json`` (one-line errors for a missing or broken file)."""
    try:
        doc = json.loads(Path(state_path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{state_path}: missing (a resumable policy folder holds training.pt and training.json)"
                          ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{state_path}: not readable JSON ({_one_line(exc)})") from None
    if not isinstance(doc, dict) or doc.get("format") != TRAINING_STATE_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else doc
        raise ConfigError(f"{state_path}: format = {got!r}; allowed: {TRAINING_STATE_FORMAT}")
    return doc


def restore_training_state(model: Any, vecnormalize: Any, weights_path: Path, state_path: Path,
                           replay_buffer_path: Path | None = None) -> None:
    """Load what :func:`save_training_state` wrote into ``model`` (built with the run's own
    constructor call) and its ``VecNormalize``: ``set_parameters(exact_match=True)``, SB3's torch
    variables (set through ``.data``, as SB3's ``load`` does, so the optimisers keep them), the
    counters and episode buffers, the normalisation statistics and, when given, the replay buffer."""
    import torch

    doc = read_training_state(state_path)
    algo = type(model).__name__.lower()
    if doc.get("algo") != algo:
        raise ConfigError(f"{state_path}: algo = {doc.get('algo')!r}, but the run trains {algo!r}")
    for name in _COUNTERS:
        v, key = doc.get(name.lstrip("_")), name.lstrip("_")
        if key == "current_progress_remaining":
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise ConfigError(f"{state_path}: {key} = {v!r}; allowed: a finite number")
        elif not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
            raise ConfigError(f"{state_path}: {key} = {v!r}; allowed: an integer >= 0")
    try:
        blob = load_tensor_file(weights_path, model.device)
    except FileNotFoundError:
        raise ConfigError(f"{weights_path}: missing (a resumable policy folder holds training.pt and "
                          "training.json)") from None
    except Exception as exc:  # truncated, or a pickle of more than tensors and plain data
        raise ConfigError(f"{weights_path}: not a file that torch.load(weights_only=True) reads ({_one_line(exc)})"
                          ) from None
    state_dicts, variables = model._get_torch_save_params()
    if not (isinstance(blob, dict) and isinstance(blob.get("params"), dict)
            and isinstance(blob.get("pytorch_variables"), dict)):
        raise ConfigError(f"{weights_path}: not a dict with params and pytorch_variables")
    params, pytorch_variables = blob["params"], blob["pytorch_variables"]
    if set(params) != set(state_dicts) or set(pytorch_variables) != set(variables):
        raise ConfigError(f"{weights_path}: holds {sorted(params)} and {sorted(pytorch_variables)}; the {algo} model "
                          f"needs {sorted(state_dicts)} and {sorted(variables)}")
    try:
        model.set_parameters(params, exact_match=True, device=model.device)
        for name, value in pytorch_variables.items():
            target = recursive_getattr(model, name)
            if not isinstance(value, torch.Tensor) or value.shape != target.shape or value.dtype != target.dtype:
                raise ValueError(f"{name} is {value!r}; allowed: a {target.dtype} tensor of shape "
                                 f"{tuple(target.shape)}")
            recursive_setattr(model, f"{name}.data", value.data)
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{weights_path}: does not fit the run's {algo} model ({_one_line(exc)})") from None
    if model.use_sde:  # as SB3's load: a fresh exploration matrix on the loaded log_std
        model.policy.reset_noise()
    model.num_timesteps = int(doc["num_timesteps"])
    model._n_updates = int(doc["n_updates"])
    model._episode_num = int(doc["episode_num"])
    model._current_progress_remaining = float(doc["current_progress_remaining"])
    model.ep_info_buffer = _buffer_from_json(doc.get("ep_info_buffer"), model._stats_window_size, str(state_path))
    model.ep_success_buffer = _buffer_from_json(doc.get("ep_success_buffer"), model._stats_window_size,
                                                str(state_path))
    if vecnormalize is not None:
        if doc.get("vecnormalize") is None:
            raise ConfigError(f"{state_path}: no vecnormalize statistics, but the run normalises (VecNormalize)")
        set_vecnormalize_state(vecnormalize, doc["vecnormalize"], str(state_path))
    if replay_buffer_path is not None:
        load_replay_buffer(model, replay_buffer_path)


def load_replay_buffer(model: Any, path: Path) -> None:
    """Fill the model's replay buffer from ``replay_buffer.npz`` (``np.load(allow_pickle=False)``);
    every array must have the shape and dtype of the model's own buffer."""
    rb = model.replay_buffer
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # truncated, not an npz, object arrays (refused without pickle), ...
        raise ConfigError(f"{path}: not a readable npz file of plain arrays ({_one_line(exc)})") from None
    names = [n for n in _BUFFER_ARRAYS if getattr(rb, n, None) is not None]
    if set(data) != {*names, "pos", "full"}:
        raise ConfigError(f"{path}: holds {sorted(data)}; allowed: {sorted([*names, 'pos', 'full'])}")
    for n in names:
        own = getattr(rb, n)
        if data[n].shape != own.shape or data[n].dtype != own.dtype:
            raise ConfigError(f"{path}: {n} is {data[n].dtype} {data[n].shape}; the run's buffer holds {own.dtype} "
                              f"{own.shape}")
    pos, full = data["pos"], data["full"]
    if pos.shape != () or pos.dtype.kind not in "iu" or not 0 <= int(pos) < rb.buffer_size or full.shape != () \
            or full.dtype != bool:
        raise ConfigError(f"{path}: pos = {pos!r}, full = {full!r}; allowed: 0 <= pos < {rb.buffer_size}, a bool")
    for n in names:
        setattr(rb, n, np.array(data[n]))
    rb.pos, rb.full = int(pos), bool(full)


__all__ = ["TRAINING_STATE_FORMAT", "load_replay_buffer", "read_training_state", "restore_training_state",
           "save_training_state", "set_vecnormalize_state", "vecnormalize_state"]
