"""RL agents: configs, PPO and SAC smoke runs that train, save, reload, evaluate and
resume, the saved policy folders (data only: no pickle is written, pickles are opened only when
trusted), the loaded policy as a Controller, and the ``train`` / ``evaluate`` commands."""

from __future__ import annotations

import csv
import json
import math
import pickle
import pickletools
import shutil
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from agents.config import ConfigError, load_config, read_config_file, save_config, to_toml
from rocket_env.envs.registration import ENV_KWARGS
from rocket_env.envs.task import make_task
from rocket_env.sim import SensedState, TrueState

HOLD = "RocketEnv/TVCHold-v0"
# tiny nets and short updates: a smoke run is about structure, not skill
PPO_SMALL = {
    "run": {"checkpoint_every": 1024, "eval_every": 1024, "eval_episodes": 3, "n_envs": 4},
    "algo": {"n_steps": 128, "batch_size": 256, "n_epochs": 2},
    "policy": {"net_arch": [16, 16]},
}
SAC_SMALL = {
    "run": {"checkpoint_every": 480, "eval_every": 0, "n_envs": 4},  # 16 steps per train_freq
    "algo": {"learning_starts": 200, "buffer_size": 5000, "batch_size": 64, "train_freq": 4, "gradient_steps": 1},
    "policy": {"net_arch": [16, 16]},
}


def _obs_batch(n: int = 6, steps: int = 40) -> np.ndarray:
    """Observations as the SB3 adapter returns them, from a few random-action steps."""
    from rocket_env.envs import make_sb3_vec_env

    env = make_sb3_vec_env(HOLD, n_envs=n, seed=7)
    rng = np.random.default_rng(7)
    obs = [env.reset()]
    for _ in range(steps):
        o, *_ = env.step(rng.uniform(-1, 1, (n, 1)).astype(np.float32))
        obs.append(o)
    return np.concatenate(obs)


def _obs_with_extremes() -> np.ndarray:
    """Real observations plus scaled-up rows that hit the normaliser's clip."""
    obs = _obs_batch()
    return np.concatenate([obs, 50.0 * obs[:20], -50.0 * obs[20:40]]).astype(np.float32)


def _csv_rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


