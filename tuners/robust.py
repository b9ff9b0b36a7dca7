"""Robust observer-based state feedback along the burn, certified per segment by LMIs (Clarabel; cvxpy).

The powered flight from the motor's thrust peak to just before burnout is split into segments
(:func:`segment_bounds`). Each segment flies one gain K and one observer (piecewise constant:
:class:`~rocket_env.flight_computer.controllers.StateFeedbackController` with two equal schedule points per
segment) and has one certificate. Its polytope is spanned by the segment's two end times (their operating
points) and the axes of :data:`DEFAULT_POLYTOPE`: mass, inertia, CG, thrust, and the servo's speed as the
compensated move its small-signal K, J are taken at (``servo_move_rad`` of
:func:`~rocket_env.linear.rocket_model.linear_model`, S0-ACT-3/5); the vertices are the ZOH models at every
corner (2 x 2^5 = 64 by default).

Design of a segment:

1. Candidate gains on the segment's nominal model (mid-segment, every axis at its centre): the
   guaranteed-cost LMI state feedback (decay + cost LMIs, Kothare, Balakrishnan & Morari 1996,
   :func:`solve_lmi`) on 8 synthesis vertices (weakest and strongest control x servo speeds x end times),
   and discrete LQRs of the shared cost (actuator weight x1, x10). Candidate observers: the current-estimator
   Kalman gain of :func:`tuners.lqr.kalman_gain` with scaled process noise.
2. The loop flown is the candidate pair, among those whose observer-based loop (:func:`closed_loop`: the plant
   under the estimator exactly as ``StateFeedbackController.act`` runs it) contracts at every vertex, with the
   least worst-case cost (shared cost's quadratic part) from a tilt and from an unseen gust of lateral
   airspeed, over the 16 reduced corner models (mass and CG centred).
3. Analysis LMI on that loop (:func:`certify`): one Lyapunov matrix P for all 64 vertices with
   rho^2 P - A_cl' P A_cl >= Q_cl (Q_cl the shared cost's stage weight), aimed at 0.3 x the worst vertex's own
   decay by cutting planes from the reduced models; failing that, the decay LMIs on every vertex at the
   required decay; failing that, the next candidate. The loop is affine in the plant matrices for a fixed
   controller and A' P A is convex in A, so the vertex inequalities hold on the convex hull of the vertex
   models, for any time variation inside it. What is reported is what P proves (eigenvalues), not what the
   solver claimed.
4. :func:`interior_check` samples models uniformly inside every segment's box (time included): the ZOH model is
   not affine in the parameters, so interior models need not lie in the hull; the sampling is the check.

Why the certified decay is small (0.02-0.16 1/s on the default rocket, far below 1/s): the flight computer
measures theta and Q only, and the body-z airspeed w reaches them through the aerodynamic moment alone, which
scales with dynamic pressure. w's mode is slow (its open-loop decay is 0.005 1/s at 0.25 s, 0.2 1/s at 2.5 s);
a gain that speeds it up must act on an estimate of w, which the polytope's model errors swamp (such loops go
unstable on the polytope, and fly badly in wind, which is airspeed the model calls w). Measuring w as well
would let LQR-and-Kalman loops on such polytopes reach 1.6-2.4 1/s at their worst vertex (checked at 0.25,
1.35 and 3.1 s). So the certificate's decay is the lateral-airspeed mode's, and the cost bounds say what the
attitude does meanwhile. Before the thrust peak (walking pace) that mode is all but neutral (the worst vertex
decays at 0.003-0.035 1/s between 0.2 and 0.42 s) and no common Lyapunov function was found: that part of
the burn is flown (the first segment's controller is held there) but not certified.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg import expm, solve_discrete_are, solve_discrete_lyapunov

from rocket_env.config import Rocket
from rocket_env.envs.cost import CostWeights
from rocket_env.linear.rocket_model import (
    PADE_STATE,
    STATE_NAMES,
    OperatingPoint,
    linear_model,
    nominal_model,
    operating_point,
)
from rocket_env.physics.constants import SERVO_FIT_MIN_RAD
from rocket_env.physics.model import RocketModel
from rocket_env.progress import Progress
from tuners.lqr import MEASUREMENT_SD, PROCESS_SD, Schedule, dlqr, lqr_weights

# (low, high) of each polytope axis (keywords of linear_model): the spread of the robustness preset, and the
# servo from its small-signal speed to the speed of a 20 deg compensated move (a 1.6 deg mount move at the
# Monte-Carlo's largest compensation scale 1.2 on the TVC rocket)
DEFAULT_POLYTOPE: dict[str, tuple[float, float]] = {
    "mass_scale": (0.95, 1.05),
    "inertia_scale": (0.9, 1.1),
    "cg_offset_m": (-0.01, 0.01),
    "thrust_scale": (0.95, 1.05),
    "servo_move_rad": (SERVO_FIT_MIN_RAD, math.radians(20.0)),
}
AXES = ("mass_scale", "inertia_scale", "cg_offset_m", "thrust_scale", "speed_scale", "servo_move_rad")

SCHEDULE_EPS_S = 1e-6  # a segment's second schedule point sits this much before the next segment starts


@dataclass
class SegmentCertificate:
    """One segment's controller and what its LMI certifies (times since launch, s)."""

    t0_s: float
    t1_s: float
    K: np.ndarray  # (n,) u = -K x_hat
    L: np.ndarray  # (n, 2) current-estimator gain
    Ad: np.ndarray  # (n, n) the observer's model (the segment's nominal model)
    Bd: np.ndarray  # (n,)
    gain_design: str
    observer_design: str
    n_vertices: int
    feasible: bool
    status: str
    decay_per_s: float  # certified on the hull (nan when not certified)
    cost_bounds: tuple[float, ...]  # certified bounds on the shared cost's quadratic part from each z0 (inf: none)
    spectral_decay_per_s: float  # the worst vertex's own decay (an upper limit of any common certificate)
    T: np.ndarray = field(repr=False)  # coordinates of the certificate: z_cert = T z, z = (x, x - x_hat)
    P: np.ndarray = field(repr=False)  # Lyapunov matrix in those coordinates
    solves: int = 0
    solve_time_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "t0_s": self.t0_s, "t1_s": self.t1_s, "K": self.K.tolist(), "gain_design": self.gain_design,
            "observer_design": self.observer_design, "n_vertices": self.n_vertices, "feasible": self.feasible,
            "status": self.status, "certified_decay_per_s": self.decay_per_s, "cost_bounds": list(self.cost_bounds),
            "worst_vertex_decay_per_s": self.spectral_decay_per_s, "sdp_solves": self.solves,
            "solve_time_s": self.solve_time_s,
        }


