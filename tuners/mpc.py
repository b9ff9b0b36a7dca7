"""Linear model-predictive control (MPC) baseline on the LQR's scheduled model and weights.

At each schedule point of a :class:`~tuners.lqr.Schedule`, on its design state x (and the integral z
of the attitude error when the schedule has one), in deviation from the reference x_ref as the
state feedback flies it:

    minimise   sum_{k<N} x_k' Qd x_k + Rd u_k^2  +  x_N' P x_N
    subject to x_{k+1} = A x_k + B u_k,  |u_k| <= u_max (the travel),
               |u_k - u_{k-1}| <= rate_limit dt  (u_{-1}: the command sent last period)

with Qd, Rd the LQR's weights and P its Riccati solution: the finite horizon with that terminal
cost is the infinite-horizon LQR, so without active constraints the MPC's first command is exactly
the LQR's (:meth:`MPCDesign.linear_equivalent`). Condensed (the states eliminated: x = S_x x0 + S_u u
the stacked prediction, Q = blkdiag(Qd, ..., Qd, P)) the cost is u' H u + 2 (F x0)' u + const with
H = S_u' Q S_u + Rd I and F = S_u' Q S_x: the QP 1/2 u' H u + (F x0)' u has the same minimiser.

:meth:`MPCDesign.cvxpy_problem` poses the same problem in cvxpy, uncondensed (states as variables,
the dynamics as constraints), parameterised by (x0, u_prev), for design and verification; the
flight computer flies :class:`~rocket_env.flight_computer.controllers.MPCController`, whose compiled
ADMM (:mod:`rocket_env.sim.qp`) solves the condensed QP at every tick.

The default rate limit is the servo's own (S0-ACT-3, :func:`servo_slew_rate_rad_s`): the mean slew
over 10-90 % of a full-travel move (the command from -max to +max) of the simulator's servo model,
large-signal K(u), J(u), latching and resolution included, converted to the command's units (the
mount or fin angle, before the reduction: the servo horn's slew / N_red).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from rocket_env.config import Rocket
from rocket_env.flight_computer.controllers import MPCController, StateFeedbackController
from rocket_env.physics.servo import servo_step_response, step_metrics
from rocket_env.sim.qp import QPSettings
from tuners.lqr import Schedule

SLEW_TEST_S = 1.0  # length of the servo step test the default rate limit is measured on


def servo_slew_rate_rad_s(rocket: Rocket) -> float:
    """The servo's large-signal slew for a full-travel move (module docstring), in the command's
    units: mount or fin angle per second (rad/s, before the reduction)."""
    act = rocket.actuator
    move = 2.0 * act.max_angle_rad * act.reduction  # servo-horn angle of a move from -max to +max
    dt = rocket.simulation.physics_dt_s
    out = servo_step_response(move, act.servo_compensation, act.servo_resolution_rad, act.servo_period_s, dt,
                              int(round(SLEW_TEST_S / dt)))
    final = float(out[-1, 1])  # the latched (quantised) command
    rise, _ = step_metrics(out[:, 0], out[:, 2], final)
    if not (math.isfinite(rise) and rise > 0.0):
        raise ValueError(f"servo_slew_rate_rad_s: the servo step of {math.degrees(move):g} deg did not reach 90 % "
                         f"in {SLEW_TEST_S:g} s; give rate_limit_rad_s")
    return 0.8 * final / rise / act.reduction


class MPCProblem(NamedTuple):
    """One schedule point's MPC posed in cvxpy: set ``x0.value`` (design state) and
    ``u_prev.value`` (rad), ``problem.solve(...)``, read ``u.value`` (the N commands, rad)."""

    problem: Any  # cvxpy.Problem
    x0: Any  # cvxpy.Parameter (n_a,)
    u_prev: Any  # cvxpy.Parameter ()
    u: Any  # cvxpy.Variable (N,)


@dataclass
class MPCDesign:
    """The MPC at each schedule point (module docstring): the design model (A, B), the condensed
    QP (H, F) and the solver settings the flight computer runs it with."""

    schedule: Schedule
    horizon: int
    rate_limit_rad_s: float  # of the command (mount angle before the reduction); inf: none
    A: np.ndarray  # (m, n_a, n_a) design model per controller period
    B: np.ndarray  # (m, n_a)
    H: np.ndarray  # (m, N, N)
    F: np.ndarray  # (m, N, n_a): f = F x0
    settings: QPSettings = field(default_factory=QPSettings)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_design(self) -> int:
        """Design states n_a: the model's, + 1 with the integral."""
        return self.A.shape[1]

    def gains(self) -> tuple[np.ndarray, np.ndarray]:
        """The unconstrained MPC's first command as a gain on the design state, u_0 = -K_a x0, per
        schedule point: (K (m, n), k_i (m,)) (k_i zero without the integral)."""
        n = self.schedule.Ad.shape[1]
        ka = np.array([np.linalg.solve(h, f)[0] for h, f in zip(self.H, self.F, strict=True)])
        k_i = ka[:, n] if self.n_design > n else np.zeros(ka.shape[0])
        return ka[:, :n], k_i

    def linear_equivalent(self, name: str = "MPC, unconstrained") -> StateFeedbackController:
        """The state feedback the MPC equals while no constraint is active (at the schedule points;
        between them the MPC interpolates H and F, this controller its gains): same observer,
        prefilter and integral. For margins."""
        s = self.schedule
        k, k_i = self.gains()
        return StateFeedbackController(s.times_s, k, s.Ad, s.Bd, s.C, s.L, s.max_angle_rad, s.period_s, k_i=k_i,
                                       ignition_delay_s=s.ignition_delay_s, name=name,
                                       prefilter_rad_s=s.prefilter_rad_s)

    def controller(self, name: str = "MPC") -> MPCController:
        """The flight computer's MPC (compiled QP solver; :mod:`rocket_env.sim.laws` ``LAW_MPC``)."""
        return MPCController(self.linear_equivalent(), self.H, self.F, self.rate_limit_rad_s, self.settings,
                             name=name)

    def cvxpy_problem(self, point: int) -> MPCProblem:
        """Schedule point ``point``'s MPC in cvxpy, uncondensed, with Parameters (x0, u_prev)."""
        import cvxpy as cp

        s = self.schedule
        if not 0 <= point < self.A.shape[0]:
            raise ValueError(f"cvxpy_problem: point = {point!r}; allowed: 0 ... {self.A.shape[0] - 1}")
        assert s.Qd is not None and s.Rd is not None and s.P is not None  # design_mpc checked them
        a, b = self.A[point], self.B[point]
        qd, rd = _psd(s.Qd), float(s.Rd[0, 0])
        p = _psd(s.P[point])
        n_h, na = self.horizon, self.n_design
        x0 = cp.Parameter(na, name="x0")
        u_prev = cp.Parameter(name="u_prev")
        x = cp.Variable((n_h + 1, na), name="x")
        u = cp.Variable(n_h, name="u")
        cons = [x[0] == x0]
        cost = 0
        for k in range(n_h):
            cons.append(x[k + 1] == a @ x[k] + b * u[k])
            cost += cp.quad_form(x[k], qd) + rd * cp.square(u[k])
        cost += cp.quad_form(x[n_h], p)
        umax = s.max_angle_rad
        cons.append(cp.abs(u) <= umax)
        if math.isfinite(self.rate_limit_rad_s):
            du = self.rate_limit_rad_s * s.period_s
            cons.append(cp.abs(u[0] - u_prev) <= du)
            if n_h > 1:
                cons.append(cp.abs(cp.diff(u)) <= du)
        return MPCProblem(cp.Problem(cp.Minimize(cost), cons), x0, u_prev, u)


