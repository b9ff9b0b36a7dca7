"""Monte-Carlo dispersion sweeps (``rocket-env sweep``): N full flights of one rocket and controller
drawn from a dispersion set (:mod:`rocket_env.envs.dispersion`), flown in compiled batches
(:func:`rocket_env.sim.simulate`, one call per chunk) on a backend (:mod:`rocket_env.backends`:
this process, or one Ray task per chunk), checkpointed chunk by chunk.

Each flight is the simulator's whole flight from the pad to the ground (or to ``duration_s``),
whatever the rocket file's stop rules: a tumble is recorded, not an end. A flight fails
(``failed``) when it tumbles during the burn, is back on the ground before apogee, or leaves physics
(:data:`FAILURE_FLAGS`). Per flight: apogee, the
largest tilt from the vertical between liftoff and burnout, the landing point downrange (+Z, NaN
when the flight is still in the air at ``duration_s``), the failure flags and every drawn value.

The out folder holds ``manifest.json`` (the settings), ``chunks/chunk_NNNNNN.npz`` (each written
atomically as it is flown: temp file, fsync, rename; read back without pickle) and, once every chunk
is there, the table of every flight (``flights.csv`` or ``flights.parquet``), ``summary.json`` and the
figures. Running the same command again resumes: finished chunks are not flown again, a changed
setting is refused, and the result is the same as an uninterrupted sweep's (every flight's draws
come from its own seed).
"""

from __future__ import annotations

import json
import math
import sys
import time
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from rocket_env.backends import Backend, LocalBackend
from rocket_env.config import Rocket, rocket_digest, with_changes
from rocket_env.envs.dispersion import Dispersion
from rocket_env.jsonio import digest, to_json, write_atomic, write_json
from rocket_env.progress import Progress
from rocket_env.sim.state import (
    E_APOGEE,
    E_BURNOUT,
    E_CRASH,
    E_LIFTOFF,
    E_MACH,
    E_NONFINITE,
    E_TUMBLE,
    LOG_INDEX,
    S_MAXALT,
    S_Z,
)
from rocket_env.validate import in_range, integer, one_of

SWEEP_FORMAT = 2  # the manifest / chunk layout (2: the no_liftoff and no_apogee flags)
DEFAULT_CHUNK_FLIGHTS = 250  # flights per compiled call: its log (duration / period x 23 channels) bounds memory
DEFAULT_DURATION_S = 20.0
TABLES = ("csv", "parquet")
# the per-flight figures, in table order (then the flags, then the drawn values)
FIGURES = ("apogee_m", "apogee_time_s", "max_tilt_deg", "landing_m", "flight_time_s")
FLAGS = ("failed", "no_liftoff", "tumble", "tumble_in_burn", "ground_before_apogee", "nonfinite", "mach_limit",
         "no_apogee", "landed")
# failed = any of these: never off the pad (a motor that gives too little thrust or none: a valid Monte-Carlo
# question, so allowed, and counted), control lost while the motor gives authority, back on the ground before
# apogee, or a flight that left physics. ``no_apogee`` (still climbing at ``duration_s``: the sweep's duration
# is too short, not the flight at fault) is recorded, not counted. A tumble in the coast (``tumble`` without
# ``tumble_in_burn``: no thrust, no authority,
# a finless TVC rocket turns over) is recorded, not counted as a failure of the controller.
FAILURE_FLAGS = ("no_liftoff", "tumble_in_burn", "ground_before_apogee", "nonfinite")
PERCENTILES = (1, 5, 50, 95, 99)
CHUNK_COLUMNS = ("flight", *FIGURES, *FLAGS)  # what every chunk file holds (then the drawn values)


class SweepChunk(NamedTuple):
    """One compiled batch of a sweep: flights ``start .. stop`` (picklable: a backend may fly it elsewhere)."""

    chunk: int
    start: int
    stop: int
    rocket: Rocket  # with the sweep's duration and stop rules
    dispersion: Dispersion
    controller: Any  # a built-in controller (compiled law)
    seed: int


def sweep_rocket(rocket: Rocket, duration_s: float) -> Rocket:
    """The rocket as a sweep flies it: to the ground (no stop at apogee or tumble), ``duration_s`` at most."""
    return with_changes(rocket, simulation={"duration_s": float(duration_s), "stop_on_tumble": False,
                                            "stop_at_apogee": False})


