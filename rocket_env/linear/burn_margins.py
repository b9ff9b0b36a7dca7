"""Stability margins along the whole burn: a dense check, fast enough for a tuner's inner loop.

The rocket's plant changes through the burn (thrust, speed, mass), so a margin stated "along the
burn" must be checked densely, and where the motor changes fastest. This module samples the powered
flight (:func:`burn_check_times`), builds the linear models there once per rocket
(:func:`burn_plant`, with what makes a candidate cheap to evaluate), and gives the margins of a PID
(:func:`pid_burn_margins`) or of observer-based state feedback (:func:`state_feedback_burn_margins`)
at every check time, with the minima and where they occur (:class:`BurnMargins`).

The loops are those of :mod:`rocket_env.linear.loops` (broken at the plant input, the actuator
command; negative unity feedback) and the margins mean what :func:`rocket_env.linear.margins.loop_margins`
means by them:

* ``stable``: every closed-loop eigenvalue strictly inside the unit circle (|z| < 1 - 1e-9);
* gain margins: the interval (k_low, k_high) of loop-gain multipliers k around 1 for which k·L is
  stable; ``gain_margin_db`` = 20 log10 k_high (inf: none), ``gain_margin_lower_db`` = 20 log10 k_low
  (-inf: k → 0 stays stable; below 0 dB for an open-loop-unstable plant: how far the loop gain may
  fall). The ends are the multipliers -1/L at which the Nyquist curve meets the negative real axis
  (phase crossovers, and ω = 0 or π/T where L is real there): a closed-loop eigenvalue can reach the
  unit circle only at those k, so the stable interval ends at the nearest one on each side;
* phase and delay margins from every gain crossover |L| = 1 (the minimum of 180° - |∠L| and of
  ((∠L + 180°) mod 360°)/ω_c), ``crossover_hz`` that of the smallest phase margin; inf when there is
  no crossover; NaN margins where the closed loop is unstable.

How it is fast: the plant's frequency response on a fixed log grid of the unit circle
(:data:`GRID_POINTS_PER_DECADE` a decade from :data:`GRID_LOW_RAD_S` to π/T) is computed once per rocket,
and so is its pole-residue form (from an eigendecomposition of Ad), which evaluates it anywhere in
O(n). A PID's response is then a weighted sum of four cached arrays; a state-feedback compensator's
comes from its own eigendecomposition at each time. Grid intervals where L turns by more than π/8 or
changes by more than 0.35 in log magnitude are subdivided (as ``loop_margins`` refines its grid), the
crossings are bracketed by sign changes and solved by the Illinois method in log ω, and the
closed-loop eigenvalues are taken in one batched call. Each gain-interval end is confirmed by the
closed-loop eigenvalues just inside it (k·(1 ∓ 1e-4); 2 or 1/2 where there is no end); where that
check fails (a crossing the grid missed), that time is handed to ``loop_margins`` on the
python-control loop of :mod:`~rocket_env.linear.loops`, and ``BurnMargins.fallback`` says so.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from rocket_env.config import Rocket
from rocket_env.flight_computer.controllers import THRUST_FLOOR_N, SeedPID, StateFeedbackController
from rocket_env.jsonio import JsonFields
from rocket_env.linear.loops import pid_loop, state_feedback_loop
from rocket_env.linear.margins import Margins, loop_margins
from rocket_env.linear.rocket_model import RocketLinearModel, linear_model, nominal_model
from rocket_env.physics.model import RocketModel
from rocket_env.validate import error

__all__ = [
    "DEFAULT_SPACING_S",
    "GRID_LOW_RAD_S",
    "GRID_POINTS_PER_DECADE",
    "TAIL_OFF_SLOPE_FRACTION",
    "BurnCheckTimes",
    "BurnMargins",
    "BurnPlant",
    "burn_check_times",
    "burn_plant",
    "pid_burn_margins",
    "state_feedback_burn_margins",
]

DEFAULT_SPACING_S = 0.025  # the largest gap between check times (s)
TAIL_OFF_SLOPE_FRACTION = 0.1  # tail-off: the final run of thrust segments falling at >= this x the steepest fall
GRID_LOW_RAD_S = 1e-6  # lowest frequency of the cached grid (rad/s): below every plant and controller feature
GRID_POINTS_PER_DECADE = 40

_STABLE_TOL = 1e-9  # |z| < 1 - this: strictly stable (loop_margins' boundary tolerance)
_END_CHECK = 1e-4  # the gain-interval ends are confirmed at k (1 -+ this)
_TURN_RAD = math.pi / 8  # grid intervals over which L turns more than this ...
_LOG_STEP = 0.35  # ... or changes more than this in log|L| are subdivided
_SUBDIVIDE = 8
_SUBDIVIDE_ROUNDS = 4
_REAL_TOL = 1e-6  # L(1), L(-1) count as real (a gain candidate) when |Im L| <= this |L|
_MODAL_RTOL = 1e-7  # a time whose pole-residue form is off by more than this is evaluated by solving


# --------------------------------------------------------------------------------------------------
# Check times
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BurnCheckTimes(JsonFields):
    """The times of the dense margin check (s since launch), all at controller ticks (the linear
    models are taken there, as the flight computer acts there), sorted: a regular grid every
    ``spacing_s`` from ``start_s`` to ``end_s`` plus the special times, each the tick nearest to its
    thrust-curve feature inside [start_s, end_s] (see :func:`burn_check_times`)."""

    t_s: np.ndarray
    start_s: float  # first tick with the rocket free (off the pad and the rail)
    end_s: float  # last tick before the tail-off starts (or before burnout, through_tail_off=True)
    spacing_s: float  # the regular grid's spacing: a whole number of controller periods <= the asked spacing
    thrust_peak_s: float
    steepest_thrust_change_s: float
    tail_off_start_s: float
    through_tail_off: bool


def _motor_features(rocket: Rocket, window: tuple[float, float] | None) -> tuple[float, float, float]:
    """(thrust peak, steepest change, tail-off start) in s since launch, from the thrust table.

    The steepest change is the midpoint of the table segment of largest |dT/dt| (the curve is linear
    in between), searched over the part of the table inside ``window`` when given."""
    mc = rocket.motor
    t = np.asarray(mc.motor.time_s, dtype=float) + mc.ignition_delay_s
    f = np.asarray(mc.motor.thrust_n, dtype=float) * mc.thrust_scale
    peak = float(t[int(np.argmax(f))])
    slope = np.diff(f) / np.diff(t)
    # tail-off: the final run of falling segments; within it, the last stretch falling at least
    # TAIL_OFF_SLOPE_FRACTION x its steepest fall (a sustain phase falls at about 1 % of that)
    i = slope.shape[0]
    while i > 0 and slope[i - 1] < 0.0:
        i -= 1
    if i == slope.shape[0]:
        tail = float(t[-1])  # the table does not fall at its end: no tail-off before burnout
    else:
        steep = float(np.max(-slope[i:]))
        j = slope.shape[0]
        while j > i and -slope[j - 1] >= TAIL_OFF_SLOPE_FRACTION * steep:
            j -= 1
        tail = float(t[j])
    lo, hi = (t[:-1], t[1:]) if window is None else (np.maximum(t[:-1], window[0]), np.minimum(t[1:], window[1]))
    inside = hi > lo
    if not np.any(inside):
        steepest = 0.5 * float(lo[0] + hi[0]) if window is None else 0.5 * (window[0] + window[1])
    else:
        k = int(np.argmax(np.where(inside, np.abs(slope), -np.inf)))
        steepest = 0.5 * float(lo[k] + hi[k])
    return peak, steepest, tail


def burn_check_times(rocket: Rocket | RocketModel, spacing_s: float = DEFAULT_SPACING_S, *,
                     through_tail_off: bool = False) -> BurnCheckTimes:
    """Times covering the powered flight, for the dense margin check.

    Where it starts: the first controller tick at which the rocket is free, i.e. off the pad (held
    until the thrust exceeds the weight, S0-RUN-1) and off the rail, from the nominal flight's
    events. Before that the pad or rail holds the attitude and no attitude loop exists; at that tick
    the airspeed is still near zero, so the aerodynamic terms vanish and the model is the
    thrust-vectored rigid body that flies.

    Where it ends: the last tick at or before the start of the motor's tail-off. Through the
    tail-off the thrust, and with it the control authority, falls to zero within tens of ms (the
    F15: 13 N to 0 in 68 ms, a fraction of the loop's crossover period), so a frozen-time linear
    model no longer describes the loop, and after burnout a TVC rocket has no control at all.
    ``through_tail_off=True`` runs on to the last tick before burnout instead (there a PID without
    the torque controller loses stability as the thrust falls).

    Special times, found from the motor's thrust table (seconds since ignition, shifted by the
    ignition delay), each snapped to the nearest tick inside the window:

    * thrust peak: the table point of largest thrust;
    * steepest thrust change: the midpoint of the table segment of largest |dT/dt| within the window
      (the table is linear in between);
    * start of tail-off: the final run of falling table segments that ends at burnout is taken; the
      tail-off is its last stretch of segments falling at least ``TAIL_OFF_SLOPE_FRACTION`` (10 %)
      times the steepest fall of that run, and starts at that stretch's first point (the F15: 3.382 s,
      where 13.0 N falls to 0 in 68 ms after a sustain phase falling at 1.2 N/s). A table that does
      not fall at its end has its tail-off start at burnout.

    Parameters
    ----------
    rocket : a Rocket or its :func:`~rocket_env.linear.rocket_model.nominal_model`.
    spacing_s : the largest gap between check times (s); the regular grid steps a whole number of
        controller periods, at most this (at least one period: ``spacing_s`` must be >= it).
    through_tail_off : end before burnout instead of at the tail-off start (see above).

    Returns
    -------
    BurnCheckTimes
    """
    from rocket_env.sim import simulate

    model = nominal_model(rocket)
    nom = model.rocket
    dt = nom.simulation.controller_dt_s
    number = isinstance(spacing_s, int | float) and not isinstance(spacing_s, bool)
    if not (number and math.isfinite(spacing_s) and spacing_s >= dt * (1 - 1e-9)):
        raise error("spacing_s", spacing_s, f"a time >= the controller period {dt:g} s (the models are taken at "
                    "controller ticks)", style="colon")
    mc = nom.motor
    burnout = mc.burnout_s
    flight = simulate(model, SeedPID.for_rocket(nom), duration_s=burnout)
    ev = flight.event_times()
    if "liftoff" not in ev:
        raise ValueError(f"{nom.name}: the rocket does not lift off during the burn (thrust below weight); "
                         "no attitude loop to check")
    free = max(ev["liftoff"], ev.get("rail_exit", 0.0))
    k0 = int(math.ceil(free / dt - 1e-9))
    k_burnout = int(math.ceil(burnout / dt - 1e-9)) - 1  # the last tick strictly before burnout
    _, _, tail = _motor_features(nom, None)
    k_tail = int(math.floor(tail / dt + 1e-9))
    k1 = k_burnout if through_tail_off else min(k_tail, k_burnout)
    if k1 <= k0:
        raise ValueError(f"{nom.name}: the powered flight after liftoff ({k0 * dt:g} s) ends at {k1 * dt:g} s: "
                         "no check times")
    peak, steepest, tail = _motor_features(nom, (k0 * dt, k1 * dt))

    def tick(t: float) -> int:
        return int(min(max(round(t / dt), k0), k1))

    step = max(1, int(math.floor(spacing_s / dt + 1e-9)))
    ticks = set(range(k0, k1 + 1, step)) | {k1, tick(peak), tick(steepest), tick(tail)}
    t_s = np.array(sorted(ticks), dtype=float) * dt
    t_s.flags.writeable = False
    return BurnCheckTimes(t_s=t_s, start_s=k0 * dt, end_s=k1 * dt, spacing_s=step * dt, thrust_peak_s=tick(peak) * dt,
                          steepest_thrust_change_s=tick(steepest) * dt, tail_off_start_s=tick(tail) * dt,
                          through_tail_off=bool(through_tail_off))


# --------------------------------------------------------------------------------------------------
# State spaces in pole-residue form
# --------------------------------------------------------------------------------------------------


class _Modal(NamedTuple):
    """Stacked discrete state spaces (one per time) with their pole-residue form:
    G(z) = D + sum_i R_i / (z - p_i); ``exact`` marks the times evaluated by solving instead."""

    a: np.ndarray  # (m, n, n)
    b: np.ndarray  # (m, n, q)
    c: np.ndarray  # (m, p, n)
    d: np.ndarray  # (m, p, q)
    poles: np.ndarray  # (m, n) complex
    res: np.ndarray  # (m, n, p * q) complex
    exact: np.ndarray  # (m,) bool


def _modal(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> _Modal:
    m, n = a.shape[0], a.shape[1]
    p, q = c.shape[1], b.shape[2]
    lam, v = np.linalg.eig(a)
    with np.errstate(all="ignore"):
        vib = np.linalg.solve(v, b.astype(complex))  # (m, n, q)
    cv = c @ v  # (m, p, n)
    res = (cv[:, :, None, :] * np.swapaxes(vib, 1, 2)[:, None, :, :]).reshape(m, p * q, n).transpose(0, 2, 1)
    mod = _Modal(a, b, c, d, lam, res, np.zeros(m, dtype=bool))
    # check the modal form against solving at a few points of the unit circle
    zs = np.exp(1j * np.array([1e-3, 0.1, 0.7, 2.0, 3.0]))
    kk = np.repeat(np.arange(m), zs.size)
    zz = np.tile(zs, m)
    fast = _eval(mod, kk, zz)
    slow = _solve(mod, kk, zz)
    err = np.abs(fast - slow).max(axis=(1, 2)) / np.maximum(np.abs(slow).max(axis=(1, 2)), 1e-300)
    bad = ~(err <= _MODAL_RTOL)
    exact = np.zeros(m, dtype=bool)
    np.logical_or.at(exact, kk, bad)
    return mod._replace(exact=exact)


def _solve(mod: _Modal, kk: np.ndarray, z: np.ndarray) -> np.ndarray:
    """G(z) (M, p, q) by solving (zI - A) x = B at each point."""
    n = mod.a.shape[1]
    m_ = z[:, None, None] * np.eye(n) - mod.a[kk]
    with np.errstate(all="ignore"):
        x = np.linalg.solve(m_, mod.b[kk].astype(complex))
    return mod.c[kk] @ x + mod.d[kk]


def _eval(mod: _Modal, kk: np.ndarray, z: np.ndarray) -> np.ndarray:
    """G(z) (M, p, q) at the points z (M,) of the times kk (M,)."""
    p, q = mod.c.shape[1], mod.b.shape[2]
    with np.errstate(all="ignore"):
        inv = 1.0 / (z[:, None] - mod.poles[kk])  # (M, n)
    out = np.einsum("mn,mnk->mk", inv, mod.res[kk]).reshape(-1, p, q) + mod.d[kk]
    if np.any(mod.exact):
        sel = np.flatnonzero(mod.exact[kk])
        if sel.size:
            out[sel] = _solve(mod, kk[sel], z[sel])
    return out


def _grid_eval(mod: _Modal, z: np.ndarray) -> np.ndarray:
    """G on one grid z (J,) at every time: (m, J, p * q)."""
    m = mod.a.shape[0]
    with np.errstate(all="ignore"):
        inv = 1.0 / (z[None, :, None] - mod.poles[:, None, :])  # (m, J, n)
    out = inv @ mod.res + mod.d.reshape(m, 1, -1)
    for k in np.flatnonzero(mod.exact):
        kk = np.full(z.shape, k)
        out[k] = _solve(mod, kk, z).reshape(z.shape[0], -1)
    return out


# --------------------------------------------------------------------------------------------------
# The plant along the burn
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BurnPlant:
    """The rocket's discrete linear models (servo latch delay included unless built without) at every
    check time, with their frequency responses cached for :func:`pid_burn_margins` and
    :func:`state_feedback_burn_margins`. Built by :func:`burn_plant`; arrays are read-only."""

    rocket_name: str
    times: BurnCheckTimes
    models: tuple[RocketLinearModel, ...]
    dt_s: float  # the controller period
    thrust_n: np.ndarray  # (K,) thrust at each time (the torque controller's T)
    omega_rad_s: np.ndarray  # (J,) the frequency grid, GRID_LOW_RAD_S .. pi/dt
    response: np.ndarray  # (K, J, 2) plant response command -> (theta, Q) on the grid
    pid_basis: np.ndarray  # (4, K, J) P_theta, I(z) P_theta, D(z) P_theta, P_Q (the PID's terms)
    modal: _Modal  # the plant's stacked (Ad, Bd, C, D) and pole-residue form
    build_s: float  # wall time the build took (s)

    @property
    def t_s(self) -> np.ndarray:
        return self.times.t_s

    @property
    def n_states(self) -> int:
        return int(self.modal.a.shape[1])


PLANT_CACHE_SIZE = 8  # rocket designs (x settings) whose plants are kept


def burn_plant(rocket: Rocket | RocketModel, spacing_s: float = DEFAULT_SPACING_S, *,
               through_tail_off: bool = False, servo_delay: bool = True) -> BurnPlant:
    """The plant cache for the dense check: :func:`burn_check_times` (``spacing_s``,
    ``through_tail_off``), the linear model at each (with the servo latch's hold delay, as the tuners
    use, unless ``servo_delay=False``), the ZOH discretisation at the controller period, the
    pole-residue form and the response on the frequency grid. Built once per rocket and settings
    (1-2 s for the default rocket's 165 times on the 2-core machine: a nominal flight and a
    linearisation per time) and kept (least recently used out beyond ``PLANT_CACHE_SIZE``): the
    tuners and the bench evaluate many controllers on it, and its arrays are read-only."""
    nominal = nominal_model(rocket).rocket  # the key: a Rocket is a frozen, hashable value
    return _cached_plant(nominal, float(spacing_s), bool(through_tail_off), bool(servo_delay))


@functools.lru_cache(maxsize=PLANT_CACHE_SIZE)
def _cached_plant(nominal: Rocket, spacing_s: float, through_tail_off: bool, servo_delay: bool) -> BurnPlant:
    t_start = time.perf_counter()
    model = nominal_model(nominal)
    times = burn_check_times(model, spacing_s, through_tail_off=through_tail_off)
    models = tuple(linear_model(model, float(t), servo_delay=servo_delay) for t in times.t_s)
    dt = float(model.rocket.simulation.controller_dt_s)
    disc = [lm.discrete() for lm in models]
    ad = np.stack([d[0] for d in disc])
    bd = np.stack([d[1] for d in disc])
    c = np.stack([d[2] for d in disc])
    d = np.stack([d[3] for d in disc])
    mod = _modal(ad, bd, c, d)
    w_top = math.pi / dt
    n_pts = int(math.ceil(GRID_POINTS_PER_DECADE * math.log10(w_top / GRID_LOW_RAD_S))) + 1
    omega = np.logspace(math.log10(GRID_LOW_RAD_S), math.log10(w_top), n_pts)
    omega[-1] = w_top
    z = np.exp(1j * omega * dt)
    resp = _grid_eval(mod, z)  # (K, J, 2)
    integ = 0.5 * dt * (z + 1.0) / (z - 1.0)
    deriv = (z - 1.0) / (dt * z)
    basis = np.stack([resp[..., 0], integ * resp[..., 0], deriv * resp[..., 0], resp[..., 1]])
    thrust = np.array([lm.point.thrust_n for lm in models])
    for arr in (omega, resp, basis, thrust, *mod[:6], mod.exact):
        arr.flags.writeable = False
    return BurnPlant(rocket_name=model.rocket.name, times=times, models=models, dt_s=dt, thrust_n=thrust,
                     omega_rad_s=omega, response=resp, pid_basis=basis, modal=mod,
                     build_s=time.perf_counter() - t_start)


# --------------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class BurnMargins(JsonFields):
    """Margins of one controller's loop at every check time (module docstring), with the minima.

    Per-time arrays (K,): ``t_s`` (s since launch), ``stable``, ``phase_margin_deg``,
    ``gain_margin_db`` (upper), ``gain_margin_lower_db``, ``delay_margin_s``, ``crossover_hz`` (of the
    smallest phase margin) and ``fallback`` (True where the fast path handed the time to
    ``loop_margins``). Unstable times have NaN margins.

    Summary, over the stable times (NaN, and NaN times, when there is none): ``all_stable``; the
    smallest phase margin, upper gain margin and delay margin with their times; the worst lower gain
    margin (the one closest to 0 dB: the largest, -inf when no time has one) with its time;
    ``unstable_t_s`` lists the unstable times. A minimum that is inf everywhere (no crossover, no
    gain limit) has a NaN time. ``as_dict()`` is JSON-safe (+-inf as "inf"/"-inf", NaN as None)."""

    t_s: np.ndarray
    stable: np.ndarray
    phase_margin_deg: np.ndarray
    gain_margin_db: np.ndarray
    gain_margin_lower_db: np.ndarray
    delay_margin_s: np.ndarray
    crossover_hz: np.ndarray
    fallback: np.ndarray
    all_stable: bool
    unstable_t_s: np.ndarray
    min_phase_margin_deg: float
    min_phase_margin_t_s: float
    min_gain_margin_db: float
    min_gain_margin_t_s: float
    worst_lower_gain_margin_db: float
    worst_lower_gain_margin_t_s: float
    min_delay_margin_s: float
    min_delay_margin_t_s: float

    def at(self, t_s: float) -> dict[str, Any]:
        """The margins at the check time nearest ``t_s`` (s), as a dict of numbers."""
        i = int(np.argmin(np.abs(self.t_s - t_s)))
        flags = ("stable", "fallback")
        return {name: (bool if name in flags else float)(getattr(self, name)[i])
                for name in ("t_s", "stable", "phase_margin_deg", "gain_margin_db", "gain_margin_lower_db",
                             "delay_margin_s", "crossover_hz", "fallback")}

    @classmethod
    def from_arrays(cls, t_s: np.ndarray, stable: np.ndarray, pm: np.ndarray, gm: np.ndarray, gm_low: np.ndarray,
                    dm: np.ndarray, xo_hz: np.ndarray, fallback: np.ndarray) -> BurnMargins:
        """The result with its summary, from the per-time arrays."""
        st = np.array(stable, dtype=bool)

        def pick(values: np.ndarray, best: Callable[[np.ndarray], int]) -> tuple[float, float]:
            if not np.any(st):
                return math.nan, math.nan
            idx = np.flatnonzero(st)
            i = int(idx[best(values[idx])])
            v = float(values[i])
            return v, (float(t_s[i]) if math.isfinite(v) else math.nan)

        def lowest(v: np.ndarray) -> int:
            return int(np.argmin(v))

        def highest(v: np.ndarray) -> int:
            return int(np.argmax(v))

        arrays = [np.array(a, dtype=float) for a in (t_s, pm, gm, gm_low, dm, xo_hz)]
        t, pm, gm, gm_low, dm, xo_hz = arrays
        fb = np.array(fallback, dtype=bool)
        for a in (t, st, pm, gm, gm_low, dm, xo_hz, fb):
            a.flags.writeable = False
        (pm_min, pm_t), (gm_min, gm_t) = pick(pm, lowest), pick(gm, lowest)
        (gl, gl_t), (dm_min, dm_t) = pick(gm_low, highest), pick(dm, lowest)
        unstable = t[~st]
        unstable.flags.writeable = False
        return cls(t_s=t, stable=st, phase_margin_deg=pm, gain_margin_db=gm, gain_margin_lower_db=gm_low,
                   delay_margin_s=dm, crossover_hz=xo_hz, fallback=fb, all_stable=bool(np.all(st)),
                   unstable_t_s=unstable, min_phase_margin_deg=pm_min, min_phase_margin_t_s=pm_t,
                   min_gain_margin_db=gm_min, min_gain_margin_t_s=gm_t, worst_lower_gain_margin_db=gl,
                   worst_lower_gain_margin_t_s=gl_t, min_delay_margin_s=dm_min, min_delay_margin_t_s=dm_t)


# --------------------------------------------------------------------------------------------------
# The sweep
# --------------------------------------------------------------------------------------------------


class _Controller(NamedTuple):
    """A controller K(z) per time with u = -k K(z) y (so L = K P), for the times ``idx`` of the plant:
    its state space (a (m, nc, nc), b (m, nc, 2), c (m, 1, nc), d (m, 1, 2)), its response on the
    plant's grid (m, J, 2), its response anywhere, its open-loop poles and the reference loop."""

    idx: np.ndarray
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    loop_grid: np.ndarray  # (m, J) L on the grid
    response: Callable[[np.ndarray, np.ndarray], np.ndarray]  # (time rows into idx (M,), z (M,)) -> (M, 2)
    poles: np.ndarray  # (m, nc) complex
    reference: Callable[[int], Margins]  # loop_margins at plant time index i


