"""Training configurations: one TOML file per (algorithm, env) in ``agents/configs/``, merged with a
user's ``--config FILE`` and the command-line flags, validated key by key, and saved with every run.

A config has five tables, and a sixth for residual policies::

    [run]        what to train and how long: algo, env, scenarios, rocket_overrides (the CLI's --set:
                 'SECTION.FIELD=VALUE' strings changing the rocket of the env or of every scenario),
                 timesteps, n_envs, seed,
                 checkpoint_every, eval_every, eval_episodes, eval_seed0, lr_schedule, torch_threads,
                 device, bootstrap_time_limit (false: an episode's time limit ends the task,
                 :class:`agents.wrappers.TimeLimitIsTerminal`)
    [env]        env kwargs (``rocket_env.envs.task.make_task``) over the id's registered ones
    [normalize]  VecNormalize: obs, reward, clip_obs, clip_reward, window (0: SB3's statistics over
                 the whole run; N: statistics that forget with a time constant of about N samples)
    [algo]       keyword arguments of the SB3 algorithm (PPO or SAC)
    [policy]     policy_kwargs: net_arch, activation, log_std_init, ortho_init (PPO), n_critics (SAC);
                 mirror (PPO): a mirror-symmetric policy (:mod:`agents.mirror`)
    [residual]   the base controller a residual policy corrects (:mod:`agents.residual`): base, scale,
                 kp, ki, kd, k_damping, source

``[run] scenarios`` (a scenario file or built-in set) trains on a mixture of the set's scenarios
(:class:`rocket_env.envs.scenarios.TrainingMixture`) instead of one env; its defaults are
``agents/configs/{algo}_scenarios.toml``. A residual run merges ``agents/configs/{algo}_residual.toml``
over the defaults.

Every unknown table or key, and every value of the wrong type or out of range, is an error naming
the file, the key, the value and what is allowed. This module imports neither torch nor SB3.
"""

from __future__ import annotations

import copy
import inspect
import json
import math
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

ALGOS = ("ppo", "sac")
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
SECTIONS = ("run", "env", "normalize", "algo", "policy", "residual")
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
LR_SCHEDULES = ("constant", "linear")


class ConfigError(ValueError):
    """A bad config file or value (a ``ValueError``, so the CLI reports it with exit code 2)."""


# --- the schema: key -> check(name, value), raising a ValueError "NAME = VALUE; allowed: ..." ---------
# (rocket_env.validate is imported inside the checks: importing rocket_env registers the envs, and
# reading agents.config should stay quick)

Check = Callable[[str, Any], None]


def _int(lo: int | None = None, hi: int | None = None) -> Check:
    text = "an integer" + (f" >= {lo}" if lo is not None else "") + (f" <= {hi}" if hi is not None else "")

    def check(name: str, v: Any) -> None:
        from rocket_env.validate import integer

        integer(name, v, lo, hi, allowed=text, style="plain")

    return check


def _float(lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> Check:
    text = "a finite number" + (f" {'>' if lo_open else '>='} {lo:g}" if lo is not None else "")
    text += f" <= {hi:g}" if hi is not None else ""

    def check(name: str, v: Any) -> None:
        from rocket_env.validate import in_range

        in_range(name, v, lo, hi, lo_open=lo_open, allowed=text, style="plain")

    return check


def _bool() -> Check:
    def check(name: str, v: Any) -> None:
        from rocket_env.validate import boolean

        boolean(name, v, allowed="true or false", style="plain")

    return check


def _choice(options: tuple[str, ...]) -> Check:
    text = "one of " + ", ".join(repr(o) for o in options)

    def check(name: str, v: Any) -> None:
        from rocket_env.validate import one_of

        one_of(name, v, options, allowed=text, style="plain")

    return check


def _str() -> Check:
    def check(name: str, v: Any) -> None:
        from rocket_env.validate import error

        if not (isinstance(v, str) and v):
            raise error(name, v, "a non-empty string", style="plain")

    return check


def _str_list() -> Check:
    def check(name: str, v: Any) -> None:
        from rocket_env.validate import error

        if not (isinstance(v, list) and all(isinstance(x, str) and "=" in x for x in v)):
            raise error(name, v, "a list of 'SECTION.FIELD=VALUE' strings", style="plain")

    return check


def _float_or_str(prefix: str) -> Check:
    number = _float(0.0, lo_open=True)

    def check(name: str, v: Any) -> None:
        from rocket_env.validate import error

        if isinstance(v, str) and v.startswith(prefix):
            return
        try:
            number(name, v)
        except ValueError:
            raise error(name, v, f"a number > 0 or '{prefix}...'", style="plain") from None

    return check


def _net_arch(heads: tuple[str, ...]) -> Check:
    def layers(v: Any) -> bool:
        return isinstance(v, list) and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v)

    def check(name: str, v: Any) -> None:
        from rocket_env.validate import error

        ok = (set(v) == set(heads) and all(layers(x) for x in v.values())) if isinstance(v, Mapping) else layers(v)
        if not ok:
            raise error(name, v, f"a list of layer sizes (e.g. [64, 64]) or a table with keys {', '.join(heads)}",
                        style="plain")

    return check


