"""Train PPO or SAC on a rocket env or a scenario set: ``rocket-env train`` and :func:`train`.

What it trains on: one env id (``--env``), or the mixture of a scenario set's scenarios
(``--scenarios tvc_default``: what the tuners tune on and the bench scores, each episode drawn
by the set's weights with a fresh seed that is never a validation seed; evaluations then fly the
set's tuning episodes). What the policy commands: the actuator itself, or a bounded correction to
a tuned PID's command (``--residual pid[:TUNE_RESULT.json]``, :mod:`agents.residual`).

The run trains on the batched SB3 adapter (:func:`rocket_env.envs.make_sb3_vec_env`) under
``VecMonitor`` (episode returns for the log) and ``VecNormalize`` (observation and reward
normalisation), with the callbacks of :mod:`agents.callbacks` in SB3's ``CallbackList``. A run
directory (:mod:`agents.run_dir`) holds::

    config.json, config.toml      the merged config (``--resume`` reads config.json)
    progress.csv                  SB3's log (appended across resumes); tensorboard/ when installed
    eval.csv                      the periodic evaluation: steps, mean_cost, failure_rate, wall_s
    checkpoints/step_NNNNNNNNNN/  a policy folder every checkpoint_every steps
    best/                         the policy with the lowest evaluation mean cost so far
    policy.json, actor.pt, training.pt, training.json[, replay_buffer.npz]     the final policy

A policy folder is data only: policy.json + actor.pt fly the policy (:mod:`agents.actor`),
training.pt + training.json (+ SAC's replay_buffer.npz) are what a resume continues from
(:mod:`agents.train_state`); nothing in it is unpickled.
Every saved policy folder is complete on its own and is written to a temporary folder first and
then renamed, so a killed run never leaves a half-written checkpoint and never loses a finished one.
``--resume DIR`` continues from the newest checkpoint (or the final policy) with the same step
counter, up to the run's ``timesteps`` (or a new, larger ``--timesteps``): the model is built as
for a new run (config.json) and its networks, optimisers, counters, normalisation statistics and
replay buffer are set from the saved state. A run saved in the old pickle-based format
(``model.zip``, ``vecnormalize.pkl``) resumes only with ``trust_pickle`` (``--trust-pickle``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.config import ConfigError, env_id, env_short, load_config, registered_env_kwargs, save_config
from agents.run_dir import (
    BEST,
    PICKLE_MODEL,
    PICKLE_REPLAY_BUFFER,
    PICKLE_VECNORMALIZE,
    POLICY_FORMAT,
    POLICY_META,
    REPLAY_BUFFER,
    TRAINING_STATE,
    TRAINING_WEIGHTS,
    latest_policy_dir,
    pickle_files,
    pickle_refusal,
    read_policy_meta,
    write_policy_dir,
)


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


# --- building the model ------------------------------------------------------------------------------


def _policy_kwargs(algo: str, policy: dict[str, Any]) -> dict[str, Any]:
    from agents.actor import activation_class

    out = dict(policy)
    if out.pop("mirror", False):
        from rocket_env.envs.core import OBS_MIRROR_SIGNS

        out["mirror_signs"] = list(OBS_MIRROR_SIGNS)
    if "activation" in out:
        out["activation_fn"] = activation_class(out.pop("activation"))
    if "net_arch" in out and isinstance(out["net_arch"], dict):
        out["net_arch"] = {k: list(v) for k, v in out["net_arch"].items()}
    return out


def policy_class(cfg: dict[str, Any]) -> Any:
    """The SB3 policy of a config: "MlpPolicy", or the mirror-symmetric one (``[policy] mirror``)."""
    if cfg.get("policy", {}).get("mirror", False):
        from agents.mirror import MirrorActorCriticPolicy

        return MirrorActorCriticPolicy
    return "MlpPolicy"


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


def env_kwargs_of(cfg: dict[str, Any]) -> dict[str, Any]:
    """The make_task kwargs of a config's env: the id's registered ones, its [env] table, and
    [run] rocket_overrides after the table's own ``overrides`` (so they win)."""
    kwargs = {**registered_env_kwargs(cfg["run"]["env"]), **cfg.get("env", {})}
    extra = list(cfg["run"].get("rocket_overrides") or [])
    if extra:
        from rocket_env.config import merge_overrides

        kwargs["overrides"] = merge_overrides(kwargs.get("overrides"), extra)
    return kwargs


