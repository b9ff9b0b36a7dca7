"""Rows of a batch shared over the cores by Python threads running compiled ``nogil`` kernels.

The batch kernels are written once, serially over their rows, and compiled with ``nogil=True``;
:func:`run_rows` splits the rows into contiguous chunks and runs the kernel on each chunk's row
views from a small pool of worker threads, which run truly in parallel because the compiled code
releases the GIL. One compiled kernel serves both the one-thread and the all-core case (numba's
``parallel=True`` would compile a second, slow-to-compile variant of every kernel), and chunks are
handed out as threads become free, so rows of uneven length (episodes that end early) balance.

The pool has ``numba.get_num_threads()`` workers (``NUMBA_NUM_THREADS`` or
``numba.set_num_threads`` choose it), is made on first use, and is made again in a process
forked after it (threads do not survive a fork).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_pid = -1
_pool_size = 0


def num_threads() -> int:
    """Worker threads the batch kernels use (numba's thread count: all cores by default)."""
    import numba

    return int(numba.get_num_threads())


def _get_pool(size: int) -> ThreadPoolExecutor:
    global _pool, _pool_pid, _pool_size
    with _lock:
        if _pool is None or _pool_pid != os.getpid() or _pool_size != size:
            _pool = ThreadPoolExecutor(max_workers=size, thread_name_prefix="rocket-env-rows")
            _pool_pid, _pool_size = os.getpid(), size
        return _pool


def row_chunks(n: int, chunks: int) -> list[tuple[int, int]]:
    """``chunks`` contiguous (start, stop) ranges covering [0, n), sizes differing by at most one."""
    chunks = max(1, min(int(chunks), n))
    base, extra = divmod(n, chunks)
    out, start = [], 0
    for k in range(chunks):
        stop = start + base + (1 if k < extra else 0)
        out.append((start, stop))
        start = stop
    return out


def run_rows(run: Callable[[int, int], None], n: int, chunks_per_thread: int = 1) -> None:
    """Call ``run(start, stop)`` over [0, n) in ``chunks_per_thread`` x threads contiguous chunks,
    on the worker threads (in the calling thread when there is one thread or one chunk).

    ``run`` must only touch its own rows (a compiled ``nogil`` kernel on the rows' views). Use more
    than one chunk per thread when rows differ in cost (whole flights of different lengths).
    Exceptions raised by any chunk are raised here after every chunk has finished.
    """
    threads = num_threads()
    ranges = row_chunks(n, threads * max(1, int(chunks_per_thread))) if n > 0 else []
    if threads <= 1 or len(ranges) <= 1:
        for start, stop in ranges:
            run(start, stop)
        return
    pool = _get_pool(threads)
    futures = [pool.submit(run, start, stop) for start, stop in ranges]
    errors = [f.exception() for f in futures]  # waits for every chunk
    for exc in errors:
        if exc is not None:
            raise exc


def rows_of(bundle: tuple, start: int, stop: int, per_row: tuple[bool, ...] | None = None) -> tuple:
    """The bundle (a tuple of fields) with its per-row arrays cut to rows [start, stop) (views;
    shared fields kept); ``per_row`` marks which fields are per-row (default: all)."""
    if per_row is None:
        return tuple(f[start:stop] for f in bundle)
    return tuple(f[start:stop] if cut else f for f, cut in zip(bundle, per_row, strict=True))


_blas_limiter = None


def single_thread_blas() -> None:
    """Run numpy/scipy's BLAS and LAPACK on one thread from now on, for the whole process.

    The project's linear algebra is on small matrices (linear models of 5-8 states, Riccati
    equations, margin sweeps, QPs of a few dozen variables), where a multi-threaded BLAS only adds
    hand-off cost, and on a busy machine much more: OpenBLAS threads waiting for cores made an 8-point
    LQR design 10x slower (0.48 s against 0.05 s, measured with the other core busy). The command
    line calls this first; library users may call it too. Idempotent."""
    global _blas_limiter
    if _blas_limiter is None:
        import numpy  # noqa: F401  (load both BLAS libraries first: threadpoolctl limits those loaded)
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits

        _blas_limiter = threadpool_limits(limits=1, user_api="blas")


__all__ = ["num_threads", "row_chunks", "rows_of", "run_rows", "single_thread_blas"]