def fly_sweep_chunk(job: SweepChunk) -> dict[str, np.ndarray]:
    """Fly one chunk of a sweep in one compiled call: its table columns (module docstring)."""
    from rocket_env.physics.model import build_model
    from rocket_env.sim import gust_sample_count, simulate

    model = build_model(job.rocket)
    n = job.stop - job.start
    gust_k = gust_sample_count(job.rocket.simulation.duration_s, job.rocket.environment.gust_period_s)
    draws = job.dispersion.draw(job.seed, range(job.start, job.stop), gust_k, model.params)
    columns: dict[str, np.ndarray | float] = dict(draws.param_columns(model.params))
    fl = simulate(model, job.controller, n=n, params=columns, gusts=draws.gusts,
                  log=True, fused=True)
    ev, st = fl.events, fl.final_state
    t = fl.log[:, :, LOG_INDEX["t_s"]]
    theta = np.abs(fl.log[:, :, LOG_INDEX["theta_rad"]])
    lifted = ev[:, E_LIFTOFF] >= 0.0
    lift = np.where(lifted, ev[:, E_LIFTOFF], np.inf)
    burn = np.where(ev[:, E_BURNOUT] >= 0.0, ev[:, E_BURNOUT], np.inf)
    in_burn = (t >= lift[:, None]) & (t <= burn[:, None])
    max_tilt = np.where(in_burn.any(axis=1), np.max(np.where(in_burn, theta, 0.0), axis=1), 0.0)
    apogee_t, crash, tumble = ev[:, E_APOGEE], ev[:, E_CRASH], ev[:, E_TUMBLE]
    landed = (crash >= 0.0) & (apogee_t >= 0.0) & (crash > apogee_t)
    early = (crash >= 0.0) & ~landed
    cols: dict[str, np.ndarray] = {"flight": np.arange(job.start, job.stop, dtype=np.int64),
                                   "apogee_m": st[:, S_MAXALT].copy(),
                                   "apogee_time_s": np.where(apogee_t >= 0.0, apogee_t, np.nan),
                                   "max_tilt_deg": np.degrees(max_tilt),
                                   "landing_m": np.where(landed, st[:, S_Z], np.nan),
                                   # the time of the last logged tick (the log holds t = 0 too: n_ticks rows)
                                   "flight_time_s": t[np.arange(n), fl.n_ticks - 1].copy()}
    flags = {"no_liftoff": ~lifted, "no_apogee": lifted & (apogee_t < 0.0), "tumble": tumble >= 0.0,
             "tumble_in_burn": (tumble >= 0.0) & (tumble <= burn),
             "ground_before_apogee": early, "nonfinite": ev[:, E_NONFINITE] >= 0.0, "mach_limit": ev[:, E_MACH] >= 0.0,
             "landed": landed}
    cols["failed"] = np.logical_or.reduce([flags[k] for k in FAILURE_FLAGS])
    cols.update({k: flags[k] for k in FLAGS if k != "failed"})  # table order
    for key, v in draws.drawn.items():  # the drawn values, degrees at this edge
        if key.endswith("_rad"):
            cols[key[:-4] + "_deg"] = np.degrees(v)
        else:
            cols[key] = v.copy()
    return cols


# --- the out folder ----------------------------------------------------------------------------------
def _atomic_npz(path: Path, cols: dict[str, np.ndarray]) -> None:
    """Write ``cols`` to ``path`` (.npz) atomically: a kill mid-write leaves the old file or none."""
    write_atomic(path, lambda fh: np.savez(fh, **cols))  # type: ignore[arg-type]


def chunk_path(out: Path, index: int) -> Path:
    return out / "chunks" / f"chunk_{index:06d}.npz"


