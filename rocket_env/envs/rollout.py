"""Fly any :class:`~rocket_env.sim.Controller` through the env core on many episodes at once.

This is how tuners, LQR, RL evaluation and benchmarks score controllers by the one cost: rows of
one batch are episodes (scenario x seed, or candidate x scenario x seed), each reset exactly as a
scalar env reset with that row's seed and task would be, and flown until every row has ended.
The controller sees what a flight computer has: the sensed attitude and gyro, each row's own
setpoint, the clock, and the env's observation vector (for learned policies).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from gymnasium.utils import seeding

from rocket_env.backends import Backend, LocalBackend
from rocket_env.envs.core import (
    EP_COST,
    EP_FAILED,
    EP_SPK,
    EP_SPT,
    EP_SPV,
    EP_TERM,
    EP_TICK,
    L_ACT,
    L_ACTION,
    L_Q,
    L_SP,
    L_TH,
    LOG_ROWS,
    O_ERR,
    O_GYRO,
    O_SP,
    OUT_ACT,
    OUT_Q,
    OUT_SP,
    OUT_TH,
    RocketBatch,
)
from rocket_env.envs.cost import N_COST
from rocket_env.envs.metrics import episode_metrics, metrics_row, step_response_metrics
from rocket_env.envs.task import Task, check_compatible
from rocket_env.physics.params import P_DMAX
from rocket_env.sim import Controller, SensedState, compiled_law
from rocket_env.sim.laws import ControlLaw, raise_on_bad_commands
from rocket_env.sim.state import EVENT_NAMES


@dataclass
class Rollout:
    """Logs (N, T+1) at the flight-computer period from the reset (column 0) to each row's end;
    after its end a row repeats its last values. ``steps`` is each row's episode length."""

    task: Task
    t_s: np.ndarray  # (T+1,)
    theta_rad: np.ndarray
    q_rad_s: np.ndarray
    setpoint_rad: np.ndarray
    actuator_rad: np.ndarray  # true mount / fin angle
    action: np.ndarray  # the normalised command applied over the period that ends at column k
    steps: np.ndarray  # (N,)
    episode_cost: np.ndarray  # (N,)
    cost_components: np.ndarray  # (N, N_COST), summed over the episode
    failed: np.ndarray  # (N,) bool
    terminated: np.ndarray  # (N,) bool
    events: np.ndarray  # (N, N_EVENTS) s, -1 = none
    setpoint_program: np.ndarray  # (N, 3): kind code (0 zero, 1 step, 2 ramp), value, input time
    meta: dict = field(default_factory=dict)
    _metrics_cache: dict[str, np.ndarray] | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def n(self) -> int:
        return self.theta_rad.shape[0]

    def metrics(self, i: int) -> dict[str, float | bool]:
        """The standard figures of row ``i`` (:func:`rocket_env.envs.metrics.episode_metrics`): cost,
        failure, attitude RMSE, constraint violations, effort, the burn / post-burnout cost split and,
        for a step setpoint, overshoot, 10-90 % rise and 5 % settling time (NaN when they do not apply
        or the response never gets there). Every row's figures are worked out together on the first
        call and kept (a rollout is a result: its logs are not changed after it is flown)."""
        if not -self.n <= i < self.n:
            raise IndexError(f"Rollout.metrics: row {i} of {self.n}")
        return metrics_row(self.episode_metrics(), i)

    def all_metrics(self) -> list[dict[str, float | bool]]:
        """:meth:`metrics` of every row."""
        figures = self.episode_metrics()
        return [metrics_row(figures, i) for i in range(self.n)]

    def episode_metrics(self) -> dict[str, np.ndarray]:
        """:func:`rocket_env.envs.metrics.episode_metrics` of every row, (N,) arrays by name (computed
        once; the arrays are read-only)."""
        if self._metrics_cache is None:
            figures = episode_metrics(self)
            for v in figures.values():
                v.flags.writeable = False
            self._metrics_cache = figures
        return self._metrics_cache

    def event_times(self, i: int) -> dict[str, float]:
        return {name: float(self.events[i, k]) for k, name in enumerate(EVENT_NAMES) if self.events[i, k] >= 0.0}


ROLLOUT_CHUNK_ROWS = 4096  # rows flown per compiled call: bounds the memory of a large rollout


