"""The one cost every controller is scored by: envs (reward = -cost), tuners, LQR and benchmarks.

Per flight-computer period of length ``dt`` (s), with the attitude error e = theta_sp - theta
(rad, true state), the pitch rate Q (rad/s, true state) and the normalised actuator command
a = u / delta_max in [-1, 1]::

    c = dt * (w_att e^2 + w_rate Q^2 + w_act a^2) + w_da (a - a_prev)^2

and, once, at a failure (tumble, crash or non-finite state)::

    c_fail = w_fail * (1 + remaining_time / episode_time)

so that failing is always worse than any finite flight, failing early is worse than failing late,
and the penalty stays bounded (at most 2 w_fail) so that searches over gains stay well-conditioned.

The continuous part is the discrete form of J = integral (x' Q x + u' R u) dt with
Q = diag(w_att, w_rate) on (theta, Q) and R = w_act / delta_max^2 on the mount or fin angle
(rad): :meth:`CostWeights.lqr_weights` gives exactly those matrices, so the LQR baseline
optimises this same yardstick.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numba import njit

COST_COMPONENTS = ("attitude", "rate", "actuator", "actuator_rate", "failure")
N_COST = len(COST_COMPONENTS)
C_ATT, C_RATE, C_ACT, C_DACT, C_FAIL = range(N_COST)


@dataclass(frozen=True)
class CostWeights:
    """Weights of the shared cost.

    attitude: 1/(rad^2 s) on the attitude error; rate: s/rad^2 on the pitch rate; actuator:
    1/s on the squared normalised command; actuator_rate: per period on the squared change of the
    normalised command (0 by default: the servo model already limits what chattering can do);
    failure: the penalty scale (cost units) for a tumble, crash or non-finite state.

    The defaults make a good hold of the default TVC rocket cost about 1 and a failure 50-100.
    """

    attitude: float = 400.0
    rate: float = 4.0
    actuator: float = 0.1
    actuator_rate: float = 0.0
    failure: float = 50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0.0:
                raise ValueError(f"CostWeights.{f.name} = {v!r}; allowed: a finite number >= 0")

    @classmethod
    def from_any(cls, value: CostWeights | dict[str, Any] | None) -> CostWeights:
        """Weights from an instance, a dict of field values (missing ones default) or None."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            names = {f.name for f in fields(cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise ValueError(f"cost weights: unknown field(s) {unknown}; allowed: {sorted(names)}")
            return cls(**{k: float(v) for k, v in value.items()})
        raise TypeError(f"cost weights: expected CostWeights, dict or None, got {type(value).__name__}")

    def as_array(self) -> np.ndarray:
        """(attitude, rate, actuator, actuator_rate, failure) as float64, for the compiled kernels."""
        return np.array([self.attitude, self.rate, self.actuator, self.actuator_rate, self.failure])

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def lqr_weights(self, max_angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time LQR weights (Q on (theta rad, Q rad/s), R on the actuator angle rad)
        equal to the continuous part of this cost (the actuator-rate term has no LQR twin)."""
        if not max_angle_rad > 0.0:
            raise ValueError(f"lqr_weights: max_angle_rad = {max_angle_rad!r} must be > 0")
        return np.diag([self.attitude, self.rate]), np.array([[self.actuator / max_angle_rad**2]])


@njit(cache=True)
def stage_cost(err_rad: float, q_rad_s: float, a: float, a_prev: float, dt_s: float, w: np.ndarray,
               out: np.ndarray) -> float:
    """One period's continuous cost terms into ``out[:4]`` (COST_COMPONENTS order); returns their sum."""
    out[C_ATT] = dt_s * w[C_ATT] * err_rad * err_rad
    out[C_RATE] = dt_s * w[C_RATE] * q_rad_s * q_rad_s
    out[C_ACT] = dt_s * w[C_ACT] * a * a
    da = a - a_prev
    out[C_DACT] = w[C_DACT] * da * da
    return out[C_ATT] + out[C_RATE] + out[C_ACT] + out[C_DACT]


@njit(cache=True)
def failure_cost(remaining_s: float, episode_s: float, w: np.ndarray) -> float:
    """The bounded failure penalty w_fail (1 + remaining/episode), remaining clipped to [0, episode]."""
    frac = min(max(remaining_s / episode_s, 0.0), 1.0) if episode_s > 0.0 else 0.0
    return w[C_FAIL] * (1.0 + frac)


def trajectory_cost(
    theta_rad: np.ndarray,
    q_rad_s: np.ndarray,
    setpoint_rad: np.ndarray,
    action: np.ndarray,
    dt_s: float,
    weights: CostWeights,
    failed_at_s: float | None = None,
    episode_s: float | None = None,
) -> dict[str, float]:
    """The shared cost of one logged trajectory (numpy twin of the env's per-step cost).

    Arrays are the states after each period (length T) and the normalised commands applied over
    each period (length T); the first ``a_prev`` is 0, as at an env reset. Returns the components
    and ``total``.
    """
    e = np.asarray(setpoint_rad, dtype=float) - np.asarray(theta_rad, dtype=float)
    q = np.asarray(q_rad_s, dtype=float)
    a = np.asarray(action, dtype=float)
    a_prev = np.concatenate([[0.0], a[:-1]])
    out = {
        "attitude": float(np.sum(dt_s * weights.attitude * e * e)),
        "rate": float(np.sum(dt_s * weights.rate * q * q)),
        "actuator": float(np.sum(dt_s * weights.actuator * a * a)),
        "actuator_rate": float(np.sum(weights.actuator_rate * (a - a_prev) ** 2)),
        "failure": 0.0,
    }
    if failed_at_s is not None:
        if episode_s is None:
            raise ValueError("trajectory_cost: episode_s is needed with failed_at_s")
        out["failure"] = float(failure_cost(episode_s - failed_at_s, episode_s, weights.as_array()))
    out["total"] = float(sum(out[k] for k in COST_COMPONENTS))
    return out


__all__ = ["COST_COMPONENTS", "CostWeights", "failure_cost", "stage_cost", "trajectory_cost"]
