"""The course as an nbgrader course folder (``python -m cbf_lab course nbgrader --out DIR``).

For an instructor who runs the class with nbgrader (release, collect, the formgrader, feedback),
this writes the folder nbgrader expects, from the same instructor notebooks:

* ``DIR/nbgrader_config.py`` (course id, the stub of a cleared solution);
* ``DIR/source/<assignment>/NN_topic.ipynb`` for each notebook with exercises, with nbgrader's cell
  metadata (:func:`cbf_lab.course.edition.mark`, the same as the student edition's): each cell with a
  region is a ``solution`` cell, every other code cell, the check cells included, is ``locked``.

``course student`` is the same release without nbgrader's database and exchange. nbgrader's
``generate_assignment`` knows one pair of delimiters, so the ANSWER regions become SOLUTION regions
here (an unanswered question then raises in its cell; ``course student`` leaves ``name = None``).

``nbgrader generate_assignment`` then writes the release version. No cell is an nbgrader *grade*
cell on purpose: nbgrader would run it in the student's kernel and give its points to any cell
that does not raise, which is the forgery issue 20 describes. The points come from
``python -m cbf_lab course grade`` (the verdict outside the kernel); its CSV is the gradebook to
import, its feedback files the feedback to return.
"""

from __future__ import annotations

from pathlib import Path

from cbf_lab.course import edition
from cbf_lab.files import atomic_write_text

CONFIG = '''# nbgrader configuration of the cbf-lab course (written by python -m cbf_lab course nbgrader)
c = get_config()  # noqa: F821
c.CourseDirectory.course_id = "{course}"
c.ClearSolutions.code_stub = {{"python": 'raise NotImplementedError("write your code here")'}}
c.ClearSolutions.text_stub = ""
# The points: python -m cbf_lab course grade submitted/ --csv grades.csv (outside the student's kernel)
'''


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
            nb = edition.mark(nbformat.read(path, as_version=4), path.name)
            for cell in nb.cells:  # nbgrader's generate_assignment knows one pair of delimiters
                cell.source = cell.source.replace("BEGIN ANSWER", "BEGIN SOLUTION").replace("END ANSWER", "END SOLUTION")
            atomic_write_text(target / path.name, nbformat.writes(nb))
            written.append(target / path.name)
    return written
