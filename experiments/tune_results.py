"""Tune results read back: what ``bench --grid-result/--bayes-result/--lqr-result/--mpc-result`` and
``train --residual pid:FILE`` accept from ``rocket-env tune``'s ``result.json``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.validate import finite

BOUNDS_WIDEN = 100.0  # a tune result's value is held to its family's search bounds widened this much each way


def _read_result(path: str | Path) -> dict[str, Any]:
    """The JSON object of a tune result file, which names a family or holds PID gains (one-line
    errors name the file)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read a tune result ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: not a tune result (a JSON object from rocket-env tune)")
    if "family" not in doc and "gains" not in doc:
        raise ValueError(f"{path}: no family and no gains; allowed: a rocket-env tune result (family and "
                         "parameters) or a PID optimum (gains)")
    return doc


def tune_result_family(path: str) -> str:
    """The controller family a tune result names (``family``; a file without it and with PID
    ``gains``, as a tune-benchmark optimum, is a PID result). One-line errors name the file."""
    from tuners.families import FAMILIES

    family = _read_result(path).get("family", "pid")
    if family not in FAMILIES:
        raise ValueError(f"{path}: family = {family!r}; allowed: {', '.join(FAMILIES)}")
    return str(family)


def value_bounds(fam: Any) -> dict[str, tuple[float, float]]:
    """The plausible range of each parameter of family ``fam``: its search bounds
    (``default_bounds`` over every parameter) widened :data:`BOUNDS_WIDEN` x upward, from 0 (a gain or
    weight of 0 switches its term off) or the bound widened downward when it is negative, and always
    holding the family's own default."""
    from tuners.families import make_family

    every = make_family(fam.kind, fam.rocket, names=fam.params)
    out = {}
    for k, (lo, hi) in every.default_bounds().items():
        d = float(every.fixed[k])
        out[k] = (min(0.0 if lo >= 0 else lo * BOUNDS_WIDEN, d), max(hi * BOUNDS_WIDEN, d))
    return out


def read_tune_result(path: str, rocket, family: str, method: str | None = None,
                     fill_fixed: bool = False) -> dict[str, Any]:
    """A tune result given to the bench for one row (or to ``train --residual pid:FILE``), checked
    before anything is flown: it must be a readable JSON tune result of this family and method
    (None: any), for this rocket, with every parameter of the family, tuned with this rocket
    file's PID structure. ``fill_fixed``: a parameter the file does not hold takes the rocket
    file's value (a tune-benchmark optimum, ``experiments/data/tune_optimum/``, holds only the
    searched gains). One-line errors name the file."""
    from tuners.families import make_family

    doc = _read_result(path)
    fam = make_family(family, rocket)
    got = (doc.get("family", "pid"), doc.get("method"))
    if got[0] != family or (got[1] is not None and method is not None and got[1] != method):
        raise ValueError(f"{path}: a {got[0]} {got[1]} tune result; allowed here: a {family} {method or ''} one")
    if doc.get("rocket") not in (None, rocket.name):
        raise ValueError(f"{path}: tuned for rocket {doc.get('rocket')!r}; allowed here: {rocket.name!r}")
    raw = doc.get("parameters") or doc.get("gains")
    if not isinstance(raw, dict) or not raw:
        raise ValueError(f"{path}: no gains or parameters; allowed: a tune result with the {family} parameters "
                         f"{list(fam.params)}")
    limits = value_bounds(fam)
    for k, v in raw.items():
        if k not in fam.params:
            continue
        finite(f"{path}: {k}", v, style="plain")
        lo, hi = limits[k]
        if not lo <= v <= hi:
            raise ValueError(f"{path}: {k} = {v!r}; allowed: [{lo:.4g}, {hi:.4g}] (0 to the {family} search "
                             f"bounds widened {BOUNDS_WIDEN:g}x)")
    if fill_fixed:
        raw = {**{k: v for k, v in fam.fixed.items() if k in fam.params}, **raw}
        doc = {**doc, "gains" if "gains" in doc else "parameters": raw}
    missing = [k for k in fam.params if k not in raw]
    if missing:
        raise ValueError(f"{path}: parameters {missing} missing; a {family} result needs {list(fam.params)}")
    if family == "pid" and "gains" in doc:
        for key in ("torque_controller", "anti_windup", "derivative_on"):
            mine = getattr(rocket.controller, key)
            if key in doc["gains"] and doc["gains"][key] != mine:
                raise ValueError(f"{path}: tuned with {key} = {doc['gains'][key]!r}; this rocket file flies "
                                 f"{mine!r} (tune it with the same [controller] section)")
    return doc


def result_values(doc: dict[str, Any], fam: Any) -> dict[str, float]:
    """The family's parameters a tune result (:func:`read_tune_result`'s document) holds."""
    return {k: float(v) for k, v in (doc.get("parameters") or doc["gains"]).items() if k in fam.params}


def family_controller(fam: Any, values: dict[str, float]) -> tuple[Any, np.ndarray]:
    """(controller, parameter vector) of ``values`` in family ``fam``: the values it does not tune
    become its fixed ones; a batched family (PID) gets a one-row batch."""
    fam.fixed.update({k: v for k, v in values.items() if k not in fam.names})
    x = fam.vector(values)
    return fam.controller(x[None, :] if fam.batched else x), x


__all__ = ["BOUNDS_WIDEN", "family_controller", "read_tune_result", "result_values", "tune_result_family",
           "value_bounds"]
