"""Normalisation statistics that forget, for ``[normalize] window = N``.

SB3's ``VecNormalize`` keeps running statistics over the whole run, so the first, failing
episodes of a training run (tumbling rockets: attitude errors of radians, returns of -100) set the
observation and return scales for good: later, a good flight's errors of hundredths of a radian
reach the network as tiny inputs. With a window the running count is capped at N samples before
every update, so old samples fade with a time constant of about N samples. (Imports SB3: import
this module only where SB3 is used.)
"""

from __future__ import annotations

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
