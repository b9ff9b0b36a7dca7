"""Tune results read back: what ``bench --grid-result/--bayes-result/--lqr-result/--mpc-result`` and
``train --residual pid:FILE`` accept from ``rocket-env tune``'s ``result.json``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def read_tune_result(path: str, rocket, family: str, method: str | None = None,
                     fill_fixed: bool = False) -> dict[str, Any]:
    """A tune result given to the bench for one row (or to ``train --residual pid:FILE``), checked
    before anything is flown: it must be a readable JSON tune result of this family and method
    (None: any), for this rocket, with every parameter of the family, tuned with this rocket
    file's PID structure. ``fill_fixed``: a parameter the file does not hold takes the rocket
    file's value (a tune-benchmark optimum, ``experiments/data/tune_optimum/``, holds only the
    searched gains). One-line errors name the file."""
    from tuners.families import make_family

    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read a tune result ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: not a tune result (a JSON object from rocket-env tune)")
    fam = make_family(family, rocket)
    got = (doc.get("family", "pid"), doc.get("method"))
    if got[0] != family or (got[1] is not None and method is not None and got[1] != method):
        raise ValueError(f"{path}: a {got[0]} {got[1]} tune result; allowed here: a {family} {method or ''} one")
    if doc.get("rocket") not in (None, rocket.name):
        raise ValueError(f"{path}: tuned for rocket {doc.get('rocket')!r}; allowed here: {rocket.name!r}")
    raw = doc.get("parameters") or doc.get("gains") or {}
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


__all__ = ["read_tune_result"]
