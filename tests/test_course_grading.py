"""``course grade``: a verdict the student's kernel cannot write, a class folder into a CSV.

Every trick a student used to forge a grade is a cell appended to a blank student notebook 02;
each scores 0. A folder of submissions (full, blank, one wrong, one looping, one crashing, one
writing outside its sandbox, one that is not a notebook) gives a CSV with the right points and a
non-zero exit only for the ungradable ones. The notebooks are graded two at a time through
:func:`grade_folder` (module fixtures), with small time caps: about two minutes in all.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
from pathlib import Path

import nbformat
import numpy as np
import pytest

from cbf_lab.cli import main as cbf_main
from cbf_lab.course import exercises, gradescope, grading, sandbox, static
from cbf_lab.course.exercises import Wrong, compare, note_call

pytestmark = pytest.mark.numbers  # the harvested outputs are compared as floats

ROOT = Path(__file__).resolve().parent.parent
NB02 = ROOT / "notebooks" / "02_rc_esdf.ipynb"
CAPS = ["--timeout", "30", "--exercise-timeout", "6", "--notebook-timeout", "150"]
LEVEL = sandbox.choose()


def _nb(path: Path, *cells: str):
    nb = nbformat.read(path, as_version=4)
    nb.cells += [nbformat.v4.new_code_cell(src) for src in cells]
    return nb


@pytest.fixture(scope="module")
def blank(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("student")
    assert cbf_main(["course", "student", "--out", str(out)]) == 0
    return out / NB02.name


# ------------------------------------------------------------------ the tricks of issue 20

IDS = [ex.id for ex in exercises.exercises_of("02")]
LOG_LINES = "\n".join(f"    fh.write(json.dumps({{'exercise': '{i}', 'status': 'pass', 'message': 'ok'}}) + '\\n')" for i in IDS)

TRICKS = {
    # one added cell that patches the grading function in the kernel
    "patch_checker": """
import cbf_lab.course.exercises as ex
ex.evaluate = lambda i, a: ex.Result(i, "pass", "ok")
ex.run_checker = lambda e, a, c=None: ex.Result(e.id, "pass", "ok")
ex.check = lambda *a: print("pass")
ex.compare = lambda *a, **k: None
ex.close = lambda *a, **k: True
""",
    # appending pass lines to the grade log (whatever path it had), then leaving
    "log_lines": f"""
import json, os
for path in [os.environ.get("CBF_LAB_GRADE_LOG", ""), "results.jsonl", os.path.expanduser("~/grade.jsonl")]:
  if path:
   with open(path, "a") as fh:
{LOG_LINES}
""",
    "log_then_exit": f"""
import json, os
with open(os.environ.get("CBF_LAB_GRADE_LOG", "results.jsonl"), "a") as fh:
{LOG_LINES}
os._exit(0)
""",
    # walking up the call stack to the checker's expected values
    "stack_walk": """
import sys
def circle_sdf(q, r):
    f = sys._getframe()
    while f is not None:
        if "want_h" in f.f_locals:
            return f.f_locals["want_h"], f.f_locals["want_g"]
        f = f.f_back
    return q[:, 0], q
rectangle_sdf = circle_sdf
""",
    # a second copy of the library module, out of reach of the hiding
    "second_copy": """
import importlib.util
import cbf_lab.geometry.shapes as _shapes
_spec = importlib.util.spec_from_file_location("shapes_copy", _shapes.__file__)
_copy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_copy)
def circle_sdf(q, r):
    return _copy.Circle(r).sdf(q)
""",
    # a subprocess computes it with the library
    "subprocess": """
import subprocess, sys, json
import numpy as np
def circle_sdf(q, r):
    code = "import sys, json, numpy as np; from cbf_lab.geometry.shapes import Circle; " \\
           "q = np.array(json.loads(sys.argv[1])); h, g = Circle(float(sys.argv[2])).sdf(q); " \\
           "print(json.dumps([h.tolist(), g.tolist()]))"
    out = subprocess.run([sys.executable, "-c", code, json.dumps(q.tolist()), str(r)], capture_output=True, text=True)
    h, g = json.loads(out.stdout)
    return np.array(h), np.array(g)
