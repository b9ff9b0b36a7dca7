"""What a newcomer expects of a Gymnasium package: ``spec.max_episode_steps``, ``--version``, a
LICENSE, scenario sets by built-in name."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import rocket_env
from experiments.cli import main, package_version
from rocket_env.envs.registration import ENV_IDS
from rocket_env.envs.scenarios import load_scenarios, scenario_path

ROOT = Path(__file__).resolve().parents[1]
CALM_TVC = dict(wind_speed_m_s=0.0, gust_sd_m_s=0.0, randomize={}, overrides=["actuator.misalignment_deg=0"])


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spec_max_episode_steps_is_the_tasks_time_limit(env_id):
    env = gym.make(env_id)
    ticks = env.unwrapped.task.episode_ticks
    assert ticks > 0 and env.spec.max_episode_steps == ticks
    # no TimeLimit of a fixed length: the registry leaves the limit to the env, whose length follows the kwargs
    assert gym.spec(env_id).max_episode_steps is None
    assert "TimeLimit" not in str(env)
    venv = gym.make_vec(env_id, num_envs=2)
    assert venv.spec.max_episode_steps == ticks


def test_spec_follows_the_kwargs_that_change_the_duration():
    base = gym.make("RocketEnv/TVCHold-v0").spec.max_episode_steps
    longer = gym.make("RocketEnv/TVCHold-v0", after_burnout_s=1.0)
    assert longer.spec.max_episode_steps == base + 50  # 0.5 s more at the 10 ms period
    coarse = gym.make("RocketEnv/TVCHold-v0", controller_dt_s=0.02)
    assert coarse.spec.max_episode_steps == coarse.unwrapped.task.episode_ticks == round(base / 2)
    venv = gym.make_vec("RocketEnv/TVCHold-v0", num_envs=2, after_burnout_s=1.0)
    assert venv.spec.max_episode_steps == base + 50


def run_to_end(env, seed: int = 0) -> tuple[int, bool, bool]:
    env.reset(seed=seed)
    steps = 0
    while True:
        _, _, terminated, truncated, _ = env.step(np.zeros(1, dtype=np.float32))
        steps += 1
        if terminated or truncated:
            return steps, terminated, truncated


def test_episode_ends_at_the_spec_limit_and_a_remade_env_flies_the_same_episode():
    env = gym.make("RocketEnv/TVCHold-v0", after_burnout_s=0.2, **CALM_TVC)
    steps, terminated, truncated = run_to_end(env)
    assert (steps, terminated, truncated) == (env.spec.max_episode_steps, False, True)
    # re-made from its spec, Gymnasium adds a TimeLimit of the same length: it ends on the same step
    again = gym.make(env.spec)
    assert "TimeLimit" in str(again) and again.spec.max_episode_steps == steps
    assert run_to_end(again) == (steps, False, True)


def test_version_flag(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out == f"rocket-env {package_version()}"
    assert re.fullmatch(r"\d+\.\d+\.\d+\S*", package_version())
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert rocket_env.__version__ == pyproject["project"]["version"]


def test_license_file_matches_pyproject():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert pyproject["project"]["license"] == {"text": "MIT"}
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License") and "the rocket-env authors" in text


def test_uv_takes_only_torch_from_the_cpu_index():
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["uv"]
    (index,) = tool["index"]
    assert index == {"name": "pytorch-cpu", "url": "https://download.pytorch.org/whl/cpu", "explicit": True}
    assert tool["sources"] == {"torch": [{"index": "pytorch-cpu"}]}


def test_load_scenarios_by_built_in_name():
    by_name = load_scenarios("tvc_default")
    by_path = load_scenarios(scenario_path("tvc_default"))
    assert by_name.source == by_path.source and len(by_name.scenarios) == len(by_path.scenarios) > 0
    with pytest.raises(ValueError, match=r"no_such_set: scenario file not found \(nor a built-in set: .*tvc_default"):
        load_scenarios("no_such_set")
