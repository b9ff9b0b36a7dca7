"""Dispersion sets and Monte-Carlo sweeps: the format's errors, per-flight draws, the outputs, the
checkpoint (resume, a changed setting, a killed sweep) and Ray giving the local numbers."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from experiments.sweep import chunk_path, read_chunk, run_sweep, stats
from rocket_env.config import load_rocket
from rocket_env.envs.dispersion import dispersion_from_dict, dispersion_path, load_dispersion
from rocket_env.physics.model import build_model
from rocket_env.physics.params import P_IGN_DELAY, P_M0, P_MISALIGN, P_WIND

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rocket():
    return load_rocket("tvc")


@pytest.fixture(scope="module")
def pid(rocket):
    from rocket_env.flight_computer.controllers import SeedPID

    return SeedPID.for_rocket(rocket)


def test_builtin_set_found_by_name(rocket):
    assert dispersion_path("default").name == "default.toml"
    d = load_dispersion("default", rocket)
    assert d.wind_direction == "random" and "mass_scale" in d.knobs
    assert d.knobs["misalignment_rad"].b == pytest.approx(math.radians(1.0))  # degrees at the edge
    with pytest.raises(ValueError, match="allowed: a TOML file or default"):
        dispersion_path("no_such_set")


@pytest.mark.parametrize(("raw", "match"), [
    ({"mass_scal": 1.0}, "unknown key 'mass_scal'; allowed:"),
    ({"mass_scale": {"gauss": [1.0, 0.1]}}, "mass_scale = .*allowed: a number, { normal"),
    ({"mass_scale": {"normal": [1.0]}}, "mass_scale.normal = .*allowed: two numbers"),
    ({"mass_scale": {"normal": [1.0, -0.1]}}, "normal sd = -0.1; allowed: a number >= 0"),
    ({"thrust_scale": {"uniform": [1.2, 0.9]}}, "thrust_scale.uniform = .*allowed: low <= high"),
    ({"wind_speed_m_s": {"uniform": [0.0, 99.0]}}, "wind_speed_m_s.uniform = .*in \\[0, 30\\]"),
    ({"cg_offset_m": {"normal": [5.0, 0.01]}}, "cg_offset_m.normal mean = 5.0; allowed: a mean in"),
    ({"wind_direction": "sideways"}, "wind_direction = 'sideways'; allowed: downrange, uprange, random"),
    ({"misalignment_deg": "two"}, "^d.toml: misalignment_deg = 'two'; allowed: a number, { normal = \\[mean, sd\\] }"
                                  " or { uniform = \\[low, high\\] }$"),
    # degrees as written, the range in degrees
    ({"misalignment_deg": 60}, "misalignment_deg = 60; allowed: a value in \\[-45, 45\\]$"),
    ({"misalignment_deg": {"uniform": [0, 50]}}, "misalignment_deg.uniform = \\[0.0, 50.0\\]; .*\\[-45, 45\\]"),
    ({"misalignment_rad": 0.01}, "unknown key 'misalignment_rad'; allowed: .*misalignment_deg"),
    ({"ignition_delay_offset_s": 20.0}, "ignition_delay_offset_s = 20.0; allowed: a value in \\[0, 10\\]$"),
])
def test_bad_dispersion_one_line_error(rocket, raw, match):
    with pytest.raises(ValueError, match=match) as exc:
        dispersion_from_dict(raw, rocket, source="d.toml")
    assert "\n" not in str(exc.value)


def test_draws_per_flight_and_applied(rocket):
    d = dispersion_from_dict({"mass_scale": {"normal": [1.0, 0.05]}, "wind_speed_m_s": {"uniform": [1.0, 4.0]},
                              "wind_direction": "random", "gust_sd_m_s": 0.2, "misalignment_deg": 0.5,
                              "ignition_delay_offset_s": {"uniform": [0.0, 0.1]}}, rocket)
    base = build_model(rocket).params
    whole = d.draw(7, range(0, 50), 12, base)
    part = d.draw(7, range(20, 30), 12, base)  # the same flights, drawn in another batch
    np.testing.assert_array_equal(part.params, whole.params[20:30])
    np.testing.assert_array_equal(part.gusts, whole.gusts[20:30])
    np.testing.assert_allclose(whole.params[:, P_M0], base[P_M0] * whole.drawn["mass_scale"])
    np.testing.assert_allclose(whole.params[:, P_MISALIGN], math.radians(0.5))
    assert set(np.sign(whole.params[:, P_WIND])) == {-1.0, 1.0}
    assert np.all((np.abs(whole.params[:, P_WIND]) >= 1.0) & (np.abs(whole.params[:, P_WIND]) <= 4.0))
    assert np.all(whole.params[:, P_IGN_DELAY] >= base[P_IGN_DELAY])
    assert np.std(whole.gusts) == pytest.approx(0.2, rel=0.2)
    other = d.draw(8, range(0, 50), 12, base)
    assert not np.array_equal(other.params, whole.params)


def test_normal_draws_clipped_to_plausible(rocket):
    d = dispersion_from_dict({"thrust_scale": {"normal": [1.0, 50.0]}}, rocket)
    v = d.draw(0, range(200), 4, build_model(rocket).params).drawn["thrust_scale"]
    lo, hi = d.knobs["thrust_scale"].lo, d.knobs["thrust_scale"].hi
    assert v.min() >= lo and v.max() <= hi and (v == hi).any()


def test_stats_intervals():
    rng = np.random.default_rng(0)
    s = stats(np.append(rng.normal(10.0, 2.0, 4000), np.nan))
    assert s["n"] == 4000
    assert s["mean_ci95"][0] < 10.0 < s["mean_ci95"][1]
    assert s["p5_ci95"][0] <= s["p5"] <= s["p5_ci95"][1]
    assert s["p50"] == pytest.approx(10.0, abs=0.15) and s["sd"] == pytest.approx(2.0, rel=0.05)


def _table(path: Path) -> list[str]:
    return path.read_text().splitlines()


def test_sweep_outputs_and_resume(rocket, pid, tmp_path):
    d = load_dispersion("default", rocket)
    out = tmp_path / "s"
    res = run_sweep(rocket, d, pid, "pid", 24, out, seed=3, chunk_flights=10, progress=False)
    doc = json.loads((out / "summary.json").read_text())
    for key in ("flights", "apogee_m", "max_tilt_deg", "failure_rate", "landing_m"):
        assert key in doc
    assert doc["flights"] == 24 and doc["apogee_m"]["n"] == 24
    assert 0.0 <= doc["failure_rate"]["ci95"][0] <= doc["failure_rate"]["rate"] <= doc["failure_rate"]["ci95"][1]
    rows = _table(res.table)
    assert len(rows) == 25 and rows[0].startswith("flight,apogee_m,")
    assert (out / "landing.png").stat().st_size > 0 and (out / "cdf.png").stat().st_size > 0
    assert res.flown_chunks == 3
    first = res.table.read_bytes()
    chunk_path(out, 1).unlink()  # as if the sweep had been stopped before this chunk
    again = run_sweep(rocket, d, pid, "pid", 24, out, seed=3, chunk_flights=10, progress=False)
    assert again.flown_chunks == 1 and again.resumed_chunks == 2
    assert again.table.read_bytes() == first
    with pytest.raises(ValueError, match="holds a sweep with seed = 3; this one has 4; allowed: the same settings"):
        run_sweep(rocket, d, pid, "pid", 24, out, seed=4, chunk_flights=10, progress=False)
    with pytest.raises(ValueError, match="with flights = 24; this one has 30"):
        run_sweep(rocket, d, pid, "pid", 30, out, seed=3, chunk_flights=10, progress=False)


def test_parquet_table_equals_csv(rocket, pid, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    d = load_dispersion("default", rocket)
    a = run_sweep(rocket, d, pid, "pid", 12, tmp_path / "a", chunk_flights=5, progress=False, figures=False)
    b = run_sweep(rocket, d, pid, "pid", 12, tmp_path / "b", chunk_flights=5, progress=False, figures=False,
                  table="parquet")
    t = pq.read_table(b.table)
    header = _table(a.table)[0].split(",")
    assert t.column_names == header and t.num_rows == 12
    csv = np.genfromtxt(a.table, delimiter=",", skip_header=1)
    np.testing.assert_array_equal(csv[:, 1], t.column("apogee_m").to_numpy())


def _cli(out: Path, flights: int) -> list[str]:
    return [sys.executable, "-m", "experiments.cli", "sweep", "--flights", str(flights), "--chunk-flights", "4",
            "--out", str(out), "--seed", "5", "--no-plots", "--quiet"]


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_same_table(tmp_path):
    """SIGKILL mid-run (a subprocess), run again: the same table as an uninterrupted sweep."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    whole = tmp_path / "whole"
    subprocess.run(_cli(whole, 40), cwd=ROOT, env=env, check=True, capture_output=True)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(_cli(killed, 40), cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while not list((killed / "chunks").glob("chunk_*.npz")) and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted((killed / "chunks").glob("chunk_*.npz"))
    assert 1 <= len(done) < 10, "the kill should land mid-sweep"
    for p in done:
        assert read_chunk(p, 4) is not None  # every file on disk is whole (atomic writes)
    subprocess.run(_cli(killed, 40), cwd=ROOT, env=env, check=True, capture_output=True)
    assert (killed / "flights.csv").read_bytes() == (whole / "flights.csv").read_bytes()


def test_damaged_chunks_flown_again(rocket, pid, tmp_path, capsys):
    """A truncated chunk file and one with a flipped byte are re-flown (said on stderr): the same table."""
    d = load_dispersion("default", rocket)
    out = tmp_path / "s"
    res = run_sweep(rocket, d, pid, "pid", 15, out, seed=2, chunk_flights=5, progress=False, figures=False)
    first = res.table.read_bytes()
    cut = chunk_path(out, 0)
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    flip = chunk_path(out, 2)
    data = bytearray(flip.read_bytes())
    with zipfile.ZipFile(flip) as zf:
        info = zf.getinfo("apogee_m.npy")
    h = info.header_offset
    start = h + 30 + int.from_bytes(data[h + 26:h + 28], "little") + int.from_bytes(data[h + 28:h + 30], "little")
    data[start + info.compress_size - 3] ^= 0x40  # inside the last apogee value: the zip's CRC no longer matches
    flip.write_bytes(bytes(data))
    capsys.readouterr()
    again = run_sweep(rocket, d, pid, "pid", 15, out, seed=2, chunk_flights=5, progress=False, figures=False)
    err = capsys.readouterr().err
    assert again.flown_chunks == 2 and again.table.read_bytes() == first
    assert "chunk_000000.npz is damaged" in err and "chunk_000002.npz is damaged" in err
    assert "flying chunk 0 again" in err


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"seed": -1}, r"--seed = -1; allowed: an integer in \[0, 2\*\*63\)"),
    ({"seed": 2**63}, "--seed = 9223372036854775808; allowed"),
    ({"seed": 1.5}, "--seed = 1.5; allowed"),
    ({"flights": 0}, "--flights = 0; allowed: an integer >= 1"),
    ({"chunk_flights": 0}, "--chunk-flights = 0; allowed"),
    ({"duration_s": float("nan")}, "--duration = nan; allowed"),
    ({"duration_s": "8"}, "--duration = '8'; allowed"),
    ({"table": "xlsx"}, "--table = 'xlsx'; allowed: csv, parquet"),
])
def test_bad_settings_refused_before_writing(rocket, pid, tmp_path, kwargs, match):
    d = load_dispersion("default", rocket)
    args = {"flights": 4, "seed": 0, **kwargs}
    flights = args.pop("flights")
    with pytest.raises(ValueError, match=match) as exc:
        run_sweep(rocket, d, pid, "pid", flights, tmp_path / "s", progress=False, figures=False, **args)
    assert "\n" not in str(exc.value)
    assert not (tmp_path / "s").exists()  # nothing written


