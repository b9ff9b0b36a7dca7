"""The tuning objective: the shared cost of candidate controllers over a scenario set.

A candidate is a parameter vector of a controller family (:mod:`tuners.families`: PID gains, or
the LQR / MPC design weights). PID candidates fly as ONE batched simulation per generation
(:func:`rocket_env.envs.rollout.rollout` with per-row gains and tasks, chunked only to bound
memory); LQR and MPC candidates are designed one by one and each flies every episode in one
batch. A candidate's cost is the scenario-weighted score
(:func:`rocket_env.envs.scenarios.weighted_score`) of the mean episode cost; failures are already
inside it as the shared cost's bounded penalty, so the landscape stays finite and
well-conditioned. Optional constraints add a penalty per unit of (relative) violation: flight
figures (overshoot, time in saturation, max deflection) and the stability margins along the whole
burn (:mod:`rocket_env.linear.burn_margins`: minimum phase margin, upper gain margin and lower gain
margin, the loop broken at the plant input, checked every 25 ms and at the thrust peak, the
steepest thrust change and the start of tail-off).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rocket_env.backends import Backend
from rocket_env.config import Rocket
from rocket_env.envs.rollout import Rollout, rollout
from rocket_env.envs.scenarios import ScenarioSet, scenario_means
from tuners.families import ControllerFamily, make_family

if TYPE_CHECKING:  # the linear layer is imported on first use only, to keep this import light
    from rocket_env.linear.burn_margins import BurnMargins, BurnPlant

CONSTRAINTS = ("max_overshoot_pct", "max_saturation_s", "max_deflection_rad", "min_phase_margin_deg",
               "min_gain_margin_db", "max_final_p2p_deg")
FLIGHT_CONSTRAINTS = ("max_overshoot_pct", "max_saturation_s", "max_deflection_rad")  # read from the flights
CONSTRAINT_PENALTY = 10.0  # cost units per unit of (relative) violation
# What a first flight needs from the linear model along the burn (servo and sample delays in):
# the classical 30 deg / 6 dB (from lift-off to the start of tail-off), the gain margin both ways
# (the loop gain may rise by 6 dB and, the open loop being unstable, fall by 6 dB). The tuners
# apply them unless told otherwise.
# And no limit cycle after a step: the peak-to-peak attitude over the last second of a 10 and a 20
# deg step (the set's own step scenario with its step resized; tuning seeds) at most 0.5 deg.
DEFAULT_CONSTRAINTS = {"min_phase_margin_deg": 30.0, "min_gain_margin_db": 6.0, "max_final_p2p_deg": 0.5}
STEP_CHECK_DEG = (10.0, 20.0)  # step sizes of the limit-cycle check (deg, this edge)
STEP_CHECK_SEEDS = 2  # tuning seeds flown per step size
FINAL_WINDOW_S = 1.0  # the limit-cycle check's window at the end of the episode (s)


@dataclass
class Evaluation:
    """Figures of G candidates: ``cost`` (G,) is what the search minimises."""

    gains: np.ndarray  # (G, d) the candidate vectors
    cost: np.ndarray  # (G,)
    scenario_cost: np.ndarray  # (G, S) mean episode cost per scenario
    failure_rate: np.ndarray  # (G, S)
    penalty: np.ndarray  # (G,) constraint penalty included in cost
    shared_cost: np.ndarray  # (G,) the shared cost alone (weighted mean episode cost, no penalties)
    rollouts: list[tuple[np.ndarray, Rollout]] = field(default_factory=list, repr=False)  # (candidate rows, rollout)


class Objective:
    """Cost of candidate controllers on a scenario set (module docstring).

    ``family``: a :class:`~tuners.families.ControllerFamily`, or its kind ("pid", "lqr", "mpc")
    built for ``rocket`` with ``names`` searched (default: the family's own; "pid" searches kp, ki,
    kd) and ``fixed`` values of the others (PID default: the rocket file's). The PID's structure
    (anti-windup, derivative mode, torque controller, k_all and the canard sign flip) is the
    rocket's, exactly as it will fly. ``backend``: where each generation's candidate x episode rows
    fly (:mod:`rocket_env.backends`; default this process): a backend with several workers gets the
    rows in chunks, one task each, and the same costs.
    """

    def __init__(
        self,
        rocket: Rocket,
        scenarios: ScenarioSet,
        names: Sequence[str] | None = None,
        split: str = "tune",
        fixed: dict[str, float] | None = None,
        constraints: dict[str, float] | None = None,
        max_rows: int = 4096,
        family: str | ControllerFamily = "pid",
        backend: Backend | None = None,
    ):
        if isinstance(family, str):
            if family == "pid" and names is None:
                names = ("kp", "ki", "kd")
            self.family: ControllerFamily = make_family(family, rocket, names, fixed)
        else:
            if names is not None or fixed is not None:
                raise ValueError("names and fixed belong to the family: give them to it, not to Objective")
            self.family = family
        self.rocket = rocket
        self.scenarios = scenarios
        self.split = split
        self.constraints = dict(constraints or {})
        for key, value in self.constraints.items():
            if key not in CONSTRAINTS:
                raise ValueError(f"constraint {key!r}; allowed: {', '.join(CONSTRAINTS)}")
            if not math.isfinite(value):
                raise ValueError(f"constraint {key} = {value!r}; allowed: a finite number")
        self.max_rows = int(max_rows)
        self.backend = backend
        self.evaluations = 0
        self._plant: BurnPlant | None = None  # built on the first margin check

    @property
    def names(self) -> tuple[str, ...]:
        return self.family.names

    @property
    def fixed(self) -> dict[str, float]:
        return self.family.fixed

    @property
    def dim(self) -> int:
        return len(self.family.names)

    def gain_dict(self, x: np.ndarray) -> dict[str, float]:
        """Every parameter of candidate ``x`` (d,): the fixed ones and the searched ones."""
        return self.family.values(x)

    def controller(self, gains: np.ndarray):
        """The controller of candidate(s) ``gains``: PID (G, d) with per-row gains, others one (d,)."""
        return self.family.controller(gains)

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
        per_chunk = max(1, self.max_rows // n_ep) if self.family.batched else 1
        costs = np.zeros((x.shape[0], n_ep))
        raw = np.zeros((x.shape[0], n_ep))
        failed = np.zeros((x.shape[0], n_ep), dtype=bool)
        kept = []
        for c0 in range(0, x.shape[0], per_chunk):
            chunk = x[c0 : c0 + per_chunk]
            ctrl = self.family.controller(np.repeat(chunk, n_ep, axis=0) if self.family.batched else chunk[0])
            ro = rollout(tasks[0], ctrl, seeds * chunk.shape[0], tasks=tasks * chunk.shape[0],
                         logs=keep or self._needs_logs, backend=self.backend)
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
        penalty = self._margin_penalty(x) + self._step_penalty(x) + (cost - shared)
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

    def step_check_rows(self) -> tuple[list[Any], list[int]] | None:
        """(tasks, seeds) of the limit-cycle check: the first step scenario of the split with its step
        resized to each of ``STEP_CHECK_DEG`` (same sign and time), on its first tuning seeds; None
        when the set flies no step."""
        import dataclasses

        from rocket_env.config import Setpoint

        tasks, seeds, _ = self.scenarios.rows(self.split)
        steps = [(t, sd) for t, sd in zip(tasks, seeds, strict=True) if t.setpoint is not None
                 and t.setpoint.kind == "step" and t.setpoint.value != 0.0]
        if not steps:
            return None
        base = steps[0][0]
        program = base.setpoint
        assert program is not None  # steps holds step scenarios only
        own = [sd for t, sd in steps if t == base][:STEP_CHECK_SEEDS]
        out_t, out_s = [], []
        for deg in STEP_CHECK_DEG:
            sp = Setpoint("step", math.copysign(math.radians(deg), program.value), program.t_s)
            out_t += [dataclasses.replace(base, setpoint=sp)] * len(own)
            out_s += own
        return out_t, out_s

    def final_p2p_deg(self, x: np.ndarray) -> np.ndarray:
        """Per candidate, the largest peak-to-peak attitude (deg) over the last ``FINAL_WINDOW_S`` of the
        limit-cycle check's step episodes (NaN when the set flies no step)."""
        rows = self.step_check_rows()
        out = np.full(x.shape[0], math.nan)
        if rows is None:
            return out
        tasks, seeds = rows
        n = len(seeds)
        groups = [x] if self.family.batched else [x[g : g + 1] for g in range(x.shape[0])]
        g0 = 0
        for chunk in groups:
            ctrl = self.family.controller(np.repeat(chunk, n, axis=0) if self.family.batched else chunk[0])
            ro = rollout(tasks[0], ctrl, seeds * chunk.shape[0], tasks=tasks * chunk.shape[0], backend=self.backend)
            window = int(round(FINAL_WINDOW_S / tasks[0].controller_dt_s))
            p2p = np.array([np.ptp(ro.theta_rad[i, max(0, ro.steps[i] - window) : ro.steps[i] + 1])
                            for i in range(ro.n)])
            out[g0 : g0 + chunk.shape[0]] = np.degrees(p2p.reshape(chunk.shape[0], n).max(axis=1))
            g0 += chunk.shape[0]
        return out

    def _step_penalty(self, x: np.ndarray) -> np.ndarray:
        if "max_final_p2p_deg" not in self.constraints:
            return np.zeros(x.shape[0])
        limit = float(self.constraints["max_final_p2p_deg"])
        p2p = self.final_p2p_deg(x)
        short = np.where(np.isfinite(p2p), np.maximum(p2p - limit, 0.0), 0.0)
        return CONSTRAINT_PENALTY * short / max(abs(limit), 1e-9)

    def _margin_penalty(self, x: np.ndarray) -> np.ndarray:
        keys = [k for k in ("min_phase_margin_deg", "min_gain_margin_db") if k in self.constraints]
        out = np.zeros(x.shape[0])
        if not keys:
            return out
        for g in range(x.shape[0]):
            out[g] = margin_penalty(self.burn_margins(x[g]), self.constraints)
        return out

    @property
    def plant(self) -> BurnPlant:
        """The rocket's linear models along the burn, built once (:func:`rocket_env.linear.burn_margins.burn_plant`)."""
        if self._plant is None:
            from rocket_env.linear.burn_margins import burn_plant

            self._plant = burn_plant(self.rocket)
        return self._plant

    def burn_margins(self, x: np.ndarray) -> BurnMargins:
        """The margins of candidate ``x`` (d,) along the burn, lift-off to the start of tail-off (the loop
        broken at the plant input)."""
        return self.family.burn_margins(self.plant, np.asarray(x, dtype=float))


def margin_penalty(margins: BurnMargins, constraints: dict[str, Any]) -> float:
    """The constraint penalty of a margin sweep: per unit of relative shortfall of the minimum phase
    margin, the minimum upper gain margin and the lower gain margin (the loop gain must be able to
    fall by ``min_gain_margin_db`` too), ``CONSTRAINT_PENALTY`` each; a loop unstable anywhere on the
    checked stretch of the burn, or a margin that is NaN, costs as a shortfall of the whole limit plus one."""
    out = 0.0
    checks = []
    if "min_phase_margin_deg" in constraints:
        checks.append((float(constraints["min_phase_margin_deg"]), margins.min_phase_margin_deg))
    if "min_gain_margin_db" in constraints:
        limit = float(constraints["min_gain_margin_db"])
        checks.append((limit, margins.min_gain_margin_db))
        checks.append((limit, -margins.worst_lower_gain_margin_db))  # -inf (no lower limit) passes
    for limit, value in checks:
        value = float(value) if margins.all_stable else -math.inf
        if math.isnan(value):  # a margin that could not be found is not a margin met
            value = -math.inf
        short = limit - value if math.isfinite(value) else (abs(limit) + 1.0 if value < 0 else 0.0)
        out += CONSTRAINT_PENALTY * max(0.0, short) / max(abs(limit), 1.0)
    return out


__all__ = ["CONSTRAINTS", "DEFAULT_CONSTRAINTS", "Evaluation", "Objective", "margin_penalty"]
