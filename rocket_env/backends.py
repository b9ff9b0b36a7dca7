"""Where batches of flights run: in this process (``local``) or as tasks on a Ray cluster (``ray``).

A backend maps a picklable function over work items (chunks of flights, each one compiled batch)
and yields the results **in the order of the items**, so a caller that reduces them gets the same
numbers whatever ran them and however many machines did: every flight's random draws come from its
own seed, never from a stream shared across a chunk.

- :class:`LocalBackend` calls the function in this process, one item after the other (each batch
  already uses every core through :mod:`rocket_env.threads`). It needs nothing installed.
- :class:`RayBackend` submits one Ray task per item to a running cluster (``address``) or to a
  local Ray it starts (its workers import this copy of the project; a cluster's machines need the
  project installed), keeps at most ``window`` tasks in flight (memory stays bounded however many
  items there are) and yields results as the oldest one finishes. Each task runs its batch on one
  thread: Ray gives every worker process one CPU, and the workers, not the threads, share the cores.

Ray is an optional extra (``pip install "rocket-env[ray]"``); it is imported only when a
:class:`RayBackend` is made.
"""

from __future__ import annotations

import re
import socket
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol, TypeVar

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("local", "ray")


class Backend(Protocol):
    """What runs chunks of work: :class:`LocalBackend` or :class:`RayBackend`."""

    name: str

    @property
    def workers(self) -> int:
        """Items that run at the same time (1 for local: each item uses every core itself)."""
        ...

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """``fn(item)`` for every item, yielded lazily in the order of ``items``."""
        ...

    def close(self) -> None:
        """Release what the backend started (a local Ray it started is shut down)."""
        ...


class LocalBackend:
    """Run every item in this process, in order."""

    name = "local"

    @property
    def workers(self) -> int:
        return 1

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        for item in items:
            yield fn(item)

    def close(self) -> None:
        pass

    def __repr__(self) -> str:
        return "LocalBackend()"


def _project_path() -> str:
    """PYTHONPATH for the workers of a local Ray: the folder holding this project's packages first."""
    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    rest = os.environ.get("PYTHONPATH", "")
    return root + (os.pathsep + rest if rest else "")


def _run_one_thread(fn: Callable[[Any], Any], item: Any) -> Any:
    """A Ray task's body: the batch on one thread (the cores are shared by the workers)."""
    import numba

    numba.set_num_threads(1)
    return fn(item)


class RayBackend:
    """Run every item as one Ray task; results in item order, at most ``window`` tasks in flight.

    Parameters
    ----------
    address : a running cluster's address (``"auto"``: the one this machine belongs to, as
        ``ray start`` left it; ``"ray://host:10001"``: a remote client), or None to start a local
        Ray on this machine (stopped again by :meth:`close`).
    num_cpus : CPUs of the local Ray started when ``address`` is None (default: all of them).
    window : tasks in flight at once (default: four per CPU of the cluster).
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None, window: int | None = None):
        try:
            import ray
        except ImportError:
            raise RuntimeError('backend "ray" needs Ray, which is not installed; allowed: '
                               'pip install "rocket-env[ray]", or --backend local') from None
        if window is not None and (not isinstance(window, int) or window < 1):
            raise ValueError(f"RayBackend: window = {window!r}; allowed: an integer >= 1")
        if num_cpus is not None:
            if address is not None:
                raise ValueError(f"--ray-cpus = {num_cpus!r} with --ray-address {address!r}; allowed: --ray-cpus only "
                                 "for the local Ray started without --ray-address (a cluster has its own CPUs)")
            if isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or not 1 <= num_cpus <= 4096:
                raise ValueError(f"--ray-cpus = {num_cpus!r}; allowed: an integer from 1 to 4096")
        if address is not None:
            check_ray_address(address)
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "configure_logging": False}
            if address is None:
                if num_cpus is not None:
                    kwargs["num_cpus"] = int(num_cpus)
                # the workers import this copy of the project (a checkout run in place, not only an installed one)
                kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": _project_path()}}
                ray.init(**kwargs)
                self._started = True
            else:
                try:
                    ray.init(address=address, **kwargs)
                except ConnectionError as exc:
                    raise RuntimeError(f"--ray-address = {address!r}: no Ray cluster answers there ({exc}); "
                                       "allowed: the address `ray start --head` printed, or auto") from None
        self._cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.window = int(window) if window is not None else 4 * self._cpus
        self._task = ray.remote(num_cpus=1)(_run_one_thread)

    @property
    def workers(self) -> int:
        return self._cpus

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        ray = self._ray
        fn_ref = ray.put(fn)
        pending: deque[Any] = deque()
        try:
            for item in items:
                pending.append(self._task.remote(fn_ref, item))
                if len(pending) >= self.window:
                    yield ray.get(pending.popleft())
            while pending:
                yield ray.get(pending.popleft())
        except ray.exceptions.RayTaskError as exc:  # the task's own error, not Ray's wrapping of it
            cause = getattr(exc, "cause", None)
            if isinstance(cause, BaseException):
                raise cause from None
            raise
        finally:
            for ref in pending:  # the caller stopped early (an error, a break): drop what is left
                ray.cancel(ref)

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
            self._started = False

    def __repr__(self) -> str:
        return f"RayBackend(cpus={self._cpus}, window={self.window})"


RAY_ADDRESS_ALLOWED = ("auto (the cluster `ray start` joined this machine to), HOST:PORT (the address "
                       "`ray start --head` printed) or ray://HOST:PORT (a Ray client server)")
CONNECT_TIMEOUT_S = 5.0  # how long a cluster's address may take to accept a connection


def check_ray_address(address: str) -> None:
    """A one-line error unless ``address`` is ``auto`` or a ``[ray://]HOST:PORT`` that accepts a TCP
    connection within :data:`CONNECT_TIMEOUT_S` (Ray itself would wait for minutes)."""
    if address == "auto":
        return
    m = re.fullmatch(r"(ray://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.\-]*):(\d{1,5})", str(address))
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise ValueError(f"--ray-address = {address!r}; allowed: {RAY_ADDRESS_ALLOWED}")
    host, port = m.group(2).strip("[]"), int(m.group(3))
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise RuntimeError(f"--ray-address = {address!r}: nothing answers there within {CONNECT_TIMEOUT_S:g} s "
                           f"({exc.strerror or type(exc).__name__}); allowed: {RAY_ADDRESS_ALLOWED}, of a running "
                           "cluster") from None


def make_backend(name: str = "local", address: str | None = None, num_cpus: int | None = None) -> Backend:
    """The backend called ``name`` (``local`` or ``ray``); ``address`` and ``num_cpus`` are Ray's.

    A one-line ``ValueError`` for an unknown name or a Ray address given with the local backend.
    """
    if name == "local":
        if address is not None:
            raise ValueError(f"--ray-address = {address!r} with --backend local; allowed: --backend ray")
        if num_cpus is not None:
            raise ValueError(f"--ray-cpus = {num_cpus} with --backend local; allowed: --backend ray")
        return LocalBackend()
    if name == "ray":
        return RayBackend(address=address, num_cpus=num_cpus)
    raise ValueError(f"backend = {name!r}; allowed: {', '.join(BACKENDS)}")