def chunk_problem(path: Path, rows: int | None = None) -> tuple[dict[str, np.ndarray] | None, str]:
    """A chunk file's columns (no pickle) and ``""``, or None and why it is not usable: missing,
    truncated or corrupt (a bad zip, a CRC or inflate error), an array missing, or a column that is
    not one-dimensional and ``rows`` long."""
    if not path.is_file():
        return None, "missing"
    try:
        with zipfile.ZipFile(path) as zf:  # every member's CRC (np.load may not read a member to its end)
            bad = zf.testzip()
        if bad is not None:
            return None, f"CRC error in {bad}"
        with np.load(path, allow_pickle=False) as z:
            cols = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        return None, f"unreadable ({exc.__class__.__name__}: {exc})"
    absent = [k for k in CHUNK_COLUMNS if k not in cols]
    if absent:
        return None, f"column {absent[0]!r} missing"
    for k, v in cols.items():
        if v.ndim != 1 or (rows is not None and v.shape[0] != rows):
            return None, f"column {k!r} has shape {v.shape}, not ({rows},)"
    return cols, ""


def read_chunk(path: Path, rows: int | None = None) -> dict[str, np.ndarray] | None:
    """A chunk file's columns (no pickle), or None when it is missing or damaged (:func:`chunk_problem`)."""
    return chunk_problem(path, rows)[0]


NOT_COMPARED = ("controller",)  # how the controller was named (a path may be spelt another way): its digest is compared


def _check_manifest(out: Path, settings: dict[str, Any]) -> bool:
    """Whether ``out`` holds this sweep already (True: resume); a one-line ValueError names the first
    setting that differs from the sweep there."""
    path = out / "manifest.json"
    if not path.is_file():
        return False
    try:
        old = json.loads(path.read_text())["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        raise ValueError(f"--out {out}: manifest.json is not a sweep's manifest; allowed: a sweep's folder or a "
                         "new one") from None
    for key in settings:
        if key in NOT_COMPARED:
            continue
        if old.get(key) != settings[key]:
            was, now = repr(old.get(key)), repr(settings[key])
            named = {"controller_digest": "controller", "rocket_digest": "rocket"}.get(key)
            if named:  # a digest alone says nothing: the names beside it
                was, now = f"{was} ({old.get(named)!r})", f"{now} ({settings[named]!r})"
            elif key == "dispersion" and isinstance(old.get(key), dict):
                a, b = _flat(old[key]), _flat(settings[key])
                diff = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
                was = ", ".join(f"{k} = {a.get(k)!r}" for k in diff)
                now = ", ".join(f"{k} = {b.get(k)!r}" for k in diff)
            raise ValueError(f"--out {out} holds a sweep with {key} {'' if key == 'dispersion' else '= '}{was}; "
                             f"this one has {now}; allowed: the same settings (to resume it), or another --out")
    return True


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    """A nested dict as {"a.b": leaf} (a changed dispersion is reported by the keys that differ)."""
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


# --- statistics ----------------------------------------------------------------------------------------
def quantile_ranks(n: int, q: float, level: float = 0.95) -> tuple[int, int] | None:
    """The 1-based order-statistic ranks (l, u) of a distribution-free interval for the ``q`` quantile of
    ``n`` samples: P(X_(l) <= x_q <= X_(u)) = P(l <= B <= u - 1), B ~ Binomial(n, q), is at least
    ``level`` (exact, scipy.stats.binom), grown from rank n q toward the side that adds more
    probability; None when no ranks in 1..n reach ``level`` (few samples and a tail quantile)."""
    from scipy.stats import binom

    if n < 2 or 1.0 - (1.0 - q) ** n - q ** n < level:
        return None
    pmf = binom.pmf(np.arange(n + 1), n, q)
    lo = min(max(int(math.floor(n * q)), 1), n - 1)
    hi = lo + 1
    cover = float(pmf[lo])
    while cover < level:
        down = pmf[lo - 1] if lo > 1 else -1.0
        up = pmf[hi] if hi < n else -1.0
        if down < 0.0 and up < 0.0:
            return None
        if down >= up:
            lo -= 1
            cover += float(down)
        else:
            cover += float(up)
            hi += 1
    return lo, hi


