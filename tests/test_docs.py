"""The user documentation ships with the package and says what the code does: every requirement
id the code cites is explained in docs/physics.md, and the README points only at files of the
project, with no machine-specific paths."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHYSICS = ROOT / "docs" / "physics.md"
README = ROOT / "README.md"
ID = re.compile(r"\bS\d-[A-Z]+-\d+\b")
CODE_DIRS = ("rocket_env", "tuners", "agents", "experiments", "examples", "tests")


def cited_ids() -> dict[str, str]:
    """id -> one file that cites it, over the code, its data files and the README."""
    found: dict[str, str] = {}
    files = [p for d in CODE_DIRS for p in (ROOT / d).rglob("*") if p.suffix in (".py", ".toml", ".in", ".eng")]
    for path in [*files, README]:
        for m in ID.finditer(path.read_text(encoding="utf-8", errors="replace")):
            found.setdefault(m.group(0), str(path.relative_to(ROOT)))
    return found


def explained_ids() -> set[str]:
    """The ids in the first column of docs/physics.md's id table."""
    return set(re.findall(r"^\| (S\d-[A-Z]+-\d+) \| \S", PHYSICS.read_text(encoding="utf-8"), re.M))


def test_every_cited_requirement_id_is_explained():
    cited = cited_ids()
    assert len(cited) > 50  # the scan finds the code's citations
    missing = {i: where for i, where in cited.items() if i not in explained_ids()}
    assert not missing, f"ids cited but not in docs/physics.md: {missing}"


def test_physics_doc_explains_only_ids_in_use():
    unused = explained_ids() - set(cited_ids())
    assert not unused, f"docs/physics.md explains ids nothing cites: {sorted(unused)}"


def test_readme_has_no_machine_paths_and_no_outside_files():
    text = README.read_text(encoding="utf-8")
    for pattern in (r"/work\b", r"/tmp/", r"/root\b", r"/home/", r"/Users/", r"\.\./shared", r"reference notes"):
        assert not re.search(pattern, text), f"README mentions {pattern}"


def test_readme_links_point_at_files_of_the_project():
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)#\s]+)\)", text)
    local = [link for link in links if not re.match(r"[a-z]+://", link)]
    assert "docs/physics.md" in local and "LICENSE" in local and any(link.endswith(".png") for link in local)
    for link in local:
        assert (ROOT / link).exists(), f"README links {link}, which is not in the project"


def test_readme_starts_with_a_picture_then_install_then_the_main_job_then_python():
    headings = re.findall(r"^## (.+)$", README.read_text(encoding="utf-8"), re.M)
    first = README.read_text(encoding="utf-8").split("\n## ", 1)[0]
    assert re.search(r"!\[[^\]]*\]\(docs/[^)]+\.png\)", first)  # one picture before the first section
    order = [next(i for i, h in enumerate(headings) if h.startswith(prefix))
             for prefix in ("Install", "The main job", "Use it from Python", "The command line")]
    assert order == sorted(order), headings
