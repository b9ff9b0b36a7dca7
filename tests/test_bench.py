"""`rocket-env bench` end to end on the built-in tiny scenario set, and its markdown table."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from experiments.bench import markdown_table
from experiments.cli import main


@pytest.mark.slow
def test_bench_on_a_tiny_set_writes_table_json_and_plots(tmp_path, capsys):
    out = tmp_path / "bench"
    rc = main(["bench", "--scenarios", "tiny", "--grid-budget", "8", "--bayes-budget", "8", "--out", str(out),
               "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "| controller | mean cost (95 % CI)" in text and "RL policy | n/a" in text
    doc = json.loads((out / "bench.json").read_text())
    names = [r["name"] for r in doc["controllers"]]
    assert names == ["seed example PID", "grid-tuned PID", "Bayesian-tuned PID", "scheduled LQR", "robust LMI gain",
                     "RL policy"]
    for row in doc["controllers"][:5]:
        assert row["available"] and row["episodes"] == 6
        lo, hi = row["cost_ci95"]
        assert lo <= row["mean_cost"] <= hi
        assert 0.0 <= row["failure_rate"] <= 1.0 and row["attitude_rmse_rad"] > 0.0
    assert doc["controllers"][5]["available"] is False
    assert (out / "table.md").read_text().startswith("| controller |")
    phases = ("tune_grid_s", "tune_bayes_s", "lqr_design_s", "robust_design_s", "validation_flights_s", "plots_s")
    assert all(doc["timings_s"][k] >= 0.0 for k in phases)
    assert re.search(r"wall time \d+ s: tuning grid [\d.]+ s, .*, plots [\d.]+ s\n", text)
    for p in doc["plots"]:
        assert Path(p).stat().st_size > 1000
    # tuned results can be given instead of tuning again
    res = out / "tune_grid" / "result.json"
    rc = main(["bench", "--scenarios", "tiny", "--grid-result", str(res), "--bayes-result", str(res), "--out",
               str(tmp_path / "b2"), "--quiet"])
    assert rc == 0
    doc2 = json.loads((tmp_path / "b2" / "bench.json").read_text())
    assert doc2["controllers"][1]["gains"] == doc2["controllers"][2]["gains"]


def test_markdown_table_marks_missing_controllers():
    rows = [{"name": "x", "available": True, "mean_cost": 1.0, "cost_ci95": [0.9, 1.1], "failure_rate": 0.0,
             "attitude_rmse_rad": 0.01, "max_deflection_rad": 0.1, "time_in_saturation_s": 0.0,
             "overshoot_pct": float("nan"), "settling_time_s": float("nan")},
            {"name": "RL policy", "available": False, "why": "none trained"}]
    table = markdown_table(rows)
    assert "| x | 1.000 (0.900-1.100) | 0.0 % | 0.57 | 5.73 | 0.00 | - | - |" in table
    assert "| RL policy | n/a: none trained |" in table
