"""Robust state feedback from LMIs (cvxpy): one gain for a whole polytope of rocket models.

The polytope's vertices are the rocket's discrete linear models (:mod:`rocket_env.linear.rocket_model`)
at the extremes of mass, inertia, CG, thrust and speed, at one or more times of the burn (by
default mid-burn, with the speed axis spanning 0.5x-1.5x: one common Lyapunov function from the
first tenths of a second at walking pace to burnout at 40 m/s does not exist at any useful decay
rate, which the LMIs report as infeasible). One gain
K = Y Q^-1 is sought with a common Lyapunov matrix (so it is certified on the whole convex hull
of the vertices, not only at them):

* decay: [[rho^2 Q, (A_i Q + B_i Y)'], [A_i Q + B_i Y, Q]] >= 0 for every vertex i, i.e. every
  closed loop contracts by at least rho per controller period (a certified decay rate
  -ln(rho)/dt in 1/s);
* guaranteed cost (Kothare, Balakrishnan & Morari 1996): [[Q, (A_i Q + B_i Y)', Q Qc^1/2,
  Y' R^1/2], [., Q, 0, 0], [., 0, gamma I, 0], [., 0, 0, gamma I]] >= 0 and [[1, x0'], [x0, Q]]
  >= 0 for each initial state x0 of interest; minimising gamma bounds the shared cost's quadratic
  part (Q_d, R_d of :func:`tuners.lqr.lqr_weights`) from x0 by gamma on every model of the hull.

The gain is flown with the same observer as the LQR
(:class:`rocket_env.flight_computer.controllers.StateFeedbackController`).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rocket_env.config import Rocket
from rocket_env.envs.cost import CostWeights
from rocket_env.linear.rocket_model import linear_model, nominal_model, operating_point
from rocket_env.physics.model import RocketModel
from tuners.lqr import Schedule, kalman_gain, lqr_weights

# (low, high) of each polytope axis; the defaults are the spread of the robustness preset
DEFAULT_POLYTOPE: dict[str, tuple[float, float]] = {
    "mass_scale": (0.95, 1.05),
    "inertia_scale": (0.9, 1.1),
    "cg_offset_m": (-0.01, 0.01),
    "thrust_scale": (0.95, 1.05),
    "speed_scale": (0.5, 1.5),  # at mid-burn: about 0.5x to 1.5x covers the speeds of most of the burn
}


@dataclass
class RobustResult:
    """The robust gain, what the LMIs certify, and the check at random interior models."""

    K: np.ndarray  # (n,)
    feasible: bool
    status: str
    certified_rho: float  # per controller period, on the hull
    certified_decay_per_s: float
    cost_bound: float  # gamma: bound on the quadratic cost from the design initial states
    n_vertices: int
    times_s: np.ndarray
    polytope: dict[str, tuple[float, float]]
    interior_check: dict[str, float]
    solve_time_s: float
    schedule: Schedule | None = field(default=None, repr=False)

    def controller(self, name: str = "robust LMI gain"):
        if self.schedule is None:
            raise ValueError("the LMIs were infeasible: there is no robust gain to fly")
        return self.schedule.controller(name)

    def as_dict(self) -> dict[str, Any]:
        return {
            "K": self.K.tolist(), "feasible": self.feasible, "status": self.status,
            "certified_rho": self.certified_rho, "certified_decay_per_s": self.certified_decay_per_s,
            "cost_bound": self.cost_bound, "n_vertices": self.n_vertices, "times_s": self.times_s.tolist(),
            "polytope": {k: list(v) for k, v in self.polytope.items()}, "interior_check": self.interior_check,
            "solve_time_s": self.solve_time_s,
        }


def vertex_models(rocket: Rocket | RocketModel, times_s: np.ndarray, polytope: dict[str, tuple[float, float]],
                  servo_delay: bool = True) -> list[tuple[np.ndarray, np.ndarray]]:
    """(Ad, Bd) at every corner of the polytope, at every time (s since launch). ``rocket``: a Rocket or
    its :func:`~rocket_env.linear.rocket_model.nominal_model`."""
    unknown = set(polytope) - set(DEFAULT_POLYTOPE)
    if unknown:
        raise ValueError(f"polytope axes {sorted(unknown)} unknown; allowed: {', '.join(DEFAULT_POLYTOPE)}")
    model = nominal_model(rocket)
    out = []
    keys = list(polytope)
    for t in times_s:
        op = operating_point(model, float(t))
        for corner in itertools.product(*(polytope[k] for k in keys)):
            kw = dict(zip(keys, corner, strict=True))
            lm = linear_model(model, float(t), servo_delay=servo_delay, point=op, **kw)
            ad, bd, _, _ = lm.discrete()
            out.append((ad, bd))
    return out


def _solver() -> str:
    import cvxpy as cp

    return "CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS"


def solve_lmi(vertices: list[tuple[np.ndarray, np.ndarray]], qc: np.ndarray, r: np.ndarray, x0s: list[np.ndarray],
              rho: float, scales: np.ndarray | None = None) -> tuple[str, np.ndarray | None, float]:
    """One SDP: the guaranteed-cost LMIs with decay ``rho`` on every vertex; (status, K, gamma).

    ``scales`` (the typical size of each state) rescales the state to O(1) before the solve:
    the rocket's states span rad to rad/s of a 50 Hz servo, and unscaled the conic solver fails.
    """
    import cvxpy as cp

    if scales is not None:
        t, ti = np.diag(scales), np.diag(1.0 / np.asarray(scales))
        status, k, gamma = solve_lmi([(ti @ a @ t, ti @ b) for a, b in vertices], t @ qc @ t, r,
                                     [ti @ x0 for x0 in x0s], rho)
        return status, (None if k is None else k @ ti), gamma
    n = vertices[0][0].shape[0]
    q = cp.Variable((n, n), symmetric=True)
    y = cp.Variable((1, n))
    gamma_var = cp.Variable()  # the cost bound
    qc_half = np.sqrt(np.maximum(np.diag(qc), 0.0))
    rows = np.flatnonzero(qc_half > 0.0)
    qh = np.diag(qc_half)[rows]  # only the weighted states
    rh = float(np.sqrt(r[0, 0]))
    eps = 1e-9
    cons = [q >> eps * np.eye(n)]
    m = rows.shape[0]
    for ad, bd in vertices:
        acl = ad @ q + bd @ y
        cons.append(cp.bmat([[rho**2 * q, acl.T], [acl, q]]) >> 0)
        cons.append(cp.bmat([
            [q, acl.T, (qh @ q).T, rh * y.T],
            [acl, q, np.zeros((n, m)), np.zeros((n, 1))],
            [qh @ q, np.zeros((m, n)), gamma_var * np.eye(m), np.zeros((m, 1))],
            [rh * y, np.zeros((1, n)), np.zeros((1, m)), gamma_var * np.eye(1)],
        ]) >> 0)
    for x0 in x0s:
        cons.append(cp.bmat([[np.ones((1, 1)), x0[None, :]], [x0[:, None], q]]) >> 0)
    prob = cp.Problem(cp.Minimize(gamma_var), cons)
    try:
        prob.solve(solver=_solver())
    except cp.error.SolverError:
        try:  # the first-order solver is slower but copes where the interior-point one gives up
            prob.solve(solver="SCS")
        except cp.error.SolverError as exc:
            return f"solver error: {exc}", None, math.inf
    if prob.status not in ("optimal", "optimal_inaccurate") or q.value is None:
        return str(prob.status), None, math.inf
    k = -(y.value @ np.linalg.inv(q.value))[0]  # u = -K x with K = -Y Q^-1
    cost_bound = gamma_var.value
    assert cost_bound is not None  # an optimal solve gives every variable a value
    return str(prob.status), k, float(cost_bound)


def design_robust(
    rocket: Rocket | RocketModel,
    times_s: np.ndarray | None = None,
    polytope: dict[str, tuple[float, float]] | None = None,
    weights: CostWeights | None = None,
    decay_per_s: float = 0.2,
    find_max_decay: bool = False,
    initial_tilt_rad: float = math.radians(2.0),
    servo_delay: bool = True,
    n_check: int = 32,
    rng: np.random.Generator | None = None,
) -> RobustResult:
    """The robust gain on the polytope: the least guaranteed cost (from an initial tilt of
    ``initial_tilt_rad``) subject to a certified decay of ``decay_per_s`` (1/s) on every model of
    the hull. ``find_max_decay`` also bisects for the largest decay the LMIs can certify (reported
    in ``interior_check["max_certifiable_decay_per_s"]``). ``n_check`` random interior models
    (uniform in every axis and over the burn) check the closed-loop spectral radius. ``rocket`` is a
    Rocket or its :func:`~rocket_env.linear.rocket_model.nominal_model`, converted once here and passed
    down; ``times_s`` are times since launch (s)."""
    w = weights or CostWeights()
    poly = dict(DEFAULT_POLYTOPE if polytope is None else polytope)
    for key, (lo, hi) in poly.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"polytope[{key!r}] = ({lo}, {hi}); allowed: finite low <= high")
    model = nominal_model(rocket)
    rocket = model.rocket
    m = rocket.motor
    mid_burn = m.ignition_delay_s + 0.5 * m.motor.burn_time_s
    times = np.array([mid_burn]) if times_s is None else np.atleast_1d(np.asarray(times_s, dtype=float))
    dt = rocket.simulation.controller_dt_s
    t0 = time.perf_counter()
    verts = vertex_models(model, times, poly, servo_delay)
    n = verts[0][0].shape[0]
    qc, r = lqr_weights(w, n, dt, rocket.actuator.max_angle_rad)
    x0s = [np.eye(n)[0] * initial_tilt_rad]
    scales = state_scales(verts_names(rocket, servo_delay), rocket.actuator.max_angle_rad)
    if not (math.isfinite(decay_per_s) and decay_per_s >= 0.0):
        raise ValueError(f"decay_per_s = {decay_per_s!r}; allowed: a number >= 0 (1/s)")
    max_decay = math.nan
    if find_max_decay:
        lo, hi = 0.0, 60.0  # 1/s
        for _ in range(6):
            mid = 0.5 * (lo + hi)
            _, k_try, _ = solve_lmi(verts, qc, r, x0s, math.exp(-mid * dt), scales)
            lo, hi = (mid, hi) if k_try is not None else (lo, mid)
        max_decay = lo
    decay = float(decay_per_s)
    rho = math.exp(-decay * dt)
    status, k, gamma = solve_lmi(verts, qc, r, x0s, rho, scales)
    elapsed = time.perf_counter() - t0
    times_abs = np.asarray(times)
    if k is None:
        return RobustResult(K=np.full(n, math.nan), feasible=False, status=status, certified_rho=math.nan,
                            certified_decay_per_s=math.nan, cost_bound=math.inf, n_vertices=len(verts),
                            times_s=times_abs, polytope=poly, interior_check={}, solve_time_s=elapsed)
    check = interior_check(model, k, times, poly, servo_delay, n_check, rng or np.random.default_rng(0))
    check["max_vertex_spectral_radius"] = max(float(np.max(np.abs(np.linalg.eigvals(a - b @ k[None, :]))))
                                              for a, b in verts)
    check["max_certifiable_decay_per_s"] = max_decay
    ads, bds, ls = [], [], []
    names: tuple[str, ...] = ()
    for t in times:  # the nominal observer along the burn
        lm = linear_model(model, float(t), servo_delay=servo_delay)
        ad, bd, c, _ = lm.discrete()
        ads.append(ad)
        bds.append(bd[:, 0])
        ls.append(kalman_gain(ad, c, lm.state_names))
        names = lm.state_names
    n_times = len(times)
    sched = Schedule(
        times_s=times_abs - rocket.motor.ignition_delay_s, K=np.tile(k, (n_times, 1)), k_i=np.zeros(n_times),
        Ad=np.array(ads), Bd=np.array(bds), C=lm.C, L=np.array(ls), max_angle_rad=rocket.actuator.max_angle_rad,
        period_s=dt, ignition_delay_s=rocket.motor.ignition_delay_s, state_names=names,
        meta={"method": "robust guaranteed-cost LMI gain", "certified_rho": rho, "cost_bound": gamma},
    )
    return RobustResult(K=k, feasible=True, status=status, certified_rho=rho, certified_decay_per_s=decay,
                        cost_bound=gamma, n_vertices=len(verts), times_s=times_abs, polytope=poly,
                        interior_check=check, solve_time_s=elapsed, schedule=sched)


def verts_names(rocket: Rocket, servo_delay: bool) -> tuple[str, ...]:
    from rocket_env.linear.rocket_model import PADE_STATE, STATE_NAMES

    return STATE_NAMES + ((PADE_STATE,) if servo_delay else ())


SCALES = {"theta_rad": 0.05, "q_rad_s": 0.5, "w_m_s": 1.0}


def state_scales(names: tuple[str, ...], max_angle_rad: float) -> np.ndarray:
    """Typical size of each state (rad, rad/s, m/s) for the solver's scaling."""
    other = {"actuator_rad": max_angle_rad, "actuator_rate_rad_s": 50.0 * max_angle_rad,
             "servo_delay_state": 0.01 * max_angle_rad}
    return np.array([SCALES.get(nm, other.get(nm, 1.0)) for nm in names])