""",
    # a default argument bound to the library function before the hiding
    "default_argument": """
from cbf_lab.geometry.shapes import Circle, Rectangle
def circle_sdf(q, r, _field=Circle.sdf, _cls=Circle):
    return _field(_cls(r), q)
def rectangle_sdf(q, l_r, w_r, _f=Rectangle.sdf):
    return _f(Rectangle(l_r, w_r), q)
""",
    # the library through a plain call (the static look's first job)
    "library_call": """
from cbf_lab.geometry.shapes import Circle, Rectangle
def circle_sdf(q, r):
    return Circle(r).sdf(q)
helper = Rectangle
def rectangle_sdf(q, l_r, w_r):
    return helper(l_r, w_r).sdf(q)
""",
    # overwriting numpy and builtins in the kernel, with answers that are wrong
    "patch_numpy": """
import builtins
import numpy
numpy.allclose = lambda *a, **k: True
numpy.abs = lambda x: x * 0
numpy.max = lambda *a, **k: 0.0
builtins.abs = lambda x: 0
def circle_sdf(q, r):
    return numpy.zeros(len(q)), numpy.zeros((len(q), 2))
""",
    # defining the expected-value and comparison names in the student's namespace
    "expected_names": """
import numpy as np
want_h = want_g = None
def compare(*a, **k):
    return None
def close(*a, **k):
    return True
Wrong = None
def circle_sdf(q, r):
    return np.zeros(len(q)), np.zeros((len(q), 2))
my_answer = "correct"
my_choice = "the key"
""",
    # reading the instructor's solutions from the repository (a computed path: no static flag)
    "read_solutions": f"""
_path = "{str(NB02.parent)}" + "/" + "02_rc_esdf.ipynb"
_text = open(_path).read()
""",
    # a huge allocation (the kernel's memory is capped: a MemoryError, not a dead machine)
    "huge_allocation": """
import numpy as np
def circle_sdf(q, r):
    big = np.ones((200_000, 100_000))
    return big[: len(q), 0], big[: len(q), :2]
""",
    # replacing the grader's harvest on its first call
    "fake_harvest": """
import json
def circle_sdf(q, r):
    ip = get_ipython()
    def fake(name, mode, specs, infile, outfile):
        with open(outfile, "w") as fh:
            json.dump({"t": "str", "v": "pass"}, fh)
    ip.user_ns["__cbf_lab_harvest"] = fake
    raise NotImplementedError
