"""Stability margins of a SISO LTI loop, valid for open-loop-unstable plants.

Generic analysis of a loop transfer ``L`` (python-control ``TransferFunction`` or ``StateSpace``,
continuous, or discrete with a numeric ``dt``) in the **negative unity feedback** convention: the closed
loop is ``L / (1 + L)`` (``control.feedback(L, 1)``). Nothing here knows about rockets; the rocket loop
(plant from mount-angle command to theta/Q with servo and sample delays, times a discrete PID at the
controller period) is composed elsewhere and handed in.

Why not the Bode rules: a finless TVC rocket (CP ahead of CG) has an RHP pole, and "the simple Bode
phase-margin rule assumes a minimum-phase, open-loop-stable loop ... check the closed-loop eigenvalues
or the Nyquist criterion instead" (seed 000/001 notes, part C caveat 8; doc 001 footnote 11). So
:func:`loop_margins` decides stability from the closed-loop poles **and** from a Nyquist encirclement
count (Z = P + N), and gives gain margins as the interval of loop-gain multipliers k for which k·L is
stable (for an unstable plant the lower end is a gain-*reduction* margin, seed 003 T14 Ex. 3.9-1).

Conventions
-----------
* Frequencies: ``omega`` in rad/s, ``*_hz`` in Hz. Discrete loops are evaluated on z = e^{jω·dt},
  0 < ω <= π/dt; discrete closed-loop poles are mapped to s = ln(z)/dt for ω_n and ζ.
* Phase margin at a gain crossover (|L| = 1) is the angular distance of L from -1, 180° - |∠L| with
  ∠L in (-180°, 180°], i.e. the smallest phase rotation of either sign that puts the Nyquist curve on
  -1 there. For a nominally stable loop that is the margin whatever P is (any curve through -1 changes
  Z). It equals the classical 180° + ∠L for ordinary loops and gives TV-29's 64.1° / 177°, which the
  signed convention (python-control, MATLAB) prints as -64.15° / -176.7°.
* ``delay_margin_s``: the smallest pure delay that destabilises, min over crossovers of the phase *lag*
  (∠L + 180°) mod 360° divided by ω_c (continuous-time delay; also reported for discrete loops).
* Poles "on the boundary" (integrators: s = 0 or z = 1; undamped modes) are found with a tolerance
  of 1e-9 (times the spectral radius for continuous loops, or on |z| - 1); a cluster of computed poles
  (a multiple pole, e.g. (z - 1)^3 computed as 1 + 6e-6 e^{2πjk/3}) is judged by its centroid.
  Closed-loop poles on the boundary count as not stable.

What python-control does here, and why not more of it
-----------------------------------------------------
The loop's data (``tfdata``, ``ssdata``) and its transmission zeros (``zeros()``) come from
python-control. The frequency response, the crossovers, the phase crossovers and the Nyquist count
are this module's own, because on the rocket's loops (8-12-state discrete state spaces) the library's
give other numbers or cost several times more:

* ``stability_margins`` (method "poly", the default) goes through the transfer function, which is
  ill-conditioned at this order: it reports 2-5 gain crossovers where the loop has one, and phase
  crossovers wrong in number or off by up to 50x; method "frd" interpolates a sampled response and
  misses the crossovers by up to 4e-8 and the phase crossovers by up to 8e-5 relative. Neither says
  which gain limit is a lower one (an unstable plant's).
* ``nyquist_response`` agrees on the count for every loop tried except the (z - 1)^3 one of the PID
  on a double integrator (2 instead of 0), and costs 20-40 ms a call against about 8 ms for all of
  :func:`loop_margins`.
* ``StateSpace.__call__`` / ``frequency_response`` gives the same values to round-off but solves
  point by point in Python (no slycot): :func:`loop_margins` would be three times slower, and the
  tuners call it for every candidate gain set.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import control
import numpy as np
import scipy.optimize

from rocket_env.jsonio import JsonFields, to_json

if TYPE_CHECKING:  # typing-only name from the standard library's stubs
    pass

__all__ = [
    "Crossover",
    "GainCandidate",
    "Margins",
    "loop_margins",
    "margins_across",
    "sample_rate_check",
]

_BOUNDARY_RTOL = 1e-9  # boundary tolerance on Re s / (spectral radius) or on |z| - 1
_CLUSTER_RTOL = 1e-3  # poles this close to each other and to the boundary are judged as one cluster
_EPS_CHECK = 1e-6  # relative step for the k(1 ± ε) checks of the gain-interval ends
_SOLVE_CHUNK = 512


# --------------------------------------------------------------------------------------------------
# The loop: evaluation, poles, closed-loop poles of k·L
# --------------------------------------------------------------------------------------------------


class _Loop:
    """A SISO loop as a transfer function (num, den; den monic) or a state space (A, b, c, d)."""

    def __init__(self, L: Any) -> None:
        if not isinstance(L, control.TransferFunction | control.StateSpace):
            raise TypeError(f"L is {type(L).__name__}: allowed: a control.TransferFunction or control.StateSpace")
        if L.ninputs != 1 or L.noutputs != 1:
            raise ValueError(f"L has {L.ninputs} inputs and {L.noutputs} outputs: allowed: a SISO loop (1 x 1)")
        dt = L.dt
        if dt is True:
            raise ValueError("L has dt=True (discrete, unspecified period): allowed: a numeric dt > 0 or continuous")
        self.dt = 0.0 if dt is None or dt == 0 else float(dt)
        if not (self.dt >= 0.0 and math.isfinite(self.dt)):
            raise ValueError(f"L.dt = {dt!r}: allowed: 0/None (continuous) or a finite dt > 0")
        self.is_tf = isinstance(L, control.TransferFunction)
        if self.is_tf:
            num_l, den_l = control.tfdata(L)
            num = np.trim_zeros(np.atleast_1d(np.asarray(num_l[0][0], dtype=float)), "f")
            den = np.trim_zeros(np.atleast_1d(np.asarray(den_l[0][0], dtype=float)), "f")
            if den.size == 0:
                raise ValueError("L has a zero denominator")
            if num.size > den.size:
                raise ValueError(f"L is improper (numerator degree {num.size - 1} > denominator {den.size - 1})")
            if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
                raise ValueError("L has non-finite coefficients")
            num, den = num / den[0], den / den[0]
            self.n = den.size - 1
            self.num = np.concatenate([np.zeros(den.size - max(num.size, 1)), num if num.size else [0.0]])
            self.den = den
            self.d = float(self.num[0])
            self.poles = np.roots(den).astype(complex)
            self.zeros = np.roots(num).astype(complex) if num.size > 1 else np.zeros(0, complex)
        else:
            A, B, C, D = (np.asarray(m, dtype=float) for m in control.ssdata(L))
            if not all(np.all(np.isfinite(m)) for m in (A, B, C, D)):
                raise ValueError("L has non-finite state-space matrices")
            self.n = A.shape[0]
            self.A, self.b, self.c, self.d = A, B[:, 0].copy(), C[0, :].copy(), float(D[0, 0])
            self.poles = np.linalg.eigvals(A).astype(complex) if self.n else np.zeros(0, complex)
            # transmission zeros (python-control: the Rosenbrock pencil's finite generalised eigenvalues),
            # less the huge ones a nearly singular pencil produces
            zeros = np.asarray(L.zeros(), dtype=complex)
            scale_p = max(1.0, float(np.max(np.abs(self.poles), initial=1.0)))
            self.zeros = zeros[np.isfinite(zeros) & (np.abs(zeros) < 1e12 * scale_p)]
        rho = float(np.max(np.abs(self.poles), initial=0.0))
        self.scale = 1.0 if self.dt else max(1.0, rho)
        self.tol = _BOUNDARY_RTOL * self.scale

    # -- evaluation -------------------------------------------------------------------------------

    def point(self, omega: np.ndarray, offset: float = 0.0) -> np.ndarray:
        """The complex variable at frequencies omega: s = offset + jω, or z = (1 - offset)·e^{jω·dt}."""
        w = np.asarray(omega, dtype=float)
        if self.dt:
            return (1.0 - offset) * np.exp(1j * w * self.dt)
        return offset + 1j * w

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """L at complex points x (s or z), vectorised."""
        x = np.atleast_1d(np.asarray(x, dtype=complex))
        if self.is_tf:
            with np.errstate(all="ignore"):
                return np.polyval(self.num, x) / np.polyval(self.den, x)
        if self.n == 0:
            return np.full(x.shape, self.d, dtype=complex)
        out = np.empty(x.shape, dtype=complex)
        eye = np.eye(self.n)
        rhs = self.b.astype(complex)
        for i in range(0, x.size, _SOLVE_CHUNK):
            xs = x[i : i + _SOLVE_CHUNK]
            M = xs[:, None, None] * eye - self.A
            try:
                sol = np.linalg.solve(M, np.broadcast_to(rhs[:, None], (xs.size, self.n, 1)))[..., 0]
            except np.linalg.LinAlgError:  # a point exactly on a pole: do them one by one
                sol = np.empty((xs.size, self.n), dtype=complex)
                for j, Mj in enumerate(M):
                    try:
                        sol[j] = np.linalg.solve(Mj, rhs)
                    except np.linalg.LinAlgError:
                        sol[j] = np.inf
            out[i : i + _SOLVE_CHUNK] = sol @ self.c + self.d
        return out

    def at(self, omega: float, offset: float = 0.0) -> complex:
        return complex(self(self.point(np.array([omega]), offset))[0])

    # -- closed loop ------------------------------------------------------------------------------

    def cl_poles(self, k: float) -> np.ndarray | None:
        """Closed-loop poles of k·L with negative unity feedback; None if ill-posed (1 + k·d = 0)."""
        f = 1.0 + k * self.d
        if abs(f) <= 1e-12 * max(1.0, abs(k * self.d)):
            return None
        if self.n == 0:
            return np.zeros(0, complex)
        if self.is_tf:
            return np.roots(self.den + k * self.num).astype(complex)
        return np.linalg.eigvals(self.A - (k / f) * np.outer(self.b, self.c)).astype(complex)

    # -- the stability boundary --------------------------------------------------------------------

    def bdist(self, p: np.ndarray) -> np.ndarray:
        """Signed distance from the stability boundary: Re s, or |z| - 1 (> 0: unstable side)."""
        p = np.asarray(p, dtype=complex)
        return np.abs(p) - 1.0 if self.dt else p.real

    def classify(self, p: np.ndarray) -> np.ndarray:
        """-1 stable, 0 on the boundary, +1 unstable, for each pole (clusters judged by their centroid)."""
        p = np.asarray(p, dtype=complex)
        b = self.bdist(p)
        cat = np.where(b > self.tol, 1, np.where(b < -self.tol, -1, 0))
        near = np.flatnonzero(np.abs(b) < _CLUSTER_RTOL * self.scale)
        if near.size >= 2:
            radius = _CLUSTER_RTOL * self.scale
            group = {int(i): int(i) for i in near}

            def root(i: int) -> int:
                while group[i] != i:
                    i = group[i]
                return i

            for a_i, i in enumerate(near):
                for j in near[a_i + 1 :]:
                    if abs(p[i] - p[j]) < radius:
                        group[root(int(j))] = root(int(i))
            members: dict[int, list[int]] = {}
            for i in near:
                members.setdefault(root(int(i)), []).append(int(i))
            for g in members.values():
                if len(g) >= 2 and abs(float(self.bdist(np.mean(p[g])))) <= self.tol * len(g):
                    cat[g] = 0
        return cat

    def stable_at(self, k: float) -> bool:
        poles = self.cl_poles(k)
        return poles is not None and bool(np.all(self.classify(poles) < 0))

    def s_plane(self, p: np.ndarray) -> np.ndarray:
        """Poles as s (continuous) or ln(z)/dt (discrete; z = 0 maps to -inf)."""
        p = np.asarray(p, dtype=complex)
        if not self.dt:
            return p
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.log(p) / self.dt
        return np.where(p == 0, complex(-np.inf, 0.0), s)


# --------------------------------------------------------------------------------------------------
# Frequency grids
# --------------------------------------------------------------------------------------------------


def _features(loop: _Loop, extra: np.ndarray) -> np.ndarray:
    """s-plane locations (finite, nonzero) of the open-loop poles/zeros and the extra (closed-loop) poles."""
    pts = np.concatenate([loop.s_plane(loop.poles), loop.s_plane(loop.zeros), loop.s_plane(extra)])
    pts = pts[np.isfinite(pts)]
    mags = np.abs(pts)
    # drop integrators (s = 0, z = 1 up to round-off) and anything 7 decades below the fastest feature
    return pts[mags > max(1e-12 * loop.scale, 1e-7 * float(np.max(mags, initial=0.0)))]


def _grid(loop: _Loop, feats: np.ndarray, offset_s: float, omega: np.ndarray | None) -> np.ndarray:
    """Positive frequencies (rad/s): a log grid over the features +- 2 decades (to π/dt for discrete),
    plus points around each feature's |Im s| at multiples of its distance from the contour line
    Re s = offset_s. A user grid replaces the log grid."""
    w_end = math.pi / loop.dt if loop.dt else math.inf
    mags = np.abs(feats)
    lo = float(np.min(mags)) / 100.0 if mags.size else 1e-2
    hi = float(np.max(mags)) * 100.0 if mags.size else 1e2
    if offset_s and math.isfinite(offset_s):
        lo = min(lo, abs(offset_s) / 100.0)
    hi = min(hi, w_end)
    lo = min(lo, hi / 1e3)
    if omega is None:
        decades = math.log10(hi / lo)
        base = np.logspace(math.log10(lo), math.log10(hi), int(min(1500, max(200, 30 * decades))))
    else:
        base = np.asarray(omega, dtype=float).ravel()
        if base.size == 0 or not np.all(np.isfinite(base)) or np.any(base <= 0):
            raise ValueError("omega: allowed: a non-empty array of finite frequencies > 0 (rad/s)")
    local = []
    steps = np.array([-8.0, -4.0, -2.0, -1.0, -0.5, -0.25, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0])
    for f in feats:
        w0, d = abs(f.imag), abs(f.real - offset_s)
        if w0 > 0 and d < w0:
            local.append(w0 + d * steps)
            local.append([w0])
    w = np.concatenate([base, *local]) if local else base
    w = w[(w > 0) & (w <= w_end)]
    if loop.dt:
        w = np.append(w, w_end)
    w = np.unique(w)
    # never evaluate exactly on a boundary pole (undamped mode)
    if offset_s == 0.0:
        on = loop.s_plane(loop.poles)
        on = on[np.isfinite(on) & (np.abs(loop.bdist(loop.poles)) <= loop.tol)]
        for p in on:
            w = w[np.abs(w - abs(p.imag)) > 1e-9 * max(1.0, abs(p.imag))]
    return w


def _refine(
    w: np.ndarray,
    v: np.ndarray,
    f: Callable[[np.ndarray], np.ndarray],
    bad: Callable[[np.ndarray, np.ndarray], np.ndarray],
    max_iter: int = 40,
) -> tuple[np.ndarray, np.ndarray]:
    """Bisect the grid intervals flagged by ``bad(v[:-1], v[1:])`` until none is left (or max_iter)."""
    for _ in range(max_iter):
        with np.errstate(all="ignore"):
            flag = bad(v[:-1], v[1:])
        flag &= (w[1:] - w[:-1]) > 1e-13 * np.maximum(w[1:], 1e-300)
        if not np.any(flag):
            break
        mid = 0.5 * (w[:-1][flag] + w[1:][flag])
        w = np.concatenate([w, mid])
        v = np.concatenate([v, f(mid)])
        order = np.argsort(w, kind="stable")
        w, v = w[order], v[order]
    return w, v


def _dphase(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(b / a))


# --------------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Crossover(JsonFields):
    """One gain crossover |L(jω)| = 1: ∠L in (-180°, 180°], the phase margin 180° - |∠L| and the delay
    that would put L on -1 there, ((∠L + 180°) mod 360°)/ω."""

    omega_rad_s: float
    freq_hz: float
    phase_deg: float
    phase_margin_deg: float
    delay_margin_s: float


@dataclass(frozen=True)
class GainCandidate(JsonFields):
    """A point where the Nyquist curve meets the negative real axis, L = -1/k (k > 0): at that loop-gain
    multiplier a closed-loop pole sits on the boundary. omega = 0 and π/dt (real L) and inf (L → D < 0)
    are included."""

    omega_rad_s: float
    freq_hz: float
    k: float
    gain_db: float


@dataclass(frozen=True)
class Margins(JsonFields):
    """Stability margins of one loop (see :func:`loop_margins`). Poles are in the loop's own plane (s, or
    z for a discrete loop); ω_n (rad/s) and ζ come from s, or s = ln(z)/dt. ``as_dict`` is JSON-safe:
    floats stay floats, +-inf become the strings "inf"/"-inf", NaN becomes None, a complex becomes
    [re, im]."""

    dt: float  # 0.0: continuous
    stable: bool  # nominal closed loop (k = 1) strictly stable, from its poles
    well_posed: bool  # 1 + D != 0
    open_loop_poles: tuple[complex, ...]
    open_loop_unstable: int  # P: Re s > 0 or |z| > 1
    open_loop_boundary: int  # integrators and undamped modes (Re s = 0, |z| = 1)
    closed_loop_poles: tuple[complex, ...]
    closed_loop_wn_rad_s: tuple[float, ...]
    closed_loop_zeta: tuple[float, ...]
    closed_loop_unstable: int  # Z from the closed-loop poles (boundary ones count)
    least_damped_pole: complex | None
    least_damped_wn_rad_s: float
    least_damped_zeta: float
    nyquist_encirclements: int  # N, clockwise encirclements of -1 (textbook indentation), Z = P + N
    nyquist_closed_loop_unstable: int  # Z = P + N from the Nyquist count alone
    nyquist_agrees: bool
    nyquist_contour_offset: float  # σ (rad/s: contour Re s = -σ) or δ (contour |z| = 1 - δ)
    phase_margin_deg: float  # min over crossovers; inf if no crossover; NaN if unstable
    crossover_rad_s: float  # crossover of the minimum phase margin
    crossover_hz: float
    max_crossover_hz: float  # the highest gain crossover (use it for the sample-rate check)
    delay_margin_s: float
    crossovers: tuple[Crossover, ...]
    gain_margin_db: float  # 20 log10 k_high (inf: none)
    gain_margin_rad_s: float
    gain_margin_lower_db: float  # 20 log10 k_low (-inf: none)
    gain_margin_lower_rad_s: float
    k_low: float
    k_high: float
    stable_gain_intervals: tuple[tuple[float, float], ...]  # every k interval with k·L stable
    gain_candidates: tuple[GainCandidate, ...]
    warnings: tuple[str, ...]


# --------------------------------------------------------------------------------------------------
# loop_margins
# --------------------------------------------------------------------------------------------------


def _damping(loop: _Loop, poles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = loop.s_plane(poles)
    wn = np.abs(s)
    with np.errstate(all="ignore"):
        zeta = np.where(np.isinf(wn), 1.0, -s.real / wn)
    zeta = np.where(wn == 0, np.nan, zeta)
    return s, wn, zeta


def _sorted(p: np.ndarray) -> np.ndarray:
    scale = max(1.0, float(np.max(np.abs(p[np.isfinite(p)]), initial=0.0)))
    return p[np.lexsort((p.imag, np.round(p.real / scale, 10)))]


def _nyquist(loop: _Loop, ol_cat: np.ndarray, cl: np.ndarray | None, feats: np.ndarray, omega) -> dict[str, Any]:
    """Encirclement count of -1 on a contour just inside the stable region (see loop_margins)."""
    others = [loop.bdist(loop.poles[ol_cat != 0])]
    if cl is not None:
        others.append(loop.bdist(cl[loop.classify(cl) != 0]))
    dist = np.abs(np.concatenate(others))
    dist = dist[np.isfinite(dist)]
    if loop.dt:
        off = min(0.5, 0.5 * float(np.min(dist, initial=1.0)))  # contour |z| = 1 - off
        off_s = math.log(1.0 - off) / loop.dt
    else:
        off = 0.5 * float(np.min(dist, initial=2.0 * loop.scale))  # contour Re s = -off
        off_s = -off
    w = np.concatenate([[0.0], _grid(loop, feats, off_s, omega)])

    def f(ww: np.ndarray) -> np.ndarray:
        return 1.0 + loop(loop.point(ww, off if loop.dt else -off))

    v = f(w)
    w, v = _refine(w, v, f, lambda a, b: _dphase(a, b) > math.pi / 4)
    steps = np.angle(v[1:] / v[:-1])
    total = float(np.sum(steps[np.isfinite(steps)]))
    if not loop.dt:
        total += float(np.angle((1.0 + loop.d) / v[-1]))
    wind = total / math.pi  # counter-clockwise windings of 1 + L around 0 over the whole contour
    n_ours = -int(round(wind))
    p_enc = int(np.sum(loop.bdist(loop.poles) > -off))
    z_enc = int(np.sum(loop.bdist(cl) > -off)) if cl is not None else -1
    return {"offset": off, "n_ours": n_ours, "p_enc": p_enc, "z_enc": z_enc, "residual": abs(wind - round(wind))}


def _boundary_response(loop: _Loop, feats: np.ndarray, omega) -> tuple[np.ndarray, np.ndarray]:
    w = _grid(loop, feats, 0.0, omega)

    def f(ww: np.ndarray) -> np.ndarray:
        return loop(loop.point(ww))

    v = f(w)
    ok = np.isfinite(v) & (v != 0)
    w, v = w[ok], v[ok]

    def bad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return (_dphase(a, b) > math.pi / 8) | (np.abs(np.log(np.abs(b / a))) > 0.35)

    w, v = _refine(w, v, f, bad, max_iter=12)
    return w, v


def _roots(g: Callable[[float], float], w: np.ndarray, y: np.ndarray) -> list[float]:
    """Roots of g from the sign changes of the sampled y = g(w), refined by brentq."""
    out = []
    sgn = np.sign(y)
    for i in np.flatnonzero(sgn[:-1] * sgn[1:] < 0):
        try:
            out.append(scipy.optimize.brentq(g, w[i], w[i + 1], xtol=1e-14 * w[i + 1], rtol=4 * np.finfo(float).eps))
        except (ValueError, RuntimeError):
            out.append(0.5 * (w[i] + w[i + 1]))
    zero = sgn == 0  # exact zeros count only where isolated (a function that is 0 on a stretch has no root)
    isolated = zero & ~np.concatenate([[False], zero[:-1]]) & ~np.concatenate([zero[1:], [False]])
    out.extend(float(x) for x in w[isolated])
    return sorted(out)


def loop_margins(L: Any, *, omega: Sequence[float] | np.ndarray | None = None) -> Margins:
    """Nyquist-based stability margins of the SISO loop L (negative unity feedback, closed loop L/(1+L)).

    * Closed-loop poles: eigenvalues of A - k·b·c/(1 + k·d) (state space) or roots of den + k·num, at
      k = 1 (= ``control.feedback(L, 1).poles()``); ``stable`` if all are strictly inside the stable region.
      ω_n, ζ per pole (discrete: s = ln(z)/dt) and the least-damped one (TV-28/29, seed 001 B.9).
    * Nyquist check (seed 000/001 caveat 8): the winding of 1 + L around 0 along a contour slightly
      inside the stable region, Re s = -σ or |z| = 1 - δ, with σ (δ) half the distance from the boundary
      of the nearest open- or closed-loop pole not on it. That is the indentation: the contour passes on
      the stable side of the poles on the boundary (integrators, z = 1), so they count as enclosed
      (P_enc = P + P_boundary), L stays finite along it, and closed-loop poles on the boundary count as
      unstable. ``nyquist_encirclements`` is
      reported in the textbook convention (indent around boundary poles into the unstable side,
      clockwise encirclements of -1 positive): Z = P + N. Agreement with the closed-loop poles is
      ``nyquist_agrees``. T14 Ex. 3.9-1 (P = 2 plus an integrator) checks it.
    * Gain crossovers |L| = 1 (all, on a dense log grid, refined by bisection and brentq): phase margin
      180° - |∠L| each (see the module doc); the minimum is ``phase_margin_deg`` (TV-29, TV-30, TV-31,
      T14 Ex. 3.9-4/5/6).
    * Gain margins valid for unstable open loops: the Nyquist curve meets the negative real axis at
      L = -1/k (phase crossovers, plus ω = 0, π/dt and L(∞) = D when real and negative); stability of k·L
      can change only at those k. Each k segment between candidates is checked with the closed-loop poles
      at its geometric midpoint; the stable interval around k = 1 is (k_low, k_high), its ends checked
      again at k(1 ± 1e-6). ``gain_margin_db`` = 20 log10 k_high (inf if none); ``gain_margin_lower_db``
      = 20 log10 k_low (-inf if k → 0 stays stable): for an open-loop-unstable plant the gain must not
      drop below k_low (T14 Ex. 3.9-1: k_low = 4.92603/K). All stable intervals are listed. A negative
      DC gain counts too: TV-29's L(0) = -0.6 limits k to 1/0.6 (4.44 dB), not its 47.5 dB phase crossover.
    * Nominally unstable loop: ``stable`` False, the margins (phase, gain, delay) NaN; the crossovers and
      the stable gain intervals (if any) are still given.

    ``omega`` (rad/s, > 0) replaces the automatic log grid (features ± 2 decades, 30 points a decade, up
    to π/dt); the local points near lightly damped poles and the bisection refinement are kept.
    """
    loop = _Loop(L)
    warn: list[str] = []
    well_posed = abs(1.0 + loop.d) > 1e-12 * max(1.0, abs(loop.d))
    if not well_posed:
        warn.append("ill-posed loop: 1 + D = 0 (the closed loop has no proper realisation)")
    ol_cat = loop.classify(loop.poles)
    P, P0 = int(np.sum(ol_cat > 0)), int(np.sum(ol_cat == 0))
    if P0:
        warn.append(f"{P0} open-loop pole(s) on the stability boundary (integrators): Nyquist contour indented")
    cl = loop.cl_poles(1.0)
    if cl is not None:
        cl = _sorted(cl)
        Z = int(np.sum(loop.classify(cl) >= 0))
        stable = Z == 0
        _, wn, zeta = _damping(loop, cl)
        s_cl = loop.s_plane(cl)
    else:
        Z, stable = -1, False
        cl, wn, zeta, s_cl = (np.zeros(0, complex), np.zeros(0), np.zeros(0), np.zeros(0, complex))

    # least-damped pole: the complex pair (Im s > 0) of smallest ζ, else the smallest ζ overall
    ld_i = None
    finite = np.isfinite(s_cl) & np.isfinite(zeta)
    for mask in (finite & (s_cl.imag > 1e-12 * loop.scale), finite):
        if np.any(mask):
            idx = np.flatnonzero(mask)
            ld_i = int(idx[np.argmin(zeta[idx])])
            break
    least = (complex(cl[ld_i]), float(wn[ld_i]), float(zeta[ld_i])) if ld_i is not None else (None, math.nan, math.nan)

    feats = _features(loop, cl)

    # ---- Nyquist count -----------------------------------------------------------------------------
    if well_posed:
        ny = _nyquist(loop, ol_cat, cl, feats, omega)
        n_text = ny["n_ours"] + P0
        z_nyq = ny["p_enc"] + ny["n_ours"]
        agrees = z_nyq == ny["z_enc"] and ny["p_enc"] == P + P0 and ny["z_enc"] == Z
        if ny["residual"] > 0.2:
            warn.append(f"Nyquist winding not near an integer (residual {ny['residual']:.2f}); count unreliable")
            agrees = False
        if not agrees:
            warn.append(f"Nyquist count (Z = {z_nyq}) disagrees with the closed-loop poles (Z = {Z})")
        offset = ny["offset"]
    else:
        n_text, z_nyq, agrees, offset = 0, -1, False, math.nan

    # ---- frequency response on the boundary ----------------------------------------------------
    w, v = _boundary_response(loop, feats, omega)
    to_hz = 1.0 / (2.0 * math.pi)
    crossings = _roots(lambda x: math.log(abs(loop.at(x))), w, np.log(np.abs(v)))
    xo = []
    for wc in crossings:
        ph = math.degrees(float(np.angle(loop.at(wc))))
        lag = math.radians((ph + 180.0) % 360.0)
        xo.append(Crossover(wc, wc * to_hz, ph, 180.0 - abs(ph), lag / wc))

    # ---- gain candidates: L on the negative real axis -------------------------------------------
    def im_norm(x: float) -> float:
        val = loop.at(x)
        return val.imag / abs(val)

    cands: list[GainCandidate] = []

    def add(wk: float, val: complex) -> None:
        if np.isfinite(val) and val.real < 0 and abs(val.imag) <= 1e-6 * abs(val):
            k = -1.0 / val.real
            cands.append(GainCandidate(wk, wk * to_hz, k, 20.0 * math.log10(k)))

    for wk in _roots(im_norm, w, v.imag / np.abs(v)):
        add(wk, loop.at(wk))
    on_b = loop.poles[ol_cat == 0]
    if not np.any(np.abs(loop.point(np.array([0.0]))[0] - on_b) <= loop.tol * 10):
        add(0.0, loop.at(0.0))
    if loop.dt:
        if not np.any(np.abs(-1.0 - on_b) <= loop.tol * 10):
            add(math.pi / loop.dt, loop.at(math.pi / loop.dt))
    if loop.d < 0:
        add(math.inf, complex(loop.d))
    cands.sort(key=lambda c: c.k)
    cands = [c for i, c in enumerate(cands) if i == 0 or c.k > cands[i - 1].k * (1.0 + 1e-9)]

    # ---- stable gain intervals ------------------------------------------------------------------
    ks = sorted({c.k for c in cands if math.isfinite(c.k) and c.k > 0} | {1.0})
    edges = [0.0, *ks, math.inf]
    seg_stable = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        seg_stable.append(loop.stable_at(_test_gain(lo, hi)))
    intervals: list[list[float]] = []
    for (lo, hi), st in zip(zip(edges[:-1], edges[1:], strict=True), seg_stable, strict=True):
        if st:
            if intervals and intervals[-1][1] == lo and (lo != 1.0 or stable):  # never across an unstable k = 1
                intervals[-1][1] = hi
            else:
                intervals.append([lo, hi])
    k_low = k_high = math.nan
    gm_w = gm_low_w = math.nan
    if stable:
        i1 = ks.index(1.0) + 1  # edges index of k = 1
        if not (seg_stable[i1 - 1] and seg_stable[i1]):
            warn.append(
                "closed loop stable at k = 1 but not on a neighbouring gain segment: a Nyquist crossing "
                "was missed; interval end(s) found by bisection on the closed-loop poles"
            )
        k_high = _interval_end(loop, edges, seg_stable, i1, +1)
        k_low = _interval_end(loop, edges, seg_stable, i1 - 1, -1)
        by_k = {c.k: c.omega_rad_s for c in cands}
        gm_w, gm_low_w = by_k.get(k_high, math.nan), by_k.get(k_low, math.nan)
        for kb, side in ((k_high, +1), (k_low, -1)):
            if 0.0 < kb < math.inf:
                inside, outside = kb * (1.0 - side * _EPS_CHECK), kb * (1.0 + side * _EPS_CHECK)
                if not (loop.stable_at(inside) and not loop.stable_at(outside)):
                    warn.append(
                        f"gain-interval end k = {kb:.6g}: the closed-loop poles at k(1 ± {_EPS_CHECK:g}) "
                        "do not confirm a stability change there"
                    )
        intervals_t = tuple((float(a), float(b)) for a, b in intervals)
    else:
        intervals_t = tuple((float(a), float(b)) for a, b in intervals)
        warn.append("nominal closed loop (k = 1) is unstable: margins are NaN; see stable_gain_intervals")

    def db(k: float) -> float:
        if math.isnan(k):
            return math.nan
        return -math.inf if k == 0 else (math.inf if math.isinf(k) else 20.0 * math.log10(k))

    if stable and xo:
        best = min(xo, key=lambda c: c.phase_margin_deg)
        pm, wc, dm = best.phase_margin_deg, best.omega_rad_s, min(c.delay_margin_s for c in xo)
    elif stable:
        pm, wc, dm = math.inf, math.nan, math.inf
    else:
        pm, wc, dm = math.nan, (min(xo, key=lambda c: c.phase_margin_deg).omega_rad_s if xo else math.nan), math.nan
    return Margins(
        dt=loop.dt,
        stable=stable,
        well_posed=well_posed,
        open_loop_poles=tuple(complex(p) for p in _sorted(loop.poles)),
        open_loop_unstable=P,
        open_loop_boundary=P0,
        closed_loop_poles=tuple(complex(p) for p in cl),
        closed_loop_wn_rad_s=tuple(float(x) for x in wn),
        closed_loop_zeta=tuple(float(x) for x in zeta),
        closed_loop_unstable=Z,
        least_damped_pole=least[0],
        least_damped_wn_rad_s=least[1],
        least_damped_zeta=least[2],
        nyquist_encirclements=int(n_text),
        nyquist_closed_loop_unstable=int(z_nyq),
        nyquist_agrees=bool(agrees),
        nyquist_contour_offset=float(offset),
        phase_margin_deg=float(pm),
        crossover_rad_s=float(wc),
        crossover_hz=float(wc) * to_hz,
        max_crossover_hz=max((c.freq_hz for c in xo), default=math.nan),
        delay_margin_s=float(dm),
        crossovers=tuple(xo),
        gain_margin_db=db(k_high),
        gain_margin_rad_s=float(gm_w),
        gain_margin_lower_db=db(k_low),
        gain_margin_lower_rad_s=float(gm_low_w),
        k_low=float(k_low),
        k_high=float(k_high),
        stable_gain_intervals=intervals_t,
        gain_candidates=tuple(cands),
        warnings=tuple(warn),
    )


def _test_gain(lo: float, hi: float) -> float:
    """A representative multiplier of the gain segment (lo, hi): its geometric midpoint, hi/2 or 2·lo."""
    return hi / 2.0 if lo == 0.0 else (2.0 * lo if math.isinf(hi) else math.sqrt(lo * hi))


def _interval_end(loop: _Loop, edges: list[float], seg_stable: list[bool], seg: int, step: int) -> float:
    """End of the stable interval around k = 1, walking from segment ``seg`` (the one just above k = 1 for
    step = +1, just below for -1) over stable segments. If that first segment is unstable (a missed
    candidate), the end is found by bisection on the closed-loop poles."""
    if not seg_stable[seg]:
        return _bisect(loop, 1.0, _test_gain(edges[seg], edges[seg + 1]))
    while 0 <= seg < len(seg_stable) and seg_stable[seg]:
        seg += step
    return edges[seg] if step > 0 else edges[seg + 1]


def _bisect(loop: _Loop, k_stable: float, k_unstable: float) -> float:
    """Stability boundary between a stable and an unstable gain, by bisection in log k on the closed-loop poles."""
    a, b = math.log(k_stable), math.log(k_unstable)
    for _ in range(60):
        m = 0.5 * (a + b)
        if loop.stable_at(math.exp(m)):
            a = m
        else:
            b = m
    return math.exp(0.5 * (a + b))


# --------------------------------------------------------------------------------------------------
# Sample rates, across the burn
# --------------------------------------------------------------------------------------------------


def sample_rate_check(crossover_hz: float, rates_hz: Mapping[str, float]) -> dict[str, dict[str, Any]]:
    """Sample-rate adequacy against the loop crossover (seed 000/001 notes B.10 and part C: "f_s >= 10x and
    ideally about 100x crossover; a Nyquist warning").

    For each named rate (e.g. {"controller": 100, "servo": 50}): ``ratio`` = rate / crossover and
    ``status``: "ideal" (ratio >= 100: the sampler's effect is "minimal", B.10), "good" (>= 30: our own
    intermediate step, not from the notes; the hold costs <= 6°), "acceptable" (>= 10: "in practice
    < f_s/10", B.10), "too_slow" (< 10, with a warning) or "above_nyquist" (crossover > rate/2, with the
    Nyquist warning as well). ``ok`` is ratio >= 10. ``hold_phase_lag_deg`` = 180°·f_c/f_s is the
    zero-order-hold half-sample delay ω_c·T/2 at the crossover (B.10: 2 Hz costs 3.6° at 100 Hz).
    A NaN or zero crossover (no gain crossover) gives status "no_crossover".
    """
    out: dict[str, dict[str, Any]] = {}
    fc = float(crossover_hz)
    if fc < 0 or math.isinf(fc):
        raise ValueError(f"crossover_hz = {crossover_hz!r}: allowed: a finite frequency >= 0 or NaN")
    for name, rate in rates_hz.items():
        fs = float(rate)
        if not (fs > 0 and math.isfinite(fs)):
            raise ValueError(f"rates_hz[{name!r}] = {rate!r}: allowed: a finite rate > 0 (Hz)")
        warnings_: list[str] = []
        if math.isnan(fc) or fc == 0:
            out[name] = {
                "rate_hz": fs,
                "crossover_hz": to_json(fc, nonfinite="string"),
                "ratio": "inf",
                "status": "no_crossover",
                "ok": True,
                "hold_phase_lag_deg": 0.0,
                "warnings": warnings_,
            }
            continue
        ratio = fs / fc
        if ratio >= 100:
            status = "ideal"
        elif ratio >= 30:
            status = "good"
        elif ratio >= 10:
            status = "acceptable"
        else:
            status = "too_slow"
            warnings_.append(
                f"{name} rate {fs:g} Hz is only {ratio:.3g}x the {fc:.3g} Hz crossover (< 10x): "
                "the sample-and-hold delay erodes the phase margin; lower the bandwidth or sample faster"
            )
        if fc > fs / 2:
            status = "above_nyquist"
            warnings_.append(
                f"crossover {fc:.3g} Hz is above the {name} Nyquist frequency {fs / 2:g} Hz: "
                "the loop cannot be controlled at this rate (aliasing)"
            )
        out[name] = {
            "rate_hz": fs,
            "crossover_hz": fc,
            "ratio": ratio,
            "status": status,
            "ok": ratio >= 10,
            "hold_phase_lag_deg": 180.0 * fc / fs,
            "warnings": warnings_,
        }
    return out


def margins_across(
    times: Sequence[float],
    loops: Sequence[Any],
    *,
    omega: Sequence[float] | np.ndarray | None = None,
    rates_hz: Mapping[str, float] | None = None,
) -> list[dict[str, Any]]:
    """Margins "across the burn": one ``loop_margins(L).as_dict()`` per time, with ``t_s`` added and, if
    ``rates_hz`` is given, the ``sample_rate`` check at that loop's highest crossover."""
    if len(times) != len(loops):
        raise ValueError(f"{len(times)} times but {len(loops)} loops: allowed: one loop per time")
    rows = []
    for t, L in zip(times, loops, strict=True):
        m = loop_margins(L, omega=omega)
        row = {"t_s": float(t), **m.as_dict()}
        if rates_hz is not None:
            row["sample_rate"] = sample_rate_check(m.max_crossover_hz, rates_hz)
        rows.append(row)
    return rows
