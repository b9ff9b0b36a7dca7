"""The registered ids (namespace ``RocketEnv``). Entry points are strings, so registering costs
nothing until an env is made and ``import rocket_env`` stays light."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym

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
    """Register every id once (idempotent: a second import does not warn)."""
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


ENV_IDS = tuple(f"{NAMESPACE}/{k}" for k in ENV_KWARGS)
