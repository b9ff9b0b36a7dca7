"""Training on what is scored: the scenario mixture, residual control, mirror-symmetric policies,
``train --scenarios`` / ``--residual`` end to end, and the shipped reference policy."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rocket_env.envs.rollout import rollout
from rocket_env.envs.scenarios import TrainingMixture, load_scenarios, scenario_set_from_dict
from rocket_env.flight_computer.controllers import SeedPID

GAINS = {"kp": 1.0245, "ki": 0.741, "kd": 0.1268}  # about the Bayesian-tuned PID of tvc_default
TINY_PPO = {"run": {"eval_every": 0, "checkpoint_every": 0, "n_envs": 4},
            "algo": {"n_steps": 128, "batch_size": 256, "n_epochs": 2}, "policy": {"net_arch": [16, 16]}}


@pytest.fixture(scope="module")
def default_set():
    return load_scenarios("tvc_default")


def _episodes(env, steps: int, actions=None) -> list[tuple[int, int, float]]:
    """(scenario, episode seed, episode cost) of every episode that ends within ``steps`` steps."""
    n = env.num_envs
    env.reset()
    done = []
    for _ in range(steps):
        a = np.zeros((n, 1), np.float32) if actions is None else actions(env)
        _, _, _, infos = env.step(a)
        done += [(i["scenario"], i["episode_seed"], i["episode_cost"]) for i in infos if "episode_cost" in i]
    return done


# --- the mixture -----------------------------------------------------------------------------------


def test_mixture_draws_scenarios_by_weight_and_never_a_validation_seed(default_set, monkeypatch):
    raw = {"name": "w", "validation_seed0": 5, "tune_seed0": 10_000,
           "scenario": [{"env": "TVCHold-v0", "episodes": 1, "validation_episodes": 3, "weight": 3.0},
                        {"env": "TVCHold-v0", "episodes": 1, "validation_episodes": 3},
                        {"env": "TVCHold-v0", "episodes": 0, "validation_episodes": 3}]}
    sset = scenario_set_from_dict(raw)
    monkeypatch.setattr(TrainingMixture, "SEED_HIGH", 2010)  # seeds 0..2009: validation seeds 5..2007 get drawn
    mix = TrainingMixture(sset)
    which, seeds = mix.draw(np.random.default_rng(0), 4000)
    assert set(which.tolist()) == {0, 1}  # the held-out scenario (0 tuning episodes) is never trained on
    assert np.mean(which == 0) == pytest.approx(0.75, abs=0.03)  # weight 3 : 1
    assert not set(seeds.tolist()) & set(sset.seeds("validation"))
    with pytest.raises(ValueError, match="no scenario has tuning episodes"):
        TrainingMixture(scenario_set_from_dict({**raw, "scenario": raw["scenario"][2:]}))


def test_mixture_env_episodes_are_the_scalar_tasks_own_and_the_residual_base_flies_exactly_the_pid(default_set):
    from rocket_env.envs.sb3 import RocketSB3VecEnv

    rocket = default_set.scenarios[0].task.rocket
    env = RocketSB3VecEnv(num_envs=6, scenarios=default_set, base_controller=SeedPID.for_rocket(rocket, **GAINS),
                          residual_scale=0.2)
    env.seed(11)
    done = _episodes(env, 1300)  # three episodes a row: autoresets mid-batch included
    assert len(done) >= 12 and len({k for k, _, _ in done}) >= 3
    for k, seed, cost in done:
        ro = rollout(default_set.scenarios[k].task, SeedPID.for_rocket(rocket, **GAINS), [seed])
        assert cost == ro.episode_cost[0]  # zero corrections: the PID's own episode, to the bit
    again = RocketSB3VecEnv(num_envs=6, scenarios=default_set, base_controller=SeedPID.for_rocket(rocket, **GAINS),
                            residual_scale=0.2)
    again.seed(11)
    assert _episodes(again, 1300) == done  # seeded: the same episodes


def test_residual_corrections_are_bounded_by_the_scale():
    from rocket_env.envs.sb3 import make_sb3_vec_env

    kw = {"wind_speed_m_s": 0.0, "gust_sd_m_s": 0.0, "randomize": {"misalignment_rad": (0.0, 0.0)}}
    from rocket_env.config import load_rocket

    pid = SeedPID.for_rocket(load_rocket(None), **GAINS)
    env = make_sb3_vec_env("RocketEnv/TVCHold-v0", n_envs=2, seed=0, base_controller=pid, residual_scale=0.25, **kw)
    env.reset()
    obs, *_ = env.step(np.array([[1.0], [-1.0]], np.float32))  # calm and vertical: the PID commands 0
    assert obs[:, 5].tolist() == [0.25, -0.25]  # last_action: the applied command / full travel
    with pytest.raises(ValueError, match="residual_scale = 0.5 without a base_controller"):
        make_sb3_vec_env("RocketEnv/TVCHold-v0", n_envs=1, residual_scale=0.5)
    with pytest.raises(ValueError, match="scenarios and task kwargs"):
        from rocket_env.envs.sb3 import RocketSB3VecEnv

        RocketSB3VecEnv(num_envs=1, scenarios=load_scenarios("tiny"), wind_speed_m_s=1.0)


# --- mirror-symmetric policies ---------------------------------------------------------------------


def test_mirror_policy_is_odd_and_commands_nothing_when_nothing_disturbs(tmp_path):
    from agents.policy import PolicyController
    from agents.train import train
    from rocket_env.envs.core import OBS_MIRROR_SIGNS

    res = train("ppo", scenarios="tiny", timesteps=1024, out=tmp_path / "run", config=TINY_PPO, progress=False)
    pc = PolicyController(res.model, res.vecnormalize, 0.17)
    x = np.random.default_rng(0).normal(size=(64, 10)).astype(np.float32)
    signs = np.asarray(OBS_MIRROR_SIGNS, dtype=np.float32)
    a = pc.actions(x)
    assert np.abs(a).max() > 0.0 and np.array_equal(pc.actions(x * signs), -a)
    x[:, signs < 0] = 0.0  # every sign-changing feature zero: no command, whatever the time or thrust
    assert np.all(pc.actions(x) == 0.0)
    rms = res.vecnormalize.obs_rms
    assert np.all(rms.mean[signs < 0] == 0.0) and np.all(rms.mean[signs > 0] != 0.0)
    loaded = PolicyController.load(tmp_path / "run")  # the saved actor is the same odd function
    x = np.random.default_rng(1).normal(size=(64, 10)).astype(np.float32)
    assert np.array_equal(loaded.actions(x), pc.actions(x))


def test_mirrored_statistics_are_those_of_the_data_and_its_mirror_image():
    from agents.normalize import MirroredRunningMeanStd

    rng = np.random.default_rng(3)
    data = rng.normal(loc=[2.0, -1.0], scale=[0.5, 2.0], size=(5000, 2))
    rms = MirroredRunningMeanStd(shape=(2,), signs=[-1.0, 1.0])
    for chunk in np.array_split(data, 7):
        rms.update(chunk)
    both = np.concatenate([data, data * [-1.0, 1.0]])
    assert rms.mean[0] == 0.0 and rms.mean[1] == pytest.approx(-1.0, abs=0.1)
    assert rms.var[0] == pytest.approx(both[:, 0].var(), rel=1e-3)
    assert rms.var[1] == pytest.approx(data[:, 1].var(), rel=1e-3)


def test_a_time_limit_ends_the_task_when_not_bootstrapped(tvc_rocket):
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.wrappers import TimeLimitIsTerminal
    from rocket_env.envs.sb3 import make_sb3_vec_env

    calm = {"wind_speed_m_s": 0.0, "gust_sd_m_s": 0.0, "randomize": {"misalignment_rad": (0.0, 0.0)}}

    def ended(wrap: bool) -> list[bool]:  # a PID base and zero corrections: every episode runs to its time limit
        inner = make_sb3_vec_env("RocketEnv/TVCHold-v0", n_envs=2, seed=0, residual_scale=0.2,
                                 base_controller=SeedPID.for_rocket(tvc_rocket, **GAINS), **calm)
        env = TimeLimitIsTerminal(VecMonitor(inner)) if wrap else VecMonitor(inner)
        env.reset()
        flags = []
        for _ in range(inner.task.episode_ticks):
            _, _, dones, infos = env.step(np.zeros((2, 1), np.float32))
            flags += [i["TimeLimit.truncated"] for i, d in zip(infos, dones, strict=True) if d]
        return flags

    assert ended(False) == [True, True]  # the adapter reports the time limit ...
    assert ended(True) == [False, False]  # ... and the wrapper makes it the task's end


# --- train --scenarios / --residual ----------------------------------------------------------------


def test_cli_train_residual_on_scenarios_then_reload_resume_and_evaluate(tmp_path, monkeypatch, capsys, default_set):
    from agents.policy import PolicyController
    from experiments.cli import main

    monkeypatch.chdir(tmp_path)
    tune = tmp_path / "tune.json"
    tune.write_text(json.dumps({"family": "pid", "method": "bayes", "rocket": default_set.scenarios[0].task.rocket.name,
                                "parameters": {**GAINS, "k_damping": 0.0}}))
    cfg = tmp_path / "small.toml"
    cfg.write_text("[run]\neval_every = 1024\ncheckpoint_every = 1024\nn_envs = 4\n[algo]\nn_steps = 128\n"
                   "batch_size = 256\nn_epochs = 2\n[policy]\nnet_arch = [16, 16]\n")
    rc = main(["train", "--scenarios", "tiny", "--residual", f"pid:{tune}", "--residual-scale", "0.3",
               "--timesteps", "1024", "--config", str(cfg), "--out", "run", "--no-progress"])
    assert rc == 0, capsys.readouterr()
    meta = json.loads((tmp_path / "run" / "policy.json").read_text())
    assert meta["residual"] == {"base": "pid", "scale": 0.3, **GAINS, "k_damping": 0.0, "source": str(tune)}
    assert meta["scenarios"]["source"] == "tiny" and meta["rocket_file"] == "tvc"
    cfg_run = json.loads((tmp_path / "run" / "config.json").read_text())
    assert cfg_run["run"]["scenarios"] == "tiny" and cfg_run["run"]["bootstrap_time_limit"] is False
    rows = list((tmp_path / "run" / "eval.csv").read_text().splitlines())
    assert rows[1].split(",")[-1] == str(len(load_scenarios("tiny").seeds("tune")))  # the set's tuning episodes
    pc = PolicyController.load(tmp_path / "run")
    assert pc.residual is not None and pc.residual.spec.scale == 0.3
    # flown through rollout, the saved residual policy is the training env's own closed loop
    from rocket_env.envs.sb3 import RocketSB3VecEnv

    sc = load_scenarios("tiny").scenarios[0]
    seeds = sc.tune_seeds[:3]
    ro = rollout(sc.task, pc, seeds)
    kw = {k: v for k, v in sc.kwargs.items() if k != "name"}
    env = RocketSB3VecEnv(num_envs=len(seeds), base_controller=pc.residual.spec.controller(sc.task.rocket),
                          residual_scale=0.3, name=sc.name, **kw)
    env.seed_rows(seeds)
    obs, costs = env.reset(), {}
    while len(costs) < len(seeds):
        obs, _, _, infos = env.step(pc.actions(obs).reshape(-1, 1))
        costs.update({i: inf["episode_cost"] for i, inf in enumerate(infos)
                      if "episode_cost" in inf and i not in costs})
    np.testing.assert_allclose(ro.episode_cost, [costs[i] for i in range(len(seeds))], rtol=1e-9)
    # resume continues the count with the residual spec; the same total is refused
    rc = main(["train", "--resume", "run", "--timesteps", "2048", "--no-progress"])
    assert rc == 0, capsys.readouterr()
    assert json.loads((tmp_path / "run" / "policy.json").read_text())["num_timesteps"] == 2048
    rc = main(["evaluate", "--policy", "run", "--scenarios", "tiny", "--json", "ev.json"])
    assert rc == 0 and json.loads((tmp_path / "ev.json").read_text())["failure_rate"] == 0.0


@pytest.mark.parametrize(("argv", "match"), [
    (["--scenarios", "tiny", "--env", "TVCHold-v0"], "a scenario set names its own envs"),
    (["--scenarios", "nope"], "scenarios = 'nope'"),
    (["--residual", "lqr"], "--residual 'lqr'; allowed: pid"),
    (["--residual", "pid:missing.json"], "missing.json: cannot read a tune result"),
    (["--residual", "pid", "--residual-scale", "1.5"], "--residual-scale 1.5; allowed: a number > 0 and <= 1"),
    (["--residual", "pid:"], "--residual 'pid:'; allowed: pid"),
    (["--residual-scale", "0.1"], "--residual-scale needs --residual"),
])
def test_train_flag_errors_are_one_line(tmp_path, monkeypatch, capsys, argv, match):
    from experiments.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["train", *argv, "--timesteps", "128", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and __import__("re").search(match, err), err
    assert not (tmp_path / "out").exists()


def test_env_kwargs_beside_scenarios_are_refused():
    from agents.config import ConfigError, load_config

    with pytest.raises(ConfigError, match=r"\[env\] kwargs \['wind_speed_m_s'\] with \[run\] scenarios"):
        load_config("ppo", "TVCHold-v0", {"env": {"wind_speed_m_s": 1.0}}, scenarios="tiny")


def test_torch_keeps_its_thread_count_after_a_parallel_batch():
    import subprocess
    import sys

    code = ("import torch\nfrom agents.actor import set_torch_threads\nset_torch_threads(1)\n"
            "from rocket_env.config import load_rocket\nfrom rocket_env.envs.registration import ENV_KWARGS\n"
            "from rocket_env.envs.rollout import rollout\nfrom rocket_env.envs.task import make_task\n"
            "from rocket_env.flight_computer.controllers import SeedPID\n"
            "task = make_task(**ENV_KWARGS['TVCHold-v0'])\n"
            "rollout(task, SeedPID.for_rocket(load_rocket(None)), list(range(64)))\n"
            "print(torch.get_num_threads())\n")
    # a fresh process: numba's threading layer starts in it (it sets torch's OpenMP thread count when it starts)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "NUMBA_NUM_THREADS": "2"})
    assert out.stdout.strip() == "1"


# --- the shipped reference policy ------------------------------------------------------------------


def test_the_shipped_reference_policy_is_small_data_only_and_flies_calm_air_at_zero_cost(default_set):
    from agents.policy import PolicyController, reference_policy

    ref = reference_policy("tvc_default")
    assert ref is not None, "agents/reference/ holds no policy for tvc_default"
    files = sorted(p.name for p in ref.iterdir())
    assert files == ["actor.pt", "policy.json"]
    assert sum(p.stat().st_size for p in ref.iterdir()) <= 2 * 1024 * 1024
    pc = PolicyController.load(ref)
    meta = pc.meta
    assert meta["scenarios"]["source"] == "tvc_default" and meta["actor"]["mirror_signs"] is not None
    calm = scenario_set_from_dict({"validation_seed0": 500_000, "scenario": [
        {"env": "TVCHold-v0", "episodes": 0, "validation_episodes": 2,
         "kwargs": {"wind_speed_m_s": 0.0, "gust_sd_m_s": 0.0, "randomize": {"misalignment_deg": [0.0, 0.0]}}}]})
    ro = rollout(calm.scenarios[0].task, pc, calm.seeds("validation"))
    assert np.all(ro.episode_cost == 0.0)


def test_bench_flies_the_reference_policy_by_default_and_only_where_it_was_trained(tvc_rocket):
    from agents.policy import reference_policy
    from experiments.bench import _resolve_policy

    assert _resolve_policy(None, tvc_rocket, None, None) == (str(reference_policy("tvc_default")), "")
    assert _resolve_policy("none", tvc_rocket, None, None)[0] is None
    path, why = _resolve_policy(None, tvc_rocket, "active_fins", None)
    assert path is None and "trained for the built-in rocket" in why


def test_a_resumed_mirror_run_keeps_its_mirrored_statistics_and_obs_false_trains(tmp_path):
    from agents.normalize import MirroredRunningMeanStd
    from agents.policy import PolicyController
    from agents.train import train
    from rocket_env.envs.core import OBS_MIRROR_SIGNS

    cfg = {**TINY_PPO, "run": {**TINY_PPO["run"], "checkpoint_every": 512}}
    train("ppo", scenarios="tiny", timesteps=1024, out=tmp_path / "run", config=cfg, progress=False)
    res = train(resume=tmp_path / "run", timesteps=2048, progress=False)
    rms = res.vecnormalize.obs_rms
    odd = np.asarray(OBS_MIRROR_SIGNS) < 0
    assert isinstance(rms, MirroredRunningMeanStd) and np.all(rms.mean[odd] == 0.0)
    x = np.random.default_rng(2).normal(size=(16, 10)).astype(np.float32)
    x[:, odd] = 0.0
    assert np.all(PolicyController.load(tmp_path / "run").actions(x) == 0.0)
    raw = {**TINY_PPO, "normalize": {"obs": False}}  # mirror without observation normalisation
    res = train("ppo", scenarios="tiny", timesteps=512, out=tmp_path / "raw", config=raw, progress=False)
    assert np.all(PolicyController(res.model, res.vecnormalize, 0.17).actions(x) == 0.0)


def test_a_scenario_set_whose_tasks_cannot_share_a_batch_is_refused_before_anything_is_written(tmp_path):
    from agents.config import ConfigError
    from agents.train import train

    sc = tmp_path / "mixed.toml"
    sc.write_text('[[scenario]]\nenv = "TVCHold-v0"\nepisodes = 1\n[[scenario]]\nenv = "FinsTrack-v0"\nepisodes = 1\n')
    with pytest.raises(ConfigError, match=r"scenarios = .*mixed.toml.*cannot share one batch"):
        train("ppo", scenarios=str(sc), timesteps=128, out=tmp_path / "run", config=TINY_PPO, progress=False)
    assert not (tmp_path / "run").exists()
