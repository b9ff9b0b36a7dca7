"""Episode figures: what a control engineer reads off each flown episode of a :class:`Rollout`.

The one owner of the per-episode metrics (:meth:`Rollout.metrics` and :meth:`Rollout.all_metrics`
read them from here). :func:`episode_metrics` works on whole columns of the rollout's logs (rows are
episodes, columns the flight-computer ticks; a row's columns after its end are masked out):

- success: the episode did not fail (no tumble, crash or non-finite state);
- constraint violations: the attitude error |theta_sp - theta| above :data:`ATTITUDE_ERROR_LIMIT_RAD`
  (time above, and whether it ever was), time saturated (|a| >= :data:`SATURATION_FRACTION`), the
  actuator's rate against the servo's large-signal slew rate (:func:`servo_slew_rate_rad_s`);
- tracking: attitude RMSE and, for a step setpoint, overshoot, 10-90 % rise and 5 % settling time with
  a settled flag (an episode that never settles is counted as not settled, not dropped);
- effort: control effort (integral of a^2 dt on the normalised command) and total variation
  (sum |a_k - a_(k-1)|, a_0 = 0 as at an env reset);
- the episode cost split at burnout: ``burn_cost`` + ``post_burnout_cost`` = ``cost``.

Conventions: the logs hold the state after each period (column k: after tick k, time k dt); tick k's
figures use column k. The stage cost of tick k is the shared cost (:mod:`rocket_env.envs.cost`) of
column k, recomputed from the logs; it belongs to the burn when t_k <= t_burnout (the tick that ends
at burnout is a burn tick). The failure penalty is charged at the tick the failure happened, the
episode's last, and belongs to that tick's part.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from rocket_env.config import Rocket
from rocket_env.envs.cost import C_FAIL, COST_COMPONENTS
from rocket_env.physics.servo import servo_step_response
from rocket_env.sim.state import E_BURNOUT

if TYPE_CHECKING:
    from rocket_env.envs.rollout import Rollout

SATURATION_FRACTION = 0.999  # |a| at or above this fraction of full travel counts as saturated
SETTLING_BAND = 0.05  # settling: within 5 % of the step (S0 conventions for step metrics)
# The attitude-error constraint: |theta_sp - theta| above 10 deg. A TVC rocket more than 10 deg off
# its programme is far outside the small-angle regime its gains were designed in, and at the default
# rocket's thrust-to-weight a 10 deg error bends the trajectory visibly. A setpoint step larger than
# the limit (a 20 deg step) violates it by construction at the step: the time above then measures how
# long the controller takes to come within 10 deg.
ATTITUDE_ERROR_LIMIT_RAD = math.radians(10.0)
# |actuator rate| at or above this fraction of the servo's slew rate counts as rate-limited: the logged
# mount angle is the servo model's own output, so at the nominal servo speed it never exceeds the slew
# rate itself (a faster randomised servo can); 90 % marks the periods where the servo runs flat out.
SERVO_RATE_LIMIT_FRACTION = 0.9
BURNOUT_TOLERANCE_S = 1e-6  # a tick ending this close after burnout still ends "at" burnout (float time)

EPISODE_METRICS = (
    "cost", "failed", "success", "duration_s", "attitude_rmse_rad", "max_abs_theta_rad",
    "max_abs_attitude_error_rad", "time_attitude_error_over_limit_s", "attitude_limit_violated",
    "max_deflection_rad", "time_in_saturation_s", "max_actuator_rate_rad_s", "time_at_servo_rate_limit_s",
    "time_command_rate_over_slew_s", "control_effort_s", "total_variation", "burnout_s", "burn_cost",
    "post_burnout_cost", *("cost_" + c for c in COST_COMPONENTS), "overshoot_pct", "rise_time_s", "settling_time_s",
    "settled",
)
"""The keys of :func:`episode_metrics`, in order. Units in the names (rad, rad/s, s); ``control_effort_s``
is integral a^2 dt (s, a dimensionless); ``total_variation`` is dimensionless; ``settled`` is 1.0 / 0.0
for a step episode and NaN for the others (step metrics are NaN where they do not apply)."""


def step_response_metrics(t_s: np.ndarray, theta_rad: np.ndarray, step_rad: float, t0_s: float) -> dict[str, float]:
    """Overshoot (% of the step), 10-90 % rise time and 5 % settling time (s after the step; NaN when
    the response is still outside the band at the end)."""
    on = t_s >= t0_s - 1e-9
    tt, y = t_s[on] - t0_s, theta_rad[on] / step_rad  # normalised: 0 -> 1
    if y.size < 2:
        return {"overshoot_pct": math.nan, "rise_time_s": math.nan, "settling_time_s": math.nan}
    overshoot = max(0.0, float(np.max(y)) - 1.0) * 100.0
    i10 = np.flatnonzero(y >= 0.1)
    i90 = np.flatnonzero(y >= 0.9)
    rise = float(tt[i90[0]] - tt[i10[0]]) if i10.size and i90.size else math.nan
    outside = np.flatnonzero(np.abs(y - 1.0) > SETTLING_BAND)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == y.size - 1:
        settling = math.nan  # still outside the band at the end
    else:
        settling = float(tt[outside[-1] + 1])
    return {"overshoot_pct": overshoot, "rise_time_s": rise, "settling_time_s": settling}


def servo_slew_rate_rad_s(rocket: Rocket, window_s: float | None = None) -> float:
    """The servo's large-signal slew rate (rad/s of the mount or fin angle, after the reduction;
    S0-ACT-3..7): the fastest mean rate over ``window_s`` (default: the flight-computer period, the
    spacing of the rollout's logs) that the servo model reaches on any move up to full travel
    (-max to +max angle), at the rocket's servo compensation, resolution and period.

    The servo is slower on small moves (K, J from the move size), so full travel sets the rate.
    """
    a, sim = rocket.actuator, rocket.simulation
    window = sim.controller_dt_s if window_s is None else float(window_s)
    if not window > 0.0:
        raise ValueError(f"servo_slew_rate_rad_s: window_s = {window_s!r}; allowed: a time > 0 s")
    if not a.max_angle_rad > 0.0:
        raise ValueError(f"servo_slew_rate_rad_s: actuator.max_angle_rad = {a.max_angle_rad!r}; the rocket has "
                         "no servo-driven actuator")
    return _slew_rate(a.max_angle_rad, a.reduction, a.servo_compensation, a.servo_resolution_rad, a.servo_period_s,
                      sim.physics_dt_s, window)


@lru_cache(maxsize=64)
def _slew_rate(max_angle_rad: float, reduction: float, compensation: float, resolution_rad: float,
               period_s: float, dt_s: float, window_s: float) -> float:
    lag = max(1, int(round(window_s / dt_s)))
    n_steps = int(round(1.0 / dt_s)) + lag  # a full-travel move settles well within 1 s (S0-ACT-8)
    best = 0.0
    for frac in (0.25, 0.5, 0.75, 1.0):
        out = servo_step_response(2.0 * max_angle_rad * reduction * frac, compensation, resolution_rad, period_s,
                                  dt_s, n_steps)
        pos = out[:, 2] / reduction
        best = max(best, float(np.max(np.abs(pos[lag:] - pos[:-lag]))) / (lag * dt_s))
    return best


def _rows(ro: Rollout, rows: np.ndarray | list[int] | None) -> np.ndarray:
    if rows is None:
        return np.arange(ro.n)
    idx = np.asarray(rows, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < -ro.n or idx.max() >= ro.n):
        raise ValueError(f"episode_metrics: rows {idx.tolist()[:5]}...; allowed: indices below {ro.n}")
    return idx


def stage_costs(ro: Rollout, rows: np.ndarray | list[int] | None = None) -> np.ndarray:
    """The continuous part of the shared cost at every tick, recomputed from the logs (numpy twin
    of the env's per-step cost, :func:`rocket_env.envs.cost.trajectory_cost`).

    Returns
    -------
    (n, T) cost of ticks 1..T of the selected rows (0 after each row's end); the failure penalty is
    not in it (it is ``ro.cost_components[:, C_FAIL]``).
    """
    idx = _rows(ro, rows)
    w = ro.task.cost_weights
    dt = ro.task.controller_dt_s
    e = ro.setpoint_rad[idx, 1:] - ro.theta_rad[idx, 1:]
    q = ro.q_rad_s[idx, 1:]
    a = ro.action[idx, 1:]
    a_prev = np.concatenate([np.zeros((idx.size, 1)), a[:, :-1]], axis=1)
    c = dt * (w.attitude * e * e + w.rate * q * q + w.actuator * a * a) + w.actuator_rate * (a - a_prev) ** 2
    return np.where(_live(ro, idx), c, 0.0)


def _live(ro: Rollout, idx: np.ndarray) -> np.ndarray:
    """(n, T) True at the ticks 1..steps of each row (the columns after its end repeat its last values)."""
    t_cols = ro.t_s.shape[0] - 1
    return np.arange(1, t_cols + 1)[None, :] <= ro.steps[idx, None]


def burnout_times_s(ro: Rollout, rows: np.ndarray | list[int] | None = None) -> np.ndarray:
    """Each row's burnout time (s): its burnout event, or the motor's nominal burnout (ignition delay +
    burn time) for a row that ended before it (burnout is a time of the motor, not of the flight)."""
    idx = _rows(ro, rows)
    m = ro.task.rocket.motor
    nominal = m.burnout_s
    ev = ro.events[idx, E_BURNOUT]
    return np.where(ev >= 0.0, ev, nominal)


def episode_metrics(ro: Rollout, rows: np.ndarray | list[int] | None = None) -> dict[str, np.ndarray]:
    """The figures of :data:`EPISODE_METRICS` for the rows ``rows`` (default: all) of a rollout.

    Parameters
    ----------
    ro : a rollout flown with ``logs=True``.
    rows : row indices (default every row).

    Returns
    -------
    dict of (n,) arrays, keys in :data:`EPISODE_METRICS` order: float64, bool for ``failed``, ``success``
    and ``attitude_limit_violated``. See the module docstring for the definitions.
    """
    if ro.t_s.shape[0] == 0:
        raise ValueError("rollout flown with logs=False: metrics need the per-tick logs (fly it with logs=True)")
    idx = _rows(ro, rows)
    n = idx.size
    task = ro.task
    dt = task.controller_dt_s
    steps = ro.steps[idx]
    live = _live(ro, idx)  # (n, T)
    t_tick = ro.t_s[1:]
    theta = ro.theta_rad[idx]
    e = ro.setpoint_rad[idx, 1:] - theta[:, 1:]
    a = ro.action[idx, 1:]
    a_prev = np.concatenate([np.zeros((n, 1)), a[:, :-1]], axis=1)
    k_all = np.arange(ro.t_s.shape[0])[None, :] <= steps[:, None]  # (n, T+1): columns 0..steps

    def time_where(cond: np.ndarray) -> np.ndarray:
        return np.count_nonzero(cond & live, axis=1) * dt

    def max_live(x: np.ndarray, where: np.ndarray) -> np.ndarray:
        return np.max(np.where(where, x, 0.0), axis=1, initial=0.0)

    abs_e = np.abs(e)
    sq = np.sum(np.where(live, e * e, 0.0), axis=1)
    rmse = np.where(steps > 0, np.sqrt(sq / np.maximum(steps, 1)), 0.0)
    over = abs_e > ATTITUDE_ERROR_LIMIT_RAD
    act = ro.actuator_rad[idx]
    rate = np.abs(np.diff(act, axis=1)) / dt  # (n, T): mount rate over tick k
    slew = servo_slew_rate_rad_s(task.rocket) if task.rocket.actuator.max_angle_rad > 0.0 else math.inf
    cmd_rate = np.abs(a - a_prev) * task.rocket.actuator.max_angle_rad / dt
    stage = stage_costs(ro, idx)
    bo = burnout_times_s(ro, idx)
    burn_tick = t_tick[None, :] <= bo[:, None] + BURNOUT_TOLERANCE_S
    fail_cost = ro.cost_components[idx, C_FAIL]
    fail_in_burn = ro.t_s[steps] <= bo + BURNOUT_TOLERANCE_S
    burn_cost = np.sum(np.where(burn_tick, stage, 0.0), axis=1) + np.where(fail_in_burn, fail_cost, 0.0)
    post_cost = np.sum(np.where(burn_tick, 0.0, stage), axis=1) + np.where(fail_in_burn, 0.0, fail_cost)
    failed = ro.failed[idx].astype(bool)
    out: dict[str, np.ndarray] = {
        "cost": ro.episode_cost[idx].astype(float),
        "failed": failed,
        "success": ~failed,
        "duration_s": ro.t_s[steps],
        "attitude_rmse_rad": rmse,
        "max_abs_theta_rad": max_live(np.abs(theta), k_all),
        "max_abs_attitude_error_rad": max_live(abs_e, live),
        "time_attitude_error_over_limit_s": time_where(over),
        "attitude_limit_violated": np.any(over & live, axis=1),
        "max_deflection_rad": max_live(np.abs(act), k_all),
        "time_in_saturation_s": time_where(np.abs(a) >= SATURATION_FRACTION),
        "max_actuator_rate_rad_s": max_live(rate, live),
        "time_at_servo_rate_limit_s": time_where(rate >= SERVO_RATE_LIMIT_FRACTION * slew),
        "time_command_rate_over_slew_s": time_where(cmd_rate > slew),
        "control_effort_s": np.sum(np.where(live, a * a, 0.0), axis=1) * dt,
        "total_variation": np.sum(np.where(live, np.abs(a - a_prev), 0.0), axis=1),
        "burnout_s": bo,
        "burn_cost": burn_cost,
        "post_burnout_cost": post_cost,
    }
    for j, name in enumerate(COST_COMPONENTS):
        out["cost_" + name] = ro.cost_components[idx, j].astype(float)
    step = {key: np.full(n, math.nan) for key in ("overshoot_pct", "rise_time_s", "settling_time_s", "settled")}
    prog = ro.setpoint_program[idx]
    for r in np.flatnonzero((prog[:, 0] == 1.0) & (prog[:, 1] != 0.0)):
        k = int(steps[r])
        m = step_response_metrics(ro.t_s[: k + 1], theta[r, : k + 1], float(prog[r, 1]), float(prog[r, 2]))
        for key, value in m.items():
            step[key][r] = value
        step["settled"][r] = 1.0 if math.isfinite(m["settling_time_s"]) and not failed[r] else 0.0
    out.update(step)
    return out


def metrics_row(figures: dict[str, np.ndarray], r: int) -> dict[str, float | bool]:
    """Row ``r`` of :func:`episode_metrics` as plain Python numbers (bools stay bools)."""
    return {k: bool(v[r]) if v.dtype == np.bool_ else float(v[r]) for k, v in figures.items()}


__all__ = ["ATTITUDE_ERROR_LIMIT_RAD", "BURNOUT_TOLERANCE_S", "EPISODE_METRICS", "SATURATION_FRACTION",
           "SERVO_RATE_LIMIT_FRACTION", "SETTLING_BAND", "burnout_times_s", "episode_metrics", "metrics_row",
           "servo_slew_rate_rad_s", "stage_costs", "step_response_metrics"]
