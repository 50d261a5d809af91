"""One source, two editions: the student edition of the notebooks, written from the instructor's.

``notebooks/`` is the instructor edition (solutions in, executed, replayed by strict nbval).
The student edition replaces every solution region by its stub, clears every output, and
contains no solution text. The regions use nbgrader's markers, processed here (nbgrader
itself is not needed):

* code cells::

      def rectangle_sdf(q, l_r, w_r):
          ### BEGIN SOLUTION
          ...the solution...
          ### END SOLUTION

  The region becomes ``raise NotImplementedError("write your code here")`` at the indentation
  of the BEGIN line (nbgrader's stub);

* answers to questions (code cells)::

      ### BEGIN ANSWER
      answer_02_3 = "b"
      ### END ANSWER

  Every line of the region must be an assignment ``name = value``; the student gets
  ``name = None  # your answer``;

* markdown cells: ``<!-- BEGIN SOLUTION -->`` ... ``<!-- END SOLUTION -->`` is removed.

All outputs and execution counts are cleared (as nbgrader's release does), so no output can
show a solution's numbers; the notebook's metadata records ``{"cbf_lab": {"edition":
"student", "notebook": "NN"}}`` for the grader.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

from cbf_lab.files import atomic_write_text
from cbf_lab.course.exercises import CourseError

BEGIN_SOLUTION, END_SOLUTION = "### BEGIN SOLUTION", "### END SOLUTION"
BEGIN_ANSWER, END_ANSWER = "### BEGIN ANSWER", "### END ANSWER"
MD_BEGIN, MD_END = "<!-- BEGIN SOLUTION -->", "<!-- END SOLUTION -->"

#: The line a solution region becomes (at the region's indentation).
STUB = 'raise NotImplementedError("write your code here")'

_ASSIGNMENT = re.compile(r"^(\s*)([A-Za-z_]\w*)\s*=(?!=)")
_NOTEBOOK = re.compile(r"^(\d\d)_.*\.ipynb$")


def _where(path: str, cell: int, line: int) -> str:
    return f"{path}: cell {cell}, line {line}"


def strip_code(source: str, path: str = "<notebook>", cell: int = -1) -> str:
    """The student's version of one code cell's source.

    Parameters
    ----------
    source : str
        The instructor's cell source.
    path : str
        Notebook name, for error messages.
    cell : int
        Cell index, for error messages.

    Returns
    -------
    str
        The source with every SOLUTION region replaced by :data:`STUB` and every ANSWER
        region's assignments by ``name = None  # your answer``.

    Raises
    ------
    CourseError
        On an unbalanced or nested marker, or a non-assignment line in an ANSWER region.
    """
    out: list[str] = []
    region: tuple[str, int, str] | None = None  # (kind, start line, indentation)
    for number, line in enumerate(source.split("\n"), start=1):
        marker = line.strip()
        if marker in (BEGIN_SOLUTION, BEGIN_ANSWER):
            if region is not None:
                raise CourseError(f"{_where(path, cell, number)}: {marker!r} inside the region opened at line {region[1]}")
            indent = line[: len(line) - len(line.lstrip())]
            region = ("solution" if marker == BEGIN_SOLUTION else "answer", number, indent)
            if region[0] == "solution":
                out.append(indent + STUB)
            continue
        if marker in (END_SOLUTION, END_ANSWER):
            expected = END_SOLUTION if region and region[0] == "solution" else END_ANSWER
            if region is None or marker != expected:
                raise CourseError(f"{_where(path, cell, number)}: {marker!r} without its BEGIN marker")
            region = None
            continue
        if region is None:
            out.append(line)
        elif region[0] == "answer" and marker:
            match = _ASSIGNMENT.match(line)
            if match is None:
                raise CourseError(f"{_where(path, cell, number)}: an ANSWER region holds only 'name = value' lines, "
                                  f"got {line.strip()!r}")
            out.append(f"{match.group(1)}{match.group(2)} = None  # your answer")
    if region is not None:
        raise CourseError(f"{_where(path, cell, region[1])}: region opened here is never closed")
    return "\n".join(out)


def strip_markdown(source: str, path: str = "<notebook>", cell: int = -1) -> str:
    """A markdown cell's source without its ``<!-- BEGIN/END SOLUTION -->`` regions (CourseError if unbalanced)."""
    out, start = [], None
    for number, line in enumerate(source.split("\n"), start=1):
        marker = line.strip()
        if marker == MD_BEGIN:
            if start is not None:
                raise CourseError(f"{_where(path, cell, number)}: nested {MD_BEGIN}")
            start = number
        elif marker == MD_END:
            if start is None:
                raise CourseError(f"{_where(path, cell, number)}: {MD_END} without {MD_BEGIN}")
            start = None
        elif start is None:
            out.append(line)
    if start is not None:
        raise CourseError(f"{_where(path, cell, start)}: {MD_BEGIN} is never closed")
    return "\n".join(out)


