"""Score a trained policy (or any Controller) on a scenario set: ``rocket-env evaluate``.

A scenario is a set of env kwargs over the policy's training env, flown on given seeds.
:func:`read_scenarios` reads either format:

- a scenario set of ``rocket_env.envs.scenarios`` (issue 7: ``[[scenario]]`` tables with ``env``,
  ``episodes``, ``validation_episodes``, ``weight`` and a ``[scenario.kwargs]`` table, as in
  ``experiments/scenarios/``): its *validation* episodes are flown, as ``rocket-env bench`` does;
- or a small format of its own, env kwargs inline::

    [[scenario]]
    name = "calm"                 # optional
    env = "RocketEnv/TVCHold-v0"  # optional: the policy's training env
    wind_speed_m_s = 0.0          # any env kwarg (rocket_env.envs.task.make_task)
    seeds = [1, 2, 3]             # or: n_episodes = 100 and seed0 = 10000

    weight = 1.0                  # optional

Without a file the policy's training env is flown on the held-out seeds 10000..10099 (training
evaluates on 20000.., and trains on the row streams of its own seed). ``mean_cost`` is the
weighted mean of the scenarios' mean costs (equal weights unless given), as ``rocket-env bench``.
"""

from __future__ import annotations

import inspect
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import ConfigError, env_id, registered_env_kwargs

HELD_OUT_SEED0 = 10_000
HELD_OUT_EPISODES = 100
_SCENARIO_KEYS = ("name", "env", "seeds", "n_episodes", "seed0", "weight")
_ISSUE7_KEYS = {"kwargs", "episodes", "validation_episodes"}


@dataclass
class Scenario:
    """One scenario: an env id, kwargs over its registered ones, the seeds to fly and its weight
    (``task``: an already built Task, used instead of building one from the kwargs)."""

    name: str
    env: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seeds: list[int] = field(default_factory=list)
    weight: float = 1.0
    task: Any = field(default=None, repr=False)


def held_out_seeds(n: int = HELD_OUT_EPISODES, seed0: int = HELD_OUT_SEED0) -> list[int]:
    """The default evaluation seeds (never used in training)."""
    return list(range(seed0, seed0 + n))


def default_scenarios(env: str, env_kwargs: Mapping[str, Any] | None = None,
                      seeds: Sequence[int] | None = None) -> list[Scenario]:
    """The training env itself on the held-out seeds."""
    return [Scenario(name="held-out", env=env_id(env), env_kwargs=dict(env_kwargs or {}),
                     seeds=list(seeds) if seeds is not None else held_out_seeds())]


def read_scenarios(path: str | Path, env: str, env_kwargs: Mapping[str, Any] | None = None) -> list[Scenario]:
    """Scenarios from a TOML file of ``[[scenario]]`` tables (see the module docstring); ``env`` and
    ``env_kwargs`` are the defaults each scenario starts from (the policy's training env)."""
    from rocket_env.envs.task import make_task

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"scenario file {str(path)!r} not found")
    try:
        doc = tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot parse: {exc}") from None
    tables = doc.get("scenario")
    if set(doc) - {"scenario"} or (isinstance(tables, list) and any(isinstance(t, Mapping) and _ISSUE7_KEYS & set(t)
                                                                    for t in tables)):
        return _scenario_set(p)
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{p}: expected one or more [[scenario]] tables")
    kwarg_names = set(inspect.signature(make_task).parameters)
    out = []
    for k, table in enumerate(doc["scenario"]):
        where = f"{p}: scenario {k + 1}"
        bad = sorted(set(table) - kwarg_names - set(_SCENARIO_KEYS))
        if bad:
            raise ConfigError(f"{where}: unknown key(s) {bad}; allowed: {', '.join(_SCENARIO_KEYS)} and the env "
                              f"kwargs {', '.join(sorted(kwarg_names - {'name'}))}")
        sid = env_id(table.get("env", env))
        kwargs = dict(env_kwargs or {}) if sid == env_id(env) else {}
        kwargs.update({key: v for key, v in table.items() if key not in _SCENARIO_KEYS})
        if "seeds" in table:
            if "n_episodes" in table or "seed0" in table:
                raise ConfigError(f"{where}: give seeds, or n_episodes and seed0, not both")
            seeds = table["seeds"]
            if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) and not isinstance(s, bool)
                                                                 and s >= 0 for s in seeds)):
                raise ConfigError(f"{where}: seeds = {seeds!r}; allowed: a non-empty list of integers >= 0")
        else:
            n, s0 = table.get("n_episodes", HELD_OUT_EPISODES), table.get("seed0", HELD_OUT_SEED0)
            for key, v in (("n_episodes", n), ("seed0", s0)):
                if not isinstance(v, int) or isinstance(v, bool) or v < (1 if key == "n_episodes" else 0):
                    raise ConfigError(f"{where}: {key} = {v!r}; allowed: an integer >= "
                                      f"{1 if key == 'n_episodes' else 0}")
            seeds = list(range(s0, s0 + n))
        weight = table.get("weight", 1.0)
        if isinstance(weight, bool) or not isinstance(weight, int | float) or not math.isfinite(weight) or weight <= 0:
            raise ConfigError(f"{where}: weight = {weight!r}; allowed: a number > 0")
        out.append(Scenario(name=str(table.get("name", f"scenario {k + 1}")), env=sid, env_kwargs=kwargs,
                            seeds=list(seeds), weight=float(weight)))
    return out


