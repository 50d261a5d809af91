"""Build the course site: ``make book`` runs ``python book/build.py``.

    .venv/bin/python book/build.py                # the student edition -> book/_build/html/index.html
    .venv/bin/python book/build.py --instructor   # the instructor edition -> book/_build/instructor/html/
    .venv/bin/python book/build.py -E             # extra arguments go to sphinx-build (-E: from scratch)

The **student** edition (``make book``, the default) shows each notebook as the student edition
has it (:func:`cbf_lab.course.edition.student_notebook`: no solution, the read-only cells' stored
outputs kept so the figures are there, the solution and check cells without output) and leaves the
instructor guide out. The **instructor** edition (``make book-instructor``) shows the notebooks as
committed, solutions and all, and the guide.

Step 1 lays out the book's sources in ``book/_build/src/``, mirroring the repository so that the
pages' relative links resolve as they do in the repository:

    book/*.md                       -> src/*.md        (landing page, results, speed, errata, ...)
    README.md                       -> src/README.md   (a page)
    notebooks/[0-9][0-9]_*.ipynb    -> src/notebooks/  (every numbered notebook, as committed)
    notebooks/INSTRUCTOR.md         -> src/notebooks/  (if it exists)
    docs/*.md                       -> src/docs/       (pages; results, speed, errata and the landing
                                                        page include their <!-- book:NAME --> sections)
    any other repository file these link to (e.g. ../cbf_lab/data/params/paper.toml), at the
    same path: Sphinx serves it as a download, so the link works on the site too

A page including a section of a docs/ page gives the include ``:relative-docs: ../``, and the
section's relative links start with ``../`` (``../docs/reference.md``, ``../cbf_lab/...``): MyST then
resolves them from the docs page, where they resolve in the repository too.

Only files whose bytes changed are rewritten, and files no longer in the list are removed, so
Sphinx rebuilds only what changed. Step 2 runs Sphinx (configuration ``book/conf.py``) with
warnings as errors: a broken link or include fails the build, naming the file. The notebooks
are not executed; ``book/_ext/static_notebooks.py`` replaces their widget views as they are read.
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

from sphinx.cmd.build import build_main

BOOK = Path(__file__).resolve().parent
ROOT = BOOK.parent
BUILD = BOOK / "_build"
SRC = BUILD / "src"
HTML = BUILD / "html"
EDITIONS = {"student": (SRC, HTML), "instructor": (BUILD / "instructor" / "src", BUILD / "instructor" / "html")}


def sources(edition: str = "student") -> dict[Path, Path]:
    """Book source path (relative to ``SRC``) -> the repository file it is copied from."""
    files = {p.relative_to(BOOK): p for p in sorted(BOOK.glob("*.md"))}
    files[Path("README.md")] = ROOT / "README.md"
    for p in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")):
        files[Path("notebooks") / p.name] = p
    instructor = ROOT / "notebooks" / "INSTRUCTOR.md"
    if instructor.is_file() and edition == "instructor":
        files[Path("notebooks") / instructor.name] = instructor
    for p in sorted((ROOT / "docs").glob("*.md")):
        files[Path("docs") / p.name] = p
    for rel in sorted({t for rel, origin in files.items() for t in linked_files(rel, origin)}):
        files.setdefault(rel, ROOT / rel)
    return files


# A Markdown link or image target: ](target) or ](<target> "title")
LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
SCHEME = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*:")


def linked_files(rel: Path, origin: Path) -> list[Path]:
    """Repository files (not pages) that the Markdown of ``origin`` (a book source) links to.

    Paths are relative to the repository (``rel`` is where the source sits in the book, the same
    place as in the repository). URLs, anchors, pages (.md, .ipynb) and targets outside the
    repository are left to Sphinx, which fails the build on one that does not resolve.
    """
    text = origin.read_text(encoding="utf-8")
    if origin.suffix == ".ipynb":
        cells = json.loads(text).get("cells", [])
        text = "\n".join("".join(c.get("source", "")) for c in cells if c.get("cell_type") == "markdown")
    found = []
    for target in LINK.findall(text):
        target = target.split("#", 1)[0].split("?", 1)[0]
        if not target or SCHEME.match(target) or target.startswith("/"):
            continue
        path = Path(os.path.normpath(rel.parent / target))
        if path.parts[:1] == ("..",) or path.suffix in (".md", ".ipynb") or not (ROOT / path).is_file():
            continue
        found.append(path)
    return found


NOTES_MARKER = "<!-- book:notes"


def notes_toctree(files: dict[Path, Path]) -> str:
    """The landing page's "Notes" toctree: docs/*.md and the instructor guide, those that exist."""
    notes = [rel.with_suffix("").as_posix() for rel in files
             if rel.parts[0] == "docs" or rel == Path("notebooks/INSTRUCTOR.md")]
    if not notes:
        return ""
    return "```{toctree}\n:caption: Notes\n:maxdepth: 1\n\n" + "\n".join(notes) + "\n```\n"


