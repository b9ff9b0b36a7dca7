"""rocket-env: model-rocket attitude-control simulator, Gymnasium envs, tuners and baselines.

``import rocket_env`` registers the Gymnasium ids ``RocketEnv/TVCHold-v0``,
``RocketEnv/TVCTrack-v0`` and ``RocketEnv/FinsTrack-v0`` (also reachable without the import as
``gymnasium.make("rocket_env:RocketEnv/TVCHold-v0")``).
"""

from rocket_env.envs.registration import register_envs

__version__ = "0.1.0"

register_envs()
