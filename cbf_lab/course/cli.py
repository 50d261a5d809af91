"""``python -m cbf_lab course student|grade|nbgrader|autograder ...``: the course's commands (``--help``).

``student`` writes the student edition, ``grade`` grades one notebook (exit 1 when it could not be
graded) or a folder into a CSV (exit 1 when any could not be), ``nbgrader`` writes nbgrader's course
folder, ``autograder`` the Gradescope zip (docs/teaching.md). Both grade commands print the sandbox
level first. Bad input prints one line ``error: ...`` on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cbf_lab.course.exercises import CourseError
from cbf_lab.errors import CbfLabError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m cbf_lab course``."""
    parser = argparse.ArgumentParser(prog="python -m cbf_lab course", description="the course's editions and grading")
    sub = parser.add_subparsers(dest="command", required=True)
    st = sub.add_parser("student", help="write the student edition of the notebooks")
    st.add_argument("--out", type=Path, required=True, help="output folder")
    st.add_argument("--source", type=Path, default=Path("notebooks"),
                    help="the instructor edition (default: notebooks/)")
    gr = sub.add_parser("grade", help="grade a submitted notebook, or a folder of them into a CSV")
    gr.add_argument("notebook", type=Path, help="the submitted .ipynb, or a folder of submissions")
    gr.add_argument("--json", action="store_true", help="print the grade as JSON (one notebook)")
    gr.add_argument("--csv", type=Path, help="the gradebook to write (a folder; required there)")
    gr.add_argument("--feedback", type=Path, help="folder of the feedback files (default: <csv stem>_feedback/)")
    gr.add_argument("--gradescope", type=Path, help="also write Gradescope's results.json here")
    gr.add_argument("--jobs", type=int, default=2, help="submissions graded at once (default 2)")
    caps = (("timeout", 60.0, "per cell"), ("exercise-timeout", 30.0, "per exercise (all its calls)"),
            ("notebook-timeout", 600.0, "per submission"))
    for flag, default, what in caps:
        gr.add_argument(f"--{flag}", type=float, default=default, help=f"time cap {what}, s (default {default:g})")
    gr.add_argument("--sandbox", default="auto", help="auto (default), docker, bwrap, unshare or plain")
    gr.add_argument("--source", type=Path, help="the instructor edition (default: the repository's notebooks/)")
    gr.add_argument("--tests", type=Path, help="the hidden tests (default: the repository's grading/)")
    ng = sub.add_parser("nbgrader", help="write an nbgrader course folder (release and collect with nbgrader)")
    ng.add_argument("--out", type=Path, required=True, help="the course folder to write")
    ng.add_argument("--source", type=Path, help="the instructor edition (default: the repository's notebooks/)")
    ng.add_argument("--assignment", default="cbf-lab", help="the assignment's name (default cbf-lab)")
    ag = sub.add_parser("autograder", help="write the Gradescope autograder zip (the grader, sources, hidden tests)")
    ag.add_argument("--out", type=Path, required=True, help="the zip to write, e.g. autograder.zip")
    ag.add_argument("--source", type=Path, help="the instructor edition (default: the repository's notebooks/)")
    ag.add_argument("--tests", type=Path, help="the hidden tests (default: the repository's grading/)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``course``; returns the exit status (0 ok, 2 bad input)."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "student":
            from cbf_lab.course.edition import write_student_edition

            written = write_student_edition(args.source, args.out)
            print(f"wrote the student edition of {len(written)} notebooks to {args.out}")
        elif args.command == "grade":
            return _grade(args)
        elif args.command == "nbgrader":
            from cbf_lab.course import edition, grading
            from cbf_lab.course.exercises import registry

            numbers = sorted({ex.notebook for ex in registry().values()})
            written = edition.write_course(args.source or grading.default_source_dir(), args.out, numbers,
                                           assignment=args.assignment)
            if not written:
                raise CourseError(f"{args.source}: no NN_*.ipynb notebooks with exercises (pass --source)")
            print(f"wrote an nbgrader course folder with {len(written)} notebooks to {args.out} "
                  f"(nbgrader generate_assignment {args.assignment}; the points: course grade)")
        elif args.command == "autograder":
            from cbf_lab.course import gradescope, grading

            source = args.source or grading.default_source_dir()
            tests = args.tests or grading.default_tests_dir()
            grading.load_hidden(tests)
            if not sorted(Path(source).glob("[0-9][0-9]_*.ipynb")):
                raise CourseError(f"{source}: no NN_*.ipynb notebooks (pass --source)")
            names = gradescope.write_autograder(args.out, grading.ROOT, source, tests)
            print(f"wrote {args.out} ({len(names)} files): upload it as a Gradescope programming assignment")
    except (CbfLabError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _grade(args: argparse.Namespace) -> int:
    from cbf_lab.course import grading, sandbox

    for flag in ("timeout", "exercise_timeout", "notebook_timeout"):
        value = getattr(args, flag)
        if not (value > 0 and value < float("inf")):
            raise CourseError(f"--{flag.replace('_', '-')} must be a positive number of seconds, got {value}")
    if args.jobs < 1:
        raise CourseError(f"--jobs must be at least 1, got {args.jobs}")
    try:
        level = sandbox.choose(args.sandbox)
    except ValueError as exc:
        raise CourseError(str(exc)) from None
    grading.load_hidden(args.tests)  # a missing hidden-tests folder is bad input, before any kernel starts
    options = {"sandbox": level, "source": args.source, "tests": args.tests,
               "caps": grading.Caps(args.timeout, args.exercise_timeout, args.notebook_timeout)}
    if args.notebook.is_dir():
        if args.csv is None:
            raise CourseError(f"{args.notebook} is a folder: pass --csv grades.csv")
        print(level.describe(), flush=True)
        grades = grading.grade_folder(args.notebook, args.csv, jobs=args.jobs, feedback=args.feedback, **options)
        if args.gradescope:
            from cbf_lab.course import gradescope

            gradescope.write_results(grades, args.gradescope)
        bad = [g for g in grades if not g.graded]
        print(f"graded {len(grades) - len(bad)} of {len(grades)} submissions into {args.csv}")
        for g in bad:
            print(f"ungradable: {g.notebook}: {g.problem}")
        return 1 if bad else 0
    if not args.notebook.is_file():
        raise CourseError(f"{args.notebook}: no such notebook")
    result = grading.grade(args.notebook, **options)
    if result.problem.startswith("not a readable notebook") or result.problem.startswith("notebook ") \
            or "cannot tell which notebook" in result.problem:
        raise CourseError(f"{args.notebook}: {result.problem}")
    print(json.dumps(result.to_dict(), indent=2) if args.json else "\n".join([level.describe(), *result.lines()]))
    if args.csv:
        grading.write_csv([result], args.csv)
    if args.gradescope:
        from cbf_lab.course import gradescope

        gradescope.write_results([result], args.gradescope)
    return 0 if result.graded else 1