@dataclass
class RobustResult:
    """The piecewise-constant robust controller along the burn, per-segment certificates and the
    check at random interior models."""

    feasible: bool
    status: str
    segments: list[SegmentCertificate]
    polytope: dict[str, tuple[float, float]]
    required_decay_per_s: float
    initial_tilt_rad: float
    gust_m_s: float
    interior_check: dict[str, Any]
    solve_time_s: float
    state_names: tuple[str, ...]
    schedule: Schedule | None = field(default=None, repr=False)

    @property
    def K(self) -> np.ndarray:
        """(segments, n) gains."""
        return np.array([s.K for s in self.segments])

    @property
    def certified_decay_per_s(self) -> float:
        """The least certified decay over the segments (1/s); nan when some segment is not certified."""
        return min((s.decay_per_s for s in self.segments), default=math.nan) if self.feasible else math.nan

    def controller(self, name: str = "robust LMI gain", uncertified_ok: bool = False):
        """The piecewise-constant schedule as flown (:class:`StateFeedbackController`); refused when some
        segment is not certified, unless ``uncertified_ok`` (to study what the certificate misses)."""
        if self.schedule is None or not (self.feasible or uncertified_ok):
            raise ValueError(f"no certified robust controller to fly ({self.status})")
        return self.schedule.controller(name)

    def certificate_text(self) -> str:
        """One paragraph for the README: exactly what is certified, and what is not."""
        if not self.segments:
            return f"Nothing is certified: {self.status}."
        cert = [sg for sg in self.segments if sg.feasible]
        lo, hi = self.segments[0].t0_s, self.segments[-1].t1_s
        axes = ", ".join(f"{k} {a:.4g} to {b:.4g}" for k, (a, b) in self.polytope.items())
        head = (f"Certified on {len(cert)} of {len(self.segments)} segments of the burn from {lo:.2f} s to "
                f"{hi:.2f} s after launch" + ("" if self.feasible else f" ({self.status})"))
        if not cert:
            return head + "."
        decays = [sg.decay_per_s for sg in cert]
        tilt = [sg.cost_bounds[0] for sg in cert]
        gust = [sg.cost_bounds[1] for sg in cert]
        check = self.interior_check.get("summary", "not run")
        return (
            f"{head}: the loop actually flown, in its linear model: the plant (ZOH linear model with the servo's "
            f"second-order dynamics and its latch delay as a Pade state) under the current estimator on the "
            f"segment's nominal model (predict with the last command, correct with theta and Q) and u = -K x_hat, "
            f"gains constant per segment. For each segment one quadratic Lyapunov function holds on the convex "
            f"hull of the ZOH models at the segment's two end times and every corner of {axes} "
            f"({self.segments[0].n_vertices} vertices), for any time variation of the plant inside that hull "
            f"(not only frozen time); the Lyapunov function changes at the switch between segments, which is not "
            f"covered. It proves a decay of the whole closed-loop state of {min(decays):.3g} to {max(decays):.3g} "
            f"1/s (limited by the lateral-airspeed mode, which theta and Q barely observe) and bounds the shared "
            f"cost's quadratic part (attitude, rate, command) after a {math.degrees(self.initial_tilt_rad):g} deg "
            f"tilt by {min(tilt):.3g} to {max(tilt):.3g} and after an unseen {self.gust_m_s:g} m/s gust of "
            f"lateral airspeed by {min(gust):.3g} to {max(gust):.3g}, were the segment's hull to last. Not "
            f"covered: saturation, servo moves beyond the speed axis (large steps), quantisation, the flight "
            f"before {lo:.2f} s and after {hi:.2f} s, and models outside the hulls; sampled interior models: "
            f"{check}."
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "feasible": self.feasible, "status": self.status, "required_decay_per_s": self.required_decay_per_s,
            "certified_decay_per_s": self.certified_decay_per_s, "initial_tilt_rad": self.initial_tilt_rad,
            "polytope": {k: list(v) for k, v in self.polytope.items()},
            "segments": [s.as_dict() for s in self.segments], "state_names": list(self.state_names),
            "interior_check": self.interior_check, "solve_time_s": self.solve_time_s,
            "certificate": self.certificate_text(),
        }


# --- models --------------------------------------------------------------------------------------------------


def state_names(servo_delay: bool) -> tuple[str, ...]:
    """The linear model's state names (module docstring of :mod:`rocket_env.linear.rocket_model`)."""
    return STATE_NAMES + ((PADE_STATE,) if servo_delay else ())


