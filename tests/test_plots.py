"""The figures: matplotlib's object API only (no backend switch, no pyplot), and the flight figure's window."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from experiments.plots import burn_window_s, plot_flight

ROOT = Path(__file__).resolve().parents[1]


def _series(n: int = 400, dt: float = 0.025) -> dict[str, np.ndarray]:
    t = np.arange(n) * dt
    burn = t < 3.45
    keys = ("theta_deg", "setpoint_deg", "actuator_deg", "actuator_cmd_deg", "q_deg_s", "alpha_deg", "altitude_m",
            "downrange_m", "cn", "ca", "cm")
    s: dict[str, np.ndarray] = {k: np.zeros(n) for k in keys}
    s["t_s"] = t
    s["theta_deg"] = np.where(burn, 2.0 * np.sin(t), -400.0 * (t - 3.45))  # a tumble after burnout
    s["airspeed_m_s"] = 15.0 * t
    s["cp_m"] = np.where(t > 3.6, 1e3, 0.3)  # spikes far off the body, inside the figure's window
    s["cg_m"] = np.full(n, 0.55)
    s["thrust_n"] = np.where(burn, 15.0, 0.0)
    return s


def test_burn_window_is_burnout_plus_a_margin():
    s = _series()
    assert burn_window_s(s, {"burnout": 3.45}) == 3.45 + 0.5175
    assert burn_window_s(s, {"burnout": 3.45}, margin_s=0.2) == 3.45 + 0.2
    assert burn_window_s(s, {}) == s["t_s"][-1]  # no burnout: the whole log
    assert burn_window_s(s, {"burnout": 9.9}) == s["t_s"][-1]


def test_flight_figure_written(tmp_path, monkeypatch):
    from experiments import plots

    made = []
    new_axes = plots.new_axes
    monkeypatch.setattr(plots, "new_axes", lambda *a, **kw: made.append(new_axes(*a, **kw)) or made[-1])
    events = {"liftoff": 0.1, "burnout": 3.45, "tumble": 4.3, "apogee": 5.8}
    s = _series()
    p = plot_flight(s, events, "synthetic", tmp_path / "f" / "flight.png", body_length_m=0.8)
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    (_, ax), = made
    window = burn_window_s(s, events)
    for a in ax.flat:  # five panels show the powered flight, the trajectory the whole flight
        assert a.get_xlim() == ((0.0, float(s["t_s"][-1])) if a is ax[1, 1] else (0.0, window))
    pitch = ax[0, 0]
    assert pitch.get_ylim()[0] > -10.0  # scaled to the burn's +-2 deg, not the tumble's -400 deg/s after it
    cp = np.asarray(ax[2, 1].get_lines()[0].get_ydata())
    assert np.nanmax(cp) == 0.8 and ax[2, 1].get_ylim() == (0.0, 1.05 * 0.8)  # the spike clipped to the body


def test_plotting_leaves_the_backend_alone_and_pyplot_unimported(tmp_path):
    """A notebook's backend (here svg, chosen before the import) survives importing and plotting."""
    code = (
        "import sys, matplotlib\n"
        "matplotlib.use('svg')\n"
        "from pathlib import Path\n"
        "import numpy as np\n"
        "from experiments import plots, bench_plots, tune_plots\n"
        "r = np.column_stack([np.linspace(0, 0.2, 20), np.ones(20) * 0.03, np.linspace(0, 0.03, 20)])\n"
        f"plots.plot_servo(r, 'servo', Path({str(tmp_path)!r}) / 's.png')\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "from experiments import margin_plots, robustness  # python-control imports pyplot: harmless\n"
        "assert matplotlib.get_backend() == 'svg', matplotlib.get_backend()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


PYPLOT_USE = re.compile(r"^\s*(import matplotlib\.pyplot|from matplotlib import pyplot|from matplotlib\.pyplot import)"
                        r"|\bplt\.", re.M)


def test_no_module_switches_the_backend_or_uses_pyplot_state():
    offenders = []
    for pkg in ("rocket_env", "tuners", "agents", "experiments", "examples"):
        for f in (ROOT / pkg).rglob("*.py"):
            text = f.read_text(encoding="utf-8")
            if "matplotlib.use(" in text:
                offenders.append(f"{f}: matplotlib.use")
            # the one pyplot user is the human render mode's window (it needs an interactive backend);
            # the figure modules' docstrings say "no pyplot", so the check is on the code, not the word
            if PYPLOT_USE.search(text) and f.name != "drawing.py":
                offenders.append(f"{f}: pyplot")
    assert offenders == []
    assert PYPLOT_USE.search((ROOT / "rocket_env" / "envs" / "drawing.py").read_text(encoding="utf-8"))


def _rollout(n_rows: int, n_t: int = 80, dt: float = 0.05):
    from types import SimpleNamespace

    t = np.arange(n_t) * dt
    theta = np.radians(np.tile(np.where(t < 3.45, np.sin(t), -40.0 * (t - 3.45)), (n_rows, 1)))
    return SimpleNamespace(t_s=t, steps=np.full(n_rows, n_t - 1), theta_rad=theta, setpoint_rad=np.zeros_like(theta))


def test_tune_figures_written(tmp_path):
    from types import SimpleNamespace

    from experiments.tune_plots import tune_plots

    ro = _rollout(2)
    result = {
        "rocket": "demo", "scenarios": "tiny", "family": "pid", "method": "bayes", "baseline_cost": 4.0,
        "validation_cost": 1.5, "convergence": {"best_cost": [40.0, 20.0, 13.0], "wall_s": [1.0, 2.0, 3.0]},
        "_history": SimpleNamespace(cost=[40.0, 80.0, 13.0]),
        "_rollouts": {"tuned": ro, "baseline": ro},
        "validation": {"scenarios": [{"name": "a", "cost": 1.0, "episodes": 1}, {"name": "b", "cost": 2.0,
                                                                                  "episodes": 1}]},
        "baseline": {"scenarios": [{"cost": 3.0}, {"cost": 5.0}]},
        "margins_across_burn": [{"t_s": 0.5 * k, "phase_margin_deg": 30.0 + k, "gain_margin_db": 6.0,
                                 "gain_margin_lower_db": -10.0} for k in range(5)],
    }
    objective = SimpleNamespace(names=("kp", "ki", "kd"), rocket=None)
    paths = tune_plots(result, objective, tmp_path, landscape=False)
    assert [p.name for p in paths] == ["responses.png", "convergence.png", "margins.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in paths)


def test_bench_figures_written(tmp_path):
    from types import SimpleNamespace

    from experiments.bench_plots import plot_costs, plot_responses

    scen = SimpleNamespace(scenarios=[SimpleNamespace(name="hold", validation_seeds=[7])])
    p = plot_responses({"PID": _rollout(1), "LQR": _rollout(1)}, scen, tmp_path / "r.png", burnout_s=3.45)
    rng = np.random.default_rng(0)
    rows = [{"name": n, "episode_costs": rng.lognormal(0.0, 1.5, 40).tolist(), "mean_cost": 2.0,
             "cost_ci95": [1.5, 2.5]} for n in ("PID", "LQR")] + [{"name": "RL", "available": False}]
    c = plot_costs(rows, tmp_path / "c.png", title="demo on tiny")
    assert p.read_bytes()[:4] == b"\x89PNG" and c.read_bytes()[:4] == b"\x89PNG"


def test_fit_ylim_fits_the_kept_values_with_pad_and_floor():
    from experiments.plots import fit_ylim, new_axes

    _, axes = new_axes(1, 3, (6.0, 2.0))
    assert axes.shape == (1, 3)
    a, b, c = axes[0]
    keep = np.array([True, True, False])
    fit_ylim(a, [np.array([0.0, 2.0, 50.0]), np.array([1.0, np.nan, -50.0])], keep=keep, pad=0.1, floor=0.5)
    assert a.get_ylim() == (-0.2, 2.2)  # span 2 from the kept values, 0.1 x 2 either side
    fit_ylim(b, [np.array([1.0, 1.2])], pad=0.5, floor=1.0)
    assert b.get_ylim() == (0.5, 1.7)  # the span widened to the floor (1.0), then padded
    before = c.get_ylim()
    fit_ylim(c, [np.array([np.nan])], pad=0.1, floor=1.0)
    fit_ylim(c, [], pad=0.1, floor=1.0)
    assert c.get_ylim() == before  # nothing finite: the limits stay


def test_response_panel_scales_to_the_burn_and_shades_the_coast():
    import pytest

    from experiments.plots import new_axes, pitch_response_panel

    long_ro, short_ro = _rollout(2), _rollout(2)
    short_ro.steps = np.array([30, 79])  # episode 0 ends at 1.5 s, before the burnout
    _, axes = new_axes(2, 1, (6.0, 4.0))
    a, b = axes[:, 0]
    pitch_response_panel(a, [(long_ro, "A", {"lw": 1.3}), (long_ro, "B", {"ls": "--"})], 1, 3.45, {"color": "k"})
    assert a.get_xlim() == (0.0, 3.95)
    assert [line.get_label() for line in a.get_lines()] == ["A", "B", "setpoint"]
    t = long_ro.t_s
    burn = np.concatenate([np.degrees(long_ro.theta_rad[1])[t <= 3.45], [0.0]])  # with the setpoint (0)
    span = burn.max() - burn.min()  # about 1.26 deg: the burn's sin t, not the tumble's -20 deg after it
    assert a.get_ylim() == pytest.approx((burn.min() - 0.12 * span, burn.max() + 0.12 * span))
    assert [p.get_label() for p in a.patches] == ["after burnout (coast; not to scale)"]
    pitch_response_panel(b, [(long_ro, "A", {}), (short_ro, "B", {})], 0, 3.45, {})
    assert b.get_xlim() == (0.0, 1.5) and not b.patches  # the last rollout's end; no coast shown
    with pytest.raises(ValueError, match="no curves"):
        pitch_response_panel(b, [], 0, None, {})
