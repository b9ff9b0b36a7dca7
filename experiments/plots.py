"""Plots of flights and servo tests, and the figure helpers the other figure modules share: a
figure and its grid of axes (:func:`new_figure`, :func:`new_axes`), y limits fitted to the shown
values (:func:`fit_ylim`) and the per-scenario pitch response panel (:func:`pitch_response_panel`).
matplotlib's object API on an Agg canvas: no pyplot state, no global backend change, safe in a
notebook. Degrees at this edge only."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

LOW_AIRSPEED_M_S = 5.0  # below this the angle of attack (and so the coefficients and CP) is ill-defined
EVENT_STYLE = {"liftoff": "tab:green", "rail_exit": "tab:olive", "burnout": "tab:red", "tumble": "tab:purple",
               "apogee": "tab:brown"}


def new_figure(figsize: tuple[float, float], **kw: Any) -> Any:
    """A matplotlib ``Figure`` on its own Agg canvas (``fig.savefig`` works; nothing global is touched)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, **kw)
    FigureCanvasAgg(fig)
    return fig


def new_axes(nrows: int, ncols: int, figsize: tuple[float, float], **kw: Any) -> tuple[Any, np.ndarray]:
    """A :func:`new_figure` (constrained layout unless ``layout`` is given; other ``kw`` go to the
    ``Figure``) with an ``nrows`` x ``ncols`` grid of axes: ``(fig, axes)``, ``axes`` always a 2-D
    array (``axes[0, 0]`` for a single panel)."""
    kw.setdefault("layout", "constrained")
    fig = new_figure(figsize, **kw)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def burn_window_s(series: dict[str, np.ndarray], events: dict[str, float], margin_s: float | None = None) -> float:
    """End (s) of the powered-flight window the flight figure shows: burnout plus ``margin_s``
    (default the larger of 0.5 s and 15 % of the burn), or the whole log without a burnout."""
    t_end = float(series["t_s"][-1])
    burnout = events.get("burnout")
    if burnout is None or not math.isfinite(burnout):
        return t_end
    margin = max(0.5, 0.15 * burnout) if margin_s is None else margin_s
    return min(burnout + margin, t_end)


def _events(a: Any, events: dict[str, float], t_max: float, label: bool) -> None:
    """Dashed lines at the events up to ``t_max``, named at the top of the panel when ``label``."""
    for name, te in sorted(events.items(), key=lambda kv: kv[1]):
        if te is None or not math.isfinite(te) or te > t_max:
            continue
        color = EVENT_STYLE.get(name, "grey")
        a.axvline(te, color=color, lw=0.9, ls="--", alpha=0.8)
        if label:
            a.annotate(name.replace("_", " "), (te, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -2),
                       textcoords="offset points", rotation=90, va="top", ha="left", fontsize=8, color=color)


def fit_ylim(ax: Any, values: Sequence[np.ndarray], *, pad: float, floor: float,
             keep: np.ndarray | None = None) -> None:
    """Y limits fitted to the finite ``values`` (each masked by ``keep`` when given, e.g. the burn):
    their span, widened to at least ``floor`` (in the panel's unit), padded by ``pad`` times that
    span on each side. Nothing else is fitted, so other parts of a curve may leave the panel; with
    no finite value the limits stay as they are."""
    parts = [np.ravel(x if keep is None else np.asarray(x)[keep]) for x in values]
    v = np.concatenate(parts) if parts else np.zeros(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return
    lo, hi = float(v.min()), float(v.max())
    span = max(hi - lo, floor)
    ax.set_ylim(lo - pad * span, hi + pad * span)


def pitch_response_panel(ax: Any, curves: Sequence[tuple[Any, str, dict[str, Any]]], row: int,
                         burnout_s: float | None, setpoint_style: dict[str, Any]) -> None:
    """One scenario's panel of a response figure (bench, tune): the pitch (deg) against time since
    launch (s) in episode ``row`` of each rollout of ``curves`` ((rollout, legend label, line style
    keywords), drawn in that order) and the last one's setpoint, up to the last one's end.

    With ``burnout_s`` (s since launch) before that end, the coast after it (where attitude control
    ends) is shaded and the pitch scale is that of the burn (:func:`fit_ylim`): the curves may leave
    the panel there. The x axis ends there too; grid and tick size are set here, titles and legend
    are the caller's. A rollout here is anything with ``t_s`` (T+1,), ``steps`` (N,) and
    ``theta_rad`` / ``setpoint_rad`` (N, T+1), as :class:`rocket_env.envs.rollout.Rollout`."""
    if not curves:
        raise ValueError("pitch_response_panel: no curves; allowed: at least one (rollout, label, style)")
    shown = []
    for ro, label, style in curves:
        steps = int(ro.steps[row])
        t, th = ro.t_s[: steps + 1], np.degrees(ro.theta_rad[row, : steps + 1])
        ax.plot(t, th, label=label, **style)
        shown.append(th[t <= burnout_s] if burnout_s else th)
    last = curves[-1][0]
    steps = int(last.steps[row])
    t = last.t_s[: steps + 1]
    sp = np.degrees(last.setpoint_rad[row, : steps + 1])
    ax.plot(t, sp, label="setpoint", **setpoint_style)
    shown.append(sp[t <= burnout_s] if burnout_s else sp)
    t_end = float(t[-1])
    if burnout_s and burnout_s < t_end:
        ax.axvspan(burnout_s, t_end, color="0.5", alpha=0.12, lw=0, label="after burnout (coast; not to scale)")
        fit_ylim(ax, shown, pad=0.12, floor=1.0)
    ax.set_xlim(0.0, t_end)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=8)


