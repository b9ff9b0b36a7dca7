"""rocket_env.jsonio: one converter for every JSON file (non-finite floats, numpy, complex, as_dict
objects) and the atomic writer."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rocket_env.jsonio import dumps, to_json, write_json

NAN, INF = float("nan"), float("inf")


def test_nonfinite_null_is_the_default():
    assert to_json({"a": NAN, "b": [INF, -INF, 1.5], "c": (2, "x", None, True)}) == {
        "a": None, "b": [None, None, 1.5], "c": [2, "x", None, True]}


def test_nonfinite_string_writes_infinities_as_strings_and_nan_as_null():
    assert to_json([INF, -INF, NAN, np.float64(-INF), 0.25], nonfinite="string") == ["inf", "-inf", None, "-inf", 0.25]


def test_nonfinite_keep_leaves_floats():
    out = to_json({"x": [NAN, INF]}, nonfinite="keep")
    assert math.isnan(out["x"][0]) and out["x"][1] == INF


def test_numpy_values_become_python_values():
    out = to_json({"f": np.float32(0.5), "i": np.int64(3), "b": np.bool_(True), "a": np.arange(3),
                   "m": np.eye(2), "s": np.str_("t")})
    assert out == {"f": 0.5, "i": 3, "b": True, "a": [0, 1, 2], "m": [[1.0, 0.0], [0.0, 1.0]], "s": "t"}
    assert type(out["i"]) is int and type(out["b"]) is bool and type(out["f"]) is float


def test_complex_is_a_pair():
    assert to_json([1 + 2j, np.complex128(complex(INF, -1))], nonfinite="string") == [[1.0, 2.0], ["inf", -1.0]]


def test_as_dict_objects_and_drop_private():
    @dataclass
    class Point:
        x: float

        def as_dict(self):
            return {"x": self.x, "_cache": 1}

    assert to_json({"p": Point(INF), "_hidden": 1}, drop_private=True) == {"p": {"x": None}}


def test_unknown_objects_raise_or_go_through_default():
    with pytest.raises(TypeError, match="not JSON-convertible: object"):
        to_json({"a": object()})
    assert to_json({"p": Path("a/b")}, default=str) == {"p": "a/b"}


def test_keys_json_accepts_are_kept_others_are_strings():
    out = to_json({1: "a", "b": 2, np.int64(3): 4, (1, 2): 5})
    assert out == {1: "a", "b": 2, 3: 4, "(1, 2)": 5}


def test_bad_nonfinite_option_names_the_field():
    with pytest.raises(ValueError, match="nonfinite = 'nan'; allowed: null, string, keep"):
        to_json(1.0, nonfinite="nan")


_leaf = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True),
                  st.text(max_size=5))
_tree = st.recursive(_leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=4), c, max_size=4),
                     max_leaves=20)


@given(_tree)
def test_null_output_is_strict_json_and_idempotent(obj):
    out = to_json(obj)
    text = json.dumps(out, allow_nan=False)  # raises on any NaN/inf left
    assert json.loads(text) == out
    assert to_json(out) == out


@given(_tree)
def test_string_output_is_strict_json(obj):
    json.dumps(to_json(obj, nonfinite="string"), allow_nan=False)


def test_write_json_is_the_dumps_text_and_leaves_no_temporary(tmp_path):
    doc = {"a": [1, 2.5], "b": {"c": None}}
    p = write_json(tmp_path / "out.json", doc)
    assert p.read_text() == json.dumps(doc, indent=1) == dumps(doc)
    write_json(p, doc, end="\n")
    assert p.read_text() == json.dumps(doc, indent=1) + "\n"
    assert os.listdir(tmp_path) == ["out.json"]


def test_write_json_keeps_the_old_file_when_the_write_fails(tmp_path):
    p = write_json(tmp_path / "out.json", {"ok": True})
    with pytest.raises(TypeError):
        write_json(p, {"bad": object()})
    assert json.loads(p.read_text()) == {"ok": True}
    assert os.listdir(tmp_path) == ["out.json"]
    with pytest.raises(FileNotFoundError):
        write_json(tmp_path / "missing" / "x.json", {})