def training_setup(cfg: dict[str, Any]) -> tuple[Any, Any, Any]:
    """(task, scenario set or None, residual spec or None) of a config: the task the policy flies
    (a mixture's longest one; its rocket sets the command scale), the scenario mixture it trains
    on and the base controller it corrects. Bad [env] kwargs, scenario sets or [residual] tables
    are one-line errors."""
    from agents.residual import ResidualSpec
    from rocket_env.envs.scenarios import TrainingMixture, load_scenarios
    from rocket_env.envs.task import make_task

    run = cfg["run"]
    sset = None
    rocket_overrides = list(run.get("rocket_overrides") or [])
    if run.get("scenarios"):
        try:
            sset = load_scenarios(run["scenarios"], overrides=rocket_overrides or None)
            task = TrainingMixture(sset).base_task  # checks the trained scenarios fit one batch
        except ValueError as exc:
            raise ConfigError(f"[run] scenarios = {run['scenarios']!r}: {exc}") from None
    else:
        env_kwargs = env_kwargs_of(cfg)
        try:
            task = make_task(**env_kwargs)
        except TypeError as exc:
            raise ConfigError(f"[env]: {exc}") from None
    spec = ResidualSpec.from_table(cfg["residual"]) if cfg.get("residual") else None
    return task, sset, spec


