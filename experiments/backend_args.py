"""``--backend local|ray`` and ``--ray-address ADDR``: the one place the commands that fly many
batches (``sweep``, ``tune``, ``bench``) read where their batches fly (:mod:`rocket_env.backends`)."""

from __future__ import annotations

import argparse

from rocket_env.backends import BACKENDS, Backend, make_backend


def add_backend_args(p: argparse.ArgumentParser) -> None:
    """Add ``--backend`` and ``--ray-address`` (and ``--ray-cpus``) to a sub-command's parser."""
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="where the compiled batches fly: this process on every core (local, default) or one Ray "
                        "task per batch (ray; pip install 'rocket-env[ray]')")
    p.add_argument("--ray-address", dest="ray_address", metavar="ADDR", default=None,
                   help="the Ray cluster to use (auto: the one `ray start` joined this machine to; "
                        "default: start a local Ray on this machine)")
    p.add_argument("--ray-cpus", dest="ray_cpus", type=int, metavar="N", default=None,
                   help="CPUs of the local Ray started without --ray-address (default: all)")


def backend_from_args(args: argparse.Namespace) -> Backend:
    """The backend the flags name (a one-line ValueError for a Ray address with the local backend,
    or Ray not installed); close it when done."""
    name = getattr(args, "backend", "local")
    address = getattr(args, "ray_address", None)
    cpus = getattr(args, "ray_cpus", None)
    try:
        return make_backend(name, address=address, num_cpus=cpus)
    except RuntimeError as exc:
        raise ValueError(str(exc)) from None


__all__ = ["add_backend_args", "backend_from_args"]
