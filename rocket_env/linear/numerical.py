"""Generic trim, numerical linearisation and ZOH discretisation of any ``f(x, u) -> xdot``.

The tool chain of seed 003 (Stevens, Lewis & Johnson ch. 3; reference notes
``seed-003-simulation-tools.md``): one nonlinear model ``f`` feeds a **trim** program (§3.6, notes §1.6
and pitfall 9), a **numerical lineariser** (§3.7, ``LINZE``; notes §1.7 and pitfall 8) and the linear
design tools (ZOH discretisation, eq. 3.2-10/11, notes §1.2). Seed 002 §4.4 (notes M11, TV-23) adds the
affine column that keeps the linear model exact to first order off an equilibrium.

Nothing here knows about rockets; the rocket-specific linear models are built on top of it.

Conventions: ``x`` (n states) and ``u`` (m inputs) are 1-D float arrays; ``f(x, u)`` returns the n
state derivatives; an optional output function ``g(x, u)`` returns p outputs. ``f`` and ``g`` always get
copies of the arrays, so whatever they do to them does not reach the caller.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike

from rocket_env.validate import positive

__all__ = [
    "ColumnInfo",
    "LinearModel",
    "LinearizationInfo",
    "TrimResult",
    "discretize_zoh",
    "linearize",
    "poles",
    "trim",
]

Dynamics = Callable[[np.ndarray, np.ndarray], ArrayLike]
Side = Literal["forward", "backward"]


# --------------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------------


def _vector(name: str, value: ArrayLike, *, allow_empty: bool = False) -> np.ndarray:
    """``value`` as a finite 1-D float array, or a ValueError naming ``name``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} = {value!r}: not numeric; allowed: a 1-D array of finite floats") from exc
    if arr.ndim != 1:
        raise ValueError(f"{name} has shape {arr.shape}: allowed: a 1-D array of finite floats")
    if arr.size == 0 and not allow_empty:
        raise ValueError(f"{name} is empty: allowed: a 1-D array with at least one finite float")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(
            f"{name}[{bad[0]}] = {float(arr[bad[0]])!r} (non-finite at indices {bad.tolist()}): "
            "allowed: finite floats only"
        )
    return arr