@pytest.mark.parametrize("n", [40, 1000])
def test_percentile_intervals_cover_95(n):
    """Each percentile's interval has exact binomial coverage >= 95 %, or is null when none exists."""
    from scipy.stats import binom

    from experiments.sweep import PERCENTILES, quantile_ranks

    v = np.arange(n, dtype=np.float64)  # X_(k) = k - 1: the ranks can be read back from the interval
    s = stats(v)
    for q in PERCENTILES:
        f = q / 100.0
        best = 1.0 - (1.0 - f) ** n - f ** n  # the widest interval, [X_(1), X_(n)]
        ci = s[f"p{q}_ci95"]
        if best < 0.95:
            assert ci is None and quantile_ranks(n, f) is None
            continue
        lo, hi = int(ci[0]) + 1, int(ci[1]) + 1
        cover = binom.cdf(hi - 1, n, f) - binom.cdf(lo - 1, n, f)  # P(lo <= B <= hi - 1)
        assert cover >= 0.95, (n, q, cover)
        assert ci[0] <= s[f"p{q}"] <= ci[1]
    if n == 40:
        assert s["p1_ci95"] is None and s["p5_ci95"] is None and s["p50_ci95"] is not None
    else:
        assert all(s[f"p{q}_ci95"] is not None for q in PERCENTILES)


