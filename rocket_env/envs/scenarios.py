"""Scenario sets: which episodes every controller is tuned, trained and scored on (issues 5-7).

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

Keys ending in ``_deg`` / ``_deg_s`` are converted once to ``_rad`` / ``_rad_s``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rocket_env.config import Rocket
from rocket_env.envs.registration import ENV_KWARGS, NAMESPACE
from rocket_env.envs.task import Task, make_task
from rocket_env.validate import integer

SEED_STRIDE = 1000  # seeds of scenario k start at seed0 + 1000 k
_TOP_KEYS = {"name", "description", "tune_seed0", "validation_seed0", "scenario", "rocket"}
_SCENARIO_KEYS = {"name", "env", "episodes", "validation_episodes", "weight", "kwargs"}


@dataclass
class Scenario:
    """One scenario: a task and its tuning and validation seeds."""

    name: str
    env_id: str
    kwargs: dict[str, Any]
    task: Task = field(repr=False)
    tune_seeds: list[int]
    validation_seeds: list[int]
    weight: float = 1.0


@dataclass
class ScenarioSet:
    name: str
    scenarios: list[Scenario]
    source: str = "<code>"
    description: str = ""

    def seeds(self, split: str) -> list[int]:
        return [s for sc in self.scenarios for s in self._split(sc, split)]

    def rows(self, split: str) -> tuple[list[Task], list[int], list[int]]:
        """(task, seed, scenario index) of every episode of ``split`` ("tune" or "validation")."""
        tasks, seeds, index = [], [], []
        for k, sc in enumerate(self.scenarios):
            for s in self._split(sc, split):
                tasks.append(sc.task)
                seeds.append(s)
                index.append(k)
        return tasks, seeds, index

    @staticmethod
    def _split(sc: Scenario, split: str) -> list[int]:
        if split == "tune":
            return sc.tune_seeds
        if split == "validation":
            return sc.validation_seeds
        raise ValueError(f"split = {split!r}; allowed: tune, validation")

    def describe(self) -> list[dict[str, Any]]:
        return [{"name": sc.name, "env": sc.env_id, "episodes": len(sc.tune_seeds),
                 "validation_episodes": len(sc.validation_seeds), "weight": sc.weight} for sc in self.scenarios]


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
                           rocket: str | Path | Rocket | None = None) -> ScenarioSet:
    """Validate a parsed scenario file. ``rocket`` (a file, a built-in name or a Rocket) replaces
    every scenario's rocket: the same scenarios flown by the user's own rocket."""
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


def load_scenarios(path: str | Path, rocket: str | Path | Rocket | None = None) -> ScenarioSet:
    """Read a scenario file (module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{path}: scenario file not found")
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    return scenario_set_from_dict(raw, source=str(p), rocket=rocket)


__all__ = ["Scenario", "ScenarioSet", "edge_to_si", "load_scenarios", "scenario_set_from_dict"]
