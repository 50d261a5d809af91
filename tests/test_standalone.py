"""The repository stands alone: nothing in it refers to a file outside it, and its links resolve.

Scanned: every *.py, *.ipynb (cell sources and text outputs, not images), *.md, *.toml, *.cfg,
*.ini, *.sh, *.js, *.json, *.yml, *.yaml, *.txt, the Makefile and everything in .ci/, outside
.git, .venv, build/, results/, node_modules/ and caches. A file fails on

- a relative path whose ``..`` steps climb above the repository root (read from the file's folder);
- an absolute path into a home or work folder (work, root, home, Users, mnt or srv at the top),
  except in a string literal tested with ``not in`` (a check for such paths, as in test_notebooks.py);
- the names of the notes the project was started from (they are not in the repository; the
  project's own notes are docs/reference.md) or of the folder they lived in.

Markdown (README.md, docs/*.md, notebooks/*.md and the notebooks' markdown cells) fails on a
relative link to a file that does not exist, or to a heading anchor its target does not have.
README.md and docs/*.md also fail on a repository path in backticks (``cbf_lab/...``,
``tests/...``, ...) that does not exist, and on a ``tests/test_x.py::name`` that is not defined.
The tree in the "Layout" section of docs/layout.md (the page the README points to for the layout)
must name every module and folder of the package and every top-level folder of the repository, and
nothing that does not exist.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parent.parent
SKIP_DIRS = {".git", ".venv", "venv", "build", "_build", "dist", "results", "node_modules", "__pycache__",
             ".pytest_cache", ".ipynb_checkpoints", "dask-worker-space"}
SUFFIXES = {".py", ".ipynb", ".md", ".toml", ".cfg", ".ini", ".sh", ".js", ".json", ".yml", ".yaml", ".txt"}
NAMES = {"Makefile"}

# Written so that this file does not match itself.
NOTE_NAMES = re.compile(r"paper[-_ ]facts|tooling[-_ ]notes|design[-_ ]sketch|\.\./shared\b|/shared/(?:paper|reference)\b",
                        re.IGNORECASE)
ABSOLUTE = re.compile(r"(?<![\w.$~-])/(?:work|root|home|Users|mnt|srv)/")
PARENT = re.compile(r"(?<![\w.])\.\.(?:/\.\.)*(?![\w.])")
LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
LINK_DEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.MULTILINE)
SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
CODE_SPAN = re.compile(r"```.*?```|`[^`\n]*`", re.DOTALL)
REPO_PATH = re.compile(r"`((?:cbf_lab|data|tests|notebooks|tools|benchmarks|docs|\.ci)/[^`\s]*)`")
TEST_REF = re.compile(r"\b(tests/test_\w+\.py)::(\w+)")


# ----------------------------------------------------------------------------- reading the repo
def repo_files(root: Path = ROOT) -> list[Path]:
    """Every file the checks read, sorted; symlinked folders (data -> cbf_lab/data) are not followed."""
    found = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d not in SKIP_DIRS and not d.endswith(".egg-info"))
        here = Path(folder)
        in_ci = here.relative_to(root).parts[:1] == (".ci",)
        found += [here / f for f in files if in_ci or f in NAMES or Path(f).suffix in SUFFIXES]
    return sorted(found)


def text_lines(path: Path) -> Iterator[tuple[str, str]]:
    """(where, line) pairs: a notebook's cell sources and text outputs, any other file's lines."""
    if path.suffix != ".ipynb":
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            yield f"line {i}", line
        return
    for c, cell in enumerate(json.loads(path.read_text(encoding="utf-8"))["cells"]):
        chunks = ["".join(cell["source"])]
        for out in cell.get("outputs", []):
            chunks.append("".join(out.get("text", "")))
            for mime, value in out.get("data", {}).items():
                if mime.startswith("text/") or mime.endswith("json"):
                    chunks.append(value if isinstance(value, str) else json.dumps(value))
        for chunk in chunks:
            for line in chunk.splitlines():
                yield f"cell {c}", line


def markdown_texts(path: Path) -> Iterator[tuple[str, str]]:
    """(where, text) of a markdown file, or of each markdown cell of a notebook."""
    if path.suffix == ".ipynb":
        for c, cell in enumerate(json.loads(path.read_text(encoding="utf-8"))["cells"]):
            if cell["cell_type"] == "markdown":
                yield f"cell {c}", "".join(cell["source"])
    else:
        yield "", path.read_text(encoding="utf-8")


# ----------------------------------------------------------------------------- the checks
def outside_references(path: Path, line: str, root: Path = ROOT) -> list[str]:
    """What in one line of ``path`` refers to something outside ``root`` (empty: nothing)."""
    found = [m.group(0) for m in NOTE_NAMES.finditer(line)]
    for m in ABSOLUTE.finditer(line):
        tested = re.search(r"([\"'])[^\"']*" + re.escape(m.group(0)) + r"[^\"']*\1\s+not\s+in\b", line)
        if not tested:
            found.append(m.group(0))
    depth = len(path.parent.resolve().relative_to(root.resolve()).parts)
    found += [m.group(0) for m in PARENT.finditer(line) if m.group(0).count("..") > depth]
    return found


def heading_anchors(markdown: str) -> set[str]:
    """GitHub-style anchors of a markdown text's headings (lower case, punctuation dropped, spaces -> -)."""
    body = re.sub(r"```.*?```", "", markdown, flags=re.DOTALL)
    anchors = set()
    for title in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", body, flags=re.MULTILINE):
        anchors.add(re.sub(r"[^\w\- ]", "", title.strip().lower()).replace(" ", "-"))
    return anchors


