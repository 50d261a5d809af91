"""The course as an nbgrader course folder (``python -m cbf_lab course nbgrader --out DIR``).

For an instructor who runs the class with nbgrader (release, collect, the formgrader, feedback),
this writes the folder nbgrader expects, from the same instructor notebooks:

* ``DIR/nbgrader_config.py`` (course id, the stub of a cleared solution);
* ``DIR/source/<assignment>/NN_topic.ipynb`` for each notebook with exercises, with nbgrader's cell
  metadata: each solution cell is a ``solution`` cell (our ``### BEGIN SOLUTION`` markers are
  nbgrader's own; an ``### BEGIN ANSWER`` region becomes a solution region), every other code cell,
  the check cells included, is ``locked`` (nbgrader restores locked cells by checksum).

``nbgrader generate_assignment`` then writes the release version. No cell is an nbgrader *grade*
cell on purpose: nbgrader would run it in the student's kernel and give its points to any cell
that does not raise, which is the forgery issue 20 describes. The points come from
``python -m cbf_lab course grade`` (the verdict outside the kernel); its CSV is the gradebook to
import, its feedback files the feedback to return.
"""

from __future__ import annotations

import copy
from pathlib import Path

from cbf_lab.course import edition
from cbf_lab.files import atomic_write_text

CONFIG = '''# nbgrader configuration of the cbf-lab course (written by python -m cbf_lab course nbgrader)
c = get_config()  # noqa: F821
c.CourseDirectory.course_id = "{course}"
c.CourseDirectory.root = "."
c.ClearSolutions.code_stub = {{"python": 'raise NotImplementedError("write your code here")'}}
c.ClearSolutions.text_stub = ""
c.ClearSolutions.begin_solution_delimeter = "BEGIN SOLUTION"
c.ClearSolutions.end_solution_delimeter = "END SOLUTION"
# The points: python -m cbf_lab course grade submitted/ --csv grades.csv (outside the student's kernel)
'''


def nbgrader_notebook(nb, name: str):
    """A copy of an instructor notebook with nbgrader's cell metadata (see the module docstring)."""
    out = copy.deepcopy(nb)
    for i, cell in enumerate(out.cells):
        src = cell.source if isinstance(cell.source, str) else "".join(cell.source)
        meta = cell.setdefault("metadata", {})
        if cell.cell_type == "code":
            solution = edition.BEGIN_SOLUTION in src or edition.BEGIN_ANSWER in src
            src = src.replace(edition.BEGIN_ANSWER, edition.BEGIN_SOLUTION).replace(edition.END_ANSWER,
                                                                                   edition.END_SOLUTION)
            cell.source = src
            meta["nbgrader"] = {"grade": False, "solution": solution, "locked": not solution, "task": False,
                                "grade_id": f"cell-{cell.get('id') or i}", "schema_version": 3}
        elif cell.cell_type == "markdown" and edition.MD_BEGIN in src:
            # nbgrader wants a markdown solution to be a (manually) graded cell: 0 points, it decides nothing
            meta["nbgrader"] = {"grade": True, "solution": True, "locked": False, "task": False, "points": 0,
                                "grade_id": f"cell-{cell.get('id') or i}", "schema_version": 3}
            cell.source = src.replace(edition.MD_BEGIN, "### BEGIN SOLUTION").replace(edition.MD_END,
                                                                                       "### END SOLUTION")
    out.metadata.setdefault("cbf_lab", {})["notebook"] = Path(name).name[:2]
    return out


def write_course(source: Path, out: Path, numbers: list[str], assignment: str = "cbf-lab",
                 course: str = "cbf-lab") -> list[Path]:
    """Write the nbgrader course folder; returns the notebooks written."""
    import nbformat

    out = Path(out)
    target = out / "source" / assignment
    target.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "nbgrader_config.py", CONFIG.format(course=course))
    written = []
    for number in numbers:
        for path in sorted(Path(source).glob(f"{number}_*.ipynb")):
            nb = nbgrader_notebook(nbformat.read(path, as_version=4), path.name)
            atomic_write_text(target / path.name, nbformat.writes(nb))
            written.append(target / path.name)
    return written
