"""Property-based fuzz of the rocket (TOML) and motor (RASP .eng) readers: a mutated file gives either a
documented error (a ValueError subclass with a one-line message naming the file) or a rocket whose
simulated flight is finite; nothing else (no other exception, no NaN or inf in the flight).

The default run tries a bounded, derandomised set of cases; ``-m slow`` runs 10,000 of each. Each test
prints its counts (cases, documented errors, finite flights) at the end (``pytest -s`` shows them).
"""

from __future__ import annotations

import math
import tomllib
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rocket_env.config import ROCKETS_DIR, load_rocket
from rocket_env.config.motor import BUILTIN_MOTOR_DIR, read_eng
from rocket_env.sim import simulate

ROCKET_TEXTS = {p.stem: p.read_text(encoding="utf-8") for p in sorted(ROCKETS_DIR.glob("*.toml"))}
ENG_TEXTS = {p.stem: p.read_text(encoding="utf-8") for p in sorted(BUILTIN_MOTOR_DIR.glob("*.eng"))}
DEFAULT_CASES = 200
SLOW_CASES = 10_000
MAX_PHYSICS_STEPS = 100_000  # a fuzzed physics_dt_s of 1e-6 s would otherwise fly 10^7 steps per case

FACTORS = (0.0, -1.0, 5e-324, 1e-300, 1e-30, 1e-6, 1e-3, 0.1, 0.5, 0.8, 0.9, 1.1, 1.25, 2.0, 10.0, 1e3, 1e6, 1e30,
           1e300, 1e308)
WRONG_TYPES = st.one_of(  # fresh containers each draw: a mutation must not change the strategy's constant
    st.text(max_size=6), st.booleans(), st.builds(list), st.builds(lambda: [1]), st.builds(lambda: {"a": 1}),
    st.just(10**310),
    st.just(-(10**40)), st.sampled_from([math.inf, -math.inf, math.nan]), st.integers(-(2**63), 2**63 - 1),
)


def _scalar_toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').encode("unicode_escape").decode("ascii") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_scalar_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_scalar_toml(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _key(k: str) -> str:
    return k if k.replace("_", "").isalnum() and k.isascii() and k else _scalar_toml(k)


def to_toml(raw: dict[str, Any]) -> str:
    """A small TOML writer for the shapes a rocket file has: tables, arrays of tables, plain values."""
    lines: list[str] = []
    for name, value in raw.items():
        if isinstance(value, dict):
            lines.append(f"[{_key(name)}]")
            lines += [f"{_key(k)} = {_scalar_toml(v)}" for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(t, dict) for t in value):
            for t in value:
                lines.append(f"[[{_key(name)}]]")
                lines += [f"{_key(k)} = {_scalar_toml(v)}" for k, v in t.items()]
        else:
            lines.insert(0, f"{_key(name)} = {_scalar_toml(value)}")
    return "\n".join(lines) + "\n"


def _leaves(raw: dict[str, Any]) -> list[tuple[Any, Any]]:
    """(container, key) of every value inside the file's tables (fin sets and list items included)."""
    out: list[tuple[Any, Any]] = []

    def walk(container: Any) -> None:
        items = container.items() if isinstance(container, dict) else enumerate(container)
        for k, v in list(items):
            out.append((container, k))
            if isinstance(v, dict | list):
                walk(v)

    walk(raw)
    return out


@st.composite
def rocket_files(draw: st.DrawFn) -> bytes:
    """A built-in rocket file mutated: numbers scaled by huge or tiny factors, values of the wrong type,
    keys or sections missing, unknown keys, then (sometimes) random bytes written into the text."""
    raw = tomllib.loads(ROCKET_TEXTS[draw(st.sampled_from(sorted(ROCKET_TEXTS)))])
    for _ in range(draw(st.integers(1, 3))):
        leaves = _leaves(raw)
        if not leaves:
            break
        container, key = draw(st.sampled_from(leaves))
        value = container[key]
        op = draw(st.sampled_from(("scale", "scale", "scale", "scale", "type", "drop", "unknown")))
        if op == "scale" and isinstance(value, int | float) and not isinstance(value, bool):
            factor = draw(st.sampled_from(FACTORS))
            container[key] = value * factor if abs(value) < 1e300 else value  # a 310-digit int stays as it is
        elif op == "type" or op == "scale":
            container[key] = draw(WRONG_TYPES)
        elif op == "drop":
            del container[key]
        elif isinstance(container, dict):
            container[draw(st.sampled_from(("bogus", "span_in", "mass_g", "fins")))] = draw(WRONG_TYPES)
    data = to_toml(raw).encode("utf-8")
    if draw(st.integers(0, 4)) == 0:  # random bytes somewhere in the text
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.binary(min_size=1, max_size=8)) + data[at:]
    return data


_NUMBER_TOKEN = st.sampled_from(("0", "-1", "1e308", "1e-308", "nan", "inf", "-inf", "1e999", "9" * 310, "abc", "-",
                                 "0x10", "1_0", ""))