def broken_links(path: Path, text: str, root: Path = ROOT) -> list[str]:
    """Relative links in a markdown ``text`` (of file ``path``) whose file or heading does not exist."""
    prose = CODE_SPAN.sub("", text)
    broken = []
    for target in [m.group(1) for m in LINK.finditer(prose)] + LINK_DEF.findall(prose):
        if SCHEME.match(target):
            continue
        file_part, _, anchor = unquote(target).partition("#")
        file_part = file_part.split("?")[0]
        dest = (path.parent / file_part).resolve() if file_part else path.resolve()
        if not dest.is_relative_to(root.resolve()) or not dest.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and dest.suffix == ".md" and anchor not in heading_anchors(dest.read_text(encoding="utf-8")):
            broken.append(f"{target} (no such heading in {dest.name})")
    return broken


def missing_repo_paths(text: str, root: Path = ROOT) -> list[str]:
    """Backticked repository paths and ``tests/...::name`` references in ``text`` that do not exist."""
    missing = []
    for raw in REPO_PATH.findall(text):
        rel = raw.split("::")[0].rstrip(".,;:)")
        if any(ch in rel for ch in "*?["):
            if not list(root.glob(rel)):
                missing.append(raw)
        elif not (root / rel).exists():
            missing.append(raw)
    for rel, name in TEST_REF.findall(text):
        file = root / rel
        if not file.exists() or not re.search(rf"^(?:async )?(?:def|class) {name}\b", file.read_text(), re.MULTILINE):
            missing.append(f"{rel}::{name}")
    return missing


def layout_entries(page: str) -> list[str]:
    """Paths named by the tree in a page's "Layout" section (its first fenced block; docs/layout.md).

    Two spaces of indent per level; an entry is the text before the first run of two spaces, a
    folder ends in ``/``, ``a.py, b.py`` names two files.
    """
    section = page.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]
    block = section.split("```", 2)[1].split("\n", 1)[1]
    entries: list[str] = []
    stack: list[str] = []
    for line in block.splitlines():
        if not line.strip():
            continue
        level = (len(line) - len(line.lstrip(" "))) // 2
        head = re.split(r"\s{2,}", line.strip())[0]
        stack = stack[:level]
        for name in (n.strip() for n in head.split(",")):
            entries.append("/".join([*stack, name.rstrip("/")]))
        if head.endswith("/"):
            stack.append(head.rstrip("/"))
    return entries


