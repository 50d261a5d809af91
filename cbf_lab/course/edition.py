"""One source, two editions: the student edition, written from the instructor notebooks by nbgrader.

``notebooks/`` is the instructor edition; its solution regions use nbgrader's markers (``### BEGIN
SOLUTION`` in code, ``<!-- BEGIN SOLUTION -->`` in markdown, ``### BEGIN ANSWER`` around the assignments
that answer a question). :func:`student_notebook` runs nbgrader's release as a library: :func:`mark`
(solution and locked cells), nbconvert's ``TagRemovePreprocessor`` (``instructor-only`` cells), then
nbgrader's ``ClearSolutions`` (a SOLUTION region becomes :data:`STUB`, an ANSWER region ``name = None
# your answer``), ``ClearOutput``, ``ComputeChecksums`` and ``LockCells``. :func:`write_student_edition`
writes the student's folder (notebooks, the docs pages they link to, README), :func:`write_course`
nbgrader's own course folder. See docs/teaching.md.
"""

from __future__ import annotations

import copy
import os
import re
from pathlib import Path
from typing import Any

from cbf_lab.course.exercises import CourseError
from cbf_lab.files import atomic_write, atomic_write_text

BEGIN_SOLUTION, BEGIN_ANSWER = "### BEGIN SOLUTION", "### BEGIN ANSWER"
MARKERS = ("BEGIN SOLUTION", "END SOLUTION", "BEGIN ANSWER", "END ANSWER")
#: What a solution region becomes (nbgrader's ``ClearSolutions.code_stub``).
STUB = 'raise NotImplementedError("write your code here")'
#: Cells with this tag are left out of the student edition.
INSTRUCTOR_TAG = "instructor-only"

_NOTEBOOK = re.compile(r"^(\d\d)_.*\.ipynb$")
_ASSIGNMENT = re.compile(r"^\s*([A-Za-z_]\w*)\s*=(?!=)")
_DOCS_LINK = re.compile(r"\]\(\.\./docs/([A-Za-z0-9_-]+\.md)")
_LINK = re.compile(r"\]\(\s*<?([^)\s>#]+)")

README = """# cbf-lab: the student edition

Open the notebooks in this folder with JupyterLab (the package and its notebook extra installed,
e.g. `pip install "{wheel}[notebooks]"` from the wheel your instructor gives you):

```bash
jupyter lab
```

Start with `00_start_here.ipynb`. Write your code where a cell says `raise NotImplementedError(...)`
and set the `None` answers; each exercise's self-check tells you whether your work passes its public
tests. The read-only cells are restored from the course's source when your notebook is graded: to try
something, add a cell of your own. `docs/` holds the reference pages the notebooks link to, `data/`
the parameter files they cite.
"""


def cell_source(cell: Any) -> str:
    """A cell's source as one string (a notebook on disk may store it as a list of lines)."""
    src = cell.get("source", "")
    return "".join(src) if isinstance(src, list) else str(src)


def mark(nb: Any, name: str = "<notebook>") -> Any:
    """A copy of an instructor notebook with nbgrader's cell metadata.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        The instructor's notebook.
    name : str
        Its file name (``NN_topic.ipynb``), for the metadata.

    Returns
    -------
    nbformat.NotebookNode
        Code cells with a region are ``solution`` cells, every other code cell is ``locked``; a markdown
        cell with a region is a 0-point manually graded solution (the kind nbgrader allows). No cell
        carries points nbgrader would score in the student's kernel: the grade is ``course grade``'s.
    """
    out = copy.deepcopy(nb)
    for i, cell in enumerate(out.cells):
        src = cell_source(cell)
        grade_id = f"cell-{cell.get('id') or i}"
        solution = any(m in src for m in MARKERS)
        if cell.cell_type == "code":
            cell.metadata["nbgrader"] = {"grade": False, "solution": solution, "locked": not solution,
                                         "task": False, "grade_id": grade_id, "schema_version": 3}
        elif cell.cell_type == "markdown" and solution:
            cell.metadata["nbgrader"] = {"grade": True, "solution": True, "locked": False, "task": False,
                                         "points": 0, "grade_id": grade_id, "schema_version": 3}
    match = _NOTEBOOK.match(Path(name).name)
    out.metadata["cbf_lab"] = {"notebook": match.group(1) if match else ""}
    return out


def _answer_stub(source: str, where: str) -> str:
    """``name = None  # your answer`` for each assignment of the ANSWER region of ``source``."""
    lines, inside = [], False
    for number, line in enumerate(source.split("\n"), start=1):
        if "BEGIN ANSWER" in line:
            inside = True
        elif "END ANSWER" in line:
            inside = False
        elif inside and line.strip():
            match = _ASSIGNMENT.match(line)
            if match is None:
                raise CourseError(f"{where}, line {number}: an ANSWER region holds only 'name = value' lines, "
                                  f"got {line.strip()!r}")
            lines.append(f"{match.group(1)} = None  # your answer")
    return "\n".join(lines)