def student_page(origin: Path) -> bytes:
    """A notebook as the student book shows it: the student edition with the stored outputs of its read-only cells.

    The solution cells and the cells that call a check keep no output (a check's "passed" would
    mislead, a solution's output could show its numbers); the widget state stays for the panels' stills.
    """
    import nbformat

    from cbf_lab.course.edition import student_notebook

    nb = nbformat.read(origin, as_version=4)
    out = student_notebook(nb, origin.name)
    stored = {c.get("id"): c for c in nb.cells if c.cell_type == "code"}
    for cell in out.cells:
        locked = cell.metadata.get("nbgrader", {}).get("locked")
        mine = stored.get(cell.get("id"))
        if cell.cell_type == "code" and locked and mine is not None and "exercises.check(" not in cell.source:
            cell.outputs, cell.execution_count = mine.outputs, mine.execution_count
    if "widgets" in nb.metadata:
        out.metadata["widgets"] = nb.metadata["widgets"]
    return nbformat.writes(out).encode()


def page_bytes(rel: Path, origin: Path, files: dict[Path, Path], edition: str = "student") -> bytes:
    """The bytes of book source ``rel``: the origin's, with the notes toctree on the landing page."""
    if edition == "student" and origin.suffix == ".ipynb" and rel.parts[0] == "notebooks":
        return student_page(origin)
    data = origin.read_bytes()
    if edition == "student" and origin.suffix == ".md":
        # the instructor guide is not on the student site: a link to it becomes its name
        data = re.sub(rb"\[([^\]]+)\]\((?:\.\./)?notebooks/INSTRUCTOR\.md(?:#[^)]*)?\)",
                      rb"\1 (the instructor guide, in the instructor edition)", data)
    if rel != Path("index.md"):
        return data
    lines = data.decode().splitlines(keepends=True)
    marked = [i for i, line in enumerate(lines) if line.startswith(NOTES_MARKER)]
    if len(marked) != 1:
        raise SystemExit(f"{origin}: expected one line starting with {NOTES_MARKER!r}, found {len(marked)}")
    lines[marked[0]] = notes_toctree(files)
    return "".join(lines).encode()


def sync(files: dict[Path, Path], dest: Path, edition: str = "student") -> list[Path]:
    """Copy ``files`` under ``dest``, rewriting only changed files; remove the others.

    Returns the paths (relative to ``dest``) that were written.
    """
    written = []
    for rel, origin in files.items():
        target = dest / rel
        data = page_bytes(rel, origin, files, edition)
        if not target.is_file() or target.read_bytes() != data:
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(target.name + ".tmp")
            tmp.write_bytes(data)
            tmp.replace(target)
            written.append(rel)
    keep = {dest / rel for rel in files}
    for path in sorted(dest.rglob("*"), reverse=True):
        if path.is_file() and path not in keep:
            path.unlink()
        elif path.is_dir() and not any(path.iterdir()):
            path.rmdir()
    return written


def main(argv: list[str]) -> int:
    edition = "instructor" if "--instructor" in argv else "student"
    argv = [a for a in argv if a != "--instructor"]
    src, html = EDITIONS[edition]
    files = sources(edition)
    written = sync(files, src, edition)
    print(f"book sources ({edition} edition): {len(files)} files in {src.relative_to(ROOT)}/ ({len(written)} changed)")
    os.environ["CBF_LAB_BOOK_EDITION"] = edition  # read by book/conf.py
    return build_main(["-b", "html", "-W", "--keep-going", "-q", "-c", str(BOOK), *argv, str(src), str(html)])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