def solution_lines(nb: Any) -> list[str]:
    """Every non-blank line inside a solution or answer region of a notebook, stripped."""
    lines: list[str] = []
    for cell in nb["cells"]:
        inside = False
        for line in _source(cell).split("\n"):
            marker = line.strip()
            if marker in (BEGIN_SOLUTION, BEGIN_ANSWER, MD_BEGIN):
                inside = True
            elif marker in (END_SOLUTION, END_ANSWER, MD_END):
                inside = False
            elif inside and marker:
                lines.append(marker)
    return lines


def distinctive_solution_lines(nb: Any) -> list[str]:
    """The solution lines that appear nowhere outside the regions: what must not leak."""
    outside = set()
    for cell in nb["cells"]:
        kind = cell["cell_type"]
        stripped = strip_code(_source(cell)) if kind == "code" else strip_markdown(_source(cell))
        outside.update(line.strip() for line in stripped.split("\n"))
    return [line for line in solution_lines(nb) if line not in outside and len(line) >= 8]


def _source(cell: Any) -> str:
    src = cell["source"]
    return "".join(src) if isinstance(src, list) else src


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
        Solution regions replaced, every output and execution count cleared.
    """
    out = copy.deepcopy(nb)
    for i, cell in enumerate(out["cells"]):
        if cell["cell_type"] == "code":
            cell["source"] = strip_code(_source(cell), name, i)
            cell["outputs"] = []
            cell["execution_count"] = None
        elif cell["cell_type"] == "markdown":
            cell["source"] = strip_markdown(_source(cell), name, i)
        cell.get("metadata", {}).pop("execution", None)
    match = _NOTEBOOK.match(Path(name).name)
    out["metadata"]["cbf_lab"] = {"edition": "student", "notebook": match.group(1) if match else ""}
    out["metadata"].pop("widgets", None)
    return out


def write_student_edition(source: Path, out: Path) -> list[Path]:
    """Write the student edition of every ``NN_*.ipynb`` in ``source`` into ``out``.

    Parameters
    ----------
    source : pathlib.Path
        The instructor edition (the repository's ``notebooks/``).
    out : pathlib.Path
        Output folder, created if needed; must not be ``source``.

    Returns
    -------
    list of pathlib.Path
        The notebooks written, in order.

    Raises
    ------
    CourseError
        If ``source`` holds no notebooks, ``out`` is ``source``, a region is malformed, or
        (a last safety net) a distinctive solution line would survive in the output.
    """
    import nbformat

    source, out = Path(source), Path(out)
    paths = sorted(p for p in source.glob("*.ipynb") if _NOTEBOOK.match(p.name)) if source.is_dir() else []
    if not paths:
        raise CourseError(f"{source}: no NN_*.ipynb notebooks found (run from the repository root, or pass --source)")
    if out.resolve() == source.resolve():
        raise CourseError(f"{out}: the student edition cannot overwrite the instructor edition it is made from")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for path in paths:
        nb = nbformat.read(path, as_version=4)
        student = student_notebook(nb, path.name)
        text = nbformat.writes(student)
        sources = "\n".join(_source(cell) for cell in student["cells"])
        leaked = [line for line in distinctive_solution_lines(nb) if line in sources]
        if leaked:
            raise CourseError(f"{path.name}: solution text would remain in the student edition: {leaked[0]!r}")
        target = out / path.name
        atomic_write_text(target, text)
        written.append(target)
    return written