class _WritesMarker:
    """A pickle whose loading runs code: it creates the file ``path``."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _malicious_pickle(dest: Path, marker: Path) -> None:
    dest.write_bytes(pickle.dumps(_WritesMarker(marker)))


def _write_pickled_policy(model, vecnormalize, dest: Path, meta: dict) -> None:
    """A policy folder in the old, pickle-based format (format 1): SB3's model.zip and the pickled
    VecNormalize (what earlier versions wrote)."""
    dest.mkdir(parents=True, exist_ok=True)
    model.save(dest / "model.zip")
    vecnormalize.save(str(dest / "vecnormalize.pkl"))
    (dest / "policy.json").write_text(json.dumps({k: v for k, v in meta.items()
                                                  if k not in ("actor", "obs_normalization")} | {"format": 1}))


# the globals the pickle inside a torch.save zip may name: tensor and storage rebuilding only
_TENSOR_GLOBALS = {"collections OrderedDict", "torch._utils _rebuild_tensor_v2"}


def _torch_file_globals(path: Path) -> set[str]:
    """The globals named by the pickle (data.pkl) inside a torch.save file."""
    with zipfile.ZipFile(path) as z:
        (name,) = [n for n in z.namelist() if n.endswith("/data.pkl")]
        ops = list(pickletools.genops(z.read(name)))
    found = set()
    for i, (op, arg, _) in enumerate(ops):
        if op.name in ("GLOBAL", "INST"):
            found.add(str(arg))
        elif op.name == "STACK_GLOBAL":
            found.add(f"{ops[i - 2][1]} {ops[i - 1][1]}")
    return found


def _assert_data_only_policy_folder(d: Path, replay_buffer: bool = False) -> None:
    """A policy folder holds JSON, tensor files and plain arrays: nothing that unpickles objects."""
    import torch

    names = sorted(p.name for p in d.iterdir() if p.is_file())
    expected = ["actor.pt", "policy.json", "training.json", "training.pt"]
    assert [n for n in names if n in expected or n.endswith((".zip", ".pkl", ".npz", ".pt"))] == sorted(
        expected + (["replay_buffer.npz"] if replay_buffer else []))
    for name in ("policy.json", "training.json"):
        json.loads((d / name).read_text())
        with pytest.raises(Exception):  # noqa: B017 (JSON text is no pickle stream)
            list(pickletools.genops((d / name).read_bytes()))
    for name in ("actor.pt", "training.pt"):
        torch.load(d / name, weights_only=True)
        extra = {g for g in _torch_file_globals(d / name) if g not in _TENSOR_GLOBALS
                 and not (g.startswith("torch ") and g.endswith("Storage"))}
        assert not extra, (name, extra)
    if replay_buffer:
        with np.load(d / "replay_buffer.npz", allow_pickle=False) as z:
            assert {z[k].dtype.kind for k in z.files} <= set("biuf")


# --- configs (fast) --------------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("env", ["TVCHold-v0", "TVCTrack-v0", "FinsTrack-v0"])
def test_every_default_config_loads_and_builds_its_task(algo, env):
    cfg = load_config(algo, env)
    assert cfg["run"]["algo"] == algo and cfg["run"]["env"] == f"RocketEnv/{env}"
    make_task(**{**ENV_KWARGS[env], **cfg.get("env", {})})


def test_user_config_overrides_keys_and_flags_override_the_file(tmp_path):
    f = tmp_path / "my.toml"
    f.write_text("[run]\nn_envs = 8\ntimesteps = 5000\n[algo]\ngamma = 0.98\n[env]\nwind_speed_m_s = [0.0, 1.0]\n")
    cfg = load_config("ppo", "TVCHold-v0", f, timesteps=777)
    assert cfg["run"]["n_envs"] == 8 and cfg["run"]["timesteps"] == 777 and cfg["algo"]["gamma"] == 0.98
    assert cfg["algo"]["learning_rate"] == 3e-4  # untouched defaults stay
    assert cfg["env"] == {"wind_speed_m_s": [0.0, 1.0]}


@pytest.mark.parametrize(("text", "match"), [
    ("[algo]\nlearnin_rate = 0.1\n", r"unknown key \[algo\] 'learnin_rate' for ppo; allowed: .*learning_rate"),
    ("[algo]\nbuffer_size = 10\n", r"unknown key \[algo\] 'buffer_size' for ppo"),
    ("[polcy]\nnet_arch = [8]\n", r"unknown table \[polcy\]"),
    ("[run]\nn_envs = 0\n", r"\[run\] n_envs = 0; allowed: an integer >= 1"),
    ("[algo]\ngamma = 1.5\n", r"\[algo\] gamma = 1.5; allowed: a finite number > 0 <= 1"),
    ("[policy]\nnet_arch = [64, -1]\n", r"\[policy\] net_arch = \[64, -1\]"),
    ("[policy]\nactivation = 'sigmoid'\n", r"activation = 'sigmoid'; allowed: one of 'tanh'"),
    ("[env]\nwind = 3\n", r"unknown env kwarg \[env\] 'wind'; allowed: .*wind_speed_m_s"),
    ("[run]\nalgo = 'sac'\n", r"algo = 'sac' but the run trains 'ppo'"),
    ("[algo]\nbatch_size = 100000\n", r"batch_size = 100000 is larger than n_steps x n_envs"),
    ("[run\n", r"cannot parse"),
])
def test_bad_config_values_name_the_key_and_what_is_allowed(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_config("ppo", "TVCHold-v0", f)
    assert "bad.toml" in str(exc.value)


def test_bad_algo_or_env_is_an_error():
    with pytest.raises(ConfigError, match="algo = 'dqn'; allowed: ppo, sac"):
        load_config("dqn", "TVCHold-v0")
    with pytest.raises(ConfigError, match="env = 'Nope-v0'; allowed: RocketEnv/TVCHold-v0"):
        load_config("ppo", "Nope-v0")


def test_saved_config_toml_reads_back_as_the_json(tmp_path):
    cfg = load_config("sac", "TVCHold-v0", {"env": {"randomize": {"theta0_rad": [-0.01, 0.01]},
                                                    "setpoint": "zero", "gust_sd_m_s": 0.2}})
    save_config(cfg, tmp_path)
    assert json.loads((tmp_path / "config.json").read_text()) == cfg
    assert tomllib.loads((tmp_path / "config.toml").read_text()) == cfg
    assert read_config_file(tmp_path / "config.toml") == cfg
    assert "inf" in to_toml({"run": {"x": math.inf}})


def test_policy_controller_needs_the_env_features_and_zeroes_inactive_rows():
    from agents.policy import PolicyController

    class Fixed:  # stands in for an SB3 model
        observation_space = type("S", (), {"shape": (10,)})()

        def predict(self, x, deterministic=False):
            assert deterministic
            return np.full((x.shape[0], 1), 0.5, dtype=np.float32), None

    pc = PolicyController(Fixed(), None, max_angle_rad=0.2)
    n = 3
    true = TrueState(t_s=0.0, theta_rad=np.zeros(n), q_rad_s=np.zeros(n), altitude_m=np.zeros(n),
                     vx_m_s=np.zeros(n), vz_m_s=np.zeros(n), actuator_rad=np.zeros(n),
                     active=np.array([True, False, True]))
    with pytest.raises(ValueError, match="SensedState.features.*rollout"):
        pc.act(true)
    obs = SensedState(t_s=0.0, theta_rad=np.zeros(n), q_rad_s=np.zeros(n), actuator_rad=np.zeros(n),
                      active=np.array([True, False, True]))
    with pytest.raises(ValueError, match="SensedState.features.*rollout"):
        pc.act(obs)
    obs.features = np.zeros((n, 10), dtype=np.float32)
    np.testing.assert_array_equal(pc.act(obs), [0.1, 0.0, 0.1])
    assert pc(np.zeros(10)).shape == (1,)
    with pytest.raises(ValueError, match="max_angle_rad"):
        PolicyController(Fixed(), None, max_angle_rad=0.0)


def test_evaluate_reads_the_scenario_format_and_built_in_sets(tmp_path):
    from agents.evaluate import default_scenarios, read_scenarios

    f = tmp_path / "sc.toml"
    f.write_text('[[scenario]]\nname = "calm"\nenv = "TVCHold-v0"\nvalidation_episodes = 2\n'
                 '[scenario.kwargs]\nwind_speed_m_s = 0.0\n')
    (calm,) = read_scenarios(f).scenarios
    assert (calm.name, calm.env_id, calm.validation_seeds) == ("calm", HOLD, [100_000, 100_001])
    assert calm.kwargs["wind_speed_m_s"] == 0.0
    tiny = read_scenarios("tiny")
    assert [sc.validation_seeds for sc in tiny.scenarios] == [[100000, 100001, 100002], [101000, 101001, 101002]]
    f.write_text('[[scenario]]\nenv = "TVCHold-v0"\nweight = 0\n')
    with pytest.raises(ConfigError, match="weight = 0; allowed: a number > 0"):
        read_scenarios(f)
    f.write_text('[[scenario]]\nenv = "TVCHold-v0"\nvalidation_episodes = 0\n')
    with pytest.raises(ConfigError, match="no scenario has validation episodes"):
        read_scenarios(f)
    with pytest.raises(ValueError, match="not a file nor a built-in set"):
        read_scenarios(tmp_path / "missing.toml")
    held = default_scenarios(HOLD, {"gust_sd_m_s": 0.0}, seeds=[1, 2])
    (sc,) = held.scenarios
    assert sc.validation_seeds == [1, 2] and sc.kwargs["gust_sd_m_s"] == 0.0 and sc.tune_seeds == []


@pytest.mark.parametrize(("old", "seeds_note"), [
    ('[[scenario]]\nname = "calm"\nwind_speed_m_s = 0.0\nseeds = [1, 2]\n'
     '[[scenario]]\nenv = "TVCTrack-v0"\nn_episodes = 3\nseed0 = 1001\nweight = 2.0\n', "the same seeds"),
    ('[[scenario]]\nwind_speed_m_s = 1.0\nseeds = [7, 3]\n', "seed lists have no equivalent"),
])
def test_an_old_evaluate_scenario_file_is_an_error_that_shows_the_converted_file(tmp_path, old, seeds_note):
    from agents.evaluate import read_scenarios
    from rocket_env.envs.scenarios import load_scenarios

    f = tmp_path / "old.toml"
    f.write_text(old)
    with pytest.raises(ConfigError, match="old evaluate scenario format") as exc:
        read_scenarios(f, HOLD, {"gust_sd_m_s": 0.1})
    msg = str(exc.value)
    assert "\n" not in msg and seeds_note in msg and "kwargs" in msg
    # the statements between backticks are the converted file: it reads, with the old scenarios' kwargs
    new = tmp_path / "new.toml"
    new.write_text("\n".join(msg.split("`")[1::2]) + "\n")
    scen = load_scenarios(new)
    first = scen.scenarios[0]
    assert first.env_id == HOLD and first.kwargs["gust_sd_m_s"] == 0.1  # the policy's training kwargs came along
    if seeds_note == "the same seeds":
        assert [sc.validation_seeds for sc in scen.scenarios] == [[1, 2], [1001, 1002, 1003]]
        assert scen.scenarios[1].env_id == "RocketEnv/TVCTrack-v0" and scen.scenarios[1].weight == 2.0
        assert "gust_sd_m_s" not in scen.scenarios[1].kwargs  # another env: its registered kwargs only


# --- PPO: train, save, reload, evaluate, resume -------------------------------------------------------


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    from agents.train import train

    out = tmp_path_factory.mktemp("ppo") / "run"
    res = train("ppo", HOLD, timesteps=2048, seed=3, config=PPO_SMALL, out=out, progress=False)
    return res


@pytest.mark.slow
def test_ppo_smoke_run_saves_a_complete_run_folder(ppo_run):
    d = ppo_run.run_dir
    assert ppo_run.num_timesteps == 2048
    for name in ("policy.json", "actor.pt", "training.pt", "training.json", "config.json", "config.toml",
                 "progress.csv", "eval.csv"):
        assert (d / name).is_file(), name
    assert json.loads((d / "config.json").read_text()) == ppo_run.config
    meta = json.loads((d / "policy.json").read_text())
    assert meta["num_timesteps"] == 2048 and meta["algo"] == "ppo" and meta["env"] == HOLD
    assert meta["max_angle_rad"] == pytest.approx(math.radians(10.0))
    assert meta["actor"]["hidden"] == [16, 16] and meta["actor"]["activation"] == "tanh"
    assert (meta["actor"]["obs_dim"], meta["actor"]["action_dim"]) == (len(meta["obs_names"]), 1)
    rms = ppo_run.vecnormalize.obs_rms  # float64 statistics, exactly
    norm = meta["obs_normalization"]
    assert norm["mean"] == rms.mean.tolist() and norm["var"] == rms.var.tolist() and norm["clip_obs"] == 10.0
    ckpts = sorted(p.name for p in (d / "checkpoints").iterdir())
    assert ckpts == ["step_0000001024"]  # taken at the start of the second rollout
    assert (d / "best" / "policy.json").is_file()
    # data only, everywhere: no .zip / .pkl written, every file read without unpickling objects
    assert not [p for p in d.rglob("*") if p.suffix in (".zip", ".pkl")]
    for folder in (d, d / "best", d / "checkpoints" / "step_0000001024"):
        _assert_data_only_policy_folder(folder)
    assert (d / "actor.pt").stat().st_size < 20_000  # the deployable part stays small
    evals = _csv_rows(d / "eval.csv")
    assert [int(r["total_timesteps"]) for r in evals] == [1024, 2048]
    rows = _csv_rows(d / "progress.csv")
    assert [int(r["time/total_timesteps"]) for r in rows] == [512, 1024, 1536, 2048]
    assert "eval/mean_cost" in rows[0] and "train/episode_cost" in rows[0]


@pytest.mark.slow
def test_loaded_ppo_policy_acts_exactly_as_the_in_memory_model(ppo_run, hold_task):
    from agents.actor import TorchActor
    from agents.policy import PolicyController
    from rocket_env.envs.rollout import rollout

    loaded = PolicyController.load(ppo_run.run_dir)
    assert isinstance(loaded.actor, TorchActor) and loaded.model is None  # no SB3 model behind it
    obs = _obs_with_extremes()
    expected, _ = ppo_run.model.predict(ppo_run.vecnormalize.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(loaded.actions(obs), np.clip(expected.reshape(-1), -1.0, 1.0))
    assert np.abs(ppo_run.vecnormalize.normalize_obs(obs)).max() == 10.0  # the clip was exercised
    mem = PolicyController(ppo_run.model, ppo_run.vecnormalize, math.radians(10.0))
    np.testing.assert_array_equal(loaded.actions(obs), mem.actions(obs))
    # flown by the rollout harness: the same episodes, to the bit
    a, b = rollout(hold_task, mem, [1, 2, 3]), rollout(hold_task, loaded, [1, 2, 3])
    np.testing.assert_array_equal(a.theta_rad, b.theta_rad)
    np.testing.assert_array_equal(a.episode_cost, b.episode_cost)


@pytest.mark.slow
def test_evaluate_a_saved_ppo_policy(ppo_run):
    from agents.evaluate import evaluate

    res = evaluate(ppo_run.run_dir, seeds=[10_000, 10_001])
    assert res["n_episodes"] == 2 and math.isfinite(res["mean_cost"]) and 0.0 <= res["failure_rate"] <= 1.0
    m = res["scenarios"][0]["metrics"]
    for key in ("cost", "attitude_rmse_rad", "max_deflection_rad", "time_in_saturation_s", "cost_attitude"):
        assert key in m
    assert res["mean_cost"] == pytest.approx(m["cost"])


@pytest.mark.slow
def test_resume_continues_the_step_count(ppo_run, tmp_path):
    import shutil

    from agents.run_dir import latest_policy_dir
    from agents.train import train

    d = tmp_path / "run"
    shutil.copytree(ppo_run.run_dir, d)
    # a run killed after its checkpoint: no final policy, the newest checkpoint is where it goes on
    for name in ("policy.json", "actor.pt", "training.pt", "training.json"):
        (d / name).unlink()
    assert latest_policy_dir(d) == d / "checkpoints" / "step_0000001024"
    res = train(resume=d, timesteps=2560, progress=False)
    assert res.num_timesteps == 2560
    assert json.loads((d / "policy.json").read_text())["num_timesteps"] == 2560
    assert json.loads((d / "config.json").read_text())["run"]["timesteps"] == 2560
    steps = [int(r["time/total_timesteps"]) for r in _csv_rows(d / "progress.csv")]
    assert steps == [512, 1024, 1536, 2048, 2560]  # rows after the checkpoint were replaced, then continued
    assert [int(r["total_timesteps"]) for r in _csv_rows(d / "eval.csv")] == [1024, 2048, 2560]
    with pytest.raises(ConfigError, match="already has 2560 steps"):
        train(resume=d, progress=False)
    with pytest.raises(ConfigError, match="n_envs = 8 differs"):
        train(resume=d, timesteps=4000, n_envs=8, progress=False)
    with pytest.raises(ConfigError, match="already holds a run"):
        train("ppo", HOLD, timesteps=100, out=d, progress=False)


# --- SAC ---------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_sac_smoke_run_trains_saves_reloads_evaluates_and_resumes(tmp_path):
    from agents.evaluate import evaluate
    from agents.policy import PolicyController
    from agents.train import train

    d = tmp_path / "sac"
    res = train("sac", HOLD, timesteps=960, seed=1, config=SAC_SMALL, out=d, progress=False)
    assert res.num_timesteps == 960 and (d / "training.json").is_file()
    ckpt = d / "checkpoints" / "step_0000000480"
    assert (ckpt / "replay_buffer.npz").is_file()  # the newest checkpoint's buffer (and the final one's)
    assert not [p for p in d.rglob("*") if p.suffix in (".zip", ".pkl")]
    _assert_data_only_policy_folder(d, replay_buffer=True)
    _assert_data_only_policy_folder(ckpt, replay_buffer=True)
    loaded = PolicyController.load(d)
    assert loaded.model is None and json.loads((d / "policy.json").read_text())["actor"]["activation"] == "relu"
    obs = _obs_with_extremes()
    expected, _ = res.model.predict(res.vecnormalize.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(loaded.actions(obs), np.clip(expected.reshape(-1), -1.0, 1.0))
    ev = evaluate(d, seeds=[10_000])
    assert math.isfinite(ev["mean_cost"]) and ev["algo"] == "sac"
    res2 = train(resume=d, timesteps=1440, progress=False)  # from the final policy (960), not the checkpoint
    assert res2.num_timesteps == 1440 and res2.model.replay_buffer.size() == 1440 // 4  # the buffer went on too


# --- saved policies: data only; pickles only when trusted --------------------------------------------


@pytest.mark.slow
def test_policy_json_and_actor_pt_alone_fly_without_sb3(ppo_run, tmp_path):
    # the deployable part of a policy folder, loaded in a fresh interpreter: SB3 is never imported
    d = tmp_path / "deployed"
    d.mkdir()
    for name in ("policy.json", "actor.pt"):
        shutil.copy(ppo_run.run_dir / name, d / name)
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        import json, sys
        import numpy as np
        from agents.policy import PolicyController
        pc = PolicyController.load({str(d)!r})
        a = pc.actions(np.zeros((3, pc.actor.obs_dim), dtype=np.float32))
        print(json.dumps({{"sb3": "stable_baselines3" in sys.modules, "shape": list(a.shape)}}))
    """)], capture_output=True, text=True, check=True, cwd=Path(__file__).resolve().parents[1])
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"sb3": False, "shape": [3]}


