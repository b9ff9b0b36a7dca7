"""Compiled solver of the model-predictive controller's condensed QP, flown inside the kernels.

The problem, on a horizon of n commands u (here in units of the travel, so the bounds are O(1)):

    minimise 1/2 u' H u + f' u   subject to   l <= A u <= ub,   A = [I; D]

with D the first-difference matrix ((D u)_0 = u_0, (D u)_k = u_k - u_{k-1}): |u_k| <= u_max (the
travel) and |u_k - u_{k-1}| <= du_max (the rate limit over one period, u_{-1} = u_prev the command
sent last period). H is positive definite (the command weight is).

Method: ADMM in the form of OSQP (Stellato et al. 2020, "OSQP: an operator splitting solver for
quadratic programs"): the x-update solves (H + sigma I + rho A'A) x = sigma x - f + A'(rho z - y)
with the matrix factored (Cholesky) once at the start of a solve and again only when the step-size
rule changes rho (OSQP's: rho x sqrt(normalised primal / dual residual), checked every
``adapt_every`` iterations, applied when off by more than 5x); over-relaxation alpha; projection of
z on [l, ub]; stopping when the primal and dual residuals (infinity norms) are below
eps_abs + eps_rel x the size of their terms, or at ``max_iter``. A'A = I + D'D is tridiagonal, so A
and A' cost O(n) a use. Then OSQP's polish: the active set guessed from (z, y) gives an equality-
constrained QP solved exactly (Schur complement on H's Cholesky factor); its solution replaces the
ADMM iterate only when it passes the KKT check (feasible to ``POLISH_TOL``, multipliers of the right
sign), so a polished answer is the QP's exact optimum. A refused polish (the active set not yet
right) sends ADMM on to tolerances ``RETRY_TIGHTEN`` tighter (within ``max_iter``) and polishes once
more; if that is refused too the answer is the ADMM iterate.
Warm start: :func:`qp_shift` moves the previous solution (and its multipliers) one period on.
Why ADMM with polish: a fixed small dense matrix to factor per tick, cheap iterations that warm-start
well from the previous tick, and exact answers once the active set is right (ADMM alone converges
linearly and slowly on this ill-conditioned H: its small eigenvalues are the command weight).

Everything lives in preallocated arrays: ``settings`` (``QP_*``, :class:`QPSettings`) and a work
row of :func:`qp_work_size` floats (``QW_*`` header, then the solver's vectors and matrices); the
functions are ``@njit(cache=True, _nrt=False)`` and allocate nothing.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

# settings array layout (QPSettings in this order)
QP_RHO, QP_SIGMA, QP_ALPHA, QP_EPS_ABS, QP_EPS_REL, QP_MAX_ITER, QP_ADAPT_EVERY, QP_POLISH = range(8)
QP_SETTINGS = 8
# work row header: the step size carried from solve to solve, the last solve's iterations, polished (0/1)
QW_RHO, QW_ITERS, QW_POLISHED = range(3)
QW_HEADER = 3
POLISH_TOL = 1e-9  # the polished solution's feasibility and multiplier-sign tolerance (units of the bounds)
RHO_MIN, RHO_MAX = 1e-6, 1e6
RETRY_TIGHTEN = 0.01  # a refused polish: ADMM goes on to tolerances this much tighter, then polishes again


class QPSettings(NamedTuple):
    """ADMM settings (module docstring); tolerances in the units of the scaled problem (the travel)."""

    rho: float = 1.0  # initial step size; then carried from tick to tick and adapted
    sigma: float = 1e-6  # proximal term on x
    alpha: float = 1.6  # over-relaxation, in (0, 2)
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 500
    adapt_every: int = 25  # iterations between step-size checks; 0: rho fixed (one factorisation a solve)
    polish: bool = True

    def as_array(self) -> np.ndarray:
        """The ``settings`` array of :func:`solve_qp` (``QP_*``), after checking every field."""
        checks = (("rho", self.rho > 0.0, "> 0"), ("sigma", self.sigma > 0.0, "> 0"),
                  ("alpha", 0.0 < self.alpha < 2.0, "in (0, 2)"), ("eps_abs", self.eps_abs >= 0.0, ">= 0"),
                  ("eps_rel", self.eps_rel >= 0.0, ">= 0"), ("max_iter", self.max_iter >= 1, ">= 1"),
                  ("adapt_every", self.adapt_every >= 0, ">= 0"))
        for name, ok, allowed in checks:
            value = getattr(self, name)
            if not (np.isfinite(value) and ok):
                raise ValueError(f"QPSettings: {name} = {value!r}; allowed: {allowed}")
        if self.eps_abs == 0.0 and self.eps_rel == 0.0:
            raise ValueError("QPSettings: eps_abs = eps_rel = 0; allowed: one of them > 0")
        out = np.zeros(QP_SETTINGS)
        out[:] = (self.rho, self.sigma, self.alpha, self.eps_abs, self.eps_rel, int(self.max_iter),
                  int(self.adapt_every), float(bool(self.polish)))
        return out


@njit(cache=True)
def qp_work_offsets(n: int) -> tuple[int, int, int, int, int, int, int, int, int, int, int, int, int]:
    """Start of each part of a work row for a horizon of ``n``: x (n), y (2n), z (2n), xt (n),
    zt (2n), hx (n), the polish's active rows (2n) and multipliers (2n), the ADMM matrix factor
    (n n), H's factor (n n), the polish's columns H^-1 a_j (2n n) and Schur complement (4 n n), the end."""
    o_x = QW_HEADER
    o_y = o_x + n
    o_z = o_y + 2 * n
    o_xt = o_z + 2 * n
    o_zt = o_xt + n
    o_hx = o_zt + 2 * n
    o_act = o_hx + n
    o_ya = o_act + 2 * n
    o_m = o_ya + 2 * n
    o_g = o_m + n * n
    o_v = o_g + n * n
    o_s = o_v + 2 * n * n
    return o_x, o_y, o_z, o_xt, o_zt, o_hx, o_act, o_ya, o_m, o_g, o_v, o_s, o_s + 4 * n * n


@njit(cache=True)
def qp_work_size(n: int) -> int:
    """Floats in a work row for a horizon of ``n`` commands."""
    return qp_work_offsets(n)[-1]


@njit(cache=True, _nrt=False)
def cholesky(a: np.ndarray, o: int, n: int) -> bool:
    """In-place Cholesky factor L (lower triangle, row-major n x n at ``a[o:]``) of a symmetric
    matrix; False (and ``a`` spoiled) when it is not numerically positive definite."""
    for j in range(n):
        d = a[o + j * n + j]
        for k in range(j):
            d -= a[o + j * n + k] * a[o + j * n + k]
        if not d > 1e-300:
            return False
        d = math.sqrt(d)
        a[o + j * n + j] = d
        for i in range(j + 1, n):
            s = a[o + i * n + j]
            for k in range(j):
                s -= a[o + i * n + k] * a[o + j * n + k]
            a[o + i * n + j] = s / d
    return True


@njit(cache=True, _nrt=False)
def cholesky_solve(a: np.ndarray, o: int, n: int, b: np.ndarray, ob: int) -> None:
    """Solve L L' x = b in place (``b[ob:ob + n]``) with the factor of :func:`cholesky` at ``a[o:]``."""
    for i in range(n):
        s = b[ob + i]
        for k in range(i):
            s -= a[o + i * n + k] * b[ob + k]
        b[ob + i] = s / a[o + i * n + i]
    for i in range(n - 1, -1, -1):
        s = b[ob + i]
        for k in range(i + 1, n):
            s -= a[o + k * n + i] * b[ob + k]
        b[ob + i] = s / a[o + i * n + i]


