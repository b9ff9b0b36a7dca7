"""The tuner benchmark: its refined optimum is cached with a fingerprint of the objective, a rerun
reads it back instead of flying it, a changed objective is noticed, and the searches' figures
relate to it as stated."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from experiments.tune_benchmark import (
    REFRESH_COMMAND,
    fingerprint,
    fingerprint_matches,
    load_optimum,
    optimum_path,
    tuner_benchmark,
)
from rocket_env.envs.scenarios import load_scenarios, scenario_path
from tuners.objective import DEFAULT_CONSTRAINTS, Objective
from tuners.tune import default_bounds

SMALL = {"starts": 1, "polish_budget": 30, "nm_starts": 1, "nm_budget": 20}


def test_the_cache_is_named_by_rocket_and_scenario_set(tmp_path):
    p = optimum_path("TVC demo (66 mm, Estes F15)", "tvc-default", tmp_path)
    assert p == tmp_path / "tvc-demo-66-mm-estes-f15__tvc-default.json"
    assert load_optimum("TVC demo (66 mm, Estes F15)", "tvc-default", tmp_path) is None


def test_a_fingerprint_tells_a_changed_objective(tvc_rocket):
    scen = load_scenarios(scenario_path("tiny"))
    names = ("kp", "ki", "kd")
    b = default_bounds(tvc_rocket, names)
    fp = fingerprint(Objective(tvc_rocket, scen, names=names, constraints=DEFAULT_CONSTRAINTS), b)
    assert fingerprint_matches(fp, json.loads(json.dumps(fp)))
    assert not fingerprint_matches(fp, fingerprint(Objective(tvc_rocket, scen, names=names), b))  # no margins
    moved = copy.deepcopy(fp)
    moved["probes"][0]["cost"] *= 1.0 + 1e-6  # what a change in the simulator or the constraint looks like
    assert not fingerprint_matches(fp, moved)


@pytest.mark.slow
def test_the_benchmark_caches_its_optimum_and_compares_the_searches_with_it(tmp_path):
    kw = {"scenarios": "tiny", "points": 3, "grid_budget": 20, "grid_max_budget": 40, "budget": 9, "seeds": (0,),
          "work": tmp_path / "work", "cache": tmp_path / "cache", "progress": False, "optimum_options": SMALL}
    res = tuner_benchmark(**kw)
    opt = res["optimum"]
    cached = json.loads(optimum_path(res["rocket"], res["scenarios"], tmp_path / "cache").read_text())
    assert cached["gains"] == opt["gains"] and cached["refresh_command"] == REFRESH_COMMAND
    assert opt["cost"] <= opt["dense_grid"]["cost"]  # the polish only ever keeps a lower cost
    assert all(opt["cost"] <= p["cost"] for p in opt["polish"] + opt["nelder_mead"])
    for row in [*res["grid"], res["grid"][0]["flown_on"], *res["bayes"]]:
        assert row["tune_gap"] == pytest.approx(row["best_cost"] / opt["cost"] - 1.0, rel=1e-12)
        assert row["validation_gap"] == pytest.approx(row["validation_cost"] / opt["validation_cost"] - 1.0)
        n2 = row["evaluations_to_2pct"]
        assert (n2 is None) == (row["tune_gap"] > 0.02) and (n2 is None or n2 <= row["evaluations"])
    grid = res["grid"][0]
    assert grid["evaluations"] == 20 and grid["flown_on"]["evaluations"] <= 40
    assert grid["flown_on"]["best_cost"] <= grid["best_cost"]  # the bench's run is the longer run's prefix
    (tmp_path / "work" / "gone").mkdir()
    for folder in (tmp_path / "work").glob("optimum_*"):
        folder.rename(tmp_path / "work" / "gone" / folder.name)  # a rerun must not need the checkpoints
    again = tuner_benchmark(**kw)
    assert again["optimum_cache"] == str(optimum_path(res["rocket"], res["scenarios"], tmp_path / "cache"))
    assert again["optimum"]["cost"] == opt["cost"] and not list((tmp_path / "work").glob("optimum_*"))
    assert again["grid"][0]["best_cost"] == grid["best_cost"]


def test_the_cached_optimum_of_the_default_rocket_is_the_current_objectives(tvc_rocket):
    """The cache the README's tuner figures come from: its fingerprint is today's objective's and its
    gains still cost what it says (else rerun the benchmark)."""
    scen = load_scenarios(scenario_path(None, tvc_rocket))
    doc = load_optimum(tvc_rocket.name, scen.name)
    assert doc is not None, f"no cached refined optimum; run {REFRESH_COMMAND}"
    names = tuple(doc["fingerprint"]["names"])
    ob = Objective(tvc_rocket, scen, names=names, constraints=DEFAULT_CONSTRAINTS)
    fp = fingerprint(ob, default_bounds(tvc_rocket, names))
    assert fingerprint_matches(doc["fingerprint"], fp), f"the objective changed since the cache; run {REFRESH_COMMAND}"
    cost = ob.evaluate(np.array([[doc["gains"][n] for n in names]])).cost[0]
    assert cost == pytest.approx(doc["cost"], rel=1e-7)
    assert doc["cost"] <= doc["dense_grid"]["cost"]
