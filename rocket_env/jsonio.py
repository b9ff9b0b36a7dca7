"""JSON for results and run files: one converter (:func:`to_json`) and one atomic writer (:func:`write_json`).

Every JSON file the project writes goes through here, so "what does a NaN, an infinity, a numpy
scalar or a complex look like in our files" has one answer, chosen per file by the options.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Mapping
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:  # typing-only name from the standard library's stubs
    from _typeshed import DataclassInstance

NonFinite = Literal["null", "string", "keep"]
NON_FINITE = ("null", "string", "keep")


def to_json(obj: Any, *, nonfinite: NonFinite = "null", drop_private: bool = False,
            default: Callable[[Any], Any] | None = None) -> Any:
    """A copy of ``obj`` made of plain JSON types (dict, list, str, int, float, bool, None).

    Parameters
    ----------
    obj
        Nested dicts (any ``Mapping``), lists, tuples and numpy arrays of numbers, strings, bools,
        None, numpy scalars, complex numbers and objects with an ``as_dict()`` method.
    nonfinite
        How NaN and +-inf floats are written: ``"null"`` (both as None: valid JSON for any reader),
        ``"string"`` (NaN as None, +-inf as the strings ``"inf"``/``"-inf"``, so a margin that is
        infinite stays distinguishable from one that is undefined), ``"keep"`` (left as floats; for
        in-memory copies, ``json.dumps`` would write the non-standard ``NaN``/``Infinity``).
    drop_private
        Leave out dict keys starting with ``"_"`` (in-memory extras of a result).
    default
        Called on any other object, its result converted in turn (e.g. ``str``); None raises a
        TypeError naming the type.

    Returns
    -------
    Any
        The converted copy. numpy scalars become Python numbers, tuples and arrays lists, a complex
        ``[re, im]`` (each part converted as a float), ``as_dict()`` objects their dict. Dict keys
        that ``json.dumps`` accepts (str, int, float, bool, None) are kept as they are; other keys
        (numpy scalars converted first) are written with ``str``.
    """
    if nonfinite not in NON_FINITE:
        raise ValueError(f"nonfinite = {nonfinite!r}; allowed: {', '.join(NON_FINITE)}")

    def conv(x: Any) -> Any:
        if x is None or isinstance(x, bool | str):
            return x
        if isinstance(x, np.generic):
            x = x.item()  # np.float64 -> float, np.int64 -> int, np.bool_ -> bool, np.complex128 -> complex
            if x is None or isinstance(x, bool | str):
                return x
        if isinstance(x, int):
            return x
        if isinstance(x, float):
            x = float(x)
            if math.isfinite(x) or nonfinite == "keep":
                return x
            if nonfinite == "string" and math.isinf(x):
                return "inf" if x > 0 else "-inf"
            return None
        if isinstance(x, complex):
            return [conv(float(x.real)), conv(float(x.imag))]
        if isinstance(x, Mapping):
            return {key(k): conv(v) for k, v in x.items() if not (drop_private and str(k).startswith("_"))}
        if isinstance(x, list | tuple | np.ndarray):
            return [conv(v) for v in x]
        as_dict = getattr(x, "as_dict", None)
        if callable(as_dict) and not isinstance(x, type):
            return conv(as_dict())
        if default is not None:
            return conv(default(x))
        raise TypeError(f"not JSON-convertible: {type(x).__name__}")

    def key(k: Any) -> Any:
        if isinstance(k, np.generic):
            k = k.item()
        return k if k is None or isinstance(k, str | int | float | bool) else str(k)

    return conv(obj)


class JsonFields:
    """Mixin for result dataclasses: ``as_dict()`` gives every field JSON-safe (:func:`to_json` with
    +-inf written as the strings "inf"/"-inf", NaN as None, a complex as [re, im])."""

    def as_dict(self: DataclassInstance) -> dict[str, Any]:
        return to_json({f.name: getattr(self, f.name) for f in fields(self)}, nonfinite="string")


def dumps(obj: Any, *, indent: int | None = 1, end: str = "", default: Callable[[Any], Any] | None = None) -> str:
    """``json.dumps(obj, indent=indent, default=default) + end``: the text :func:`write_json` writes."""
    return json.dumps(obj, indent=indent, default=default) + end


def write_json(path: str | os.PathLike[str], obj: Any, *, indent: int | None = 1, end: str = "",
               default: Callable[[Any], Any] | None = None) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically: a reader sees the old file or the whole new one.

    The text (:func:`dumps`; convert ``obj`` with :func:`to_json` first where it may hold NaN,
    numpy values or complex numbers) goes to a temporary file in the same folder, is flushed to
    disk (fsync) and renamed over ``path`` (``os.replace``), so a kill mid-write never leaves a
    cut-short file. The folder must exist.

    Parameters
    ----------
    path
        The file to (over)write.
    obj
        JSON-ready data.
    indent
        ``json.dumps`` indent (1 in every project file; None: one line).
    end
        Text after the JSON (``"\\n"`` for files meant to be read in an editor or appended to).
    default
        ``json.dumps`` fallback for objects it cannot write (e.g. ``str``).

    Returns
    -------
    Path
        ``path``.
    """
    data = dumps(obj, indent=indent, end=end, default=default).encode("utf-8")
    return write_atomic(path, lambda fh: fh.write(data))


def digest(obj: Any) -> str:
    """A short stable digest (16 hex digits) of JSON-like data that may hold dataclasses, numpy
    arrays and scalars and paths: sha256 of its JSON with sorted keys (arrays as their float values
    and shape). The one digest of settings the checkpoints and sweep manifests compare."""
    def plain(o: Any) -> Any:
        if is_dataclass(o) and not isinstance(o, type):
            return {f.name: getattr(o, f.name) for f in fields(o)}
        if isinstance(o, np.ndarray):
            return [float(v) for v in o.ravel()] + [list(o.shape)]
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"digest: a {type(o).__name__} cannot be digested")

    text = json.dumps(obj, sort_keys=True, default=plain)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def write_atomic(path: str | os.PathLike[str], fill: Callable[[IO[bytes]], Any]) -> Path:
    """Write a file atomically: ``fill(fh)`` writes the bytes into a temporary file in the same
    folder, which is flushed to disk (fsync) and renamed over ``path`` (``os.replace``); a kill
    mid-write leaves the old file or none, never a cut-short one (the one owner of that rule:
    :func:`write_json`, the sweep's chunk files). The folder must exist. Returns ``path``."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.{os.urandom(4).hex()}.tmp")
    try:
        with open(tmp, "xb") as fh:  # plain open: the file gets the usual permissions (umask), as write_text
            fill(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return p


__all__ = ["JsonFields", "NON_FINITE", "NonFinite", "digest", "dumps", "to_json", "write_atomic", "write_json"]
