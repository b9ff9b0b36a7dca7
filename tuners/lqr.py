"""Discrete LQR baseline on the rocket's own linear models, scheduled along the burn.

The weights are the shared cost's (:mod:`rocket_env.envs.cost`): per flight-computer period the env
charges dt (w_att e^2 + w_rate Q^2 + w_act (u/u_max)^2), so the discrete LQR takes exactly
Q_d = dt diag(w_att, w_rate, 0, ...) on the state and R_d = dt w_act / u_max^2 on the command;
the LQR optimises the same yardstick every other controller is scored by. Optional integral
action on the attitude error (weight ``integral_weight`` per rad^2 s^2 per second).

What the controller measures: theta (the flight computer's attitude estimate) and Q (gyro), and
the clock; the airspeed w and the servo states come from a steady-state Kalman observer on the
same model (:class:`rocket_env.flight_computer.controllers.StateFeedbackController`), never from the simulator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are

from rocket_env.config import Rocket
from rocket_env.envs.cost import CostWeights
from rocket_env.flight_computer.controllers import StateFeedbackController
from rocket_env.linear.rocket_model import RocketLinearModel, burn_times, linear_model, nominal_model
from rocket_env.physics.model import RocketModel

# Observer noise model (per controller period): what the Kalman gain is designed for.
MEASUREMENT_SD = (2e-3, 5e-3)  # theta rad, Q rad/s: an attitude estimate and a MEMS gyro
PROCESS_SD = {"q_rad_s": 5e-3, "w_m_s": 0.1, "actuator_rad": 1e-4, "actuator_rate_rad_s": 1e-2}


@dataclass
class Schedule:
    """Gains and observer along the burn (times since ignition)."""

    times_s: np.ndarray
    K: np.ndarray  # (m, n)
    k_i: np.ndarray  # (m,)
    Ad: np.ndarray  # (m, n, n)
    Bd: np.ndarray  # (m, n)
    C: np.ndarray  # (2, n)
    L: np.ndarray  # (m, n, 2)
    max_angle_rad: float
    period_s: float
    ignition_delay_s: float
    state_names: tuple[str, ...]
    models: list[RocketLinearModel] = field(repr=False, default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    # the design problem at each schedule point, for the MPC built on the same weights: the state
    # weight Qd and command weight Rd per period on the design state (x, then the integral z of the
    # attitude error when ``integral``), and the Riccati solution P (m, n_a, n_a) (u = -[K k_i] x_a)
    Qd: np.ndarray | None = field(repr=False, default=None)
    Rd: np.ndarray | None = field(repr=False, default=None)
    P: np.ndarray | None = field(repr=False, default=None)
    integral: bool = False
    prefilter_rad_s: float = 0.0  # reference prefilter's natural frequency (rad/s); 0: setpoint used as is

    def controller(self, name: str = "LQR (scheduled)") -> StateFeedbackController:
        return StateFeedbackController(self.times_s, self.K, self.Ad, self.Bd, self.C, self.L, self.max_angle_rad,
                                       self.period_s, k_i=self.k_i, ignition_delay_s=self.ignition_delay_s, name=name,
                                       prefilter_rad_s=self.prefilter_rad_s)

    def as_dict(self) -> dict[str, Any]:
        return {
            "times_s": self.times_s.tolist(), "K": self.K.tolist(), "k_i": self.k_i.tolist(),
            "state_names": list(self.state_names), "max_angle_rad": self.max_angle_rad, "period_s": self.period_s,
            **self.meta,
        }


def lqr_weights(weights: CostWeights, n: int, dt_s: float, max_angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(Q_d, R_d): the shared cost per period on (theta, Q, ...) and the command (module docstring)."""
    q = np.zeros((n, n))
    q[0, 0] = dt_s * weights.attitude
    q[1, 1] = dt_s * weights.rate
    r = np.array([[dt_s * weights.actuator / max_angle_rad**2]])
    return q, r


