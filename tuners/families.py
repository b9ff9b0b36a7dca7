"""What a tuner searches: a family of controllers indexed by a parameter vector.

Every baseline is tuned the same way (same search, same scenario split, same budget, same cost and
the same margin constraint along the burn); only the family differs:

* :class:`PIDFamily`: the seed PID's gains (kp, ki, kd, k_damping), flown with per-rocket gains so
  a whole generation of candidates is one batched simulation;
* :class:`LQRFamily`: the scheduled discrete LQR's design weights (:func:`tuners.lqr.design_lqr`:
  command weight, servo-rate weight, integral weight, observer recovery, reference prefilter);
* :class:`MPCFamily`: the same design weights plus the horizon of the linear MPC built on them
  (:func:`tuners.mpc.design_mpc`).

A family turns a parameter vector into the controller that flies (``controller``) and into the
linear loop whose margins the constraint checks along the burn (``burn_margins``). Parameters are
searched in log space, so every searched parameter is > 0 with bounds 0 < low < high.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from rocket_env.config import Rocket
from rocket_env.sim import Controller

if TYPE_CHECKING:  # the linear layer is imported on first use only, to keep importing the tuners light
    from rocket_env.linear.burn_margins import BurnMargins, BurnPlant

PID_PARAMS = ("kp", "ki", "kd", "k_damping")
LQR_PARAMS = ("actuator_weight", "actuator_rate_weight", "integral_weight", "observer_recovery_rad2",
              "prefilter_rad_s")
MPC_PARAMS = (*LQR_PARAMS, "horizon")


class ControllerFamily(Protocol):
    """The interface the objective and the searches use (module docstring)."""

    kind: str
    params: tuple[str, ...]  # every parameter of the family
    names: tuple[str, ...]  # the searched ones, in the order of the candidate vectors
    fixed: dict[str, float]  # values of the parameters that are not searched
    batched: bool  # True: ``controller`` takes (G, d) candidates and flies them as one batch

    def default_bounds(self) -> dict[str, tuple[float, float]]: ...

    def baseline(self) -> dict[str, float]: ...

    def values(self, x: np.ndarray) -> dict[str, float]: ...

    def vector(self, values: Mapping[str, float]) -> np.ndarray: ...

    def controller(self, x: np.ndarray) -> Controller: ...

    def linear_controller(self, x: np.ndarray) -> Any: ...

    def burn_margins(self, plant: BurnPlant, x: np.ndarray) -> BurnMargins: ...

    def describe(self, x: np.ndarray) -> dict[str, Any]: ...


class _Family:
    """Shared bookkeeping: searched names, fixed values, validation."""

    kind = ""
    params: tuple[str, ...] = ()
    batched = False

    def __init__(self, rocket: Rocket, names: Sequence[str], fixed: Mapping[str, float] | None,
                 defaults: Mapping[str, float]):
        names = tuple(names)
        bad = [n for n in names if n not in self.params]
        if bad or not names or len(set(names)) != len(names):
            raise ValueError(f"tuned {self.kind} parameters {list(names)}; allowed: distinct names from "
                             f"{', '.join(self.params)}")
        self.rocket = rocket
        self.names = names
        self.fixed = {k: float(v) for k, v in defaults.items()}
        for key, value in (fixed or {}).items():
            if key not in self.params:
                raise ValueError(f"fixed {self.kind} parameter {key!r}; allowed: {', '.join(self.params)}")
            if not math.isfinite(float(value)):
                raise ValueError(f"fixed {self.kind} parameter {key} = {value!r}; allowed: a finite number")
            self.fixed[key] = float(value)

    @property
    def dim(self) -> int:
        return len(self.names)

    def values(self, x: np.ndarray) -> dict[str, float]:
        """Every parameter: the fixed ones, then candidate ``x`` (d,) for the searched ones."""
        out = dict(self.fixed)
        out.update({n: float(v) for n, v in zip(self.names, np.ravel(x), strict=True)})
        return out

    def vector(self, values: Mapping[str, float]) -> np.ndarray:
        """The candidate vector of a full parameter dict (its searched entries, in order)."""
        return np.array([float(values[n]) for n in self.names])

    def baseline(self) -> dict[str, float]:
        return dict(self.fixed)

    def describe(self, x: np.ndarray) -> dict[str, Any]:
        return {"family": self.kind, "parameters": self.values(x)}


class PIDFamily(_Family):
    """The rocket's seed PID (structure from its [controller] section) with searched gains."""

    kind = "pid"
    params: tuple[str, ...] = PID_PARAMS
    batched = True

    def __init__(self, rocket: Rocket, names: Sequence[str] = ("kp", "ki", "kd"),
                 fixed: Mapping[str, float] | None = None, torque_controller: bool | None = None):
        cfg = rocket.controller
        super().__init__(rocket, names, fixed, {"kp": cfg.kp, "ki": cfg.ki, "kd": cfg.kd,
                                                "k_damping": cfg.k_damping})
        # the PID's structure is the rocket's, except the torque controller (S0-CTRL-7) when given
        self.structure = {} if torque_controller is None else {"torque_controller": bool(torque_controller)}

    def default_bounds(self) -> dict[str, tuple[float, float]]:
        """Log bounds from the scale of the rocket's own LQR gains at mid-burn: the attitude gain
        K_theta sets kp and ki, the rate gain K_q sets kd and k_damping (a PID kp of K_theta is the
        LQR's stiffness); the span is 1/50x to 2x, wide enough to hold the seed's gains."""
        from tuners.lqr import design_lqr

        m = self.rocket.motor
        sched = design_lqr(self.rocket, times_s=np.array([m.ignition_delay_s + 0.5 * m.motor.burn_time_s]))  # mid-burn
        k_theta, k_q = abs(float(sched.K[0, 0])), abs(float(sched.K[0, 1]))
        if not (k_theta > 0.0 and k_q > 0.0):
            raise ValueError(f"the LQR gains of {self.rocket.name!r} are degenerate; give the bounds yourself "
                             "(--bounds)")
        table = {"kp": (k_theta / 50.0, 2.0 * k_theta), "ki": (k_theta / 500.0, k_theta),
                 "kd": (k_q / 50.0, 2.0 * k_q), "k_damping": (k_q / 100.0, k_q)}
        return {n: table[n] for n in self.names}

    def controller(self, x: np.ndarray):
        """The PID with one gain set per row of ``x`` (G, d) (or one set for a (d,) vector)."""
        from rocket_env.flight_computer.controllers import SeedPID

        g = np.atleast_2d(np.asarray(x, dtype=float))
        kw = {n: np.full(g.shape[0], self.fixed[n]) for n in PID_PARAMS}
        for j, n in enumerate(self.names):
            kw[n] = g[:, j]
        return SeedPID.for_rocket(self.rocket, **kw, **self.structure)

    def scalar_controller(self, x: np.ndarray):
        """The PID of one candidate with scalar gains (for the linear loop)."""
        from rocket_env.flight_computer.controllers import SeedPID

        return SeedPID.for_rocket(self.rocket, **self.values(x), **self.structure)

    def linear_controller(self, x: np.ndarray):
        """The controller whose loop the margins are taken on: the scalar PID."""
        return self.scalar_controller(x)

    def burn_margins(self, plant: BurnPlant, x: np.ndarray) -> BurnMargins:
        from rocket_env.linear.burn_margins import pid_burn_margins

        return pid_burn_margins(plant, self.scalar_controller(x))

    def describe(self, x: np.ndarray) -> dict[str, Any]:
        pid = self.scalar_controller(x)
        return {**self.values(x), "k_all": float(np.ravel(pid.k_all)[0]), "reduction": pid.reduction,
                "max_angle_rad": pid.max_angle_rad, "anti_windup": pid.anti_windup,
                "derivative_on": pid.derivative_on, "torque_controller": pid.torque_controller,
                "reference_thrust_n": pid.reference_thrust_n, "controller_dt_s": pid.period_s,
                "convention": "radians in and out; the output is the mount/fin angle before x reduction"}


