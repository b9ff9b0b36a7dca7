"""Backends: local and Ray give the same numbers (rollout, a small tune, a sweep resumed on Ray).

The Ray tests share one local Ray (2 CPUs) started by a module fixture and shut down after; they
are skipped when Ray is not installed."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from experiments.backend_args import add_backend_args, backend_from_args
from rocket_env.backends import LocalBackend, make_backend
from rocket_env.config import load_rocket


def test_local_backend_keeps_order():
    assert list(LocalBackend().map(lambda x: x * x, range(5))) == [0, 1, 4, 9, 16]


def test_backend_errors_are_one_line():
    with pytest.raises(ValueError, match="backend = 'spark'; allowed: local, ray"):
        make_backend("spark")
    with pytest.raises(ValueError, match="--ray-address = 'auto' with --backend local; allowed: --backend ray"):
        make_backend("local", address="auto")
    p = argparse.ArgumentParser()
    add_backend_args(p)
    assert backend_from_args(p.parse_args([])).name == "local"
    with pytest.raises(ValueError, match="--ray-cpus = 2 with --backend local"):
        backend_from_args(p.parse_args(["--ray-cpus", "2"]))


def test_ray_settings_are_checked_before_ray_is_asked(monkeypatch):
    """A bad address, a bad CPU count or an address nobody answers at: a one-line error at once
    (Ray itself would wait minutes on a dead address, and hang on 0 CPUs)."""
    import time

    pytest.importorskip("ray", reason="Ray is not installed (pip install 'rocket-env[ray]')")
    from rocket_env.backends import RayBackend, check_ray_address

    for bad in ("nonsense", "", "http://x", "host:0", "host:99999"):
        with pytest.raises(ValueError, match="--ray-address = .*; allowed: auto"):
            check_ray_address(bad)
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match=r"--ray-address = '127.0.0.1:1': nothing answers there"):
        RayBackend(address="127.0.0.1:1")
    assert time.monotonic() - t0 < 10.0
    for cpus in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="--ray-cpus = .*; allowed: an integer from 1 to 4096"):
            RayBackend(num_cpus=cpus)
    with pytest.raises(ValueError, match="--ray-cpus = 2 with --ray-address 'auto'"):
        RayBackend(address="auto", num_cpus=2)


@pytest.fixture(scope="module")
def ray_backend():
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'rocket-env[ray]')")
    from rocket_env.backends import RayBackend

    b = RayBackend(num_cpus=2)
    yield b
    b.close()


@pytest.mark.slow
def test_an_error_in_a_ray_task_is_the_task_s_own(ray_backend):
    """A task's exception reaches the caller as itself (one line), not as Ray's wrapper with the
    remote traceback."""
    with pytest.raises(ValueError) as e:  # a builtin: the workers unpickle it without this test module
        list(ray_backend.map(int, ["1", "2", "x", "4"]))
    assert str(e.value) == "invalid literal for int() with base 10: 'x'"


@pytest.fixture(scope="module")
def scenarios():
    from rocket_env.envs.scenarios import load_scenarios

    return load_scenarios("tvc_default")


@pytest.mark.slow
def test_rollout_ray_equals_local(ray_backend, scenarios):
    from rocket_env.envs.rollout import rollout
    from rocket_env.flight_computer.controllers import SeedPID

    tasks, seeds, _ = scenarios.rows("tune")
    pid = SeedPID.for_rocket(tasks[0].rocket)
    a = rollout(tasks[0], pid, seeds, tasks=tasks, chunk_rows=7)
    b = rollout(tasks[0], pid, seeds, tasks=tasks, chunk_rows=7, backend=ray_backend)
    for key in ("episode_cost", "cost_components", "failed", "events", "steps", "theta_rad", "action"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


@pytest.mark.slow
def test_tune_ray_equals_local(ray_backend, scenarios):
    from tuners.tune import tune

    rocket = load_rocket("tvc")
    kw = dict(method="grid", budget=8, seed=0, constraints=None, progress=False, refine=False, validate=False)
    a = tune(rocket, scenarios, **kw)
    b = tune(rocket, scenarios, backend=ray_backend, **kw)
    assert a["gains"] == b["gains"]
    assert a["cost"] == b["cost"]
    np.testing.assert_array_equal(a["_history"].cost, b["_history"].cost)


@pytest.mark.slow
def test_sweep_ray_equals_local_and_resumes_a_local_one(ray_backend, tmp_path):
    from experiments.sweep import chunk_path, run_sweep
    from rocket_env.envs.dispersion import load_dispersion
    from rocket_env.flight_computer.controllers import SeedPID

    rocket = load_rocket("tvc")
    d = load_dispersion("default", rocket)
    pid = SeedPID.for_rocket(rocket)
    kw = dict(seed=11, chunk_flights=6, progress=False, figures=False)
    local = run_sweep(rocket, d, pid, "pid", 30, tmp_path / "local", **kw)
    ray = run_sweep(rocket, d, pid, "pid", 30, tmp_path / "ray", backend=ray_backend, **kw)
    assert ray.table.read_bytes() == local.table.read_bytes()
    # a local sweep stopped part-way (two chunks missing, a temp file left behind) finished on Ray
    part = tmp_path / "part"
    run_sweep(rocket, d, pid, "pid", 30, part, **kw)
    for k in (1, 3):
        chunk_path(part, k).unlink()
    (part / "chunks" / ".chunk_000001.npz.123.tmp").write_bytes(b"cut short")
    (part / "flights.csv").unlink()
    resumed = run_sweep(rocket, d, pid, "pid", 30, part, backend=ray_backend, **kw)
    assert resumed.flown_chunks == 2
    assert resumed.table.read_bytes() == local.table.read_bytes()