def package_entries(root: Path = ROOT) -> set[str]:
    """Every module (but ``__init__.py``) and folder of the package, as paths from the root."""
    pkg = root / "cbf_lab"
    found = {"cbf_lab"}
    for path in pkg.rglob("*"):
        rel = path.relative_to(root)
        if any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts):
            continue
        if path.is_dir() or (path.suffix == ".py" and path.name != "__init__.py" and "data" not in rel.parts):
            found.add(rel.as_posix())
    return {e for e in found if not e.startswith("cbf_lab/data/") or e.count("/") == 2}


# ----------------------------------------------------------------------------- the repository
FILES = repo_files()
MARKDOWN = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LAYOUT = ROOT / "docs" / "layout.md"
LINKED = [*MARKDOWN, *sorted((ROOT / "notebooks").glob("*.md")), *sorted((ROOT / "notebooks").glob("*.ipynb"))]


def test_the_scan_sees_the_repository() -> None:
    rel = {p.relative_to(ROOT).as_posix() for p in FILES}
    for expected in ("README.md", "Makefile", "pyproject.toml", ".ci/run", "docs/reference.md",
                     "cbf_lab/controller.py", "cbf_lab/data/params/paper.toml", "notebooks/00_start_here.ipynb",
                     "tests/test_standalone.py"):
        assert expected in rel, expected
    assert not any(part in SKIP_DIRS for p in FILES for part in p.relative_to(ROOT).parts)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_reference_outside_the_repository(path: Path) -> None:
    bad = [f"{where}: {hit!r} in {line.strip()[:120]!r}"
           for where, line in text_lines(path) for hit in outside_references(path, line)]
    assert not bad, f"{path.relative_to(ROOT)} refers outside the repository:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", LINKED, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(path: Path) -> None:
    bad = [f"{where}: {link}" for where, text in markdown_texts(path) for link in broken_links(path, text)]
    assert not bad, f"{path.relative_to(ROOT)}: broken links:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", MARKDOWN, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_named_repository_paths_exist(path: Path) -> None:
    missing = missing_repo_paths(path.read_text(encoding="utf-8"))
    assert not missing, f"{path.relative_to(ROOT)} names paths that do not exist: {missing}"


# ----------------------------------------------------------------------------- the checks can fail
def test_outside_references_are_found(tmp_path: Path) -> None:
    # The forbidden strings are built from pieces, so that this file passes its own scan.
    note, other, shared = "paper" + "-facts", "tooling" + "_notes", "../" + "shared"
    work, home = "/" + "work/", "/" + "root/"
    (tmp_path / "notebooks").mkdir()
    nb, top = tmp_path / "notebooks" / "x.md", tmp_path / "README.md"
    assert outside_references(top, f"see `{note}.md`, section 3", tmp_path) == [note]
    assert outside_references(top, f"see {other}", tmp_path) == [other]
    assert outside_references(top, f"cat {shared}/x", tmp_path) == [shared, ".."]
    assert outside_references(top, f"open {work}main/x and {home}y", tmp_path) == [work, home]
    assert outside_references(nb, "[notes](../" + "../other/notes.md)", tmp_path) == ["../" + ".."]
    assert outside_references(top, "[notes](../notes.md)", tmp_path) == [".."]


def test_what_is_not_an_outside_reference(tmp_path: Path) -> None:
    (tmp_path / "notebooks").mkdir()
    (tmp_path / "tools" / "browser").mkdir(parents=True)
    nb = tmp_path / "notebooks" / "x.ipynb"
    assert outside_references(nb, "[the notes](../docs/reference.md)", tmp_path) == []
    assert outside_references(tmp_path / "tools" / "browser" / "c.sh", 'root="$here/../' + '.."', tmp_path) == []
    assert outside_references(nb, "wait... 1..n, from .. import x is not at the top", tmp_path) == []
    assert outside_references(nb, 'assert "/' + 'work/" not in blob, "absolute path"', tmp_path) == []
    assert outside_references(nb, "https://example.org/" + "home/x, a/" + "home/b, /usr/bin/chromium", tmp_path) == []


