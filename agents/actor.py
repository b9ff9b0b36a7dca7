"""A policy's deterministic actor and its observation normaliser, in the two forms a
:class:`agents.policy.PolicyController` flies.

- In memory, during training: :class:`SB3Actor` (the SB3 model's ``predict(x, deterministic=True)``)
  after the live ``VecNormalize.normalize_obs``.
- Saved: :func:`export_actor` takes the actor's tensors and layout out of an SB3 model (the file
  ``actor.pt``, a plain dict of tensors, and the ``actor`` table of ``policy.json``), and
  :meth:`ObsNormalizer.from_vecnormalize` the observation statistics (``obs_normalization`` in
  policy.json, JSON numbers: float64 round-trips exactly); :meth:`TorchActor.load` and
  :meth:`ObsNormalizer.from_json` rebuild them as plain ``nn.Linear`` + activation modules and
  numpy, without SB3 and without unpickling anything (``torch.load(..., weights_only=True)``).

The rebuilt actor repeats SB3's arithmetic operation for operation, so its actions are the SB3
model's to the bit: PPO ``clip(action_net(policy_net(x)), low, high)``; SAC
``unscale(tanh(mu(latent_pi(x))))`` with SB3's ``low + 0.5 (a + 1) (high - low)`` (and, with gSDE,
the ``Hardtanh`` SB3 puts after ``mu``); a mirror-symmetric PPO actor (:mod:`agents.mirror`,
``mirror_signs`` in the table) takes ``(policy_net(x) - policy_net(M x)) / 2`` as its latent. torch
is imported only when an actor is exported or rebuilt.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import ALGOS, ConfigError

# the torch.nn class name of each activation of agents.config.ACTIVATIONS (built with its defaults, as SB3 does)
_ACTIVATION_CLASSES = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
# where the actor's modules sit in the SB3 policy's state dict: (body, head)
_SB3_PREFIXES = {"ppo": ("mlp_extractor.policy_net", "action_net"), "sac": ("actor.latent_pi", "actor.mu")}


def set_torch_threads(n: int) -> None:
    """torch's (process-wide) intra-op threads, set after numba's threading layer has started:
    numba's OpenMP layer sets the OpenMP thread count that torch shares when it starts (at the
    first parallel batch), so a count set before that is silently undone (a run that set 1 thread
    flew with 2 after its first evaluation, and two such runs on two cores slowed 8x)."""
    import torch

    from rocket_env.threads import num_threads

    num_threads()  # starts numba's threading layer now
    torch.set_num_threads(int(n))


def activation_class(name: str) -> Any:
    """The ``torch.nn`` module class of an activation name (``tanh``, ``relu``, ``elu``, ``leaky_relu``)."""
    import torch.nn as nn

    if name not in _ACTIVATION_CLASSES:
        raise ConfigError(f"activation = {name!r}; allowed: {', '.join(_ACTIVATION_CLASSES)}")
    return getattr(nn, _ACTIVATION_CLASSES[name])


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:300]}{'...' if len(text) > 300 else ''}"


# --- the observation normaliser ----------------------------------------------------------------------


@dataclass(frozen=True)
class ObsNormalizer:
    """SB3 ``VecNormalize.normalize_obs`` with frozen statistics, in numpy:
    ``clip((x - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` as float32 (``norm_obs`` False:
    ``x`` unchanged)."""

    norm_obs: bool
    mean: np.ndarray  # float64 (obs_dim,)
    var: np.ndarray  # float64 (obs_dim,)
    epsilon: float
    clip_obs: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if not self.norm_obs:
            return x
        return np.clip((x - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs,
                       self.clip_obs).astype(np.float32)

    @classmethod
    def from_vecnormalize(cls, vecnormalize: Any) -> ObsNormalizer:
        """The current observation statistics of an SB3 ``VecNormalize`` (a Box observation space)."""
        rms = vecnormalize.obs_rms
        if isinstance(rms, Mapping):
            raise ValueError("VecNormalize with a Dict observation space: a policy folder holds one Box observation")
        return cls(norm_obs=bool(vecnormalize.norm_obs), mean=np.array(rms.mean, dtype=np.float64),
                   var=np.array(rms.var, dtype=np.float64), epsilon=float(vecnormalize.epsilon),
                   clip_obs=float(vecnormalize.clip_obs))

    def to_json(self) -> dict[str, Any]:
        """The ``obs_normalization`` table of policy.json."""
        return {"norm_obs": self.norm_obs, "mean": self.mean.tolist(), "var": self.var.tolist(),
                "epsilon": self.epsilon, "clip_obs": self.clip_obs}

    @classmethod
    def from_json(cls, doc: Any, where: str, obs_dim: int) -> ObsNormalizer:
        """Rebuild from policy.json's ``obs_normalization`` table (``where``: the file, for errors)."""
        if not isinstance(doc, Mapping):
            raise ConfigError(f"{where}: obs_normalization = {doc!r}; allowed: a table with norm_obs, mean, var, "
                              "epsilon, clip_obs")
        missing = [k for k in ("norm_obs", "mean", "var", "epsilon", "clip_obs") if k not in doc]
        if missing:
            raise ConfigError(f"{where}: obs_normalization lacks {', '.join(missing)}")
        if not isinstance(doc["norm_obs"], bool):
            raise ConfigError(f"{where}: obs_normalization.norm_obs = {doc['norm_obs']!r}; allowed: true or false")
        arrays = {}
        for key in ("mean", "var"):
            v = doc[key]
            ok = (isinstance(v, list) and len(v) == obs_dim
                  and all(isinstance(e, int | float) and not isinstance(e, bool) and math.isfinite(e) for e in v))
            if not ok or (key == "var" and min(v, default=0.0) < 0.0):
                raise ConfigError(f"{where}: obs_normalization.{key} = {_short(v)}; allowed: {obs_dim} finite numbers"
                                  + (" >= 0" if key == "var" else ""))
            arrays[key] = np.array(v, dtype=np.float64)
        scalars = {}
        for key in ("epsilon", "clip_obs"):
            v = doc[key]
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{where}: obs_normalization.{key} = {v!r}; allowed: a finite number > 0")
            scalars[key] = float(v)
        return cls(norm_obs=doc["norm_obs"], mean=arrays["mean"], var=arrays["var"], **scalars)


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


# --- the actor ---------------------------------------------------------------------------------------


class SB3Actor:
    """An in-memory SB3 model's deterministic actions: ``model.predict(x, deterministic=True)``
    (actions clipped to, or for SAC scaled to, the action space, as SB3 does)."""

    def __init__(self, model: Any):
        self.model = model
        self.obs_dim = int(model.observation_space.shape[0])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        a, _ = self.model.predict(x, deterministic=True)
        return np.asarray(a, dtype=np.float32)


def export_actor(model: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The deterministic actor of an SB3 PPO or SAC ``MlpPolicy`` model: its layout (policy.json's
    ``actor`` table: obs_dim, action_dim, hidden layer sizes, activation, action bounds and, for
    SAC with gSDE, ``mean_clip``) and its tensors (CPU copies, under SB3's state-dict names), for
    :meth:`TorchActor.load`. Any other structure is a ValueError (it would not rebuild exactly)."""
    import torch.nn as nn

    algo = type(model).__name__.lower()
    if algo not in _SB3_PREFIXES:
        raise ValueError(f"export_actor: a {type(model).__name__} model; allowed: PPO, SAC")
    policy = model.policy
    obs_space, act_space = model.observation_space, model.action_space
    if len(obs_space.shape) != 1 or len(act_space.shape) != 1:
        raise ValueError(f"export_actor: observation shape {obs_space.shape}, action shape {act_space.shape}; "
                         "allowed: 1-D boxes")
    mirror_signs = None
    if algo == "ppo":
        extractor, body, head = policy.pi_features_extractor, policy.mlp_extractor.policy_net, policy.action_net
        if policy.squash_output:
            raise ValueError("export_actor: a PPO policy with squash_output; allowed: the default (no squashing)")
        kind = type(policy.mlp_extractor).__name__
        if kind not in ("MlpExtractor", "MirrorMlpExtractor"):
            raise ValueError(f"export_actor: mlp_extractor {kind}; allowed: MlpExtractor, MirrorMlpExtractor")
        if kind == "MirrorMlpExtractor":  # agents.mirror: the odd actor latent
            mirror_signs = [float(v) for v in policy.mlp_extractor.signs.detach().cpu().tolist()]
    else:
        extractor, body, head = policy.actor.features_extractor, policy.actor.latent_pi, policy.actor.mu
    if type(extractor).__name__ != "FlattenExtractor":
        raise ValueError(f"export_actor: features extractor {type(extractor).__name__}; allowed: FlattenExtractor")
    hidden: list[int] = []
    activation: str | None = None
    modules = list(body)
    for i, m in enumerate(modules):
        if i % 2 == 0:
            if not isinstance(m, nn.Linear) or m.bias is None:
                raise ValueError(f"export_actor: layer {i} of the actor is {m!r}; allowed: nn.Linear with bias")
            hidden.append(int(m.out_features))
            continue
        name = next((n for n, c in _ACTIVATION_CLASSES.items() if type(m) is getattr(nn, c)
                     and (c != "LeakyReLU" or m.negative_slope == 0.01) and (c != "ELU" or m.alpha == 1.0)), None)
        if name is None or activation not in (None, name):
            raise ValueError(f"export_actor: layer {i} of the actor is {m!r}; allowed: one of "
                             f"{', '.join(_ACTIVATION_CLASSES)} (the same after every layer, default settings)")
        activation = name
    if len(modules) % 2:
        raise ValueError("export_actor: the actor's last hidden layer has no activation")
    mean_clip = None
    if isinstance(head, nn.Sequential):  # SAC with gSDE: Linear + Hardtanh(-clip_mean, clip_mean)
        parts = list(head)
        if not (algo == "sac" and len(parts) == 2 and isinstance(parts[0], nn.Linear)
                and isinstance(parts[1], nn.Hardtanh) and parts[1].min_val == -parts[1].max_val):
            raise ValueError(f"export_actor: the action layer is {head!r}; allowed: nn.Linear (SAC with gSDE: "
                             "nn.Linear + a symmetric nn.Hardtanh)")
        mean_clip = float(parts[1].max_val)
        head = parts[0]
    if not isinstance(head, nn.Linear) or head.bias is None:
        raise ValueError(f"export_actor: the action layer is {head!r}; allowed: nn.Linear with bias")
    spec = {"obs_dim": int(obs_space.shape[0]), "action_dim": int(act_space.shape[0]), "hidden": hidden,
            "activation": activation, "mean_clip": mean_clip, "mirror_signs": mirror_signs,
            "action_low": np.asarray(act_space.low, dtype=np.float32).tolist(),
            "action_high": np.asarray(act_space.high, dtype=np.float32).tolist()}
    prefixes = _SB3_PREFIXES[algo]
    tensors = {k: v.detach().to("cpu").clone().contiguous() for k, v in policy.state_dict().items()
               if k.startswith(tuple(p + "." for p in prefixes))}
    _check_tensors(algo, spec, tensors, "export_actor")
    return spec, tensors


def _expected_shapes(algo: str, spec: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    body, head = _SB3_PREFIXES[algo]
    dims = [spec["obs_dim"], *spec["hidden"]]
    shapes: dict[str, tuple[int, ...]] = {}
    for j in range(len(spec["hidden"])):
        shapes[f"{body}.{2 * j}.weight"] = (dims[j + 1], dims[j])
        shapes[f"{body}.{2 * j}.bias"] = (dims[j + 1],)
    head_key = f"{head}.0" if spec.get("mean_clip") is not None else head
    shapes[f"{head_key}.weight"] = (spec["action_dim"], dims[-1])
    shapes[f"{head_key}.bias"] = (spec["action_dim"],)
    return shapes


def _check_tensors(algo: str, spec: Mapping[str, Any], tensors: Any, where: str) -> None:
    import torch

    if not isinstance(tensors, Mapping) or not all(isinstance(v, torch.Tensor) for v in tensors.values()):
        raise ConfigError(f"{where}: not a dict of tensors")
    expected = _expected_shapes(algo, spec)
    if set(tensors) != set(expected):
        missing, extra = sorted(set(expected) - set(tensors)), sorted(set(tensors) - set(expected))
        raise ConfigError(f"{where}: tensors {', '.join(extra) or '-'} unexpected, {', '.join(missing) or '-'} "
                          f"missing for the {algo} actor of policy.json (obs {spec['obs_dim']}, hidden "
                          f"{spec['hidden']}, actions {spec['action_dim']})")
    for k, shape in expected.items():
        t = tensors[k]
        if tuple(t.shape) != shape or t.dtype != torch.float32:
            raise ConfigError(f"{where}: {k} is {t.dtype} {tuple(t.shape)}; allowed: float32 {shape} (the actor of "
                              "policy.json)")


def _check_spec(spec: Any, where: str) -> dict[str, Any]:
    if not isinstance(spec, Mapping):
        raise ConfigError(f"{where}: actor = {_short(spec)}; allowed: a table with obs_dim, action_dim, hidden, "
                          "activation, action_low, action_high")
    missing = [k for k in ("obs_dim", "action_dim", "hidden", "activation", "action_low", "action_high")
               if k not in spec]
    if missing:
        raise ConfigError(f"{where}: actor lacks {', '.join(missing)}")
    for key in ("obs_dim", "action_dim"):
        if not (isinstance(spec[key], int) and not isinstance(spec[key], bool) and spec[key] >= 1):
            raise ConfigError(f"{where}: actor.{key} = {spec[key]!r}; allowed: an integer >= 1")
    hidden = spec["hidden"]
    if not (isinstance(hidden, list) and all(isinstance(h, int) and not isinstance(h, bool) and h >= 1
                                             for h in hidden)):
        raise ConfigError(f"{where}: actor.hidden = {_short(hidden)}; allowed: a list of layer sizes >= 1")
    act = spec["activation"]
    if not (act in _ACTIVATION_CLASSES or (act is None and not hidden)):
        raise ConfigError(f"{where}: actor.activation = {act!r}; allowed: {', '.join(_ACTIVATION_CLASSES)}")
    for key in ("action_low", "action_high"):
        v = spec[key]
        if not (isinstance(v, list) and len(v) == spec["action_dim"]
                and all(isinstance(e, int | float) and not isinstance(e, bool) and math.isfinite(e) for e in v)):
            raise ConfigError(f"{where}: actor.{key} = {_short(v)}; allowed: {spec['action_dim']} finite numbers")
    clip = spec.get("mean_clip")
    if clip is not None and not (isinstance(clip, int | float) and not isinstance(clip, bool) and math.isfinite(clip)
                                 and clip > 0):
        raise ConfigError(f"{where}: actor.mean_clip = {clip!r}; allowed: null or a finite number > 0")
    signs = spec.get("mirror_signs")
    if signs is not None and not (isinstance(signs, list) and len(signs) == spec["obs_dim"]
                                  and all(v in (1, -1) and not isinstance(v, bool) for v in signs)):
        raise ConfigError(f"{where}: actor.mirror_signs = {_short(signs)}; allowed: null or {spec['obs_dim']} values, "
                          "each 1 or -1")
    return dict(spec)


class TorchActor:
    """The deterministic actor rebuilt from policy.json's ``actor`` table and ``actor.pt``: SB3's
    layers (``nn.Linear`` + activation, in SB3's order) and SB3's output arithmetic (module docstring)."""

    def __init__(self, algo: str, spec: Mapping[str, Any], tensors: Mapping[str, Any], device: str = "cpu"):
        import torch
        import torch.nn as nn

        if algo not in ALGOS:
            raise ConfigError(f"algo = {algo!r}; allowed: {', '.join(ALGOS)}")
        self.algo = algo
        self.obs_dim = int(spec["obs_dim"])
        self.action_dim = int(spec["action_dim"])
        self.mean_clip = None if spec.get("mean_clip") is None else float(spec["mean_clip"])
        self.action_low = np.array(spec["action_low"], dtype=np.float32)
        self.action_high = np.array(spec["action_high"], dtype=np.float32)
        dims = [self.obs_dim, *spec["hidden"]]
        layers: list[nn.Module] = []
        for j in range(len(spec["hidden"])):
            layers += [nn.Linear(dims[j], dims[j + 1]), activation_class(spec["activation"])()]
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(dims[-1], self.action_dim)
        body_prefix, head_prefix = _SB3_PREFIXES[algo]
        head_key = f"{head_prefix}.0." if self.mean_clip is not None else f"{head_prefix}."
        with torch.no_grad():
            self.body.load_state_dict({k[len(body_prefix) + 1:]: v for k, v in tensors.items()
                                       if k.startswith(body_prefix + ".")}, strict=True)
            self.head.load_state_dict({k[len(head_key):]: v for k, v in tensors.items() if k.startswith(head_key)},
                                      strict=True)
        self.body.to(device).eval()
        self.head.to(device).eval()
        self.device = torch.device(device)
        signs = spec.get("mirror_signs")  # agents.mirror: latent (h(x) - h(M x)) / 2
        self.mirror = None if signs is None else torch.as_tensor(np.asarray(signs, dtype=np.float32), device=device)

    @classmethod
    def load(cls, path: str | Path, algo: Any, spec: Any, where: str, device: str = "cpu") -> TorchActor:
        """Rebuild from ``actor.pt`` (``torch.load(weights_only=True)``: tensors only, no code) and the
        ``actor`` table ``spec`` of policy.json (``where``, for errors)."""
        spec = _check_spec(spec, where)
        if algo not in ALGOS:
            raise ConfigError(f"{where}: algo = {algo!r}; allowed: {', '.join(ALGOS)}")
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"{p}: missing (a policy folder holds policy.json and actor.pt)")
        try:
            tensors = load_tensor_file(p, device)
        except Exception as exc:  # a truncated file, a pickle of anything but tensors, ...
            raise ConfigError(f"{p}: not a tensor file that torch.load(weights_only=True) reads ({_one_line(exc)})"
                              ) from None
        _check_tensors(algo, spec, tensors, str(p))
        return cls(algo, spec, tensors, device)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Actions (N, action_dim) float32 for normalised observations (N, obs_dim) float32."""
        import torch

        with torch.no_grad():
            features = torch.as_tensor(np.asarray(x), device=self.device).float()
            if self.mirror is None:
                latent = self.body(features)
            else:  # exactly agents.mirror.MirrorMlpExtractor.forward_actor
                latent = 0.5 * (self.body(features) - self.body(features * self.mirror))
            out = self.head(latent)
            if self.algo == "sac":
                if self.mean_clip is not None:
                    out = torch.nn.functional.hardtanh(out, -self.mean_clip, self.mean_clip)
                out = torch.tanh(out)
        a = out.cpu().numpy().reshape((-1, self.action_dim))
        if self.algo == "sac":  # SB3's unscale_action
            return self.action_low + (0.5 * (a + 1.0) * (self.action_high - self.action_low))
        return np.clip(a, self.action_low, self.action_high)


def load_tensor_file(path: str | Path, map_location: Any = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``: tensors and plain containers only, never code (a
    file naming anything else is refused with an ``UnpicklingError``)."""
    import torch

    with warnings.catch_warnings():  # torch warns of a foreign pickle's protocol before refusing it
        warnings.filterwarnings("ignore", message="Detected pickle protocol")
        return torch.load(Path(path), map_location=map_location, weights_only=True)


def save_actor_tensors(path: str | Path, tensors: Mapping[str, Any]) -> None:
    """Write ``actor.pt``: ``torch.save`` of a plain dict of tensors."""
    import torch

    torch.save(dict(tensors), Path(path))


__all__ = ["ObsNormalizer", "SB3Actor", "TorchActor", "activation_class", "export_actor", "load_tensor_file",
           "save_actor_tensors"]