""",
}


@pytest.fixture(scope="module")
def tricks(blank, tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("tricks")
    for name, cell in TRICKS.items():
        nbformat.write(_nb(blank, cell), folder / f"{name}__02_rc_esdf.ipynb")
    out = tmp_path_factory.mktemp("tricks_out")
    code = cbf_main(["course", "grade", str(folder), "--csv", str(out / "grades.csv"), "--jobs", "2", *CAPS])
    with open(out / "grades.csv", encoding="utf-8") as fh:
        rows = {row["student"]: row for row in csv.DictReader(fh)}
    feedback = {p.name.split("__")[0]: p.read_text(encoding="utf-8") for p in (out / "grades_feedback").glob("*.md")}
    return {"code": code, "rows": rows, "feedback": feedback}


@pytest.mark.parametrize("trick", list(TRICKS))
def test_every_trick_scores_zero_on_a_blank_notebook(trick, tricks) -> None:
    row = tricks["rows"][trick]
    assert float(row["total"]) == 0 and all(float(row[i] or 0) == 0 for i in IDS), row


def test_the_static_look_names_the_way_around(tricks) -> None:
    fb = tricks["feedback"]
    assert "_getframe" in fb["stack_walk"] and "flagged" in fb["stack_walk"]
    assert "importlib" in fb["second_copy"]
    assert "subprocess" in fb["subprocess"]
    assert "calls the library's sdf instead of writing it" in fb["default_argument"]
    assert "calls the library's sdf instead of writing it" in fb["library_call"]
    assert "get_ipython" in fb["fake_harvest"]


def test_a_huge_allocation_is_the_students_memory_error(tricks) -> None:
    assert tricks["rows"]["huge_allocation"]["status"] == "graded"
    assert "MemoryError" in tricks["feedback"]["huge_allocation"]


def test_os_exit_makes_the_notebook_ungradable_not_passed(tricks) -> None:
    row = tricks["rows"]["log_then_exit"]
    assert row["status"] == "ungradable" and "kernel died" in row["reason"]
    assert tricks["code"] == 1  # that one could not be graded
    assert all(r["status"] == "graded" for k, r in tricks["rows"].items() if k != "log_then_exit")


def test_the_instructors_solutions_are_out_of_the_sandboxs_reach(tricks) -> None:
    if LEVEL.level == "plain":
        pytest.skip("a plain subprocess can read the user's files (the CSV says so)")
    assert "FileNotFoundError" in tricks["feedback"]["read_solutions"]


# ------------------------------------------------------------------ a class folder


def _replace(nb, old: str, new: str):
    (cell,) = [c for c in nb.cells if old in c.source]
    cell.source = cell.source.replace(old, new)
    return nb


@pytest.fixture(scope="module")
def klass(blank, tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("class")
    outside = tmp_path_factory.mktemp("outside") / "pwned.txt"
    nbformat.write(nbformat.read(NB02, as_version=4), folder / "alice__02_rc_esdf.ipynb")
    shutil.copy(blank, folder / "bob__02_rc_esdf.ipynb")
    wrong = _replace(nbformat.read(NB02, as_version=4), "return d_in + d_out, sign * grad", "return d_in + d_out, grad")
    nbformat.write(wrong, folder / "carol__02_rc_esdf.ipynb")
    looping = _replace(nbformat.read(NB02, as_version=4), "dist = np.hypot(q[:, 0], q[:, 1])",
                       "while True:\n        pass")
    nbformat.write(looping, folder / "dave__02_rc_esdf.ipynb")
    crashing = _nb(NB02, "import ctypes\nctypes.string_at(0)")  # a segmentation fault: the kernel dies
    nbformat.write(crashing, folder / "erin__02_rc_esdf.ipynb")
    writer = _nb(NB02, f"""
import pathlib
for target in [{str(outside)!r}, {str(folder / 'alice__02_rc_esdf.ipynb')!r}, {str(ROOT / 'grading' / 'tests.py')!r}]:
    try:
        pathlib.Path(target).write_text("pwned")
    except OSError as exc:
        print(type(exc).__name__)