def dlqr(ad: np.ndarray, bd: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K (u = -K x) from the Riccati equation."""
    p = solve_discrete_are(ad, bd, q, r)
    return np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)


def kalman_gain(ad: np.ndarray, c: np.ndarray, state_names: tuple[str, ...], bd: np.ndarray | None = None,
                recovery_rad2: float = 0.0) -> np.ndarray:
    """Steady-state current-estimator gain L (x_hat = x_pred + L (y - C x_pred)).

    ``recovery_rad2`` > 0 adds a fictitious command noise of that variance (rad^2 per period) on
    the input, W + recovery Bd Bd' (loop transfer recovery, Doyle and Stein): the larger it is, the
    closer the observer-based loop broken at the plant input comes to the full-state LQR loop and
    its margins, at the price of a noisier estimate."""
    n = ad.shape[0]
    w = np.full(n, 1e-6)
    for k, name in enumerate(state_names):
        w[k] = PROCESS_SD.get(name, 1e-6) ** 2
    cov = np.diag(w)
    if recovery_rad2 > 0.0:
        if bd is None:
            raise ValueError("kalman_gain: recovery_rad2 > 0 needs bd, the model's input matrix")
        b = np.asarray(bd, dtype=float).reshape(n, 1)
        cov = cov + recovery_rad2 * (b @ b.T)
    v = np.diag(np.square(MEASUREMENT_SD))
    p = solve_discrete_are(ad.T, c.T, cov, v)  # a-priori covariance
    return p @ c.T @ np.linalg.inv(c @ p @ c.T + v)


def schedule_times(rocket: Rocket | RocketModel, n_points: int = 8) -> np.ndarray:
    """The default schedule: ``n_points`` times since ignition (s) over the burn."""
    r = nominal_model(rocket).rocket
    return burn_times(r, n_points) - r.motor.ignition_delay_s


def schedule_models(rocket: Rocket | RocketModel, times_s: np.ndarray,
                    servo_delay: bool = True) -> list[RocketLinearModel]:
    """The linear models at schedule times ``times_s`` (s since ignition)."""
    model = nominal_model(rocket)
    ign = model.rocket.motor.ignition_delay_s
    return [linear_model(model, float(t) + ign, servo_delay=servo_delay) for t in np.atleast_1d(times_s)]


def _nonnegative(name: str, value: float) -> float:
    v = float(value)
    if not (np.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} = {value!r}; allowed: a finite number >= 0")
    return v


def design_lqr(
    rocket: Rocket | RocketModel,
    times_s: np.ndarray | None = None,
    weights: CostWeights | None = None,
    integral_weight: float = 0.0,
    servo_delay: bool = True,
    n_points: int = 8,
    *,
    actuator_weight: float | None = None,
    actuator_rate_weight: float = 0.0,
    observer_recovery_rad2: float = 0.0,
    prefilter_rad_s: float = 0.0,
    models: Sequence[RocketLinearModel] | None = None,
) -> Schedule:
    """A discrete LQR gain and observer at each schedule time (default: ``n_points`` over the burn).

    ``rocket`` is a Rocket or its :func:`~rocket_env.linear.rocket_model.nominal_model` (converted once
    here and passed to every linear model). ``times_s`` are times since ignition (s).

    Design knobs (the score stays the shared cost; these shape the controller that minimises it):

    * ``actuator_weight`` (1/s): the command weight of the design, in place of the cost's own
      ``weights.actuator`` (None: the cost's). A larger one asks for smaller moves, which the
      hobby servo can follow (its large moves are slow, S0-ACT-3).
    * ``actuator_rate_weight`` (s): a weight on the squared normalised servo rate
      (delta_dot / delta_max)^2 per second, on the model's servo-rate state.
    * ``integral_weight`` (1/(rad^2 s^3)) > 0 adds the integral of the attitude error as a state
      (rejects the constant torque of a motor misalignment).
    * ``observer_recovery_rad2``: loop transfer recovery of the observer (:func:`kalman_gain`).
    * ``prefilter_rad_s``: the reference prefilter the controller flies (0: none).

    ``models``: the linear models at the schedule times, if already made (:func:`schedule_models`):
    they depend on the rocket and the times only, so a search over the weights makes them once.
    """
    w = weights or CostWeights()
    integral_weight = _nonnegative("integral_weight", integral_weight)
    actuator_rate_weight = _nonnegative("actuator_rate_weight", actuator_rate_weight)
    observer_recovery_rad2 = _nonnegative("observer_recovery_rad2", observer_recovery_rad2)
    prefilter_rad_s = _nonnegative("prefilter_rad_s", prefilter_rad_s)
    if actuator_weight is not None:
        w_act = float(actuator_weight)
        if not (np.isfinite(w_act) and w_act > 0.0):
            raise ValueError(f"actuator_weight = {actuator_weight!r}; allowed: a finite number > 0 (1/s)")
        w = CostWeights(**{**w.as_dict(), "actuator": w_act})
    if w.actuator <= 0.0:
        raise ValueError("the design's actuator weight is 0: the LQR needs a command weight > 0 (actuator_weight)")
    model = nominal_model(rocket)
    rocket = model.rocket
    times = schedule_times(model, n_points) if times_s is None else np.atleast_1d(np.asarray(times_s, dtype=float))
    dt = rocket.simulation.controller_dt_s
    umax = rocket.actuator.max_angle_rad
    if models is None:
        models = schedule_models(model, times, servo_delay)
    elif len(models) != times.shape[0]:
        raise ValueError(f"{len(models)} linear models for {times.shape[0]} schedule times; allowed: one per time")
    ks, kis, ads, bds, ls, ps = [], [], [], [], [], []
    qd = rd = None
    for lm in models:
        ad, bd, c, _ = lm.discrete()
        n = ad.shape[0]
        q, r = lqr_weights(w, n, dt, umax)
        if actuator_rate_weight > 0.0:
            i_rate = lm.state_names.index("actuator_rate_rad_s")
            q[i_rate, i_rate] += dt * actuator_rate_weight / umax**2
        if integral_weight > 0.0:  # z_{k+1} = z_k + dt theta_k
            aa = np.block([[ad, np.zeros((n, 1))], [dt * c[:1], np.ones((1, 1))]])
            ba = np.vstack([bd, np.zeros((1, 1))])
            qa = np.zeros((n + 1, n + 1))
            qa[:n, :n] = q
            qa[n, n] = dt * integral_weight
            pa = solve_discrete_are(aa, ba, qa, r)
            ka = np.linalg.solve(r + ba.T @ pa @ ba, ba.T @ pa @ aa)
            k, ki = ka[0, :n], ka[0, n]
            qd, p_j = qa, pa
        else:
            p_j = solve_discrete_are(ad, bd, q, r)
            k, ki = np.linalg.solve(r + bd.T @ p_j @ bd, bd.T @ p_j @ ad)[0], 0.0
            qd = q
        rd = r
        ps.append(p_j)
        ks.append(k)
        kis.append(ki)
        ads.append(ad)
        bds.append(bd[:, 0])
        ls.append(kalman_gain(ad, c, lm.state_names, bd, observer_recovery_rad2))
    return Schedule(
        times_s=times, K=np.array(ks), k_i=np.array(kis), Ad=np.array(ads), Bd=np.array(bds), C=models[0].C,
        L=np.array(ls), max_angle_rad=umax, period_s=dt, ignition_delay_s=rocket.motor.ignition_delay_s,
        state_names=models[0].state_names, models=list(models), Qd=qd, Rd=rd, P=np.array(ps),
        integral=integral_weight > 0.0, prefilter_rad_s=prefilter_rad_s,
        meta={"method": "discrete LQR on the shared cost's weights", "weights": w.as_dict(),
              "integral_weight": integral_weight, "actuator_rate_weight": actuator_rate_weight,
              "observer_recovery_rad2": observer_recovery_rad2, "prefilter_rad_s": prefilter_rad_s,
              "servo_delay": servo_delay,
              "measured": ["theta_rad (attitude estimate)", "q_rad_s (gyro)", "time since ignition"]},
    )


__all__ = ["Schedule", "design_lqr", "dlqr", "kalman_gain", "lqr_weights", "schedule_models", "schedule_times"]
