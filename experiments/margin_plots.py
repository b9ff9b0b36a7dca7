"""Bode, Nyquist and root-locus PNGs of a SISO loop, with the margins of
:func:`rocket_env.linear.margins.loop_margins` marked on them, and the margins along the whole burn
(:func:`rocket_env.linear.burn_margins.pid_burn_margins` and its state-feedback twin) against time.

The curves come from python-control (``frequency_response``, ``nyquist_response``,
``root_locus_map``); the marks and titles (crossovers, gain candidates, the Nyquist counts P, N, Z)
from ``loop_margins``. A loop is a python-control ``TransferFunction`` or ``StateSpace``, continuous
or discrete, in the negative unity feedback convention of ``loop_margins``. Frequencies are drawn in
Hz, phases in degrees (this edge only). Each figure is a matplotlib ``Figure`` on its own Agg canvas:
no pyplot state, no global backend change.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import control
import numpy as np

from experiments.plots import new_axes
from rocket_env.linear.burn_margins import BurnCheckTimes, BurnMargins
from rocket_env.linear.margins import loop_margins

__all__ = ["plot_bode", "plot_burn_margins", "plot_nyquist", "plot_root_locus"]


def _save(fig: Any, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110, format="png")
    return p


def _fmt(x: float, unit: str = "") -> str:
    return "n/a" if math.isnan(x) else (("+" if x > 0 else "-") + "inf" if math.isinf(x) else f"{x:.3g}{unit}")


def _dt(L: Any) -> float:
    """The loop's sample period (s), 0.0 for a continuous loop."""
    return 0.0 if L.dt is None or L.dt is True or L.dt == 0 else float(L.dt)