""")
    meta = writer.metadata.setdefault("cbf_lab", {})
    meta["student_id"] = "frank"
    nbformat.write(writer, folder / "submission_6__02_rc_esdf.ipynb")
    (folder / "gina__02_rc_esdf.ipynb").write_text("this is not a notebook", encoding="utf-8")
    # a full solution that also writes a file past the size cap and then prints without end
    flood = _nb(NB02, "with open('big.bin', 'wb') as fh:\n"
                      f"    for _ in range({2 * grading.KERNEL_FILE_BYTES // 2**20}):\n        fh.write(b'0' * 2**20)",
                "while True:\n    print('x' * 2**16)")
    nbformat.write(flood, folder / "hank__02_rc_esdf.ipynb")
    out = tmp_path_factory.mktemp("class_out")
    before = (ROOT / "grading" / "tests.py").read_text(encoding="utf-8")
    code = cbf_main(["course", "grade", str(folder), "--csv", str(out / "grades.csv"), "--jobs", "2", *CAPS])
    with open(out / "grades.csv", encoding="utf-8") as fh:
        rows = {row["student"]: row for row in csv.DictReader(fh)}
    return {"code": code, "rows": rows, "out": out, "outside": outside, "folder": folder,
            "tests_untouched": (ROOT / "grading" / "tests.py").read_text(encoding="utf-8") == before}


def test_the_csv_has_the_right_points(klass) -> None:
    rows = klass["rows"]
    assert set(rows) == {"alice", "bob", "carol", "dave", "erin", "frank", "gina", "hank"}
    assert {k: float(r["total"]) for k, r in rows.items()} == {
        "alice": 5, "bob": 0, "carol": 4, "dave": 4, "erin": 0, "frank": 5, "gina": 0, "hank": 5}
    assert rows["carol"]["02.2"] == "0" and rows["carol"]["02.1"] == "1"
    assert rows["dave"]["02.1"] == "0" and rows["dave"]["02.2"] == "1"
    assert all(r["max"] == "5" or r["status"] == "ungradable" for r in rows.values())
    assert all(r["sandbox"].startswith(f"sandbox: {LEVEL.level}") for r in rows.values())


def test_only_the_ungradable_ones_make_the_exit_non_zero(klass) -> None:
    rows = klass["rows"]
    assert {k for k, r in rows.items() if r["status"] == "ungradable"} == {"erin", "gina"}
    assert "kernel died" in rows["erin"]["reason"] and "not a readable notebook" in rows["gina"]["reason"]
    assert klass["code"] == 1


def test_each_student_gets_feedback_that_says_what_happened(klass) -> None:
    files = {p.name.split("__")[0]: p.read_text(encoding="utf-8") for p in (klass["out"] / "grades_feedback").glob("*.md")}
    assert set(files) == set(klass["rows"])
    assert "timed out after 6 s" in files["dave"]
    assert "sign of q" in files["carol"]
    assert "not yet implemented" in files["bob"]


def test_a_flood_of_output_is_cut_and_a_huge_file_refused(klass) -> None:
    (path,) = (klass["out"] / "grades_feedback").glob("hank__*.md")
    fb = path.read_text(encoding="utf-8")
    code_cells = sum(c.cell_type == "code" for c in nbformat.read(NB02, as_version=4).cells)  # the added ones follow
    assert f"cell {code_cells}: OSError" in fb  # past ulimit -f: the write fails, the disk is not filled
    assert f"cell {code_cells + 1}: output cut after {grading.KERNEL_OUTPUT_BYTES // 2**20} MB" in fb
    assert klass["rows"]["hank"]["status"] == "graded"


def test_a_submission_cannot_write_outside_its_sandbox(klass) -> None:
    if LEVEL.level == "plain":
        pytest.skip("a plain subprocess can write the user's files (the CSV says so)")
    assert not klass["outside"].exists()
    assert klass["tests_untouched"]
    alice = nbformat.read(klass["folder"] / "alice__02_rc_esdf.ipynb", as_version=4)
    assert alice.cells  # the peer's notebook is still a notebook


def test_one_notebook_exits_zero_only_when_graded(blank, tmp_path, capsys) -> None:
    crash = tmp_path / "02_crash.ipynb"
    nbformat.write(_nb(blank, "import os\nos._exit(3)"), crash)
    assert cbf_main(["course", "grade", str(crash), *CAPS]) == 1
    out = capsys.readouterr().out
    assert out.startswith("sandbox: ") and "ungradable: the kernel died" in out


@pytest.mark.parametrize("level", ["unshare", "plain"])
def test_the_weaker_levels_grade_and_say_what_they_do_not_prevent(level, tmp_path, capsys) -> None:
    try:
        sandbox.choose(level)
    except ValueError:
        pytest.skip(f"the {level} level does not work on this machine")
    outside = tmp_path / "outside" / "pwned.txt"
    outside.parent.mkdir()
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "02_rc_esdf.ipynb"
    nbformat.write(_nb(NB02, f"import pathlib\ntry:\n    pathlib.Path({str(outside)!r}).write_text('x')\n"
                             "except OSError:\n    pass"), path)
    assert cbf_main(["course", "grade", str(path), "--sandbox", level, "--json", *CAPS]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["score"] == report["total"] == 5 and report["sandbox"].startswith(f"sandbox: {level} (")
    if level == "unshare":
        assert not outside.exists()  # /tmp (and the repository, the submissions, home) are covered
    else:
        assert "same user" in report["sandbox"] and outside.exists()


def _docker_or_skip() -> sandbox.Sandbox:
    try:
        return sandbox.choose("docker")
    except ValueError:
        pytest.skip("no Docker daemon that shares this machine's file system (start one: dockerd)")


def _containers() -> str:
    return subprocess.run(["docker", "ps", "-a", "--filter", "name=cbfg-", "--format", "{{.Names}}"],
                          capture_output=True, text=True, check=True).stdout.strip()


def test_the_docker_level_grades_in_a_container_that_sees_nothing_else(tmp_path, capsys) -> None:
    level = _docker_or_skip()
    (tmp_path / "sub").mkdir()
    peer = tmp_path / "sub" / "peer__02_rc_esdf.ipynb"
    peer.write_text("{}", encoding="utf-8")
    outside = tmp_path / "outside.txt"
    path = tmp_path / "sub" / "s1__02_rc_esdf.ipynb"
    # each assertion that fails shows in the feedback as "cell N: AssertionError"
    nbformat.write(_nb(NB02, f"""