def rollout(
    task: Task,
    controller: Controller | None,
    seeds: Sequence[int],
    tasks: Sequence[Task] | None = None,
    parallel: bool | None = None,
    fused: bool | None = None,
    logs: bool = True,
    chunk_rows: int = ROLLOUT_CHUNK_ROWS,
    backend: Backend | None = None,
) -> Rollout:
    """Fly ``controller`` on ``len(seeds)`` episodes in one batch: row i is reset as a scalar env
    of ``tasks[i]`` (default ``task``) reset with ``seed=seeds[i]``.

    Parameters
    ----------
    task : the base task; ``tasks`` may differ from it in what is drawn (setpoint, wind,
        randomisation) but must share the rocket, the clock, the episode end, the sensors and the
        cost weights.
    controller : a :class:`~rocket_env.sim.Controller`, or None for a zero command. A built-in
        controller (the seed PID, the state feedback: one with ``compiled_law``) is flown inside
        the compiled kernel, every episode in one call per chunk with no Python per tick; any other
        goes through ``act`` tick by tick. The two paths give the same episodes.
    seeds : one reset seed per row.
    parallel : share rows over all cores (default: the compiled path always, the per-tick path
        from 64 rows).
    fused : None = the compiled path whenever the controller has one, False = always the per-tick
        path, True = require the compiled path.
    logs : keep the per-tick logs (``theta_rad`` ...); without them the rollout holds only the
        per-episode figures (cost, failure, events) and :meth:`Rollout.metrics` is unavailable.
    chunk_rows : rows per compiled call (memory bound); the per-tick path flies one batch.
    backend : where the compiled chunks fly (:mod:`rocket_env.backends`; default this process).
        A backend with several workers gets at least two chunks per worker. Every row's draws
        come from its own seed, so the episodes are the same whatever flies them.

    Returns
    -------
    Rollout
        The logs and per-episode figures, rows in the order of ``seeds``.
    """
    n = len(seeds)
    if n == 0:
        raise ValueError("rollout: no seeds given")
    row_tasks = list(tasks) if tasks is not None else [task] * n
    if len(row_tasks) != n:
        raise ValueError(f"rollout: {len(row_tasks)} tasks for {n} seeds")
    if not isinstance(chunk_rows, (int, np.integer)) or chunk_rows < 1:
        raise ValueError(f"rollout: chunk_rows = {chunk_rows!r}; allowed: an integer >= 1")
    for tk in {id(tk): tk for tk in row_tasks}.values():  # each distinct task once
        check_compatible(task, tk)
    max_ticks = int(max(tk.episode_ticks for tk in row_tasks))
    dt = task.controller_dt_s
    law = compiled_law(controller, n, np.arange(max_ticks) * dt, fused)
    if law is None:
        assert controller is not None  # compiled_law flies None as the zero law
        rngs = [seeding.np_random(int(s))[0] for s in seeds]
        return _rollout_per_tick(task, controller, row_tasks, rngs, max_ticks, parallel, logs, seeds)
    backend = backend if backend is not None else LocalBackend()
    rows = int(chunk_rows)
    if backend.workers > 1:  # enough chunks to keep every worker busy
        rows = max(1, min(rows, -(-n // (2 * backend.workers))))
    jobs = (RolloutChunk(task=task, tasks=row_tasks[c0:c0 + rows], seeds=[int(s) for s in seeds[c0:c0 + rows]],
                         law=law._replace(row_params=law.row_params[c0:c0 + rows], state=law.state[c0:c0 + rows]),
                         row0=c0, max_ticks=max_ticks, logs=logs, parallel=parallel is not False)
            for c0 in range(0, n, rows))
    figures: dict[str, list[np.ndarray]] = {k: [] for k in _EPISODE_FIGURES}
    chunk_logs: list[np.ndarray] = []
    for flown in backend.map(fly_chunk, jobs):
        for key, value in flown.figures.items():
            figures[key].append(value)
        if flown.logs is not None:
            chunk_logs.append(flown.logs)
    out = {k: np.concatenate(v) for k, v in figures.items()}
    k = int(np.max(out["steps"]))
    # (5, N, k+1): the rows of LOG_ROWS, each (N, k+1) contiguous
    log_arr = (np.ascontiguousarray(np.concatenate([lg[:, :, : k + 1] for lg in chunk_logs]).transpose(1, 0, 2))
               if logs else np.zeros((len(LOG_ROWS), n, 0)))
    return Rollout(
        task=task, t_s=np.arange(k + 1) * dt if logs else np.zeros(0), theta_rad=log_arr[L_TH],
        q_rad_s=log_arr[L_Q], setpoint_rad=log_arr[L_SP], actuator_rad=log_arr[L_ACT], action=log_arr[L_ACTION],
        meta={"seeds": [int(s) for s in seeds], "fused": True}, **out,
    )


class RolloutChunk(NamedTuple):
    """One compiled batch of a rollout: rows ``row0 ..`` with their tasks, seeds and law rows."""

    task: Task
    tasks: list[Task]
    seeds: list[int]
    law: ControlLaw
    row0: int
    max_ticks: int
    logs: bool
    parallel: bool


class FlownChunk(NamedTuple):
    """What a flown chunk sends back: the per-episode figures and (optionally) the logs."""

    figures: dict[str, np.ndarray]
    logs: np.ndarray | None


def fly_chunk(job: RolloutChunk) -> FlownChunk:
    """Fly one chunk of a rollout in one compiled call (picklable: a backend may run it elsewhere)."""
    batch = RocketBatch(job.task, len(job.seeds))
    rngs = [seeding.np_random(s)[0] for s in job.seeds]
    batch.reset_rows(np.arange(len(job.seeds)), rngs, job.tasks)
    law = job.law
    if not law.state.flags.writeable:  # a backend's transport may hand over read-only arrays: the law state is written
        law = law._replace(state=law.state.copy())
    flown = batch.fly(law, job.max_ticks, log=job.logs, parallel=job.parallel)
    raise_on_bad_commands(flown.bad_command_s, job.row0, rows="rows")
    return FlownChunk(figures=_episode_figures(batch), logs=flown.logs if job.logs else None)


_EPISODE_FIGURES = ("steps", "episode_cost", "cost_components", "failed", "terminated", "events", "setpoint_program")


def _episode_figures(batch: RocketBatch) -> dict[str, np.ndarray]:
    """The per-episode fields of a :class:`Rollout` from a batch whose rows have all ended (copies)."""
    ep = batch.ep
    return {"steps": ep[:, EP_TICK].astype(np.int64), "episode_cost": ep[:, EP_COST].copy(),
            "cost_components": batch.component_totals.copy(), "failed": ep[:, EP_FAILED] > 0.0,
            "terminated": ep[:, EP_TERM] > 0.0, "events": batch.events.copy(),
            "setpoint_program": ep[:, [EP_SPK, EP_SPV, EP_SPT]].copy()}


def _rollout_per_tick(task: Task, controller: Controller, row_tasks: list[Task], rngs: list[np.random.Generator],
                      max_ticks: int, parallel: bool | None, keep_logs: bool, seeds: Sequence[int]) -> Rollout:
    """The generic path: one batch, the controller's ``act`` called at every tick."""
    n = len(row_tasks)
    batch = RocketBatch(task, n, parallel=parallel)
    batch.reset_rows(np.arange(n), rngs, row_tasks)
    logs = np.zeros((5, n, max_ticks + 1))
    logs[:, :, 0] = _snapshot(batch)
    dmax = batch.params[:, P_DMAX]
    controller.reset(n)
    dt = task.controller_dt_s
    k = 0
    while k < max_ticks and not np.all(batch.done):
        active = ~batch.done
        t = k * dt
        k += 1
        obs = batch.obs64
        sp = obs[:, O_SP].copy()
        o = SensedState(t_s=t, theta_rad=sp - obs[:, O_ERR], q_rad_s=obs[:, O_GYRO].copy(),
                        actuator_rad=batch.out[:, OUT_ACT].copy(), active=active, setpoint_rad=sp,
                        features=batch.obs.copy())
        cmd = np.asarray(controller.act(o), dtype=np.float64).reshape(-1)
        if cmd.shape[0] != n:
            raise ValueError(f"controller returned {cmd.shape[0]} commands for {n} rockets")
        bad = active & ~np.isfinite(cmd)
        if np.any(bad):
            rows = np.flatnonzero(bad)
            raise ValueError(f"controller returned non-finite commands {cmd[rows[:5]].tolist()} for rows "
                             f"{rows[:10].tolist()} at t={t:g} s; commands must be finite angles in rad")
        a = np.where(active, cmd / dmax, 0.0)
        batch.step(np.ascontiguousarray(a))
        snap = _snapshot(batch)
        snap[4] = np.clip(a, -1.0, 1.0)
        logs[:, :, k] = np.where(active, snap, logs[:, :, k - 1])
    logs = logs[:, :, : k + 1] if keep_logs else logs[:, :, :0]
    return Rollout(
        task=task, t_s=np.arange(k + 1) * dt if keep_logs else np.zeros(0), theta_rad=logs[0], q_rad_s=logs[1],
        setpoint_rad=logs[2], actuator_rad=logs[3], action=logs[4],
        meta={"seeds": [int(s) for s in seeds], "fused": False}, **_episode_figures(batch),
    )


def _snapshot(batch: RocketBatch) -> np.ndarray:
    out = batch.out
    return np.stack([out[:, OUT_TH], out[:, OUT_Q], out[:, OUT_SP], out[:, OUT_ACT], np.zeros(batch.n)])


__all__ = ["N_COST", "Rollout", "rollout", "step_response_metrics"]