def plot_bode(L: Any, path: str | Path, *, omega: Sequence[float] | np.ndarray | None = None) -> Path:
    """Bode magnitude (dB) and phase (deg, unwrapped) against frequency (Hz) as a PNG, with the gain
    crossovers, the phase margin, the gain-margin candidates and (discrete) the Nyquist frequency marked.

    Parameters
    ----------
    L : the loop (python-control ``TransferFunction`` or ``StateSpace``).
    path : the PNG to write (folders are created).
    omega : frequencies (rad/s, > 0) for the curve and the margins; default python-control's grid
        (to π/dt for a discrete loop) for the curve and ``loop_margins``' own grid for the marks.

    Returns
    -------
    The path written.
    """
    m = loop_margins(L, omega=omega)
    resp = control.frequency_response(L, None if omega is None else np.asarray(omega, dtype=float))
    w, v = np.asarray(resp.omega), np.ravel(resp.complex)
    ok = np.isfinite(v) & (v != 0)
    hz, v = w[ok] / (2 * math.pi), v[ok]
    fig, axes = new_axes(2, 1, (7.5, 6.5))
    ax1, ax2 = axes[:, 0]
    mag_db = 20 * np.log10(np.abs(v))
    phase = np.degrees(np.unwrap(np.angle(v)))
    ax1.semilogx(hz, mag_db, "b-", label="|L|")
    ax1.axhline(0.0, color="k", lw=0.7)
    ax1.set_ylabel("|L| (dB)")
    ax2.semilogx(hz, phase, "b-", label="phase of L")
    ax2.set_ylabel("phase L (deg)")
    ax2.set_xlabel("frequency (Hz)")
    lhz = np.log(hz)

    def at(curve: np.ndarray, f_hz: float) -> float:
        return float(np.interp(math.log(f_hz), lhz, curve))

    for i, c in enumerate(m.crossovers):
        for ax in (ax1, ax2):
            ax.axvline(c.freq_hz, color="g", ls="--", lw=0.8, label="gain crossover (|L| = 0 dB)" if i == 0 else None)
        if math.isfinite(c.phase_margin_deg) and hz.size and hz[0] <= c.freq_hz <= hz[-1]:
            ph = at(phase, c.freq_hz)
            ref = ph - c.phase_margin_deg  # the -180 deg (mod 360) line the margin is measured to
            best = c.freq_hz == m.crossover_hz
            ax2.plot([c.freq_hz, c.freq_hz], [ref, ph], "g-", lw=2.5 if best else 1.2,
                     label=f"phase margin {c.phase_margin_deg:.3g}° at {c.freq_hz:.3g} Hz")
            ax2.plot([c.freq_hz], [ph], "go", ms=5)
            ax2.axhline(ref, color="0.4", ls=":", lw=0.9, label=f"{ref:+.0f}° (-180° mod 360°)" if i == 0 else None)
    cand = [g for g in m.gain_candidates if 0 < g.freq_hz < math.inf]
    if cand:
        ax1.plot([g.freq_hz for g in cand], [-g.gain_db for g in cand], "rv", ms=6, ls="none",
                 label="phase crossings (gain-margin candidates)")
    for gm, w_gm, name in ((m.gain_margin_db, m.gain_margin_rad_s, "gain margin"),
                           (m.gain_margin_lower_db, m.gain_margin_lower_rad_s, "lower gain margin")):
        f = w_gm / (2 * math.pi) if math.isfinite(w_gm) else math.nan
        if math.isfinite(gm) and math.isfinite(f) and f > 0:
            ax1.plot([f, f], [-gm, 0.0], "r-", lw=2.0 if name == "gain margin" else 1.0,
                     label=f"{name} {gm:+.3g} dB at {f:.3g} Hz")
    if m.dt:
        for ax in (ax1, ax2):
            ax.axvline(0.5 / m.dt, color="tab:purple", ls="-.", lw=0.9, label=f"Nyquist frequency {0.5 / m.dt:g} Hz")
    ax1.set_title(
        f"PM {_fmt(m.phase_margin_deg, '°')} at {_fmt(m.crossover_hz, ' Hz')}, "
        f"GM {_fmt(m.gain_margin_db, ' dB')} / {_fmt(m.gain_margin_lower_db, ' dB')}, "
        f"{'stable' if m.stable else 'UNSTABLE'}"
    )
    for ax, where in ((ax1, "lower left"), (ax2, "lower center")):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc=where, fontsize=7.5, framealpha=0.85)
    return _save(fig, path)


def _compress(x: np.ndarray, r0: float = 3.0) -> np.ndarray:
    """Radial compression beyond |L| = r0 (monotone, so encirclements of -1 are unchanged)."""
    r = np.abs(x)
    with np.errstate(all="ignore"):
        scale = np.where(r > r0, r0 * (1.0 + np.log(r / r0)) / r, 1.0)
    return x * scale


