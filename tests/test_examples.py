"""The scripts in ``examples/`` run, each as a user runs it (a fresh ``python examples/X.py``
process), on small budgets; and the README's "Use it from Python" snippet runs as printed."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def run_script(script: Path, *args: str, cwd: Path, timeout_s: float = 600.0) -> str:
    """Run ``script`` in a fresh interpreter (this checkout's packages first on the path); return
    its stdout; fail with its stderr if it exits non-zero."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    proc = subprocess.run([sys.executable, str(script), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout_s)
    assert proc.returncode == 0, f"{script.name} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def run_example(name: str, *args: str, cwd: Path, timeout_s: float = 600.0) -> str:
    """:func:`run_script` on ``examples/NAME``."""
    return run_script(EXAMPLES / name, *args, cwd=cwd, timeout_s=timeout_s)


def test_examples_folder_is_not_an_installed_package():
    import tomllib

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    include = pyproject["tool"]["setuptools"]["packages"]["find"]["include"]
    assert not any(pattern.startswith("examples") for pattern in include)
    assert not (EXAMPLES / "__init__.py").exists()
    assert "examples" in pyproject["tool"]["mypy"]["files"]  # CI type-checks them


def test_plot_flight(tmp_path):
    out = run_example("plot_flight.py", "--duration", "2", "--out", "figs/flight.png", cwd=tmp_path)
    png = tmp_path / "figs" / "flight.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    m = re.search(r"max \|theta\| in the burn ([0-9.]+) deg", out)
    assert m and 0.0 < float(m.group(1)) < 10.0, out  # the default PID holds it through wind and misalignment
    code = (EXAMPLES / "plot_flight.py").read_text(encoding="utf-8")
    # the object API only: no backend switch, no pyplot state machine
    assert not re.search(r"^\s*(matplotlib\.use\(|import matplotlib\.pyplot|from matplotlib import pyplot)", code, re.M)


@pytest.mark.slow
def test_tune_pid(tmp_path):
    out = run_example("tune_pid.py", "--scenarios", "tiny", "--method", "grid", "--budget", "8", cwd=tmp_path)
    assert "grid search, 8 evaluations" in out and "on tiny" in out, out
    gains = dict(re.findall(r"\b(kp|ki|kd) ([-0-9.e+]+)", out))
    assert set(gains) == {"kp", "ki", "kd"} and all(math.isfinite(float(v)) for v in gains.values()), out
    assert re.search(r"validation cost [0-9.]+", out), out


@pytest.mark.slow
def test_sb3_ppo(tmp_path):
    out = run_example("sb3_ppo.py", "--total-timesteps", "256", "--num-envs", "4", "--n-steps", "64",
                      "--eval-episodes", "3", cwd=tmp_path)
    m = re.search(r"PPO, (\d+) steps on 4 envs: mean episode cost ([0-9.]+) over 3 held-out episodes", out)
    assert m and int(m.group(1)) == 256 and float(m.group(2)) > 0.0, out


@pytest.mark.slow
def test_ppo_cleanrl(tmp_path):
    out = run_example("ppo_cleanrl.py", "--total-timesteps", "1024", "--num-envs", "4", "--num-steps", "256",
                      "--update-epochs", "2", cwd=tmp_path)
    m = re.search(r"iteration 1/1: 1024 steps, (\d+) episodes, mean return \(last 100\) (-?[0-9.]+)", out)
    # 256 steps of an untrained policy: every sub-env tumbles at least once, so episodes end in the rollout
    assert m and int(m.group(1)) >= 4 and float(m.group(2)) < 0.0, out


def readme_python_snippet() -> str:
    """The first python block of the README's "Use it from Python" section."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Use it from Python\n", 1)[1].split("\n## ", 1)[0]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "no python block in the README's 'Use it from Python' section"
    return m.group(1)


@pytest.mark.slow
def test_readme_python_snippet_runs(tmp_path):
    code = readme_python_snippet()
    assert "gym.make(" in code and "gym.make_vec(" in code and "PPO(" in code
    assert len(code.strip().splitlines()) <= 14  # the "ten lines" a newcomer reads
    # the same code on a tiny budget: fewer SB3 envs and steps (each substitution must hit)
    small = code
    for old, new in (("total_timesteps=100_000", "total_timesteps=256"), ("n_envs=32", "n_envs=2"),
                     ("num_envs=64", "num_envs=4")):
        assert old in small, old
        small = small.replace(old, new)
    small += "\nassert model.num_timesteps >= 256 and envs.num_envs == 4 and obs.shape == (4, 10)\n"
    script = tmp_path / "readme_snippet.py"
    script.write_text(small, encoding="utf-8")
    run_script(script, cwd=tmp_path)
