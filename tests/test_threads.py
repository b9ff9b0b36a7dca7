"""rocket_env.threads: rows shared over worker threads running nogil kernels."""

from __future__ import annotations

import multiprocessing
import threading

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rocket_env.config import load_rocket
from rocket_env.flight_computer.controllers import SeedPID
from rocket_env.sim import simulate
from rocket_env.threads import row_chunks, rows_of, run_rows


@given(n=st.integers(0, 5000), chunks=st.integers(1, 64))
def test_row_chunks_cover_the_rows_once_in_even_pieces(n, chunks):
    ranges = row_chunks(n, chunks)
    covered = [i for a, b in ranges for i in range(a, b)]
    assert covered == list(range(n))
    sizes = [b - a for a, b in ranges]
    if n:
        assert len(ranges) == min(chunks, n) and max(sizes) - min(sizes) <= 1


def test_run_rows_runs_every_chunk_and_reraises_a_chunk_error():
    seen = np.zeros(1000, dtype=int)
    names = set()

    def mark(a, b):
        seen[a:b] += 1
        names.add(threading.current_thread().name)

    run_rows(mark, 1000, chunks_per_thread=8)
    assert np.all(seen == 1)

    def fail(a, b):
        if a == 0:
            raise ValueError("chunk 0 failed")

    with pytest.raises(ValueError, match="chunk 0 failed"):
        run_rows(fail, 100, chunks_per_thread=4)


def test_rows_of_cuts_per_row_fields_only():
    a, shared = np.arange(10.0), np.arange(3.0)
    cut = rows_of((a, shared, a.reshape(5, 2)[:, 0]), 1, 3, (True, False, True))
    np.testing.assert_array_equal(cut[0], [1.0, 2.0])
    assert cut[1] is shared


def _fly_in_child(queue):
    r = load_rocket("tvc", ["environment.gust_sd=0"])
    f = simulate(r, SeedPID.for_rocket(r), n=16, duration_s=0.5)
    queue.put(float(f.channel("theta_rad")[:, -1].sum()))


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="needs fork")
def test_a_forked_process_gets_its_own_worker_threads():
    r = load_rocket("tvc", ["environment.gust_sd=0"])
    here = simulate(r, SeedPID.for_rocket(r), n=16, duration_s=0.5)  # the parent's pool now exists
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_fly_in_child, args=(queue,))
    child.start()
    child.join(timeout=120)
    assert child.exitcode == 0
    assert queue.get(timeout=5) == pytest.approx(float(here.channel("theta_rad")[:, -1].sum()), abs=0.0)


def test_parallel_and_serial_flights_are_identical(tvc_rocket):
    kw = dict(n=24, params={"theta0_rad": np.linspace(-0.05, 0.05, 24)})
    for fused in (True, False):
        a = simulate(tvc_rocket, SeedPID.for_rocket(tvc_rocket), rng=np.random.default_rng(3), parallel=True,
                     fused=fused, **kw)
        b = simulate(tvc_rocket, SeedPID.for_rocket(tvc_rocket), rng=np.random.default_rng(3), parallel=False,
                     fused=fused, **kw)
        np.testing.assert_array_equal(a.log, b.log)
        np.testing.assert_array_equal(a.events, b.events)
