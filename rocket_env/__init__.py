"""rocket-env: model-rocket attitude-control simulator, Gymnasium envs, tuners and baselines.

``import rocket_env`` registers the Gymnasium ids ``RocketEnv/TVCHold-v0``,
``RocketEnv/TVCTrack-v0`` and ``RocketEnv/FinsTrack-v0`` (also reachable without the import as
``gymnasium.make("rocket_env:RocketEnv/TVCHold-v0")``). It does not import Gymnasium itself: the
ids are registered at once if Gymnasium is already imported, else when its import finishes
(:func:`rocket_env.envs.registration.register_envs_when_gymnasium_loads`), so that tools which never
make an env (``rocket-env fly``) start without it. It first marks numba's cached kernels stale
when the package's compiled sources changed since they were built (:mod:`rocket_env.jit_cache`).
"""

from rocket_env.jit_cache import refresh_stale_caches

refresh_stale_caches()  # before any kernel loads its cached machine code: see rocket_env.jit_cache

from rocket_env.envs.registration import register_envs_when_gymnasium_loads  # noqa: E402

__version__ = "0.1.0"

register_envs_when_gymnasium_loads()