def test_broken_links_are_found(tmp_path: Path) -> None:
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "reference.md").write_text("# Notes\n\n## 3. Scenario geometry and the authors' setup\n")
    readme = tmp_path / "README.md"
    ok = ("[r](docs/reference.md) [s](docs/reference.md#3-scenario-geometry-and-the-authors-setup) "
          "[web](https://example.org/x.md) [top](#notes) `[code](nowhere.md)`\n\n[def]: docs/reference.md\n")
    readme.write_text("# Notes\n")
    assert broken_links(readme, ok, tmp_path) == []
    bad = "[a](docs/missing.md) [b](docs/reference.md#no-such-heading) [c](../outside.md)\n\n[d]: gone.md\n"
    assert [b.split(" ")[0] for b in broken_links(readme, bad, tmp_path)] == [
        "docs/missing.md", "docs/reference.md#no-such-heading", "../outside.md", "gone.md"]


def test_missing_repo_paths_are_found(tmp_path: Path) -> None:
    (tmp_path / "tests").mkdir()
    (tmp_path / "cbf_lab").mkdir()
    (tmp_path / "cbf_lab" / "shapes.py").write_text("")
    (tmp_path / "tests" / "test_a.py").write_text("def test_one():\n    pass\n")
    text = ("`cbf_lab/shapes.py` `cbf_lab/*.py` `tests/test_a.py::test_one` and tests/test_a.py::test_one, "
            "`cbf_lab/gone.py`, `tests/*.txt`, tests/test_a.py::test_two, tests/test_b.py::test_one")
    assert missing_repo_paths(text, tmp_path) == [
        "cbf_lab/gone.py", "tests/*.txt", "tests/test_a.py::test_two", "tests/test_b.py::test_one"]


def test_layout_page_matches_the_tree() -> None:
    entries = layout_entries(LAYOUT.read_text(encoding="utf-8"))
    missing = [e for e in entries if not (ROOT / e).exists()]
    assert not missing, f"docs/layout.md Layout names what does not exist: {missing}"
    unlisted = sorted(package_entries() - set(entries))
    assert not unlisted, f"docs/layout.md Layout leaves out: {unlisted}"


def test_layout_page_names_every_top_level_folder() -> None:
    proc = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"not a git checkout: {proc.stderr.strip()}")
    tracked = {line.split("/")[0] for line in proc.stdout.splitlines() if "/" in line}
    tracked |= {line for line in proc.stdout.splitlines() if (ROOT / line).is_symlink() and (ROOT / line).is_dir()}
    entries = {e.split("/")[0] for e in layout_entries(LAYOUT.read_text(encoding="utf-8"))}
    assert tracked <= entries, f"docs/layout.md Layout leaves out top-level folders: {sorted(tracked - entries)}"


def test_layout_parser(tmp_path: Path) -> None:
    readme = ("# x\n\n## Layout\n\ntext\n\n```\npkg/        the package\n  sub/       a folder\n"
              "    a.py     one\n  b.py, c.py  two\nd           a link\n```\n\n## Next\n")
    assert layout_entries(readme) == ["pkg", "pkg/sub", "pkg/sub/a.py", "pkg/b.py", "pkg/c.py", "d"]
    (tmp_path / "cbf_lab" / "geometry").mkdir(parents=True)
    (tmp_path / "cbf_lab" / "data" / "params" / "deep").mkdir(parents=True)
    for f in ("cbf_lab/__init__.py", "cbf_lab/geometry/__init__.py", "cbf_lab/geometry/shapes.py", "cbf_lab/cli.py",
              "cbf_lab/data/params/paper.toml"):
        (tmp_path / f).write_text("")
    assert package_entries(tmp_path) == {"cbf_lab", "cbf_lab/geometry", "cbf_lab/geometry/shapes.py", "cbf_lab/cli.py",
                                         "cbf_lab/data", "cbf_lab/data/params"}