@njit(cache=True, _nrt=False)
def _bounds(i: int, n: int, u_max: float, du_max: float, u_prev: float) -> tuple[float, float]:
    """Bounds of row i of A u: travel for i < n, rate for i >= n (row n relative to u_prev)."""
    if i < n:
        return -u_max, u_max
    if i == n:
        return u_prev - du_max, u_prev + du_max
    return -du_max, du_max


@njit(cache=True, _nrt=False)
def _a_times(w: np.ndarray, ox: int, out: np.ndarray, oo: int, n: int) -> None:
    """out = A x, A = [I; D]."""
    for i in range(n):
        out[oo + i] = w[ox + i]
    out[oo + n] = w[ox]
    for i in range(1, n):
        out[oo + n + i] = w[ox + i] - w[ox + i - 1]


@njit(cache=True, _nrt=False)
def _at_row(v: np.ndarray, ov: int, i: int, n: int) -> float:
    """(A' v)_i, v of length 2n: v_i + v_{n+i} - v_{n+i+1}."""
    s = v[ov + i] + v[ov + n + i]
    if i + 1 < n:
        s -= v[ov + n + i + 1]
    return s


@njit(cache=True, _nrt=False)
def _a_row_dot(i: int, n: int, v: np.ndarray, ov: int) -> float:
    """Row i of A times the n-vector at ``v[ov:]``."""
    if i < n:
        return v[ov + i]
    k = i - n
    if k == 0:
        return v[ov]
    return v[ov + k] - v[ov + k - 1]


