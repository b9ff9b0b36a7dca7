"""Scenario sets: which episodes every controller is tuned and scored on, and the scenario-weighted score.

The one scenario format of the project: ``rocket-env tune``, ``bench`` and ``evaluate`` read it
(:func:`load_scenarios`; built-in sets by name, :func:`scenario_path`) and score a controller with
:func:`weighted_score`.

A scenario file (TOML; degrees at this edge, like rocket files) lists scenarios, each a registered
env id's task with changed kwargs, a number of tuning episodes and of validation episodes, and a
weight. Tuning and validation seeds never overlap: scenario k's tuning episodes use seeds
``tune_seed0 + 1000 k + j`` and its validation episodes ``validation_seed0 + 1000 k + j``.

    name = "tvc-default"
    tune_seed0 = 0
    validation_seed0 = 100000

    [[scenario]]
    name = "step 10 deg at 0.5 s"
    env = "RocketEnv/TVCTrack-v0"
    episodes = 8
    validation_episodes = 16
    weight = 1.0
    [scenario.kwargs]
    setpoint = "step:10@0.5"
    wind_speed_m_s = [0.0, 3.0]
    randomize = { misalignment_deg = [-2.0, 2.0] }

Keys ending in ``_deg`` / ``_deg_s`` are converted once to ``_rad`` / ``_rad_s``. ``env`` is
required; ``kwargs`` change the env's registered kwargs (:func:`rocket_env.envs.task.make_task`);
``episodes`` (default 8) and ``validation_episodes`` (default 16) count the tuning and validation
episodes; ``weight`` (default 1) weighs the scenario's mean cost in the score. A top-level
``rocket`` (a file or built-in name) flies every scenario with that rocket.

``rocket-env train --scenarios`` trains on a set's scenarios with tuning episodes
(:class:`TrainingMixture`: scenario k with probability w_k / sum w, fresh seeds that are never
validation seeds); ``episodes = 0`` keeps a scenario out of tuning and training alike.

The built-in sets live in ``rocket_env/data/scenarios/`` (``tvc_default``, ``fins_step``,
``tvc_sensed``, ``tiny``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import Rocket, find_data_file, merge_overrides
from rocket_env.envs.registration import ENV_KWARGS, NAMESPACE
from rocket_env.envs.task import Task, check_compatible, make_task, task_digest
from rocket_env.jsonio import digest
from rocket_env.validate import integer

Z95 = 1.959963984540054  # the two-sided 95 % quantile of the normal distribution
SEED_STRIDE = 1000  # seeds of scenario k start at seed0 + 1000 k
SCENARIOS_DIR = Path(__file__).resolve().parents[1] / "data" / "scenarios"  # the built-in sets
DEFAULT_SCENARIOS = {"tvc": "tvc_default.toml", "fin": "fins_step.toml"}  # by the rocket's actuator kind
_TOP_KEYS = {"name", "description", "tune_seed0", "validation_seed0", "scenario", "rocket"}
_SCENARIO_KEYS = {"name", "env", "episodes", "validation_episodes", "weight", "kwargs"}


@dataclass
class Scenario:
    """One scenario: a task (built from ``kwargs``, the env id's registered kwargs with the
    scenario's changes) and its tuning and validation seeds; ``weight`` weighs its mean cost."""

    name: str
    env_id: str
    kwargs: dict[str, Any]
    task: Task = field(repr=False)
    tune_seeds: list[int]
    validation_seeds: list[int]
    weight: float = 1.0

    def split_seeds(self, split: str) -> list[int]:
        """The seeds of ``split``: "tune" or "validation"."""
        if split == "tune":
            return self.tune_seeds
        if split == "validation":
            return self.validation_seeds
        raise ValueError(f"split = {split!r}; allowed: tune, validation")


@dataclass
class ScenarioSet:
    """Scenarios scored together (:func:`weighted_score`); ``source``: the file they came from."""

    name: str
    scenarios: list[Scenario]
    source: str = "<code>"
    description: str = ""

    @property
    def weights(self) -> np.ndarray:
        """The scenarios' weights, shape (S,)."""
        return np.array([sc.weight for sc in self.scenarios])

    def score(self, per_scenario: np.ndarray) -> np.ndarray | float:
        """:func:`weighted_score` of per-scenario figures (..., S) with this set's weights."""
        return weighted_score(per_scenario, self.weights)

    def seeds(self, split: str) -> list[int]:
        """The seeds of every episode of ``split`` ("tune" or "validation"), scenario by scenario."""
        return [s for sc in self.scenarios for s in sc.split_seeds(split)]

    def rows(self, split: str) -> tuple[list[Task], list[int], list[int]]:
        """(task, seed, scenario index) of every episode of ``split`` ("tune" or "validation")."""
        tasks, seeds, index = [], [], []
        for k, sc in enumerate(self.scenarios):
            for s in sc.split_seeds(split):
                tasks.append(sc.task)
                seeds.append(s)
                index.append(k)
        return tasks, seeds, index

    def digest(self) -> str:
        """A short stable digest (16 hex digits) of the set's episodes: every scenario's task
        (:func:`~rocket_env.envs.task.task_digest`), seeds and weight. Search checkpoints compare it."""
        return digest([[sc.env_id, task_digest(sc.task), sc.tune_seeds, sc.validation_seeds, sc.weight]
                       for sc in self.scenarios])

    def describe(self) -> list[dict[str, Any]]:
        """Name, env, episode counts and weight of every scenario (for reports)."""
        return [{"name": sc.name, "env": sc.env_id, "episodes": len(sc.tune_seeds),
                 "validation_episodes": len(sc.validation_seeds), "weight": sc.weight} for sc in self.scenarios]


class TrainingMixture:
    """Training episodes drawn from a scenario set, for learning controllers (``rocket-env train --scenarios``).

    Only scenarios with tuning episodes take part (a scenario with ``episodes = 0`` is held out),
    scenario k with probability w_k / sum w (the set's weights, as the score weighs them). Each
    episode gets a fresh seed from the caller's Generator, never one of the set's validation seeds
    (nor any seed in ``exclude``): the episodes are the scenario's own distribution (its task's
    randomisation), as many as training needs, and never the episodes a controller is scored on.

    Parameters
    ----------
    scenarios : the set (its trained scenarios must fit one batch: ``base_task`` is the longest)
    exclude : further seeds never drawn (e.g. a held-out set's validation seeds)
    """

    SEED_HIGH = 2**31 - 1  # seeds are drawn from [0, SEED_HIGH)

    def __init__(self, scenarios: ScenarioSet, exclude: Sequence[int] = ()):
        keep = [k for k, sc in enumerate(scenarios.scenarios) if sc.tune_seeds]
        if not keep:
            raise ValueError(f"{scenarios.source}: no scenario has tuning episodes (episodes > 0), so there is nothing "
                             "to train on (a held-out set: train on its own tuning set instead)")
        self.scenarios = scenarios
        self.index = np.array(keep, dtype=np.int64)  # scenario index of each entry
        self.tasks = [scenarios.scenarios[k].task for k in keep]
        # one batch flies them all: the longest episode's task sets the observation bounds, and every
        # task must share its rocket, clock, sensors and cost (check_compatible's ValueError otherwise)
        self.base_task = max(self.tasks, key=lambda tk: tk.episode_ticks)
        for tk in self.tasks:
            check_compatible(self.base_task, tk)
        w = np.array([scenarios.scenarios[k].weight for k in keep])
        self.probabilities = w / w.sum()
        self._excluded = {int(s) for s in scenarios.seeds("validation")} | {int(s) for s in exclude}

    def draw(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(scenario index into the set, episode seed) of ``n`` new episodes, each (N,) int64."""
        which = rng.choice(self.index.shape[0], size=n, p=self.probabilities)
        seeds = rng.integers(0, self.SEED_HIGH, size=n)
        for j in range(n):
            while int(seeds[j]) in self._excluded:
                seeds[j] = rng.integers(0, self.SEED_HIGH)
        return self.index[which], seeds

    def task(self, scenario: int) -> Task:
        """The task of scenario ``scenario`` (an index into the set)."""
        return self.scenarios.scenarios[int(scenario)].task


def scenario_means(values: np.ndarray, index: np.ndarray, n_scenarios: int) -> np.ndarray:
    """Per-scenario means of per-episode figures.

    Parameters
    ----------
    values : (..., N) a figure per episode (e.g. the episode cost, or failed as 0/1)
    index : (N,) each episode's scenario, as :meth:`ScenarioSet.rows` gives it
    n_scenarios : S, the number of scenarios (each must have episodes)

    Returns
    -------
    (..., S) the mean over each scenario's episodes
    """
    v, idx = np.asarray(values), np.asarray(index)
    return np.stack([v[..., idx == k].mean(axis=-1) for k in range(n_scenarios)], axis=-1)


def weighted_score(per_scenario: np.ndarray, weights: np.ndarray) -> np.ndarray | float:
    """The scenario-weighted score, sum_k w_k x_k / sum_k w_k: what the tuners minimise and
    ``rocket-env evaluate`` reports as ``mean_cost``.

    Parameters
    ----------
    per_scenario : (..., S) a per-scenario figure x_k, e.g. the mean episode cost
    weights : (S,) the scenarios' weights w_k (> 0)

    Returns
    -------
    (...) the weighted mean over the last axis (a numpy scalar for 1-D ``per_scenario``)
    """
    w = np.asarray(weights, dtype=float)
    return np.asarray(per_scenario) @ w / w.sum()


def weighted_score_ci95(means: np.ndarray, variances: np.ndarray, weights: np.ndarray) -> tuple[float, float]:
    """The scenario-weighted mean cost and the half-width of its 95 % confidence interval
    (``rocket-env bench``).

    The mean is :func:`weighted_score`; the variance of the weighted mean is
    sum_k (w_k / sum w)^2 var_k.

    Parameters
    ----------
    means : (S,) the per-scenario mean costs
    variances : (S,) the variances of those means (sample variance / episodes)
    weights : (S,) the scenarios' weights

    Returns
    -------
    (mean, half_width): the interval is mean +- half_width
    """
    w = np.asarray(weights, dtype=float)
    mean = float(weighted_score(np.asarray(means, dtype=float), w))
    w = w / w.sum()
    return mean, float(Z95 * math.sqrt(float(np.sum(w**2 * np.asarray(variances)))))


def scenario_path(name: str | Path | None, rocket: Rocket | None = None) -> Path:
    """The scenario file that ``--scenarios NAME`` names.

    Parameters
    ----------
    name : a file, else a built-in set's name (``tvc_default``, ``fins_step``, ``tvc_sensed``,
        ``tiny``, with or without ``.toml``); None: the default set for ``rocket``'s actuator
    rocket : picks the default set (``tvc_default`` for TVC or without a rocket, ``fins_step`` for fins)

    Returns
    -------
    the file's path (a ValueError names the built-in sets when there is none)
    """
    if name is None:
        kind = rocket.actuator.kind if rocket is not None else "tvc"
        return SCENARIOS_DIR / DEFAULT_SCENARIOS.get(kind, "tvc_default.toml")
    found = find_data_file(name, SCENARIOS_DIR)
    if found is not None:
        return found
    known = ", ".join(sorted(q.stem for q in SCENARIOS_DIR.glob("*.toml")))
    raise ValueError(f"--scenarios {name}: not a file nor a built-in set ({known})")


def edge_to_si(obj: Any) -> Any:
    """Keys ending in _deg / _deg_s become _rad / _rad_s with their values in radians (recursively)."""
    if isinstance(obj, Mapping):
        out: dict[str, Any] = {}
        for key, value in obj.items():
            if isinstance(key, str) and (key.endswith("_deg") or key.endswith("_deg_s")):
                new = key[:-4] + "_rad" if key.endswith("_deg") else key[:-6] + "_rad_s"
                out[new] = _radians(value, key)
            else:
                out[key] = edge_to_si(value)
        return out
    if isinstance(obj, list):
        return [edge_to_si(v) for v in obj]
    return obj


def _radians(value: Any, key: str) -> Any:
    if isinstance(value, Mapping):  # a distribution table ({ normal = [mean, sd] }): its numbers are degrees
        return {k: _radians(v, key) for k, v in value.items()}
    if isinstance(value, list):
        return [_radians(v, key) for v in value]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return math.radians(value)
    raise ValueError(f"{key} = {value!r}; allowed: degrees as a number or a [low, high] pair")


def _env_id(name: str) -> str:
    full = name if "/" in name else f"{NAMESPACE}/{name}"
    short = full.split("/", 1)[1]
    if short not in ENV_KWARGS:
        raise ValueError(f"env = {name!r}; allowed: {', '.join(f'{NAMESPACE}/{k}' for k in ENV_KWARGS)}")
    return full


def scenario_set_from_dict(raw: Mapping[str, Any], source: str = "<dict>",
                           rocket: str | Path | Rocket | None = None,
                           overrides: Sequence[str] | None = None) -> ScenarioSet:
    """Validate a parsed scenario file. ``rocket`` (a file, a built-in name or a Rocket) replaces
    every scenario's rocket: the same scenarios flown by the user's own rocket. ``overrides``
    (``SECTION.FIELD=VALUE`` strings, as the CLI's ``--set``) change every scenario's rocket file
    after the scenario's own overrides, so they win; they need a rocket file or name, not a Rocket."""
    if isinstance(overrides, str | bytes):
        raise ValueError(f"overrides = {overrides!r}; allowed: a list of 'SECTION.FIELD=VALUE' strings")
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    items = raw.get("scenario")
    if not isinstance(items, list) or not items:
        raise ValueError(f"{source}: needs at least one [[scenario]] table")
    seed0 = integer(f"{source}: tune_seed0", raw.get("tune_seed0", 0), style="plain")
    vseed0 = integer(f"{source}: validation_seed0", raw.get("validation_seed0", 100_000), style="plain")
    rocket = rocket if rocket is not None else raw.get("rocket")
    scenarios = []
    for k, item in enumerate(items):
        where = f"{source}: scenario {k + 1}"
        if not isinstance(item, Mapping):
            raise ValueError(f"{where}: must be a table")
        bad = set(item) - _SCENARIO_KEYS
        if bad:
            raise ValueError(f"{where}: unknown key(s) {sorted(bad)}; allowed: {sorted(_SCENARIO_KEYS)}")
        if "env" not in item:
            raise ValueError(f"{where}: 'env' is required (a registered id such as {NAMESPACE}/TVCHold-v0)")
        env_id = _env_id(str(item["env"]))
        kwargs = dict(ENV_KWARGS[env_id.split("/", 1)[1]])
        extra = edge_to_si(item.get("kwargs", {}))
        if not isinstance(extra, Mapping):
            raise ValueError(f"{where}: kwargs must be a table")
        kwargs.update(extra)
        for key, value in list(kwargs.items()):
            if isinstance(value, list) and key not in ("overrides", "setpoint_kinds"):
                kwargs[key] = tuple(value)
        if isinstance(kwargs.get("randomize"), Mapping):
            kwargs["randomize"] = {kk: tuple(v) if isinstance(v, list) else v for kk, v in kwargs["randomize"].items()}
        if rocket is not None:
            kwargs["rocket"] = rocket
        if overrides:
            kwargs["overrides"] = merge_overrides(kwargs.get("overrides"), overrides)
        name = str(item.get("name", f"scenario {k + 1}"))
        kwargs.pop("name", None)
        try:
            task = make_task(name, **kwargs)
        except TypeError as exc:
            raise ValueError(f"{where} ({name}): {exc}") from None
        except ValueError as exc:
            raise ValueError(f"{where} ({name}): {exc}") from None
        n_tune = integer(f"{where}: episodes", item.get("episodes", 8), lo=0, style="plain")
        n_val = integer(f"{where}: validation_episodes", item.get("validation_episodes", 16), lo=0, style="plain")
        weight = item.get("weight", 1.0)
        if not isinstance(weight, (int, float)) or not math.isfinite(weight) or weight <= 0.0:
            raise ValueError(f"{where}: weight = {weight!r}; allowed: a number > 0")
        scenarios.append(Scenario(
            name=name, env_id=env_id, kwargs=kwargs, task=task,
            tune_seeds=[seed0 + SEED_STRIDE * k + j for j in range(n_tune)],
            validation_seeds=[vseed0 + SEED_STRIDE * k + j for j in range(n_val)], weight=float(weight),
        ))
    if abs(seed0 - vseed0) < SEED_STRIDE * len(scenarios):
        raise ValueError(f"{source}: tune_seed0 = {seed0} and validation_seed0 = {vseed0} are too close; the seed "
                         f"ranges would overlap (keep them >= {SEED_STRIDE * len(scenarios)} apart)")
    return ScenarioSet(name=str(raw.get("name", Path(source).stem)), scenarios=scenarios, source=source,
                       description=str(raw.get("description", "")))


def load_scenarios(path: str | Path, rocket: str | Path | Rocket | None = None,
                   overrides: Sequence[str] | None = None) -> ScenarioSet:
    """Read a scenario file, or a built-in set by name (``tvc_default``: :func:`scenario_path`);
    ``rocket`` and ``overrides`` as in :func:`scenario_set_from_dict`."""
    p = Path(path)
    if not p.is_file():
        try:
            p = scenario_path(path)
        except ValueError:
            known = ", ".join(sorted(q.stem for q in SCENARIOS_DIR.glob("*.toml")))
            raise ValueError(f"{path}: scenario file not found (nor a built-in set: {known})") from None
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    return scenario_set_from_dict(raw, source=str(p), rocket=rocket, overrides=overrides)


__all__ = ["DEFAULT_SCENARIOS", "SCENARIOS_DIR", "SEED_STRIDE", "Z95", "Scenario", "ScenarioSet", "TrainingMixture",
           "edge_to_si", "load_scenarios", "scenario_means", "scenario_path", "scenario_set_from_dict",
           "weighted_score", "weighted_score_ci95"]