@st.composite
def eng_files(draw: st.DrawFn) -> bytes:
    """A built-in RASP file mutated: numbers scaled, tokens replaced, lines dropped, swapped or doubled,
    random bytes inserted."""
    lines = ENG_TEXTS[draw(st.sampled_from(sorted(ENG_TEXTS)))].splitlines()
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1)) if lines else 0
        op = draw(st.sampled_from(("scale", "scale", "token", "drop", "swap", "double", "blank")))
        if not lines:
            break
        tokens = lines[i].split()
        if op == "scale" and tokens:
            j = draw(st.integers(0, len(tokens) - 1))
            try:
                tokens[j] = repr(float(tokens[j]) * draw(st.sampled_from(FACTORS)))
            except ValueError:
                tokens[j] = draw(_NUMBER_TOKEN)
            lines[i] = " ".join(tokens)
        elif op == "token" and tokens:
            tokens[draw(st.integers(0, len(tokens) - 1))] = draw(_NUMBER_TOKEN)
            lines[i] = " ".join(tokens)
        elif op == "drop":
            del lines[i]
        elif op == "swap" and len(lines) > 1:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "double":
            lines.insert(i, lines[i])
        else:
            lines[i] = ""
    data = ("\n".join(lines) + "\n").encode("utf-8")
    if draw(st.integers(0, 4)) == 0:
        at = draw(st.integers(0, len(data)))
        data = data[:at] + draw(st.binary(min_size=1, max_size=8)) + data[at:]
    return data


def fly_is_finite(rocket: Any) -> bool:
    """Fly the rocket (zero command, gusts from a fixed seed) and say whether every logged value is finite."""
    sim = rocket.simulation
    duration = min(sim.duration_s, 3.0, MAX_PHYSICS_STEPS * sim.physics_dt_s)  # through the burn of most motors
    duration = max(duration, sim.controller_dt_s)
    flight = simulate(rocket, None, rng=np.random.default_rng(0), duration_s=duration)
    return bool(np.all(np.isfinite(flight.log)) and np.all(np.isfinite(flight.final_state)))


def check_outcome(paths: tuple[Path, ...], load: Any, counts: Counter) -> None:
    """The property: a one-line ValueError naming one of ``paths`` (the fuzzed file, or the rocket file
    that reads it), or a rocket whose flight is finite."""
    counts["cases"] += 1
    try:
        rocket = load()
    except ValueError as exc:
        msg = str(exc)
        assert "\n" not in msg, msg
        assert any(str(p) in msg for p in paths), msg
        counts["documented errors"] += 1
        return
    assert fly_is_finite(rocket), f"non-finite flight from {paths[0].read_bytes()!r}"
    counts["finite flights"] += 1


def _settings(n: int) -> settings:
    return settings(max_examples=n, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.function_scoped_fixture])


def _rocket_property(tmp_path: Path, counts: Counter, data: bytes) -> None:
    path = tmp_path / "fuzzed.toml"
    path.write_bytes(data)
    check_outcome((path,), lambda: load_rocket(path), counts)


def _eng_property(tmp_path: Path, counts: Counter, data: bytes) -> None:
    path = tmp_path / "fuzzed.eng"
    path.write_bytes(data)
    rocket_path = tmp_path / "with_fuzzed_motor.toml"
    rocket_path.write_text(ROCKET_TEXTS["tvc"].replace('file = "Estes_F15"', f'file = "{path}"'), encoding="utf-8")

    def load() -> Any:
        read_eng(path)  # the reader itself, then the rocket flying it
        return load_rocket(rocket_path)

    check_outcome((path, rocket_path), load, counts)


def _report(name: str, counts: Counter) -> None:
    print(f"\n{name}: {counts['cases']} cases, {counts['documented errors']} documented errors, "
          f"{counts['finite flights']} finite flights, 0 crashes")
    assert counts["cases"] == counts["documented errors"] + counts["finite flights"]


def _run(strategy: st.SearchStrategy[bytes], prop: Any, n: int, tmp_path: Path, name: str) -> None:
    counts: Counter = Counter()

    @_settings(n)
    @given(strategy)
    def run(data: bytes) -> None:
        prop(tmp_path, counts, data)

    run()
    _report(name, counts)
    assert counts["documented errors"] > 0 and counts["finite flights"] > 0  # both outcomes are reached


def test_fuzz_rocket_reader(tmp_path: Path) -> None:
    _run(rocket_files(), _rocket_property, DEFAULT_CASES, tmp_path, "rocket TOML fuzz")


def test_fuzz_eng_reader(tmp_path: Path) -> None:
    _run(eng_files(), _eng_property, DEFAULT_CASES, tmp_path, "RASP .eng fuzz")


@pytest.mark.slow
def test_fuzz_rocket_reader_10k(tmp_path: Path) -> None:
    _run(rocket_files(), _rocket_property, SLOW_CASES, tmp_path, "rocket TOML fuzz")


@pytest.mark.slow
def test_fuzz_eng_reader_10k(tmp_path: Path) -> None:
    _run(eng_files(), _eng_property, SLOW_CASES, tmp_path, "RASP .eng fuzz")
