"""The parts of ``rocket-env perf`` that are not timings: the flown-substep count, the flat figures,
the targets and their text. Speeds are never asserted (they belong to the benchmark); the
end-to-end runs are in test_cli.py."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import perf
from experiments.perf import FIGURE_KEYS, TARGETS, figures_of, flown_substeps, format_targets, targets_of
from rocket_env.config import load_rocket
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.sim import simulate


@pytest.mark.parametrize("log", [True, False])
def test_flown_substeps_counts_the_ticks_flown_not_the_initial_log_row(log):
    rocket = load_rocket(None)
    ticks = 7
    duration = ticks * rocket.simulation.controller_dt_s
    flight = simulate(rocket, SeedPID.for_rocket(rocket), n=2, rng=np.random.default_rng(0), duration_s=duration,
                      log=log)
    assert flown_substeps(flight, rocket.simulation.substeps) == 2 * ticks * rocket.simulation.substeps


def _figures(**over):
    fig = {"simulate_substeps_per_s": 300.0, "single_substeps_per_s": 400.0, "objective_env_steps_per_s": 50.0,
           "vector_env_steps_per_s": 40.0, "physics_substeps_per_env_step": 10.0, "batch_substeps_per_s": 500.0,
           "sb3_env_steps_per_s": 39.0, "cold_start_s": 4.0, "fly_process_s": 0.5, "cartpole_process_s": 0.25,
           "load_average": [0.5, 0.7], "cpu_count": 2}
    fig.update(over)
    return fig


def test_targets_are_ratios_of_the_runs_figures():
    rows = {t["name"]: t for t in targets_of(_figures())}
    assert list(rows) == [t[0] for t in TARGETS]
    assert rows["simulate / single rocket substeps"]["value"] == pytest.approx(0.75)
    assert rows["objective / vector env steps"]["value"] == pytest.approx(1.25)
    assert rows["vector env x substeps / batch substeps"]["value"] == pytest.approx(0.8)  # 40 x 10 / 500
    assert rows["vector env x substeps / batch substeps"]["met"] is False
    assert rows["SB3 / vector env steps"]["value"] == pytest.approx(0.975)
    assert rows["cold start (s)"] == {"name": "cold start (s)", "value": 4.0, "op": "<=", "target": 5.0, "met": True}
    assert rows["fly process / CartPole process"]["value"] == pytest.approx(2.0)
    # a skipped figure: the target is listed, not measured; a missing one: the target is left out
    rows = {t["name"]: t for t in targets_of(_figures(cold_start_s=None))}
    assert rows["cold start (s)"]["value"] is None and rows["cold start (s)"]["met"] is None
    assert [t["name"] for t in targets_of({"sb3_env_steps_per_s": 1.0, "vector_env_steps_per_s": 1.0})] == [
        "SB3 / vector env steps"]


def test_the_load_line_only_when_a_target_is_missed_on_a_busy_machine():
    def text(floors_met=True, **over):
        fig = _figures(**over)
        return format_targets({"figures": fig, "targets": targets_of(fig), "floors_met": floors_met})

    busy = "load 3.10 on 2 cores: the load likely explains what is missed; rerun on an idle machine"
    assert "NOT MET" in text() and "load " not in text()  # missed, but the machine is quiet
    assert busy in text(load_average=[1.0, 3.1])
    met = {"batch_substeps_per_s": 400.0, "load_average": [3.1, 1.0]}
    assert "NOT MET" not in text(**met) and "load " not in text(**met)
    assert busy in text(floors_met=False, **met)  # a missed floor counts as well
    assert "cold start (s)" in text(cold_start_s=None) and "not measured" in text(cold_start_s=None)


def test_figures_of_flattens_the_sections():
    phys = {"simulate_substeps_per_s": 1.0, "single_substeps_per_s": 2.0, "batch_substeps_per_s": 3.0,
            "cached_startup_s": 0.5}
    env = {"vector_env_steps_per_s": 4.0, "sb3_vec_env_steps_per_s": 5.0, "cartpole_steps_per_s": 6.0,
           "physics_substeps_per_env_step": 10.0}
    fig = figures_of({"physics": phys, "env": env, "tuner": {"tuner_env_steps_per_s": 7.0},
                      "processes": {"fly_process_s": 1.5, "cartpole_process_s": 0.3}})
    assert list(fig) == list(FIGURE_KEYS)
    assert fig["cold_start_s"] is None and fig["warm_start_s"] == 0.5
    assert fig["objective_env_steps_per_s"] == 7.0 and fig["sb3_env_steps_per_s"] == 5.0
    assert set(figures_of({"env": env})) == {"vector_env_steps_per_s", "sb3_env_steps_per_s", "cartpole_steps_per_s",
                                             "physics_substeps_per_env_step"}


PHYSICS = {"single_substeps_per_s": 1.0, "batch_substeps_per_s": 2.0, "batch_size": 8, "threads": 2,
           "batch_serial_substeps_per_s": 1.0, "parallel_speedup": 2.0, "simulate_substeps_per_s": 1.0,
           "simulate_substeps": 10, "simulate_flight_s": 10.0, "simulate_build_model_s": 0.1}


@pytest.mark.parametrize("load, cores, busy", [((3.1, 3.3), 2, True), ((0.4, 1.9), 2, False),
                                                ((1.2, 1.0), 2, True), ((0.2, 2.5), 2, True), ((1.5, 3.0), 4, False)])
def test_perf_reports_the_load_and_says_when_it_explains_a_missed_floor(monkeypatch, load, cores, busy):
    """The rule: start load > half the cores, or end load > the cores (the run's own threads are at most
    one a core). The physics figures here are far below the floors."""
    loads = iter(load)
    monkeypatch.setattr(perf.os, "getloadavg", lambda: (next(loads), 0.0, 0.0))
    monkeypatch.setattr(perf.os, "cpu_count", lambda: cores)
    monkeypatch.setattr(perf, "physics_benchmark", lambda **kw: dict(PHYSICS))
    res = perf.run_perf("physics", quick=True, startup=False)
    assert res["figures"]["load_average"] == list(load) and res["figures"]["cpu_count"] == cores
    assert res["floors_met"] is False
    text = perf.format_perf("physics", res)
    assert f"machine: {cores} cores, load average (1 min) {load[0]:.2f} at the start, {load[1]:.2f} at the end" in text
    note = f"floors: NOT MET (load {max(load):.2f} on {cores} cores: the load likely explains it; rerun on an idle"
    assert (note in text) is busy
    assert "floors: NOT MET" in text


def test_perf_floors_met_says_nothing_of_the_load(monkeypatch):
    loads = iter((5.0, 5.0))
    monkeypatch.setattr(perf.os, "getloadavg", lambda: (next(loads), 0.0, 0.0))
    fast = dict(PHYSICS, single_substeps_per_s=1e9, batch_substeps_per_s=1e9, simulate_substeps_per_s=1e9)
    monkeypatch.setattr(perf, "physics_benchmark", lambda **kw: fast)
    text = perf.format_perf("physics", perf.run_perf("physics", quick=True, startup=False))
    assert "floors: met" in text and "likely explains" not in text and "machine:" in text