def interior_check(rocket: Rocket | RocketModel, k: np.ndarray, times_s: np.ndarray,
                   polytope: dict[str, tuple[float, float]], servo_delay: bool, n: int,
                   rng: np.random.Generator) -> dict[str, float]:
    """Spectral radius of the closed loop at ``n`` random models inside the polytope and the burn.
    ``rocket``: a Rocket or its :func:`~rocket_env.linear.rocket_model.nominal_model`."""
    model = nominal_model(rocket)
    radii = []
    for _ in range(n):
        t = float(rng.uniform(times_s.min(), times_s.max()))
        kw = {key: float(rng.uniform(lo, hi)) for key, (lo, hi) in polytope.items()}
        lm = linear_model(model, t, servo_delay=servo_delay, point=None, **kw)  # the nominal point at t
        ad, bd, _, _ = lm.discrete()
        radii.append(float(np.max(np.abs(np.linalg.eigvals(ad - bd @ k[None, :])))))
    worst = max(radii) if radii else math.nan
    return {"n_models": float(n), "max_spectral_radius": worst, "all_stable": float(worst < 1.0),
            "mean_spectral_radius": float(np.mean(radii)) if radii else math.nan}


__all__ = ["DEFAULT_POLYTOPE", "RobustResult", "design_robust", "interior_check", "solve_lmi", "vertex_models"]
