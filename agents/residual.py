"""Residual policies: a tuned controller flies the rocket and the learned policy adds a bounded correction.

With ``rocket-env train --residual pid[:TUNE_RESULT.json]`` the policy's action a in [-1, 1] is
not the command itself: the command / delta_max of every tick is

    cmd_base / delta_max + scale x a        (clipped to [-1, 1], the env's action)

where cmd_base is the base controller's command (the seed PID structure of the rocket file with
the given gains) and ``scale`` the correction's bound as a fraction of full travel. A policy
that outputs zero flies the base controller exactly, so training starts from its behaviour (calm
air stays calm) and the correction only has to learn what the PID misses.

The same base runs in training (inside the compiled env step, :class:`rocket_env.envs.sb3.RocketSB3VecEnv`)
and in flight (:class:`ResidualBase`, the same compiled law tick by tick), so a saved residual
policy flies as it trained. The spec is a ``[residual]`` table of the training config and is
saved in the policy's ``policy.json``. This module imports neither torch nor SB3.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.config import ConfigError

if TYPE_CHECKING:
    from rocket_env.config import Rocket
    from rocket_env.flight_computer.controllers import SeedPID
    from rocket_env.sim import SensedState

RESIDUAL_BASES = ("pid",)
DEFAULT_SCALE = 0.2  # the correction's bound: a fifth of full travel
GAIN_KEYS = ("kp", "ki", "kd", "k_damping")
BASE_HORIZON_S = 120.0  # the base law's per-tick tables cover flights this long (the last value holds after)


@dataclass(frozen=True)
class ResidualSpec:
    """What a residual policy adds its correction to.

    Parameters
    ----------
    base : the base controller's kind ("pid": the rocket file's seed PID structure)
    scale : the correction's bound, a fraction of full travel in (0, 1]
    gains : kp, ki, kd, k_damping (rad/rad, as the flight computer uses them); missing ones are the
        rocket file's
    source : where the gains came from (a tune result's path, or "rocket file")
    """

    base: str = "pid"
    scale: float = DEFAULT_SCALE
    gains: Mapping[str, float] = field(default_factory=dict)
    source: str = "rocket file"

    def __post_init__(self) -> None:
        from agents.config import check_residual

        check_residual({"base": self.base, "scale": self.scale, **dict(self.gains)})

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str = "config") -> ResidualSpec:
        """A spec from a config's ``[residual]`` table (or a policy.json's ``residual`` entry);
        ``where`` names it in errors."""
        from agents.config import check_residual

        if not isinstance(table, Mapping):
            raise ConfigError(f"{where}: residual = {table!r}; allowed: a table")
        check_residual(table, where)
        return cls(base=table.get("base", "pid"), scale=table.get("scale", DEFAULT_SCALE),
                   gains={k: table[k] for k in GAIN_KEYS if k in table}, source=table.get("source", "rocket file"))

    def as_table(self) -> dict[str, Any]:
        """The ``[residual]`` table of this spec (what :meth:`from_table` reads)."""
        return {"base": self.base, "scale": float(self.scale), **{k: float(v) for k, v in self.gains.items()},
                "source": self.source}

    def controller(self, rocket: Rocket) -> SeedPID:
        """The base controller on ``rocket`` (its [controller] structure, these gains)."""
        from rocket_env.flight_computer.controllers import SeedPID

        return SeedPID.for_rocket(rocket, **{k: float(v) for k, v in self.gains.items()})


class ResidualBase:
    """A residual policy's base controller flown tick by tick from what the env core senses: the
    compiled law of :meth:`ResidualSpec.controller`, with one state per rocket, so each tick gives
    the command the training env's compiled step gave (:func:`rocket_env.sim.laws.law_commands`).

    ``command(obs)`` needs a :class:`~rocket_env.sim.SensedState` with the env's observation
    vector (``features``: the setpoint's rate), at the flight-computer ticks from 0."""

    def __init__(self, spec: ResidualSpec, rocket: Rocket):
        self.spec = spec
        self.controller = spec.controller(rocket)
        self.dt_s = float(rocket.simulation.controller_dt_s)
        self._ticks = np.arange(int(math.ceil(BASE_HORIZON_S / self.dt_s)) + 1) * self.dt_s
        self.law = self.controller.compiled_law(1, self._ticks)

    def reset(self, n: int) -> None:
        """A fresh state for ``n`` rockets."""
        self.law = self.controller.compiled_law(int(n), self._ticks)

    def command(self, obs: SensedState) -> np.ndarray:
        """The base command (rad, mount or fin angle before the reduction), shape (N,)."""
        from rocket_env.envs.core import O_SPRATE
        from rocket_env.sim.laws import law_commands

        theta = np.ascontiguousarray(obs.theta_rad, dtype=np.float64)
        n = theta.shape[0]
        if self.law.state.shape[0] != n:
            self.reset(n)
        if obs.features is None or obs.setpoint_rad is None:
            raise ValueError("a residual policy's base needs the env's observation (features) and each rocket's "
                             "setpoint: fly it through the env core (rocket_env.envs.rollout.rollout)")
        tick = int(round(obs.t_s / self.dt_s))
        out = np.empty(n)
        law_commands(self.law, tick, float(obs.t_s), theta, np.ascontiguousarray(obs.q_rad_s, dtype=np.float64),
                     np.ascontiguousarray(obs.setpoint_rad, dtype=np.float64),
                     np.ascontiguousarray(np.asarray(obs.features)[:, O_SPRATE], dtype=np.float64), out)
        return out


def rocket_ref(rocket: Rocket) -> str:
    """How a policy.json names the rocket it trained on: a built-in rocket's name, else its file."""
    from pathlib import Path

    from rocket_env.config.rocket import ROCKETS_DIR

    src = Path(rocket.source)
    if "(" in rocket.source or not src.is_file():
        raise ConfigError(f"rocket {rocket.name!r} ({rocket.source}) is not a plain rocket file; a residual policy "
                          "needs one to rebuild its base controller (write the changed rocket to a file)")
    return src.stem if src.resolve().parent == ROCKETS_DIR.resolve() else str(src.resolve())


def base_from_meta(meta: Mapping[str, Any]) -> ResidualBase | None:
    """The :class:`ResidualBase` that a policy.json's ``residual`` and ``rocket_file`` name (None: a plain policy)."""
    if not meta.get("residual"):
        return None
    from rocket_env.config import load_rocket

    if not isinstance(meta.get("rocket_file"), str):
        raise ConfigError("policy.json: a residual policy without 'rocket_file' (the rocket its base controller flies)")
    try:
        rocket = load_rocket(meta["rocket_file"])
    except (OSError, ValueError) as exc:
        raise ConfigError(f"policy.json: rocket_file = {meta['rocket_file']!r}: {exc}") from None
    return ResidualBase(ResidualSpec.from_table(meta["residual"], "policy.json"), rocket)


def residual_from_tune_result(doc: Mapping[str, Any], path: str, scale: float = DEFAULT_SCALE) -> ResidualSpec:
    """The spec of ``--residual pid:PATH``: the PID gains of a tune result already read and checked
    (``doc``, :func:`experiments.tune_results.read_tune_result`'s checks) from ``path``."""
    raw = doc.get("parameters") or doc.get("gains") or {}
    gains = {}
    for k in GAIN_KEYS:
        if k in raw:
            v = raw[k]
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ConfigError(f"{path}: {k} = {v!r}; allowed: a finite number (a tune result's PID gain)")
            gains[k] = float(v)
    return ResidualSpec(base="pid", scale=scale, gains=gains, source=str(path))


__all__ = ["BASE_HORIZON_S", "DEFAULT_SCALE", "GAIN_KEYS", "RESIDUAL_BASES", "ResidualBase", "ResidualSpec",
           "base_from_meta", "residual_from_tune_result", "rocket_ref"]