@pytest.mark.slow
def test_a_pickle_folder_is_refused_unless_trusted(ppo_run, tmp_path):
    from agents.policy import PolicyController

    meta = json.loads((ppo_run.run_dir / "policy.json").read_text())
    old = tmp_path / "old"
    _write_pickled_policy(ppo_run.model, ppo_run.vecnormalize, old, meta)
    with pytest.raises(ConfigError) as exc:
        PolicyController.load(old)
    msg = str(exc.value)
    assert "\n" not in msg and str(old) in msg and "model.zip, vecnormalize.pkl" in msg
    assert "run arbitrary code" in msg and "--trust-pickle" in msg and "trust_pickle=True" in msg
    # trusted: the old path (SB3's load) gives the same actions
    trusted = PolicyController.load(old, trust_pickle=True)
    assert trusted.model is not None and trusted.source == old
    obs = _obs_with_extremes()
    np.testing.assert_array_equal(trusted.actions(obs), PolicyController.load(ppo_run.run_dir).actions(obs))
    # a bare SB3 model.zip (no policy.json) is refused alike
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(old / "model.zip", bare / "model.zip")
    with pytest.raises(ConfigError, match=r"bare: model.zip is a pickle .* can run arbitrary code"):
        PolicyController.load(bare)


def test_a_crafted_pickle_folder_is_refused_without_running_it(tmp_path):
    import base64

    from agents.policy import PolicyController

    d, marker = tmp_path / "evil", tmp_path / "ran"
    d.mkdir()
    (d / "policy.json").write_text(json.dumps({"format": 1, "algo": "ppo", "max_angle_rad": 0.17,
                                               "num_timesteps": 10}))
    _malicious_pickle(d / "vecnormalize.pkl", marker)
    with zipfile.ZipFile(d / "model.zip", "w") as z:  # SB3's layout: "data" is JSON of base64 (cloud)pickles
        evil = base64.b64encode(pickle.dumps(_WritesMarker(marker))).decode()
        z.writestr("data", json.dumps({"policy_class": {":type:": "<class 'type'>", ":serialized:": evil}}))
    run = tmp_path / "run"  # a run folder whose final policy is that folder's content
    shutil.copytree(d, run)
    (run / "config.json").write_text("{}")
    for folder in (d, run):
        with pytest.raises(ConfigError, match="model.zip, vecnormalize.pkl are pickles") as exc:
            PolicyController.load(folder)
        assert str(folder) in str(exc.value)
    assert not marker.exists()
    # trusted, the old path opens the pickles and the code runs: why it must be asked for
    with pytest.raises(Exception):  # noqa: B017 (the crafted model.zip is no SB3 model)
        PolicyController.load(d, trust_pickle=True)
    assert marker.exists()