_RUN = {
    "algo": _choice(ALGOS),
    "env": _str(),
    "timesteps": _int(1),
    "n_envs": _int(1, 4096),
    "seed": _int(0, 2**31 - 1),
    "checkpoint_every": _int(0),
    "eval_every": _int(0),
    "eval_episodes": _int(1, 100_000),
    "eval_seed0": _int(0, 2**31 - 1),
    "lr_schedule": _choice(LR_SCHEDULES),
    "torch_threads": _int(0, 256),
    "device": _str(),
    "scenarios": _str(),
    "bootstrap_time_limit": _bool(),
    "rocket_overrides": _str_list(),
}
_NORMALIZE = {
    "obs": _bool(),
    "reward": _bool(),
    "clip_obs": _float(0.0, lo_open=True),
    "clip_reward": _float(0.0, lo_open=True),
    "window": _int(0),
}
_ALGO = {
    "ppo": {
        "learning_rate": _float(0.0, lo_open=True),
        "n_steps": _int(2),
        "batch_size": _int(2),
        "n_epochs": _int(1),
        "gamma": _float(0.0, 1.0, lo_open=True),
        "gae_lambda": _float(0.0, 1.0),
        "clip_range": _float(0.0, lo_open=True),
        "clip_range_vf": _float(0.0, lo_open=True),
        "normalize_advantage": _bool(),
        "ent_coef": _float(0.0),
        "vf_coef": _float(0.0),
        "max_grad_norm": _float(0.0, lo_open=True),
        "target_kl": _float(0.0, lo_open=True),
        "use_sde": _bool(),
        "sde_sample_freq": _int(-1),
        "stats_window_size": _int(1),
    },
    "sac": {
        "learning_rate": _float(0.0, lo_open=True),
        "buffer_size": _int(1),
        "learning_starts": _int(0),
        "batch_size": _int(1),
        "tau": _float(0.0, 1.0, lo_open=True),
        "gamma": _float(0.0, 1.0, lo_open=True),
        "train_freq": _int(1),
        "gradient_steps": _int(-1),
        "ent_coef": _float_or_str("auto"),
        "target_update_interval": _int(1),
        "target_entropy": _float_or_str("auto"),
        "use_sde": _bool(),
        "sde_sample_freq": _int(-1),
        "use_sde_at_warmup": _bool(),
        "stats_window_size": _int(1),
    },
}
_RESIDUAL = {
    "base": _choice(("pid",)),
    "scale": _float(0.0, 1.0, lo_open=True),
    "kp": _float(),
    "ki": _float(),
    "kd": _float(),
    "k_damping": _float(),
    "source": _str(),
}
_POLICY = {
    "ppo": {"net_arch": _net_arch(("pi", "vf")), "activation": _choice(ACTIVATIONS), "log_std_init": _float(),
            "ortho_init": _bool(), "mirror": _bool()},
    "sac": {"net_arch": _net_arch(("pi", "qf")), "activation": _choice(ACTIVATIONS), "log_std_init": _float(),
            "n_critics": _int(1, 10)},
}


def _env_kwarg_names() -> tuple[str, ...]:
    from rocket_env.envs.task import make_task

    return tuple(p for p in inspect.signature(make_task).parameters if p != "name") + ("name",)


# --- env ids ---------------------------------------------------------------------------------------


def env_id(name: str) -> str:
    """The full registered id of ``name`` (``TVCHold-v0`` or ``RocketEnv/TVCHold-v0``)."""
    from rocket_env.envs.registration import ENV_IDS, NAMESPACE

    full = name if "/" in name else f"{NAMESPACE}/{name}"
    if full not in ENV_IDS:
        raise ConfigError(f"env = {name!r}; allowed: {', '.join(ENV_IDS)} (or without the 'RocketEnv/' prefix)")
    return full