@njit(cache=True, _nrt=False)
def _factor_admm(h: np.ndarray, w: np.ndarray, o_m: int, n: int, sigma: float, rho: float) -> bool:
    """w[o_m:] = chol(H + sigma I + rho (I + D'D))."""
    for i in range(n * n):
        w[o_m + i] = h[i]
    for i in range(n):
        w[o_m + i * n + i] += sigma + rho * (3.0 if i + 1 < n else 2.0)  # I + D'D: diagonal 2 (1 last) + 1
        if i + 1 < n:
            w[o_m + i * n + i + 1] -= rho
            w[o_m + (i + 1) * n + i] -= rho
    return cholesky(w, o_m, n)


@njit(cache=True, _nrt=False)
def qp_shift(w: np.ndarray, n: int) -> None:
    """Warm start for the next period: the solution and its multipliers moved one step on (the
    last command repeated, the new last multipliers zero)."""
    o_x, o_y = qp_work_offsets(n)[:2]
    for i in range(n - 1):
        w[o_x + i] = w[o_x + i + 1]
        w[o_y + i] = w[o_y + i + 1]
        w[o_y + n + i] = w[o_y + n + i + 1]
    w[o_y + n - 1] = 0.0
    w[o_y + 2 * n - 1] = 0.0


@njit(cache=True, _nrt=False)
def _polish(h: np.ndarray, f: np.ndarray, n: int, u_max: float, du_max: float, u_prev: float,
            w: np.ndarray) -> bool:
    """OSQP's polish (module docstring): on success x and y in ``w`` hold the exact optimum."""
    o_x, o_y, o_z, o_xt, _, o_hx, o_act, o_ya, _, o_g, o_v, o_s, _ = qp_work_offsets(n)
    for i in range(n * n):
        w[o_g + i] = h[i]
    if not cholesky(w, o_g, n):
        return False
    # the free minimiser x_f = -H^-1 f (in xt); the active rows coded +-(i + 1) (+ upper, - lower bound)
    for i in range(n):
        w[o_xt + i] = -f[i]
    cholesky_solve(w, o_g, n, w, o_xt)
    n_act = 0
    for i in range(2 * n):
        lo, hi = _bounds(i, n, u_max, du_max, u_prev)
        z, y = w[o_z + i], w[o_y + i]
        if z - lo < -y:
            w[o_act + n_act] = -(i + 1.0)
            n_act += 1
        elif hi - z < y:
            w[o_act + n_act] = i + 1.0
            n_act += 1
    if n_act > 0:
        # columns v_a = H^-1 a_a, Schur complement S = A_act H^-1 A_act', S y_act = A_act x_f - b
        for a in range(n_act):
            row = int(abs(w[o_act + a])) - 1
            ov = o_v + a * n
            for k in range(n):
                w[ov + k] = 0.0
            if row < n:
                w[ov + row] = 1.0
            else:
                k = row - n
                w[ov + k] = 1.0
                if k > 0:
                    w[ov + k - 1] = -1.0
            cholesky_solve(w, o_g, n, w, ov)
        for a in range(n_act):
            row = int(abs(w[o_act + a])) - 1
            for b in range(n_act):
                w[o_s + a * n_act + b] = _a_row_dot(row, n, w, o_v + b * n)
        if not cholesky(w, o_s, n_act):
            return False
        for a in range(n_act):
            code = w[o_act + a]
            row = int(abs(code)) - 1
            lo, hi = _bounds(row, n, u_max, du_max, u_prev)
            w[o_ya + a] = _a_row_dot(row, n, w, o_xt) - (hi if code > 0.0 else lo)
        cholesky_solve(w, o_s, n_act, w, o_ya)
        for a in range(n_act):  # the multipliers' signs: >= 0 on an upper bound, <= 0 on a lower one
            if (w[o_ya + a] if w[o_act + a] > 0.0 else -w[o_ya + a]) < -POLISH_TOL:
                return False
    for k in range(n):  # the candidate x = x_f - sum_a y_a v_a, in hx
        s = w[o_xt + k]
        for a in range(n_act):
            s -= w[o_ya + a] * w[o_v + a * n + k]
        w[o_hx + k] = s
    for i in range(2 * n):  # feasible?
        lo, hi = _bounds(i, n, u_max, du_max, u_prev)
        v = _a_row_dot(i, n, w, o_hx)
        if v < lo - POLISH_TOL or v > hi + POLISH_TOL:
            return False
    # accepted: x, the multipliers of the active rows (zero elsewhere), z = A x
    for k in range(n):
        w[o_x + k] = w[o_hx + k]
    for i in range(2 * n):
        w[o_y + i] = 0.0
    for a in range(n_act):
        w[o_y + int(abs(w[o_act + a])) - 1] = w[o_ya + a]
    _a_times(w, o_x, w, o_z, n)
    return True