def _preprocessors() -> list[Any]:
    from nbconvert.preprocessors import TagRemovePreprocessor
    from nbgrader.preprocessors import ClearOutput, ClearSolutions, ComputeChecksums, LockCells

    class ClearRegions(ClearSolutions):
        """nbgrader's ClearSolutions, once per kind of region in the cell: SOLUTION -> :data:`STUB`,
        ANSWER -> ``name = None  # your answer`` for each of its assignments."""

        def preprocess_cell(self, cell, resources, index):  # noqa: ANN001, ANN201
            for begin, end in (("BEGIN ANSWER", "END ANSWER"), ("BEGIN SOLUTION", "END SOLUTION")):
                if begin in cell.source:
                    where = f"{resources.get('name', '<notebook>')}: cell {index}"
                    stub = _answer_stub(cell.source, where) if "ANSWER" in begin else STUB
                    self.begin_solution_delimeter, self.end_solution_delimeter = begin, end
                    self.code_stub = {"python": stub}
                    cell, resources = super().preprocess_cell(cell, resources, index)
            return cell, resources

    return [TagRemovePreprocessor(remove_cell_tags={INSTRUCTOR_TAG}), ClearRegions(text_stub=""),
            ClearOutput(), ComputeChecksums(), LockCells()]


def student_notebook(nb: Any, name: str = "<notebook>") -> Any:
    """The student edition of one notebook (a new object; ``nb`` is not changed).

    Parameters
    ----------
    nb : nbformat.NotebookNode
        The instructor's notebook.
    name : str
        Its file name (``NN_topic.ipynb``), for the metadata and error messages.

    Returns
    -------
    nbformat.NotebookNode
        nbgrader's release of :func:`mark` (see the module docstring), metadata ``cbf_lab`` =
        ``{"edition": "student", "notebook": "NN"}``.

    Raises
    ------
    CourseError
        On an unbalanced or nested region, or a non-assignment line in an ANSWER region.
    """
    out = mark(nb, name)
    resources = {"name": name}
    try:
        for pp in _preprocessors():
            out, resources = pp.preprocess(out, resources)
    except RuntimeError as exc:  # nbgrader's way to refuse a malformed region
        raise CourseError(f"{name}: {exc}") from None
    for cell in out.cells:
        cell.metadata.pop("execution", None)
        if cell.cell_type == "markdown":  # what a student runs: JupyterLab in the folder, not the repository's make
            cell.source = cell.source.replace("`make lab`", "`jupyter lab`")
    out.metadata["cbf_lab"]["edition"] = "student"
    out.metadata.pop("widgets", None)
    return out


def distinctive_solution_lines(nb: Any) -> list[str]:
    """The lines (8 characters or more, stripped) inside a solution or answer region of an instructor notebook
    that appear nowhere outside the regions: what must not leak."""
    inside_lines, outside = [], set()
    for cell in nb["cells"]:
        inside = False
        for line in cell_source(cell).split("\n"):
            if any(m in line for m in MARKERS):
                inside = "BEGIN" in line
            elif inside and line.strip():
                inside_lines.append(line.strip())
            elif not inside:
                outside.add(line.strip())
    return [line for line in inside_lines if line not in outside and len(line) >= 8]


def _pages(docs: Path, wanted: set[str], out: Path) -> dict[Path, str | bytes]:
    """The docs pages the notebooks link to, the pages those link to, and the package data files they cite.

    A page goes to ``out/docs/``, a file of the package's data (``../cbf_lab/data/X``) to ``out/data/X``
    (its link rewritten; copied byte for byte, so a figure goes too); any other link out of the docs is
    refused, naming the page and the link.
    """
    files: dict[Path, str | bytes] = {}
    todo = sorted(wanted)
    while todo:
        page = todo.pop()
        if out / "docs" / page in files:
            continue
        origin = docs / page
        if not origin.is_file():
            raise CourseError(f"{origin}: a page of the student edition links to it, but it is not there")
        text = origin.read_text(encoding="utf-8")
        for target in _LINK.findall(text):
            if re.match(r"[A-Za-z][A-Za-z0-9+.-]*:", target):
                continue
            name = Path(target).name
            if target in (name, f"../docs/{name}") and name.endswith(".md"):
                todo.append(name)
            elif target.startswith("../cbf_lab/data/") and (docs.parent / target[3:]).is_file():
                rel = target[len("../cbf_lab/data/"):]
                files[out / "data" / rel] = (docs.parent / target[3:]).read_bytes()
            else:
                raise CourseError(f"{origin}: the link {target!r} points to a file a student folder does not have")
        files[out / "docs" / page] = text.replace("](../cbf_lab/data/", "](../data/")
    return files


