"""Grid and Bayesian search over PID gains, seeded and checkpointed.

Both search in log space inside bounds, flying each generation of candidates as one batched
objective call. Every evaluated candidate is appended (and flushed) to the checkpoint file before
the next generation starts; a search started again on the same folder re-flies nothing it finds
there, so a killed tune resumes where it stopped and ends with the same answer.

* Grid: a full-factorial log grid, then coarse-to-fine: a smaller grid around the best point, the
  span shrinking each round, until the budget is spent.
* Bayesian: a Gaussian process (BoTorch ``SingleTaskGP``, inputs scaled to the unit cube, outcome
  log(cost) standardised) with batch acquisition (q-log noisy expected improvement): q candidates a
  round, flown in one batched simulation; a scrambled Sobol design starts it, and the second half
  of the budget searches a trust region around the best point (see ``TR_AFTER``).
"""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

Evaluate = Callable[[np.ndarray], dict[str, np.ndarray]]


@dataclass
class SearchHistory:
    """All evaluations in the order they were flown (resumed ones included)."""

    x: list[list[float]] = field(default_factory=list)
    cost: list[float] = field(default_factory=list)
    wall_s: list[float] = field(default_factory=list)  # cumulative search wall time at each evaluation
    extra: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.cost)

    def best(self) -> tuple[np.ndarray, float]:
        k = int(np.argmin(self.cost))
        return np.array(self.x[k]), self.cost[k]

    def best_so_far(self) -> np.ndarray:
        return np.minimum.accumulate(np.array(self.cost)) if self.cost else np.zeros(0)


class Checkpoint:
    """Append-only JSON-lines store of evaluated candidates (``evaluations.jsonl``)."""

    def __init__(self, folder: str | Path | None, meta: dict[str, Any] | None = None):
        self.path = None if folder is None else Path(folder) / "evaluations.jsonl"
        self.done: dict[tuple, dict[str, Any]] = {}
        self.order: list[dict[str, Any]] = []
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        meta_path = self.path.parent / "search.json"
        if meta is not None:
            if meta_path.is_file():
                old = json.loads(meta_path.read_text())
                if old != json.loads(json.dumps(meta)):
                    raise ValueError(f"{meta_path}: the folder holds a search with other settings "
                                     f"({_diff(old, meta)}); resume with the same settings or use another folder")
            else:
                from rocket_env.jsonio import write_json  # lazy: importing rocket_env registers the envs

                write_json(meta_path, meta)
        if self.path.is_file():
            for n, line in enumerate(self.path.read_text().splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                    key = self.key(rec["x"])
                except (json.JSONDecodeError, KeyError, TypeError):
                    if n == len(self.path.read_text().splitlines()):
                        break  # a line cut short by a kill: ignore it, it is flown again
                    raise ValueError(f"{self.path}:{n}: not a checkpoint record: {line[:80]!r}") from None
                self.done[key] = rec
                self.order.append(rec)

    @staticmethod
    def key(x: Sequence[float]) -> tuple:
        return tuple(float(f"{v:.12g}") for v in x)

    def get(self, x: Sequence[float]) -> dict[str, Any] | None:
        return self.done.get(self.key(x))

    def add(self, records: list[dict[str, Any]]) -> None:
        for rec in records:
            self.done[self.key(rec["x"])] = rec
            self.order.append(rec)
        if self.path is not None:
            with open(self.path, "a") as fh:
                for rec in records:
                    fh.write(json.dumps(rec) + "\n")
                fh.flush()


def _diff(old: dict, new: dict) -> str:
    keys = sorted(k for k in set(old) | set(new) if old.get(k) != json.loads(json.dumps(new.get(k))))
    return ", ".join(f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys[:4])


class Progress:
    """A one-line progress bar on stderr (no dependency)."""

    def __init__(self, total: int, label: str, enabled: bool = True):
        self.total, self.label, self.enabled = total, label, enabled and total > 0
        self.t0 = time.perf_counter()

    def update(self, done: int, best: float, x: Iterable[float] | None = None, names: Sequence[str] = ()) -> None:
        if not self.enabled:
            return
        frac = min(done / self.total, 1.0)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        gains = " ".join(f"{n} {v:.4g}" for n, v in zip(names, x, strict=False)) if x is not None else ""
        sys.stderr.write(f"\r{self.label} [{bar}] {done}/{self.total} best {best:.4g} {gains} "
                         f"({time.perf_counter() - self.t0:.0f} s)")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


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
        self.progress.update(self.hist.n, bc, bx, self.names)
        return np.array(out)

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


def grid_search(evaluate: Evaluate, bounds: Sequence[tuple[float, float]], budget: int, names: Sequence[str],
                folder: str | Path | None = None, refine: bool = True, points: int | None = None,
                progress: bool = True, meta: dict[str, Any] | None = None) -> SearchHistory:
    """Full-factorial log grid (``points`` per axis; default from the budget), then, with
    ``refine``, grids of 3 per axis around the best, the span shrinking x3 a round."""
    lo, hi = _check_bounds(bounds, names)
    d = len(names)
    if budget < 1:
        raise ValueError(f"budget = {budget}; allowed: >= 1 evaluations")
    first = points or max(2, int(math.floor((budget * (0.6 if refine else 1.0)) ** (1.0 / d) + 1e-9)))
    runner = _Runner(evaluate, Checkpoint(folder, meta), budget, Progress(budget, "tune grid", progress), names)
    axes = [np.linspace(a, b, first) for a, b in zip(lo, hi, strict=True)]
    grid = np.exp(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d))
    runner.run(grid)
    span = (hi - lo) / max(first - 1, 1)
    while refine and runner.left > 0:
        bx, _ = runner.hist.best()
        c = np.log(bx)
        span = span / 1.5
        axes = [np.clip(np.array([ci - s, ci, ci + s]), a, b) for ci, s, a, b in zip(c, span, lo, hi, strict=True)]
        cand = np.exp(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d))
        seen = {Checkpoint.key(x) for x in runner.hist.x}
        cand = np.array([x for x in cand if Checkpoint.key(x) not in seen])
        if cand.shape[0] == 0:
            if np.max(span) < 1e-6:
                break
            continue
        runner.run(cand)
    runner.progress.close()
    return runner.hist


def bayes_search(evaluate: Evaluate, bounds: Sequence[tuple[float, float]], budget: int, names: Sequence[str],
                 seed: int = 0, q: int = 8, n_init: int | None = None, folder: str | Path | None = None,
                 progress: bool = True, meta: dict[str, Any] | None = None) -> SearchHistory:
    """Batch Bayesian optimisation with BoTorch (module docstring), deterministic given ``seed``."""
    import torch

    lo, hi = _check_bounds(bounds, names)
    d = len(names)
    if budget < 1 or q < 1:
        raise ValueError(f"budget = {budget}, q = {q}; allowed: >= 1")
    n0 = min(budget, n_init or max(2 * d + 2, q))
    runner = _Runner(evaluate, Checkpoint(folder, meta), budget, Progress(budget, "tune bayes", progress), names)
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

    u0 = qmc.Sobol(d, scramble=True, seed=seed).random(n0)
    runner.run(np.exp(lo + u0 * (hi - lo)))
    round_no = 0
    budget = runner.budget
    side = TR_START  # trust-region side (unit cube) once the local phase starts
    best_before = min(runner.hist.cost)
    while runner.left > 0:
        round_no += 1
        local = runner.hist.n >= TR_AFTER * budget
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
        k = min(q, runner.left)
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


__all__ = ["Checkpoint", "SearchHistory", "bayes_search", "grid_search"]
