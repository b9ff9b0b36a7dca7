"""The training callbacks of :func:`agents.train.train`, in stable-baselines3's style, combined with
SB3's ``CallbackList``.

SB3's own ``CheckpointCallback`` and ``EvalCallback`` do not fit a run folder: they fire every N
``env.step()`` calls, in the middle of a rollout (a checkpoint there holds the weights of the
previous update with a step counter of the next one), save SB3's file names, and ``EvalCallback``
scores the SB3 reward on a gymnasium env. The run folder needs policy folders
(:mod:`agents.run_dir`) and the shared cost on fixed seeds through the rollout harness, taken at a
rollout start, right after an update, where the model and the step counter agree. So:

- :class:`PolicyCheckpointCallback`: a policy folder ``checkpoints/step_N`` every N steps;
- :class:`CostEvalCallback`: the mean cost and failure rate on the eval seeds every N steps, a row
  of ``eval.csv``, and on a new best its ``callback_on_new_best`` (as SB3's ``EvalCallback``);
- :class:`SaveBestPolicyCallback`: that callback, the policy folder ``best/``;
- :class:`EpisodeCostCallback`: the training episodes' mean cost and failure rate in the log;
- :class:`ProgressCallback`: the run's progress (a bar on a terminal, plain lines in a log).

This module imports SB3; :mod:`agents.train` imports it only when a run starts.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, EventCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

from agents.run_dir import BEST, PICKLE_REPLAY_BUFFER, REPLAY_BUFFER, checkpoint_dir, checkpoint_dirs, write_policy_dir

PolicyMeta = Callable[[Any], dict[str, Any]]  # model -> the policy.json of its current state
EVAL_CSV_HEADER = ["total_timesteps", "mean_cost", "failure_rate", "wall_s", "episodes"]


class PolicyCheckpointCallback(BaseCallback):
    """Save a policy folder ``checkpoints/step_N`` at the first rollout start ``every_steps`` env
    steps or more after the previous one (``replay_buffer``: SAC's buffer too, kept in the newest
    checkpoint only, it is large)."""

    def __init__(self, run_dir: Path, every_steps: int, policy_meta: PolicyMeta, replay_buffer: bool = False):
        super().__init__()
        self.run_dir = Path(run_dir)
        self.every_steps = int(every_steps)
        self.policy_meta = policy_meta
        self.replay_buffer = replay_buffer
        self.last_steps = 0

    def _on_training_start(self) -> None:
        self.last_steps = self.model.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.every_steps and self.model.num_timesteps - self.last_steps >= self.every_steps:
            self.checkpoint()

    def _on_step(self) -> bool:
        return True

    def checkpoint(self) -> None:
        """Save the policy folder of the current step now."""
        n = self.model.num_timesteps
        write_policy_dir(checkpoint_dir(self.run_dir, n), self.model, self.model.get_vec_normalize_env(),
                         self.policy_meta(self.model), replay_buffer=self.replay_buffer)
        if self.replay_buffer:
            for older in checkpoint_dirs(self.run_dir)[:-1]:
                (older / REPLAY_BUFFER).unlink(missing_ok=True)
                (older / PICKLE_REPLAY_BUFFER).unlink(missing_ok=True)  # a checkpoint of the old format
        self.last_steps = n


class CostEvalCallback(EventCallback):
    """Fly the policy deterministically on ``eval_task`` x ``eval_seeds`` (the rollout harness and
    the shared cost), or on the tuning episodes of the scenario set ``scenarios`` (their weighted
    score: the tuners' objective, never a validation episode), at the first rollout start
    ``every_steps`` env steps or more after the previous evaluation; log ``eval/mean_cost`` and
    ``eval/failure_rate``, append a row to ``eval_csv`` and, when the mean cost is below
    ``best_mean_cost``, trigger ``callback_on_new_best`` (``self.best_eval`` then holds
    num_timesteps, mean_cost, failure_rate).

    ``policy_factory(model, meta)`` makes the flown controller (default: :class:`agents.policy.PolicyController`).
    """

    def __init__(self, eval_task: Any, eval_seeds: Sequence[int], every_steps: int, eval_csv: Path,
                 policy_meta: PolicyMeta, callback_on_new_best: BaseCallback | None = None,
                 best_mean_cost: float = float("inf"), scenarios: Any = None,
                 policy_factory: Callable[[Any, dict[str, Any]], Any] | None = None):
        super().__init__(callback_on_new_best)
        self.eval_task = eval_task
        self.scenarios = scenarios
        self.policy_factory = policy_factory
        self.eval_seeds = list(eval_seeds) if scenarios is None else scenarios.seeds("tune")
        self.every_steps = int(every_steps)
        self.eval_csv = Path(eval_csv)
        self.policy_meta = policy_meta
        self.best_mean_cost = float(best_mean_cost)
        self.best_eval: dict[str, float] | None = None
        self.last_steps = 0

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self.last_steps = self.model.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.every_steps and self.model.num_timesteps - self.last_steps >= self.every_steps:
            self.evaluate()

    def evaluate(self) -> None:
        """Evaluate the current policy now (see the class docstring)."""
        from agents.policy import PolicyController
        from rocket_env.envs.rollout import rollout

        n = self.model.num_timesteps
        meta = self.policy_meta(self.model)
        if self.policy_factory is not None:
            pc = self.policy_factory(self.model, meta)
        else:
            pc = PolicyController(self.model, self.model.get_vec_normalize_env(), meta["max_angle_rad"], meta)
        if self.scenarios is not None:
            from agents.evaluate import evaluate_controller

            res = evaluate_controller(pc, self.scenarios, split="tune")
            mean_cost, fail = float(res["mean_cost"]), float(res["failure_rate"])
        else:
            ro = rollout(self.eval_task, pc, self.eval_seeds)
            mean_cost = float(ro.episode_cost.mean())
            fail = float(ro.failed.mean())
        self.logger.record("eval/mean_cost", mean_cost)
        self.logger.record("eval/failure_rate", fail)
        new = not self.eval_csv.is_file()
        with open(self.eval_csv, "a", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            if new:
                w.writerow(EVAL_CSV_HEADER)
            w.writerow([n, f"{mean_cost:.6g}", f"{fail:.6g}", f"{meta['wall_s']:.1f}", len(self.eval_seeds)])
        if mean_cost < self.best_mean_cost:
            self.best_mean_cost = mean_cost
            self.best_eval = {"num_timesteps": n, "mean_cost": mean_cost, "failure_rate": fail}
            self._on_event()
        self.last_steps = n


class SaveBestPolicyCallback(BaseCallback):
    """The ``callback_on_new_best`` of :class:`CostEvalCallback`: save the policy folder ``best/``
    (its policy.json adds the evaluation, ``eval``)."""

    def __init__(self, run_dir: Path, policy_meta: PolicyMeta):
        super().__init__()
        self.run_dir = Path(run_dir)
        self.policy_meta = policy_meta

    def _on_step(self) -> bool:
        assert isinstance(self.parent, CostEvalCallback)  # SB3 sets parent to the eval callback that calls us
        write_policy_dir(self.run_dir / BEST, self.model, self.model.get_vec_normalize_env(),
                         dict(self.policy_meta(self.model), eval=self.parent.best_eval))
        return True


class EpisodeCostCallback(BaseCallback):
    """Log the mean shared cost (``train/episode_cost``) and failure rate (``train/failure_rate``) of
    the training episodes that ended during each rollout (the env's ``episode_cost`` and
    ``failure`` infos)."""

    def __init__(self) -> None:
        super().__init__()
        self.costs: list[float] = []
        self.failed: list[bool] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            if "episode_cost" in info:
                self.costs.append(info["episode_cost"])
                self.failed.append(bool(info["failure"]))
        return True

    def _on_rollout_end(self) -> None:
        if self.costs:
            self.logger.record("train/episode_cost", sum(self.costs) / len(self.costs))
            self.logger.record("train/failure_rate", sum(self.failed) / len(self.failed))
            self.costs, self.failed = [], []


def rounded_total_timesteps(model: Any, total_timesteps: int) -> int:
    """The step count at which SB3's ``learn`` stops: it collects whole rollouts until
    ``num_timesteps`` reaches ``total_timesteps``, so the run ends at the next multiple of the
    rollout past the model's current count: ``n_steps x n_envs`` for an on-policy algorithm (PPO,
    A2C), ``train_freq x n_envs`` for an off-policy one (SAC, TD3) whose ``train_freq`` counts
    steps; ``total_timesteps`` itself when the rollout is counted in episodes or the algorithm is
    neither."""
    n_envs = int(getattr(model, "n_envs", 1) or 1)
    rollout = 0
    if isinstance(model, OnPolicyAlgorithm):
        rollout = int(model.n_steps) * n_envs
    elif isinstance(model, OffPolicyAlgorithm):  # its n_steps is the n-step return, not the rollout
        freq = model.train_freq
        if isinstance(freq, TrainFreq) and freq.unit == TrainFrequencyUnit.STEP:
            rollout = int(freq.frequency) * n_envs
    start = int(model.num_timesteps)
    if rollout <= 0 or total_timesteps <= start:
        return int(total_timesteps)
    return start + -(-(int(total_timesteps) - start) // rollout) * rollout


class ProgressCallback(BaseCallback):
    """The run's progress through :class:`rocket_env.progress.Progress`: a bar on a terminal, plain
    lines in a log; steps done of the steps the run will end at (a resumed run counts its earlier
    steps; SB3 rounds a run up to whole rollouts, :func:`rounded_total_timesteps`), and the rate of
    this call. The percentage is clamped at 100 % should SB3 still step past that."""

    def __init__(self, label: str = "train") -> None:
        super().__init__()
        self.label = label
        self.bar: Any = None
        self.start_steps = 0

    def _on_training_start(self) -> None:
        from rocket_env.progress import Progress

        # the run's total (counting a resumed run's steps), rounded up as SB3 will
        total = rounded_total_timesteps(self.model, int(self.locals["total_timesteps"]))
        self.start_steps = self.model.num_timesteps
        self.bar = Progress(total, self.label, every_pct=5.0, unit="steps")
        self.bar.update(self.start_steps)

    def _on_step(self) -> bool:
        if self.bar is not None:
            n = self.model.num_timesteps
            rate = (n - self.start_steps) / max(time.perf_counter() - self.bar.t0, 1e-9)
            self.bar.update(n, f"{rate:,.0f} steps/s")
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


def progress_callback() -> BaseCallback:
    """The training run's progress display (:class:`ProgressCallback`)."""
    return ProgressCallback()


__all__ = ["EVAL_CSV_HEADER", "CostEvalCallback", "EpisodeCostCallback", "PolicyCheckpointCallback",
           "ProgressCallback", "SaveBestPolicyCallback", "progress_callback",
           "rounded_total_timesteps"]
