"""JSON-safe copies of results: non-finite floats become null, numpy scalars plain numbers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def finite_json(obj: Any, drop_private: bool = False) -> Any:
    """A copy of ``obj`` that ``json.dumps`` writes as valid JSON (NaN and inf -> None);
    ``drop_private`` leaves out dict keys starting with "_" (in-memory extras of a result)."""
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v, drop_private) for k, v in obj.items()
                if not (drop_private and str(k).startswith("_"))}
    if isinstance(obj, list | tuple):
        return [finite_json(v, drop_private) for v in obj]
    return obj