def _count(name: str, value: int, *, extra: str = "") -> int:
    """A positive int parameter, or a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} = {value!r}: allowed: {extra}an int >= 1")
    return int(value)


def _indices(name: str, value: Sequence[int] | None, size: int, what: str) -> tuple[int, ...]:
    """A selection of distinct indices into an array of ``size`` entries (None: all of them)."""
    if value is None:
        return tuple(range(size))
    idx = tuple(value)
    for i in idx:
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= i < size:
            raise ValueError(
                f"{name} = {list(idx)!r}: entry {i!r} is not an index of {what}; allowed: ints 0..{size - 1}"
            )
    if len(set(idx)) != len(idx):
        raise ValueError(f"{name} = {list(idx)!r}: repeated index; allowed: distinct ints 0..{size - 1}")
    return tuple(int(i) for i in idx)


class _NonFiniteOutput(ValueError):
    """The model returned NaN or inf (a ValueError, so callers see the documented error type)."""


def _call(
    func: Callable, fname: str, x: np.ndarray, u: np.ndarray, size: int | None, where: str, hint: str = ""
) -> np.ndarray:
    """Evaluate ``func(x, u)`` on copies and check the result: 1-D, ``size`` long (if given), finite."""
    out = np.asarray(func(x.copy(), u.copy()), dtype=float)
    if out.ndim != 1 or (size is not None and out.shape != (size,)):
        want = "a 1-D array" if size is None else f"shape ({size},), one entry per state of x0"
        raise ValueError(f"{fname}(x, u) at {where} returned shape {out.shape}: allowed: {want}")
    bad = np.flatnonzero(~np.isfinite(out))
    if bad.size:
        raise _NonFiniteOutput(
            f"{fname}(x, u) at {where} returned non-finite values at indices {bad.tolist()} "
            f"(e.g. {float(out[bad[0]])!r}) with x = {x.tolist()}, u = {u.tolist()}: allowed: finite values only{hint}"
        )
    return out


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------------------------------
# Linearisation (seed 003 §3.7, notes §1.7 and pitfall 8)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ColumnInfo:
    """How one Jacobian column (one perturbed variable) was estimated.

    ``scheme`` is ``"central"`` (eq. 3.7-3) or ``"forward"`` / ``"backward"`` (the 3-point one-sided
    difference, also O(h^2)). ``reason`` says why: ``"smooth"``, ``"kink"`` (forward and backward slopes
    disagree while each is self-consistent under halving: a breakpoint or clamp at the point, notes
    pitfall 8), ``"bound"`` (a central step would leave the user's bounds) or ``"central not converged"``.
    ``step`` is the last step tried, ``halvings`` how often it was halved, ``rel_change`` the final
    relative change between successive estimates (converged when below ``tol``). ``kink_rows`` are the
    rows of the stacked output [xdot; y] where the kink test fired.
    """

    variable: Literal["x", "u"]
    index: int
    scheme: Literal["central", "forward", "backward"]
    reason: str
    converged: bool
    step: float
    halvings: int
    rel_change: float
    kink_rows: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class LinearizationInfo:
    """Diagnostics of :func:`linearize`: one :class:`ColumnInfo` per column of [A B] (states, then inputs),
    the function values at the point, the selections and the number of model evaluations."""

    columns: tuple[ColumnInfo, ...]
    f0: np.ndarray
    y0: np.ndarray | None
    states: tuple[int, ...]
    inputs: tuple[int, ...]
    nfev: int

    @property
    def converged(self) -> bool:
        """True when every column converged (the book's LINZE would otherwise print a warning)."""
        return all(c.converged for c in self.columns)

    @property
    def one_sided(self) -> tuple[ColumnInfo, ...]:
        """The columns that used a one-sided difference."""
        return tuple(c for c in self.columns if c.scheme != "central")


@dataclass(frozen=True, eq=False)
class LinearModel:
    """x' = A x + B u, y = C x + D u in perturbations about (x0, u0) (seed 003 eq. 3.7-1/3.7-2).

    ``A``/``C`` columns and ``A`` rows follow ``info.states``; ``B``/``D`` columns follow ``info.inputs``.
    ``x0`` and ``u0`` are the full operating point. Off an equilibrium ``f(x0, u0) != 0``: see
    :attr:`offset` and :meth:`augmented_B` (seed 002 eq. 4.24/4.25).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    info: LinearizationInfo = field(repr=False)

    @property
    def offset(self) -> np.ndarray:
        """Seed 002 eq. (4.24): f(x*, u*) - A x* - B u* over the selected states and inputs, so that
        xdot ~= A x + B u + offset in absolute (not perturbation) coordinates (notes M11). Off an
        equilibrium it carries f(x*, u*), which the perturbation model alone drops."""
        s, i = list(self.info.states), list(self.info.inputs)
        return self.info.f0[s] - self.A @ self.x0[s] - self.B @ self.u0[i]

    def augmented_B(self) -> np.ndarray:
        """Seed 002 eq. (4.25): [B, offset], the input matrix for the augmented input [u; 1] (TV-23)."""
        return np.column_stack([self.B, self.offset])


_EPS = float(np.finfo(float).eps)
_NOISE = 8.0  # round-off of f is taken as 8 eps |f| per evaluation


def _err(new: np.ndarray, old: np.ndarray, noise: np.ndarray, atol: float, zero_tol: float) -> float:
    """LINZE's convergence measure, max_i |new_i - old_i| / |new_i|, with two guards: a change within the
    round-off ``noise`` of the two estimates (from the function values and step) is not counted, and
    max(atol, zero_tol * max|new|) replaces |new_i| where that is larger (entries that are zero)."""
    floor = max(atol, zero_tol * float(np.max(np.abs(new), initial=0.0)))
    change = np.maximum(np.abs(new - old) - noise, 0.0)
    return float(np.max(change / np.maximum(np.abs(new), floor), initial=0.0))


class _Column:
    """Finite differences of the stacked model output along one variable ``j`` of z = [x; u]."""

    def __init__(self, evaluate: Callable[[np.ndarray, int], np.ndarray], z0: np.ndarray, j: int, F0: np.ndarray):
        self.evaluate, self.z0, self.j, self.F0 = evaluate, z0, j, F0
        self.cache: dict[float, np.ndarray] = {}
        self.min_step = 1024.0 * _EPS * abs(float(z0[j]))  # smaller steps are mostly rounding of z0 + h

    def F(self, offset: float) -> np.ndarray:
        if offset not in self.cache:
            z = self.z0.copy()
            z[self.j] = self.z0[self.j] + offset
            self.cache[offset] = self.evaluate(z, self.j)
        return self.cache[offset]

    def realised(self, offset: float) -> float:
        """The step actually taken after rounding z0 + offset."""
        return (self.z0[self.j] + offset) - self.z0[self.j]

    def central(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Central difference (3.7-3), its round-off level, and the forward and backward first-order slopes
        at step h."""
        fp, fm = self.F(h), self.F(-h)
        hp, hm = self.realised(h), -self.realised(-h)
        noise = _NOISE * _EPS * (np.abs(fp) + np.abs(fm)) / (hp + hm)
        return (fp - fm) / (hp + hm), noise, (fp - self.F0) / hp, (self.F0 - fm) / hm

    def one_sided(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """3-point one-sided derivative from offsets s and 2s (either sign), O(h^2) like the central one, and
        its round-off level."""
        a, b = self.realised(s), self.realised(2.0 * s)
        c0, c1, c2 = -(a + b) / (a * b), b / (a * (b - a)), -a / (b * (b - a))
        f1, f2 = self.F(s), self.F(2.0 * s)
        noise = _NOISE * _EPS * (abs(c0) * np.abs(self.F0) + abs(c1) * np.abs(f1) + abs(c2) * np.abs(f2))
        return c0 * self.F0 + c1 * f1 + c2 * f2, noise


class _Halving(NamedTuple):
    """The step-halving settings of :func:`linearize` (see its docstring), shared by every column."""

    tol: float
    atol: float
    zero_tol: float
    max_halvings: int
    richardson: bool


def _halve(
    estimate: Callable[[float], tuple[np.ndarray, ...]], h0: float, cfg: _Halving, min_step: float = 0.0
) -> tuple[np.ndarray, bool, float, int, float, list[tuple[np.ndarray, ...]]]:
    """LINZE's loop: halve the step until two successive estimates agree to ``cfg.tol``.

    ``estimate(h)`` returns (value, round-off level, ...) of an O(h^2) difference. With ``cfg.richardson``
    the estimates at h and 2h are combined into the 4-point formula (3.7-4), O(h^4), and two successive
    extrapolated values agreeing also count as converged. Returns (estimate, converged, last step,
    halvings, last relative change, all estimates). Halving stops early below ``min_step`` (round-off)."""
    history = [estimate(h0)]
    est, err, h, k = history[0][0], math.inf, h0, 0
    ext_prev: tuple[np.ndarray, np.ndarray] | None = None
    for k in range(1, cfg.max_halvings + 1):
        if h0 / 2.0**k < min_step:
            k -= 1
            break
        h = h0 / 2.0**k
        history.append(estimate(h))
        (new, n_new), (old, n_old) = history[-1][:2], history[-2][:2]
        err = _err(new, old, n_new + n_old, cfg.atol, cfg.zero_tol)
        est = new
        if cfg.richardson:
            est, n_est = new + (new - old) / 3.0, (4.0 * n_new + n_old) / 3.0
            if ext_prev is not None:
                err = min(err, _err(est, ext_prev[0], n_est + ext_prev[1], cfg.atol, cfg.zero_tol))
            ext_prev = (est, n_est)
        if err < cfg.tol:
            return est, True, h, k, err, history
    return est, False, h, k, err, history


def _one_sided_column(
    col: _Column, sign: float, h0: float, cfg: _Halving
) -> tuple[np.ndarray, bool, float, int, float]:
    """Halve a one-sided step until successive estimates agree: (estimate, converged, step, halvings, change)."""
    est, ok, h, k, err, _ = _halve(lambda h: col.one_sided(sign * h), h0, cfg, col.min_step)
    return est, ok, h, k, err


def _kink_rows(levels: list[tuple[np.ndarray, ...]], kink_tol: float, zero_tol: float) -> tuple[int, ...]:
    """Rows where the forward and backward slopes disagree by a jump that does not shrink under halving,
    while each slope is self-consistent (a kink or clamp at the point, not curvature: for a smooth f the
    gap is h f'' and halves with h)."""
    if len(levels) < 2:
        return ()
    (_, _, dp0, dm0), (_, _, dp1, dm1) = levels[-2], levels[-1]
    gap0, gap1 = np.abs(dp0 - dm0), np.abs(dp1 - dm1)
    scale = np.maximum(np.abs(dp1), np.abs(dm1))
    floor = zero_tol * float(np.max(scale, initial=0.0))
    jump = gap1 > kink_tol * np.maximum(scale, floor)
    steady = gap1 > 0.75 * gap0
    consistent = (np.abs(dp1 - dp0) <= 0.25 * gap1) & (np.abs(dm1 - dm0) <= 0.25 * gap1)
    return tuple(int(i) for i in np.flatnonzero(jump & steady & consistent))


def linearize(
    f: Dynamics,
    x0: ArrayLike,
    u0: ArrayLike,
    *,
    g: Dynamics | None = None,
    states: Sequence[int] | None = None,
    inputs: Sequence[int] | None = None,
    rel_step: float = 0.1,
    abs_step: float | ArrayLike = 0.1,
    tol: float = 1e-6,
    atol: float = 1e-12,
    zero_tol: float = 1e-9,
    max_halvings: int = 9,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    kink_side: Side = "forward",
    kink_tol: float = 1e-3,
    richardson: bool = True,
    warn: bool = True,
) -> LinearModel:
    """Numerical Jacobians A = df/dx, B = df/du (and C = dg/dx, D = dg/du) at (x0, u0), seed 003 §3.7.

    The book's ``LINZE`` (notes §1.7), column by column: the initial step of variable z_j is
    ``max(rel_step * |z_j|, abs_step)`` (the book takes 0.1 |z_j|, or 0.1 where z_j = 0; the max also
    keeps the step sensible for tiny nonzero z_j, and a per-variable ``abs_step`` sets the scale of
    variables far from unity). The central difference (3.7-3) is halved, at most ``max_halvings`` times
    (the book: 2^9), until two successive estimates of the whole column agree to ``tol`` relative
    (``max_i |a_ij - last_ij| / |a_ij|``, the book's test with tol = 1e-6). Two guards keep entries that
    are zero from blocking convergence: a change within the round-off level of the function values
    (8 eps |f| / h) does not count, and ``max(atol, zero_tol * max_i |a_ij|)`` replaces a smaller
    ``|a_ij|``. With ``richardson`` (default) the estimates at h and 2h are combined into the 4-point
    formula (3.7-4), O(h^4), which is returned, and two successive 4-point values agreeing to ``tol``
    also end the halving; ``richardson=False`` is the book's plain LINZE.

    One-sided differences (notes pitfall 8: a clamp or table breakpoint at the point breaks central
    differences) are used when

    * the initial central step would leave ``bounds`` (reason ``"bound"``): the side with room is used,
      with its step capped so that both one-sided points stay inside;
    * the forward and backward slopes disagree strongly while each is self-consistent under halving
      (reason ``"kink"``; the derivative does not exist, ``kink_side`` picks the side, the other side is
      tried if that one does not converge);
    * the central difference does not converge but a one-sided one does (``"central not converged"``).

    Parameters
    ----------
    f, g : the model ``f(x, u) -> xdot`` (n values) and optional outputs ``g(x, u) -> y``. Without ``g``,
        ``y`` is the selected states (C = I, D = 0).
    x0, u0 : the operating point, finite 1-D arrays (``u0`` may be empty).
    states, inputs : which states (rows and columns of A) and inputs (columns of B) to keep, in order, as
        the book's ``Jacob`` does; unselected variables are not perturbed (discrete inputs such as a
        gear switch must not be, seed 003 §3.7). Default: all.
    abs_step : a scalar, or one value per variable of z = [x; u].
    bounds : ``(lower, upper)``, each of length n + m over z = [x; u] (use -inf/inf for none), the closed
        box in which ``f`` and ``g`` may be evaluated; ``z0`` must lie inside it.
    kink_side, kink_tol : the side used at a kink, and how large the forward/backward disagreement must
        be, relative to the larger slope, to count as one.
    atol, zero_tol, richardson : see above.
    warn : emit a RuntimeWarning for columns that did not converge (they are also in ``info``).

    Returns
    -------
    LinearModel with ``info.columns`` reporting per column the scheme, why, and whether it converged.
    """
    x0 = _vector("x0", x0)
    u0 = _vector("u0", u0, allow_empty=True)
    n, m = x0.size, u0.size
    rel_step = positive("rel_step", rel_step, style="colon")
    tol = positive("tol", tol, below=1.0, style="colon")
    atol = positive("atol", atol, style="colon")
    zero_tol = positive("zero_tol", zero_tol, below=1.0, style="colon")
    kink_tol = positive("kink_tol", kink_tol, style="colon")
    _count("max_halvings", max_halvings)
    if kink_side not in ("forward", "backward"):
        raise ValueError(f"kink_side = {kink_side!r}: allowed: 'forward' or 'backward'")
    abs_steps = np.broadcast_to(np.asarray(abs_step, dtype=float), (n + m,)) if np.ndim(abs_step) == 0 else None
    if abs_steps is None:
        abs_steps = _vector("abs_step", abs_step)
        if abs_steps.shape != (n + m,):
            raise ValueError(
                f"abs_step has shape {abs_steps.shape}: allowed: a scalar or one value per variable of "
                f"[x0; u0], shape ({n + m},)"
            )
    if not np.all(np.isfinite(abs_steps) & (abs_steps > 0)):
        raise ValueError(f"abs_step = {abs_step!r}: allowed: finite numbers > 0")
    sel_x = _indices("states", states, n, f"x0 (n = {n})")
    sel_u = _indices("inputs", inputs, m, f"u0 (m = {m})")
    z0 = np.concatenate([x0, u0])
    if bounds is None:
        lower, upper = np.full(n + m, -np.inf), np.full(n + m, np.inf)
    else:
        try:
            lo_raw, hi_raw = bounds
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bounds = {bounds!r}: allowed: None or a pair (lower, upper)") from exc
        lower, upper = np.array(lo_raw, dtype=float), np.array(hi_raw, dtype=float)
        for name, b in (("bounds[0] (lower)", lower), ("bounds[1] (upper)", upper)):
            if b.shape != (n + m,) or np.any(np.isnan(b)):
                raise ValueError(
                    f"{name} has shape {b.shape}: allowed: shape ({n + m},), one bound per variable of "
                    f"[x0; u0], no NaN (use -inf/inf for none)"
                )
        outside = np.flatnonzero((z0 < lower) | (z0 > upper))
        if outside.size:
            k = int(outside[0])
            name = f"x0[{k}]" if k < n else f"u0[{k - n}]"
            raise ValueError(
                f"{name} = {float(z0[k])!r} lies outside bounds [{float(lower[k])!r}, {float(upper[k])!r}]: "
                "allowed: inside"
            )

    f0 = _call(f, "f", x0, u0, n, "the operating point (x0, u0)")
    y0 = None if g is None else _call(g, "g", x0, u0, None, "the operating point (x0, u0)")
    p = 0 if y0 is None else y0.size
    F0 = f0 if y0 is None else np.concatenate([f0, y0])
    nfev = [1]

    def evaluate(z: np.ndarray, j: int) -> np.ndarray:
        name = f"x[{j}]" if j < n else f"u[{j - n}]"
        where = f"the perturbed point {name} = {float(z[j])!r}"
        x, u = z[:n], z[n:]
        nfev[0] += 1
        hint = "; pass bounds= to keep the perturbations inside the model's domain"
        fx = _call(f, "f", x, u, n, where, hint)
        return fx if g is None else np.concatenate([fx, _call(g, "g", x, u, p, where, hint)])

    cfg = _Halving(tol, atol, zero_tol, int(max_halvings), richardson)
    columns: list[ColumnInfo] = []
    jac: list[np.ndarray] = []
    for j in [*sel_x, *(n + i for i in sel_u)]:
        est, info = _linearize_column(
            _Column(evaluate, z0, j, F0),
            j,
            n,
            h0=max(rel_step * abs(z0[j]), float(abs_steps[j])),
            room=(z0[j] - lower[j], upper[j] - z0[j]),
            cfg=cfg,
            kink_side=kink_side,
            kink_tol=kink_tol,
        )
        jac.append(est)
        columns.append(info)
        if warn and not info.converged:
            warnings.warn(
                f"linearize: column {info.variable}[{info.index}] did not converge "
                f"(relative change {info.rel_change:.3g} > tol {tol:g} after {info.halvings} halvings, "
                f"{info.scheme}); relax tol or move the operating point (seed 003 §3.7)",
                RuntimeWarning,
                stacklevel=2,
            )

    J = np.column_stack(jac) if jac else np.zeros((n + p, 0))
    nx = len(sel_x)
    rows = list(sel_x)
    A, B = J[:n][rows, :nx], J[:n][rows, nx:]
    if g is None:
        C, D = np.eye(nx), np.zeros((nx, len(sel_u)))
    else:
        C, D = J[n:, :nx], J[n:, nx:]
    summary = LinearizationInfo(
        columns=tuple(columns),
        f0=_readonly(f0),
        y0=None if y0 is None else _readonly(y0),
        states=sel_x,
        inputs=sel_u,
        nfev=nfev[0],
    )
    return LinearModel(
        A=_readonly(A), B=_readonly(B), C=_readonly(C), D=_readonly(D), x0=_readonly(x0), u0=_readonly(u0),
        info=summary,
    )


def _linearize_column(
    col: _Column,
    j: int,
    n: int,
    *,
    h0: float,
    room: tuple[float, float],
    cfg: _Halving,
    kink_side: Side,
    kink_tol: float,
) -> tuple[np.ndarray, ColumnInfo]:
    """One column of [A B; C D]: central with halving, one-sided at bounds and kinks (see linearize)."""
    variable: Literal["x", "u"] = "x" if j < n else "u"
    index = j if j < n else j - n

    def done(est, scheme, reason, converged, step, k, err, kinks=()):
        return est, ColumnInfo(variable, index, scheme, reason, bool(converged), float(step), int(k), float(err), kinks)

    room_lo, room_hi = room
    if h0 > min(room_lo, room_hi):  # the central stencil would leave the bounds: one-sided into the room
        sign = 1.0 if room_hi >= room_lo else -1.0
        space = max(room_lo, room_hi)
        if not space > 0.0:
            raise ValueError(
                f"bounds pin {variable}[{index}] (lower == upper == {float(col.z0[j])!r}): nothing to perturb; "
                f"allowed: lower < upper, or leave it out of states/inputs"
            )
        h = min(h0, space / 2.0)
        est, ok, step, k, err = _one_sided_column(col, sign, h, cfg)
        return done(est, "forward" if sign > 0 else "backward", "bound", ok, step, k, err)

    # Central differences with halving (LINZE), keeping the one-sided slopes for the kink test.
    est, ok, h, k, err, levels = _halve(col.central, h0, cfg, col.min_step)
    kinks = _kink_rows(levels, kink_tol, cfg.zero_tol)
    if ok and not kinks:
        return done(est, "central", "smooth", True, h, k, err)

    # A kink at the point, or no convergence: try the one-sided differences (preferred side first).
    reason = "kink" if kinks else "central not converged"
    signs = (1.0, -1.0) if kink_side == "forward" else (-1.0, 1.0)
    tried = []
    for sign in signs:
        h_side = min(h0, (room_hi if sign > 0 else room_lo) / 2.0)
        one, one_ok, step, kk, one_err = _one_sided_column(col, sign, h_side, cfg)
        scheme = "forward" if sign > 0 else "backward"
        if one_ok:
            return done(one, scheme, reason, True, step, kk, one_err, kinks)
        tried.append((one, scheme, step, kk, one_err))
    if kinks:  # report the preferred side, not converged
        one, scheme, step, kk, one_err = tried[0]
        return done(one, scheme, reason, False, step, kk, one_err, kinks)
    return done(est, "central", reason, False, h, k, err)


# --------------------------------------------------------------------------------------------------
# Trim (seed 003 §3.6, notes §1.6 and pitfall 9)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrimResult:
    """A trimmed operating point (seed 003 §3.6).

    ``residual`` is ``xdot[targets] - target values`` (unweighted), ``cost`` the book's weighted sum of
    squares ``sum w_k residual_k^2``, ``success`` whether ``cost <= cost_tol``. ``method`` is the solver
    that produced this point (``"least_squares"`` or ``"nelder-mead"``), ``iterations`` its iterations
    (Jacobian evaluations for least squares, simplex iterations over all restarts for Nelder-Mead),
    ``nfev`` all model evaluations of the call, ``message`` a short account of what happened.
    """

    x: np.ndarray
    u: np.ndarray
    xdot: np.ndarray
    residual: np.ndarray
    cost: float
    success: bool
    method: str
    iterations: int
    nfev: int
    message: str
    targets: tuple[int, ...]


def trim(
    f: Dynamics,
    x_guess: ArrayLike,
    u_guess: ArrayLike,
    *,
    free_x: Sequence[int],
    free_u: Sequence[int],
    targets: Sequence[int] | Mapping[int, float] | None = None,
    weights: ArrayLike | None = None,
    assign: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    cost_tol: float = 1e-10,
    method: Literal["auto", "least_squares", "nelder-mead"] = "auto",
    max_nfev: int | None = None,
    nm_maxiter: int = 1000,
    nm_restarts: int = 10,
) -> TrimResult:
    """Find (x, u) that make the selected derivatives zero, or equal to given targets (seed 003 §3.6).

    The book's trim (Fig. 3.6-1, notes §1.6): the free variables s = [x[free_x], u[free_u]] (controls
    and the states that are solved for) are adjusted to minimise the weighted sum of squares of the
    derivatives that must vanish; every other variable is fixed at its guess, or set by ``assign``. Here
    ``scipy.optimize.least_squares`` works on the weighted residual vector; when it fails to converge
    (its cost stays above ``cost_tol``, or the model returns non-finite values) the Nelder-Mead simplex takes over
    from the better point, restarted (simplex re-initialised) every ``nm_maxiter`` iterations as the book
    advises, up to ``nm_restarts`` times (notes pitfall 9).

    Parameters
    ----------
    free_x, free_u : indices of the states and inputs that the solver varies (either may be empty).
    targets : the derivatives to trim: a sequence of indices into xdot (each driven to 0), or a mapping
        index -> target value. Default: every derivative to 0.
    weights : one positive weight per target (the book's 3-DoF cost uses 1, 100, 10; "uncritical").
    assign : ``assign(x, u) -> (x, u)`` applied to every candidate before ``f``: the book's constraints
        (``theta = alpha + gamma``, ROC/turn coordination) and the algebraic equilibrium of extra dynamic
        states (engine ``POW = TGEAR(THTL)``, servo position = command).
    bounds : ``(lower, upper)`` on the free vector s, each of length ``len(free_x) + len(free_u)``.
    cost_tol : success threshold on the cost; the book: "cost <= 1e-10 is always reachable".
    method : ``"auto"`` (least squares, then Nelder-Mead), or one solver only.
    max_nfev : evaluation budget of least squares (scipy's default when None).
    """
    x_guess = _vector("x_guess", x_guess)
    u_guess = _vector("u_guess", u_guess, allow_empty=True)
    n, m = x_guess.size, u_guess.size
    fx = _indices("free_x", free_x, n, f"x_guess (n = {n})")
    fu = _indices("free_u", free_u, m, f"u_guess (m = {m})")
    nfree = len(fx) + len(fu)
    if nfree == 0:
        raise ValueError("free_x = [] and free_u = []: nothing to trim; allowed: at least one free index")
    cost_tol = positive("cost_tol", cost_tol, style="colon")
    if method not in ("auto", "least_squares", "nelder-mead"):
        raise ValueError(f"method = {method!r}: allowed: 'auto', 'least_squares' or 'nelder-mead'")
    _count("nm_maxiter", nm_maxiter)
    _count("nm_restarts", nm_restarts)
    if max_nfev is not None:
        _count("max_nfev", max_nfev, extra="None or ")

    if targets is None:
        idx, goal = tuple(range(n)), np.zeros(n)
    elif isinstance(targets, Mapping):
        idx = _indices("targets", list(targets.keys()), n, f"xdot (n = {n})")
        goal = _vector("targets (values)", [targets[i] for i in targets.keys()])
    else:
        idx = _indices("targets", targets, n, f"xdot (n = {n})")
        goal = np.zeros(len(idx))
    if not idx:
        raise ValueError("targets is empty: allowed: at least one index into xdot")
    if weights is None:
        w = np.ones(len(idx))
    else:
        w = _vector("weights", weights)
        if w.shape != (len(idx),) or np.any(w <= 0):
            raise ValueError(
                f"weights = {w.tolist()}: allowed: {len(idx)} positive numbers, one per target {list(idx)}"
            )
    sqrt_w = np.sqrt(w)

    if bounds is None:
        lb, ub = np.full(nfree, -np.inf), np.full(nfree, np.inf)
    else:
        try:
            lb, ub = (np.array(b, dtype=float) for b in bounds)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"bounds = {bounds!r}: allowed: None or a pair (lower, upper)") from exc
        if lb.shape != (nfree,) or ub.shape != (nfree,) or np.any(np.isnan(lb)) or np.any(np.isnan(ub)):
            raise ValueError(
                f"bounds have shapes {lb.shape}, {ub.shape}: allowed: ({nfree},) each, one per free variable "
                f"[x[{list(fx)}], u[{list(fu)}]], no NaN"
            )
        if np.any(lb >= ub):
            raise ValueError(f"bounds: lower {lb.tolist()} must be < upper {ub.tolist()} everywhere")

    fx_l, fu_l = list(fx), list(fu)
    nfev = [0]

    def point(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, u = x_guess.copy(), u_guess.copy()
        x[fx_l], u[fu_l] = s[: len(fx)], s[len(fx) :]
        if assign is not None:
            x, u = assign(x, u)
            x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
            if x.shape != (n,) or u.shape != (m,):
                raise ValueError(
                    f"assign(x, u) returned shapes {x.shape}, {u.shape}: allowed: ({n},) and ({m},), the shapes given"
                )
        return x, u

    def xdot_at(s: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, u = point(s)
        nfev[0] += 1
        return x, u, _call(f, "f", x, u, n, where)

    s0 = np.concatenate([x_guess[fx_l], u_guess[fu_l]])
    x_start, _ = point(s0)
    if not np.all(np.isfinite(x_start)):
        raise ValueError(f"assign(x, u) at the guess returned non-finite x = {x_start.tolist()}: allowed: finite")
    if np.any((s0 < lb) | (s0 > ub)):
        raise ValueError(f"the guess s0 = {s0.tolist()} lies outside bounds {lb.tolist()}..{ub.tolist()}")
    xdot_at(s0, "the guess (x_guess, u_guess)")  # raises on bad shape or non-finite output

    def residual(s: np.ndarray) -> np.ndarray:
        _, _, xd = xdot_at(np.asarray(s, dtype=float), "a trial point")
        return sqrt_w * (xd[list(idx)] - goal)

    def cost(s: np.ndarray) -> float:
        try:
            r = residual(s)
        except _NonFiniteOutput:
            return math.inf
        return float(r @ r)

    best_s, best_cost = s0, cost(s0)
    solver, iterations, notes = "none", 0, []

    if method in ("auto", "least_squares"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = scipy.optimize.least_squares(
                    residual,
                    s0,
                    bounds=(lb, ub),
                    x_scale="jac",
                    xtol=1e-15,
                    ftol=1e-15,
                    gtol=1e-15,
                    max_nfev=max_nfev,
                    method="trf",
                )
            c = float(res.fun @ res.fun)
            notes.append(f"least_squares: status {res.status}, cost {c:.3g}")
            if c <= best_cost:
                best_s, best_cost, solver, iterations = res.x, c, "least_squares", int(res.njev or 0)
            ls_ok = c <= cost_tol
        except _NonFiniteOutput as exc:
            notes.append(f"least_squares: stopped at a non-finite model output ({exc})")
            ls_ok = False
        if ls_ok or method == "least_squares":
            return _trim_result(point, f, best_s, idx, goal, w, best_cost, cost_tol, solver, iterations, nfev, notes)

    s = best_s
    nm_iters = 0
    nm_bounds = None if bounds is None else list(zip(lb, ub, strict=True))
    for _ in range(nm_restarts):
        res = scipy.optimize.minimize(
            cost,
            s,
            method="Nelder-Mead",
            bounds=nm_bounds,
            options={"maxiter": nm_maxiter, "xatol": 1e-12, "fatol": cost_tol * 1e-6, "adaptive": nfree > 3},
        )
        nm_iters += int(res.nit)
        s = res.x
        if float(res.fun) <= best_cost:
            best_s, best_cost, solver = res.x, float(res.fun), "nelder-mead"
        if best_cost <= cost_tol:
            break
    if solver == "nelder-mead":
        iterations = nm_iters
    notes.append(f"nelder-mead: {nm_iters} iterations, cost {best_cost:.3g}")
    return _trim_result(point, f, best_s, idx, goal, w, best_cost, cost_tol, solver, iterations, nfev, notes)


def _trim_result(point, f, s, idx, goal, w, cost, cost_tol, solver, iterations, nfev, notes) -> TrimResult:
    x, u = point(np.asarray(s, dtype=float))
    xdot = _call(f, "f", x, u, x.size, "the trimmed point")
    nfev[0] += 1
    r = xdot[list(idx)] - goal
    c = float(np.sum(w * r * r))
    return TrimResult(
        x=_readonly(x),
        u=_readonly(u),
        xdot=_readonly(xdot),
        residual=_readonly(r),
        cost=c,
        success=bool(c <= cost_tol),
        method=solver,
        iterations=int(iterations),
        nfev=int(nfev[0]),
        message="; ".join(notes),
        targets=tuple(idx),
    )


# --------------------------------------------------------------------------------------------------
# Linear tools
# --------------------------------------------------------------------------------------------------


def _square(name: str, A: ArrayLike) -> np.ndarray:
    a = np.array(A, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise ValueError(f"{name} has shape {a.shape}: allowed: a square (n, n) matrix, n >= 1")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has non-finite entries: allowed: finite values only")
    return a


def discretize_zoh(A: ArrayLike, B: ArrayLike, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation, seed 003 eq. (3.2-10/11) (notes §1.2):
    x(k+1) = e^{A dt} x(k) + Q(dt) B u(k).

    ``scipy.signal.cont2discrete`` with ``method="zoh"``: the matrix exponential of [[A, B], [0, 0]] dt
    (Van Loan's block trick; valid for singular A).

    Parameters
    ----------
    A : (n, n) state matrix (1/s).
    B : (n, m) input matrix.
    dt : sample period (s), > 0.

    Returns
    -------
    (Ad, Bd): the (n, n) and (n, m) discrete-time matrices.
    """
    # scipy.signal is imported here, not at the top: it costs most of a second and only this needs it
    from scipy.signal import cont2discrete

    a = _square("A", A)
    b = np.array(B, dtype=float)
    n = a.shape[0]
    if b.ndim != 2 or b.shape[0] != n:
        raise ValueError(f"B has shape {b.shape}, A has shape {a.shape}: allowed: B of shape ({n}, m)")
    if not np.all(np.isfinite(b)):
        raise ValueError("B has non-finite entries: allowed: finite values only")
    dt = positive("dt", dt, style="colon")
    ad, bd, *_ = cont2discrete((a, b, np.zeros((0, n)), np.zeros((0, b.shape[1]))), dt, method="zoh")
    return ad, bd


def poles(A: ArrayLike) -> np.ndarray:
    """Eigenvalues of A (the poles shared by every transfer function, seed 003 §3.3), sorted by real part,
    then imaginary part."""
    ev = np.linalg.eigvals(_square("A", A))
    scale = max(1.0, float(np.max(np.abs(ev), initial=0.0)))
    real = np.round(ev.real / scale, 10)  # equal real parts up to round-off sort by imaginary part
    return ev[np.lexsort((ev.imag, real))]