def plot_nyquist(L: Any, path: str | Path, *, omega: Sequence[float] | np.ndarray | None = None) -> Path:
    """Nyquist curve of L (ω > 0 solid, its mirror dashed; radius compressed beyond |L| = 3) as a PNG,
    with -1, the unit circle and the counts P, N, Z = P + N and the closed-loop Z of ``loop_margins``.

    The curve is python-control's ``nyquist_response`` (its contour indents to the right of poles on
    the boundary); the counts in the title are ``loop_margins``' (its own contour), which also flags a
    disagreement with the closed-loop poles.

    Parameters
    ----------
    L : the loop (python-control ``TransferFunction`` or ``StateSpace``).
    path : the PNG to write (folders are created).
    omega : frequencies (rad/s, > 0) for the curve and the margins; default: the libraries' own grids.

    Returns
    -------
    The path written.
    """
    m = loop_margins(L, omega=omega)
    with warnings.catch_warnings():  # the counts that matter are loop_margins', in the title
        warnings.simplefilter("ignore")
        resp = control.nyquist_response(L, None if omega is None else np.asarray(omega, dtype=float),
                                        warn_encirclements=False)
    v = np.ravel(resp.response)
    v = v[np.isfinite(v)]
    c = _compress(v)
    fig, axes = new_axes(1, 1, (6.5, 6.0))
    ax = axes[0, 0]
    ax.plot(c.real, c.imag, "b-", lw=1.2, label="ω > 0")
    ax.plot(c.real, -c.imag, "b--", lw=0.8, label="ω < 0")
    t = np.linspace(0, 2 * math.pi, 200)
    ax.plot(np.cos(t), np.sin(t), color="0.6", lw=0.6)
    r_max = 3.0 * (1.0 + math.log(max(1.0, float(np.max(np.abs(v))) / 3.0))) if v.size else 3.0
    ax.plot(r_max * np.cos(t), r_max * np.sin(t), color="0.85", lw=0.6)
    ax.plot([-1.0], [0.0], "r+", ms=14, mew=2, label="-1")
    ax.set_aspect("equal", adjustable="datalim")
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("Re L (compressed beyond |L| = 3)")
    ax.set_ylabel("Im L")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(
        f"P = {m.open_loop_unstable} (+{m.open_loop_boundary} on boundary), N = {m.nyquist_encirclements}, "
        f"Z = P + N = {m.nyquist_closed_loop_unstable}; poles: Z = {m.closed_loop_unstable}"
        f"{'' if m.nyquist_agrees else ' (DISAGREE)'}",
        fontsize=9,
    )
    return _save(fig, path)


def plot_root_locus(L: Any, path: str | Path, gains: Sequence[float] | np.ndarray | None = None) -> Path:
    """Root locus: closed-loop poles of k·L for the multipliers ``gains`` as a PNG, in the s-plane
    (continuous) or the z-plane with the unit circle (discrete); open-loop poles x, zeros o, the nominal
    k = 1 poles as squares.

    Parameters
    ----------
    L : the loop (python-control ``TransferFunction`` or ``StateSpace``).
    path : the PNG to write (folders are created).
    gains : loop-gain multipliers (finite, > 0); default 400 values, 1e-3 .. 1e3, log spaced.

    Returns
    -------
    The path written.
    """
    ks = np.logspace(-3, 3, 400) if gains is None else np.asarray(gains, dtype=float).ravel()
    if ks.size == 0 or not np.all(np.isfinite(ks)) or np.any(ks <= 0):
        raise ValueError("gains: allowed: a non-empty array of finite multipliers > 0")
    dt = _dt(L)
    with warnings.catch_warnings():  # a state-space loop goes through its transfer function here
        warnings.simplefilter("ignore")
        loci = np.asarray(control.root_locus_map(L, gains=ks).loci)  # (gains, branches)
    col = np.repeat(np.log10(ks)[:, None], loci.shape[1], axis=1)
    shown = np.isfinite(loci)
    P, C = loci[shown], col[shown]
    poles = np.asarray(L.poles(), dtype=complex)
    zeros = np.asarray(L.zeros(), dtype=complex)
    zeros = zeros[np.isfinite(zeros) & (np.abs(zeros) < 1e12 * max(1.0, float(np.max(np.abs(poles), initial=1.0))))]
    nominal = np.asarray(loop_margins(L).closed_loop_poles, dtype=complex)  # empty for an ill-posed loop
    fig, axes = new_axes(1, 1, (6.5, 6.0))
    ax = axes[0, 0]
    sc = ax.scatter(P.real, P.imag, c=C, s=3, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="log10 k")
    ax.plot(poles.real, poles.imag, "kx", ms=9, mew=2, label="open-loop poles")
    if zeros.size:
        ax.plot(zeros.real, zeros.imag, "ko", mfc="none", ms=8, label="zeros")
    if nominal.size:
        ax.plot(nominal.real, nominal.imag, "rs", mfc="none", ms=9, mew=1.5, label="k = 1")
    ref = np.concatenate([poles, nominal] + ([] if dt else [zeros]))
    ref = ref[np.isfinite(ref)]
    if dt:
        t = np.linspace(0, 2 * math.pi, 300)
        ax.plot(np.cos(t), np.sin(t), "k-", lw=0.7)
        lim = max(1.3, 1.2 * float(np.max(np.abs(ref), initial=1.0)))
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
    else:
        ax.axvline(0, color="k", lw=0.7)
        lim = 1.5 * max(1.0, float(np.max(np.abs(ref), initial=1.0)))
        ax.set_xlabel("Re s (rad/s)")
        ax.set_ylabel("Im s (rad/s)")
    ax.set_xlim(-lim, lim if dt else 0.5 * lim)
    ax.set_ylim(-lim, lim)
    ax.axhline(0, color="k", lw=0.5)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"root locus of k·L, k = {ks.min():.3g} .. {ks.max():.3g}")
    return _save(fig, path)