def zoh_batch(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of stacked continuous models (N, n, n), (N, n, m): the exponential of [[A, B], [0, 0]] dt, as
    :meth:`~rocket_env.linear.rocket_model.RocketLinearModel.discrete` takes it, for many models at once."""
    n, m = a.shape[1], b.shape[2]
    big = np.zeros((a.shape[0], n + m, n + m))
    big[:, :n, :n] = a * dt_s
    big[:, :n, n:] = b * dt_s
    e = expm(big)
    return e[:, :n, :n], e[:, :n, n:]


def vertex_models(rocket: Rocket | RocketModel, times_s: np.ndarray, polytope: dict[str, tuple[float, float]],
                  servo_delay: bool = True, points: dict[float, OperatingPoint] | None = None
                  ) -> tuple[np.ndarray, np.ndarray, list[dict[str, float]]]:
    """Discrete (Ad, Bd) at every corner of the polytope at every time (s since launch), time-major:
    Ad (N, n, n), Bd (N, n, 1) and each vertex's time and axis values (an axis with low == high counts
    once). ``points``: operating points already flown, by time."""
    check_polytope(polytope)
    model = nominal_model(rocket)
    keys = list(polytope)
    a, b, where = [], [], []
    for t in times_s:
        op = (points or {}).get(float(t)) or operating_point(model, float(t))
        for corner in itertools.product(*(sorted(set(polytope[k])) for k in keys)):  # lo == hi: one value
            kw = dict(zip(keys, corner, strict=True))
            lm = linear_model(model, float(t), servo_delay=servo_delay, point=op, **kw)
            a.append(lm.A)
            b.append(lm.B)
            where.append({"t_s": float(t), **kw})
    ad, bd = zoh_batch(np.array(a), np.array(b), model.rocket.simulation.controller_dt_s)
    return ad, bd, where


def check_polytope(polytope: dict[str, tuple[float, float]]) -> None:
    unknown = set(polytope) - set(AXES)
    if unknown:
        raise ValueError(f"polytope axes {sorted(unknown)} unknown; allowed: {', '.join(AXES)}")
    for key, (lo, hi) in polytope.items():
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"polytope[{key!r}] = ({lo}, {hi}); allowed: finite low <= high")


def axis_centre(polytope: dict[str, tuple[float, float]]) -> dict[str, Any]:
    return {k: 0.5 * (lo + hi) for k, (lo, hi) in polytope.items()}


def segment_bounds(rocket: Rocket | RocketModel, n_segments: int = 6, start_s: float | None = None,
                   margin_s: float = 0.05) -> np.ndarray:
    """Segment end times (s since launch) over the powered flight, from ``start_s`` after ignition (default:
    the motor's thrust peak) to ``margin_s`` before burnout, spaced evenly in the logarithm of the time since
    ignition (the early burn, where speed and thrust change fastest, gets the shorter segments), on
    controller ticks (where operating points exist)."""
    if n_segments < 1:
        raise ValueError(f"n_segments = {n_segments!r}; allowed: an integer >= 1")
    r = rocket.rocket if isinstance(rocket, RocketModel) else rocket
    m = r.motor
    t0 = float(m.motor.time_s[int(np.argmax(m.motor.thrust_n))]) if start_s is None else start_s
    t1 = m.motor.burn_time_s - margin_s
    if not (0.0 < t0 < t1):
        raise ValueError(f"start_s = {t0:g} s; allowed: between 0 and {t1:g} s (burnout less the margin)")
    dt = r.simulation.controller_dt_s
    s = np.round(np.geomspace(t0, t1, n_segments + 1) / dt) * dt
    return np.unique(s) + m.ignition_delay_s


# --- the loop flown ------------------------------------------------------------------------------------------


def closed_loop(ad: np.ndarray, bd: np.ndarray, k: np.ndarray, l_gain: np.ndarray, ad0: np.ndarray,
                bd0: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The observer-based loop flown, per period, on plant models ``ad`` (N, n, n), ``bd`` (N, n, 1), in
    z = (x, e = x - x_hat) after the estimator's update:
    StateFeedbackController predicts x_pred = Ad0 x_hat + Bd0 u with the command sent, corrects
    x_hat = x_pred + L (y - C x_pred) with y = C x, and sends u = -K x_hat. Returns (N, 2n, 2n):

        x+ = (A - B K) x + B K e
        e+ = (I - L C) [(A - Ad0 - (B - Bd0) K) x + (Ad0 - Bd0 K + B K) e]

    affine in (A, B), so a common certificate on vertex models holds on their convex hull."""
    n = ad.shape[1]
    kk = k.reshape(1, n)
    bk = bd.reshape(-1, n, 1) @ kk
    il = np.eye(n) - l_gain @ c
    a0k = ad0 - bd0.reshape(n, 1) @ kk
    out = np.empty((ad.shape[0], 2 * n, 2 * n))
    out[:, :n, :n] = ad - bk
    out[:, :n, n:] = bk
    out[:, n:, :n] = il @ (ad - ad0 - (bk - bd0.reshape(n, 1) @ kk))
    out[:, n:, n:] = il @ (a0k + bk)
    return out


def stage_weight(qd: np.ndarray, rd: np.ndarray, k: np.ndarray) -> np.ndarray:
    """The shared cost per period x' Qd x + u' Rd u with u = -K x_hat = -K (x - e), on z = (x, e)."""
    n = qd.shape[0]
    ke = np.concatenate([k, -k]).reshape(1, 2 * n)
    q = rd[0, 0] * ke.T @ ke
    q[:n, :n] += qd
    return q


def decay_of(rho: np.ndarray | float, dt_s: float) -> np.ndarray | float:
    """-ln(rho)/dt (1/s) of a per-period contraction."""
    return -np.log(rho) / dt_s


def observer_gain(ad: np.ndarray, c: np.ndarray, names: tuple[str, ...], process_scale: np.ndarray) -> np.ndarray:
    """Current-estimator Kalman gain as :func:`tuners.lqr.kalman_gain`, with each state's process noise
    variance multiplied by ``process_scale`` (n,): larger is a faster observer that trusts theta and Q more."""
    w = np.array([PROCESS_SD.get(nm, 1e-6) ** 2 for nm in names]) * process_scale
    v = np.diag(np.square(MEASUREMENT_SD))
    p = solve_discrete_are(ad.T, c.T, np.diag(w), v)
    return p @ c.T @ np.linalg.inv(c @ p @ c.T + v)


# --- LMIs ----------------------------------------------------------------------------------------------------


def _solver() -> str:
    import cvxpy as cp

    return "CLARABEL" if "CLARABEL" in cp.installed_solvers() else "SCS"


def solve_lmi(vertices: list[tuple[np.ndarray, np.ndarray]], qc: np.ndarray, r: np.ndarray, x0s: list[np.ndarray],
              rho: float, scales: np.ndarray | None = None) -> tuple[str, np.ndarray | None, float]:
    """Full-state synthesis: the guaranteed-cost LMIs with decay ``rho`` on every vertex; (status, K, gamma).

    * decay: [[rho^2 Q, (A_i Q + B_i Y)'], [A_i Q + B_i Y, Q]] >= 0 for every vertex i;
    * guaranteed cost (Kothare, Balakrishnan & Morari 1996): [[Q, (A_i Q + B_i Y)', Q Qc^1/2,
      Y' R^1/2], [., Q, 0, 0], [., 0, gamma I, 0], [., 0, 0, gamma I]] >= 0 and [[1, x0'], [x0, Q]]
      >= 0 for each initial state x0; minimising gamma bounds the quadratic cost from x0 by gamma.

    K = -Y Q^-1 (u = -K x). ``scales`` (the typical size of each state) rescales the state to O(1)
    before the solve: the rocket's states span rad to rad/s of a 50 Hz servo, and unscaled the conic
    solver fails.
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
    cons = [q >> 1e-9 * np.eye(n)]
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
    except cp.error.SolverError as exc:
        return f"solver error: {exc}", None, math.inf
    if prob.status not in ("optimal", "optimal_inaccurate") or q.value is None:
        return str(prob.status), None, math.inf
    k = -(y.value @ np.linalg.inv(q.value))[0]  # u = -K x with K = -Y Q^-1
    cost_bound = gamma_var.value
    assert cost_bound is not None  # an optimal solve gives every variable a value
    return str(prob.status), k, float(cost_bound)


class _Svec:
    """Clarabel's PSD-triangle vectorisation of symmetric (N, N) matrices: the upper triangle column by
    column, off-diagonal entries times sqrt(2); and the basis E_k with P = sum_k x_k E_k."""

    def __init__(self, n: int):
        iu = np.triu_indices(n)
        order = np.lexsort((iu[0], iu[1]))
        self.i, self.j = iu[0][order], iu[1][order]
        self.w = np.where(self.i == self.j, 1.0, math.sqrt(2.0))
        self.m = self.i.shape[0]
        self.basis = np.zeros((self.m, n, n))
        self.basis[np.arange(self.m), self.i, self.j] = 1.0
        self.basis[np.arange(self.m), self.j, self.i] = 1.0
        self.n = n

    def vec(self, mat: np.ndarray) -> np.ndarray:
        return mat[..., self.i, self.j] * self.w

    def mat(self, x: np.ndarray) -> np.ndarray:
        return np.einsum("k,kij->ij", x, self.basis)

    def inner(self, mat: np.ndarray) -> np.ndarray:
        """c with c' x = <mat, P> (the trace inner product)."""
        return mat[self.i, self.j] * np.where(self.i == self.j, 1.0, 2.0)


def _lmi_solve(acl: np.ndarray, rho: float, q_cl: np.ndarray, obj: np.ndarray, floor: float,
               sv: _Svec, tol: float = 1e-5) -> tuple[str, np.ndarray, float]:
    """min <obj, P> s.t. rho^2 P - A_i' P A_i >= Q_cl (every i) and P >= floor I; (status, P, solver time s).
    Clarabel directly: the problem is rebuilt for each active set, cheaper without a modelling layer."""
    import clarabel  # type: ignore[import-untyped]
    import scipy.sparse as sp

    e = sv.basis
    rows = [-sv.vec(e).T]
    rhs = [-floor * sv.vec(np.eye(sv.n))]
    for a in acl:
        mk = rho**2 * e - np.einsum("ji,kjl,lm->kim", a, e, a, optimize=True)
        rows.append(-sv.vec(mk).T)
        rhs.append(-sv.vec(q_cl))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # the certificate is checked exactly afterwards: moderate tolerances (the defaults stall on the tiny
    # cost weights for the 200 iterations)
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    settings.max_threads = 1  # small dense blocks: threads only contend (a loaded 2-core machine runs 10x slower)
    cones = [clarabel.PSDTriangleConeT(sv.n)] * (1 + acl.shape[0])
    solver = clarabel.DefaultSolver(sp.csc_matrix((sv.m, sv.m)), sv.inner(obj), sp.csc_matrix(np.vstack(rows)),
                                    np.concatenate(rhs), cones, settings)
    sol = solver.solve()
    return str(sol.status), sv.mat(np.asarray(sol.x)), float(sol.solve_time)


def vertex_rates(acl: np.ndarray, p: np.ndarray, q_cl: np.ndarray | None = None) -> np.ndarray:
    """Per vertex, the least lambda with A' P A + Q_cl <= lambda P (the generalised eigenvalue): its square
    root is the contraction rho that P certifies at that vertex (with Q_cl = 0), lambda <= 1 the cost decrease."""
    li = np.linalg.inv(np.linalg.cholesky(p))
    m = np.swapaxes(acl, 1, 2) @ p @ acl
    if q_cl is not None:
        m = m + q_cl
    return np.max(np.linalg.eigvalsh(li @ m @ li.T), axis=-1)


@dataclass
class Certificate:
    """What one Lyapunov matrix P proves on every vertex loop (computed from P, not the solver's claim)."""

    feasible: bool  # P proves a contraction rho < 1 on every vertex
    status: str
    rho: float  # per period: z' A' P A z <= rho^2 z' P z on every vertex (so on the hull)
    cost: float  # bound on the sum of stage costs, summed over the initial states
    p: np.ndarray
    solves: int
    active: tuple[int, ...] = ()  # the vertices the last solve held (the others were checked, not imposed)
    cost_factor: float = math.inf  # the cost from z0 is at most cost_factor z0' P z0


SOLVER_TOL = 1e-5  # the cutting-plane solves
MAX_ROUNDS = 1
MARGIN_DECAY_PER_S = 0.002  # the definitive solve asks this much more decay than required (1/s)
MAX_TRIES = 2  # candidates certified per segment, best first, until one certifies
STRICT = 1e-3  # the cost LMI asks a decrease of STRICT x the mean cost weight in every direction: well-posed


def certify(acl: np.ndarray, q_cl: np.ndarray, z0: np.ndarray, rho: float, seed: np.ndarray | None = None,
            first: int = 6, add: int = 8, max_rounds: int = MAX_ROUNDS, tol: float = SOLVER_TOL,
            cost: bool = True) -> Certificate:
    """A common Lyapunov matrix P for the vertex loops ``acl`` (N, m, m), and what it proves.

    The LMIs rho^2 P - A' P A >= Q_cl with the least sum of the cost bounds z0' P z0 (``z0``: one initial
    state or a (k, m) stack), or with ``cost=False`` rho^2 P - A' P A >= 0, P >= I and the least trace, are
    imposed on the ``seed`` loops (default: the ``first`` vertices of largest spectral radius); every vertex
    is then checked exactly (:func:`vertex_rates`) and the ``add`` worst violators imposed too, for up to
    ``max_rounds`` more solves. What is certified is what the best P proves on every vertex: the contraction
    rho_P, and the cost bound that follows from rho_P and lam = max over vertices of A' P A + Q_cl against P,
    whatever the LMIs were asked (the solve is the search, the eigenvalues are the proof). Pass well-scaled
    coordinates. A vertex whose own spectral radius is >= rho answers at once: no common certificate reaches
    rho.
    """
    m = acl.shape[1]
    fail = np.eye(m)
    radius = np.max(np.abs(np.linalg.eigvals(acl)), axis=-1)
    if radius.max() >= rho:
        return Certificate(False, f"a vertex contracts by {radius.max():.6f} > {rho:.6f} per period", math.nan,
                           math.inf, fail, 0)
    sv = _Svec(m)
    base = np.zeros((0, m, m)) if seed is None else seed
    active: list[int] = [] if seed is not None else [int(i) for i in np.argsort(-radius)[:first]]
    scale = float(np.trace(q_cl)) / m
    z0s = np.atleast_2d(z0)
    if cost:  # least cost bounds, and a little trace to make P unique
        obj, q_solve, floor = z0s.T @ z0s + STRICT * scale * np.eye(m), q_cl + STRICT * scale * np.eye(m), 0.0
    else:  # decay only: P >= I, least trace (homogeneous, better conditioned near marginal loops)
        obj, q_solve, floor = np.eye(m), np.zeros((m, m)), 1.0
    rho_solve = rho * (1.0 - 1e-6)  # a margin for the solver's tolerance
    best: Certificate | None = None
    for solves in range(1, max_rounds + 2):
        status, p, _ = _lmi_solve(np.concatenate([base, acl[active]]), rho_solve, q_solve, obj, floor, sv, tol)
        if status not in ("Solved", "AlmostSolved"):
            break
        try:
            lam = vertex_rates(acl, p, q_cl)
            rho_p = float(np.sqrt(vertex_rates(acl, p).max()))
        except np.linalg.LinAlgError:
            status = "P not positive definite"
            break
        ok = rho_p < 1.0
        # V = z' P z: V+ + cost <= lam V on every vertex and V+ <= rho^2 V, so the cost from z0 is at most
        # V0 (lam + max(lam - 1, 0) rho^2 / (1 - rho^2)) (just V0 lam when lam <= 1)
        lam_max = float(lam.max())
        factor = lam_max + max(lam_max - 1.0, 0.0) * rho_p**2 / (1.0 - rho_p**2) if ok else math.inf
        cand = Certificate(ok, status if ok else f"{status}; P proves {rho_p:.8f} per period", rho_p,
                           float(np.einsum("ki,ij,kj->", z0s, p, z0s)) * factor, p, solves, tuple(active),
                           factor)
        if best is None or (cand.feasible, -cand.rho) > (best.feasible, -best.rho):
            best = cand
        bad = np.setdiff1d(np.flatnonzero(lam > rho**2), active)
        if bad.shape[0] == 0:
            break
        active += [int(i) for i in bad[np.argsort(-lam[bad])][:add]]
    if best is None:
        return Certificate(False, status, math.nan, math.inf, fail, solves)
    best.solves = solves
    return best


# --- design --------------------------------------------------------------------------------------------------

SCALES = {"theta_rad": 0.05, "q_rad_s": 0.5, "w_m_s": 1.0}


def state_scales(names: tuple[str, ...], max_angle_rad: float) -> np.ndarray:
    """Typical size of each state (rad, rad/s, m/s) for the solvers' scaling."""
    other = {"actuator_rad": max_angle_rad, "actuator_rate_rad_s": 50.0 * max_angle_rad,
             "servo_delay_state": 0.01 * max_angle_rad}
    return np.array([SCALES.get(nm, other.get(nm, 1.0)) for nm in names])


# the candidates: LQR actuator-weight scales, observer process-noise scales (w, all states), the LMI synthesis'
# decay (1/s) and the axes at their corners for it (the others centred)
ACTUATOR_SCALES = (1.0, 10.0)
OBSERVER_SCALES = ((1.0, 1.0), (0.1, 1.0), (0.1, 10.0), (1.0, 10.0))
SYNTHESIS_DECAY_PER_S = 0.1
SYNTHESIS_AXES = ("thrust_scale", "inertia_scale", "servo_move_rad")
TARGET_FRACTION = 0.3  # the first certificate aims at this fraction of the worst vertex's own decay


def _coordinates(nominal_cl: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """T with z_cert = T z: the states scaled to O(1), then whitened by the nominal loop's Lyapunov
    matrix, so that P = I nearly certifies the nominal model and the solver works on a well-conditioned P."""
    s_inv = np.diag(1.0 / scales)
    a = s_inv @ nominal_cl @ np.diag(scales)
    radius = float(np.max(np.abs(np.linalg.eigvals(a))))
    if radius >= 1.0:
        return s_inv
    r0 = math.sqrt(radius)  # between the nominal loop's contraction and 1
    p0 = solve_discrete_lyapunov((a / r0).T, np.eye(a.shape[0]))
    try:
        return np.linalg.cholesky(0.5 * (p0 + p0.T)).T @ s_inv
    except np.linalg.LinAlgError:
        return s_inv


def loop_costs(acl: np.ndarray, q_cl: np.ndarray, z0s: np.ndarray, doublings: int = 40) -> np.ndarray:
    """The shared cost's quadratic part sum_k z_k' Q_cl z_k from each initial state, for each frozen loop:
    (N, len(z0s)), by doubling (P <- P + A' P A, A <- A^2); inf where a loop is not stable."""
    p = np.broadcast_to(q_cl, acl.shape).copy()
    a = acl.copy()
    for _ in range(doublings):
        p = p + np.swapaxes(a, 1, 2) @ p @ a
        a = a @ a
        if not np.all(np.isfinite(p)):
            break
    cost = np.einsum("ki,nij,kj->nk", z0s, p, z0s)
    stable = np.max(np.abs(np.linalg.eigvals(acl)), axis=-1) < 1.0
    return np.where(stable[:, None] & np.isfinite(cost), cost, math.inf)


class _Candidate(NamedTuple):
    worst_cost: float  # the largest cost from the initial states over the seed models' frozen loops
    radius: float  # the largest spectral radius over the vertex loops
    gain_design: str
    observer_design: str
    k: np.ndarray
    l_gain: np.ndarray
    acl: np.ndarray  # the vertex loops


def _design_segment(t0s: float, t1s: float, ad: np.ndarray, bd: np.ndarray, seed_a: np.ndarray,
                    seed_b: np.ndarray, synthesis_subset: list[int], ad0: np.ndarray, bd0: np.ndarray,
                    names: tuple[str, ...], qd: np.ndarray, rd: np.ndarray, c: np.ndarray, z0s: np.ndarray,
                    scales: np.ndarray, decay_per_s: float, bisect_steps: int, dt: float) -> SegmentCertificate:
    """One segment: the candidates, the choice, the certificate (module docstring). ``ad``, ``bd``: the vertex
    models; ``seed_a``, ``seed_b``: the reduced corner models the first LMI solve and the choice use."""
    t_seg = time.perf_counter()
    n = ad0.shape[0]
    gains: list[tuple[str, np.ndarray]] = []
    syn = [(seed_a[i], seed_b[i]) for i in synthesis_subset]
    _, k_syn, _ = solve_lmi(syn, qd, rd, [z[:n] for z in z0s], math.exp(-SYNTHESIS_DECAY_PER_S * dt), scales)
    if k_syn is not None:
        gains.append((f"guaranteed-cost LMI, decay {SYNTHESIS_DECAY_PER_S:g} 1/s on {len(syn)} vertices", k_syn))
    for r_scale in ACTUATOR_SCALES:
        gains.append((f"LQR of the shared cost, actuator weight x{r_scale:g}",
                      dlqr(ad0, bd0[:, None], qd, rd * r_scale)[0]))
    rho_req = math.exp(-decay_per_s * dt)
    ranked: list[_Candidate] = []
    best_radius = math.inf
    for w_scale, all_scale in OBSERVER_SCALES:
        scale = np.full(n, all_scale)
        scale[names.index("w_m_s")] *= w_scale
        l_gain = observer_gain(ad0, c, names, scale)
        obs_label = f"Kalman, process noise x{all_scale:g} (w x{all_scale * w_scale:g})"
        for label, k in gains:
            acl = closed_loop(ad, bd, k, l_gain, ad0, bd0, c)
            rad = float(np.max(np.abs(np.linalg.eigvals(acl))))
            best_radius = min(best_radius, rad)
            if rad >= rho_req:
                continue
            costs = loop_costs(closed_loop(seed_a, seed_b, k, l_gain, ad0, bd0, c), stage_weight(qd, rd, k), z0s)
            ranked.append(_Candidate(float(np.max(np.sum(costs, axis=1))), rad, label, obs_label, k, l_gain, acl))
    ranked.sort(key=lambda cand: cand.worst_cost)
    if not ranked:
        k_lqr, l_kf = gains[-len(ACTUATOR_SCALES)][1], observer_gain(ad0, c, names, np.ones(n))
        return SegmentCertificate(
            t0_s=t0s, t1_s=t1s, K=k_lqr, L=l_kf, Ad=ad0.copy(), Bd=bd0.copy(), gain_design="LQR of the shared cost",
            observer_design="Kalman", n_vertices=int(ad.shape[0]), feasible=False,
            status=f"no candidate loop contracts by {rho_req:.6f} per period on every vertex (best "
                   f"{best_radius:.6f})", decay_per_s=math.nan, cost_bounds=(math.inf,) * z0s.shape[0],
            spectral_decay_per_s=float(decay_of(best_radius, dt)), T=np.eye(2 * n), P=np.eye(2 * n), solves=0,
            solve_time_s=time.perf_counter() - t_seg)

    def meets(cert: Certificate) -> bool:
        return cert.feasible and float(decay_of(cert.rho, dt)) >= decay_per_s

    # each candidate, best first: one certificate aimed at a fraction of the worst vertex's own decay (cutting
    # planes from the seed models); failing that, the decay LMIs on every vertex at the required decay
    # (definitive: when they are infeasible, no common Lyapunov function exists for this loop)
    solves = 0
    for cand in ranked[:MAX_TRIES]:
        tz = _coordinates(closed_loop(ad0[None], bd0[None, :, None], cand.k, cand.l_gain, ad0, bd0, c)[0],
                          np.concatenate([scales, scales]))
        tzi = np.linalg.inv(tz)
        acl_c, q_c, z_c = tz @ cand.acl @ tzi, tzi.T @ stage_weight(qd, rd, cand.k) @ tzi, z0s @ tz.T
        seed = tz @ closed_loop(seed_a, seed_b, cand.k, cand.l_gain, ad0, bd0, c) @ tzi
        d_vertex = float(decay_of(cand.radius, dt))
        cert = certify(acl_c, q_c, z_c, math.exp(-max(decay_per_s, TARGET_FRACTION * d_vertex) * dt), seed)
        solves += cert.solves
        if not meets(cert):
            cert = certify(acl_c, q_c, z_c, rho_req * math.exp(-MARGIN_DECAY_PER_S * dt), acl_c, max_rounds=0,
                           cost=False)
            solves += cert.solves
        if meets(cert):
            lo, hi = float(decay_of(cert.rho, dt)), d_vertex
            for _ in range(bisect_steps):  # optional: bisect above what was proved
                mid = 0.5 * (lo + hi)
                trial = certify(acl_c, q_c, z_c, math.exp(-mid * dt), seed)
                solves += trial.solves
                if meets(trial) and decay_of(trial.rho, dt) > lo:
                    cert, lo = trial, float(decay_of(trial.rho, dt))
                else:
                    hi = mid
            break
    ok = meets(cert)
    status = cert.status if ok or not cert.feasible else (
        f"certified decay {float(decay_of(cert.rho, dt)):.4g} 1/s < the required {decay_per_s:g} 1/s")
    return SegmentCertificate(
        t0_s=t0s, t1_s=t1s, K=cand.k, L=cand.l_gain, Ad=ad0.copy(), Bd=bd0.copy(), gain_design=cand.gain_design,
        observer_design=cand.observer_design, n_vertices=int(ad.shape[0]), feasible=ok, status=status,
        decay_per_s=float(decay_of(cert.rho, dt)) if cert.feasible else math.nan,
        cost_bounds=tuple(float(z @ cert.p @ z) * cert.cost_factor if ok else math.inf for z in z_c),
        spectral_decay_per_s=d_vertex, T=tz, P=cert.p, solves=solves, solve_time_s=time.perf_counter() - t_seg)


def design_robust(
    rocket: Rocket | RocketModel,
    segments_s: np.ndarray | None = None,
    n_segments: int = 6,
    polytope: dict[str, tuple[float, float]] | None = None,
    weights: CostWeights | None = None,
    decay_per_s: float = 0.0,
    initial_tilt_rad: float = math.radians(2.0),
    gust_m_s: float = 1.0,
    servo_delay: bool = True,
    n_check: int = 1000,
    bisect_steps: int = 0,
    rng: np.random.Generator | None = None,
    progress: bool = False,
) -> RobustResult:
    """Gains and observers per burn segment, each certified on its polytope (module docstring).

    ``segments_s``: segment end times (s since launch, increasing; default :func:`segment_bounds` with
    ``n_segments``). ``decay_per_s``: the decay (1/s) every segment must certify; each segment's first
    certificate aims at 0.3 x its worst vertex's own decay, then ``bisect_steps`` solves bisect above what was
    proved. ``initial_tilt_rad``: the tilt the cost bound starts from (state and estimate tilted alike, as the
    controller's first tick initialises them). ``n_check`` interior models (uniform in every axis and the
    time within each segment) check the certificates (:func:`interior_check`). ``progress``: a bar over
    the segments' solves on stderr (:class:`rocket_env.progress.Progress`). A request some segment cannot
    certify gives ``feasible=False`` with the reason in ``status`` and each segment's certificate (no
    controller to fly).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):  # 6x6 to 12x12 matrices: BLAS threads only contend
        return _design(rocket, segments_s, n_segments, polytope, weights, decay_per_s, initial_tilt_rad, gust_m_s,
                       servo_delay, n_check, bisect_steps, rng, progress)


def _design(rocket: Rocket | RocketModel, segments_s: np.ndarray | None, n_segments: int,
            polytope: dict[str, tuple[float, float]] | None, weights: CostWeights | None, decay_per_s: float,
            initial_tilt_rad: float, gust_m_s: float, servo_delay: bool, n_check: int, bisect_steps: int,
            rng: np.random.Generator | None, progress: bool) -> RobustResult:
    w = weights or CostWeights()
    poly = dict(DEFAULT_POLYTOPE if polytope is None else polytope)
    check_polytope(poly)
    if not (math.isfinite(decay_per_s) and decay_per_s >= 0.0):
        raise ValueError(f"decay_per_s = {decay_per_s!r}; allowed: a number >= 0 (1/s)")
    if n_check < 0:
        raise ValueError(f"n_check = {n_check!r}; allowed: an integer >= 0")
    t_start = time.perf_counter()
    model = nominal_model(rocket)
    r = model.rocket
    dt = r.simulation.controller_dt_s
    umax = r.actuator.max_angle_rad
    if segments_s is None:
        bounds = segment_bounds(r, n_segments)
    else:
        bounds = np.atleast_1d(np.asarray(segments_s, dtype=float))
        if bounds.shape[0] < 2 or np.any(np.diff(bounds) <= 0.0) or not np.all(np.isfinite(bounds)) or bounds[0] < 0:
            raise ValueError(f"segments_s = {bounds.tolist()}; allowed: >= 2 increasing times >= 0 s since launch")
    points = {float(t): operating_point(model, float(t)) for t in bounds}
    ad_all, bd_all, _ = vertex_models(model, bounds, poly, servo_delay, points)
    n_corners = ad_all.shape[0] // bounds.shape[0]
    names = state_names(servo_delay)
    n = len(names)
    qd, rd = lqr_weights(w, n, dt, umax)
    scales = state_scales(names, umax)
    c = np.zeros((2, n))
    c[0, 0] = c[1, 1] = 1.0
    # the cost bound's initial states z = (x, e): a tilt the estimate shares (the first tick sets x_hat =
    # (theta, Q, 0, ...)), and a gust of lateral airspeed the estimate does not see
    tilt = np.zeros(n)
    tilt[0] = initial_tilt_rad
    gust = np.zeros(n)
    gust[names.index("w_m_s")] = gust_m_s
    z0s = np.array([np.concatenate([tilt, np.zeros(n)]), np.concatenate([gust, gust])])
    synth_axes = {k: v for k, v in poly.items() if k in SYNTHESIS_AXES}
    centre = axis_centre(poly)
    # the synthesis vertices: the corners of the axes that move the loop most, the others at their centre
    syn_poly = {k: (v, v) for k, v in centre.items()} | synth_axes
    syn_a_all, syn_b_all, where = vertex_models(model, bounds, syn_poly, servo_delay, points)
    n_syn = syn_a_all.shape[0] // bounds.shape[0]
    # of those, the synthesis takes the weakest and the strongest control (thrust low with inertia high, and the
    # reverse) at every servo speed and both ends
    lo_hi = {k: syn_poly.get(k, (1.0, 1.0)) for k in ("thrust_scale", "inertia_scale")}

    def extreme(wh: dict[str, float]) -> bool:
        t, i = wh.get("thrust_scale", 1.0), wh.get("inertia_scale", 1.0)
        (t_lo, t_hi), (i_lo, i_hi) = lo_hi["thrust_scale"], lo_hi["inertia_scale"]
        return (t == t_lo and i == i_hi) or (t == t_hi and i == i_lo)

    picks = [i for i in range(n_syn) if extreme(where[i])]
    synthesis_subset = picks + [i + n_syn for i in picks]
    segs: list[SegmentCertificate] = []
    n_seg = bounds.shape[0] - 1
    bar = Progress(n_seg + (1 if n_check else 0), "robust design", progress, unit="segments")
    for s in range(n_seg):
        bar.update(s, f"segment {bounds[s]:.2f}-{bounds[s + 1]:.2f} s")
        t0s, t1s = float(bounds[s]), float(bounds[s + 1])
        sel = slice(s * n_corners, (s + 2) * n_corners)
        tm = round(0.5 * (t0s + t1s) / dt) * dt
        lm0 = linear_model(model, tm, servo_delay=servo_delay, **centre)
        ad0s, bd0s = zoh_batch(lm0.A[None], lm0.B[None], dt)
        ad0, bd0m = ad0s[0], bd0s[0]
        bd0 = bd0m[:, 0]
        segs.append(_design_segment(
            t0s, t1s, ad_all[sel], bd_all[sel], syn_a_all[s * n_syn:(s + 2) * n_syn],
            syn_b_all[s * n_syn:(s + 2) * n_syn], synthesis_subset, ad0, bd0, names, qd, rd, c, z0s, scales,
            decay_per_s, bisect_steps, dt))
    ok = all(sg.feasible for sg in segs)
    failed = [f"{sg.t0_s:.3f}-{sg.t1_s:.3f} s ({sg.status})" for sg in segs if not sg.feasible]
    status = "certified on every segment" if ok else "not certified on segments " + "; ".join(failed)
    sched = None
    if segs:
        ign = r.motor.ignition_delay_s
        times = np.array([[sg.t0_s - ign, sg.t1_s - ign - SCHEDULE_EPS_S] for sg in segs]).ravel()
        sched = Schedule(
            times_s=times, K=np.repeat([sg.K for sg in segs], 2, axis=0), k_i=np.zeros(times.shape[0]),
            Ad=np.repeat([sg.Ad for sg in segs], 2, axis=0), Bd=np.repeat([sg.Bd for sg in segs], 2, axis=0),
            C=c, L=np.repeat([sg.L for sg in segs], 2, axis=0), max_angle_rad=umax, period_s=dt,
            ignition_delay_s=ign, state_names=names,
            meta={"method": "robust observer-based state feedback, per burn segment (LMI certificates)",
                  "segments_s": bounds.tolist(), "piecewise_constant": True},
        )
    result = RobustResult(feasible=ok, status=status, segments=segs, polytope=poly, required_decay_per_s=decay_per_s,
                          initial_tilt_rad=initial_tilt_rad, gust_m_s=gust_m_s, interior_check={}, solve_time_s=0.0,
                          state_names=names, schedule=sched)
    if n_check and segs:
        bar.update(n_seg, f"interior check ({n_check} models)")
        result.interior_check = interior_check(model, result, servo_delay, n_check,
                                               rng or np.random.default_rng(0), points)
    bar.update(bar.total)
    bar.close(status)
    result.solve_time_s = time.perf_counter() - t_start
    return result


def interior_check(rocket: Rocket | RocketModel, result: RobustResult, servo_delay: bool, n: int,
                   rng: np.random.Generator, points: dict[float, OperatingPoint] | None = None) -> dict[str, Any]:
    """``n`` models drawn uniformly inside the segments' polytopes (every axis, and the time within the
    segment at controller ticks, where operating points exist), split evenly over the segments: the
    observer-based loop's spectral radius against the segment's certified contraction, and whether the
    segment's Lyapunov matrix itself proves that contraction there (the ZOH model is not affine in the
    parameters, so an interior model need not lie in the hull of the vertex models: this is the check)."""
    model = nominal_model(rocket)
    dt = model.rocket.simulation.controller_dt_s
    ops = dict(points or {})
    segs = result.segments
    per = -(-n // len(segs))  # ceil
    c = np.zeros((2, len(result.state_names)))
    c[0, 0] = c[1, 1] = 1.0
    rows = []
    for sg in segs:
        k0, k1 = int(round(sg.t0_s / dt)), int(round(sg.t1_s / dt))
        a, b = [], []
        for _ in range(per):
            t = float(rng.uniform(sg.t0_s, sg.t1_s))
            tick = min(max(int(round(t / dt)), k0), k1) * dt
            op = ops.get(tick)
            if op is None:
                op = ops[tick] = operating_point(model, tick)
            kw = {key: float(rng.uniform(lo, hi)) for key, (lo, hi) in result.polytope.items()}
            lm = linear_model(model, tick, servo_delay=servo_delay, point=op, **kw)
            a.append(lm.A)
            b.append(lm.B)
        ad, bd = zoh_batch(np.array(a), np.array(b), dt)
        acl = closed_loop(ad, bd, sg.K, sg.L, sg.Ad, sg.Bd, c)
        radius = np.max(np.abs(np.linalg.eigvals(acl)), axis=-1)
        rho = math.exp(-sg.decay_per_s * dt) if sg.feasible else 1.0
        if sg.feasible:
            lyap = np.sqrt(vertex_rates(sg.T @ acl @ np.linalg.inv(sg.T), sg.P))
        else:
            lyap = np.full(per, math.nan)
        rows.append((radius, lyap, rho))
    radius = np.concatenate([x[0] for x in rows])
    lyap = np.concatenate([x[1] for x in rows])
    rhos = np.concatenate([np.full(x[0].shape[0], x[2]) for x in rows])
    cert = np.concatenate([np.full(x[0].shape[0], sg.feasible) for x, sg in zip(rows, segs, strict=True)])
    meets = int(np.sum(cert & (radius <= rhos)))
    proved = int(np.sum(cert & (lyap <= rhos)))
    n_cert = int(np.sum(cert))
    excess = np.where(cert, radius - rhos, -np.inf)
    summary = (f"{radius.shape[0]} models ({n_cert} in certified segments): {meets} of those within their segment's "
               f"certified decay by spectral radius, {proved} proved by the segment's own Lyapunov matrix; "
               f"all stable: {bool(np.all(radius < 1.0))}, worst decay {float(decay_of(radius.max(), dt)):.3g} 1/s")
    per_segment = [{"t0_s": sg.t0_s, "t1_s": sg.t1_s, "n_models": int(x[0].shape[0]),
                    "max_spectral_radius": float(x[0].max()), "worst_decay_per_s": float(decay_of(x[0].max(), dt)),
                    "certified_decay_per_s": sg.decay_per_s,
                    "n_within_certified_decay": int(np.sum(x[0] <= x[2])) if sg.feasible else 0,
                    "n_proved_by_P": int(np.sum(x[1] <= x[2])) if sg.feasible else 0}
                   for x, sg in zip(rows, segs, strict=True)]
    return {
        "n_models": int(radius.shape[0]), "n_in_certified_segments": n_cert, "max_spectral_radius": float(radius.max()),
        "all_stable": bool(np.all(radius < 1.0)), "n_within_certified_decay": meets, "n_proved_by_P": proved,
        "worst_decay_per_s": float(decay_of(radius.max(), dt)),
        "worst_excess_over_certified": float(excess.max()) if n_cert else math.nan,
        "segments": per_segment, "summary": summary,
    }


__all__ = ["DEFAULT_POLYTOPE", "Certificate", "RobustResult", "SegmentCertificate", "certify", "closed_loop",
           "design_robust", "interior_check", "observer_gain", "segment_bounds", "solve_lmi", "stage_weight",
           "vertex_models", "vertex_rates", "zoh_batch"]
