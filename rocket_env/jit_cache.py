"""Keep numba's on-disk caches of the compiled kernels in step with the sources.

numba (``cache=True``) keys a function's cached machine code on its own source file only (its
content, or its modification time and size in older numba). A kernel that calls a compiled
function of another file, or reads a module constant of another file (the state and parameter
indices, the fin-table columns), keeps its cached code when only that other file changes: after
a ``git pull``, a checkout or an upgrade it would fly the old physics, silently.

:func:`refresh_stale_caches` closes that gap. It hashes the sources of the packages that hold
compiled code (:data:`COMPILED_PACKAGES`) and compares the digest with the one recorded beside
the caches; when they differ it deletes those packages' cache files (numba's ``*.nbi`` index and
``*.nbc`` code files in each folder's ``__pycache__``, and under ``NUMBA_CACHE_DIR`` when that is
set), so numba compiles once and caches afresh. ``import rocket_env`` calls it before any kernel
runs. A package folder that cannot be written (a read-only install, whose caches numba keeps in
the user's cache folder) is left alone: there, clear numba's cache by hand after an upgrade.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from rocket_env.jsonio import write_atomic

COMPILED_PACKAGES = ("physics", "sim", "envs", "flight_computer")
"""Subpackages of ``rocket_env`` whose modules hold compiled (numba) code or the constants it reads."""

STAMP_NAME = "compiled_sources.sha256"
"""The file (in ``rocket_env/__pycache__``) that records the digest the caches were built from."""


def sources_of(root: Path, packages: tuple[str, ...] = COMPILED_PACKAGES) -> list[Path]:
    """The ``.py`` files of ``packages`` under ``root``, sorted (the set that is hashed)."""
    return sorted(p for pkg in packages for p in (root / pkg).rglob("*.py"))


def sources_digest(files: list[Path], root: Path) -> str:
    """SHA-256 over each file's path relative to ``root`` and its bytes."""
    h = hashlib.sha256()
    for p in files:
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def cache_dirs(files: list[Path]) -> list[Path]:
    """The folders numba caches the compiled functions of ``files`` in: each source folder's
    ``__pycache__`` and, with ``NUMBA_CACHE_DIR`` set, numba's folder for it there (named by
    numba's own ``get_suitable_cache_subpath``)."""
    folders = sorted({p.parent for p in files})
    dirs = [d / "__pycache__" for d in folders]
    if os.environ.get("NUMBA_CACHE_DIR"):
        from numba.core.caching import UserProvidedCacheLocator

        base = Path(os.environ["NUMBA_CACHE_DIR"])
        dirs += [base / UserProvidedCacheLocator.get_suitable_cache_subpath(str(d / "x.py")) for d in folders]
    return dirs


def refresh_stale_caches(root: Path | None = None, packages: tuple[str, ...] = COMPILED_PACKAGES) -> bool:
    """Delete numba's caches of ``packages`` when their sources changed since the caches were
    built (see the module docstring).

    Parameters
    ----------
    root
        The package folder (default: this ``rocket_env``).
    packages
        Its subpackages whose sources are hashed and whose caches are deleted on a change.

    Returns
    -------
    bool
        True when the sources had changed (or no digest was recorded yet) and the caches were
        deleted; False when they are current or the folder cannot be written.
    """
    # absolute, not resolved: numba names its folders by the path the modules were imported from
    root = Path(os.path.abspath(os.path.dirname(__file__))) if root is None else Path(root)
    stamp_dir = root / "__pycache__"
    stamp = stamp_dir / STAMP_NAME
    try:
        files = sources_of(root, packages)
        digest = sources_digest(files, root)
        if stamp.is_file() and stamp.read_text(encoding="ascii").strip() == digest:
            return False
        if not os.access(root, os.W_OK):
            return False
        for d in cache_dirs(files):
            for cached in (*d.glob("*.nbi"), *d.glob("*.nbc")):
                cached.unlink(missing_ok=True)  # another process may be deleting it too
        stamp_dir.mkdir(exist_ok=True)
        write_atomic(stamp, lambda fh: fh.write(digest.encode("ascii") + b"\n"))
    except OSError:  # a folder that cannot be read or written: numba's own rule stands
        return False
    return True


__all__ = ["COMPILED_PACKAGES", "STAMP_NAME", "cache_dirs", "refresh_stale_caches", "sources_digest", "sources_of"]