def stats(values: np.ndarray) -> dict[str, Any]:
    """Mean, sd, min, max and percentiles of the finite ``values``, each with its 95 % interval: the
    mean's from the normal approximation, a percentile's distribution-free from the order statistics
    with exact binomial coverage >= 95 % (:func:`quantile_ranks`), None (JSON null) when the sample
    is too small for one."""
    from experiments.robustness import mean_interval  # lazy: robustness imports the env's rollout

    v = np.sort(np.asarray(values, dtype=np.float64)[np.isfinite(values)])
    n = int(v.shape[0])
    out: dict[str, Any] = {"n": n}
    if n == 0:
        return out
    mean, sd, half = mean_interval(v)
    out.update(mean=mean, mean_ci95=[mean - half, mean + half], sd=sd, min=float(v[0]), max=float(v[-1]))
    for q in PERCENTILES:
        ranks = quantile_ranks(n, q / 100.0)
        out[f"p{q}"] = float(np.percentile(v, q))
        out[f"p{q}_ci95"] = None if ranks is None else [float(v[ranks[0] - 1]), float(v[ranks[1] - 1])]
    return out


def rate(k: int, n: int) -> dict[str, Any]:
    """A rate k / n with its 95 % Wilson score interval."""
    from experiments.robustness import wilson_interval

    lo, hi = wilson_interval(k, n)
    return {"count": int(k), "flights": int(n), "rate": k / n if n else math.nan, "ci95": [lo, hi],
            "interval": "Wilson score, 95 %"}


# --- the sweep -----------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    out: Path
    summary: dict[str, Any]
    table: Path
    figures: list[Path]
    flown_chunks: int
    resumed_chunks: int
    wall_s: float


def controller_fingerprint(controller: Any) -> str:
    """A short digest of a controller's compiled law (gains, schedule): what the manifest compares."""
    law = controller.compiled_law(1, np.zeros(1))
    return digest([law.kind, law.row_params, law.consts, law.per_tick])


def check_settings(flights: Any, seed: Any, chunk_flights: Any, duration_s: Any, table: Any) -> None:
    """Refuse a bad sweep setting with a one-line ValueError naming its flag (what :func:`run_sweep`
    checks before it writes anything; the CLI calls it before it says what it will fly)."""
    integer("--seed", seed, 0, 2**63 - 1, allowed="an integer in [0, 2**63)", style="plain")
    integer("--flights", flights, 1, style="plain")
    integer("--chunk-flights", chunk_flights, 1, style="plain")
    in_range("--duration", duration_s, 0.0, 600.0, lo_open=True, allowed="seconds in (0, 600]", style="plain")
    one_of("--table", table, TABLES, style="plain")
    if table == "parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ValueError("--table parquet needs pyarrow, which is not installed; allowed: --table csv, or "
                             "pip install pyarrow") from None


