"""Robustness curves: every controller's cost and failure rate as one condition moves off nominal.

Axes (the Monte-Carlo scenario's dispersions, one at a time, stretched beyond its spread):

- ``wind_speed_m_s``: mean wind 0-8 m/s (the default Monte-Carlo scenario draws 0-5);
- ``misalignment_deg``: motor misalignment 0-4 deg, one sign (the scenario draws +-2);
- ``mass_inertia_scale``: liftoff and burnout mass and pitch inertia scaled together 0.7-1.3 (the
  scenario draws +-5 % / +-10 %; the task's randomisation allows 0.1-10);
- ``servo_compensation_scale``: x the servo compensation 0.5-2 (the scenario draws 0.8-1.2). The
  compensation scales the move size the servo's K, J are read at (S0-ACT-5): a larger value is a
  *slower* servo; each value's full-travel slew rate and 2 deg rise time are reported beside it.

Everything else sits at nominal: no wind, no gusts, no misalignment, scales 1, no CG offset. What
differs between the episodes of one point is the start only (initial tilt +-2 deg and rate
+-3 deg/s, as the Monte-Carlo scenario draws them), from seeds ``seed .. seed + E - 1``, the same at
every point and for every controller (common random numbers: the curves compare controllers, not
draws). Each point is flown on a hold (TVCHold-v0) and a 10 deg step at 0.5 s (TVCTrack-v0; for a
finned rocket both on FinsTrack-v0); all points of one controller fly in one batched rollout.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.config import Rocket, with_changes
from rocket_env.envs.metrics import servo_slew_rate_rad_s
from rocket_env.envs.registration import ENV_KWARGS
from rocket_env.envs.rollout import rollout
from rocket_env.envs.scenarios import Z95
from rocket_env.envs.task import Task, make_task
from rocket_env.physics.servo import servo_step_response, step_metrics
from rocket_env.progress import Progress
from rocket_env.sim import Controller

ROBUSTNESS_SEED = 200_000  # away from every scenario set's tuning (0...) and validation (100000...) seeds
EPISODES_PER_POINT = 8
STEP_SETPOINT = "step:10@0.5"
START_RANDOMIZATION = {"theta0_rad": (math.radians(-2.0), math.radians(2.0)),
                       "q0_rad_s": (math.radians(-3.0), math.radians(3.0))}
# nominal: the centre (or calm end) of the Monte-Carlo scenario's dispersions
NOMINAL: dict[str, float] = {"wind_speed_m_s": 0.0, "gust_sd_m_s": 0.0, "misalignment_rad": 0.0, "mass_scale": 1.0,
                             "inertia_scale": 1.0, "cg_offset_m": 0.0, "thrust_scale": 1.0,
                             "servo_compensation_scale": 1.0}
# name, label (unit at the edge), values in that unit
AXES: tuple[tuple[str, str, tuple[float, ...]], ...] = (
    ("wind_speed_m_s", "mean wind (m/s)", (0.0, 2.0, 4.0, 6.0, 8.0)),
    ("misalignment_deg", "motor misalignment (deg)", (0.0, 1.0, 2.0, 3.0, 4.0)),
    ("mass_inertia_scale", "mass and inertia scale", (0.7, 0.85, 1.0, 1.15, 1.3)),
    ("servo_compensation_scale", "servo compensation scale (larger: slower servo)", (0.5, 0.71, 1.0, 1.41, 2.0)),
)
AXIS_NAMES = tuple(a[0] for a in AXES)


def _conditions(axis: str, value: float) -> dict[str, float]:
    """The nominal conditions with one axis at ``value`` (axis unit), in SI."""
    c = dict(NOMINAL)
    if axis == "wind_speed_m_s":
        c["wind_speed_m_s"] = value
    elif axis == "misalignment_deg":
        c["misalignment_rad"] = math.radians(value)
    elif axis == "mass_inertia_scale":
        c["mass_scale"] = c["inertia_scale"] = value
    elif axis == "servo_compensation_scale":
        c["servo_compensation_scale"] = value
    else:
        raise ValueError(f"robustness axis = {axis!r}; allowed: {', '.join(AXIS_NAMES)}")
    return c


def _task(rocket: Rocket, kind: str, cond: dict[str, float]) -> Task:
    """The hold or step task of ``rocket`` under conditions ``cond`` (every knob fixed, the start drawn)."""
    if rocket.actuator.kind == "fin":
        kw = dict(ENV_KWARGS["FinsTrack-v0"], setpoint="zero" if kind == "hold" else STEP_SETPOINT)
    elif kind == "hold":
        kw = dict(ENV_KWARGS["TVCHold-v0"])
    else:
        kw = dict(ENV_KWARGS["TVCTrack-v0"], setpoint=STEP_SETPOINT)
    rand = {k: v for k, v in cond.items() if k not in ("wind_speed_m_s", "gust_sd_m_s")}
    kw.update(name=f"robustness {kind}", rocket=rocket, wind_speed_m_s=cond["wind_speed_m_s"],
              gust_sd_m_s=cond["gust_sd_m_s"], randomize={**rand, **START_RANDOMIZATION})
    return make_task(**kw)


def _servo_rise_s(rocket: Rocket, move_rad: float) -> float:
    """10-90 % rise time (s) of the rocket's servo on a mount move of ``move_rad`` (S0-ACT-8): the
    small-signal speed, which the servo compensation sets (the full-travel slew rate saturates)."""
    a, dt = rocket.actuator, rocket.simulation.physics_dt_s
    out = servo_step_response(move_rad * a.reduction, a.servo_compensation, a.servo_resolution_rad, a.servo_period_s,
                              dt, int(round(1.0 / dt)))
    rise, _ = step_metrics(out[:, 0], out[:, 2], float(out[-1, 1]))
    return rise


def mean_interval(values: np.ndarray) -> tuple[float, float, float]:
    """(mean, sample sd, half-width of the mean's 95 % interval) of ``values`` (n >= 1), the interval
    from the normal approximation, mean +- Z95 sd / sqrt(n); the sd of one value is 0."""
    n = int(values.shape[0])
    mean = float(np.mean(values))
    sd = float(np.std(values, ddof=1)) if n > 1 else 0.0
    return mean, sd, Z95 * sd / math.sqrt(n)


def wilson_interval(k: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a rate k / n."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    z2 = Z95 * Z95
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # exact ends at k = 0 and k = n (the formula leaves a rounding residue there)
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def robustness_curves(
    rocket: Rocket,
    controllers: list[tuple[str, Controller]],
    episodes_per_point: int = EPISODES_PER_POINT,
    seed: int = ROBUSTNESS_SEED,
    progress: bool = False,
    axes: tuple[str, ...] = AXIS_NAMES,
    values: dict[str, tuple[float, ...] | list[float]] | None = None,
    tasks: tuple[str, ...] = ("hold", "step"),
    backend: Any = None,
) -> dict[str, Any]:
    """Cost and failure rate of every controller along each axis (module docstring).

    Parameters
    ----------
    rocket : the rocket every controller flies (a TVC or fin rocket).
    controllers : (name, controller) pairs; each flies every point in one batched rollout.
    episodes_per_point : E, episodes per (axis value, task): seeds ``seed .. seed + E - 1``.
    seed : the first seed.
    progress : show the flights' progress on stderr (:class:`rocket_env.progress.Progress`).
    axes : which of :data:`AXIS_NAMES` to sweep (default all).
    values : replaces an axis's values (its unit: m/s, deg, scale).
    tasks : "hold" and / or "step".
    backend : where each controller's batch flies (:mod:`rocket_env.backends`; default this process).

    Returns
    -------
    JSON-safe dict: ``axes`` (a list: ``name``, ``label``, ``values``, ``servo_slew_rate_deg_s`` and
    ``servo_rise_time_2deg_ms`` for the servo axis, and ``controllers``: name -> task -> ``mean_cost``,
    ``cost_sd``, ``cost_ci95`` ([lo, hi]), ``failure_rate``, ``failure_ci95`` (Wilson), one entry per
    value), ``episodes_per_point``, ``seeds``, ``tasks``, ``nominal`` (SI), ``start_randomization`` (SI),
    ``episodes_per_controller``, ``wall_time_s``.
    """
    t_start = time.perf_counter()
    if not isinstance(episodes_per_point, (int, np.integer)) or episodes_per_point < 1:
        raise ValueError(f"episodes_per_point = {episodes_per_point!r}; allowed: an integer >= 1")
    bad = [t for t in tasks if t not in ("hold", "step")] or ([] if tasks else ["(none)"])
    if bad:
        raise ValueError(f"tasks = {tasks!r}; allowed: a non-empty subset of ('hold', 'step')")
    if not controllers:
        raise ValueError("robustness_curves: no controllers given")
    grid = {name: tuple(vals) for name, _, vals in AXES}
    for name, vals in (values or {}).items():
        if name not in grid:
            raise ValueError(f"values: axis {name!r}; allowed: {', '.join(AXIS_NAMES)}")
        grid[name] = tuple(float(v) for v in vals)
    for name in axes:
        if name not in grid:
            raise ValueError(f"axes: {name!r}; allowed: {', '.join(AXIS_NAMES)}")
    seeds = [int(seed) + j for j in range(int(episodes_per_point))]
    # one batch of rows: every distinct (conditions, task) once (the nominal point is on every axis)
    keys: dict[tuple, int] = {}
    row_tasks: list[Task] = []
    row_seeds: list[int] = []
    point_rows: dict[tuple[str, int, str], np.ndarray] = {}
    for axis in axes:
        for v_i, v in enumerate(grid[axis]):
            cond = _conditions(axis, v)
            for kind in tasks:
                key = (kind, *sorted(cond.items()))
                if key not in keys:
                    keys[key] = len(row_tasks)
                    task = _task(rocket, kind, cond)
                    row_tasks.extend([task] * len(seeds))
                    row_seeds.extend(seeds)
                start = keys[key]
                point_rows[(axis, v_i, kind)] = np.arange(start, start + len(seeds))
    curves: dict[str, Any] = {
        "axes": [], "episodes_per_point": int(episodes_per_point), "seeds": seeds, "tasks": list(tasks),
        "step_setpoint": STEP_SETPOINT, "nominal": dict(NOMINAL), "start_randomization":
            {k: list(v) for k, v in START_RANDOMIZATION.items()}, "episodes_per_controller": len(row_tasks),
    }
    flown: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    bar = Progress(len(controllers) * len(row_seeds), "robustness curves", progress, unit="episodes")
    for name, ctrl in controllers:
        bar.update(bar.done, name)
        ro = rollout(row_tasks[0], ctrl, row_seeds, tasks=row_tasks, logs=False, backend=backend)
        flown[name] = (ro.episode_cost, ro.failed)
        bar.advance(len(row_seeds))
    bar.close("")
    for axis in axes:
        label = next(lab for n, lab, _ in AXES if n == axis)
        entry: dict[str, Any] = {"name": axis, "label": label, "values": list(grid[axis]), "controllers": {}}
        if axis == "servo_compensation_scale":
            a = rocket.actuator
            changed = [with_changes(rocket, actuator={"servo_compensation": a.servo_compensation * v})
                       for v in grid[axis]]
            entry["servo_slew_rate_deg_s"] = [math.degrees(servo_slew_rate_rad_s(r)) for r in changed]
            entry["servo_rise_time_2deg_ms"] = [1e3 * _servo_rise_s(r, math.radians(2.0)) for r in changed]
        for name, (cost, failed) in flown.items():
            per_task: dict[str, Any] = {}
            for kind in tasks:
                mean, sd, ci, fr, fci = [], [], [], [], []
                for v_i in range(len(grid[axis])):
                    rows = point_rows[(axis, v_i, kind)]
                    c = cost[rows]
                    m, s, h = mean_interval(c)
                    k = int(np.count_nonzero(failed[rows]))
                    mean.append(m)
                    sd.append(s)
                    ci.append([m - h, m + h])
                    fr.append(k / c.size)
                    fci.append(list(wilson_interval(k, c.size)))
                per_task[kind] = {"mean_cost": mean, "cost_sd": sd, "cost_ci95": ci, "failure_rate": fr,
                                  "failure_ci95": fci}
            entry["controllers"][name] = per_task
        curves["axes"].append(entry)
    curves["wall_time_s"] = time.perf_counter() - t_start
    return curves


def plot_robustness(curves: dict[str, Any], path: str | Path, title: str | None = None) -> Path:
    """One column per axis: mean cost (log scale, 95 % CI band) above, failure rate below; one
    colour per controller, the hold solid and the step dashed; one legend above the panels."""
    from experiments.plots import new_figure

    axes_list = curves["axes"]
    n = len(axes_list)
    fig = new_figure((3.9 * n + 1.0, 6.8), layout="constrained")
    ax = fig.subplots(2, n, squeeze=False, gridspec_kw={"height_ratios": [2.4, 1.0]})
    styles = {"hold": "-", "step": "--"}
    names = list(axes_list[0]["controllers"]) if axes_list else []
    colours = {name: f"C{i % 10}" for i, name in enumerate(names)}
    for j, entry in enumerate(axes_list):
        x = np.asarray(entry["values"], dtype=float)
        lowest = math.inf
        for name, per_task in entry["controllers"].items():
            for t_i, (kind, d) in enumerate(per_task.items()):
                lab = name if t_i == 0 else None  # one legend entry per controller
                mean = np.asarray(d["mean_cost"], dtype=float)
                ci = np.asarray(d["cost_ci95"], dtype=float)
                positive = mean[mean > 0.0]
                lowest = min(lowest, float(positive.min()) if positive.size else math.inf)
                ax[0, j].plot(x, mean, styles.get(kind, "-"), color=colours[name], marker="o", ms=3, lw=1.3,
                              label=lab)
                ax[0, j].fill_between(x, np.maximum(ci[:, 0], 1e-9), ci[:, 1], color=colours[name], alpha=0.10,
                                      lw=0)
                ax[1, j].plot(x, 100.0 * np.asarray(d["failure_rate"]), styles.get(kind, "-"), color=colours[name],
                              marker="o", ms=3, lw=1.2)
        ax[0, j].set_yscale("log")
        if math.isfinite(lowest):  # the means set the scale; a CI reaching 0 runs off the bottom
            ax[0, j].set_ylim(bottom=0.5 * lowest)
        ax[0, j].set_title(entry["label"], fontsize=10)
        ax[1, j].set_ylim(-3.0, 103.0)
        ax[1, j].set_xlabel(entry["label"], fontsize=9)
        for a in (ax[0, j], ax[1, j]):
            a.grid(alpha=0.3, which="both")
            a.tick_params(labelsize=8)
    if n:
        ax[0, 0].set_ylabel("mean episode cost (log; 95 % CI band)")
        ax[1, 0].set_ylabel("failure rate (%)")
        handles, labels = ax[0, 0].get_legend_handles_labels()
        from matplotlib.lines import Line2D

        handles += [Line2D([], [], color="k", ls="-"), Line2D([], [], color="k", ls="--")]
        labels += ["hold task", f"step task ({curves['step_setpoint']})" if curves.get("step_setpoint") else
                   "step task"]
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 9), fontsize=8.5,
                   frameon=False)
    fig.suptitle(title or f"robustness: each controller along one axis at a time, the rest nominal; "
                          f"{curves['episodes_per_point']} episodes per point", fontsize=11)
    p = Path(path)
    fig.savefig(p, dpi=90)
    return p


__all__ = ["AXES", "AXIS_NAMES", "EPISODES_PER_POINT", "NOMINAL", "ROBUSTNESS_SEED", "START_RANDOMIZATION",
           "STEP_SETPOINT", "mean_interval", "plot_robustness", "robustness_curves", "wilson_interval"]
