"""Grid and Bayesian search over PID gains, seeded and checkpointed.

Both search in log space inside bounds, flying each generation of candidates as one batched
objective call. Every evaluated candidate is appended (and flushed) to the checkpoint file before
the next generation starts; a search started again on the same folder re-flies nothing it finds
there, so a killed tune resumes where it stopped and ends with the same answer.

* Grid: a full-factorial log grid over a share of the budget (``FIRST_GRID_SHARE``), then a
  coarse-to-fine pattern search from its best point: a poll of the incumbent's 3^d neighbourhood a
  round (by default the 2d compass points first and the diagonals only when those find nothing),
  the span kept while the incumbent moves and halved only when no neighbour is better, so the
  search travels to an optimum between or beyond the first grid's cells (Kolda, Lewis and Torczon
  2003, "Optimization by direct search").
* Bayesian: a Gaussian process (BoTorch ``SingleTaskGP``, inputs scaled to the unit cube, outcome
  log(cost) standardised) with batch acquisition (q-log noisy expected improvement): q candidates a
  round, flown in one batched simulation; a scrambled Sobol design starts it, and the second half
  of the budget searches a trust region around the best point (see ``TR_AFTER``).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from rocket_env.progress import Progress

Evaluate = Callable[[np.ndarray], dict[str, np.ndarray]]

# The grid search's first grid takes at most this share of its budget; the pattern search gets the
# rest (see first_grid_points).
FIRST_GRID_SHARE = 0.25
# The first grid is flown in batches of this many candidates (a checkpoint each).
GRID_BATCH = 128
# The pattern search stops below this span (log units: a 0.1 % change of a gain).
PATTERN_TOL = 1e-3
# The pattern search's polls (experiments/tune_benchmark.py compares them on the default rocket):
# "compass" flies centre +- span along each axis (2d points) and halves the span when none is
# better: cheapest, but it stalls at kinks whose descent is diagonal (the margin penalty's, where
# the worst time along the burn switches); "full" flies all 3^d - 1 points of the neighbourhood at
# once; "staged" (the default) flies the compass points and, only when none is better, the rest of
# the neighbourhood, so a move costs 2d flights and the span halves on the full poll's evidence.
POLLS = ("staged", "compass", "full")


@dataclass
class SearchHistory:
    """All evaluations in the order they were flown (resumed ones included)."""

    x: list[list[float]] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    wall_s: list[float] = field(default_factory=list)  # cumulative search wall time at each evaluation
    extra: list[dict[str, Any]] = field(default_factory=list)
    flown: int = 0  # evaluations flown by this call (the others came from the checkpoint)

    @property
    def n(self) -> int:
        return len(self.cost)

    def best(self) -> tuple[np.ndarray, float]:
        k = int(np.argmin(self.cost))
        return np.array(self.x[k]), self.cost[k]

    def best_so_far(self) -> np.ndarray:
        return np.minimum.accumulate(np.array(self.cost)) if self.cost else np.zeros(0)


class Checkpoint:
    """Append-only JSON-lines store of evaluated candidates (``evaluations.jsonl``) and the
    search's settings (``search.json``).

    Records are appended as whole lines, flushed and fsync'ed before the next generation; a last
    line cut short by a kill is cut off when the file is opened again (one line on stderr), so a
    record is never glued onto a partial one and every later resume reads the file. ``search.json``
    is written atomically; a resume with other settings is refused. Its ``budget`` is the one
    setting a resume may change: the search keeps the plan of the budget it started with
    (:attr:`plan_budget`: the grid's first grid, the Bayesian start and trust-region phase), so
    a larger budget extends a finished search with the same history for its first evaluations,
    and a smaller one stops it early on the same path.
    """

    def __init__(self, folder: str | Path | None, meta: dict[str, Any] | None = None, budget: int | None = None,
                 dim: int | None = None):
        self.path = None if folder is None else Path(folder) / "evaluations.jsonl"
        self.dim = dim  # parameters per record (None: not checked)
        self.done: dict[tuple, dict[str, Any]] = {}
        self.order: list[dict[str, Any]] = []
        self.plan_budget: int | None = budget
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if meta is not None:
            self._settings(self.path.parent / "search.json", meta, budget)
        if self.path.is_file():
            self._read()

    def _settings(self, meta_path: Path, meta: dict[str, Any], budget: int | None) -> None:
        from rocket_env.jsonio import write_json  # lazy: importing rocket_env registers the envs

        new = json.loads(json.dumps(meta if budget is None else {**meta, "budget": budget}))
        if not meta_path.is_file():
            write_json(meta_path, new)
            return
        old = read_search_settings(meta_path)
        fixed = {k: v for k, v in old.items() if k not in _EXTENDABLE}
        if fixed != {k: v for k, v in new.items() if k not in _EXTENDABLE}:
            raise ValueError(f"{meta_path}: the folder holds a search with other settings "
                             f"({_diff(fixed, {k: v for k, v in new.items() if k not in _EXTENDABLE})}); "
                             "resume with the same settings or use another folder")
        plan = old.get("plan_budget", old.get("budget"))
        if isinstance(plan, int) and not isinstance(plan, bool):
            self.plan_budget = plan
        if budget is not None and isinstance(old.get("budget"), int) and budget > old["budget"]:
            write_json(meta_path, {**new, "plan_budget": self.plan_budget})  # extended: the plan is kept
            sys.stderr.write(f"{meta_path}: extending the search from a budget of {old['budget']} to {budget} "
                             f"evaluations (it goes on with the plan of {self.plan_budget})\n")

    def _read(self) -> None:
        """Load the records; a partial last line (a kill mid-append) is cut off the file."""
        assert self.path is not None
        data = self.path.read_bytes()
        lines = data.splitlines(keepends=True)
        pos = 0
        last_n = max((n for n, raw in enumerate(lines, 1) if raw.strip()), default=0)
        for n, raw in enumerate(lines, 1):
            last = n == last_n
            rec = _record(raw, self.dim)
            if rec is None and raw.strip():
                if not last:
                    raise ValueError(f"{self.path}:{n}: not a checkpoint record: "
                                     f"{raw[:80].decode('utf-8', 'replace')!r}")
                self._repair(pos, f"cut off a partial last line ({len(raw)} bytes at line {n}, left by a "
                                  "killed write); its candidate is flown again")
                return
            if rec is not None:
                self.done[self.key(rec["x"])] = rec
                self.order.append(rec)
                if not raw.endswith(b"\n"):  # a whole record whose newline the kill cut off
                    self._repair(pos + len(raw), f"ended the whole last record of line {n} (its newline "
                                                 "was cut by a killed write)", newline=True)
                    return
            pos += len(raw)

    def _repair(self, size: int, what: str, newline: bool = False) -> None:
        assert self.path is not None
        with open(self.path, "r+b") as fh:
            fh.truncate(size)
            if newline:
                fh.seek(size)
                fh.write(b"\n")
            fh.flush()
            os.fsync(fh.fileno())
        sys.stderr.write(f"{self.path}: {what}\n")

    @staticmethod
    def key(x: Sequence[float]) -> tuple:
        return tuple(float(f"{v:.12g}") for v in x)

    def get(self, x: Sequence[float]) -> dict[str, Any] | None:
        return self.done.get(self.key(x))

    def add(self, records: list[dict[str, Any]]) -> None:
        """Record evaluations: whole lines appended in one write, flushed and fsync'ed."""
        for rec in records:
            self.done[self.key(rec["x"])] = rec
            self.order.append(rec)
        if self.path is not None:
            with open(self.path, "a", encoding="utf-8") as fh:
                fh.write("".join(json.dumps(rec) + "\n" for rec in records))
                fh.flush()
                os.fsync(fh.fileno())


# The settings a resume may change (Checkpoint): the budget, and the budget the plan was made for.
_EXTENDABLE = ("budget", "plan_budget")


def _record(raw: bytes, dim: int | None = None) -> dict[str, Any] | None:
    """A checkpoint line's record, or None when it is blank or not one (cut short, or not a record:
    ``x`` must be ``dim`` finite numbers and ``cost`` a finite number)."""
    try:
        rec = json.loads(raw.decode("utf-8"))
        if not isinstance(rec, dict):
            return None
        x, cost = rec["x"], rec["cost"]
        Checkpoint.key(x)
        ok = (isinstance(x, list) and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                                          for v in x) and (dim is None or len(x) == dim)
              and isinstance(cost, int | float) and not isinstance(cost, bool) and math.isfinite(cost))
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError):
        return None
    return rec if ok else None