def run_sweep(rocket: Rocket, dispersion: Dispersion, controller: Any, controller_name: str, flights: int,
              out: str | Path, seed: int = 0, chunk_flights: int = DEFAULT_CHUNK_FLIGHTS,
              duration_s: float = DEFAULT_DURATION_S, backend: Backend | None = None, table: str = "csv",
              figures: bool = True, progress: bool = True) -> SweepResult:
    """Fly (or resume) a sweep into ``out`` and write its table, summary and figures (module docstring).

    Parameters
    ----------
    rocket, dispersion : the rocket and the dispersion set (read for this rocket)
    controller : a built-in controller (the compiled PID, LQR or MPC)
    controller_name : how the manifest and the summary name it (``pid``, a tune result's path, ``lqr``)
    flights : N; ``seed``: flight i draws from ``SeedSequence(seed, spawn_key=(i,))``
    chunk_flights : flights per compiled call (and per checkpoint file)
    duration_s : the longest flight (s)
    backend : where the chunks fly (default this process)
    table : ``csv`` or ``parquet`` (needs pyarrow)
    """
    check_settings(flights, seed, chunk_flights, duration_s, table)  # before anything is written
    backend = backend if backend is not None else LocalBackend()
    out = Path(out)
    flown_rocket = sweep_rocket(rocket, duration_s)
    settings = {"format": SWEEP_FORMAT, "rocket": rocket.name,
                "rocket_digest": rocket_digest(rocket),
                "controller": controller_name, "controller_digest": controller_fingerprint(controller),
                "dispersion": to_json(dispersion.describe()), "flights": flights, "seed": int(seed),
                "chunk_flights": chunk_flights, "duration_s": float(duration_s)}
    t0 = time.perf_counter()
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    if not _check_manifest(out, settings):
        write_json(out / "manifest.json", {"settings": settings, "about": "rocket-env sweep; chunks/ hold the "
                                           "finished flights, the same command resumes"}, end="\n")
    bounds = [(k, c0, min(c0 + chunk_flights, flights)) for k, c0 in enumerate(range(0, flights, chunk_flights))]
    todo = []
    for b in bounds:
        path = chunk_path(out, b[0])
        cols, why = chunk_problem(path, b[2] - b[1])
        if cols is None:
            todo.append(b)
            if why != "missing":  # a damaged file (a disk fault, a copy cut short): flown again, and said
                print(f"sweep: {path} is damaged ({why}); flying chunk {b[0]} again", file=sys.stderr, flush=True)
    done_flights = flights - sum(b[2] - b[1] for b in todo)
    on_disk = done_flights
    bar = Progress(flights, f"sweep {rocket.name} ({backend.name})", enabled=progress, unit="flights")
    bar.update(done_flights, f"{len(bounds) - len(todo)} chunks on disk")
    jobs = (SweepChunk(chunk=k, start=a, stop=b, rocket=flown_rocket, dispersion=dispersion, controller=controller,
                       seed=int(seed)) for k, a, b in todo)
    for job, cols in zip(todo, backend.map(fly_sweep_chunk, jobs), strict=True):
        _atomic_npz(chunk_path(out, job[0]), cols)
        done_flights += job[2] - job[1]
        speed = (done_flights - on_disk) / max(time.perf_counter() - bar.t0, 1e-9)
        bar.update(done_flights, f"({speed:.0f} flights/s)")
    bar.close()
    table_path, summary = _assemble(out, bounds, table, settings, dispersion)
    figs = plot_sweep(out, summary["_columns"], summary["landing_m"]) if figures else []
    summary.pop("_columns")
    summary["wall_s"] = time.perf_counter() - t0
    summary["backend"] = backend.name
    summary["chunks_flown_now"] = len(todo)
    write_json(out / "summary.json", to_json(summary), end="\n")
    return SweepResult(out=out, summary=summary, table=table_path, figures=figs, flown_chunks=len(todo),
                       resumed_chunks=len(bounds) - len(todo), wall_s=summary["wall_s"])


def _chunks(out: Path, bounds: list[tuple[int, int, int]]) -> Iterator[dict[str, np.ndarray]]:
    for k, a, b in bounds:
        cols = read_chunk(chunk_path(out, k), b - a)
        if cols is None:
            raise ValueError(f"{chunk_path(out, k)}: missing or damaged; allowed: run the sweep again to fly it")
        yield cols


def _assemble(out: Path, bounds: list[tuple[int, int, int]], table: str, settings: dict[str, Any],
              dispersion: Dispersion) -> tuple[Path, dict[str, Any]]:
    """Stream the chunk files into the table (one chunk in memory at a time) and gather the summary."""
    keep: dict[str, list[np.ndarray]] = {k: [] for k in ("apogee_m", "max_tilt_deg", "landing_m", *FLAGS)}
    path = out / f"flights.{table}"

    def fill(fh: Any) -> None:
        writer: Any = None
        for cols in _chunks(out, bounds):
            for key in keep:
                keep[key].append(cols[key])
            if table == "csv":
                if writer is None:
                    fh.write((",".join(cols) + "\n").encode())
                    writer = True
                _write_csv_rows(fh, cols)
            else:
                import pyarrow as pa
                import pyarrow.parquet as pq

                # NaN (no landing, no apogee) is a null
                batch = pa.table({k: pa.array(v, from_pandas=v.dtype.kind == "f") for k, v in cols.items()})
                if writer is None:
                    writer = pq.ParquetWriter(fh, batch.schema)
                writer.write_table(batch)
        if table == "parquet" and writer is not None:
            writer.close()

    write_atomic(path, fill)
    for other in TABLES:  # a table of the other format left by an earlier run is not this sweep's: removed
        if other != table:
            (out / f"flights.{other}").unlink(missing_ok=True)
    col = {k: np.concatenate(v) for k, v in keep.items()}
    n = int(col["failed"].shape[0])
    summary: dict[str, Any] = {
        "flights": n, "apogee_m": stats(col["apogee_m"]), "max_tilt_deg": stats(col["max_tilt_deg"]),
        "landing_m": stats(col["landing_m"]), "failure_rate": rate(int(col["failed"].sum()), n),
        "flags": {f: rate(int(col[f].sum()), n) for f in FLAGS if f != "failed"},
        "settings": settings, "dispersion": dispersion.describe(), "table": str(path), "_columns": col,
    }
    summary["landing_m"]["note"] = "flights that landed (landed flag); downrange +Z (m)"
    return path, summary