def _scenario_set(path: Path) -> list[Scenario]:
    """The validation episodes of an issue-7 scenario set (``rocket_env.envs.scenarios``)."""
    from rocket_env.envs.scenarios import load_scenarios

    out = []
    for sc in load_scenarios(path).scenarios:
        if not sc.validation_seeds:
            continue
        out.append(Scenario(name=sc.name, env=sc.env_id, env_kwargs=dict(sc.kwargs), seeds=list(sc.validation_seeds),
                            weight=sc.weight, task=sc.task))
    if not out:
        raise ConfigError(f"{path}: no scenario has validation episodes")
    return out


def _summary(metrics: list[dict[str, float | bool]]) -> dict[str, float]:
    keys = [k for k in metrics[0] if k != "failed"]
    out = {}
    for key in keys:
        vals = np.array([float(m[key]) for m in metrics])
        finite = vals[np.isfinite(vals)]
        out[key] = float(finite.mean()) if finite.size else math.nan
    return out


def evaluate_controller(controller: Any, scenarios: Sequence[Scenario]) -> dict[str, Any]:
    """Fly ``controller`` on every scenario (one batched rollout each) and summarise: ``mean_cost``
    (the weighted mean of the scenario means), ``failure_rate`` over all episodes, and per scenario
    the mean of every standard metric of :meth:`rocket_env.envs.rollout.Rollout.metrics`
    (over the episodes where it applies; NaN where it never does)."""
    from rocket_env.envs.rollout import rollout
    from rocket_env.envs.task import make_task
    from rocket_env.jsonio import to_json

    if not scenarios:
        raise ValueError("evaluate: no scenarios")
    per, fails = [], []
    for sc in scenarios:
        task = sc.task if sc.task is not None else make_task(**{**registered_env_kwargs(sc.env), **sc.env_kwargs})
        ro = rollout(task, controller, sc.seeds)
        metrics = ro.all_metrics()
        fails.append(ro.failed)
        kwargs = to_json(sc.env_kwargs, nonfinite="keep", default=str)
        per.append({"name": sc.name, "env": sc.env, "env_kwargs": kwargs, "weight": sc.weight,
                    "n_episodes": len(sc.seeds),
                    "seeds": [int(s) for s in sc.seeds], "mean_cost": float(ro.episode_cost.mean()),
                    "median_cost": float(np.median(ro.episode_cost)), "max_cost": float(ro.episode_cost.max()),
                    "failure_rate": float(ro.failed.mean()), "metrics": _summary(metrics),
                    "episode_cost": [float(c) for c in ro.episode_cost]})
    w = np.array([sc["weight"] for sc in per])
    mean_cost = float(w @ np.array([sc["mean_cost"] for sc in per]) / w.sum())
    all_fails = np.concatenate(fails)
    return {"mean_cost": mean_cost, "failure_rate": float(all_fails.mean()), "n_episodes": int(all_fails.size),
            "scenarios": per}


def evaluate(policy: str | Path | Any, scenarios: str | Path | Sequence[Scenario] | None = None,
             seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Score a saved policy (a run folder, checkpoint or ``best/``; or a loaded PolicyController) on
    ``scenarios`` (a scenario file, a list of :class:`Scenario`, or None: the training env on
    ``seeds``, default the held-out seeds 10000..10099). Returns :func:`evaluate_controller`'s
    summary plus the policy's folder, algorithm, env and training steps."""
    from agents.policy import PolicyController

    pc = policy if isinstance(policy, PolicyController) else PolicyController.load(policy)
    env = pc.meta.get("env", "RocketEnv/TVCHold-v0")
    env_kwargs = pc.meta.get("env_kwargs", {})
    if scenarios is None:
        sc = default_scenarios(env, env_kwargs, seeds)
    elif isinstance(scenarios, str | Path):
        if seeds is not None:
            raise ConfigError("give --scenarios or --seeds, not both (a scenario file names its own seeds)")
        sc = read_scenarios(scenarios, env, env_kwargs)
    else:
        sc = list(scenarios)
    out = evaluate_controller(pc, sc)
    return {"policy": str(pc.source) if pc.source else None, "algo": pc.meta.get("algo"), "env": env,
            "num_timesteps": pc.meta.get("num_timesteps"), **out}


__all__ = ["HELD_OUT_SEED0", "Scenario", "default_scenarios", "evaluate", "evaluate_controller", "held_out_seeds",
           "read_scenarios"]