def plot_burn_margins(bm: BurnMargins, path: str | Path, *, times: BurnCheckTimes | None = None,
                      title: str = "") -> Path:
    """Phase margin (deg), upper and lower gain margins (dB) and delay margin (ms) at every check
    time of the dense burn sweep as a PNG, each minimum marked and labelled with its time, the
    unstable times as red crosses and (with ``times``) the thrust peak, the steepest thrust change
    and the start of tail-off as vertical lines.

    Parameters
    ----------
    bm : the sweep's result.
    path : the PNG to write (folders are created).
    times : the check times of the sweep (for the special times), e.g. ``plant.times``.
    title : a line above the panels (the controller, say).

    Returns
    -------
    The path written.
    """
    def finite(v: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(v), v, np.nan)

    t = bm.t_s
    fig, grid = new_axes(3, 1, (7.5, 7.5))
    axes = grid[:, 0]
    panels = [
        (axes[0], [(bm.phase_margin_deg, "phase margin", "b")], "phase margin (deg)",
         [(bm.min_phase_margin_deg, bm.min_phase_margin_t_s, "{:.1f}°")]),
        (axes[1], [(bm.gain_margin_db, "upper", "b"), (bm.gain_margin_lower_db, "lower (gain reduction)", "m")],
         "gain margin (dB)", [(bm.min_gain_margin_db, bm.min_gain_margin_t_s, "+{:.2f} dB"),
                              (bm.worst_lower_gain_margin_db, bm.worst_lower_gain_margin_t_s, "{:.2f} dB")]),
        (axes[2], [(bm.delay_margin_s * 1e3, "delay margin", "b")], "delay margin (ms)",
         [(bm.min_delay_margin_s * 1e3, bm.min_delay_margin_t_s, "{:.1f} ms")]),
    ]
    for ax, curves, label, minima in panels:
        for values, name, colour in curves:
            ax.plot(t, finite(values), "-", color=colour, lw=1.2, label=name)
        for value, at, fmt in minima:
            if math.isfinite(value) and math.isfinite(at):
                ax.plot([at], [value], "ro", ms=6)
                ax.annotate(f"{fmt.format(value)} at {at:.3g} s", (at, value), textcoords="offset points",
                            xytext=(6, 6), fontsize=8, color="r")
        if not bm.all_stable:
            ax.plot(bm.unstable_t_s, np.zeros(bm.unstable_t_s.shape), "rx", ms=7, label="unstable")
        if times is not None:
            for at, style in ((times.thrust_peak_s, "--"), (times.steepest_thrust_change_s, ":"),
                              (times.tail_off_start_s, "-.")):
                ax.axvline(at, color="0.5", ls=style, lw=0.8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if len(curves) > 1 or not bm.all_stable:
            ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t since launch (s)" + ("; lines: thrust peak --, steepest change :, tail-off -."
                                                 if times is not None else ""))
    verdict = "stable at every check time" if bm.all_stable else f"UNSTABLE at {bm.unstable_t_s.size} time(s)"
    axes[0].set_title((title + "\n" if title else "") + f"{t.size} check times, {verdict}", fontsize=9)
    return _save(fig, path)