def test_no_liftoff_is_a_failure(rocket, pid, tmp_path):
    """A motor that never fires (thrust_scale = 0, allowed) leaves the rocket on the pad: counted as failed."""
    d = dispersion_from_dict({"thrust_scale": 0.0}, rocket)
    res = run_sweep(rocket, d, pid, "pid", 3, tmp_path / "s", chunk_flights=3, duration_s=2.0, progress=False,
                    figures=False)
    header = _table(res.table)[0].split(",")
    assert "no_liftoff" in header and "no_apogee" in header
    s = res.summary
    assert s["failure_rate"]["count"] == 3 and s["flags"]["no_liftoff"]["count"] == 3
    ok = run_sweep(rocket, load_dispersion("default", rocket), pid, "pid", 3, tmp_path / "t", chunk_flights=3,
                   progress=False, figures=False).summary
    assert ok["flags"]["no_liftoff"]["count"] == 0 and ok["flags"]["no_apogee"]["count"] == 0


@pytest.mark.parametrize(("doc", "match"), [
    ({"family": "pid", "gains": {"kp": "a"}}, "r.json: kp = 'a'; allowed: a finite number$"),
    ({"family": "pid", "gains": {"kp": float("inf")}}, "r.json: kp = inf; allowed: a finite number$"),
    ({}, "r.json: no family and no gains; allowed:"),
    ({"family": "pid"}, "r.json: no gains or parameters; allowed: a tune result with the pid parameters"),
    ({"gains": {"kp": 1e9}}, r"kp = 1000000000.0; allowed: \[.*\] \(0 to the pid search bounds widened 100x\)$"),
    ({"family": "zzz"}, "r.json: family = 'zzz'; allowed: pid, lqr, mpc$"),
    ({"family": "lqr", "parameters": {"actuator_weight": -5.0}}, "r.json: actuator_weight = -5.0; allowed: \\["),
])
def test_bad_controller_json_one_line_error(rocket, tmp_path, doc, match):
    from experiments.cli_sweep import sweep_controller

    path = tmp_path / "r.json"
    path.write_text(json.dumps(doc).replace("Infinity", "1e999"))
    with pytest.raises(ValueError, match=match) as exc:
        sweep_controller(str(path), rocket)
    assert "\n" not in str(exc.value)


