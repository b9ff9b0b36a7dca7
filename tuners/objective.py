"""The tuning objective: the shared cost of PID gain sets over a scenario set.

One call flies a whole generation of candidate gain sets on every episode of the scenario set as
ONE batched simulation (:func:`rocket_env.envs.rollout.rollout` with per-row gains and tasks),
chunked only to bound memory. A candidate's cost is the scenario-weighted score
(:func:`rocket_env.envs.scenarios.weighted_score`) of the mean episode cost; failures are already
inside it as the shared cost's bounded penalty, so the landscape stays finite and
well-conditioned. Optional constraints add a penalty per unit of
violation: flight figures (overshoot, time in saturation, max deflection) and linear-model margins
along the burn (phase and gain margin).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from rocket_env.config import Rocket
from rocket_env.envs.rollout import Rollout, rollout
from rocket_env.envs.scenarios import ScenarioSet, scenario_means
from rocket_env.flight_computer.controllers import SeedPID

if TYPE_CHECKING:  # margins() imports the linear layer on first use only, to keep this import light
    from rocket_env.linear.rocket_model import RocketLinearModel

PARAMS = ("kp", "ki", "kd", "k_damping")
CONSTRAINTS = ("max_overshoot_pct", "max_saturation_s", "max_deflection_rad", "min_phase_margin_deg",
               "min_gain_margin_db")
FLIGHT_CONSTRAINTS = ("max_overshoot_pct", "max_saturation_s", "max_deflection_rad")  # read from the flights
CONSTRAINT_PENALTY = 10.0  # cost units per unit of (relative) violation
# What a first flight needs from the linear model along the burn (servo and sample delays in):
# the classical 30 deg / 6 dB. The tuners apply them unless told otherwise.
DEFAULT_CONSTRAINTS = {"min_phase_margin_deg": 30.0, "min_gain_margin_db": 6.0}


@dataclass
class Evaluation:
    """Figures of G candidates: ``cost`` (G,) is what the search minimises."""

    gains: np.ndarray  # (G, d)
    cost: np.ndarray  # (G,)
    scenario_cost: np.ndarray  # (G, S) mean episode cost per scenario
    failure_rate: np.ndarray  # (G, S)
    penalty: np.ndarray  # (G,) constraint penalty included in cost
    shared_cost: np.ndarray  # (G,) the shared cost alone (weighted mean episode cost, no penalties)
    rollouts: list[tuple[np.ndarray, Rollout]] = field(default_factory=list, repr=False)  # (candidate rows, rollout)


class Objective:
    """Cost of PID gain sets on a scenario set (module docstring).

    ``names``: the searched gains (a subset of kp, ki, kd, k_damping); ``fixed``: values of the
    others (default: the rocket file's). The PID's structure (anti-windup, derivative mode, torque
    controller, k_all and the canard sign flip) is the rocket's, exactly as it will fly.
    """

    def __init__(
        self,
        rocket: Rocket,
        scenarios: ScenarioSet,
        names: Sequence[str] = ("kp", "ki", "kd"),
        split: str = "tune",
        fixed: dict[str, float] | None = None,
        constraints: dict[str, float] | None = None,
        max_rows: int = 4096,
    ):
        bad = [n for n in names if n not in PARAMS]
        if bad or not names or len(set(names)) != len(names):
            raise ValueError(f"tuned gains {list(names)}; allowed: distinct names from {', '.join(PARAMS)}")
        self.rocket = rocket
        self.scenarios = scenarios
        self.names = tuple(names)
        self.split = split
        cfg = rocket.controller
        self.fixed = {"kp": cfg.kp, "ki": cfg.ki, "kd": cfg.kd, "k_damping": cfg.k_damping}
        for key, value in (fixed or {}).items():
            if key not in PARAMS:
                raise ValueError(f"fixed gain {key!r}; allowed: {', '.join(PARAMS)}")
            self.fixed[key] = float(value)
        self.constraints = dict(constraints or {})
        for key, value in self.constraints.items():
            if key not in CONSTRAINTS:
                raise ValueError(f"constraint {key!r}; allowed: {', '.join(CONSTRAINTS)}")
            if not math.isfinite(value):
                raise ValueError(f"constraint {key} = {value!r}; allowed: a finite number")
        self.max_rows = int(max_rows)
        self.evaluations = 0
        self._margin_models: list[RocketLinearModel] | None = None  # built on the first margins() call

    @property
    def dim(self) -> int:
        return len(self.names)

    def gain_dict(self, x: np.ndarray) -> dict[str, float]:
        out = dict(self.fixed)
        out.update({n: float(v) for n, v in zip(self.names, x, strict=True)})
        return out

    def controller(self, gains: np.ndarray) -> SeedPID:
        """The rocket's PID with per-row gains (rows x d)."""
        g = np.atleast_2d(gains)
        kw = {n: np.full(g.shape[0], self.fixed[n]) for n in PARAMS}
        for j, n in enumerate(self.names):
            kw[n] = g[:, j]
        return SeedPID.for_rocket(self.rocket, **kw)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate(x).cost

    def evaluate(self, x: np.ndarray, split: str | None = None, keep: bool = False) -> Evaluation:
        """Fly candidates ``x`` (G, d) on every episode of the split; ``keep`` keeps the rollouts."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.shape[1] != self.dim:
            raise ValueError(f"candidates have {x.shape[1]} columns; expected {self.dim} ({', '.join(self.names)})")
        if not np.all(np.isfinite(x)):
            raise ValueError("candidate gains must be finite")
        tasks, seeds, index = self.scenarios.rows(split or self.split)
        n_ep = len(seeds)
        if n_ep == 0:
            raise ValueError(f"scenario set {self.scenarios.name!r} has no {split or self.split} episodes")
        s = len(self.scenarios.scenarios)
        idx = np.asarray(index)
        per_chunk = max(1, self.max_rows // n_ep)
        costs = np.zeros((x.shape[0], n_ep))
        raw = np.zeros((x.shape[0], n_ep))
        failed = np.zeros((x.shape[0], n_ep), dtype=bool)
        kept = []
        for c0 in range(0, x.shape[0], per_chunk):
            chunk = x[c0 : c0 + per_chunk]
            rows = np.repeat(chunk, n_ep, axis=0)
            ro = rollout(tasks[0], self.controller(rows), seeds * chunk.shape[0], tasks=tasks * chunk.shape[0],
                         logs=keep or self._needs_logs)
            costs[c0 : c0 + chunk.shape[0]] = ro.episode_cost.reshape(chunk.shape[0], n_ep)
            raw[c0 : c0 + chunk.shape[0]] = costs[c0 : c0 + chunk.shape[0]]
            failed[c0 : c0 + chunk.shape[0]] = ro.failed.reshape(chunk.shape[0], n_ep)
            penalty_rows = self._flight_penalty(ro)
            if penalty_rows is not None:
                costs[c0 : c0 + chunk.shape[0]] += penalty_rows.reshape(chunk.shape[0], n_ep)
            if keep:
                kept.append((np.arange(c0, c0 + chunk.shape[0]), ro))
        self.evaluations += x.shape[0]
        scen = scenario_means(costs, idx, s)
        fail = scenario_means(failed, idx, s)
        cost = self.scenarios.score(scen)
        shared = np.asarray(self.scenarios.score(scenario_means(raw, idx, s)))  # (G,): the means are (G, S)
        penalty = self._margin_penalty(x) + (cost - shared)
        return Evaluation(gains=x, cost=shared + penalty, scenario_cost=scen, failure_rate=fail, penalty=penalty,
                          shared_cost=shared, rollouts=kept)

    # -- constraints ------------------------------------------------------------------------------
    @property
    def _needs_logs(self) -> bool:
        """The flight constraints read the per-tick logs; the shared cost alone does not."""
        return any(k in self.constraints for k in FLIGHT_CONSTRAINTS)

    def _flight_penalty(self, ro: Rollout) -> np.ndarray | None:
        keys = [k for k in FLIGHT_CONSTRAINTS if k in self.constraints]
        if not keys:
            return None
        out = np.zeros(ro.n)
        for i in range(ro.n):
            m = ro.metrics(i)
            for key, metric in (("max_overshoot_pct", "overshoot_pct"), ("max_saturation_s", "time_in_saturation_s"),
                                ("max_deflection_rad", "max_deflection_rad")):
                if key in keys and math.isfinite(m[metric]):
                    limit = self.constraints[key]
                    out[i] += CONSTRAINT_PENALTY * max(0.0, m[metric] - limit) / max(abs(limit), 1e-9)
        return out

    def _margin_penalty(self, x: np.ndarray) -> np.ndarray:
        keys = [k for k in ("min_phase_margin_deg", "min_gain_margin_db") if k in self.constraints]
        if not keys:
            return np.zeros(x.shape[0])
        out = np.zeros(x.shape[0])
        for g in range(x.shape[0]):
            for row in self.margins(x[g]):
                for key, field_ in (("min_phase_margin_deg", "phase_margin_deg"),
                                    ("min_gain_margin_db", "gain_margin_db")):
                    if key not in keys:
                        continue
                    value = row[field_] if row["stable"] else -math.inf
                    limit = self.constraints[key]
                    short = limit - value if math.isfinite(value) else abs(limit) + 1.0
                    out[g] += CONSTRAINT_PENALTY * max(0.0, short) / max(abs(limit), 1.0)
        return out

    def margins(self, x: np.ndarray, n_times: int = 6) -> list[dict]:
        """PM / GM of the candidate PID on the rocket's linear models along the burn."""
        from rocket_env.linear.loops import pid_loop
        from rocket_env.linear.margins import loop_margins
        from rocket_env.linear.rocket_model import burn_times, linear_model, nominal_model

        if self._margin_models is None:
            model = nominal_model(self.rocket)  # converted once for all the times
            times = burn_times(model, n_times, margin_s=0.3)
            self._margin_models = [linear_model(model, float(t), servo_delay=True) for t in times]
        pid = self.controller(np.asarray(x, dtype=float)[None, :])
        def first(v) -> float:
            return float(np.ravel(v)[0])

        scalar = SeedPID(kp=first(pid.kp), ki=first(pid.ki), kd=first(pid.kd), k_all=first(pid.k_all),
                         k_damping=first(pid.k_damping), max_angle_rad=pid.max_angle_rad, reduction=pid.reduction,
                         torque_controller=pid.torque_controller, reference_thrust_n=pid.reference_thrust_n,
                         thrust_n=pid.thrust_n)
        rows = []
        for lm in self._margin_models:
            m = loop_margins(pid_loop(lm, scalar))
            rows.append({"t_s": lm.point.t_s, "stable": bool(m.stable), "phase_margin_deg": m.phase_margin_deg,
                         "gain_margin_db": m.gain_margin_db, "gain_margin_lower_db": m.gain_margin_lower_db,
                         "crossover_hz": m.crossover_hz})
        return rows


__all__ = ["CONSTRAINTS", "DEFAULT_CONSTRAINTS", "Evaluation", "Objective", "PARAMS"]