@pytest.mark.slow
def test_a_safe_folder_never_opens_the_pickles_beside_it(ppo_run, tmp_path):
    from agents.policy import PolicyController

    d, marker = tmp_path / "best", tmp_path / "ran"
    shutil.copytree(ppo_run.run_dir / "best", d)
    for name in ("model.zip", "vecnormalize.pkl", "replay_buffer.pkl"):
        _malicious_pickle(d / name, marker)
    pc = PolicyController.load(d)
    pc.actions(_obs_batch(n=2, steps=2))
    assert not marker.exists() and pc.source == d


@pytest.mark.slow
@pytest.mark.parametrize(("damage", "match"), [
    ("policy_truncated", r"policy.json: not readable JSON \(JSONDecodeError"),
    ("policy_algo", r"policy.json: algo = 'dqn'; allowed: ppo, sac"),
    ("policy_no_actor", r"policy.json: actor = None; allowed: a table"),
    ("policy_hidden", r"actor.pt: tensors .* unexpected, .* missing for the ppo actor of policy.json"),
    ("policy_norm", r"policy.json: obs_normalization.mean = .*; allowed: \d+ finite numbers"),
    ("actor_missing", r"actor.pt: missing"),
    ("actor_truncated", r"actor.pt: not a tensor file that torch.load\(weights_only=True\) reads"),
    ("actor_pickle", r"actor.pt: not a tensor file that torch.load\(weights_only=True\) reads \(UnpicklingError"),
    ("actor_list", r"actor.pt: not a dict of tensors"),
    ("actor_shape", r"actor.pt: action_net.weight is torch.float32 \(1, 3\); allowed: float32 \(1, 16\)"),
])
def test_a_broken_policy_folder_is_a_one_line_error_naming_the_file(ppo_run, tmp_path, damage, match):
    import torch

    from agents.policy import PolicyController

    d, marker = tmp_path / "p", tmp_path / "ran"
    shutil.copytree(ppo_run.run_dir / "best", d)
    meta = json.loads((d / "policy.json").read_text())
    kind, what = damage.split("_", 1)
    if damage == "policy_truncated":
        (d / "policy.json").write_text((d / "policy.json").read_text()[:100])
    elif kind == "policy":
        if what == "algo":
            meta["algo"] = "dqn"
        elif what == "no_actor":
            del meta["actor"]
        elif what == "hidden":
            meta["actor"]["hidden"] = [16, 16, 16]
        else:
            meta["obs_normalization"]["mean"] = meta["obs_normalization"]["mean"][:-1]
        (d / "policy.json").write_text(json.dumps(meta))
    elif what == "missing":
        (d / "actor.pt").unlink()
    elif what == "truncated":
        (d / "actor.pt").write_bytes((d / "actor.pt").read_bytes()[:500])
    elif what == "pickle":
        _malicious_pickle(d / "actor.pt", marker)
    elif what == "list":
        torch.save([torch.zeros(3)], d / "actor.pt")
    else:
        t = torch.load(d / "actor.pt", weights_only=True)
        t["action_net.weight"] = torch.zeros(1, 3)
        torch.save(t, d / "actor.pt")
    with pytest.raises(ConfigError, match=match) as exc:
        PolicyController.load(d)
    assert "\n" not in str(exc.value)
    assert not marker.exists()


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "changes", "actor"), [
    ("ppo", {"policy": {"net_arch": []}, "normalize": {"obs": False, "reward": False}},
     {"hidden": [], "activation": None}),
    ("ppo", {"policy": {"net_arch": {"pi": [8], "vf": [16, 16]}, "activation": "elu"}, "algo": {"use_sde": True}},
     {"hidden": [8], "activation": "elu"}),
    ("sac", {"policy": {"net_arch": [8, 8], "activation": "leaky_relu"}, "algo": {"use_sde": True, "ent_coef": 0.1}},
     {"hidden": [8, 8], "activation": "leaky_relu", "mean_clip": 2.0}),  # gSDE: SB3's Hardtanh after mu
])
def test_every_actor_structure_reloads_exactly_and_resumes(tmp_path, algo, changes, actor):
    from agents.policy import PolicyController
    from agents.train import train

    base = PPO_SMALL if algo == "ppo" else SAC_SMALL
    cfg = {k: {**base.get(k, {}), **changes.get(k, {})} for k in {*base, *changes}}
    cfg["policy"] = changes.get("policy", base["policy"])
    cfg["run"] = {**cfg["run"], "eval_every": 0, "checkpoint_every": 0}
    steps = 1024 if algo == "ppo" else 480
    res = train(algo, HOLD, timesteps=steps, seed=2, config=cfg, out=tmp_path / "r", progress=False)
    meta = json.loads((tmp_path / "r" / "policy.json").read_text())
    assert {k: meta["actor"][k] for k in actor} == actor
    loaded = PolicyController.load(tmp_path / "r")
    obs = _obs_with_extremes()
    x = res.vecnormalize.normalize_obs(obs) if res.vecnormalize.norm_obs else obs
    expected, _ = res.model.predict(x, deterministic=True)
    np.testing.assert_array_equal(loaded.actions(obs), np.clip(expected.reshape(-1), -1.0, 1.0))
    assert (loaded.normalizer is None) == (not res.vecnormalize.norm_obs)
    assert train(resume=tmp_path / "r", timesteps=2 * steps, progress=False).num_timesteps == 2 * steps