# The LQR family's defaults (the design before tuning: the shared cost's own weights, no servo-rate
# weight, no integral, no recovery, no prefilter) and search bounds (log space). Units: see
# tuners.lqr.design_lqr.
LQR_DEFAULTS = {"actuator_weight": 0.1, "actuator_rate_weight": 0.0, "integral_weight": 0.0,
                "observer_recovery_rad2": 0.0, "prefilter_rad_s": 0.0}
LQR_BOUNDS = {"actuator_weight": (1.0, 300.0), "actuator_rate_weight": (1e-6, 1e-1), "integral_weight": (10.0, 1e5),
              "observer_recovery_rad2": (1e-6, 1e-1), "prefilter_rad_s": (3.0, 60.0)}
LQR_SEARCHED = ("actuator_weight", "actuator_rate_weight", "integral_weight", "observer_recovery_rad2",
                "prefilter_rad_s")


class LQRFamily(_Family):
    """The scheduled LQR with observer, by its design weights (:func:`tuners.lqr.design_lqr`)."""

    kind = "lqr"
    params: tuple[str, ...] = LQR_PARAMS

    def __init__(self, rocket: Rocket, names: Sequence[str] = LQR_SEARCHED, fixed: Mapping[str, float] | None = None,
                 n_points: int = 8):
        super().__init__(rocket, names, fixed, self._defaults())
        self.n_points = int(n_points)
        from rocket_env.linear.rocket_model import nominal_model

        self.model = nominal_model(rocket)  # converted once for every candidate's design
        self._models: list | None = None  # the schedule's linear models: made once, the weights do not move them
        self._designs: dict[tuple[Any, ...], Any] = {}  # the last candidates' designs (fly, check, margins)

    def _defaults(self) -> dict[str, float]:
        return dict(LQR_DEFAULTS)

    def default_bounds(self) -> dict[str, tuple[float, float]]:
        return {n: LQR_BOUNDS[n] for n in self.names}

    def schedule(self, x: np.ndarray):
        """The LQR design of candidate ``x`` (kept for the candidate's flights, checks and margins)."""
        from tuners.lqr import design_lqr, schedule_models, schedule_times

        key = tuple(sorted(self.values(x).items()))  # fixed values too: score() may change them
        if key in self._designs:
            return self._designs[key]
        times = schedule_times(self.model, self.n_points)
        if self._models is None:
            self._models = schedule_models(self.model, times)
        v = self.values(x)
        sched = design_lqr(self.model, times_s=times, actuator_weight=v["actuator_weight"],
                           actuator_rate_weight=v["actuator_rate_weight"], integral_weight=v["integral_weight"],
                           observer_recovery_rad2=v["observer_recovery_rad2"], prefilter_rad_s=v["prefilter_rad_s"],
                           models=self._models)
        if len(self._designs) >= 16:
            self._designs.pop(next(iter(self._designs)))
        self._designs[key] = sched
        return sched

    def controller(self, x: np.ndarray):
        return self.schedule(x).controller("tuned LQR")

    def linear_controller(self, x: np.ndarray):
        """The linear controller whose loop the margins are taken on."""
        return self.schedule(x).controller()

    def burn_margins(self, plant: BurnPlant, x: np.ndarray) -> BurnMargins:
        from rocket_env.linear.burn_margins import state_feedback_burn_margins

        return state_feedback_burn_margins(plant, self.linear_controller(x))