CONFIG = '''# nbgrader configuration of the cbf-lab course (written by python -m cbf_lab course nbgrader)
c = get_config()  # noqa: F821
c.CourseDirectory.course_id = "{course}"
c.ClearSolutions.code_stub = {{"python": 'raise NotImplementedError("write your code here")'}}
c.ClearSolutions.text_stub = ""
# The points: python -m cbf_lab course grade submitted/ --csv grades.csv (outside the student's kernel)
'''


def write_course(source: Path, out: Path, numbers: list[str], assignment: str = "cbf-lab",
                 course: str = "cbf-lab") -> list[Path]:
    """Write an nbgrader course folder (``python -m cbf_lab course nbgrader --out DIR``); the notebooks written.

    ``DIR/nbgrader_config.py`` and ``DIR/source/<assignment>/NN_topic.ipynb`` for each notebook of
    ``numbers``, marked by :func:`mark`, for a class run with nbgrader (``nbgrader generate_assignment``
    releases it; collect, formgrader). nbgrader's ``generate_assignment`` knows one pair of delimiters,
    so the ANSWER regions become SOLUTION regions there (an unanswered question then raises in its
    cell; ``course student`` leaves ``name = None``). No cell is an nbgrader grade cell: nbgrader would
    score it in the student's kernel, which a student can forge; the points come from ``course grade``.

    Parameters
    ----------
    source : pathlib.Path
        The instructor edition.
    out : pathlib.Path
        The course folder (created if needed).
    numbers : list of str
        The notebooks to include (``"02"``, ...).
    assignment, course : str
        nbgrader's assignment name and course id.
    """
    import nbformat

    out = Path(out)
    target = out / "source" / assignment
    target.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "nbgrader_config.py", CONFIG.format(course=course))
    written = []
    for number in numbers:
        for path in sorted(Path(source).glob(f"{number}_*.ipynb")):
            nb = mark(nbformat.read(path, as_version=4), path.name)
            for cell in nb.cells:  # nbgrader's generate_assignment knows one pair of delimiters
                cell.source = cell.source.replace("BEGIN ANSWER", "BEGIN SOLUTION").replace("END ANSWER", "END SOLUTION")
            atomic_write_text(target / path.name, nbformat.writes(nb))
            written.append(target / path.name)
    return written


def write_student_edition(source: Path, out: Path) -> list[Path]:
    """Write the student edition of every ``NN_*.ipynb`` in ``source`` into ``out``.

    Parameters
    ----------
    source : pathlib.Path
        The instructor edition (the repository's ``notebooks/``); the pages its notebooks link
        to as ``../docs/X.md`` are taken from ``source/../docs/``.
    out : pathlib.Path
        Output folder, created if needed; must not be ``source``.

    Returns
    -------
    list of pathlib.Path
        The notebooks written, in order (the folder also gets ``README.md`` and ``docs/``). Files
        are written with the usual permissions (0666 less the umask).

    Raises
    ------
    CourseError
        If ``source`` holds no notebooks, ``out`` is ``source``, a region is malformed, a linked
        page is missing, or (a last safety net) a distinctive solution line would survive.
    """
    import nbformat

    source, out = Path(source), Path(out)
    paths = sorted(p for p in source.glob("*.ipynb") if _NOTEBOOK.match(p.name)) if source.is_dir() else []
    if not paths:
        raise CourseError(f"{source}: no NN_*.ipynb notebooks found (run from the repository root, or pass --source)")
    if out.resolve() == source.resolve():
        raise CourseError(f"{out}: the student edition cannot overwrite the instructor edition it is made from")
    files: dict[Path, str | bytes] = {}
    pages: set[str] = set()
    for path in paths:
        nb = nbformat.read(path, as_version=4)
        student = student_notebook(nb, path.name)
        for cell in student.cells:
            if cell.cell_type == "markdown":
                pages.update(_DOCS_LINK.findall(cell.source))
                cell.source = _DOCS_LINK.sub(r"](docs/\1", cell.source)
        sources = "\n".join(cell_source(cell) for cell in student.cells)
        leaked = [line for line in distinctive_solution_lines(nb) if line in sources]
        if leaked:
            raise CourseError(f"{path.name}: solution text would remain in the student edition: {leaked[0]!r}")
        files[out / path.name] = nbformat.writes(student)
    files.update(_pages(source.parent / "docs", pages, out))
    try:
        from importlib.metadata import version

        wheel = f"cbf_lab-{version('cbf-lab')}-py3-none-any.whl"
    except Exception:  # noqa: BLE001  (not installed: run from a clone)
        wheel = "cbf_lab-<version>-py3-none-any.whl"
    files[out / "README.md"] = README.format(wheel=wheel)
    umask = os.umask(0)
    os.umask(umask)
    mode = 0o666 & ~umask
    for target, text in files.items():
        target.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            atomic_write(target, lambda f, data=text: f.write(data))
        else:
            atomic_write_text(target, text)
        os.chmod(target, mode)
    return [out / p.name for p in paths]