def _make_env(cfg: dict[str, Any], seed: int, vecnormalize_path: Path | None):
    """The run's VecNormalize(VecMonitor(SB3 adapter)); ``vecnormalize_path``: a trusted pickled
    VecNormalize of the old format instead of fresh statistics."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from rocket_env.envs import make_sb3_vec_env
    from rocket_env.envs.sb3 import RocketSB3VecEnv

    run, norm = cfg["run"], cfg.get("normalize", {})
    task, sset, spec = training_setup(cfg)
    residual = {} if spec is None else {"base_controller": spec.controller(task.rocket), "residual_scale": spec.scale}
    if sset is not None:
        inner = RocketSB3VecEnv(num_envs=run["n_envs"], scenarios=sset, **residual)
        inner.seed(seed)
    else:
        inner = make_sb3_vec_env(run["env"], n_envs=run["n_envs"], seed=seed, **cfg.get("env", {}), **residual)
    venv: Any = VecMonitor(inner)
    if not run.get("bootstrap_time_limit", True):
        from agents.wrappers import TimeLimitIsTerminal

        venv = TimeLimitIsTerminal(venv)
    if vecnormalize_path is not None:
        env = VecNormalize.load(str(vecnormalize_path), venv)
        env.training = True
        return env
    gamma = float(cfg.get("algo", {}).get("gamma", 0.99))
    env = VecNormalize(venv, training=True, norm_obs=bool(norm.get("obs", True)),
                       norm_reward=bool(norm.get("reward", True)), clip_obs=float(norm.get("clip_obs", 10.0)),
                       clip_reward=float(norm.get("clip_reward", 10.0)), gamma=gamma)
    window = int(norm.get("window", 0))
    if cfg.get("policy", {}).get("mirror", False):
        from agents.normalize import use_mirrored_statistics
        from rocket_env.envs.core import OBS_MIRROR_SIGNS

        use_mirrored_statistics(env, OBS_MIRROR_SIGNS, window)
    elif window:
        from agents.normalize import use_windowed_statistics

        use_windowed_statistics(env, window)
    return env


def _new_model(cfg: dict[str, Any], cls: Any, venv: Any) -> Any:
    """The model of a new run (and of a resumed one, before its state is set)."""
    run = cfg["run"]
    return cls(policy_class(cfg), venv, seed=run["seed"], device=run.get("device", "cpu"), verbose=0,
               policy_kwargs=_policy_kwargs(run["algo"], cfg.get("policy", {})), **_algo_kwargs(cfg))


def _resume_model(cfg: dict[str, Any], cls: Any, resume_from: Path, done: int) -> tuple[Any, Any]:
    """The model and env of a run resumed from the policy folder ``resume_from`` (``done`` steps):
    built as for a new run, then set from training.pt / training.json / replay_buffer.npz."""
    from agents.train_state import restore_training_state

    run = cfg["run"]
    # a fresh seed for the continued part, so that it does not replay the first episodes
    venv = _make_env(cfg, run["seed"] + done, None)
    model = _new_model(cfg, cls, venv)
    buffer = resume_from / REPLAY_BUFFER
    restore_training_state(model, model.get_vec_normalize_env(), resume_from / TRAINING_WEIGHTS,
                           resume_from / TRAINING_STATE, buffer if buffer.is_file() else None)
    model.set_random_seed(run["seed"] + done)
    return model, venv


def _resume_pickled_model(cfg: dict[str, Any], cls: Any, resume_from: Path, done: int) -> tuple[Any, Any]:
    """As :func:`_resume_model` for a trusted policy folder of the old format: SB3's ``load`` of
    model.zip, the pickled VecNormalize and replay buffer."""
    run = cfg["run"]
    venv = _make_env(cfg, run["seed"] + done, resume_from / PICKLE_VECNORMALIZE)
    custom = {}
    if run.get("lr_schedule", "constant") == "linear":
        custom["learning_rate"] = LinearSchedule(cfg.get("algo", {}).get("learning_rate", 3e-4))
    model = cls.load(resume_from / PICKLE_MODEL, env=venv, device=run.get("device", "cpu"), custom_objects=custom)
    model.set_random_seed(run["seed"] + done)
    if (resume_from / PICKLE_REPLAY_BUFFER).is_file():
        model.load_replay_buffer(resume_from / PICKLE_REPLAY_BUFFER)
    return model, venv


def _resolve_out(out: str | Path | None, cfg: dict[str, Any]) -> Path:
    run = cfg["run"]
    what = Path(str(run["scenarios"])).stem if run.get("scenarios") else env_short(run["env"])
    kind = "_residual" if cfg.get("residual") else ""
    default = Path("out") / "agents" / f"{run['algo']}{kind}_{what}_seed{run['seed']}"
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
    scenarios: str | None = None,
    residual: dict[str, Any] | None = None,
    trust_pickle: bool = False,
    rocket_overrides: list[str] | None = None,
) -> TrainResult:
    """Train ``algo`` ("ppo" or "sac", default ppo) on ``env`` (default ``RocketEnv/TVCHold-v0``)
    and save the run folder (see the module docstring).

    ``config``: a TOML/JSON file or a mapping of tables over ``agents/configs/{algo}_{env}.toml``;
    ``timesteps``, ``n_envs``, ``seed`` override [run]. ``scenarios``: a scenario file or built-in
    set to train on instead of one env (its scenarios' mixture; evaluations fly its tuning
    episodes). ``residual``: a ``[residual]`` table (:class:`agents.residual.ResidualSpec`): the
    policy corrects that base controller. ``resume``: a run folder to continue (its config.json is
    used; only ``timesteps`` may be given, as the new total). ``rocket_overrides``:
    ``SECTION.FIELD=VALUE`` strings (the CLI's ``--set``) changing the rocket of the env or of every
    scenario; saved with the policy, so that evaluating it flies the same rocket. ``trust_pickle``: a
    run saved in the old pickle-based format may be resumed (loading a pickle can run any code:
    only for a run folder you trust).
    """
    t_call = time.time()
    prior_wall = 0.0
    resume_from: Path | None = None
    if resume is not None:
        run_dir = Path(resume)
        if not (run_dir / "config.json").is_file():
            raise ConfigError(f"--resume {str(resume)!r}: not a run folder (no config.json)")
        if config is not None or out is not None or scenarios is not None or residual is not None:
            raise ConfigError("--resume continues a run with its own config.json; --config, --out, --scenarios and "
                              "--residual are not allowed")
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
        if not (resume_from / TRAINING_WEIGHTS).is_file():
            found = pickle_files(resume_from)
            if found and not trust_pickle:
                raise pickle_refusal(resume_from, found)
            if PICKLE_MODEL not in found:
                raise ConfigError(f"{resume_from / TRAINING_WEIGHTS}: missing (what --resume continues from)")
        prior = read_policy_meta(resume_from)
        prior_wall = float(prior.get("wall_s", 0.0))
        if int(prior["num_timesteps"]) >= int(cfg["run"]["timesteps"]):
            raise ConfigError(f"--resume {str(resume)!r}: the run already has {prior['num_timesteps']} steps of "
                              f"timesteps = {cfg['run']['timesteps']}; pass a larger --timesteps to train on")
    else:
        if scenarios is not None and env is not None:
            raise ConfigError(f"--env {env} and --scenarios {scenarios}: a scenario set names its own envs; give one")
        cfg = load_config(algo or "ppo", env or "RocketEnv/TVCHold-v0", config, scenarios=scenarios,
                          residual=residual, timesteps=timesteps, n_envs=n_envs, seed=seed,
                          rocket_overrides=rocket_overrides)
        run_dir = _resolve_out(out, cfg)
    eval_task, eval_set, spec = training_setup(cfg)  # checks [env], scenarios, [residual] before anything is written
    save_config(cfg, run_dir)


    run = cfg["run"]
    algo = run["algo"]
    total = int(run["timesteps"])
    if run.get("torch_threads", 0):
        from agents.actor import set_torch_threads

        set_torch_threads(int(run["torch_threads"]))
    cls = _algo_class(algo)
    meta = {
        "format": POLICY_FORMAT, "algo": algo, "env": run["env"],
        "env_kwargs": {k: v for k, v in env_kwargs_of(cfg).items() if k in cfg.get("env", {}) or k == "overrides"},
        "max_angle_rad": float(eval_task.rocket.actuator.max_angle_rad),
        "obs_names": list(_obs_names()), "seed": run["seed"], "wall_s": prior_wall,
        "rocket": eval_task.rocket.name,
    }
    if eval_set is not None:
        meta["scenarios"] = {"name": eval_set.name, "source": run["scenarios"],
                             "rocket_overrides": list(run.get("rocket_overrides") or [])}
    if spec is not None:
        from agents.residual import rocket_ref

        meta["residual"] = spec.as_table()
        meta["rocket_file"] = rocket_ref(eval_task.rocket)
    eval_seeds = list(range(int(run.get("eval_seed0", 20_000)), int(run.get("eval_seed0", 20_000))
                            + int(run.get("eval_episodes", 32))))

    if resume_from is None:
        venv = _make_env(cfg, run["seed"], None)
        model = _new_model(cfg, cls, venv)
        done = 0
    else:
        done = int(read_policy_meta(resume_from)["num_timesteps"])
        if (resume_from / TRAINING_WEIGHTS).is_file():
            model, venv = _resume_model(cfg, cls, resume_from, done)
        else:  # the old pickle-based format, trusted by the caller (checked above)
            model, venv = _resume_pickled_model(cfg, cls, resume_from, done)
        if model.num_timesteps != done:
            raise ConfigError(f"{resume_from}: the saved model holds {model.num_timesteps} steps, policy.json {done}")
    if resume_from is not None:
        _drop_eval_rows_after(run_dir / "eval.csv", done)
    model.set_logger(_make_logger(run_dir, verbose, done if resume_from is not None else None))
    best_so_far = math.inf
    if (run_dir / BEST / POLICY_META).is_file():
        best_so_far = float(read_policy_meta(run_dir / BEST).get("eval", {}).get("mean_cost", math.inf))
    t0 = time.time()

    def policy_meta(m: Any) -> dict[str, Any]:
        return dict(meta, num_timesteps=int(m.num_timesteps), wall_s=time.time() - t0 + meta["wall_s"])

    callbacks, evaluation = _callbacks(run_dir, run, policy_meta, eval_task, eval_seeds, progress, best_so_far,
                                       eval_set)
    model.learn(total_timesteps=total - done, callback=callbacks, reset_num_timesteps=resume_from is None,
                progress_bar=False)
    if run.get("eval_every", 0):
        evaluation.evaluate()  # the final policy is always evaluated (eval.csv; it may become best/)
    write_policy_dir(run_dir, model, model.get_vec_normalize_env(), policy_meta(model), in_place=True,
                     replay_buffer=algo == "sac")
    model.logger.close()
    vn = model.get_vec_normalize_env()
    venv.close()
    return TrainResult(run_dir=run_dir, num_timesteps=int(model.num_timesteps), wall_s=time.time() - t_call,
                       model=model, vecnormalize=vn, config=cfg, best_eval=evaluation.best_eval)


def _callbacks(run_dir: Path, run: dict[str, Any], policy_meta: Any, eval_task: Any, eval_seeds: list[int],
               progress: bool, best_so_far: float, eval_set: Any = None):
    """SB3's CallbackList of the run's callbacks (:mod:`agents.callbacks`), and its evaluation callback."""
    from stable_baselines3.common.callbacks import CallbackList

    from agents.callbacks import (
        CostEvalCallback,
        EpisodeCostCallback,
        PolicyCheckpointCallback,
        SaveBestPolicyCallback,
        progress_callback,
    )

    evaluation = CostEvalCallback(eval_task, eval_seeds, int(run.get("eval_every", 0)), run_dir / "eval.csv",
                                  policy_meta, callback_on_new_best=SaveBestPolicyCallback(run_dir, policy_meta),
                                  best_mean_cost=best_so_far, scenarios=eval_set)
    checkpoints = PolicyCheckpointCallback(run_dir, int(run.get("checkpoint_every", 0)), policy_meta,
                                           replay_buffer=run["algo"] == "sac")
    # at a rollout start the evaluation (and best/) comes before the checkpoint
    chain = [progress_callback()] if progress else []
    chain += [EpisodeCostCallback(), evaluation, checkpoints]
    return CallbackList(chain), evaluation


def _obs_names() -> tuple[str, ...]:
    from rocket_env.envs.core import OBS_NAMES

    return OBS_NAMES


__all__ = ["LinearSchedule", "TrainResult", "tensorboard_available", "train"]