@njit(cache=True, _nrt=False)
def _admm(h: np.ndarray, f: np.ndarray, n: int, u_max: float, du_max: float, u_prev: float, w: np.ndarray,
          settings: np.ndarray, rho: float, it: int, eps_abs: float, eps_rel: float) -> tuple[int, float]:
    """ADMM iterations from iteration ``it`` (the matrix factored for ``rho`` in ``w``) until the
    residuals meet (eps_abs, eps_rel) or ``max_iter``; returns (iterations so far, rho)."""
    o_x, o_y, o_z, o_xt, o_zt, _, _, _, o_m, _, _, _, _ = qp_work_offsets(n)
    sigma, alpha = settings[QP_SIGMA], settings[QP_ALPHA]
    max_iter, adapt_every = int(settings[QP_MAX_ITER]), int(settings[QP_ADAPT_EVERY])
    while it < max_iter:
        it += 1
        # x-update: (H + sigma I + rho A'A) xt = sigma x - f + A'(rho z - y)
        for i in range(2 * n):
            w[o_zt + i] = rho * w[o_z + i] - w[o_y + i]
        for i in range(n):
            w[o_xt + i] = sigma * w[o_x + i] - f[i] + _at_row(w, o_zt, i, n)
        cholesky_solve(w, o_m, n, w, o_xt)
        for i in range(n):
            w[o_x + i] = alpha * w[o_xt + i] + (1.0 - alpha) * w[o_x + i]
        _a_times(w, o_xt, w, o_zt, n)  # zt = A xt
        for i in range(2 * n):  # relaxed z, projection, dual update
            lo, hi = _bounds(i, n, u_max, du_max, u_prev)
            zr = alpha * w[o_zt + i] + (1.0 - alpha) * w[o_z + i]
            zn = min(max(zr + w[o_y + i] / rho, lo), hi)
            w[o_y + i] += rho * (zr - zn)
            w[o_z + i] = zn
        # residuals: primal A x - z, dual H x + f + A' y (infinity norms) and the size of their terms
        _a_times(w, o_x, w, o_zt, n)
        r_p = n_ax = n_z = 0.0
        for i in range(2 * n):
            r_p = max(r_p, abs(w[o_zt + i] - w[o_z + i]))
            n_ax = max(n_ax, abs(w[o_zt + i]))
            n_z = max(n_z, abs(w[o_z + i]))
        r_d = n_hx = n_aty = n_f = 0.0
        for i in range(n):
            hx = 0.0
            for k in range(n):
                hx += h[i * n + k] * w[o_x + k]
            aty = _at_row(w, o_y, i, n)
            r_d = max(r_d, abs(hx + f[i] + aty))
            n_hx = max(n_hx, abs(hx))
            n_aty = max(n_aty, abs(aty))
            n_f = max(n_f, abs(f[i]))
        scale_p = max(n_ax, n_z)
        scale_d = max(n_hx, max(n_aty, n_f))
        if r_p <= eps_abs + eps_rel * scale_p and r_d <= eps_abs + eps_rel * scale_d:
            break
        if adapt_every > 0 and it % adapt_every == 0 and it < max_iter:
            ratio = math.sqrt((r_p / max(scale_p, 1e-30)) / max(r_d / max(scale_d, 1e-30), 1e-30))
            if ratio > 5.0 or ratio < 0.2:
                new_rho = min(max(rho * ratio, RHO_MIN), RHO_MAX)
                if _factor_admm(h, w, o_m, n, settings[QP_SIGMA], new_rho):
                    rho = new_rho
                else:
                    _factor_admm(h, w, o_m, n, settings[QP_SIGMA], rho)
    return it, rho