def test_shipped_tune_optimum_accepted(rocket):
    from experiments.cli_sweep import sweep_controller

    for path in sorted((ROOT / "experiments" / "data" / "tune_optimum").glob("*.json")):
        assert sweep_controller(str(path), rocket) is not None


def test_table_cells_flight_time_stale_table_and_refusals(rocket, pid, tmp_path):
    """No landing is an empty CSV cell (null in Parquet); flight_time_s ends at --duration, not one tick
    later; a rerun in the other table format removes the old table; refusals name, not only digest."""
    d = load_dispersion("default", rocket)
    out = tmp_path / "s"
    res = run_sweep(rocket, d, pid, "pid", 3, out, chunk_flights=3, duration_s=3.0, progress=False, figures=False)
    rows = [r.split(",") for r in _table(res.table)]
    head = rows[0]
    for r in rows[1:]:  # 3 s: still in the air, no landing
        assert r[head.index("landing_m")] == "" and "nan" not in r
        assert float(r[head.index("flight_time_s")]) == pytest.approx(3.0, abs=1e-9)
    try:
        import pyarrow.parquet as pq
    except ImportError:
        pq = None
    if pq is not None:
        b = run_sweep(rocket, d, pid, "pid", 3, out, chunk_flights=3, duration_s=3.0, progress=False,
                      figures=False, table="parquet")
        assert not (out / "flights.csv").exists() and b.table.exists()
        assert pq.read_table(b.table).column("landing_m").null_count == 3
    from rocket_env.config import with_changes
    from rocket_env.flight_computer.controllers import SeedPID

    other = SeedPID.for_rocket(with_changes(rocket, controller={"kp": rocket.controller.kp * 1.5}))
    with pytest.raises(ValueError, match=r"controller_digest = '[0-9a-f]+' \('pid'\); this one has '[0-9a-f]+' "
                                         r"\('pid x1.5'\)"):
        run_sweep(rocket, d, other, "pid x1.5", 3, out, chunk_flights=3, duration_s=3.0, progress=False)
    import tomllib

    raw = tomllib.loads(dispersion_path("default").read_text())
    d2 = dispersion_from_dict({**raw, "mass_scale": {"normal": [1.0, 0.03]}}, rocket)
    with pytest.raises(ValueError, match=r"with dispersion knobs.mass_scale.normal = \[1.0, 0.02\]; this one has "
                                         r"knobs.mass_scale.normal = \[1.0, 0.03\]; allowed") as exc:
        run_sweep(rocket, d2, pid, "pid", 3, out, chunk_flights=3, duration_s=3.0, progress=False)
    assert "digest" not in str(exc.value)


def test_landing_plot_bands_are_the_summary_sd(tmp_path, monkeypatch):
    """The landing plot's sigma bands quote summary.json's sd (ddof 1), not numpy's default ddof 0."""
    from matplotlib.axes import Axes

    from experiments.sweep import FLAGS, plot_sweep

    land = np.array([0.0, 1.0, 2.0, 3.0])
    col = {"landing_m": land, "apogee_m": land + 100.0, "max_tilt_deg": land,
           **{f: np.zeros(4, dtype=bool) for f in FLAGS}}
    spans: list[tuple[float, float]] = []
    real = Axes.axvspan
    monkeypatch.setattr(Axes, "axvspan", lambda self, a, b, **kw: spans.append((a, b)) or real(self, a, b, **kw))
    plot_sweep(tmp_path, col, stats(land))
    sd = float(np.std(land, ddof=1))
    assert spans[-1] == pytest.approx((1.5 - sd, 1.5 + sd)) and spans[0] == pytest.approx((1.5 - 2 * sd, 1.5 + 2 * sd))