def _psd(m: np.ndarray) -> Any:
    import cvxpy as cp

    return cp.psd_wrap(0.5 * (m + m.T))


def design_model(schedule: Schedule) -> tuple[np.ndarray, np.ndarray]:
    """The design model per schedule point: (A (m, n_a, n_a), B (m, n_a)), the LQR's own (with
    the integral z_{k+1} = z_k + dt theta_k appended when the schedule has one)."""
    ad, bd, c, dt = schedule.Ad, schedule.Bd, schedule.C, schedule.period_s
    m, n = bd.shape
    if not schedule.integral:
        return ad.copy(), bd.copy()
    a = np.zeros((m, n + 1, n + 1))
    a[:, :n, :n] = ad
    a[:, n, :n] = dt * c[0]
    a[:, n, n] = 1.0
    b = np.zeros((m, n + 1))
    b[:, :n] = bd
    return a, b


def condensed_qp(a: np.ndarray, b: np.ndarray, qd: np.ndarray, rd: float, p: np.ndarray,
                 horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(H (N, N), F (N, n_a)) of one point's condensed MPC (module docstring)."""
    na = a.shape[0]
    sx = np.zeros((horizon + 1, na, na))
    su = np.zeros((horizon + 1, na, horizon))
    sx[0] = np.eye(na)
    for k in range(horizon):
        sx[k + 1] = a @ sx[k]
        su[k + 1] = a @ su[k]
        su[k + 1, :, k] += b
    h = rd * np.eye(horizon)
    f = np.zeros((horizon, na))
    for k in range(horizon + 1):
        q = p if k == horizon else qd
        h += su[k].T @ q @ su[k]
        f += su[k].T @ q @ sx[k]
    return 0.5 * (h + h.T), f


def design_mpc(
    schedule: Schedule,
    horizon: int = 20,
    rate_limit_rad_s: float | None = None,
    *,
    rocket: Rocket | None = None,
    settings: QPSettings | None = None,
) -> MPCDesign:
    """The MPC on ``schedule``'s models and weights (module docstring), ``horizon`` commands long.

    ``rate_limit_rad_s`` bounds the command's rate (mount angle before the reduction, rad/s; inf:
    none); None takes the servo's full-travel slew (:func:`servo_slew_rate_rad_s`) of ``rocket``.
    ``settings`` are the compiled ADMM's (:class:`~rocket_env.sim.qp.QPSettings`).
    """
    if not (isinstance(horizon, int | np.integer) and horizon >= 1):
        raise ValueError(f"design_mpc: horizon = {horizon!r}; allowed: an integer >= 1")
    if schedule.Qd is None or schedule.Rd is None or schedule.P is None:
        raise ValueError("design_mpc: schedule has no Qd, Rd, P; allowed: a schedule from tuners.lqr.design_lqr")
    if rate_limit_rad_s is None:
        if rocket is None:
            raise ValueError("design_mpc: rate_limit_rad_s = None needs rocket= (the servo's full-travel slew, "
                             "S0-ACT-3); allowed: a rate > 0 (rad/s), inf, or a rocket")
        rate_limit_rad_s = servo_slew_rate_rad_s(rocket)
        source = "servo full-travel slew (S0-ACT-3)"
    else:
        source = "given"
    if not (rate_limit_rad_s > 0.0):
        raise ValueError(f"design_mpc: rate_limit_rad_s = {rate_limit_rad_s!r}; allowed: > 0 (rad/s), or inf")
    a, b = design_model(schedule)
    na = a.shape[1]
    if schedule.Qd.shape != (na, na) or schedule.P.shape != (a.shape[0], na, na):
        raise ValueError(f"design_mpc: schedule's Qd {schedule.Qd.shape} / P {schedule.P.shape} do not fit its "
                         f"design state of {na}; allowed: a schedule from tuners.lqr.design_lqr")
    rd = float(schedule.Rd[0, 0])
    hs, fs = zip(*(condensed_qp(a[j], b[j], schedule.Qd, rd, schedule.P[j], horizon) for j in range(a.shape[0])),
                 strict=True)
    return MPCDesign(
        schedule=schedule, horizon=int(horizon), rate_limit_rad_s=float(rate_limit_rad_s), A=a, B=b,
        H=np.array(hs), F=np.array(fs), settings=settings or QPSettings(),
        meta={"method": "linear MPC on the LQR's model and weights, terminal cost its Riccati solution",
              "horizon": int(horizon), "rate_limit_rad_s": float(rate_limit_rad_s), "rate_limit_source": source,
              "travel_rad": schedule.max_angle_rad, "settings": (settings or QPSettings())._asdict()},
    )


__all__ = ["MPCDesign", "MPCProblem", "condensed_qp", "design_model", "design_mpc", "servo_slew_rate_rad_s"]
