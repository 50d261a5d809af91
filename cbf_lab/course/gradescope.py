"""The grader on Gradescope: its autograder zip and its ``results.json`` (the format otter-grader exports).

``python -m cbf_lab course autograder --out autograder.zip`` writes the zip an instructor uploads
as a Gradescope programming assignment:

* ``setup.sh`` installs Python, bubblewrap and the package (with the notebooks extra) from the
  copy in the zip;
* ``run_autograder`` runs ``python -m cbf_lab course grade /autograder/submission --gradescope
  /autograder/results/results.json`` (our out-of-process verdict, in the strongest sandbox the
  container allows, said in the output);
* ``source/`` holds the package, the instructor notebooks (the source the locked cells are
  restored from) and ``grading/`` (the hidden tests). The zip is the instructor's: it never goes
  to students, and the sandbox of each submission never sees it.

:func:`results` turns grades into Gradescope's schema: one test per exercise with its score,
maximum and feedback, the total, and the sandbox line.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Sequence

SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, when the autograder image is built.
set -e
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3 python3-pip python3-venv bubblewrap
python3 -m venv /autograder/venv
/autograder/venv/bin/pip install --quiet "/autograder/source[course]"
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this for every submission: the student's files are in /autograder/submission.
cd /autograder/source
/autograder/venv/bin/python -m cbf_lab course grade /autograder/submission \\
    --csv /autograder/results/grades.csv --feedback /autograder/results/feedback \\
    --gradescope /autograder/results/results.json --source notebooks --tests grading --jobs 1
exit 0  # an ungradable submission is reported in results.json, not as a failed autograder
"""


def results(grades: Sequence) -> dict:
    """Gradescope's ``results.json`` for the grades of one submission (one or more notebooks)."""
    tests, notes = [], []
    for g in grades:
        notes += [g.sandbox, "" if g.graded else f"{g.notebook}: could not be graded: {g.problem}"]
        tests += [{"name": f"{e['id']} {e['title']}", "score": e["points"], "max_score": e["max_points"],
                   "output": f"{e['status_text']}: {e['message']}", "visibility": "visible"}
                  for e in g.to_dict()["exercises"]]
    return {"score": sum(t["score"] for t in tests), "tests": tests,
            "output": "\n".join(dict.fromkeys(filter(None, notes))), "stdout_visibility": "hidden"}


def write_results(grades: Sequence, path: Path) -> None:
    """Write :func:`results` to ``path`` (JSON)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results(grades), indent=2), encoding="utf-8")


def write_autograder(out: Path, root: Path, source: Path, tests: Path) -> list[str]:
    """Write the autograder zip; returns its member names.

    Parameters
    ----------
    out : pathlib.Path
        The zip to write.
    root : pathlib.Path
        The repository (its ``cbf_lab/``, ``pyproject.toml``, ``README.md``, ``LICENSE``).
    source, tests : pathlib.Path
        The instructor notebooks and the hidden tests.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    names = []
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, text in (("setup.sh", SETUP_SH), ("run_autograder", RUN_AUTOGRADER)):
            info = zipfile.ZipInfo(name)
            info.external_attr = 0o755 << 16
            zf.writestr(info, text)
            names.append(name)

        def add(path: Path, arcname: str) -> None:
            zf.write(path, arcname)
            names.append(arcname)

        for name in ("pyproject.toml", "README.md", "LICENSE"):
            add(root / name, f"source/{name}")
        for path in sorted((root / "cbf_lab").rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
                add(path, f"source/{path.relative_to(root).as_posix()}")
        for path in sorted(Path(source).glob("[0-9][0-9]_*.ipynb")):
            add(path, f"source/notebooks/{path.name}")
        for path in sorted(Path(tests).glob("*.py")):
            add(path, f"source/grading/{path.name}")
    return names
