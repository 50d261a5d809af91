"""The two editions and grading: ``python -m cbf_lab course student`` and ``course grade``.

The student edition holds no solution text, executes top to bottom without an error output and
grades 0 on every exercise; the instructor edition grades Y/Y; one wrong solution loses exactly
that exercise. These tests execute notebooks (a fresh sandboxed kernel each, :mod:`cbf_lab.course.grading`),
about two minutes in all; the tricks and the class folder are in test_course_grading.py.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import nbformat
import pytest

from cbf_lab.cli import main as cbf_main
from cbf_lab.course import edition, exercises
from cbf_lab.course.exercises import CourseError
from cbf_lab.course.grading import grade

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
WITH_EXERCISES = sorted({ex.notebook for ex in exercises.registry().values()})
PATHS = {n: next(NOTEBOOKS.glob(f"{n}_*.ipynb")) for n in WITH_EXERCISES}


@pytest.fixture(scope="module")
def student_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("student")
    assert cbf_main(["course", "student", "--out", str(out), "--source", str(NOTEBOOKS)]) == 0
    return out


# ------------------------------------------------------------------ regions (nbgrader's ClearSolutions)


def _release(*sources: str, markdown: str | None = None) -> list[str]:
    nb = nbformat.v4.new_notebook(metadata={"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
    nb.cells = [nbformat.v4.new_code_cell(src) for src in sources]
    if markdown is not None:
        nb.cells.append(nbformat.v4.new_markdown_cell(markdown))
    return [c.source for c in edition.student_notebook(nb, "07_x.ipynb").cells]


def test_a_solution_region_becomes_the_stub_at_its_indentation() -> None:
    src = "def f(x):\n    \"\"\"doc\"\"\"\n    ### BEGIN SOLUTION\n    y = 2 * x\n    return y\n    ### END SOLUTION\n"
    (out,) = _release(src)
    assert out == f"def f(x):\n    \"\"\"doc\"\"\"\n    {edition.STUB}\n"
    assert "2 * x" not in out


def test_an_answer_region_becomes_none() -> None:
    src = "### BEGIN ANSWER\nmy_answer = [1.0, 2.0]\nmy_choice = 'b'\n### END ANSWER\ncheck(my_answer)"
    assert _release(src) == ["my_answer = None  # your answer\nmy_choice = None  # your answer\ncheck(my_answer)"]


def test_a_markdown_solution_is_removed_and_locked_cells_are_read_only() -> None:
    nb = nbformat.v4.new_notebook(metadata={"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
    nb.cells = [nbformat.v4.new_markdown_cell("Question?\n<!-- BEGIN SOLUTION -->\nThe answer is 42.\n"
                                              "<!-- END SOLUTION -->\nEnd."),
                nbformat.v4.new_code_cell("x = 1"), nbformat.v4.new_code_cell("### BEGIN SOLUTION\nx = 2\n### END SOLUTION")]
    nb.cells.append(nbformat.v4.new_markdown_cell("for the instructor", metadata={"tags": [edition.INSTRUCTOR_TAG]}))
    md, locked, solution = edition.student_notebook(nb, "07_x.ipynb").cells
    assert "42" not in md.source and md.source.startswith("Question?") and md.source.endswith("End.")
    assert locked.metadata["editable"] is False and locked.metadata["nbgrader"]["locked"]
    assert locked.metadata["nbgrader"]["checksum"]  # nbgrader's ComputeChecksums
    assert solution.metadata["nbgrader"]["solution"] and solution.metadata.get("editable", True)


@pytest.mark.parametrize("src, problem", [
    ("### BEGIN SOLUTION\nx = 1\n", "no end solution"),
    ("### BEGIN SOLUTION\n### BEGIN SOLUTION\n### END SOLUTION\n", "nested"),
    ("### BEGIN ANSWER\nprint(42)\n### END ANSWER\n", "only 'name = value'"),
    ("### BEGIN ANSWER\nx == 1\n### END ANSWER\n", "only 'name = value'"),
])
def test_a_malformed_region_names_the_notebook(src, problem, caplog) -> None:
    with pytest.raises(CourseError, match=problem) as err:
        _release(src)
    assert str(err.value).startswith("07_x.ipynb: ")


# ------------------------------------------------------------------ the student edition


def test_the_student_edition_has_every_notebook_and_no_output(student_dir) -> None:
    names = sorted(p.name for p in NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))
    assert sorted(p.name for p in student_dir.glob("*.ipynb")) == names
    for path in student_dir.glob("*.ipynb"):
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        assert nb.metadata["cbf_lab"] == {"edition": "student", "notebook": path.name[:2]}
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert cell.outputs == [] and cell.execution_count is None, path.name


@pytest.mark.parametrize("number", WITH_EXERCISES)
def test_no_solution_text_anywhere_in_the_student_edition(number, student_dir) -> None:
    instructor = nbformat.read(PATHS[number], as_version=4)
    secrets = edition.distinctive_solution_lines(instructor)
    assert len(secrets) >= 3, secrets  # the grep below has something to look for
    every_file = "\n".join(p.read_bytes().decode("utf-8", errors="replace") for p in student_dir.rglob("*") if p.is_file())
    student_sources = "\n".join(c.source for p in student_dir.glob("*.ipynb")
                                for c in nbformat.read(p, as_version=4).cells)
    for line in secrets:
        assert line not in student_sources, line
        assert json.dumps(line)[1:-1] not in every_file, line  # as stored in the JSON files
    stubs = sum(edition.STUB in c.source for c in nbformat.read(student_dir / PATHS[number].name, as_version=4).cells)
    assert stubs == sum(ex.kind == "implement" for ex in exercises.exercises_of(number))


def test_the_student_edition_is_self_contained_with_normal_permissions(student_dir) -> None:
    import re

    links = 0
    for path in [*student_dir.glob("*.ipynb"), *student_dir.glob("docs/*.md")]:
        if path.suffix == ".ipynb":
            text = "\n".join(c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "markdown")
        else:
            text = path.read_text(encoding="utf-8")
        for target in re.findall(r"\]\(\s*<?([^)\s>#]+)", text):
            if re.match(r"[a-z]+:", target):
                continue
            links += 1
            assert (path.parent / target).resolve().is_file(), f"{path.name}: {target} is not in the student folder"
            assert (path.parent / target).resolve().is_relative_to(student_dir.resolve()), target
    assert links >= 15  # the notebooks' links to the reference notes among them
    readme = (student_dir / "README.md").read_text(encoding="utf-8")
    assert "jupyter lab" in readme and "make " not in readme
    mask = os.umask(0)
    os.umask(mask)
    for path in student_dir.rglob("*"):
        if path.is_file():
            assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask, path


def test_the_student_edition_cannot_overwrite_the_instructors(tmp_path, capsys) -> None:
    assert cbf_main(["course", "student", "--out", str(NOTEBOOKS), "--source", str(NOTEBOOKS)]) == 2
    assert "cannot overwrite" in capsys.readouterr().err
    assert cbf_main(["course", "student", "--out", str(tmp_path / "o"), "--source", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "no NN_*.ipynb" in err and err.count("\n") == 1


def test_a_leaking_solution_is_refused(tmp_path) -> None:
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("### BEGIN ANSWER\nsecret_value = 12345\n### END ANSWER"),
                nbformat.v4.new_markdown_cell("the answer: secret_value = 12345")]
    src = tmp_path / "src"
    src.mkdir()
    nbformat.write(nb, src / "01_leak.ipynb")
    with pytest.raises(CourseError, match="solution text would remain"):
        edition.write_student_edition(src, tmp_path / "out")
    assert not (tmp_path / "out" / "01_leak.ipynb").exists()


# ------------------------------------------------------------------ grading (executes notebooks)


@pytest.mark.parametrize("number", WITH_EXERCISES)
def test_the_student_edition_runs_clean_and_grades_zero(number, student_dir) -> None:
    result = grade(student_dir / PATHS[number].name, timeout=600)
    assert result.errors == [] and result.problem == ""
    assert len(result.results) == len(exercises.exercises_of(number)) and result.score == 0 < result.total
    statuses = {r.status for _, r in result.results}
    assert statuses <= {"not_implemented", "not_answered"}, [r.line() for _, r in result.results]
    implement = [r for ex, r in result.results if ex.kind == "implement"]
    assert implement and all(r.status == "not_implemented" for r in implement)


@pytest.mark.parametrize("number", WITH_EXERCISES)
def test_the_instructor_edition_grades_full_marks(number) -> None:
    result = grade(PATHS[number], timeout=600)
    assert result.errors == [] and result.score == result.total >= 2, result.lines()


def test_one_wrong_solution_loses_exactly_that_exercise(tmp_path, capsys) -> None:
    nb = nbformat.read(PATHS["02"], as_version=4)
    (cell,) = [c for c in nb.cells if "def rectangle_sdf(" in c.source]
    assert "return d_in + d_out, sign * grad" in cell.source
    cell.source = cell.source.replace("return d_in + d_out, sign * grad", "return d_in + d_out, grad")
    path = tmp_path / "02_submitted.ipynb"
    nbformat.write(nb, path)
    assert cbf_main(["course", "grade", str(path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    failed = [e["id"] for e in report["exercises"] if not e["passed"]]
    assert failed == ["02.2"] and report["score"] == report["total"] - 1
    assert "sign of q" in report["exercises"][1]["message"]


def test_grade_prints_one_line_per_exercise_and_the_score(tmp_path, capsys) -> None:
    # added cells only: every locked cell comes back from the source, the solutions stay stubs
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_code_cell("from cbf_lab.course import exercises\nexercises.check('06.3', 'b')"),
        nbformat.v4.new_code_cell("raise ValueError('a student bug')"),
        nbformat.v4.new_code_cell("import time\ntime.sleep(120)"),
        nbformat.v4.new_code_cell("exercises.check('06.1', lambda x: 0)"),
    ]
    path = tmp_path / "06_short.ipynb"
    nbformat.write(nb, path)
    assert cbf_main(["course", "grade", str(path), "--timeout", "5"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("sandbox: ")
    assert lines[-1] == f"score: 0/{len(exercises.exercises_of('06'))}"  # every exercise of 06, one point each
    assert lines[1].startswith("06.1  FAIL  0/1  not yet implemented")
    assert any(line.startswith("06.3  FAIL  0/1  not yet answered") for line in lines)
    assert any("cell 1: ValueError" in line for line in lines) and any("timed out after 5 s" in line for line in lines)


@pytest.mark.parametrize("argv, problem", [
    (["course", "grade", "missing.ipynb"], "no such notebook"),
    (["course", "grade", "README.md"], "not a readable notebook"),
    (["course", "grade", "notebooks/00_start_here.ipynb"], "has no exercises"),
    (["course", "grade", "notebooks/01_clf_cbf_basics.ipynb", "--timeout", "nan"], "--timeout"),
])
def test_grade_refuses_bad_input_with_one_line(argv, problem, capsys, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    assert cbf_main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and problem in err and err.count("\n") == 1


def test_the_core_cli_does_not_import_the_course() -> None:
    import subprocess
    import sys

    code = ("import sys, cbf_lab.cli; cbf_lab.cli.build_parser(); "
            "sys.exit(any(m.startswith('cbf_lab.course') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0