@pytest.mark.slow
@pytest.mark.parametrize(("damage", "match"), [
    ("weights_pickle", r"training.pt: not a file that torch.load\(weights_only=True\) reads \(UnpicklingError"),
    ("weights_list", r"training.pt: not a dict with params and pytorch_variables"),
    ("weights_missing", r"training.pt: missing"),
    ("state_truncated", r"training.json: not readable JSON"),
    ("state_counter", r"training.json: n_updates = -1; allowed: an integer >= 0"),
])
def test_a_broken_training_state_stops_a_resume_with_a_one_line_error(ppo_run, tmp_path, damage, match):
    import torch

    from agents.train import train

    d, marker = tmp_path / "run", tmp_path / "ran"
    shutil.copytree(ppo_run.run_dir, d)
    if damage == "weights_pickle":
        _malicious_pickle(d / "training.pt", marker)
    elif damage == "weights_list":
        torch.save([torch.zeros(2)], d / "training.pt")
    elif damage == "weights_missing":
        (d / "training.pt").unlink()
    elif damage == "state_truncated":
        (d / "training.json").write_text((d / "training.json").read_text()[:80])
    else:
        doc = json.loads((d / "training.json").read_text())
        doc["n_updates"] = -1
        (d / "training.json").write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=match) as exc:
        train(resume=d, timesteps=2560, progress=False)
    assert "\n" not in str(exc.value) and not marker.exists()


