"""Grade submissions with a verdict the student's kernel cannot write (the steps: docs/teaching.md, "Grading").

For each submitted notebook the grader (this process, trusted) restores every locked cell from the
source notebook by cell id (:func:`merge`); runs only that notebook in a fresh temporary directory in a
sandboxed kernel (:mod:`cbf_lab.course.sandbox`) with a time cap per cell and per notebook; then runs
each exercise's public checker *in its own process* on cases drawn with a secret seed, sending each
call of the student's function to the kernel, which returns only its outputs as JSON (:data:`HARVESTER`,
parsed by :func:`_decode` within strict limits, never unpickled). The expected values never enter the
kernel; each exercise has its own time cap. The static look (:mod:`cbf_lab.course.static`) sets a graded
function that uses the library's implementation, or a way around the look, to 0, and ``grading/tests.py``
(hidden tests, outside the package) decides the points. :func:`grade_folder` grades a folder in parallel
into a CSV and one feedback file per student.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import pickle
import queue
import re
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cbf_lab.course import edition, static
from cbf_lab.course.exercises import (GRADING_ENV, CourseError, Exercise, Result, Wrong, exercises_of, note_call,
                                      run_checker, secret_cases)
from cbf_lab.course.sandbox import Sandbox, choose, give, kernel_prefix, release, stage_package

#: Default time caps, seconds: per cell of the notebook, per exercise (all its calls), per notebook.
CELL_TIMEOUT = 60.0
EXERCISE_TIMEOUT = 30.0
NOTEBOOK_TIMEOUT = 600.0
#: The largest submission read, and the largest output of one call parsed, in bytes.
MAX_NOTEBOOK_BYTES = 50 * 2**20
MAX_OUTPUT_BYTES = 32 * 2**20
MAX_OUTPUT_DEPTH = 6
#: Address space of a kernel (ulimit -v), bytes: numpy, matplotlib and the library need about 1 GB.
KERNEL_MEMORY_BYTES = 4 * 2**30
#: The largest file a kernel may write (ulimit -f), and the most output (printed text, figures,
#: tracebacks) the grader reads from one kernel before it cuts it off, bytes.
KERNEL_FILE_BYTES = 64 * 2**20
KERNEL_OUTPUT_BYTES = 16 * 2**20

ROOT = Path(__file__).resolve().parent.parent.parent
_CHECK = re.compile(r"""exercises\.check\(\s*["'](\d\d\.\d+)["']\s*,\s*([A-Za-z_]\w*)\s*\)""")


class Ungradable(Exception):
    """The submission cannot be graded (not a notebook, the kernel died in a cell, ...)."""


class TimedOut(BaseException):
    """A harvested call ran past its exercise's cap (a BaseException: no checker swallows it)."""


class KernelDied(BaseException):
    """The kernel died while the student's code ran."""


class OutputFlood(BaseException):
    """The kernel sent more than :data:`KERNEL_OUTPUT_BYTES` of output: it is stopped, the output cut."""


def _cut_note() -> str:
    return f"output cut after {KERNEL_OUTPUT_BYTES // 2**20} MB (print less)"


# --------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------


@dataclass
class Grade:
    """The grade of one submission.

    Attributes
    ----------
    notebook : str
        File name.
    student : str
        Student id (notebook metadata ``cbf_lab.student_id``, else the file name, see INSTRUCTOR.md).
    number : str
        Which notebook (``"02"``), "" if unknown.
    results : list of (Exercise, Result)
        One entry per exercise of the notebook, in order.
    points : dict
        Exercise id -> (points scored, points possible).
    problem : str
        Why the submission could not be graded ("" when it was).
    errors : list of str
        The cells that raised, as "cell N: ErrorName" (the run goes on after them).
    sandbox : str
        The sandbox level and what it does not prevent.
    seconds : float
        Wall time of the grading.
    """

    notebook: str
    student: str = ""
    number: str = ""
    results: list[tuple[Exercise, Result]] = field(default_factory=list)
    points: dict[str, tuple[float, float]] = field(default_factory=dict)
    problem: str = ""
    errors: list[str] = field(default_factory=list)
    sandbox: str = ""
    seconds: float = 0.0

    @property
    def graded(self) -> bool:
        return not self.problem

    @property
    def score(self) -> float:
        return sum(p for p, _ in self.points.values())

    @property
    def total(self) -> float:
        return sum(m for _, m in self.points.values())

    def _rows(self) -> list[tuple[Exercise, Result, str]]:
        return [(ex, r, "/".join(_num(x) for x in self.points.get(ex.id, (0.0, 0.0)))) for ex, r in self.results]

    def lines(self) -> list[str]:
        """One line per exercise, then ``score: X/Y`` (or ``ungradable: reason``)."""
        out = [f"{ex.id}  pass  {pts}  {ex.title}" if r.passed else
               f"{ex.id}  FAIL  {pts}  {ex.title} -- {r.message}" if r.status == "fail" else
               f"{ex.id}  FAIL  {pts}  {r.status_text}: {r.message}" for ex, r, pts in self._rows()]
        if self.errors:
            out.append(f"note: {len(self.errors)} cell(s) raised an error, timed out or had their output cut: "
                       f"{', '.join(self.errors)}")
        if self.problem:
            out.append(f"ungradable: {self.problem}")
        return out + [f"score: {_num(self.score)}/{_num(self.total)}"]

    def feedback(self) -> str:
        """The student's feedback file (markdown)."""
        lines = [f"# Feedback: notebook {self.number or '?'} ({self.notebook})", "",
                 f"- student: {self.student}", f"- {self.sandbox}" if self.sandbox else "",
                 f"- status: {'graded' if self.graded else 'ungradable: ' + self.problem}",
                 f"- score: {_num(self.score)}/{_num(self.total)}", "",
                 "| exercise | result | points | feedback |", "|---|---|---|---|"]
        lines += [f"| {ex.id} {ex.title} | {r.status_text} | {pts} | {_table_cell(r.message)} |"
                  for ex, r, pts in self._rows()]
        if self.errors:
            lines += ["", "Cells that raised an error, timed out or had their output cut: " + ", ".join(self.errors)]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        """JSON-ready: notebook, student, score, total, status, problem and per exercise id/status/points/message."""
        return {
            "notebook": self.notebook, "student": self.student, "number": self.number, "score": self.score,
            "total": self.total, "graded": self.graded, "problem": self.problem, "errors": list(self.errors),
            "sandbox": self.sandbox, "seconds": round(self.seconds, 2),
            "exercises": [{"id": ex.id, "title": ex.title, "kind": ex.kind, "status": r.status, "passed": r.passed,
                           "status_text": r.status_text, "points": self.points.get(ex.id, (0.0, 0.0))[0],
                           "max_points": self.points.get(ex.id, (0.0, 0.0))[1], "message": r.message}
                          for ex, r in self.results],
        }


def _num(x: float) -> str:
    return f"{x:g}"


def _table_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


# --------------------------------------------------------------------------------------
# the hidden tests, the source notebook, the submission
# --------------------------------------------------------------------------------------


def default_tests_dir() -> Path:
    return ROOT / "grading"


def default_source_dir() -> Path:
    return ROOT / "notebooks"


def load_hidden(tests: Path | None = None) -> Any:
    """The hidden tests module (``grading/tests.py``), imported in this process only."""
    import importlib.util

    path = Path(tests or default_tests_dir()) / "tests.py"
    if not path.is_file():
        raise CourseError(f"{path}: the hidden tests are not there (a clone has them in grading/; pass --tests DIR)")
    spec = importlib.util.spec_from_file_location("cbf_lab_hidden_tests", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def notebook_number(nb: dict, path: Path, known: list[str] = ()) -> str:
    """The notebook's two-digit number: its metadata (student edition), else its file name.

    In the file name, a source notebook's name wins (``s01__02_rc_esdf.ipynb`` is 02, not 01),
    then the part after the student id (``id__``), then the last ``NN_`` in the name.
    """
    meta = (nb.get("metadata") or {}).get("cbf_lab") or {}
    if re.fullmatch(r"\d\d", str(meta.get("notebook", ""))):
        return str(meta["notebook"])
    for stem in known:
        if Path(stem).stem in path.name:
            return Path(stem).name[:2]
    tail = path.name.split("__")[-1]
    matches = re.findall(r"(?:^|[^0-9])(\d\d)_", tail)
    if matches:
        return matches[0] if "__" in path.name else matches[-1]
    raise CourseError(f"{path}: cannot tell which notebook this is (no cbf_lab metadata, no NN_ in the name)")


def student_id(nb: dict | None, path: Path) -> str:
    """``cbf_lab.student_id`` of the metadata, else the file name before ``__``, else the file's stem."""
    meta = ((nb or {}).get("metadata") or {}).get("cbf_lab") or {}
    sid = str(meta.get("student_id", "")).strip()
    if sid:
        return sid
    return path.name.split("__")[0] if "__" in path.name else path.stem


def _is_student_cell(release_cell: Any) -> bool:
    """A solution cell of the release (nbgrader's metadata): the student's to write; the others are locked."""
    return bool(((release_cell.get("metadata") or {}).get("nbgrader") or {}).get("solution"))


def _anchor(source: str) -> str:
    """What identifies a solution cell without its id: its first ``def name(``, else its check call."""
    match = re.search(r"^def [A-Za-z_]\w*\(", source, re.MULTILINE) or _CHECK.search(source)
    return match.group(0) if match else ""


def merge(source_nb: Any, submitted: Any, name: str) -> tuple[list[tuple[str, bool]], dict[str, str]]:
    """The code cells to execute: the source's locked cells, the student's solution and added cells.

    Returns
    -------
    cells : list of (source, written by the student)
    graded : dict
        exercise id -> the name its check cell passes (the graded function or answer variable).
    """
    release = edition.student_notebook(source_nb, name)
    theirs = {c.get("id"): c for c in submitted.get("cells", []) if c.get("cell_type") == "code" and c.get("id")}
    known = {c.get("id") for c in release["cells"]}
    # A solution cell whose id was lost (an editor that drops ids) is found by its anchor: the
    # def line of its stub, or its check call.
    mine_cells = [c for c in submitted.get("cells", []) if c.get("cell_type") == "code" and c.get("id") not in known]
    adopted: set[int] = set()
    for cell in release["cells"]:
        if cell["cell_type"] != "code" or not _is_student_cell(cell) or cell.get("id") in theirs:
            continue
        anchor = _anchor(edition.cell_source(cell))
        hits = [c for c in mine_cells if anchor and anchor in edition.cell_source(c)]
        if hits:
            theirs[cell.get("id")] = hits[-1]
            adopted.add(id(hits[-1]))
            mine_cells = [c for c in mine_cells if c is not hits[-1]]
    locked = {edition.cell_source(c).strip() for c in release["cells"]
              if c["cell_type"] == "code" and not _is_student_cell(c)}
    adopted |= {id(c) for c in mine_cells if edition.cell_source(c).strip() in locked}  # a locked cell's copy runs once
    added_after: dict[str | None, list[str]] = {}
    previous = None
    for cell in submitted.get("cells", []):
        cid = cell.get("id")
        if cid in known:
            previous = cid
        elif cell.get("cell_type") == "code" and id(cell) not in adopted:
            added_after.setdefault(previous, []).append(edition.cell_source(cell))
    cells: list[tuple[str, bool]] = [(src, True) for src in added_after.get(None, [])]
    graded: dict[str, str] = {}
    for cell in release["cells"]:
        if cell["cell_type"] == "code":
            for ex_id, var in _CHECK.findall(edition.cell_source(cell)):
                graded[ex_id] = var
            if _is_student_cell(cell):
                mine = theirs.get(cell.get("id"))
                cells.append((edition.cell_source(mine) if mine is not None else edition.cell_source(cell), True))
            else:
                cells.append((edition.cell_source(cell), False))
        cells += [(src, True) for src in added_after.get(cell.get("id"), [])]
    return cells, graded


# --------------------------------------------------------------------------------------
# the kernel
# --------------------------------------------------------------------------------------

#: Defined in the kernel after the notebook ran: calls one function (or reads one variable) and
#: writes only its outputs, as JSON, into the sandbox. The student can redefine it: that changes
#: only what the student's outputs are, never how the grader judges them.
HARVESTER = r'''
def __cbf_lab_harvest(name, mode, specs, infile, outfile):
    import contextlib, io, json, math, pickle
    import numpy as _np
    def enc(v, depth=0):
        if depth > 6:
            return {"t": "other", "type": "too deeply nested"}
        if v is None:
            return {"t": "none"}
        if isinstance(v, (bool, _np.bool_)):
            return {"t": "num", "v": float(v)}
        if isinstance(v, (int, float, _np.integer, _np.floating)):
            return {"t": "num", "v": float(v)}
        if isinstance(v, str):
            return {"t": "str", "v": v[:2000]}
        if isinstance(v, (tuple, list)) and not (len(v) and all(isinstance(x, (int, float)) for x in v)):
            return {"t": "tuple" if isinstance(v, tuple) else "list", "items": [enc(x, depth + 1) for x in v[:64]]}
        try:
            a = _np.asarray(v, dtype=float)
        except Exception:
            return {"t": "other", "type": type(v).__name__}
        return {"t": "array", "shape": list(a.shape), "data": a.ravel().tolist(),
                "as": "list" if isinstance(v, list) else ("tuple" if isinstance(v, tuple) else "array")}
    ns = get_ipython().user_ns
    if name not in ns:
        out = {"t": "missing"}
    elif mode == "value":
        out = enc(ns[name])
    else:
        fn = ns[name]
        with open(infile, "rb") as fh:
            args = pickle.load(fh)
        try:
            from cbf_lab.course.exercises import hidden
            class Sink(io.TextIOBase):  # what the function prints is dropped, whatever its size
                def write(self, text):
                    return len(text)
            sink = Sink()
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                with hidden(specs, [getattr(fn, "__globals__", {})]):
                    value = fn(*args)
            out = enc(value)
        except BaseException as exc:
            text = str(exc).splitlines()[0][:300] if str(exc) else ""
            out = {"t": "raised", "type": type(exc).__name__, "msg": text,
                   "notimpl": isinstance(exc, NotImplementedError)}
    with open(outfile, "w") as fh:
        json.dump(out, fh)
'''


def _decode(node: Any, depth: int = 0) -> Any:
    """A harvested value from its JSON form, refusing anything outside the schema."""
    import numpy as np

    if depth > MAX_OUTPUT_DEPTH or not isinstance(node, dict):
        raise Wrong("your function returned something the grader cannot read (too deeply nested?)")
    kind = node.get("t")
    if kind == "none":
        return None
    if kind == "num":
        return float(node["v"])
    if kind == "str":
        return str(node["v"])[:2000]
    if kind in ("tuple", "list"):
        items = [_decode(x, depth + 1) for x in list(node["items"])[:64]]
        return tuple(items) if kind == "tuple" else items
    if kind == "array":
        shape = tuple(int(s) for s in node["shape"])
        data = node["data"]
        if len(shape) > 6 or not isinstance(data, list) or len(data) != math.prod(shape):
            raise Wrong("your function returned an array the grader cannot read")
        arr = np.array(data, dtype=float).reshape(shape)
        as_ = node.get("as")
        if as_ == "list":
            return arr.tolist() if arr.ndim else float(arr)
        if as_ == "tuple" and arr.ndim == 1:
            return tuple(float(x) for x in arr)
        return arr
    if kind == "other":
        return _Opaque(str(node.get("type", "object"))[:80])
    raise Wrong("your function returned something the grader cannot read")


class _Opaque:
    """Stands for a returned object the grader does not read (a checker then reports its type)."""

    def __init__(self, type_name: str) -> None:
        self.type_name = type_name

    def __repr__(self) -> str:
        return f"<{self.type_name}>"


class Kernel:
    """One sandboxed kernel in ``workdir``, driven over IPC sockets in that directory."""

    def __init__(self, workdir: Path, sandbox: Sandbox, hide: list[Path]) -> None:
        self.workdir = workdir
        self.sandbox = sandbox
        self.name = f"cbfg-{secrets.token_hex(8)}"  # the container's name (docker level)
        bin_dir = str(Path(sys.executable).parent)
        self.env = {
            "PATH": f"{bin_dir}:/usr/local/bin:/usr/bin:/bin", "HOME": str(workdir), "LANG": "C.UTF-8",
            "MPLBACKEND": "module://matplotlib_inline.backend_inline", "MPLCONFIGDIR": str(workdir / ".mpl"),
            "IPYTHONDIR": str(workdir / ".ipython"), "JUPYTER_RUNTIME_DIR": str(workdir / ".jupyter"),
            "JUPYTER_CONFIG_DIR": str(workdir / ".jupyter"), "JUPYTER_DATA_DIR": str(workdir / ".jupyter"),
            "PYTHONDONTWRITEBYTECODE": "1", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
            "MKL_NUM_THREADS": "1", GRADING_ENV: "1", "PYDEVD_DISABLE_FILE_VALIDATION": "1",
        }
        prefix, env = kernel_prefix(sandbox, workdir, hide, self.name, tuple(self.env))
        self.env.update(env)
        stage_package(sandbox, workdir)
        # a memory cap (ulimit -v, then exec: the kernel keeps the pid the grader watches): a huge
        # allocation is the student's MemoryError, not the machine's
        # and a file-size cap (ulimit -f, in 512-byte blocks as POSIX sh counts them): no disk filled;
        # set inside the sandbox, next to the kernel (a container's limits are its own)
        limits = f"ulimit -v {KERNEL_MEMORY_BYTES // 1024} && ulimit -f {KERNEL_FILE_BYTES // 512}"
        self.prefix = [*prefix, "sh", "-c", f'{limits} && exec "$@"', "kernel"]
        self.km = None
        self.kc = None
        self.output_bytes = 0  # what this kernel sent so far (reset by start)

    def start(self) -> None:
        from jupyter_client import KernelManager

        prefix, sandbox = self.prefix, self.sandbox

        class _Sandboxed(KernelManager):
            def write_connection_file(self, **kwargs):  # noqa: ANN003, ANN202
                out = super().write_connection_file(**kwargs)
                give(sandbox, Path(self.connection_file))  # the kernel's user reads its ports' file
                return out

            def format_kernel_cmd(self, extra_arguments=None):  # noqa: ANN001, ANN202
                return [*prefix, sys.executable, "-m", "ipykernel_launcher", "-f", self.connection_file,
                        "--HistoryManager.enabled=False", "--IPKernelApp.parent_handle=0"]

        tag = secrets.token_hex(6)  # a fresh name per start: the kernel before cannot have planted a link there
        self.km = _Sandboxed(transport="ipc", ip=str(self.workdir / f"k{tag}"),
                             connection_file=str(self.workdir / f"kernel-{tag}.json"))
        self.km.start_kernel(env=self.env, cwd=str(self.workdir), stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.kc = self.km.blocking_client()
        self.kc.start_channels()
        self.output_bytes = 0
        try:
            self.kc.wait_for_ready(timeout=60)
        except RuntimeError as exc:
            raise Ungradable(f"the kernel did not start ({exc})") from None

    def run(self, code: str, timeout: float) -> list[str]:
        """Execute ``code``; the names of the errors it raised. TimedOut / KernelDied / OutputFlood from outside."""
        deadline = time.monotonic() + max(timeout, 0.05)
        msg_id = self.kc.execute(code, store_history=False, allow_stdin=False)
        errors: list[str] = []
        while True:
            if time.monotonic() > deadline:
                raise TimedOut()
            if not self.km.is_alive():
                raise KernelDied()
            try:
                msg = self.kc.get_iopub_msg(timeout=0.05)
            except queue.Empty:
                continue
            if msg.get("parent_header", {}).get("msg_id") != msg_id:
                continue
            kind = msg["msg_type"]
            if kind in ("stream", "display_data", "execute_result", "update_display_data", "error"):
                content = msg.get("content") or {}
                self.output_bytes += len(str(content.get("text", ""))) + len(str(content.get("traceback", "")))
                self.output_bytes += sum(len(str(v)) for v in (content.get("data") or {}).values())
                if self.output_bytes > KERNEL_OUTPUT_BYTES:
                    raise OutputFlood()
            if kind == "error":
                errors.append(str(msg["content"].get("ename", "error")))
            elif kind == "status" and msg["content"].get("execution_state") == "idle":
                return errors

    def stop(self) -> None:
        if self.kc is not None:
            self.kc.stop_channels()
        if self.km is not None:
            pid = getattr(getattr(self.km, "provisioner", None), "pid", None)
            try:
                self.km.shutdown_kernel(now=True)
            except Exception:  # noqa: BLE001  (already gone)
                pass
            if pid:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except (OSError, ProcessLookupError):
                    pass
        release(self.sandbox, self.name)  # a container outlives its killed client: removed by name
        self.km = self.kc = None


# --------------------------------------------------------------------------------------
# one submission
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Caps:
    """Time caps in seconds."""

    cell: float = CELL_TIMEOUT
    exercise: float = EXERCISE_TIMEOUT
    notebook: float = NOTEBOOK_TIMEOUT


class _Run:
    """The grading of one submission: its kernel, its cells, its deadline."""

    def __init__(self, cells: list[tuple[str, bool]], workdir: Path, sandbox: Sandbox, hide: list[Path], caps: Caps):
        self.cells = cells
        self.workdir = workdir
        self.sandbox = sandbox
        self.hide = hide
        self.caps = caps
        self.deadline = time.monotonic() + caps.notebook
        self.skip: set[int] = set()
        self.errors: list[str] = []
        self.timeouts: list[str] = []
        self.kernel: Kernel | None = None

    def left(self) -> float:
        return self.deadline - time.monotonic()

    def boot(self) -> None:
        """(Re)start the kernel and execute the notebook's cells, then define the harvester."""
        while True:
            if self.kernel is not None:
                self.kernel.stop()
            self.kernel = Kernel(self.workdir, self.sandbox, self.hide)
            self.kernel.start()
            self.errors = list(self.timeouts)
            restart = False
            for i, (src, _) in enumerate(self.cells):
                if i in self.skip or not src.strip():
                    continue
                if self.left() <= 0:
                    raise Ungradable(f"the notebook ran past its total time cap of {self.caps.notebook:g} s")
                try:
                    names = self.kernel.run(src, min(self.caps.cell, self.left()))
                except (TimedOut, OutputFlood) as exc:  # a fresh kernel, the notebook again without that cell
                    cut = f"timed out after {self.caps.cell:g} s" if isinstance(exc, TimedOut) else _cut_note()
                    self.timeouts.append(f"cell {i}: {cut} (skipped)")
                    self.skip.add(i)
                    restart = True
                    break
                except KernelDied:
                    raise Ungradable(f"the kernel died in code cell {i}") from None
                self.errors += [f"cell {i}: {name}" for name in names]
            if restart:
                continue
            try:
                if self.kernel.run(HARVESTER, 30.0):
                    raise Ungradable("the grader's harvest code could not be defined in the kernel")
            except (TimedOut, KernelDied, OutputFlood):
                raise Ungradable("the kernel stopped answering after the notebook ran") from None
            return

    def call(self, name: str, mode: str, specs: tuple[str, ...], args: tuple, timeout: float) -> Any:
        """One harvested call (or read); the decoded output. TimedOut / KernelDied reach the caller."""
        tag = secrets.token_hex(8)  # fresh names: nothing the kernel prepared (a symlink) is opened
        infile, outfile = self.workdir / f"in-{tag}.pkl", self.workdir / f"out-{tag}.json"
        _write_new(infile, pickle.dumps(args))  # the grader's data into the kernel: never the other way round
        give(self.sandbox, infile)
        try:
            self.kernel.run(f"__cbf_lab_harvest({name!r}, {mode!r}, {list(specs)!r}, {str(infile)!r}, "
                            f"{str(outfile)!r})", timeout)
            text = _read_regular(outfile, MAX_OUTPUT_BYTES)
        finally:
            for f in (infile, outfile):
                with contextlib.suppress(OSError):
                    f.unlink()
        if text is None:
            raise Wrong("your function's output did not reach the grader (did it exit the kernel, redefine the "
                        f"grader's harvest, or return more than {MAX_OUTPUT_BYTES // 2**20} MB?)")
        try:
            node = json.loads(text)
        except (ValueError, RecursionError):
            raise Wrong("your function's output is not something the grader can read") from None
        if isinstance(node, dict) and node.get("t") == "missing":
            raise _Missing()
        if isinstance(node, dict) and node.get("t") == "raised":
            if node.get("notimpl"):
                raise NotImplementedError(str(node.get("msg", "")))
            raise _StudentRaised(str(node.get("type", "Exception"))[:60], str(node.get("msg", ""))[:300])
        try:
            return _decode(node)
        except Wrong:
            raise
        except Exception:  # noqa: BLE001  (anything off the schema: a wrong type, a huge number, ...)
            raise Wrong("your function returned something the grader cannot read") from None


def _write_new(path: Path, data: bytes) -> None:
    """Write a file that must not exist yet (never through a link the kernel planted)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def _read_regular(path: Path, limit: int) -> str | None:
    """The text of a regular file of at most ``limit`` bytes (no link, no device, no pipe), else None."""
    import stat

    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError:
        return None
    with os.fdopen(fd, "rb") as fh:
        info = os.fstat(fh.fileno())
        if not stat.S_ISREG(info.st_mode) or info.st_size > limit:
            return None
        data = fh.read(limit + 1)
    if len(data) > limit:
        return None
    return data.decode("utf-8", errors="replace")


class _Missing(Exception):
    pass


class _StudentRaised(Exception):
    def __init__(self, kind: str, text: str) -> None:
        super().__init__(text)
        self.kind = kind

    def __str__(self) -> str:
        return self.args[0]


def _grade_exercise(run: _Run, ex: Exercise, var: str, hidden: Any, findings: static.Findings, cap: float) -> Result:
    flags = findings.of(ex.id) if ex.kind == "implement" else []
    if flags:
        lib = [f for f in flags if f.startswith("calls the library's")]
        rest = [f for f in flags if f not in lib]
        head = "" if lib else "a way around the grader's static look: "
        shown = (lib + rest)[:4]
        more = f" (and {len(flags) - len(shown)} more)" if len(flags) > len(shown) else ""
        return Result(ex.id, "flagged", head + "; ".join(shown) + more + " (0 points whatever the outputs)")
    deadline = time.monotonic() + min(cap, max(run.left(), 0.0))
    if ex.kind == "question":
        try:
            value = run.call(var, "value", (), (), max(deadline - time.monotonic(), 0.05))
        except _Missing:
            value = None
        except Wrong as exc:
            return Result(ex.id, "fail", str(exc))
        if value is None:
            return Result(ex.id, "not_answered", f"{ex.title} (set {var} and run the cell)")
        judge = hidden.question(ex.id) if hasattr(hidden, "question") else None
        return run_checker(ex, value, judge)

    def remote(*args: Any) -> Any:
        note_call(findings.parameters.get(var, []), args)
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimedOut()
        try:
            return run.call(var, "call", ex.hide, args, left)
        except _Missing:
            raise Wrong(f"the notebook defines no {var}: write it in its cell (the grader calls {var})") from None
        except _StudentRaised as exc:
            if exc.kind == "LibraryCallError":
                raise Wrong(str(exc)) from None
            raise Wrong(f"your code raised {exc.kind}: {exc}") from None

    return run_checker(ex, remote)


def grade(path: Path, timeout: float = CELL_TIMEOUT, *, source: Path | None = None, tests: Path | None = None,
          sandbox: Sandbox | None = None, caps: Caps | None = None, seed: int | None = None,
          hide: list[Path] = ()) -> Grade:
    """Grade one submitted notebook (the file is not changed).

    Parameters
    ----------
    path : pathlib.Path
        A submitted ``.ipynb``.
    timeout : float
        Time cap per cell, seconds (``caps`` overrides it).
    source : pathlib.Path
        The instructor edition (default: the repository's ``notebooks/``).
    tests : pathlib.Path
        The hidden tests (default: the repository's ``grading/``).
    sandbox : Sandbox
        Default: the strongest level that works here (:func:`cbf_lab.course.sandbox.choose`).
    caps : Caps
        Time caps per cell, exercise and notebook.
    seed : int
        The secret seed of the cases (default: drawn fresh).
    hide : list of pathlib.Path
        More directories the unshare level covers (the submissions folder).

    Returns
    -------
    Grade
        ``problem`` says why it could not be graded, if so. Only a bad installation (no hidden
        tests, no source) raises :class:`CourseError`.
    """
    import nbformat

    started = time.monotonic()
    path = Path(path)
    caps = caps or Caps(cell=timeout)
    sandbox = sandbox or choose()
    hidden = load_hidden(tests)
    source = Path(source or default_source_dir())
    out = Grade(path.name, student=student_id(None, path), sandbox=sandbox.describe())
    try:
        if not path.is_file():
            raise Ungradable("no such notebook")
        if path.stat().st_size > MAX_NOTEBOOK_BYTES:
            raise Ungradable(f"larger than {MAX_NOTEBOOK_BYTES // 2**20} MB")
        try:
            nb = nbformat.read(path, as_version=4)
        except Exception as exc:  # noqa: BLE001  (nbformat raises several kinds for a broken file)
            raise Ungradable(f"not a readable notebook ({type(exc).__name__})") from None
        out.student = student_id(nb, path)
        try:
            out.number = notebook_number(nb, path, [p.name for p in source.glob("[0-9][0-9]_*.ipynb")])
        except CourseError as exc:
            raise Ungradable(str(exc)) from None
        expected = exercises_of(out.number)
        if not expected:
            raise Ungradable(f"notebook {out.number} has no exercises")
        candidates = sorted(source.glob(f"{out.number}_*.ipynb"))
        if not candidates:
            raise CourseError(f"{source}: no source notebook {out.number}_*.ipynb (pass --source)")
        cells, graded = merge(nbformat.read(candidates[0], as_version=4), nb, candidates[0].name)
    except Ungradable as exc:
        out.problem = str(exc)
        out.seconds = time.monotonic() - started
        return out
    out.points = {ex.id: (0.0, float(getattr(hidden, "POINTS", {}).get(ex.id, 1.0))) for ex in expected}
    findings = static.analyse([src for src, mine in cells if mine],
                              {ex.id: (graded.get(ex.id, ""), ex.hide, getattr(hidden, "ALLOW", {}).get(ex.id, ()))
                               for ex in expected if ex.kind == "implement"})
    base = Path(tempfile.mkdtemp(prefix="cbfg-"))
    workdir = base / "w"
    workdir.mkdir()
    os.chmod(base, 0o700)
    nbformat.write(nb, workdir / "submission.ipynb")  # only this notebook: for the student's own code to read
    give(sandbox, workdir / "submission.ipynb")
    covered = [Path(p) for p in hide] + [ROOT, source.resolve(), Path(tests or default_tests_dir()).resolve(),
                                         path.resolve().parent, Path.home()]
    python_homes = [Path(sys.prefix).resolve(), Path(sys.base_prefix).resolve()]
    covered = [p for p in covered if not any(h == p or p in h.parents for h in python_homes)]
    run = _Run(cells, workdir, sandbox, covered, caps)
    seed = secrets.randbits(63) if seed is None else seed
    results: list[tuple[Exercise, Result]] = []
    try:
        run.boot()
        for ex in expected:
            var = graded.get(ex.id, "")
            cap = float(getattr(hidden, "TIME_CAPS", {}).get(ex.id, caps.exercise))
            if run.left() <= 0:
                results.append((ex, Result(ex.id, "timed_out", f"the notebook's total time cap of {caps.notebook:g} s "
                                                               "was reached before this exercise")))
                continue
            try:
                with secret_cases(seed):
                    result = _grade_exercise(run, ex, var, hidden, findings, cap)
            except (TimedOut, KernelDied, OutputFlood) as exc:  # then a fresh kernel for the next exercise
                result = Result(ex.id, "timed_out" if isinstance(exc, TimedOut) else "fail", {
                    TimedOut: f"timed out after {min(cap, caps.notebook):g} s (an endless loop, or far too slow?)",
                    KernelDied: "the kernel died while your function ran (os._exit, a crash?)",
                    OutputFlood: f"your function's {_cut_note()}"}[type(exc)])
                run.boot()
            results.append((ex, result))
    except Ungradable as exc:
        out.problem = str(exc)
        results = []
    except Exception as exc:  # noqa: BLE001  (the kernel machinery failed: this submission only, said so)
        out.problem = f"the grader could not run it ({type(exc).__name__}: {str(exc)[:200]})"
        results = []
    finally:
        if run.kernel is not None:
            run.kernel.stop()
        shutil.rmtree(base, ignore_errors=True)
    out.errors = list(run.errors)
    if out.problem:
        out.results = [(ex, Result(ex.id, "fail", f"not graded: {out.problem}")) for ex in expected]
    else:
        out.results = results
        for ex, r in results:
            out.points[ex.id] = (out.points[ex.id][1] if r.passed else 0.0, out.points[ex.id][1])
    out.seconds = time.monotonic() - started
    return out


# --------------------------------------------------------------------------------------
# a class folder
# --------------------------------------------------------------------------------------


def submissions(folder: Path) -> list[Path]:
    """Every ``*.ipynb`` of ``folder`` and of its subfolders one level down (one per student), sorted."""
    folder = Path(folder)
    found = [p for p in [*folder.glob("*.ipynb"), *folder.glob("*/*.ipynb")]
             if ".ipynb_checkpoints" not in p.parts and p.is_file()]
    return sorted(found)


def _worker(args: tuple) -> Grade:
    path, folder, kwargs = args
    g = grade(path, **kwargs)
    rel = path.relative_to(folder)
    if len(rel.parts) == 2 and g.student in (path.stem, path.name.split("__")[0]):
        g.student = rel.parts[0]  # FOLDER/<student id>/NN_topic.ipynb
    return g


def grade_folder(folder: Path, csv_path: Path, *, jobs: int = 2, feedback: Path | None = None,
                 **kwargs: Any) -> list[Grade]:
    """Grade every submission of ``folder`` in parallel; write the CSV and one feedback file per student.

    Parameters
    ----------
    folder : pathlib.Path
        The submissions (see :func:`submissions`).
    csv_path : pathlib.Path
        The gradebook: one row per submission, points per exercise, total, status.
    jobs : int
        Submissions graded at once (each with its own kernel and sandbox).
    feedback : pathlib.Path
        Folder of the feedback files (default: next to the CSV, ``<csv stem>_feedback/``).
    kwargs
        Passed to :func:`grade` (source, tests, sandbox, caps).

    Returns
    -------
    list of Grade
        In the order of the files.
    """
    folder = Path(folder)
    paths = submissions(folder)
    if not paths:
        raise CourseError(f"{folder}: no .ipynb submissions found")
    kwargs.setdefault("sandbox", choose())
    kwargs["hide"] = [folder.resolve(), *kwargs.get("hide", [])]
    work = [(p, folder, kwargs) for p in paths]
    if jobs <= 1:
        grades = [_worker(w) for w in work]
    else:
        import multiprocessing

        with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            grades = list(pool.map(_worker, work))
    write_csv(grades, Path(csv_path))
    target = Path(feedback) if feedback else Path(csv_path).with_name(Path(csv_path).stem + "_feedback")
    target.mkdir(parents=True, exist_ok=True)
    for g in grades:
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{g.student}__{Path(g.notebook).stem}") + ".md"
        (target / name).write_text(g.feedback(), encoding="utf-8")
    return grades


def write_csv(grades: list[Grade], path: Path) -> None:
    """One row per submission: student, file, notebook, status, reason, points per exercise, total, sandbox."""
    ids = sorted({ex_id for g in grades for ex_id in g.points}, key=lambda s: tuple(int(p) for p in s.split(".")))
    header = ["student", "file", "notebook", "status", "reason", *ids, "total", "max", "sandbox"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for g in grades:
            row = [g.student, g.notebook, g.number, "graded" if g.graded else "ungradable", g.problem]
            row += [_num(g.points[i][0]) if i in g.points else "" for i in ids]
            row += [_num(g.score), _num(g.total), g.sandbox]
            writer.writerow(row)
