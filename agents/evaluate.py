"""Score a trained policy (or any Controller) on a scenario set: ``rocket-env evaluate``.

The scenarios are a :class:`rocket_env.envs.scenarios.ScenarioSet`, the one scenario format of
``rocket-env tune`` and ``bench``: a scenario file or a built-in set's name (``tiny``,
``tvc_default``, ...), whose *validation* episodes are flown, as ``rocket-env bench`` flies them.
A file flies its scenarios as written (its env ids and kwargs over their registered ones), not
with the policy's training kwargs.

Without a file the policy's training env (its registered kwargs with the run's ``[env]`` changes)
is flown on the held-out seeds 10000..10099 (training evaluates on 20000.., and trains on the row
streams of its own seed). ``mean_cost`` is the scenario-weighted score
(:func:`rocket_env.envs.scenarios.weighted_score`) of the scenarios' mean costs, as the tuners
minimise it.
"""

from __future__ import annotations

import inspect
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.config import ConfigError, env_id, registered_env_kwargs, toml_value

if TYPE_CHECKING:  # the envs are imported when a function runs, so that importing this module stays light
    from rocket_env.envs.scenarios import ScenarioSet

HELD_OUT_SEED0 = 10_000
HELD_OUT_EPISODES = 100
# the keys of the scenario tables ``rocket-env evaluate`` once read, besides env kwargs inline
_OLD_FORMAT_KEYS = {"seeds", "n_episodes", "seed0"}


def held_out_seeds(n: int = HELD_OUT_EPISODES, seed0: int = HELD_OUT_SEED0) -> list[int]:
    """The default evaluation seeds (never used in training)."""
    return list(range(seed0, seed0 + n))


def default_scenarios(env: str, env_kwargs: Mapping[str, Any] | None = None,
                      seeds: Sequence[int] | None = None) -> ScenarioSet:
    """The training env itself (``env`` with ``env_kwargs`` over its registered kwargs) as a
    one-scenario :class:`~rocket_env.envs.scenarios.ScenarioSet` whose validation seeds are
    ``seeds`` (default the held-out seeds)."""
    from rocket_env.envs.scenarios import Scenario, ScenarioSet
    from rocket_env.envs.task import make_task

    kwargs = {**registered_env_kwargs(env), **dict(env_kwargs or {})}
    task = make_task(**kwargs)
    kwargs.pop("name", None)
    sc = Scenario(name="held-out", env_id=env_id(env), kwargs=kwargs, task=task, tune_seeds=[],
                  validation_seeds=list(seeds) if seeds is not None else held_out_seeds())
    return ScenarioSet(name="held-out", scenarios=[sc], source="<the training env on held-out seeds>")


def read_scenarios(name: str | Path, env: str = "RocketEnv/TVCHold-v0",
                   env_kwargs: Mapping[str, Any] | None = None, overrides: Sequence[str] | None = None) -> ScenarioSet:
    """The scenario set of a file or built-in set (:func:`rocket_env.envs.scenarios.scenario_path`).

    A file in the old evaluate format (env kwargs inline, ``seeds`` / ``n_episodes`` / ``seed0``)
    is an error that shows the same scenarios in the scenario format; ``env`` and ``env_kwargs``
    (the policy's training env) are what those scenarios started from; ``overrides`` change every
    scenario's rocket (a policy trained with ``--set`` is scored on the rocket it trained on)."""
    from rocket_env.envs.scenarios import load_scenarios, scenario_path

    path = scenario_path(name)
    try:
        scen = load_scenarios(path, overrides=overrides or None)
    except ValueError as exc:
        hint = old_format_conversion(path, env, env_kwargs)
        raise ConfigError(hint or str(exc)) from None
    if not any(sc.validation_seeds for sc in scen.scenarios):
        raise ConfigError(f"{path}: no scenario has validation episodes")
    return scen