@njit(cache=True, _nrt=False)
def solve_qp(h: np.ndarray, f: np.ndarray, n: int, u_max: float, du_max: float, u_prev: float,
             settings: np.ndarray, w: np.ndarray) -> int:
    """Minimise 1/2 u' H u + f' u subject to |u_k| <= u_max, |u_k - u_{k-1}| <= du_max (u_{-1} =
    ``u_prev``) (module docstring).

    Parameters
    ----------
    h : H, row-major (n n,), symmetric positive definite.
    f : the linear term (n,).
    n : horizon (commands).
    u_max, du_max, u_prev : travel, rate limit per step and the previous command (units of u).
    settings : ``QP_*`` (:meth:`QPSettings.as_array`).
    w : work row (:func:`qp_work_size`): x and y (its multipliers) are the warm start (zeros: cold);
        ``w[QW_RHO]`` the step size (0: the settings' rho). On return x holds the solution, y its
        multipliers, ``QW_ITERS`` / ``QW_POLISHED`` the iterations and whether the polish was accepted.

    Returns
    -------
    int
        ADMM iterations taken.
    """
    o_x, _, o_z, _, _, _, _, _, o_m, _, _, _, _ = qp_work_offsets(n)
    eps_abs, eps_rel = settings[QP_EPS_ABS], settings[QP_EPS_REL]
    rho = w[QW_RHO] if w[QW_RHO] > 0.0 else settings[QP_RHO]
    w[QW_ITERS], w[QW_POLISHED] = 0.0, 0.0
    if not _factor_admm(h, w, o_m, n, settings[QP_SIGMA], rho):
        return 0
    _a_times(w, o_x, w, o_z, n)  # z = clip(A x)
    for i in range(2 * n):
        lo, hi = _bounds(i, n, u_max, du_max, u_prev)
        w[o_z + i] = min(max(w[o_z + i], lo), hi)
    it, rho = _admm(h, f, n, u_max, du_max, u_prev, w, settings, rho, 0, eps_abs, eps_rel)
    polished = False
    if settings[QP_POLISH] != 0.0:
        polished = _polish(h, f, n, u_max, du_max, u_prev, w)
        if not polished and it < int(settings[QP_MAX_ITER]):  # the active set was not yet right: go on
            it, rho = _admm(h, f, n, u_max, du_max, u_prev, w, settings, rho, it, RETRY_TIGHTEN * eps_abs,
                            RETRY_TIGHTEN * eps_rel)
            polished = _polish(h, f, n, u_max, du_max, u_prev, w)
    w[QW_RHO] = rho
    w[QW_ITERS] = it
    w[QW_POLISHED] = 1.0 if polished else 0.0
    return it


@njit(cache=True, _nrt=False)
def qp_first_command(w: np.ndarray, n: int, u_max: float, du_max: float, u_prev: float) -> float:
    """The solution's first command, clipped into the travel and the rate window around
    ``u_prev`` (an unpolished ADMM iterate may sit just outside them)."""
    u = w[qp_work_offsets(n)[0]]
    u = min(max(u, u_prev - du_max), u_prev + du_max)
    return min(max(u, -u_max), u_max)


@njit(cache=True, _nrt=False)
def qp_solution(w: np.ndarray, n: int, out: np.ndarray) -> None:
    """Copy the whole solution (n commands) from the work row into ``out``."""
    o_x = qp_work_offsets(n)[0]
    for i in range(n):
        out[i] = w[o_x + i]


__all__ = ["POLISH_TOL", "QPSettings", "QP_SETTINGS", "QW_ITERS", "QW_POLISHED", "QW_RHO", "cholesky",
           "cholesky_solve", "qp_first_command", "qp_shift", "qp_solution", "qp_work_offsets", "qp_work_size",
           "solve_qp"]