def env_short(name: str) -> str:
    """``TVCHold-v0`` for ``RocketEnv/TVCHold-v0``."""
    return env_id(name).split("/", 1)[1]


def registered_env_kwargs(name: str) -> dict[str, Any]:
    """The registered kwargs of an env id (a deep copy)."""
    from rocket_env.envs.registration import ENV_KWARGS

    return copy.deepcopy(ENV_KWARGS[env_short(name)])


# --- loading, merging, validating ------------------------------------------------------------------


def default_config_path(algo: str, env: str | None, scenarios: bool = False) -> Path:
    """``agents/configs/{algo}_{env-name}.toml``, or ``{algo}_scenarios.toml`` for a scenario mixture."""
    if algo not in ALGOS:
        raise ConfigError(f"algo = {algo!r}; allowed: {', '.join(ALGOS)}")
    if scenarios:
        path = CONFIG_DIR / f"{algo}_scenarios.toml"
        if not path.is_file():
            raise ConfigError(f"no default config for algo {algo!r} on a scenario mixture ({path} is missing)")
        return path
    path = CONFIG_DIR / f"{algo}_{env_short(env or 'TVCHold-v0')}.toml"
    if not path.is_file():
        raise ConfigError(f"no default config for algo {algo!r} on {env_id(env or 'TVCHold-v0')!r} ({path} is missing)")
    return path


def residual_overlay_path(algo: str) -> Path | None:
    """``agents/configs/{algo}_residual.toml`` (merged over a residual run's defaults), if there is one."""
    path = CONFIG_DIR / f"{algo}_residual.toml"
    return path if path.is_file() else None


def check_residual(table: Mapping[str, Any], where: str = "config") -> None:
    """Check a ``[residual]`` table key by key (errors name ``where``, key, value, allowed)."""
    for key, value in table.items():
        if key not in _RESIDUAL:
            raise ConfigError(f"{where}: unknown key [residual] {key!r}; allowed: {', '.join(sorted(_RESIDUAL))}")
        try:
            _RESIDUAL[key](f"{where}: [residual] {key}", value)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


def read_config_file(path: str | Path) -> dict[str, Any]:
    """Parse a TOML (or JSON, by suffix) config file; structural errors name the file."""
    p = Path(path)
    if not p.exists() or p.is_dir():
        raise ConfigError(f"config file {str(path)!r} not found")
    try:
        doc = json.loads(p.read_text()) if p.suffix == ".json" else tomllib.loads(p.read_text())
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot parse: {exc}") from None
    _check_tables(doc, str(p))
    return doc


def _check_tables(doc: Mapping[str, Any], where: str) -> None:
    for section, table in doc.items():
        if section not in SECTIONS:
            raise ConfigError(f"{where}: unknown table [{section}]; allowed: {', '.join(f'[{s}]' for s in SECTIONS)}")
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: [{section}] must be a table of keys, got {table!r}")


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``override``'s keys replacing its own, table by table (a deep copy)."""
    out = copy.deepcopy(dict(base))
    for section, table in override.items():
        out.setdefault(section, {})
        out[section].update(copy.deepcopy(dict(table)))
    return out


def validate(cfg: Mapping[str, Any], where: str = "config") -> None:
    """Check every table, key and value of a merged config (errors name ``where``, key, value, allowed)."""
    _check_tables(cfg, where)
    run = cfg.get("run", {})
    algo = run.get("algo")
    if algo not in ALGOS:
        raise ConfigError(f"{where}: [run] algo = {algo!r}; allowed: {', '.join(ALGOS)}")
    schemas = {"run": _RUN, "normalize": _NORMALIZE, "algo": _ALGO[algo], "policy": _POLICY[algo]}
    for section, schema in schemas.items():
        for key, value in cfg.get(section, {}).items():
            if key not in schema:
                raise ConfigError(f"{where}: unknown key [{section}] {key!r} for {algo}; allowed: "
                                  f"{', '.join(sorted(schema))}")
            try:
                schema[key](f"{where}: [{section}] {key}", value)
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
    check_residual(cfg.get("residual", {}), where)
    for key in ("env", "timesteps", "n_envs", "seed"):
        if key not in run:
            raise ConfigError(f"{where}: [run] {key} is missing")
    env_id(run["env"])
    if run.get("scenarios") and cfg.get("env"):
        raise ConfigError(f"{where}: [env] kwargs {sorted(cfg['env'])} with [run] scenarios = {run['scenarios']!r}: a "
                          "scenario set names its own tasks; allowed: an empty [env] table with scenarios")
    names = _env_kwarg_names()
    for key in cfg.get("env", {}):
        if key not in names:
            raise ConfigError(f"{where}: unknown env kwarg [env] {key!r}; allowed: {', '.join(names)}")
    a = cfg.get("algo", {})
    if algo == "ppo" and "batch_size" in a and "n_steps" in a and a["batch_size"] > a["n_steps"] * run["n_envs"]:
        raise ConfigError(f"{where}: [algo] batch_size = {a['batch_size']} is larger than n_steps x n_envs = "
                          f"{a['n_steps'] * run['n_envs']}; allowed: <= n_steps x n_envs")