def old_format_conversion(path: Path, env: str, env_kwargs: Mapping[str, Any] | None = None) -> str | None:
    """The one-line error for a scenario file in the old evaluate format, with the same scenarios
    written in the scenario format; None when ``path`` is not in that format."""
    from rocket_env.envs.scenarios import SEED_STRIDE
    from rocket_env.envs.task import make_task

    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    tables = doc.get("scenario")
    if set(doc) != {"scenario"} or not isinstance(tables, list) or not tables:
        return None
    if not all(isinstance(t, Mapping) for t in tables):
        return None
    kwarg_names = set(inspect.signature(make_task).parameters) - {"name"}
    old_keys = sorted({k for t in tables for k in t if k in _OLD_FORMAT_KEYS or k in kwarg_names})
    if not old_keys:
        return None
    new, seed_lists = [], []
    for k, t in enumerate(tables):
        sid = env_id(str(t.get("env", env)))
        if "seeds" in t:
            seeds = list(t["seeds"]) if isinstance(t["seeds"], list) else []
        else:
            s0, n = t.get("seed0", HELD_OUT_SEED0), t.get("n_episodes", HELD_OUT_EPISODES)
            seeds = list(range(s0, s0 + n)) if isinstance(s0, int) and isinstance(n, int) else []
        seed_lists.append(seeds)
        kwargs = dict(env_kwargs or {}) if sid == env_id(env) else {}
        kwargs.update({key: v for key, v in t.items() if key not in _OLD_FORMAT_KEYS | {"name", "env", "weight"}})
        table: dict[str, Any] = {"name": str(t.get("name", f"scenario {k + 1}")), "env": sid, "episodes": 0,
                                 "validation_episodes": len(seeds)}
        if "weight" in t:
            table["weight"] = t["weight"]
        if kwargs:
            table["kwargs"] = kwargs
        new.append(table)
    s0 = seed_lists[0][0] if seed_lists[0] else None
    same_seeds = s0 is not None and all(seeds == list(range(s0 + SEED_STRIDE * k, s0 + SEED_STRIDE * k + len(seeds)))
                                        for k, seeds in enumerate(seed_lists))
    top = ""
    if same_seeds:
        assert s0 is not None  # same_seeds holds only with a first seed
        top = f"`validation_seed0 = {s0}`"
        if abs(s0) < SEED_STRIDE * len(new):  # keep the (unused) tuning seeds clear of the validation ones
            top += f", `tune_seed0 = {s0 + SEED_STRIDE * len(new)}`"
        top += " and "
        seeds_note = "(the same seeds)"
    else:
        seeds_note = (f"(seed lists have no equivalent: scenario k flies seeds validation_seed0 + {SEED_STRIDE} k + j, "
                      "validation_seed0 = 100000 unless given)")
    return (f"{path}: {', '.join(old_keys)} belong to the old evaluate scenario format (env kwargs inline, seeds, "
            "n_episodes, seed0), which is no longer read; a scenario file (rocket_env.envs.scenarios, as for tune "
            "and bench) names each scenario's env, counts its validation_episodes and puts env kwargs in a kwargs "
            f"table: write {top}`scenario = {toml_value(new)}` {seeds_note}")


def _summary(metrics: list[dict[str, float | bool]]) -> dict[str, float]:
    keys = [k for k in metrics[0] if k != "failed"]
    out = {}
    for key in keys:
        vals = np.array([float(m[key]) for m in metrics])
        finite = vals[np.isfinite(vals)]
        out[key] = float(finite.mean()) if finite.size else math.nan
    return out


