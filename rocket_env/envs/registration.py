"""The registered ids (namespace ``RocketEnv``). Entry points are strings, so registering costs
nothing until an env is made and ``import rocket_env`` stays light.

``import rocket_env`` calls :func:`register_envs_when_gymnasium_loads`: the ids are registered at
once when Gymnasium is already imported, otherwise the moment Gymnasium's import finishes. Either
way ``gymnasium.make("RocketEnv/TVCHold-v0")`` works after ``import rocket_env``, and a process
that never uses Gymnasium (``rocket-env fly``) does not pay for importing it.
"""

from __future__ import annotations

import copy
import importlib.abc
import math
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # annotations only: importing this module does not import Gymnasium
    from gymnasium.envs.registration import EnvSpec

NAMESPACE = "RocketEnv"
_DEG = math.pi / 180.0

# A small random initial tilt and rate, and wind, for every task.
_START = {"theta0_rad": (-2.0 * _DEG, 2.0 * _DEG), "q0_rad_s": (-0.05, 0.05)}

ENV_KWARGS: dict[str, dict[str, Any]] = {
    # keep the default TVC rocket vertical from ignition to burnout + 0.5 s, through wind, gusts,
    # motor misalignment of unknown sign, and a small initial tilt and rate
    "TVCHold-v0": dict(
        name="TVCHold", rocket="tvc", task="hold", setpoint="zero", episode_end="burnout", after_burnout_s=0.5,
        wind_speed_m_s=(0.0, 4.0), randomize={**_START, "misalignment_rad": (-2.0 * _DEG, 2.0 * _DEG)},
    ),
    # follow a step or ramp drawn per episode (or fixed with setpoint="step:10@0.5") until burnout:
    # after it a finless rocket has no authority, and one tilted by the program diverges whatever
    # the controller did (the hold task's extra half second measures how it is left at burnout)
    "TVCTrack-v0": dict(
        name="TVCTrack", rocket="tvc", task="track", setpoint="random", episode_end="burnout", after_burnout_s=0.0,
        wind_speed_m_s=(0.0, 4.0), randomize={**_START, "misalignment_rad": (-2.0 * _DEG, 2.0 * _DEG)},
    ),
    # the active-fin rocket follows a setpoint until apogee (fins keep authority after burnout)
    "FinsTrack-v0": dict(
        name="FinsTrack", rocket="active_fins", task="track", setpoint="random", episode_end="apogee",
        wind_speed_m_s=(0.0, 4.0), randomize=dict(_START),
    ),
}


def register_envs() -> None:
    """Register every id once (idempotent: a second import does not warn). Imports Gymnasium."""
    import gymnasium as gym  # here, not at the top: see register_envs_when_gymnasium_loads

    for env_id, kwargs in ENV_KWARGS.items():
        full = f"{NAMESPACE}/{env_id}"
        if full in gym.registry:
            continue
        gym.register(
            id=full,
            entry_point="rocket_env.envs.scalar:RocketEnv",
            vector_entry_point="rocket_env.envs.vector:make_vector_env",
            kwargs=kwargs,
        )


def spec_with_time_limit(spec: EnvSpec | None, episode_ticks: int) -> EnvSpec | None:
    """A copy of ``spec`` whose ``max_episode_steps`` is the task's own time limit (steps).

    The ids are registered without ``max_episode_steps``: Gymnasium would wrap every env in a
    ``TimeLimit`` of one fixed length, although the length follows the make kwargs (motor, burn
    time, ``after_burnout_s``, ``controller_dt_s``, ...) and the env truncates itself at exactly
    ``episode_ticks`` steps. The envs instead report their own limit through ``spec`` (what
    ``gymnasium.make`` / ``make_vec`` set on them passes through here), so
    ``env.spec.max_episode_steps`` is the episode's step count; an env re-made from that spec gets
    a ``TimeLimit`` of the same length, which ends its episodes on the same step as the env does.
    """
    if spec is None:
        return None
    out = copy.copy(spec)
    out.max_episode_steps = int(episode_ticks)
    return out


def _get_spec(env: Any) -> EnvSpec | None:
    return getattr(env, "_spec", None)


def _set_spec(env: Any, value: EnvSpec | None) -> None:
    env._spec = spec_with_time_limit(value, env.task.episode_ticks)


# The ``spec`` of the scalar and the vector env (``gymnasium.make`` / ``make_vec`` set it): what they
# were given, with ``max_episode_steps`` the task's time limit in steps (``task.episode_ticks``).
TASK_SPEC = property(_get_spec, _set_spec, doc="The spec Gymnasium gave this env, with ``max_episode_steps`` "
                     "the task's time limit in steps (``task.episode_ticks``; see :func:`spec_with_time_limit`).")


ENV_IDS = tuple(f"{NAMESPACE}/{k}" for k in ENV_KWARGS)


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: wraps the loader of the ``gymnasium`` spec the other finders return so
    that :func:`register_envs` runs right after Gymnasium's own import, then leaves ``sys.meta_path``."""

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None:
                break
        else:
            return None  # not installed: the import fails as it would without this finder
        loader = spec.loader
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run_module = loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run_module(module)
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            register_envs()

        # this loader object belongs to this one spec, so the wrapper touches nothing else
        loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def register_envs_when_gymnasium_loads() -> None:
    """Register the ids now if Gymnasium is imported, otherwise as soon as it is (what
    ``import rocket_env`` does: Gymnasium's import costs start-up time a plain flight never needs)."""
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterGymnasium())