def _write_csv_rows(fh: Any, cols: dict[str, np.ndarray]) -> None:
    """Rows of a chunk as CSV (floats with 17 significant digits: the table reads back exactly)."""
    parts = []
    for v in cols.values():
        if v.dtype == np.bool_:
            parts.append(v.astype(np.int8).astype(str))
        elif np.issubdtype(v.dtype, np.integer):
            parts.append(v.astype(str))
        else:  # NaN (no landing, no apogee) is an empty cell
            parts.append(np.where(np.isnan(v), "", np.char.mod("%.17g", v)))
    lines = [",".join(row) for row in zip(*parts, strict=True)]
    fh.write(("\n".join(lines) + "\n").encode())


# --- figures -------------------------------------------------------------------------------------------
def plot_sweep(out: Path, col: dict[str, np.ndarray], landing: dict[str, Any] | None = None) -> list[Path]:
    """``landing.png`` (the downrange landing points: histogram, strip and the 1-sigma / 2-sigma
    intervals of the pitch plane, from ``landing``: the summary's :func:`stats` of ``landing_m``, so
    the plot and summary.json quote the same mean and sd) and ``cdf.png`` (the CDFs of apogee and of
    the largest tilt in the burn), with matplotlib's object API."""
    from experiments.plots import new_axes

    paths = []
    land = col["landing_m"][np.isfinite(col["landing_m"])]
    fig, axes = new_axes(1, 1, (7.5, 4.2))
    ax = axes[0, 0]
    if land.size:
        landing = landing if landing is not None and landing.get("n") else stats(land)
        mu, sd = float(landing["mean"]), float(landing["sd"])
        for k, alpha in ((2, 0.12), (1, 0.25)):
            ax.axvspan(mu - k * sd, mu + k * sd, color="tab:blue", alpha=alpha,
                       label=f"{k}-sigma: {mu - k * sd:.1f} .. {mu + k * sd:.1f} m")
        ax.hist(land, bins=60, color="tab:blue", alpha=0.8)
        ax.axvline(mu, color="k", lw=1, label=f"mean {mu:.1f} m")
        top = ax.get_ylim()[1]
        strip = land[:: max(1, land.size // 2000)]
        ax.plot(strip, np.full(strip.shape, -0.04 * top), "|", color="k", alpha=0.3, ms=6)
        ax.set_ylim(-0.08 * top, top)
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("landing point downrange (m, +Z)")
    ax.set_ylabel("flights")
    ax.set_title(f"landing dispersion, pitch plane ({land.size} of {col['landed'].size} flights landed)")
    paths.append(out / "landing.png")
    fig.savefig(paths[-1], dpi=110)
    fig, axes = new_axes(1, 2, (9, 3.8))
    for j, (key, label) in enumerate((("apogee_m", "apogee (m)"), ("max_tilt_deg", "largest tilt in the burn (deg)"))):
        ax = axes[0, j]
        v = np.sort(col[key][np.isfinite(col[key])])
        if v.size:
            ax.plot(v, np.arange(1, v.size + 1) / v.size, color="tab:blue")
            for q in (0.05, 0.5, 0.95):
                ax.axvline(float(np.quantile(v, q)), color="0.5", lw=0.8, ls="--")
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of flights")
        ax.grid(alpha=0.3)
    fig.suptitle("CDFs (dashed: 5 %, 50 %, 95 %)")
    paths.append(out / "cdf.png")
    fig.savefig(paths[-1], dpi=110)
    return paths


__all__ = ["CHUNK_COLUMNS", "DEFAULT_CHUNK_FLIGHTS", "DEFAULT_DURATION_S", "FAILURE_FLAGS", "FIGURES", "FLAGS",
           "SweepChunk", "SweepResult", "check_settings", "chunk_path", "chunk_problem", "fly_sweep_chunk",
           "plot_sweep", "quantile_ranks", "rate", "read_chunk", "run_sweep", "stats", "sweep_rocket"]