def load_config(
    algo: str,
    env: str,
    config: str | Path | Mapping[str, Any] | None = None,
    *,
    scenarios: str | None = None,
    residual: Mapping[str, Any] | None = None,
    **run_overrides: Any,
) -> dict[str, Any]:
    """The merged, validated config of a run: the default file for (``algo``, ``env``) (or for a
    scenario mixture when ``scenarios`` is given: it goes into [run]), the residual overlay when
    ``residual`` (a ``[residual]`` table) is given, then the user's ``config`` (a file or a mapping
    of tables), then ``residual`` and ``run_overrides`` (``timesteps``, ``n_envs``, ``seed``, ...
    into [run]; None values are ignored).

    The user's file may not name a different algo or env than the flags (an error says so)."""
    base = read_config_file(default_config_path(algo, env, scenarios=bool(scenarios)))
    if residual is not None and (overlay := residual_overlay_path(algo)) is not None:
        base = merge(base, read_config_file(overlay))
    cfg = merge(base, {"run": {"algo": algo, "env": env_id(env)}})
    where = "config"
    if config is not None:
        if isinstance(config, Mapping):
            user = copy.deepcopy(dict(config))
            _check_tables(user, "config")
        else:
            user = read_config_file(config)
            where = str(config)
        urun = user.get("run", {})
        if "algo" in urun and urun["algo"] != algo:
            raise ConfigError(f"{where}: [run] algo = {urun['algo']!r} but the run trains {algo!r}; "
                              "drop the key or pass --algo")
        if "env" in urun and (not isinstance(urun["env"], str) or env_id(urun["env"]) != env_id(env)):
            raise ConfigError(f"{where}: [run] env = {urun['env']!r} but the run trains {env_id(env)!r}; "
                              "drop the key or pass --env")
        user_run = {k: v for k, v in urun.items() if k != "env"}
        cfg = merge(cfg, {**user, "run": user_run})
    overrides = {k: v for k, v in run_overrides.items() if v is not None}
    if scenarios:
        overrides["scenarios"] = str(scenarios)
    if overrides:
        cfg = merge(cfg, {"run": overrides})
    if residual is not None:
        cfg = merge(cfg, {"residual": dict(residual)})
    validate(cfg, where)
    return cfg


# --- saving ----------------------------------------------------------------------------------------


def toml_value(v: Any) -> str:
    """One value as TOML text: scalars, lists and inline tables (None entries of a table left out)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items() if x is not None) + " }"
    raise ConfigError(f"cannot write {v!r} ({type(v).__name__}) to TOML")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def to_toml(cfg: Mapping[str, Any]) -> str:
    """A config as TOML text (tables of scalars, lists and inline tables; None values left out)."""
    lines = ["# rocket-env training config (merged: defaults, --config file, flags)"]
    for section, table in cfg.items():
        lines.append(f"\n[{section}]")
        for key, value in table.items():
            if value is not None:
                lines.append(f"{_toml_key(key)} = {toml_value(value)}")
    return "\n".join(lines) + "\n"


def save_config(cfg: Mapping[str, Any], run_dir: str | Path) -> None:
    """Write ``config.json`` (what ``--resume`` reads) and ``config.toml`` (the same, to edit and
    reuse with ``--config``) into ``run_dir``."""
    from rocket_env.jsonio import write_json  # lazy: importing rocket_env registers the envs (~0.2 s)

    d = Path(run_dir)
    d.mkdir(parents=True, exist_ok=True)
    write_json(d / "config.json", cfg, end="\n")
    (d / "config.toml").write_text(to_toml(cfg))


__all__ = [
    "ALGOS", "CONFIG_DIR", "ConfigError", "check_residual", "default_config_path", "env_id", "env_short", "load_config",
    "merge", "read_config_file", "registered_env_kwargs", "residual_overlay_path", "save_config", "to_toml",
    "toml_value", "validate",
]