def _closed_loop_stable(plant: BurnPlant, ctl: _Controller, rows: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Whether k·L is stable at each (row into ctl.idx, multiplier k): closed-loop eigenvalues."""
    pi = ctl.idx[rows]
    ad, bd, c = plant.modal.a[pi], plant.modal.b[pi], plant.modal.c[pi]  # (M, n, n), (M, n, 1), (M, 2, n)
    a_k, b_k, c_k, d_k = ctl.a[rows], ctl.b[rows], ctl.c[rows], ctl.d[rows]
    kk = k[:, None, None]
    top = np.concatenate([ad - kk * (bd @ (d_k @ c)), -kk * (bd @ c_k)], axis=2)
    bottom = np.concatenate([b_k @ c, a_k], axis=2)
    eig = np.linalg.eigvals(np.concatenate([top, bottom], axis=1))
    return np.max(np.abs(eig), axis=1) < 1.0 - _STABLE_TOL


def _illinois(f: Callable[[np.ndarray, np.ndarray], np.ndarray], rows: np.ndarray, a: np.ndarray, b: np.ndarray,
              fa: np.ndarray, fb: np.ndarray, iters: int = 50) -> np.ndarray:
    """Roots of f(rows, u) bracketed by [a, b] (f(a) f(b) < 0), by the Illinois method, vectorised;
    a root is done when its step falls below 1e-12 (relative, in u = log omega) or f hits 0."""
    a, b, fa, fb = a.copy(), b.copy(), fa.copy(), fb.copy()
    todo = np.arange(a.shape[0])
    for _ in range(iters):
        if not todo.size:
            break
        ai, bi, fai, fbi = a[todo], b[todo], fa[todo], fb[todo]
        with np.errstate(all="ignore"):
            ci = bi - fbi * (bi - ai) / (fbi - fai)
        out = ~((ci > np.minimum(ai, bi)) & (ci < np.maximum(ai, bi)))
        ci[out] = 0.5 * (ai[out] + bi[out])
        fci = f(rows[todo], ci)
        cross = np.sign(fci) != np.sign(fbi)  # the root lies between b and c: b becomes the far end
        a[todo] = np.where(cross, bi, ai)
        fa[todo] = np.where(cross, fbi, 0.5 * fai)
        b[todo], fb[todo] = ci, fci
        done = (np.abs(ci - bi) <= 1e-12 * np.maximum(1.0, np.abs(ci))) | (fci == 0.0)
        todo = todo[~done]
    return b


def _sweep(plant: BurnPlant, ctl: _Controller) -> dict[str, np.ndarray]:
    """The margins at the plant times ``ctl.idx`` (module docstring)."""
    m = ctl.idx.shape[0]
    dt = plant.dt_s
    u_grid = np.log(plant.omega_rad_s)
    lg = ctl.loop_grid

    def loop_at(rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        z = np.exp(1j * np.exp(u) * dt)
        p = _eval(plant.modal, ctl.idx[rows], z)[:, :, 0]  # (M, 2)
        return np.sum(ctl.response(rows, z) * p, axis=1)

    # closed loop at k = 1
    stable = _closed_loop_stable(plant, ctl, np.arange(m), np.ones(m))

    # grid intervals, subdivided where L moves fast
    j = u_grid.shape[0]
    rows = np.repeat(np.arange(m), j - 1)
    ua, ub = np.tile(u_grid[:-1], m), np.tile(u_grid[1:], m)
    la, lb = lg[:, :-1].ravel(), lg[:, 1:].ravel()
    for _ in range(_SUBDIVIDE_ROUNDS):
        with np.errstate(all="ignore"):
            ratio = lb / la
            bad = (np.abs(np.angle(ratio)) > _TURN_RAD) | (np.abs(np.log(np.abs(ratio))) > _LOG_STEP)
        bad &= np.isfinite(la) & np.isfinite(lb) & (la != 0) & (lb != 0)
        if not np.any(bad):
            break
        rb, a, b = rows[bad], ua[bad], ub[bad]
        frac = np.arange(1, _SUBDIVIDE) / _SUBDIVIDE
        pts = a[:, None] + (b - a)[:, None] * frac
        lp = loop_at(np.repeat(rb, _SUBDIVIDE - 1), pts.ravel()).reshape(pts.shape)
        nu = np.hstack([a[:, None], pts, b[:, None]])
        nl = np.hstack([la[bad][:, None], lp, lb[bad][:, None]])
        keep = ~bad
        rows = np.concatenate([rows[keep], np.repeat(rb, _SUBDIVIDE)])
        ua, ub = np.concatenate([ua[keep], nu[:, :-1].ravel()]), np.concatenate([ub[keep], nu[:, 1:].ravel()])
        la, lb = np.concatenate([la[keep], nl[:, :-1].ravel()]), np.concatenate([lb[keep], nl[:, 1:].ravel()])

    # gain crossovers |L| = 1
    with np.errstate(all="ignore"):
        ga, gb = np.log(np.abs(la)), np.log(np.abs(lb))
    sel = np.flatnonzero(np.isfinite(ga) & np.isfinite(gb) & (np.sign(ga) * np.sign(gb) < 0))

    def log_mag(r: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.log(np.abs(loop_at(r, u)))

    uc = _illinois(log_mag, rows[sel], ua[sel], ub[sel], ga[sel], gb[sel])
    wc = np.exp(uc)
    ph = np.angle(loop_at(rows[sel], uc))
    xr = rows[sel]
    pm_x = 180.0 - np.degrees(np.abs(ph))
    dm_x = np.mod(ph + math.pi, 2.0 * math.pi) / wc
    pm = np.full(m, math.inf)
    dm = np.full(m, math.inf)
    xo = np.full(m, math.nan)
    np.minimum.at(pm, xr, pm_x)
    np.minimum.at(dm, xr, dm_x)
    order = np.lexsort((pm_x, xr))
    first = order[np.unique(xr[order], return_index=True)[1]]
    xo[xr[first]] = wc[first] / (2.0 * math.pi)

    # gain candidates: L on the negative real axis, k = -1/L
    with np.errstate(all="ignore"):
        sa, sb = la.imag / np.abs(la), lb.imag / np.abs(lb)
    sel = np.flatnonzero((np.sign(sa) * np.sign(sb) < 0) & ((la.real < 0) | (lb.real < 0)))

    def im_norm(r: np.ndarray, u: np.ndarray) -> np.ndarray:
        v = loop_at(r, u)
        return v.imag / np.abs(v)

    up = _illinois(im_norm, rows[sel], ua[sel], ub[sel], sa[sel], sb[sel])
    lv = loop_at(rows[sel], up)
    neg = lv.real < 0
    cand_rows, cand_k = [rows[sel][neg]], [-1.0 / lv.real[neg]]
    all_poles = np.concatenate([plant.modal.poles[ctl.idx], ctl.poles], axis=1)
    for zc in (1.0, -1.0):  # omega = 0 and pi/T, where L is real unless a pole sits there
        free = ~np.any(np.abs(all_poles - zc) <= 1e-8, axis=1)
        r = np.flatnonzero(free)
        if r.size:
            v = np.sum(ctl.response(r, np.full(r.size, zc, dtype=complex))
                       * _eval(plant.modal, ctl.idx[r], np.full(r.size, zc, dtype=complex))[:, :, 0], axis=1)
            ok = np.isfinite(v) & (v.real < 0) & (np.abs(v.imag) <= _REAL_TOL * np.abs(v))
            cand_rows.append(r[ok])
            cand_k.append(-1.0 / v.real[ok])
    cr, ck = np.concatenate(cand_rows), np.concatenate(cand_k)
    k_high = np.full(m, math.inf)
    k_low = np.zeros(m)
    above, below = ck > 1.0, ck < 1.0
    np.minimum.at(k_high, cr[above], ck[above])
    np.maximum.at(k_low, cr[below], ck[below])

    # confirm the ends just inside (a crossing the grid missed would show here), and that an
    # open-loop-unstable loop has a lower end (k -> 0 leaves its unstable poles where they are)
    r = np.flatnonzero(stable)
    k_in_hi = np.where(np.isfinite(k_high[r]), k_high[r] * (1.0 - _END_CHECK), 2.0)
    k_in_lo = np.where(k_low[r] > 0, k_low[r] * (1.0 + _END_CHECK), 0.5)
    ok = _closed_loop_stable(plant, ctl, np.concatenate([r, r]), np.concatenate([k_in_hi, k_in_lo]))
    ok = ok[: r.size] & ok[r.size :]
    n_open_unstable = np.sum(np.abs(all_poles[r]) > 1.0 + _STABLE_TOL, axis=1)
    ok &= (k_low[r] > 0) | (n_open_unstable == 0)
    fallback = np.zeros(m, dtype=bool)
    fallback[r[~ok]] = True

    with np.errstate(divide="ignore"):
        gm = np.where(np.isinf(k_high), math.inf, 20.0 * np.log10(k_high))
        gm_low = np.where(k_low == 0, -math.inf, 20.0 * np.log10(np.where(k_low > 0, k_low, 1.0)))
    out = {"stable": stable, "pm": pm, "gm": gm, "gm_low": gm_low, "dm": dm, "xo": xo, "fallback": fallback}
    for name in ("pm", "gm", "gm_low", "dm"):
        out[name] = np.where(stable, out[name], math.nan)
    for i in np.flatnonzero(fallback):
        mg = ctl.reference(int(ctl.idx[i]))
        out["stable"][i] = mg.stable
        for name, v in (("pm", mg.phase_margin_deg), ("gm", mg.gain_margin_db), ("gm_low", mg.gain_margin_lower_db),
                        ("dm", mg.delay_margin_s), ("xo", mg.crossover_hz)):
            out[name][i] = v
    return out


def _result(plant: BurnPlant, parts: list[tuple[np.ndarray, dict[str, np.ndarray]]]) -> BurnMargins:
    k = plant.t_s.shape[0]
    full = {name: np.full(k, math.nan) for name in ("pm", "gm", "gm_low", "dm", "xo")}
    stable, fallback = np.zeros(k, dtype=bool), np.zeros(k, dtype=bool)
    for idx, out in parts:
        for name in full:
            full[name][idx] = out[name]
        stable[idx], fallback[idx] = out["stable"], out["fallback"]
    return BurnMargins.from_arrays(plant.t_s, stable, full["pm"], full["gm"], full["gm_low"], full["dm"], full["xo"],
                                   fallback)


def _one(name: str, v: Any) -> float:
    a = np.ravel(np.asarray(v, dtype=float))
    if a.size == 0 or (a.size > 1 and not np.all(a == a[0])):
        raise error(f"SeedPID.{name}", v, "one gain (a number, or the same value for every rocket)", style="colon")
    return float(a[0])


def pid_burn_margins(plant: BurnPlant, pid: SeedPID) -> BurnMargins:
    """Margins of the seed PID's loop (:func:`rocket_env.linear.loops.pid_loop`: the controller's
    derivative and trapezoidal integral at the controller period, x T_ref/T(t) with the torque
    controller) at every check time of ``plant``: about 25 ms for the default rocket's 165 times on the
    2-core machine (loop_margins at every time: about 2 s)."""
    kp, ki, kd = _one("kp", pid.kp), _one("ki", pid.ki), _one("kd", pid.kd)
    k_all, k_damp = _one("k_all", pid.k_all), _one("k_damping", pid.k_damping)
    dt = plant.dt_s
    k_t = plant.t_s.shape[0]
    g = (pid.reference_thrust_n / np.maximum(plant.thrust_n, THRUST_FLOOR_N) if pid.torque_controller
         else np.ones(k_t))
    big = g * k_all
    bas = plant.pid_basis
    lg = (kp * bas[0] + ki * bas[1] + kd * bas[2]) * big[:, None] + (g * k_damp)[:, None] * bas[3]
    # state space of K(z) = [G (kp + ki T/2 (z+1)/(z-1) + kd (z-1)/(T z)), g k_damp]: integrator
    # s1+ = s1 + theta (output T s1 + T/2 theta) and derivative delay s2+ = theta (output (theta - s2)/T)
    has_i, has_d = ki != 0.0, kd != 0.0
    states = [(1.0, ki * dt)] * has_i + [(0.0, -kd / dt)] * has_d
    nc = len(states)
    a = np.zeros((k_t, nc, nc))
    b = np.zeros((k_t, nc, 2))
    c = np.zeros((k_t, 1, nc))
    for i, (pole, gain) in enumerate(states):
        a[:, i, i] = pole
        b[:, i, 0] = 1.0
        c[:, 0, i] = big * gain
    d = np.stack([big * (kp + ki * dt / 2.0 + kd / dt), g * k_damp], axis=1)[:, None, :]
    poles = np.tile(np.array([s[0] for s in states], dtype=complex), (k_t, 1))

    def response(rows: np.ndarray, z: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            c_th = big[rows] * (kp + ki * 0.5 * dt * (z + 1.0) / (z - 1.0) + kd * (z - 1.0) / (dt * z))
        return np.stack([c_th, g[rows] * k_damp + 0 * z], axis=1)

    scalar = SeedPID(kp=kp, ki=ki, kd=kd, k_all=k_all, k_damping=k_damp, max_angle_rad=pid.max_angle_rad,
                     reduction=pid.reduction, torque_controller=pid.torque_controller,
                     reference_thrust_n=pid.reference_thrust_n, thrust_n=pid.thrust_n, period_s=pid.period_s)

    def reference(i: int) -> Margins:
        return loop_margins(pid_loop(plant.models[i], scalar))

    idx = np.arange(k_t)
    ctl = _Controller(idx, a, b, c, d, lg, response, poles, reference)
    return _result(plant, [(idx, _sweep(plant, ctl))])


def state_feedback_burn_margins(plant: BurnPlant, ctrl: StateFeedbackController) -> BurnMargins:
    """Margins of observer-based state feedback (:func:`rocket_env.linear.loops.state_feedback_loop`,
    broken at the plant input) at every check time of ``plant``, with the controller's schedule
    interpolated at each time as it flies (:meth:`StateFeedbackController.schedule_at`). The
    controller's model must have the plant's states (designed with ``servo_delay=True``): about
    30-80 ms for the default rocket's 165 times on the 2-core machine."""
    n = plant.n_states
    if ctrl.n_states != n:
        raise ValueError(f"the controller's model has {ctrl.n_states} states, the plant {n} "
                         "(design it with servo_delay=True)")
    dt = plant.dt_s
    sched = ctrl.schedule_at(plant.t_s)
    k_t = plant.t_s.shape[0]
    gain, ad_c, bd_c, lg = sched.K, sched.Ad, sched.Bd[:, :, None], sched.L
    k_i = np.broadcast_to(np.asarray(sched.k_i, dtype=float), (k_t,))
    i_lc = np.eye(n) - lg @ ctrl.C
    acl = ad_c - bd_c @ gain[:, None, :]
    # the compensator y -> command of loops.state_feedback_loop, and K = -compensator (L = K P)
    a_all = acl @ i_lc
    b_all = acl @ lg
    c_all = gain[:, None, :] @ i_lc
    d_all = gain[:, None, :] @ lg
    parts = []
    for with_integral in (False, True):
        idx = np.flatnonzero((k_i != 0.0) == with_integral)
        if not idx.size:
            continue
        m = idx.size
        a, b, c, d = a_all[idx], b_all[idx], c_all[idx], d_all[idx]
        if with_integral:  # z+ = z + T theta; command ... - k_i z, which the observer's prediction sees
            ki = k_i[idx]
            a = np.concatenate([np.concatenate([a, -bd_c[idx] * ki[:, None, None]], axis=2),
                                np.concatenate([np.zeros((m, 1, n)), np.ones((m, 1, 1))], axis=2)], axis=1)
            b = np.concatenate([b, np.tile(np.array([[[dt, 0.0]]]), (m, 1, 1))], axis=1)
            c = np.concatenate([c, ki[:, None, None]], axis=2)
        mod = _modal(a, b, c, d)
        z = np.exp(1j * plant.omega_rad_s * dt)
        kz = _grid_eval(mod, z)  # (m, J, 2)
        lgrid = np.sum(kz * plant.response[idx], axis=2)

        def response(rows: np.ndarray, zz: np.ndarray, mod: _Modal = mod) -> np.ndarray:
            return _eval(mod, rows, zz)[:, 0, :]

        def reference(i: int) -> Margins:
            return loop_margins(state_feedback_loop(plant.models[i], ctrl, float(plant.t_s[i])))

        ctl = _Controller(idx, a, b, c, d, lgrid, response, mod.poles, reference)
        parts.append((idx, _sweep(plant, ctl)))
    return _result(plant, parts)
