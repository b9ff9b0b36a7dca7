"""What importing a layer loads: the light layers and the ``fly`` path stay free of the heavy
libraries they do not use, and ``import rocket_env`` still registers the Gymnasium ids (at once,
or when Gymnasium is imported later). Each check runs in a fresh interpreter; no timing is asserted."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

HEAVY = ("gymnasium", "matplotlib", "torch", "stable_baselines3", "cvxpy", "control")


def _run(code: str) -> dict:
    """Run ``code`` in a fresh interpreter (``sys.argv[1:]`` = HEAVY); its last stdout line is JSON."""
    res = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *HEAVY], capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_config_imports_no_numerical_libraries():
    out = _run("""
        import json, sys
        import rocket_env.config
        print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in {"numba", "scipy", *sys.argv[1:]})))
    """)
    assert out == []


def test_sim_and_fly_modules_import_nothing_heavy():
    # numba itself imports part of scipy: compare with what `import numba` alone loaded
    out = _run("""
        import json, sys
        import numba
        before = set(sys.modules)
        import rocket_env.sim, rocket_env.physics.model, rocket_env.flight_computer.controllers
        import experiments.cli
        experiments.cli.build_parser(command_modules=False)
        new = set(sys.modules) - before
        print(json.dumps({
            "heavy": sorted(m for m in new if m.split(".")[0] in {"scipy", *sys.argv[1:]}),
            "command_modules": sorted(m for m in experiments.cli.COMMAND_MODULES if m in sys.modules),
        }))
    """)
    assert out == {"heavy": [], "command_modules": []}


def test_ids_registered_when_gymnasium_is_imported_after_rocket_env():
    out = _run("""
        import json, sys
        import rocket_env
        loaded_early = "gymnasium" in sys.modules
        import gymnasium as gym
        from rocket_env.envs import ENV_IDS
        env = gym.make("RocketEnv/TVCHold-v0")
        print(json.dumps({"loaded_early": loaded_early, "registered": [i for i in ENV_IDS if i in gym.registry],
                          "env": type(env.unwrapped).__name__,
                          "hooks_left": [type(f).__name__ for f in sys.meta_path if "Gymnasium" in type(f).__name__]}))
    """)
    assert out == {"loaded_early": False, "registered": ["RocketEnv/TVCHold-v0", "RocketEnv/TVCTrack-v0",
                                                        "RocketEnv/FinsTrack-v0"],
                   "env": "RocketEnv", "hooks_left": []}


def test_ids_registered_when_gymnasium_is_imported_first():
    out = _run("""
        import json, sys, warnings
        import gymnasium as gym
        warnings.simplefilter("error")  # registering twice would warn
        import rocket_env
        from rocket_env.envs import ENV_IDS, register_envs_when_gymnasium_loads
        register_envs_when_gymnasium_loads()
        print(json.dumps([i for i in ENV_IDS if i in gym.registry]))
    """)
    assert out == ["RocketEnv/TVCHold-v0", "RocketEnv/TVCTrack-v0", "RocketEnv/FinsTrack-v0"]
