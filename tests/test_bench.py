"""`rocket-env bench` end to end on the built-in tiny scenario set, and its markdown table."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from experiments.bench_metrics import margin_table
from experiments.cli import main


@pytest.mark.slow
def test_bench_on_a_tiny_set_writes_table_json_and_plots(tmp_path, capsys):
    out = tmp_path / "bench"
    rc = main(["bench", "--scenarios", "tiny", "--grid-budget", "8", "--bayes-budget", "4", "--out", str(out),
               "--quiet"])
    captured = capsys.readouterr()
    text = captured.out
    assert rc == 0
    for phase in ("tune grid", "tune bayes", "robust design", "margins along", "validation flights"):
        assert phase not in captured.err  # --quiet silences every progress display
    assert "| controller | mean cost (95 % CI)" in text and "RL policy | n/a" in text
    assert "min phase margin (deg)" in text
    doc = json.loads((out / "bench.json").read_text())
    names = [r["name"] for r in doc["controllers"]]
    assert names == ["seed example PID", "grid-tuned PID", "Bayesian-tuned PID", "Bayesian-tuned LQR",
                     "Bayesian-tuned MPC", "robust LMI gain", "RL policy"]
    for row in doc["controllers"][:6]:
        assert row["available"] and row["episodes"] == 6
        lo, hi = row["cost_ci95"]
        assert lo <= row["mean_cost"] <= hi
        assert 0.0 <= row["failure_rate"] <= 1.0 and row["attitude_rmse_rad"] > 0.0
        assert row["cvar10_cost"] >= row["mean_cost"] - 1e-12 and row["worst_cost"] >= row["cvar10_cost"] - 1e-12
        assert {"success_rate", "tuning_evaluations", "per_scenario", "min_phase_margin_deg", "min_gain_margin_db",
                "min_margin_t_s"} <= set(row)
    for row in doc["controllers"][1:5]:  # the tuned rows: their budgets spent on the tuning split
        assert row["tuning_evaluations"] == (8 if row["name"] == "grid-tuned PID" else 4)
    assert set(doc["controllers"][2]["gains"]) == {"kp", "ki", "kd", "k_damping"}
    assert doc["controllers"][6]["available"] is False
    assert "stress" not in doc  # a non-default scenario set flies no stress set unless asked
    assert (out / "table.md").read_text().startswith("| controller |")
    phases = ("tune_grid_s", "tune_bayes_s", "tune_lqr_s", "tune_mpc_s", "robust_design_s", "margins_s",
              "validation_flights_s", "plots_s")
    assert all(doc["timings_s"][k] >= 0.0 for k in phases)
    assert re.search(r"wall time \d+ s: tuning PID grid [\d.]+ s, .*, plots [\d.]+ s\n", text)
    for p in doc["plots"]:
        assert Path(p).stat().st_size > 1000
    # tuned results can be given instead of tuning again
    res = out / "tune_pid_grid" / "result.json"
    lqr = out / "tune_lqr_bayes" / "result.json"
    given = ["--grid-result", str(res), "--bayes-result", str(out / "tune_pid_bayes" / "result.json"),
             "--lqr-result", str(lqr), "--mpc-result", str(out / "tune_mpc_bayes" / "result.json")]
    rc = main(["bench", "--scenarios", "tiny", *given, "--out", str(tmp_path / "b2"), "--quiet"])
    assert rc == 0
    doc2 = json.loads((tmp_path / "b2" / "bench.json").read_text())
    for k in (1, 2, 3, 4):
        assert doc2["controllers"][k]["parameters"] == doc["controllers"][k]["parameters"]
        assert doc2["controllers"][k]["mean_cost"] == doc["controllers"][k]["mean_cost"]
    # --set changes the rocket of every scenario: the same gains fly another plant
    rc = main(["bench", "--scenarios", "tiny", *given, "--set", "aero.model=extended", "--out",
               str(tmp_path / "b4"), "--quiet"])
    assert rc == 0
    doc4 = json.loads((tmp_path / "b4" / "bench.json").read_text())
    assert doc4["overrides"] == ["aero.model=extended"] and doc["overrides"] == []
    for k in range(6):
        assert doc4["controllers"][k]["mean_cost"] != doc["controllers"][k]["mean_cost"]
    capsys.readouterr()
    # a result of another family or method, a missing or partial file: one-line errors before any tuning
    bad = tmp_path / "partial.json"
    bad.write_text(json.dumps({"family": "lqr", "method": "bayes", "parameters": {"actuator_weight": 3.0}}))
    for args, why in (([*given[:2], "--bayes-result", str(res)], "a pid grid tune result"),
                      (["--lqr-result", str(res)], "a pid grid tune result"),
                      (["--lqr-result", str(tmp_path / "nope.json")], "cannot read a tune result"),
                      (["--lqr-result", str(bad)], "missing")):
        assert main(["bench", "--scenarios", "tiny", *args, "--out", str(tmp_path / "b3"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert why in err and err.count("\n") == 1 and not (tmp_path / "b3" / "tune_pid_grid").exists()


def test_margin_table_quotes_each_minimum_with_its_time():
    m = {"all_stable": True, "min_phase_margin_deg": 31.25, "min_phase_margin_t_s": 0.42,
         "min_gain_margin_db": 6.5, "min_gain_margin_t_s": 0.42, "worst_lower_gain_margin_db": -7.1,
         "worst_lower_gain_margin_t_s": 2.93, "min_delay_margin_s": 0.0213, "min_delay_margin_t_s": 0.4}
    rows = [{"name": "x", "available": True, "margins": m}, {"name": "RL policy", "available": False, "why": "-"},
            {"name": "y", "available": True}]
    table = margin_table(rows)
    assert "| x | 31.2 at 0.420 s | 6.5 at 0.420 s | -7.1 at 2.930 s | 21 at 0.400 s | yes |" in table
    assert "RL policy" not in table and "| y |" not in table