def evaluate_controller(controller: Any, scenarios: ScenarioSet, split: str = "validation") -> dict[str, Any]:
    """Fly ``controller`` on every scenario of the :class:`~rocket_env.envs.scenarios.ScenarioSet`
    ``scenarios`` that has ``split`` episodes (one batched rollout each) and summarise:
    ``mean_cost`` (the scenario-weighted score of the scenario means), ``failure_rate`` over all
    episodes, and per scenario the mean of every standard metric of
    :meth:`rocket_env.envs.rollout.Rollout.metrics` (over the episodes where it applies; NaN where
    it never does)."""
    from rocket_env.envs.rollout import rollout
    from rocket_env.envs.scenarios import weighted_score
    from rocket_env.jsonio import to_json

    per, fails = [], []
    for sc in scenarios.scenarios:
        seeds = sc.split_seeds(split)
        if not seeds:
            continue
        ro = rollout(sc.task, controller, seeds)
        metrics = ro.all_metrics()
        fails.append(ro.failed)
        kwargs = to_json(sc.kwargs, nonfinite="keep", default=str)
        per.append({"name": sc.name, "env": sc.env_id, "env_kwargs": kwargs, "weight": sc.weight,
                    "n_episodes": len(seeds),
                    "seeds": [int(s) for s in seeds], "mean_cost": float(ro.episode_cost.mean()),
                    "median_cost": float(np.median(ro.episode_cost)), "max_cost": float(ro.episode_cost.max()),
                    "failure_rate": float(ro.failed.mean()), "metrics": _summary(metrics),
                    "episode_cost": [float(c) for c in ro.episode_cost]})
    if not per:
        raise ValueError(f"evaluate: no scenario of {scenarios.name!r} has {split} episodes")
    mean_cost = float(weighted_score(np.array([sc["mean_cost"] for sc in per]), np.array([sc["weight"] for sc in per])))
    all_fails = np.concatenate(fails)
    return {"mean_cost": mean_cost, "failure_rate": float(all_fails.mean()), "n_episodes": int(all_fails.size),
            "scenarios": per}


def evaluate(policy: str | Path | Any, scenarios: str | Path | ScenarioSet | None = None,
             seeds: Sequence[int] | None = None, trust_pickle: bool = False) -> dict[str, Any]:
    """Score a saved policy (a run folder, checkpoint or ``best/``; or a loaded PolicyController) on
    ``scenarios`` (a scenario file or built-in set's name, a ScenarioSet, or None: the validation
    episodes of the set it trained on, else its training env on ``seeds``, default the held-out
    seeds 10000..10099). Returns :func:`evaluate_controller`'s
    summary plus the policy's folder, algorithm, env and training steps. ``trust_pickle``: a folder in
    the old pickle-based format may be loaded (:meth:`~agents.policy.PolicyController.load`)."""
    from agents.policy import PolicyController

    pc = policy if isinstance(policy, PolicyController) else PolicyController.load(policy, trust_pickle=trust_pickle)
    env = pc.meta.get("env", "RocketEnv/TVCHold-v0")
    env_kwargs = pc.meta.get("env_kwargs", {})
    if scenarios is not None and seeds is not None:
        raise ConfigError("give --scenarios or --seeds, not both (a scenario set names its own seeds)")
    trained_on = (pc.meta.get("scenarios") or {}).get("source")
    if scenarios is None and seeds is None and trained_on:  # trained on a set: scored on its validation episodes
        sc = read_scenarios(trained_on, env, env_kwargs, (pc.meta.get("scenarios") or {}).get("rocket_overrides"))
    elif scenarios is None:
        sc = default_scenarios(env, env_kwargs, seeds)
    elif isinstance(scenarios, str | Path):
        sc = read_scenarios(scenarios, env, env_kwargs)
    else:
        sc = scenarios
    out = evaluate_controller(pc, sc)
    return {"policy": str(pc.source) if pc.source else None, "algo": pc.meta.get("algo"), "env": env,
            "num_timesteps": pc.meta.get("num_timesteps"), **out}


__all__ = ["HELD_OUT_EPISODES", "HELD_OUT_SEED0", "default_scenarios", "evaluate", "evaluate_controller",
           "held_out_seeds", "old_format_conversion", "read_scenarios"]