def _train_writing_both_formats(monkeypatch, algo: str, out: Path):
    """A smoke run whose every policy folder also holds the old format's pickles (as SB3 saves them)."""
    import agents.callbacks
    import agents.run_dir
    import agents.train
    from agents.train import train

    write = agents.run_dir.write_policy_dir

    def both(dest, model, vecnormalize, meta, replay_buffer=False, in_place=False):
        write(dest, model, vecnormalize, meta, replay_buffer=replay_buffer, in_place=in_place)
        model.save(dest / "model.zip")
        vecnormalize.save(str(dest / "vecnormalize.pkl"))
        if replay_buffer and getattr(model, "replay_buffer", None) is not None:
            model.save_replay_buffer(dest / "replay_buffer.pkl")

    with monkeypatch.context() as m:
        m.setattr(agents.callbacks, "write_policy_dir", both)
        m.setattr(agents.train, "write_policy_dir", both)
        if algo == "ppo":
            cfg = {**PPO_SMALL, "run": {**PPO_SMALL["run"], "lr_schedule": "linear"}, "normalize": {"window": 3000}}
            return train("ppo", HOLD, timesteps=2048, seed=5, config=cfg, out=out, progress=False)
        return train("sac", HOLD, timesteps=960, seed=5, config={**SAC_SMALL, "run": {**SAC_SMALL["run"],
                     "eval_every": 480, "eval_episodes": 2}}, out=out, progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_resume_from_the_safe_files_continues_exactly_as_from_sb3s_pickles(monkeypatch, tmp_path, algo):
    import torch

    from agents.train import train

    base = tmp_path / "run"
    _train_writing_both_formats(monkeypatch, algo, base)
    more = 3072 if algo == "ppo" else 1440
    runs = {}
    for fmt, drop in (("pickle", ("actor.pt", "training.pt", "training.json", "replay_buffer.npz")),
                      ("safe", ("model.zip", "vecnormalize.pkl", "replay_buffer.pkl"))):
        d = tmp_path / fmt
        shutil.copytree(base, d)
        for p in [p for p in d.rglob("*") if p.name in drop]:
            p.unlink()
        for name in ("policy.json", *drop, "actor.pt", "training.pt", "training.json", "model.zip"):  # killed
            (d / name).unlink(missing_ok=True)
        if fmt == "pickle":
            with pytest.raises(ConfigError, match=r"step_\d+: model.zip, .*vecnormalize.pkl are pickles") as exc:
                train(resume=d, timesteps=more, progress=False)
            assert "\n" not in str(exc.value)
            assert json.loads((d / "config.json").read_text())["run"]["timesteps"] != more  # nothing written
        runs[fmt] = (d, train(resume=d, timesteps=more, progress=False, trust_pickle=fmt == "pickle"))
    (dp, rp), (ds, rs) = runs["pickle"], runs["safe"]
    assert rp.num_timesteps == rs.num_timesteps >= more
    pp, ps = rp.model.get_parameters(), rs.model.get_parameters()
    assert set(pp) == set(ps)
    for name in pp:
        if name.endswith("optimizer"):
            assert pp[name]["param_groups"] == ps[name]["param_groups"]
            a, b = pp[name]["state"], ps[name]["state"]
            assert a.keys() == b.keys() and all(torch.equal(a[i][k], b[i][k]) for i in a for k in a[i])
        else:
            assert all(torch.equal(pp[name][k], ps[name][k]) for k in pp[name]), name
    for stats in ("obs_rms", "ret_rms"):
        a, b = getattr(rp.vecnormalize, stats), getattr(rs.vecnormalize, stats)
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.var, b.var) and a.count == b.count
    if algo == "sac":
        assert torch.equal(rp.model.log_ent_coef, rs.model.log_ent_coef)
        assert rp.model.replay_buffer.pos == rs.model.replay_buffer.pos
        assert np.array_equal(rp.model.replay_buffer.observations, rs.model.replay_buffer.observations)

    def log(path, skip):
        return [{k: v for k, v in r.items() if not k.startswith(skip)} for r in _csv_rows(path)]

    assert log(dp / "progress.csv", "time/") == log(ds / "progress.csv", "time/")  # the log's means too
    assert log(dp / "eval.csv", "wall_s") == log(ds / "eval.csv", "wall_s")
    # the resumed old-format run now saves the safe format; its older checkpoints keep their pickles
    _assert_data_only_policy_folder(dp, replay_buffer=algo == "sac")
    assert not (dp / "model.zip").exists()


