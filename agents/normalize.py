"""Observation and return statistics: ones that forget (``[normalize] window = N``) and ones that
keep the pitch plane's mirror symmetry (``[policy] mirror``, :mod:`agents.mirror`).

SB3's ``VecNormalize`` keeps running statistics over the whole run, so the first, failing
episodes of a training run (tumbling rockets: attitude errors of radians, returns of -100) set the
observation and return scales for good: later, a good flight's errors of hundredths of a radian
reach the network as tiny inputs. With a window the running count is capped at N samples before
every update, so old samples fade with a time constant of about N samples. (Imports SB3: import
this module only where SB3 is used.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd


class WindowedRunningMeanStd(RunningMeanStd):
    """A ``RunningMeanStd`` whose count is capped at ``window`` (pickled with VecNormalize)."""

    def __init__(self, epsilon: float = 1e-4, shape: tuple[int, ...] = (), window: float = 1e6):
        super().__init__(epsilon=epsilon, shape=shape)
        if not window > 0:
            raise ValueError(f"window = {window!r}; allowed: a number of samples > 0")
        self.window = float(window)

    def update_from_moments(self, batch_mean: np.ndarray, batch_var: np.ndarray, batch_count: float) -> None:
        self.count = min(self.count, self.window)
        super().update_from_moments(batch_mean, batch_var, batch_count)

    def copy(self) -> WindowedRunningMeanStd:
        out = WindowedRunningMeanStd(shape=self.mean.shape, window=self.window)
        out.mean, out.var, out.count = self.mean.copy(), self.var.copy(), float(self.count)
        return out


def use_windowed_statistics(vecnormalize, window: int) -> None:
    """Replace a fresh VecNormalize's observation (when it normalises them: else SB3 keeps none) and
    return statistics by windowed ones."""
    if vecnormalize.norm_obs:
        vecnormalize.obs_rms = WindowedRunningMeanStd(shape=vecnormalize.obs_rms.mean.shape, window=window)
    vecnormalize.ret_rms = WindowedRunningMeanStd(shape=(), window=window)


class MirroredRunningMeanStd(WindowedRunningMeanStd):
    """Observation statistics of the data together with its mirror image: the odd features
    (``signs`` -1) keep a mean of exactly 0 and the variance E[x^2]; the others are as usual.
    ``window`` as in :class:`~agents.normalize.WindowedRunningMeanStd` (inf: no forgetting)."""

    def __init__(self, epsilon: float = 1e-4, shape: tuple[int, ...] = (), window: float = float("inf"),
                 signs: Sequence[float] = ()):
        super().__init__(epsilon=epsilon, shape=shape, window=window)
        self.odd = np.asarray(signs, dtype=np.float64) < 0.0
        if self.odd.shape != self.mean.shape:
            raise ValueError(f"mirror signs of shape {self.odd.shape}; allowed: {self.mean.shape}")

    def update_from_moments(self, batch_mean: np.ndarray, batch_var: np.ndarray, batch_count: float) -> None:
        # the moments of the batch and its mirror image: odd means cancel, their squares join the variance
        mean = np.where(self.odd, 0.0, batch_mean)
        var = np.where(self.odd, batch_var + np.square(batch_mean), batch_var)
        super().update_from_moments(mean, var, batch_count)

    def copy(self) -> MirroredRunningMeanStd:
        signs = np.where(self.odd, -1.0, 1.0).tolist()
        out = MirroredRunningMeanStd(shape=self.mean.shape, window=self.window, signs=signs)
        out.mean, out.var, out.count = self.mean.copy(), self.var.copy(), float(self.count)
        return out


def use_mirrored_statistics(vecnormalize: Any, signs: Sequence[float], window: int = 0) -> None:
    """Give a fresh VecNormalize mirrored observation statistics (and windowed return statistics
    when ``window`` > 0); without observation normalisation only the latter (raw observations
    keep the symmetry themselves)."""
    w = float(window) if window else math.inf
    if vecnormalize.norm_obs:
        vecnormalize.obs_rms = MirroredRunningMeanStd(shape=vecnormalize.obs_rms.mean.shape, window=w, signs=signs)
    if window:
        vecnormalize.ret_rms = WindowedRunningMeanStd(shape=(), window=w)


__all__ = ["MirroredRunningMeanStd", "WindowedRunningMeanStd", "use_mirrored_statistics", "use_windowed_statistics"]