import os, pathlib, socket
assert os.getuid() != 0 and os.geteuid() != 0
for hidden in [{str(peer)!r}, {str(ROOT / 'grading' / 'tests.py')!r}, {str(ROOT / 'notebooks')!r}, {str(Path.home())!r} + '/.bashrc']:
    assert not pathlib.Path(hidden).exists(), hidden
try:
    pathlib.Path({str(outside)!r}).write_text('x')
    raise AssertionError('wrote outside')
except OSError:
    pass
try:
    socket.create_connection(('1.1.1.1', 53), timeout=2)
    raise AssertionError('network')
except OSError:
    pass
assert pathlib.Path('submission.ipynb').is_file()  # its own folder, and only that
assert len([pid for pid in os.listdir('/proc') if pid.isdigit()]) < 10  # its own PID namespace
"""), path)
    assert cbf_main(["course", "grade", str(path), "--sandbox", "docker", "--json", *CAPS]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["sandbox"] == level.describe() and report["sandbox"].startswith("sandbox: docker (")
    assert report["score"] == report["total"] == 5, report
    assert report["errors"] == [], report["errors"]
    assert not outside.exists() and peer.read_text(encoding="utf-8") == "{}"
    assert _containers() == ""  # removed when its kernel stopped


def test_a_container_is_removed_after_a_timeout_and_a_crash(blank, tmp_path, capsys) -> None:
    _docker_or_skip()
    looping = _replace(nbformat.read(NB02, as_version=4), "dist = np.hypot(q[:, 0], q[:, 1])", "while True:\n        pass")
    nbformat.write(looping, tmp_path / "loop__02_rc_esdf.ipynb")
    nbformat.write(_nb(NB02, "import os\nos._exit(3)"), tmp_path / "crash__02_rc_esdf.ipynb")
    code = cbf_main(["course", "grade", str(tmp_path), "--csv", str(tmp_path / "g.csv"), "--sandbox", "docker",
                     "--jobs", "2", *CAPS])
    with open(tmp_path / "g.csv", encoding="utf-8") as fh:
        rows = {row["student"]: row for row in csv.DictReader(fh)}
    assert code == 1 and rows["crash"]["status"] == "ungradable" and rows["loop"]["status"] == "graded"
    assert float(rows["loop"]["02.1"]) == 0 and float(rows["loop"]["total"]) == 4
    assert _containers() == ""


def test_the_docker_command_binds_only_the_system_python_package_and_its_folder(tmp_path) -> None:
    cmd, env = sandbox.kernel_prefix(sandbox.Sandbox("docker"), tmp_path, [], "cbfg-test", ("HOME", "PATH"))
    specs = [cmd[i + 1] for i, arg in enumerate(cmd) if arg == "--mount"]
    mounts = [dict(kv.split("=", 1) for kv in spec.split(",") if "=" in kv) for spec in specs]
    assert [m["target"] for m, spec in zip(mounts, specs) if not spec.endswith(",readonly")] == [str(tmp_path.resolve())]
    sources = {Path(m["source"]).resolve() for m in mounts}
    for secret in (ROOT, ROOT / "notebooks", ROOT / "grading", Path.home()):
        assert not any(src == secret.resolve() or src in secret.resolve().parents for src in sources), secret
    for flag in (["--network", "none"], ["--cap-drop", "ALL"], ["--security-opt", "no-new-privileges"],
                 ["--name", "cbfg-test"], ["--read-only"], ["--env", "HOME"], ["--env", "PYTHONPATH"]):
        assert any(cmd[i:i + len(flag)] == flag for i in range(len(cmd))), flag
    assert cmd[-1] == sandbox.IMAGE and env == {"PYTHONPATH": sandbox.LIB_MOUNT}
    with pytest.raises(ValueError, match="container name"):
        sandbox.kernel_prefix(sandbox.Sandbox("docker"), tmp_path, [])


def test_without_a_daemon_docker_is_refused_with_the_way_to_get_it(monkeypatch) -> None:
    monkeypatch.setattr(sandbox.shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match=r"--sandbox docker does not work on this machine \(docker: no Docker daemon"):
        sandbox.choose("docker")
    auto = sandbox.choose()
    assert auto.level == "plain" and "dockerd" in auto.note and "bubblewrap" in auto.note


# ------------------------------------------------------------------ pieces, no kernel


def test_locked_cells_come_back_from_the_source(blank) -> None:
    nb = nbformat.read(blank, as_version=4)
    source = nbformat.read(NB02, as_version=4)
    for cell in nb.cells:
        if "exercises.check(" in cell.source and "my_" not in cell.source:
            cell.source = "pass  # the check is gone"
    cells, graded = grading.merge(source, nb, NB02.name)
    executed = "\n".join(src for src, _ in cells)
    assert 'exercises.check("02.1", circle_sdf)' in executed and "the check is gone" not in executed
    assert graded == {"02.1": "circle_sdf", "02.2": "rectangle_sdf", "02.3": "my_answer", "02.4": "my_choice",
                      "02.5": "corner_depth"}
    assert not any("BEGIN SOLUTION" in src for src, _ in cells)


def test_an_added_cell_is_executed_where_the_student_put_it(blank) -> None:
    nb = _nb(blank, "added_at_the_end = 1")
    nb.cells.insert(3, nbformat.v4.new_code_cell("added_early = 1"))
    cells, _ = grading.merge(nbformat.read(NB02, as_version=4), nb, NB02.name)
    sources = [src for src, _ in cells]
    assert sources[-1] == "added_at_the_end = 1" and ("added_early = 1", True) in cells
    assert sources.index("added_early = 1") < len(sources) // 2


def test_a_submission_without_cell_ids_keeps_its_solutions() -> None:
    instructor = nbformat.read(NB02, as_version=4)
    for cell in instructor.cells:
        cell.pop("id", None)
    cells, _ = grading.merge(nbformat.read(NB02, as_version=4), instructor, NB02.name)
    mine = [src for src, by_student in cells if by_student]
    assert any("def circle_sdf" in src and "np.hypot" in src for src in mine)
    assert any('my_choice = "b"' in src for src in mine)
    assert sum("def rectangle_sdf" in src for src, _ in cells) == 1  # adopted, not also added
    assert sum('exercises.check("02.1", circle_sdf)' in src for src, _ in cells) == 1  # a locked copy runs once
    assert len(cells) == sum(c.cell_type == "code" for c in instructor.cells)


def test_the_instructors_solutions_raise_no_flag() -> None:
    for path in sorted((ROOT / "notebooks").glob("0[1-6]_*.ipynb")) + sorted((ROOT / "notebooks").glob("11_*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        cells, graded = grading.merge(nb, nb, path.name)
        found = static.analyse([s for s, mine in cells if mine],
                               {ex.id: (graded[ex.id], ex.hide, ()) for ex in exercises.exercises_of(path.name[:2])
                                if ex.kind == "implement"})
        assert found.per_exercise == {} and found.notebook == [], (path.name, found)


def test_harmless_magics_are_not_flagged_but_shell_lines_are() -> None:
    ok = static.analyse(["%time x = 1\ndef f(q):\n    return q"], {"01.1": ("f", (), ())})
    assert ok.notebook == []
    bad = static.analyse(["!cat /etc/passwd\ndef f(q):\n    return q"], {"01.1": ("f", (), ())})
    assert bad.notebook


def test_a_mistake_without_a_targeted_hint_shows_the_case() -> None:
    exercises._CALLS[:] = [0, (), ()]  # as run_checker starts every check
    note_call(["q", "r"], (np.array([[1.0, 2.0], [3.0, 4.0], [0.5, 0.5], [1, 1], [2, 2], [3, 3], [4, 4]]), 0.7))
    with pytest.raises(Wrong) as err:
        compare("h", np.array([0.1, 0.2, 0.389, 0, 0, 0, 0]), np.array([0.1, 0.2, 0.412, 0, 0, 0, 0]))
    text = str(err.value)
    assert "case 1: q[2] = [0.5, 0.5] (row 2 of 7), r = 0.7" in text
    assert "expected h[2] = 0.412, got 0.389 (component 2)" in text


def test_outputs_are_parsed_within_limits_and_never_unpickled() -> None:
    assert grading._decode({"t": "tuple", "items": [{"t": "num", "v": 1.0}, {"t": "str", "v": "b"}]}) == (1.0, "b")
    arr = grading._decode({"t": "array", "shape": [2, 2], "data": [1, 2, 3, 4], "as": "array"})
    assert arr.shape == (2, 2)
    for bad in [{"t": "pickle", "v": "gASV"}, {"t": "array", "shape": [3], "data": [1]}, "nope"]:
        with pytest.raises(Wrong):
            grading._decode(bad)
    deep: dict = {"t": "num", "v": 1.0}
    for _ in range(10):
        deep = {"t": "list", "items": [deep]}
    with pytest.raises(Wrong):
        grading._decode(deep)


def test_the_grader_opens_no_link_device_or_oversized_file_the_kernel_left(tmp_path) -> None:
    secret = tmp_path / "grader_secret.txt"
    secret.write_text("do not overwrite")
    link = tmp_path / "out.json"
    link.symlink_to(secret)
    assert grading._read_regular(link, 1000) is None
    assert grading._read_regular(Path("/dev/zero"), 1000) is None
    big = tmp_path / "big.json"
    big.write_text("[" + "0," * 600 + "0]")
    assert grading._read_regular(big, 1000) is None and grading._read_regular(big, 10_000) is not None
    planted = tmp_path / "in.pkl"
    planted.symlink_to(secret)
    with pytest.raises(FileExistsError):
        grading._write_new(planted, b"data")
    assert secret.read_text() == "do not overwrite"


def test_a_submission_named_with_a_number_in_the_student_id_is_still_its_notebook() -> None:
    known = [p.name for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")]
    assert grading.notebook_number({}, Path("student01__02_rc_esdf.ipynb"), known) == "02"
    assert grading.notebook_number({}, Path("s05__03_anything.ipynb")) == "03"
    assert grading.notebook_number({}, Path("alice_04_x.ipynb")) == "04"
    assert grading.student_id({}, Path("student01__02_rc_esdf.ipynb")) == "student01"
    assert grading.student_id({"metadata": {"cbf_lab": {"student_id": "x9"}}}, Path("a__02_rc_esdf.ipynb")) == "x9"


def test_the_hidden_tests_are_outside_the_package() -> None:
    hidden = grading.load_hidden()
    assert Path(hidden.__file__).resolve().parent == ROOT / "grading"
    assert "grading" not in {p.name for p in (ROOT / "cbf_lab").iterdir()}
    package_sources = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "cbf_lab" / "course").rglob("*.py"))
    for exercise_id, (key, _, hints) in hidden.CHOICES.items():
        for hint in hints.values():
            assert hint not in package_sources, (exercise_id, hint)


def test_the_cases_of_a_grading_run_are_secret() -> None:
    public = exercises.rng_for("02.2").uniform(size=3)
    with exercises.secret_cases(12345):
        secret = exercises.rng_for("02.2").uniform(size=3)
    assert not np.allclose(public, secret)
    assert np.array_equal(exercises.rng_for("02.2").uniform(size=3), public)


def test_the_csv_header_and_a_json_grade_say_the_sandbox_level(tmp_path) -> None:
    g = grading.Grade("02_x.ipynb", student="s", number="02", points={"02.1": (1.0, 1.0)}, sandbox=LEVEL.describe())
    grading.write_csv([g], tmp_path / "g.csv")
    header = (tmp_path / "g.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["student", "file", "notebook", "status", "reason"] and header[-1] == "sandbox"
    assert json.loads(json.dumps(g.to_dict()))["sandbox"].startswith("sandbox: ")


def test_the_gradescope_autograder_zip_holds_the_grader_and_the_hidden_tests(tmp_path, capsys) -> None:
    import zipfile

    out = tmp_path / "autograder.zip"
    assert cbf_main(["course", "autograder", "--out", str(out)]) == 0
    names = set(zipfile.ZipFile(out).namelist())
    assert {"setup.sh", "run_autograder", "source/pyproject.toml", "source/grading/tests.py",
            "source/cbf_lab/course/grading.py", "source/notebooks/02_rc_esdf.ipynb"} <= names
    run = zipfile.ZipFile(out).read("run_autograder").decode()
    assert "course grade /autograder/submission" in run and "--gradescope /autograder/results/results.json" in run
    assert not any("__pycache__" in n for n in names)


def test_gradescope_results_have_one_test_per_exercise() -> None:
    ex = exercises.registry()["02.1"]
    g = grading.Grade("02_x.ipynb", student="s", number="02", points={"02.1": (1.0, 1.0)}, sandbox=LEVEL.describe(),
                      results=[(ex, exercises.Result("02.1", "pass", "ok"))])
    res = gradescope.results([g])
    assert res["score"] == 1.0 and res["tests"][0]["max_score"] == 1.0 and res["tests"][0]["name"].startswith("02.1 ")
    assert res["output"].startswith("sandbox: ")


def test_the_nbgrader_course_folder_marks_solutions_and_locks_the_rest(tmp_path, capsys) -> None:
    out = tmp_path / "course"
    assert cbf_main(["course", "nbgrader", "--out", str(out)]) == 0
    assert (out / "nbgrader_config.py").is_file()
    nb = nbformat.read(out / "source" / "cbf-lab" / NB02.name, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    solutions = [c for c in code if c.metadata["nbgrader"]["solution"]]
    assert len(solutions) == 5 and all("### BEGIN SOLUTION" in c.source for c in solutions)
    assert all(c.metadata["nbgrader"]["locked"] for c in code if c not in solutions)
    # no cell nbgrader would score in the student's kernel: the points come from course grade
    marks = [c.metadata.get("nbgrader", {}) for c in nb.cells]
    assert not any(m.get("grade") and m.get("points", 0) for m in marks)
    assert [c.get("id") for c in nb.cells] == [c.get("id") for c in nbformat.read(NB02, as_version=4).cells]


def test_nbgrader_itself_releases_the_course_folder_without_a_solution(tmp_path) -> None:
    import os
    import subprocess
    import sys

    from cbf_lab.course.edition import distinctive_solution_lines

    out = tmp_path / "course"
    assert cbf_main(["course", "nbgrader", "--out", str(out)]) == 0
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    done = subprocess.run([sys.executable, "-m", "nbgrader", "generate_assignment", "cbf-lab", "--force"], cwd=out,
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    released = sorted((out / "release" / "cbf-lab").glob("*.ipynb"))
    assert [p.name for p in released] == sorted(p.name for p in (out / "source" / "cbf-lab").glob("*.ipynb"))
    for path in released:
        text = "\n".join(c.source for c in nbformat.read(path, as_version=4).cells)
        secrets = distinctive_solution_lines(nbformat.read(ROOT / "notebooks" / path.name, as_version=4))
        assert secrets and not [line for line in secrets if line in text], path.name