def plot_flight(series: dict[str, np.ndarray], events: dict[str, float], title: str, path: Path,
                body_length_m: float | None = None, burn_margin_s: float | None = None) -> Path:
    """Six panels of one flight, ``series`` as written by ``fly --json`` (degrees, SI otherwise).

    Five panels show the powered flight (launch to burnout plus a margin, :func:`burn_window_s`),
    where the controller works: pitch angle and setpoint, actuator, pitch rate and angle of attack,
    aerodynamic coefficients, CP / CG with the thrust on its own axis. The trajectory panel shows the
    whole flight with the window shaded. The angle of attack, the coefficients and the CP are drawn
    where the airspeed exceeds :data:`LOW_AIRSPEED_M_S`; the CP is clipped to the body
    (``body_length_m``, default the log's largest CG x 1.2)."""
    t = np.asarray(series["t_s"])
    t_win = burn_window_s(series, events, burn_margin_s)
    w = t <= t_win + 1e-12
    tw = t[w]
    fast = np.asarray(series.get("airspeed_m_s", np.full(t.shape, np.inf)))[w] > LOW_AIRSPEED_M_S

    burnout = events.get("burnout")
    burn = tw <= (burnout if burnout is not None and math.isfinite(burnout) else t_win)

    def win(key: str, masked: bool = False) -> np.ndarray:
        v = np.asarray(series[key], dtype=float)[w]
        return np.where(fast, v, np.nan) if masked else v

    fig, ax = new_axes(3, 2, (13, 10))
    a = ax[0, 0]
    a.plot(tw, win("theta_deg"), label="pitch angle theta")
    a.plot(tw, win("setpoint_deg"), "--", label="setpoint")
    a.set_ylabel("deg")
    fit_ylim(a, [win("theta_deg"), win("setpoint_deg")], keep=burn, pad=0.15, floor=0.5)
    a.set_title("pitch angle (powered flight; scaled to the burn)")
    a = ax[0, 1]
    a.plot(tw, win("actuator_deg"), label="actuator")
    a.plot(tw, win("actuator_cmd_deg"), ":", label="command")
    a.set_ylabel("deg")
    a.set_title("actuator (mount / fin angle)")
    a = ax[1, 0]
    a.plot(tw, win("q_deg_s"), label="pitch rate Q (deg/s)")
    a.plot(tw, win("alpha_deg", masked=True), label=f"alpha (deg; airspeed > {LOW_AIRSPEED_M_S:g} m/s)")
    fit_ylim(a, [win("q_deg_s"), win("alpha_deg", masked=True)], keep=burn, pad=0.15, floor=0.5)
    a.set_title("pitch rate and angle of attack (scaled to the burn)")
    a = ax[1, 1]
    a.plot(t, series["altitude_m"], label="altitude")
    a.plot(t, series["downrange_m"], label="downrange")
    a.axvspan(0.0, t_win, color="tab:orange", alpha=0.08, label="window of the other panels")
    a.set_ylabel("m")
    a.set_title("trajectory (whole flight)")
    a = ax[2, 0]
    for k in ("cn", "ca", "cm"):
        a.plot(tw, win(k, masked=True), label=k.upper())
    fit_ylim(a, [win(k, masked=True) for k in ("cn", "ca", "cm")], keep=burn, pad=0.15, floor=0.5)
    a.set_title(f"aerodynamic coefficients (airspeed > {LOW_AIRSPEED_M_S:g} m/s; scaled to the burn)")
    a = ax[2, 1]
    length = body_length_m if body_length_m else 1.2 * float(np.max(series["cg_m"]))
    cp = win("cp_m", masked=True)
    a.plot(tw, np.clip(cp, 0.0, length), label="CP (clipped to the body)")
    a.plot(tw, win("cg_m"), label="CG")
    a.set_ylim(0.0, 1.05 * length)
    a.set_ylabel("m from the nose tip")
    a2 = a.twinx()
    a2.plot(tw, win("thrust_n"), "k", alpha=0.45, label="thrust (right axis)")
    a2.set_ylabel("thrust (N)")
    a2.set_ylim(bottom=0.0)
    a.set_title("CP, CG and thrust")
    h1, l1 = a.get_legend_handles_labels()
    h2, l2 = a2.get_legend_handles_labels()
    for i, a in enumerate(ax.flat):
        whole = a is ax[1, 1]
        _events(a, events, float(t[-1]) if whole else t_win, label=i < 2 or whole)
        a.grid(alpha=0.3)
        a.set_xlim(0.0, float(t[-1]) if whole else t_win)
        a.set_xlabel("t (s)")
        if a is ax[2, 1]:
            a.legend(h1 + h2, l1 + l2, loc="lower left", fontsize=8)
        elif whole:
            a.legend(loc="center", fontsize=8)
        else:
            a.legend(loc="best", fontsize=8)
    fig.suptitle(f"{title}: powered flight, 0-{t_win:.2f} s" if t_win < t[-1] else title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


def plot_servo(resp: np.ndarray, title: str, path: Path) -> Path:
    """Servo step response (S0-ACT-8): command and position against time, in degrees."""
    fig, axes = new_axes(1, 1, (7, 4))
    a = axes[0, 0]
    a.plot(resp[:, 0], np.degrees(resp[:, 1]), "--", label="latched command")
    a.plot(resp[:, 0], np.degrees(resp[:, 2]), label="servo position")
    a.set_xlabel("t (s)")
    a.set_ylabel("deg")
    a.set_title(title)
    a.grid(alpha=0.3)
    a.legend()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path