def read_search_settings(path: str | Path) -> dict[str, Any]:
    """A search folder's ``search.json`` (a one-line ValueError naming the file when it is broken)."""
    p = Path(path)
    try:
        meta = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{p}: not readable JSON ({type(exc).__name__}: {' '.join(str(exc).split())}); the "
                         "search's settings are lost: use another folder") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{p}: a JSON {type(meta).__name__}; allowed: an object (the search's settings)")
    return meta


def _diff(old: dict, new: dict) -> str:
    keys = sorted(k for k in set(old) | set(new) if old.get(k) != json.loads(json.dumps(new.get(k))))
    return ", ".join(f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys[:4])


def _progress(total: int, label: str, enabled: bool) -> Progress:
    from rocket_env.progress import Progress  # lazy: importing rocket_env registers the envs

    return Progress(total, label, enabled)


def _best_note(best: float, x: Iterable[float] | None, names: Sequence[str]) -> str:
    """The bar's postfix: the best cost so far and its parameters."""
    gains = " ".join(f"{n} {v:.3g}" for n, v in zip(names, x, strict=False)) if x is not None else ""
    return f"best {best:.4g} {gains}".rstrip()


class _Runner:
    """Evaluates candidates through the checkpoint and keeps the history."""

    def __init__(self, evaluate: Evaluate, checkpoint: Checkpoint, budget: int, progress: Progress,
                 names: Sequence[str]):
        self.evaluate, self.ckpt, self.budget, self.progress, self.names = evaluate, checkpoint, budget, progress, names
        self.hist = SearchHistory()
        self.t0 = time.perf_counter()
        self.flown = 0

    def run(self, xs: np.ndarray) -> np.ndarray:
        xs = np.atleast_2d(xs)[: max(self.budget - self.hist.n, 0)]
        if xs.shape[0] == 0:
            return np.zeros(0)
        new = [x for x in xs if self.ckpt.get(x) is None]
        if new:
            res = self.evaluate(np.array(new))
            wall = time.perf_counter() - self.t0
            recs = [{"x": [float(v) for v in x], "cost": float(res["cost"][k]), "wall_s": wall,
                     **{key: np.asarray(val[k]).tolist() for key, val in res.items() if key != "cost"}}
                    for k, x in enumerate(new)]
            self.ckpt.add(recs)
            self.flown += len(new)
            self.hist.flown += len(new)
        out = []
        elapsed = time.perf_counter() - self.t0
        for x in xs:
            rec = self.ckpt.get(x)
            assert rec is not None  # every candidate was either found in the checkpoint or flown and added above
            self.hist.x.append([float(v) for v in x])
            self.hist.cost.append(float(rec["cost"]))
            self.hist.wall_s.append(float(rec.get("wall_s", elapsed)))
            self.hist.extra.append({k: v for k, v in rec.items() if k not in ("x", "cost")})
            out.append(rec["cost"])
        bx, bc = self.hist.best()
        self.progress.update(self.hist.n, _best_note(bc, bx, self.names))
        return np.array(out)

    @property
    def plan(self) -> int:
        """The budget the search plans for (the checkpoint's :attr:`Checkpoint.plan_budget`)."""
        return self.ckpt.plan_budget or self.budget

    @property
    def left(self) -> int:
        return self.budget - self.hist.n


def _check_bounds(bounds: Sequence[tuple[float, float]], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    from rocket_env.validate import error  # lazy: importing rocket_env registers the envs

    lo = np.array([b[0] for b in bounds], dtype=float)
    hi = np.array([b[1] for b in bounds], dtype=float)
    for n, a, b in zip(names, lo, hi, strict=True):
        if not (math.isfinite(a) and math.isfinite(b) and 0.0 < a < b):
            raise error(f"bounds for {n}", (float(a), float(b)), "0 < low < high, finite (the search is in log space)")
    return np.log(lo), np.log(hi)


def first_grid_points(budget: int, d: int, share: float = FIRST_GRID_SHARE) -> int:
    """Points per axis of the grid search's full-factorial first grid: the most whose grid fits in
    ``share`` of the budget, at least 2 (the corners) and at most the budget's own grid."""
    if budget < 1 or d < 1:
        raise ValueError(f"budget = {budget}, dimensions = {d}; allowed: >= 1 each")
    fit = int(math.floor((budget * share) ** (1.0 / d) + 1e-9))
    return max(2, min(fit, int(math.floor(budget ** (1.0 / d) + 1e-9))))


def grid_search(evaluate: Evaluate, bounds: Sequence[tuple[float, float]], budget: int, names: Sequence[str],
                folder: str | Path | None = None, refine: bool = True, points: int | None = None,
                progress: bool = True, meta: dict[str, Any] | None = None, tol: float = PATTERN_TOL,
                poll: str = "staged", progress_label: str = "tune grid") -> SearchHistory:
    """Full-factorial log grid (``points`` per axis; default :func:`first_grid_points`), then, with
    ``refine``, a coarse-to-fine pattern search from its best point (see :func:`pattern_search`),
    starting at half the grid's spacing, until the budget is spent or the span is below ``tol``
    (log units; the search may end before its budget). ``progress_label`` names it in the progress lines."""
    lo, hi = _check_bounds(bounds, names)
    d = len(names)
    if budget < 1:
        raise ValueError(f"budget = {budget}; allowed: >= 1 evaluations")
    if not tol > 0.0:
        raise ValueError(f"tol = {tol}; allowed: > 0 (log units)")
    stages = _poll_offsets(poll, d)
    checkpoint = Checkpoint(folder, meta, budget, dim=len(names))
    runner = _Runner(evaluate, checkpoint, budget, _progress(budget, progress_label, progress), names)
    plan = runner.plan  # a resumed search keeps the first grid of the budget it started with
    first = points or (first_grid_points(plan, d) if refine else max(2, int(math.floor(plan ** (1.0 / d) + 1e-9))))
    if first < 2:
        raise ValueError(f"points = {first}; allowed: >= 2 per axis (the grid spans the bounds)")
    axes = [np.linspace(a, b, first) for a, b in zip(lo, hi, strict=True)]
    u_grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
    # flown in batches so that a kill during a large grid loses one batch, not the grid
    cost = np.concatenate([runner.run(np.exp(u_grid[k : k + GRID_BATCH])) for k in range(0, len(u_grid), GRID_BATCH)])
    if refine and runner.left > 0:
        k = int(np.argmin(cost))
        _pattern(runner, lo, hi, u_grid[k], 0.5 * (hi - lo) / (first - 1), tol, stages)
    runner.progress.close()
    return runner.hist


def pattern_search(evaluate: Evaluate, bounds: Sequence[tuple[float, float]], budget: int, names: Sequence[str],
                   start: ArrayLike, span: ArrayLike, folder: str | Path | None = None,
                   progress: bool = True, meta: dict[str, Any] | None = None, tol: float = PATTERN_TOL,
                   label: str = "pattern", poll: str = "staged") -> SearchHistory:
    """Coarse-to-fine pattern search in log space from ``start`` (gains) with an initial ``span``
    (log units per axis, e.g. 0.5 for a factor e^0.5 = 1.65).

    Each round polls the incumbent's neighbourhood, each stage of the poll one batch: with
    ``poll="compass"`` the 2d points centre +- span along each axis, with ``"full"`` the 3^d - 1
    points of the neighbourhood, with ``"staged"`` the compass points and then, if none is better,
    the rest of the neighbourhood (see :data:`POLLS`); clipped to the bounds, points flown before are
    not flown again. The best point of a stage better than the centre becomes the centre with the
    span kept, so the pattern travels as far as the landscape leads it; when the whole poll finds
    nothing better the span is halved. It stops when the budget is spent or the largest span is
    below ``tol``."""
    lo, hi = _check_bounds(bounds, names)
    stages = _poll_offsets(poll, len(names))
    if budget < 1:
        raise ValueError(f"budget = {budget}; allowed: >= 1 evaluations")
    u0 = np.log(np.asarray(start, dtype=float))
    s0 = np.broadcast_to(np.asarray(span, dtype=float), u0.shape).copy()
    if u0.shape != lo.shape or not np.all((u0 >= lo) & (u0 <= hi)):
        raise ValueError(f"start = {np.asarray(start).tolist()}; allowed: {len(names)} gains inside the bounds")
    if not np.all(np.isfinite(s0) & (s0 > 0.0)):
        raise ValueError(f"span = {s0.tolist()}; allowed: positive, finite (log units)")
    if not tol > 0.0:
        raise ValueError(f"tol = {tol}; allowed: > 0 (log units)")
    checkpoint = Checkpoint(folder, meta, budget, dim=len(names))
    runner = _Runner(evaluate, checkpoint, budget, _progress(budget, f"tune {label}", progress),
                     names)
    runner.run(np.exp(u0))
    if runner.left > 0:
        _pattern(runner, lo, hi, u0, s0, tol, stages)
    runner.progress.close()
    return runner.hist


def _poll_offsets(poll: str, d: int) -> list[np.ndarray]:
    """The poll's stages, each its directions in units of the span, (P, d), in a fixed order (ties go
    to the first)."""
    compass = np.vstack([np.eye(d), -np.eye(d)])
    cube = np.stack(np.meshgrid(*([np.array([-1.0, 0.0, 1.0])] * d), indexing="ij"), axis=-1).reshape(-1, d)
    if poll == "compass":
        return [compass]
    if poll == "full":
        return [cube[np.any(cube != 0.0, axis=1)]]
    if poll == "staged":
        return [compass, cube[np.sum(np.abs(cube), axis=1) > 1]] if d > 1 else [compass]
    raise ValueError(f"poll = {poll!r}; allowed: {', '.join(POLLS)}")


def _pattern(runner: _Runner, lo: np.ndarray, hi: np.ndarray, centre: np.ndarray, span: np.ndarray,
             tol: float, stages: list[np.ndarray]) -> None:
    """The pattern rounds of :func:`pattern_search` on a runner whose history holds ``centre``.

    Every decision reads the history only (never the checkpoint), so a resumed search replays the
    same rounds and flies only what the killed one had not."""
    known = {Checkpoint.key(x): c for x, c in zip(runner.hist.x, runner.hist.cost, strict=True)}
    centre = centre.copy()
    span = span.copy()
    c_key = Checkpoint.key(np.exp(centre))
    while runner.left > 0 and float(np.max(span)) >= tol:
        moved = False
        for offsets in stages:
            u = np.clip(centre + offsets * span, lo, hi)
            cand_u, cand_keys = [], []
            for row in u:
                key = Checkpoint.key(np.exp(row))
                if key != c_key and key not in cand_keys:
                    cand_u.append(row)
                    cand_keys.append(key)
            new = [k for k, key in enumerate(cand_keys) if key not in known]
            if new:
                costs = runner.run(np.exp(np.array([cand_u[k] for k in new])))
                for k, c in zip(new, costs, strict=False):  # a budget cut short leaves the rest unknown
                    known[cand_keys[k]] = float(c)
            best_k, best_c = -1, known[c_key]
            for k, key in enumerate(cand_keys):
                if key in known and known[key] < best_c:
                    best_k, best_c = k, known[key]
            if best_k >= 0:
                centre, c_key = cand_u[best_k], cand_keys[best_k]
                moved = True
                break
        if not moved:
            span = span / 2.0


def bayes_search(evaluate: Evaluate, bounds: Sequence[tuple[float, float]], budget: int, names: Sequence[str],
                 seed: int = 0, q: int = 8, n_init: int | None = None, folder: str | Path | None = None,
                 progress: bool = True, meta: dict[str, Any] | None = None,
                 progress_label: str = "tune bayes") -> SearchHistory:
    """Batch Bayesian optimisation with BoTorch (module docstring), deterministic given ``seed``;
    ``progress_label`` names it in the progress lines."""
    import torch

    lo, hi = _check_bounds(bounds, names)
    d = len(names)
    if budget < 1 or q < 1:
        raise ValueError(f"budget = {budget}, q = {q}; allowed: >= 1")
    checkpoint = Checkpoint(folder, meta, budget, dim=len(names))
    runner = _Runner(evaluate, checkpoint, budget, _progress(budget, progress_label, progress),
                     names)
    n0 = min(runner.plan, n_init or max(2 * d + 2, q))  # a resumed search keeps the plan it started with
    threads = torch.get_num_threads()
    # the GP and acquisition work on tiny matrices: one thread is ~10x faster than two fighting
    # the simulator's threads for the same cores (measured: 2.4 s against 23 s a round)
    torch.set_num_threads(1)
    try:
        with warnings.catch_warnings():
            # GP jitter notes and acquisition restarts are routine on a few dozen points
            warnings.filterwarnings("ignore", message=".*not p.d., added jitter.*")
            warnings.filterwarnings("ignore", message=".*Optimization failed.*", category=RuntimeWarning)
            return _bayes_rounds(runner, lo, hi, d, n0, q, seed)
    finally:
        torch.set_num_threads(threads)
        runner.progress.close()


def _bayes_rounds(runner: _Runner, lo: np.ndarray, hi: np.ndarray, d: int, n0: int, q: int,
                  seed: int) -> SearchHistory:
    import torch
    from botorch.acquisition.logei import qLogNoisyExpectedImprovement
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Standardize
    from botorch.optim import optimize_acqf
    from gpytorch.mlls import ExactMarginalLogLikelihood
    from scipy.stats import qmc

    # the first n0 points of the scrambled sequence (drawn as a power of 2, which Sobol' balances)
    u0 = qmc.Sobol(d, scramble=True, seed=seed).random_base2(max(0, math.ceil(math.log2(n0))))[:n0]
    runner.run(np.exp(lo + u0 * (hi - lo)))
    round_no = 0
    plan = runner.plan  # the phases follow the budget the search started with, so an extension replays them
    side = TR_START  # trust-region side (unit cube) once the local phase starts
    best_before = min(runner.hist.cost)
    while runner.left > 0:
        round_no += 1
        local = runner.hist.n >= TR_AFTER * plan
        if local:  # a box around the incumbent, halved after a round without improvement
            cx = (np.log(runner.hist.best()[0]) - lo) / (hi - lo)
            box = np.stack([np.clip(cx - side / 2, 0.0, 1.0), np.clip(cx + side / 2, 0.0, 1.0)])
        else:
            box = np.stack([np.zeros(d), np.ones(d)])
        unit = torch.tensor(box, dtype=torch.float64)
        torch.manual_seed(seed * 1000 + round_no)
        xs = (np.log(np.array(runner.hist.x)) - lo) / (hi - lo)
        ys = -np.log(np.maximum(np.array(runner.hist.cost), 1e-12))  # maximise -log cost
        train_x = torch.tensor(xs, dtype=torch.float64)
        train_y = torch.tensor(ys[:, None], dtype=torch.float64)
        gp = SingleTaskGP(train_x, train_y, outcome_transform=Standardize(m=1))
        fit_gpytorch_mll(ExactMarginalLogLikelihood(gp.likelihood, gp))
        acq = qLogNoisyExpectedImprovement(gp, train_x, prune_baseline=True)
        # a round's size follows the plan (the run stops at its own budget), so a finished search
        # extended with a larger budget proposes its last round again, whole, as it did
        k = min(q, plan - runner.hist.n) if runner.hist.n < plan else min(q, runner.left)
        cand, _ = optimize_acqf(acq, bounds=unit, q=k, num_restarts=4, raw_samples=128,
                                options={"seed": seed * 1000 + round_no, "maxiter": 100})
        u = cand.detach().numpy().clip(0.0, 1.0)
        runner.run(np.exp(lo + u * (hi - lo)))
        best_now = min(runner.hist.cost)
        if local:
            side = min(side * 2.0, TR_START) if best_now < best_before * (1 - 1e-3) else max(side / 2.0, TR_MIN)
        best_before = best_now
    return runner.hist


# The local phase of the Bayesian search (TuRBO-like, Eriksson et al. 2019): after this share of
# the budget the acquisition is optimised in a box around the best point so far, which keeps a
# rugged landscape (saturation, failures) from leaving the search stuck in a far basin.
TR_AFTER = 0.5
TR_START = 0.4
TR_MIN = 0.025


__all__ = ["FIRST_GRID_SHARE", "GRID_BATCH", "PATTERN_TOL", "POLLS", "Checkpoint", "SearchHistory", "bayes_search",
           "first_grid_points", "grid_search", "pattern_search", "read_search_settings"]