MPC_DEFAULT_HORIZON = 20
MPC_HORIZON_BOUNDS = (5.0, 40.0)


class MPCFamily(LQRFamily):
    """Linear MPC on the LQR's design weights (:func:`tuners.mpc.design_mpc`); ``horizon`` in
    controller periods (rounded to an integer)."""

    kind = "mpc"
    params: tuple[str, ...] = MPC_PARAMS

    def __init__(self, rocket: Rocket, names: Sequence[str] = (*LQR_SEARCHED, "horizon"),
                 fixed: Mapping[str, float] | None = None, n_points: int = 8):
        super().__init__(rocket, names, fixed, n_points)

    def _defaults(self) -> dict[str, float]:
        return {**LQR_DEFAULTS, "horizon": float(MPC_DEFAULT_HORIZON)}

    def default_bounds(self) -> dict[str, tuple[float, float]]:
        table = {**LQR_BOUNDS, "horizon": MPC_HORIZON_BOUNDS}
        return {n: table[n] for n in self.names}

    def design(self, x: np.ndarray):
        """The MPC of candidate ``x`` (kept, as the LQR schedules are)."""
        from tuners.mpc import design_mpc

        key = ("mpc", *sorted(self.values(x).items()))
        if key not in self._designs:
            if len(self._designs) >= 16:
                self._designs.pop(next(iter(self._designs)))
            self._designs[key] = design_mpc(self.schedule(x), horizon=int(round(self.values(x)["horizon"])),
                                            rocket=self.rocket)
        return self._designs[key]

    def controller(self, x: np.ndarray):
        return self.design(x).controller()

    def linear_controller(self, x: np.ndarray):
        """The unconstrained MPC is the LQR of its terminal weight: its loop is that state feedback."""
        return self.design(x).linear_equivalent()


FAMILIES = {"pid": PIDFamily, "lqr": LQRFamily, "mpc": MPCFamily}


def make_family(kind: str, rocket: Rocket, names: Sequence[str] | None = None,
                fixed: Mapping[str, float] | None = None) -> ControllerFamily:
    """The family ``kind`` (pid, lqr, mpc) of ``rocket``, searching ``names`` (default: the family's)."""
    if kind not in FAMILIES:
        raise ValueError(f"controller family = {kind!r}; allowed: {', '.join(FAMILIES)}")
    cls: Any = FAMILIES[kind]
    if names is None:
        return cls(rocket, fixed=fixed)
    return cls(rocket, names=names, fixed=fixed)


__all__ = ["FAMILIES", "LQR_BOUNDS", "LQR_DEFAULTS", "LQR_PARAMS", "MPC_PARAMS", "PID_PARAMS", "ControllerFamily",
           "LQRFamily", "MPCFamily", "PIDFamily", "make_family"]
