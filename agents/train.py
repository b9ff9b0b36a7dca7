"""Train PPO or SAC on a rocket env: ``rocket-env train`` and :func:`train`.

The run trains on the batched SB3 adapter (:func:`rocket_env.envs.make_sb3_vec_env`) under
``VecMonitor`` (episode returns for the log) and ``VecNormalize`` (observation and reward
normalisation). A run directory holds::

    config.json, config.toml      the merged config (``--resume`` reads config.json)
    progress.csv                  SB3's log (appended across resumes); tensorboard/ when installed
    eval.csv                      the periodic evaluation: steps, mean_cost, failure_rate, wall_s
    checkpoints/step_NNNNNNNNNN/  model.zip, vecnormalize.pkl, policy.json every checkpoint_every steps
    best/                         the policy with the lowest evaluation mean cost so far
    model.zip, vecnormalize.pkl, policy.json     the final policy

Every saved policy folder is complete on its own and is written to a temporary folder first and
then renamed, so a killed run never leaves a half-written checkpoint and never loses a finished one.
``--resume DIR`` continues from the newest checkpoint (or the final policy) with the same step
counter, up to the run's ``timesteps`` (or a new, larger ``--timesteps``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.config import ConfigError, env_id, env_short, load_config, registered_env_kwargs, save_config

POLICY_FORMAT = 1
CHECKPOINTS = "checkpoints"
BEST = "best"


class LinearSchedule:
    """Learning rate decaying linearly from ``initial`` to 0 over the run (SB3's progress_remaining)."""

    def __init__(self, initial: float):
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * max(progress_remaining, 0.0)


@dataclass
class TrainResult:
    """What :func:`train` returns: the run folder, the steps done, the wall time of this call and
    the in-memory model and VecNormalize wrapper (the env it wraps is closed)."""

    run_dir: Path
    num_timesteps: int
    wall_s: float
    model: Any
    vecnormalize: Any
    config: dict[str, Any]
    best_eval: dict[str, float] | None


# --- run folders -------------------------------------------------------------------------------------


def checkpoint_dirs(run_dir: str | Path) -> list[Path]:
    """The run's finished checkpoints, oldest first."""
    d = Path(run_dir) / CHECKPOINTS
    if not d.is_dir():
        return []
    found = [p for p in d.iterdir() if p.is_dir() and p.name.startswith("step_") and (p / "policy.json").is_file()]
    return sorted(found, key=lambda p: int(p.name[5:]))


def latest_policy_dir(run_dir: str | Path) -> Path:
    """The newest complete policy of a run: the final one if the run finished after its newest
    checkpoint, else the newest checkpoint."""
    d = Path(run_dir)
    candidates = checkpoint_dirs(d)
    if (d / "policy.json").is_file():
        candidates.append(d)
    if not candidates:
        raise ConfigError(f"{d}: no saved policy (no model.zip + policy.json, no finished checkpoint in "
                          f"{CHECKPOINTS}/)")
    return max(candidates, key=lambda p: (json.loads((p / "policy.json").read_text())["num_timesteps"], p == d))


def _write_policy_dir(dest: Path, model: Any, vecnormalize: Any, meta: dict[str, Any],
                      replay_buffer: bool = False, in_place: bool = False) -> None:
    """Save model + VecNormalize + policy.json into ``dest`` atomically: written to a temporary
    folder, then renamed over ``dest``; ``in_place`` (the final policy, in the run folder itself)
    moves file by file instead, policy.json last, so a policy.json always names a complete model."""
    from rocket_env.jsonio import write_json

    dest.mkdir(parents=True, exist_ok=True) if in_place else dest.parent.mkdir(parents=True, exist_ok=True)
    parent = dest if in_place else dest.parent
    tmp = parent / f".tmp_{dest.name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    if vecnormalize is not None:
        vecnormalize.save(str(tmp / "vecnormalize.pkl"))
    if replay_buffer and hasattr(model, "save_replay_buffer"):
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
    write_json(tmp / "policy.json", meta, end="\n")
    if in_place:
        (dest / "policy.json").unlink(missing_ok=True)
        for name in ("model.zip", "vecnormalize.pkl", "replay_buffer.pkl", "policy.json"):
            if (tmp / name).exists():
                os.replace(tmp / name, dest / name)
        shutil.rmtree(tmp, ignore_errors=True)
        return
    old = parent / f".old_{dest.name}_{os.getpid()}"
    if dest.exists():
        os.replace(dest, old)
    os.replace(tmp, dest)
    shutil.rmtree(old, ignore_errors=True)


# --- logging -----------------------------------------------------------------------------------------


def _resumable_csv(path: Path, keep_up_to: int | None):
    """SB3's CSV writer, appending to an existing progress.csv (rows logged after ``keep_up_to``
    steps, i.e. after the checkpoint a resume starts from, are dropped first)."""
    from stable_baselines3.common.logger import CSVOutputFormat

    class ResumableCSV(CSVOutputFormat):
        def __init__(self, filename: str):
            keys: list[str] = []
            if Path(filename).is_file() and keep_up_to is not None:
                with open(filename, newline="") as fh:
                    rows = list(csv.reader(fh))
                if rows:
                    keys = rows[0]
                    col = keys.index("time/total_timesteps") if "time/total_timesteps" in keys else None
                    kept = [r for r in rows[1:] if col is None or not r[col] or float(r[col]) <= keep_up_to]
                    with open(filename, "w", newline="") as fh:
                        w = csv.writer(fh, lineterminator="\n")
                        w.writerow(keys)
                        w.writerows(kept)
                self.file = open(filename, "r+")  # noqa: SIM115 (closed by the logger)
                self.file.seek(0, os.SEEK_END)
            else:
                self.file = open(filename, "w+")  # noqa: SIM115
            self.keys = keys
            self.separator = ","
            self.quotechar = '"'

    return ResumableCSV(str(path))


def _make_logger(run_dir: Path, verbose: int, resume_step: int | None):
    from stable_baselines3.common.logger import HumanOutputFormat, Logger

    formats: list[Any] = [_resumable_csv(run_dir / "progress.csv", resume_step)]
    if verbose > 0:
        formats.append(HumanOutputFormat(sys.stdout))
    if tensorboard_available():
        from stable_baselines3.common.logger import TensorBoardOutputFormat

        formats.append(TensorBoardOutputFormat(str(run_dir / "tensorboard")))
    return Logger(folder=str(run_dir), output_formats=formats)


def _drop_eval_rows_after(path: Path, steps: int) -> None:
    """Drop the evaluations a killed run logged after the checkpoint it is resumed from."""
    if not path.is_file():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    kept = rows[:1] + [r for r in rows[1:] if r and int(r[0]) <= steps]
    with open(path, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(kept)


def tensorboard_available() -> bool:
    """Whether the ``tensorboard`` package is importable (then the run also logs to tensorboard/)."""
    import importlib.util

    return importlib.util.find_spec("tensorboard") is not None


# --- callbacks ---------------------------------------------------------------------------------------


def _callbacks(run_dir: Path, cfg: dict[str, Any], meta: dict[str, Any], eval_task: Any, eval_seeds: list[int],
               total: int, progress: bool, t0: float, best_so_far: float):
    """The progress bar, checkpoint, evaluation and training-episode statistics (one callback)."""
    from stable_baselines3.common.callbacks import BaseCallback

    from agents.policy import PolicyController

    run = cfg["run"]
    every_ckpt, every_eval = int(run.get("checkpoint_every", 0)), int(run.get("eval_every", 0))
    save_buffer = run["algo"] == "sac"

    class RunCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.last_ckpt = self.last_eval = None
            self.best = best_so_far
            self.best_eval: dict[str, float] | None = None
            self.bar = None
            self.ep_costs: list[float] = []
            self.ep_fail: list[bool] = []
            self.next_print = 0

        # progress bar: tqdm when installed (SB3's own bar needs rich as well), else lines on stderr
        def _on_training_start(self) -> None:
            self.start_steps = self.model.num_timesteps
            self.last_ckpt = self.last_eval = self.model.num_timesteps
            if progress:
                try:
                    from tqdm import tqdm

                    self.bar = tqdm(total=total, initial=self.start_steps, unit="step", unit_scale=True,
                                    file=sys.stderr, dynamic_ncols=True, desc=f"{run['algo']} {env_short(run['env'])}")
                except ImportError:
                    self.bar = None

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            if progress:
                if self.bar is not None:
                    self.bar.update(n - self.bar.n)
                elif n >= self.next_print:
                    rate = (n - self.start_steps) / max(time.time() - t0, 1e-9)
                    print(f"  {n:,} / {total:,} steps ({100.0 * n / total:.0f} %, {rate:,.0f} steps/s)",
                          file=sys.stderr, flush=True)
                    self.next_print = n + max(total // 20, 1)
            for info in self.locals.get("infos", ()):
                if "episode_cost" in info:
                    self.ep_costs.append(info["episode_cost"])
                    self.ep_fail.append(bool(info["failure"]))
            return True

        def _on_rollout_start(self) -> None:
            # after the previous update: the model and the step counter agree here
            n = self.model.num_timesteps
            if every_eval and n - self.last_eval >= every_eval:
                self.evaluate()
            if every_ckpt and n - self.last_ckpt >= every_ckpt:
                self.checkpoint()

        def _on_rollout_end(self) -> None:
            if self.ep_costs:
                self.logger.record("train/episode_cost", sum(self.ep_costs) / len(self.ep_costs))
                self.logger.record("train/failure_rate", sum(self.ep_fail) / len(self.ep_fail))
                self.ep_costs, self.ep_fail = [], []

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

        def policy_meta(self) -> dict[str, Any]:
            return dict(meta, num_timesteps=int(self.model.num_timesteps), wall_s=time.time() - t0 + meta["wall_s"])

        def checkpoint(self) -> None:
            n = self.model.num_timesteps
            dest = run_dir / CHECKPOINTS / f"step_{n:010d}"
            _write_policy_dir(dest, self.model, self.model.get_vec_normalize_env(), self.policy_meta(),
                              replay_buffer=save_buffer)
            if save_buffer:  # the replay buffer (large) is kept in the newest checkpoint only
                for older in checkpoint_dirs(run_dir)[:-1]:
                    (older / "replay_buffer.pkl").unlink(missing_ok=True)
            self.last_ckpt = n

        def evaluate(self) -> None:
            from rocket_env.envs.rollout import rollout

            n = self.model.num_timesteps
            pc = PolicyController(self.model, self.model.get_vec_normalize_env(), meta["max_angle_rad"], meta)
            ro = rollout(eval_task, pc, eval_seeds)
            mean_cost = float(ro.episode_cost.mean())
            fail = float(ro.failed.mean())
            self.logger.record("eval/mean_cost", mean_cost)
            self.logger.record("eval/failure_rate", fail)
            path = run_dir / "eval.csv"
            new = not path.is_file()
            with open(path, "a", newline="") as fh:
                w = csv.writer(fh, lineterminator="\n")
                if new:
                    w.writerow(["total_timesteps", "mean_cost", "failure_rate", "wall_s", "episodes"])
                w.writerow([n, f"{mean_cost:.6g}", f"{fail:.6g}", f"{time.time() - t0 + meta['wall_s']:.1f}",
                            len(eval_seeds)])
            if mean_cost < self.best:
                self.best = mean_cost
                self.best_eval = {"num_timesteps": n, "mean_cost": mean_cost, "failure_rate": fail}
                _write_policy_dir(run_dir / BEST, self.model, self.model.get_vec_normalize_env(),
                                  dict(self.policy_meta(), eval=self.best_eval))
            self.last_eval = n

    return RunCallback()


# --- building the model ------------------------------------------------------------------------------


def _policy_kwargs(algo: str, policy: dict[str, Any]) -> dict[str, Any]:
    import torch.nn as nn

    acts = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
    out = dict(policy)
    if "activation" in out:
        out["activation_fn"] = acts[out.pop("activation")]
    if "net_arch" in out and isinstance(out["net_arch"], dict):
        out["net_arch"] = {k: list(v) for k, v in out["net_arch"].items()}
    return out


def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algo]


def _algo_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    kw = dict(cfg.get("algo", {}))
    if cfg["run"].get("lr_schedule", "constant") == "linear":
        kw["learning_rate"] = LinearSchedule(kw.get("learning_rate", 3e-4))
    if cfg["run"]["algo"] == "sac" and kw.get("gradient_steps") == 0:
        raise ConfigError("[algo] gradient_steps = 0 never trains; allowed: >= 1, or -1 (as many as env steps)")
    return kw


def _make_env(cfg: dict[str, Any], seed: int, vecnormalize_path: Path | None):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from rocket_env.envs import make_sb3_vec_env

    run, norm = cfg["run"], cfg.get("normalize", {})
    venv = VecMonitor(make_sb3_vec_env(run["env"], n_envs=run["n_envs"], seed=seed, **cfg.get("env", {})))
    if vecnormalize_path is not None:
        env = VecNormalize.load(str(vecnormalize_path), venv)
        env.training = True
        return env
    gamma = float(cfg.get("algo", {}).get("gamma", 0.99))
    env = VecNormalize(venv, training=True, norm_obs=bool(norm.get("obs", True)),
                       norm_reward=bool(norm.get("reward", True)), clip_obs=float(norm.get("clip_obs", 10.0)),
                       clip_reward=float(norm.get("clip_reward", 10.0)), gamma=gamma)
    window = int(norm.get("window", 0))
    if window:
        from agents.normalize import use_windowed_statistics

        use_windowed_statistics(env, window)
    return env


def _resolve_out(out: str | Path | None, cfg: dict[str, Any]) -> Path:
    run = cfg["run"]
    default = Path("out") / "agents" / f"{run['algo']}_{env_short(run['env'])}_seed{run['seed']}"
    d = Path(out) if out is not None else default
    if (d / "config.json").exists():
        raise ConfigError(f"run folder {str(d)!r} already holds a run (config.json); continue it with --resume {d} "
                          "or choose another --out")
    return d


# --- train -------------------------------------------------------------------------------------------


def train(
    algo: str | None = None,
    env: str | None = None,
    *,
    timesteps: int | None = None,
    n_envs: int | None = None,
    seed: int | None = None,
    config: str | Path | dict[str, Any] | None = None,
    out: str | Path | None = None,
    resume: str | Path | None = None,
    progress: bool = True,
    verbose: int = 0,
) -> TrainResult:
    """Train ``algo`` ("ppo" or "sac", default ppo) on ``env`` (default ``RocketEnv/TVCHold-v0``)
    and save the run folder (see the module docstring).

    ``config``: a TOML/JSON file or a mapping of tables over ``agents/configs/{algo}_{env}.toml``;
    ``timesteps``, ``n_envs``, ``seed`` override [run]. ``resume``: a run folder to continue (its
    config.json is used; only ``timesteps`` may be given, as the new total).
    """
    t_call = time.time()
    prior_wall = 0.0
    resume_from: Path | None = None
    if resume is not None:
        run_dir = Path(resume)
        if not (run_dir / "config.json").is_file():
            raise ConfigError(f"--resume {str(resume)!r}: not a run folder (no config.json)")
        if config is not None or out is not None:
            raise ConfigError("--resume continues a run with its own config.json; --config and --out are not allowed")
        cfg = json.loads((run_dir / "config.json").read_text())
        given = {"algo": algo, "env": None if env is None else env_id(env), "n_envs": n_envs, "seed": seed}
        for name, value in given.items():
            if value is not None and value != cfg["run"][name]:
                raise ConfigError(f"--resume: {name} = {value!r} differs from the run's {name} = "
                                  f"{cfg['run'][name]!r}; allowed: the run's own value (or leave it out)")
        if timesteps is not None:
            cfg["run"]["timesteps"] = int(timesteps)
        from agents.config import validate

        validate(cfg, str(run_dir / "config.json"))
        resume_from = latest_policy_dir(run_dir)
        prior = json.loads((resume_from / "policy.json").read_text())
        prior_wall = float(prior.get("wall_s", 0.0))
        if int(prior["num_timesteps"]) >= int(cfg["run"]["timesteps"]):
            raise ConfigError(f"--resume {str(resume)!r}: the run already has {prior['num_timesteps']} steps of "
                              f"timesteps = {cfg['run']['timesteps']}; pass a larger --timesteps to train on")
    else:
        cfg = load_config(algo or "ppo", env or "RocketEnv/TVCHold-v0", config, timesteps=timesteps, n_envs=n_envs,
                          seed=seed)
        run_dir = _resolve_out(out, cfg)
    from rocket_env.envs.task import make_task

    env_kwargs = {**registered_env_kwargs(cfg["run"]["env"]), **cfg.get("env", {})}
    try:
        eval_task = make_task(**env_kwargs)  # checks the [env] kwargs before anything is written
    except TypeError as exc:
        raise ConfigError(f"[env]: {exc}") from None
    save_config(cfg, run_dir)

    import torch

    run = cfg["run"]
    algo = run["algo"]
    total = int(run["timesteps"])
    if run.get("torch_threads", 0):
        torch.set_num_threads(int(run["torch_threads"]))
    cls = _algo_class(algo)
    device = run.get("device", "cpu")
    meta = {
        "format": POLICY_FORMAT, "algo": algo, "env": run["env"], "env_kwargs": cfg.get("env", {}),
        "max_angle_rad": float(eval_task.rocket.actuator.max_angle_rad),
        "obs_names": list(_obs_names()), "seed": run["seed"], "wall_s": prior_wall,
    }
    eval_seeds = list(range(int(run.get("eval_seed0", 20_000)), int(run.get("eval_seed0", 20_000))
                            + int(run.get("eval_episodes", 32))))

    if resume_from is None:
        venv = _make_env(cfg, run["seed"], None)
        model = cls("MlpPolicy", venv, seed=run["seed"], device=device, verbose=0,
                    policy_kwargs=_policy_kwargs(algo, cfg.get("policy", {})), **_algo_kwargs(cfg))
        done = 0
    else:
        prior = json.loads((resume_from / "policy.json").read_text())
        done = int(prior["num_timesteps"])
        # a fresh seed for the continued part, so that it does not replay the first episodes
        venv = _make_env(cfg, run["seed"] + done, resume_from / "vecnormalize.pkl")
        custom = {}
        if run.get("lr_schedule", "constant") == "linear":
            custom["learning_rate"] = LinearSchedule(cfg.get("algo", {}).get("learning_rate", 3e-4))
        model = cls.load(resume_from / "model.zip", env=venv, device=device, custom_objects=custom)
        model.set_random_seed(run["seed"] + done)
        if (resume_from / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(resume_from / "replay_buffer.pkl")
        if model.num_timesteps != done:
            raise ConfigError(f"{resume_from}: model.zip holds {model.num_timesteps} steps, policy.json {done}")
    if resume_from is not None:
        _drop_eval_rows_after(run_dir / "eval.csv", done)
    model.set_logger(_make_logger(run_dir, verbose, done if resume_from is not None else None))
    best_so_far = math.inf
    if (run_dir / BEST / "policy.json").is_file():
        best_so_far = float(json.loads((run_dir / BEST / "policy.json").read_text()).get("eval", {})
                            .get("mean_cost", math.inf))
    t0 = time.time()
    cb = _callbacks(run_dir, cfg, meta, eval_task, eval_seeds, total, progress, t0, best_so_far)
    model.learn(total_timesteps=total - done, callback=cb, reset_num_timesteps=resume_from is None,
                progress_bar=False)
    if run.get("eval_every", 0):
        cb.evaluate()  # the final policy is always evaluated (eval.csv; it may become best/)
    _write_policy_dir(run_dir, model, model.get_vec_normalize_env(), cb.policy_meta(), in_place=True,
                      replay_buffer=algo == "sac")
    model.logger.close()
    vn = model.get_vec_normalize_env()
    venv.close()
    return TrainResult(run_dir=run_dir, num_timesteps=int(model.num_timesteps), wall_s=time.time() - t_call,
                       model=model, vecnormalize=vn, config=cfg, best_eval=cb.best_eval)


def _obs_names() -> tuple[str, ...]:
    from rocket_env.envs.core import OBS_NAMES

    return OBS_NAMES


__all__ = ["LinearSchedule", "TrainResult", "checkpoint_dirs", "latest_policy_dir", "tensorboard_available", "train"]
