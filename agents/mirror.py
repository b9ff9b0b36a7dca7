"""Mirror-symmetric policies: the pitch plane's reflection symmetry built into the network.

Reflecting a flight about the vertical turns attitude, rate, setpoint, wind, misalignment and
command into their negatives (:data:`rocket_env.envs.core.OBS_MIRROR_SIGNS` says which
observation features change sign). A controller should then command the mirrored flight with
the mirrored commands; a PID does. A free network need not: trained where the wind blows from one
side, it learns to lean into the average wind and flies a leaning rocket in calm air. With
``[policy] mirror = true`` (PPO) the policy is odd by construction,

    mean action(x) = W (h(x) - h(M x)) / 2          (no bias; M flips the odd features)

so a mirrored observation gives exactly the negated action and a flight with every odd feature at
zero (calm air, no tilt, no misalignment) gets exactly zero: a residual policy then flies its base
controller's own flight. The observation statistics are those of the data and its mirror image
(:class:`agents.normalize.MirroredRunningMeanStd`: odd features scaled, never shifted), so the normalisation keeps the
symmetry. The value function is left free. (Imports torch and SB3.)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import MlpExtractor


class MirrorMlpExtractor(MlpExtractor):
    """SB3's ``MlpExtractor`` whose actor latent is odd: (h(x) - h(M x)) / 2, M = diag(``signs``)."""

    signs: th.Tensor  # a buffer: saved with the policy, moved with it

    def __init__(self, feature_dim: int, net_arch: Any, activation_fn: type[th.nn.Module], device: Any,
                 signs: Sequence[float]):
        super().__init__(feature_dim, net_arch=net_arch, activation_fn=activation_fn, device=device)
        signs_t = th.as_tensor(np.asarray(signs, dtype=np.float32))
        if signs_t.shape != (feature_dim,) or not bool(th.all(signs_t.abs() == 1.0)):
            raise ValueError(f"mirror signs {list(signs)}; allowed: {feature_dim} values, each +1 or -1")
        self.register_buffer("signs", signs_t.to(device))

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return 0.5 * (self.policy_net(features) - self.policy_net(features * self.signs))

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)


class MirrorActorCriticPolicy(ActorCriticPolicy):
    """PPO's MLP policy with an odd mean action (module docstring): the mirror extractor and an
    action layer without bias (held at zero, never trained)."""

    def __init__(self, *args: Any, mirror_signs: Sequence[float], **kwargs: Any):
        self.mirror_signs = [float(s) for s in mirror_signs]
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = MirrorMlpExtractor(self.features_dim, self.net_arch, self.activation_fn, self.device,
                                                self.mirror_signs)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        bias = cast(th.Tensor, self.action_net.bias)  # nn.Linear's bias, typed loosely by torch
        with th.no_grad():
            bias.zero_()
        bias.requires_grad_(False)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "mirror_signs": self.mirror_signs}


__all__ = ["MirrorActorCriticPolicy", "MirrorMlpExtractor"]
