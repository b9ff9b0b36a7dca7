"""numba's caches follow the compiled sources (rocket_env.jit_cache)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rocket_env.jit_cache import STAMP_NAME, cache_dirs, refresh_stale_caches, sources_digest, sources_of


def _tree(root: Path) -> list[Path]:
    """A package with compiled-looking subpackage ``sub`` (and ``other``), each with cache files."""
    for rel, text in (("sub/__init__.py", ""), ("sub/a.py", "A = 1\n"), ("sub/deep/b.py", "B = 2\n"),
                      ("other/c.py", "C = 3\n")):
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    _caches(root)
    return sources_of(root, ("sub",))


def _caches(root: Path) -> None:
    for d in ("sub", "sub/deep", "other"):
        (root / d / "__pycache__").mkdir(exist_ok=True)
        for name in ("m.f-6.py311.nbi", "m.f-6.py311.1.nbc", "m.cpython-311.pyc"):
            (root / d / "__pycache__" / name).write_bytes(b"x")


def _left(root: Path, d: str) -> list[str]:
    return sorted(p.name for p in (root / d / "__pycache__").iterdir())


def test_caches_are_deleted_once_per_change_of_the_sources(tmp_path):
    files = _tree(tmp_path)
    assert [p.relative_to(tmp_path).as_posix() for p in files] == ["sub/__init__.py", "sub/a.py", "sub/deep/b.py"]
    assert refresh_stale_caches(tmp_path, ("sub",))  # no digest recorded yet: deleted
    assert (tmp_path / "__pycache__" / STAMP_NAME).read_text().strip() == sources_digest(files, tmp_path)
    assert _left(tmp_path, "sub") == _left(tmp_path, "sub/deep") == ["m.cpython-311.pyc"]  # numba's only
    assert len(_left(tmp_path, "other")) == 3  # not a compiled package
    _caches(tmp_path)
    assert not refresh_stale_caches(tmp_path, ("sub",))  # nothing changed: nothing deleted
    assert len(_left(tmp_path, "sub")) == 3 and len(_left(tmp_path, "sub/deep")) == 3
    (tmp_path / "sub/deep/b.py").write_text("B = 3\n")  # one file changes: every compiled folder's caches go
    assert refresh_stale_caches(tmp_path, ("sub",))
    assert _left(tmp_path, "sub") == _left(tmp_path, "sub/deep") == ["m.cpython-311.pyc"]
    (tmp_path / "other/c.py").write_text("C = 4\n")  # outside the compiled packages: no effect
    assert not refresh_stale_caches(tmp_path, ("sub",))


def test_a_folder_that_cannot_be_written_is_left_alone(tmp_path, monkeypatch):
    _tree(tmp_path)
    monkeypatch.setattr("rocket_env.jit_cache.os.access", lambda path, mode: False)
    assert not refresh_stale_caches(tmp_path, ("sub",))
    assert len(_left(tmp_path, "sub")) == 3
    assert not (tmp_path / "__pycache__" / STAMP_NAME).exists()


def test_numba_cache_dir_is_numbas_own_folder(tmp_path, monkeypatch):
    from numba.core.caching import UserProvidedCacheLocator

    files = _tree(tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "nc"))
    monkeypatch.setattr("numba.core.config.CACHE_DIR", str(tmp_path / "nc"))  # numba read the variable at import

    def f():
        pass

    f.__code__ = f.__code__.replace(co_filename=str(files[1]))
    expected = UserProvidedCacheLocator(f, str(files[1])).get_cache_path()  # how numba places a.py's caches
    assert str(tmp_path / "nc") in expected and Path(expected) in cache_dirs(files)


def test_the_package_records_its_digest_on_import():
    import rocket_env

    root = Path(os.path.abspath(os.path.dirname(rocket_env.__file__)))
    if not os.access(root, os.W_OK):
        pytest.skip("a read-only install: nothing is recorded")
    stamp = root / "__pycache__" / STAMP_NAME
    assert stamp.read_text().strip() == sources_digest(sources_of(root), root)


A_PY = """
from numba import njit
from pkg.sub.b import K, g


@njit(cache=True)
def f():
    return g() + K
"""

RUN = """
import sys
sys.path.insert(0, {tmp!r})
from pathlib import Path
from rocket_env.jit_cache import refresh_stale_caches
if {refresh}:
    refresh_stale_caches(Path({tmp!r}) / "pkg", ("sub",))
from pkg.sub.a import f
print(f())
"""


@pytest.mark.slow
@pytest.mark.parametrize("numba_cache_dir", [False, True])
def test_a_kernel_calling_another_files_kernel_follows_its_change(tmp_path, numba_cache_dir):
    """The case numba's own cache misses: a.f inlines b.g and b.K, and only b.py changes."""
    sub = tmp_path / "pkg" / "sub"
    sub.mkdir(parents=True)
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (sub / "__init__.py").write_text("")
    (sub / "a.py").write_text(A_PY)
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    if numba_cache_dir:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "numba_cache")

    def write_b(k: int, g: int) -> None:
        (sub / "b.py").write_text(f"from numba import njit\n\nK = {k}\n\n\n@njit(cache=True)\ndef g():\n"
                                  f"    return {g}\n")

    def run(refresh: bool) -> int:
        code = textwrap.dedent(RUN.format(tmp=str(tmp_path), refresh=refresh))
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                             cwd=tmp_path, env=env)
        assert out.returncode == 0, out.stderr[-2000:]
        return int(out.stdout.strip().splitlines()[-1])

    write_b(10, 1)
    assert run(refresh=False) == 11  # compiled and cached
    write_b(20, 2)  # a.py stays as it was
    assert run(refresh=False) == 11, "numba's cache now follows other files: rocket_env.jit_cache may go"
    assert run(refresh=True) == 22  # the digest changed: the caches were deleted and rebuilt
    assert run(refresh=True) == 22  # and are current now
    if numba_cache_dir:
        assert list((tmp_path / "numba_cache").rglob("a.f-*.nbi"))  # numba cached there, not in the tree
        assert not list(sub.glob("__pycache__/*.nbi"))