# --- the command line --------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_train_then_evaluate_json(tmp_path, monkeypatch, capsys):
    from experiments.cli import main

    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "small.toml"
    cfg.write_text("[run]\neval_every = 0\ncheckpoint_every = 0\n[algo]\nn_steps = 128\nbatch_size = 256\n"
                   "n_epochs = 2\n[policy]\nnet_arch = [16, 16]\n")
    rc = main(["train", "--algo", "ppo", "--env", HOLD, "--timesteps", "2048", "--n-envs", "8", "--config", str(cfg),
               "--out", "run", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "2,048 steps" in out and (tmp_path / "run" / "actor.pt").is_file() and "actor.pt" in out
    assert not list((tmp_path / "run").glob("*.zip")) and not list((tmp_path / "run").glob("*.pkl"))
    sc = tmp_path / "sc.toml"
    sc.write_text('[[scenario]]\nname = "calm"\nenv = "TVCHold-v0"\nvalidation_episodes = 2\n'
                  '[scenario.kwargs]\nwind_speed_m_s = 0.0\n'
                  '[[scenario]]\nname = "windy"\nenv = "TVCHold-v0"\nvalidation_episodes = 1\n'
                  '[scenario.kwargs]\nwind_speed_m_s = 4.0\n')
    rc = main(["evaluate", "--policy", "run", "--scenarios", str(sc), "--json", "ev.json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    doc = json.loads((tmp_path / "ev.json").read_text())
    assert doc["n_episodes"] == 3 and [s["name"] for s in doc["scenarios"]] == ["calm", "windy"]
    calm, windy = (np.mean(s["episode_cost"]) for s in doc["scenarios"])
    assert doc["mean_cost"] == pytest.approx((calm + windy) / 2)  # each scenario weighs the same
    assert "mean_cost" in out and "calm" in out
    # a built-in set, by name as for tune and bench: its validation episodes are flown
    rc = main(["evaluate", "--policy", "run", "--scenarios", "tiny", "--json", "tiny.json"])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((tmp_path / "tiny.json").read_text())
    assert [s["seeds"] for s in doc["scenarios"]] == [[100000, 100001, 100002], [101000, 101001, 101002]]
    # a policy folder in the old pickle-based format: exit 2, one line; with --trust-pickle it loads
    old = tmp_path / "old"
    old.mkdir()
    _malicious_pickle(old / "vecnormalize.pkl", tmp_path / "ran")
    shutil.copy(tmp_path / "run" / "policy.json", old / "policy.json")
    (old / "model.zip").write_bytes(b"PK")
    assert main(["evaluate", "--policy", "old", "--seeds", "1..2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "old: model.zip, vecnormalize.pkl are pickles" in err and "--trust-pickle" in err
    assert not (tmp_path / "ran").exists()
    # a file in the old evaluate format: exit 2, one line saying how to convert it
    sc.write_text('[[scenario]]\nname = "calm"\nwind_speed_m_s = 0.0\nseeds = [5, 6]\n')
    assert main(["evaluate", "--policy", "run", "--scenarios", str(sc)]) == 2
    err = capsys.readouterr().err
    assert "old evaluate scenario format" in err and "scenario = [{ name = \"calm\"" in err


def test_cli_errors_exit_2_with_a_message(tmp_path, monkeypatch, capsys):
    from experiments.cli import main

    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad_env.toml"
    bad.write_text("[env]\nwind_speed_m_s = -500.0\n")
    assert main(["train", "--config", str(bad), "--out", "r", "--timesteps", "10"]) == 2
    assert "wind_speed_m_s = -500.0" in capsys.readouterr().err
    assert not (tmp_path / "r" / "config.json").exists()  # nothing written for a bad config
    assert main(["train", "--env", "Nope-v0", "--timesteps", "10"]) == 2
    assert "allowed: RocketEnv/TVCHold-v0" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "missing"]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["train", "--resume", "missing"]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert main(["evaluate", "--policy", ".", "--seeds", "x"]) == 2
    assert "--seeds 'x'" in capsys.readouterr().err
    # a run saved in the old pickle-based format: --resume refuses it (one line) and writes nothing
    old = tmp_path / "old"
    save_config(load_config("ppo", HOLD), old)
    ckpt = old / "checkpoints" / "step_0000000010"
    ckpt.mkdir(parents=True)
    (ckpt / "policy.json").write_text(json.dumps({"format": 1, "algo": "ppo", "num_timesteps": 10}))
    _malicious_pickle(ckpt / "model.zip", tmp_path / "ran")
    config_before = (old / "config.json").read_text()
    assert main(["train", "--resume", "old"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "step_0000000010: model.zip is a pickle" in err and "--trust-pickle" in err
    assert not (tmp_path / "ran").exists() and (old / "config.json").read_text() == config_before


def test_trust_pickle_is_a_flag_of_train_evaluate_and_bench():
    from experiments.cli import build_parser

    parser = build_parser()
    for argv in (["train", "--resume", "r"], ["evaluate", "--policy", "p"], ["bench", "--policy", "p"]):
        assert parser.parse_args(argv).trust_pickle is False
        assert parser.parse_args([*argv, "--trust-pickle"]).trust_pickle is True


def test_train_set_changes_the_env_or_every_scenario_rocket():
    """``train --set`` ([run] rocket_overrides): the env's rocket, or every scenario's, after the
    [env] table's own overrides; a malformed value is a one-line config error."""
    from agents.config import ConfigError, load_config
    from agents.train import env_kwargs_of, training_setup

    over = ["aero.model=extended", "actuator.servo_compensation=3"]
    task, _, _ = training_setup(load_config("ppo", HOLD, rocket_overrides=over))
    assert task.rocket.aero.model == "extended" and task.rocket.actuator.servo_compensation == 3.0
    plain, _, _ = training_setup(load_config("ppo", HOLD))
    assert plain.rocket.aero.model == "seed"
    cfg = load_config("ppo", HOLD, {"env": {"overrides": ["actuator.servo_compensation=2"]}},
                      rocket_overrides=["actuator.servo_compensation=3"])
    assert env_kwargs_of(cfg)["overrides"] == {"actuator.servo_compensation": "3"}
    _, sset, _ = training_setup(load_config("ppo", HOLD, scenarios="tiny", rocket_overrides=over))
    assert all(sc.task.rocket.aero.model == "extended" for sc in sset.scenarios)
    with pytest.raises(ConfigError, match="rocket_overrides"):
        load_config("ppo", HOLD, rocket_overrides="aero.model=extended")
