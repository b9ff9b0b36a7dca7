"""Gymnasium envs over the batched simulator: the scalar env, the native vector env and
the SB3 adapter share one compiled core (:mod:`rocket_env.envs.core`) and one task definition
(:mod:`rocket_env.envs.task`)."""

from rocket_env.envs.registration import ENV_IDS, ENV_KWARGS, register_envs, register_envs_when_gymnasium_loads

__all__ = ["ENV_IDS", "ENV_KWARGS", "register_envs", "register_envs_when_gymnasium_loads", "RocketEnv",
           "RocketVectorEnv", "RocketSB3VecEnv", "make_sb3_vec_env", "Task", "make_task", "RocketBatch", "OBS_NAMES",
           "record_episode"]

_LAZY = {
    "RocketEnv": "rocket_env.envs.scalar",
    "RocketVectorEnv": "rocket_env.envs.vector",
    "RocketSB3VecEnv": "rocket_env.envs.sb3",
    "make_sb3_vec_env": "rocket_env.envs.sb3",
    "Task": "rocket_env.envs.task",
    "make_task": "rocket_env.envs.task",
    "RocketBatch": "rocket_env.envs.core",
    "OBS_NAMES": "rocket_env.envs.core",
    "record_episode": "rocket_env.envs.rendering",
}


def __getattr__(name: str):
    """The env classes load on first use, so ``import rocket_env`` stays light."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rocket_env.envs' has no attribute {name!r}")
