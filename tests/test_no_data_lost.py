"""No data of the user's is ever lost or mixed by a command that writes results.

- ``reproduce`` replaces its folder only through paths its own run created: a lock file that is
  a symbolic link, a hard link or someone's file, a staging or set-aside path that is a link or
  a user's folder, a folder or link named like a result, a user's file in the folder: each is
  refused with one line ``error: PATH: reason``, exit 2, and the whole tree is left unchanged.
- ``simulate`` (:func:`cbf_lab.files.write_files`) writes its files as one unit: a fault
  injected at every file-system step in turn (and at every write callback) leaves its files all
  old or all new, byte for byte; the same for every step of ``reproduce``.
- Stale temporary and backup files of a killed run are removed by the next write, and only
  those: exactly named, regular, of a dead process.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import tree_hash
from test_atomic_results import PNG_MAGIC, REPRODUCE, assert_complete_new, leftovers, old_folder

import cbf_lab.cli as cli
import cbf_lab.files as files
import cbf_lab.output.plotting as plotting
from cbf_lab.cli import REPRODUCE_FILES, main
from cbf_lab.errors import OutputError
from cbf_lab.files import write_files
from cbf_lab.params import SCENARIOS_DIR
from cbf_lab.record import Record

S1 = str(SCENARIOS_DIR / "single_integrator.toml")
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def one_error_line(capsys, path) -> str:
    """The one stderr line ``error: PATH: ...`` (no traceback), returned."""
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    (line,) = err.splitlines()
    assert line.startswith(f"error: {path}: "), line
    return line


def dead_pid() -> int:
    """The PID of a process that has ended (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", ""])
    proc.wait()
    return proc.pid


# ------------------------------------------------------------------ the hand-tried commands
def test_the_hand_tried_commands_lose_nothing(tmp_path):
    """The exact commands of the issue, as real processes: both runs are refused, nothing changes."""
    victim = tmp_path / "victim.txt"
    victim.write_text("IMPORTANT\n")
    (tmp_path / "res.lock").symlink_to(victim)
    before = tree_hash(tmp_path)
    run = subprocess.run([*REPRODUCE, "res"], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=ENV)
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert line.startswith(f"error: {tmp_path / 'res.lock'}: is a symbolic link"), line
    assert victim.read_text() == "IMPORTANT\n" and tree_hash(tmp_path) == before
    assert not (tmp_path / "res").exists()

    (tmp_path / "res" / "fig1.png" / "important").mkdir(parents=True)
    (tmp_path / "res" / "fig1.png" / "important" / "thesis.txt").write_text("thesis\n")
    before = tree_hash(tmp_path)
    run = subprocess.run([*REPRODUCE, "res"], cwd=tmp_path, capture_output=True, text=True, timeout=300, env=ENV)
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.splitlines()
    assert line.startswith("error: res/fig1.png: is a folder, not a result file"), line
    assert tree_hash(tmp_path) == before
    assert (tmp_path / "res" / "fig1.png" / "important" / "thesis.txt").read_text() == "thesis\n"


# ------------------------------------------------------------------ the lock file
def _hard_link(lock: Path, victim: Path) -> None:
    os.link(victim, lock)


def _symlink_dangling(lock: Path, victim: Path) -> None:
    lock.symlink_to(victim.parent / "created-through-the-link")


def _foreign_file(lock: Path, victim: Path) -> None:
    lock.write_text("my notes, not a pid\n")


def _folder(lock: Path, victim: Path) -> None:
    lock.mkdir()
    (lock / "keep.txt").write_text("keep")


def _symlink(lock: Path, victim: Path) -> None:
    lock.symlink_to(victim)


@pytest.mark.parametrize("make, reason", [
    (_symlink, "is a symbolic link"),
    (_symlink_dangling, "is a symbolic link"),
    (_hard_link, "has other names (hard links)"),
    (_foreign_file, "holds something other than the process id"),
    (_folder, "is a folder"),
])
def test_a_lock_that_is_not_a_runs_is_refused(tmp_path, capsys, make, reason):
    out = tmp_path / "res"
    old = old_folder(out)
    victim = tmp_path / "victim.txt"
    victim.write_text("12345")  # looks like a PID: only the link itself gives it away
    lock = tmp_path / "res.lock"
    make(lock, victim)

    def state():  # the lock as it is (a dangling link has no content to hash)
        st = os.lstat(lock)
        return (st.st_ino, st.st_mode, st.st_nlink, st.st_mtime_ns, lock.is_symlink() and os.readlink(lock),
                tree_hash(lock) if lock.is_dir() else lock.exists() and lock.read_bytes())

    before = (state(), victim.read_bytes(), tree_hash(out))
    assert main(["reproduce", "--out", str(out)]) == 2
    line = one_error_line(capsys, lock)
    assert reason in line and "it is left alone" in line, line
    assert (state(), victim.read_bytes(), tree_hash(out)) == before and tree_hash(out) == old
    assert not (tmp_path / "created-through-the-link").exists() and leftovers(out) == []


def test_a_lock_of_an_earlier_run_is_reused(tmp_path):
    out = tmp_path / "res"
    old_folder(out)
    (tmp_path / "res.lock").write_text("4242\n")  # left by a run that ended
    with files.results_folder(out, REPRODUCE_FILES) as staging:
        (staging / "report.md").write_text("new")
    assert (tmp_path / "res.lock").read_text() == f"{os.getpid()}\n"
    assert os.listdir(out) == ["report.md"]


# ------------------------------------------------------------------ staging and set-aside paths
@pytest.mark.parametrize("leftover", ["staging-PID", "staging-99999", "old-99998"])
def test_a_symlinked_staging_or_aside_path_is_refused(tmp_path, capsys, leftover):
    """A link named like a run's staging (or set-aside) folder, pointing at a folder that holds
    result names: removing through it, or renaming it to OUT, would lose the folder it points at."""
    leftover = leftover.replace("PID", str(os.getpid()))  # the very path this run would stage in
    out = tmp_path / "res"
    old = old_folder(out)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "fig1.png").write_text("the user's own figure")
    link = tmp_path / f".res.{leftover}"
    link.symlink_to(victim)
    before = tree_hash(tmp_path)
    assert main(["reproduce", "--out", str(out)]) == 2
    line = one_error_line(capsys, link)
    assert "is a symbolic link" in line, line
    assert tree_hash(tmp_path) == before and tree_hash(out) == old and link.is_symlink()


def test_a_symlinked_aside_path_is_not_moved_to_out(tmp_path, capsys):
    """With OUT missing, a set-aside folder is put back as OUT; a link named so is not."""
    victim = tmp_path / "victim"
    old_folder(victim)
    link = tmp_path / ".res.old-99998"
    link.symlink_to(victim)
    before = tree_hash(tmp_path)
    assert main(["reproduce", "--out", str(tmp_path / "res")]) == 2
    one_error_line(capsys, link)
    assert tree_hash(tmp_path) == before and not (tmp_path / "res").exists()


@pytest.mark.parametrize("content", [{"thesis.txt": "precious"}, {"fig1.png": "x", "notes": "mine"},
                                     {"sub/fig1.png": "nested"}, "FILE"])
def test_a_users_path_named_like_a_leftover_is_refused(tmp_path, capsys, content):
    """Only a real folder of result files (and their temporaries) is a run's leftover."""
    out = tmp_path / "res"
    old = old_folder(out)
    path = tmp_path / ".res.staging-77"
    if content == "FILE":
        path.write_text("a user's file")
    else:
        for rel, text in content.items():
            (path / rel).parent.mkdir(parents=True, exist_ok=True)
            (path / rel).write_text(text)
    before = tree_hash(tmp_path)
    assert main(["reproduce", "--out", str(out)]) == 2
    line = one_error_line(capsys, path)
    assert "left alone" in line, line
    assert tree_hash(tmp_path) == before and tree_hash(out) == old


def test_names_only_like_a_leftover_are_not_touched(tmp_path):
    """``.res.staging-old`` or ``.res.old-1.bak`` are not a run's names: they stay, whatever they hold."""
    out = tmp_path / "res"
    old_folder(out)
    for name in (".res.staging-old", ".res.old-1.bak", ".res.staging-", ".resx.staging-5"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "thesis.txt").write_text("precious")
    kept = {k: v for k, v in tree_hash(tmp_path).items() if not k.startswith("res")}
    with files.results_folder(out, REPRODUCE_FILES) as staging:
        (staging / "report.md").write_text("new")
    assert {k: v for k, v in tree_hash(tmp_path).items() if not k.startswith("res")} == kept


def test_a_real_leftover_with_temporaries_is_cleaned(tmp_path):
    """What a SIGKILL during ``atomic_write`` into staging leaves: results and a temporary."""
    out = tmp_path / "res"
    stale = tmp_path / ".res.staging-99999"
    stale.mkdir()
    (stale / "fig1.png").write_bytes(b"half")
    (stale / ".fig2.png.99999-3.tmp").write_bytes(b"half")
    with files.results_folder(out, REPRODUCE_FILES) as staging:
        (staging / "report.md").write_text("new")
    assert leftovers(out) == [] and os.listdir(out) == ["report.md"]


# ------------------------------------------------------------------ what is in the results folder
@pytest.mark.parametrize("kind", ["folder", "symlink", "symlink to a folder"])
def test_an_entry_with_a_results_name_that_is_not_a_file_is_refused(tmp_path, capsys, kind):
    out = tmp_path / "res"
    old_folder(out)
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "thesis.txt").write_text("precious")
    (out / "fig3.png").unlink()
    if kind == "folder":
        (out / "fig3.png").mkdir()
        (out / "fig3.png" / "thesis.txt").write_text("precious")
    else:
        (out / "fig3.png").symlink_to(victim if kind.endswith("folder") else victim / "thesis.txt")
    before = tree_hash(tmp_path)
    assert main(["reproduce", "--out", str(out)]) == 2
    line = one_error_line(capsys, out / "fig3.png")
    assert ("is a folder" if kind == "folder" else "is a symbolic link") in line, line
    assert tree_hash(tmp_path) == before and leftovers(out) == []


def test_a_file_put_in_while_the_run_writes_is_not_deleted(tmp_path):
    """The folder is checked again just before the swap: a file added meanwhile is refused, not removed."""
    out = tmp_path / "res"
    old = old_folder(out)
    with pytest.raises(OutputError, match="holds notes.txt"):
        with files.results_folder(out, REPRODUCE_FILES) as staging:
            (staging / "report.md").write_text("new")
            (out / "notes.txt").write_text("written meanwhile")
    assert {k: v for k, v in tree_hash(out).items() if k != "notes.txt"} == old
    assert (out / "notes.txt").read_text() == "written meanwhile" and leftovers(out) == []


# ------------------------------------------------------------------ write_files (simulate, Record.save)
@pytest.mark.parametrize("kind", ["folder", "symlink"])
def test_write_files_refuses_a_folder_or_link_target_before_writing(tmp_path, kind):
    (tmp_path / "a").write_text("old a")
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    b = tmp_path / "b"
    if kind == "folder":
        b.mkdir()
        (b / "thesis.txt").write_text("precious")
    else:
        b.symlink_to(victim)
    before = tree_hash(tmp_path)
    with pytest.raises(OutputError, match="is a folder" if kind == "folder" else "is a symbolic link") as info:
        write_files({tmp_path / "a": lambda fh: fh.write(b"new a"), b: lambda fh: fh.write(b"new b")})
    assert info.value.path == str(b)
    assert tree_hash(tmp_path) == before and b.is_symlink() == (kind == "symlink")


def test_simulate_refuses_a_folder_target_before_simulating(tmp_path, monkeypatch, capsys):
    out = tmp_path / "o"
    (out / "single_integrator_snapshots.png").mkdir(parents=True)
    (out / "single_integrator_snapshots.png" / "keep.txt").write_text("keep")
    monkeypatch.setattr(cli, "simulate", lambda *a, **kw: pytest.fail("simulated before checking its targets"))
    before = tree_hash(tmp_path)
    assert main(["simulate", S1, "--out", str(out)]) == 2
    one_error_line(capsys, out / "single_integrator_snapshots.png")
    assert tree_hash(tmp_path) == before


def test_stale_temporaries_of_dead_runs_are_cleaned_and_only_those(tmp_path):
    dead, live = dead_pid(), os.getpid()
    (tmp_path / "a").write_text("old a")
    (tmp_path / "victim.txt").write_text("precious")
    removed = [f".a.{dead}-0.tmp", f".a.{dead}-7.bak", f".c.{dead}-2.tmp"]
    kept = [f".a.{live}-0.tmp",  # a live process's (another thread may be writing it)
            f".a.{dead}-0.tmp.txt", f"a.{dead}-0.tmp", f".a.{dead}-x.tmp", f".b.{dead}-0.tmp",  # not a's names
            f".c.{dead}-1.bak"]  # c is missing: this backup is the only copy of it
    for name in removed + kept:
        (tmp_path / name).write_text(f"stale {name}")
    (tmp_path / f".a.{dead}-9.bak").symlink_to(tmp_path / "victim.txt")  # not a regular file
    kept.append(f".a.{dead}-9.bak")
    write_files({tmp_path / "a": lambda fh: fh.write(b"new a"), tmp_path / "c": lambda fh: fh.write(b"new c")})
    assert sorted(os.listdir(tmp_path)) == sorted(["a", "c", "victim.txt", *kept])
    assert (tmp_path / "victim.txt").read_text() == "precious"


# ------------------------------------------------------------------ fault injection
_FAULTY = ("open", "read", "write", "fstat", "lstat", "ftruncate", "lseek", "fsync", "link", "replace", "rename",
           "unlink", "mkdir", "rmdir", "scandir", "listdir")


class Faults:
    """Counts every file-system call of :mod:`cbf_lab.files` (and every write callback and swap);
    the call numbered ``at`` raises ``exc`` instead."""

    def __init__(self, monkeypatch, exc=OSError):
        self.at, self.calls, self.hit, self.exc = 0, 0, None, exc
        for name in _FAULTY:
            monkeypatch.setattr(os, name, self._wrap(name, getattr(os, name)))

    def arm(self, at: int) -> None:
        self.at, self.calls, self.hit = at, 0, None

    def tick(self, name: str, path=None) -> None:
        self.calls += 1
        if self.calls == self.at:
            self.hit = name
            if self.exc is OSError:
                raise OSError(errno.EIO, os.strerror(errno.EIO), path)
            raise self.exc()

    def _wrap(self, name, real):
        def call(*args, **kw):
            if sys._getframe(1).f_globals.get("__name__") == "cbf_lab.files":
                self.tick(name, args[0] if args and isinstance(args[0], (str, os.PathLike)) else None)
            return real(*args, **kw)
        return call


@pytest.fixture
def fast(monkeypatch):
    """``simulate`` cached, figures as a few fixed bytes: a command is then all file writing.
    Every write callback (record, figure) counts as a step for :class:`Faults`."""
    cache: dict = {}
    real_simulate, real_write_npz = cli.simulate, Record.write_npz
    hooks = {"tick": lambda name: None}

    def simulate(scenario, params, **kw):
        key = (scenario.name, params.M, kw.get("cbf"), kw.get("escape"))
        if key not in cache:
            cache[key] = real_simulate(scenario, params, **kw)
        return cache[key]

    def write_npz(self, fh):
        hooks["tick"]("write callback (record)")
        real_write_npz(self, fh)

    def png(fig):
        def write(fh):
            hooks["tick"]("write callback (figure)")
            fh.write(PNG_MAGIC + f"figure of {fig}".encode())
        return write

    monkeypatch.setattr(cli, "simulate", simulate)
    monkeypatch.setattr(Record, "write_npz", write_npz)
    monkeypatch.setattr(cli, "_png", png)
    for name in ("fig1_collision_points", "fig_snapshots", "fig_cbf_controls"):
        monkeypatch.setattr(plotting, name, lambda *a, _name=name, **kw: _name)
    return hooks


def _run_until_success(faults: Faults, prepare, argv, check):
    """Arm the fault at step k = 1, 2, ... until a run passes every step; ``check(status, faults)`` each."""
    statuses = []
    for k in range(1, 1000):
        prepare()
        faults.arm(k)
        status = main(argv)
        check(status, faults)
        statuses.append((faults.hit, status))
        if faults.hit is None:
            return statuses
    raise AssertionError("the command never ran through")


SIM_FILES = ("single_integrator.npz", "single_integrator_snapshots.png", "single_integrator_cbf_controls.png")


@pytest.mark.parametrize("exc", [OSError, KeyboardInterrupt])
def test_a_fault_at_any_step_of_simulate_leaves_all_old_or_all_new(tmp_path, monkeypatch, capsys, fast, exc):
    """Two old files, a third that does not exist yet, a user's file beside them: after a
    fault at any step the three are the old two (and no third), or all three new."""
    out = tmp_path / "o"

    def prepare():
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        for name in SIM_FILES[:2]:
            (out / name).write_bytes(f"old {name}\n".encode())
        (out / "notes.txt").write_text("the user's")

    prepare()
    old = tree_hash(out)
    faults = Faults(monkeypatch, exc)
    fast["tick"] = faults.tick

    def check(status, faults):
        err = capsys.readouterr().err
        assert "Traceback" not in err, err
        now = tree_hash(out)
        visible = {k: v for k, v in now.items() if not k.startswith(".")}
        hidden = {k: v for k, v in now.items() if k.startswith(".")}
        assert visible["notes.txt"] == old["notes.txt"], faults.hit
        if visible == old:
            state = "old"
        else:
            assert sorted(visible) == sorted([*SIM_FILES, "notes.txt"]), (faults.hit, visible)
            assert all(visible[name] != old.get(name) for name in SIM_FILES), (faults.hit, "a mix of old and new")
            assert (out / SIM_FILES[1]).read_bytes().startswith(PNG_MAGIC)
            Record.load(out / SIM_FILES[0])
            state = "new"
        if status == 2:
            (line,) = err.splitlines()
            assert line.startswith("error: "), line
        if status in (2, 130):  # "nothing was written and the old results are intact"
            assert state == "old" or (exc is KeyboardInterrupt and faults.hit in ("unlink", "open", "fsync")), \
                (faults.hit, state)
            assert hidden == {} or state == "new", (faults.hit, hidden)
        else:
            assert status == 0 and state == "new", (faults.hit, status, state)
            # A fault in a clean-up step after the files are in place: at most an old file's backup is left.
            for name, digest in hidden.items():
                assert name.endswith(".bak") and digest in old.values(), (faults.hit, name)

    statuses = _run_until_success(faults, prepare, ["simulate", S1, "--out", str(out)], check)
    assert len(statuses) > 15, statuses  # every step was hit: checks, three writes, renames, clean-up
    hits = {hit for hit, _ in statuses}
    assert {"lstat", "open", "fsync", "link", "replace", "unlink", "write callback (figure)",
            "write callback (record)"} <= hits, hits
    # The renames in turn: the 1st, 2nd and 3rd replace failing all roll back to the old files.
    assert sum(1 for hit, status in statuses if hit == "replace" and status != 0) == 3, statuses


@pytest.mark.parametrize("exchange", ["renameat2", "two renames"])
def test_a_fault_at_any_step_of_reproduce_leaves_the_old_or_the_new_folder(tmp_path, monkeypatch, capsys, fast,
                                                                           exchange):
    out = tmp_path / "res"
    faults = Faults(monkeypatch)
    fast["tick"] = faults.tick
    real_exchange = files._exchange

    def swap(a, b):
        faults.tick("exchange", str(a))
        return real_exchange(a, b) if exchange == "renameat2" else False

    monkeypatch.setattr(files, "_exchange", swap)

    def prepare():
        shutil.rmtree(out, ignore_errors=True)
        for left in leftovers(out):
            shutil.rmtree(tmp_path / left)
        old_folder(out)

    prepare()
    old = tree_hash(out)

    def check(status, faults):
        err = capsys.readouterr().err
        assert "Traceback" not in err, err
        if status == 2:
            (line,) = err.splitlines()
            assert line.startswith("error: "), line
            assert tree_hash(out) == old, faults.hit  # "nothing was written and the old results are intact"
            assert leftovers(out) == [], (faults.hit, leftovers(out))
        else:
            assert status == 0, (faults.hit, err)
            assert_complete_new(out)
            for left in leftovers(out):  # a fault in the clean-up of the old folder: part of it is left
                assert set(tree_hash(tmp_path / left).items()) <= set(old.items()), (faults.hit, left)

    statuses = _run_until_success(faults, prepare, ["reproduce", "--out", str(out)], check)
    assert len(statuses) > 60, statuses
    hits = {hit for hit, _ in statuses}
    assert {"open", "fstat", "read", "ftruncate", "listdir", "mkdir", "replace", "fsync", "exchange",
            "write callback (figure)", "write callback (record)"} <= hits, hits
    if exchange == "two renames":
        assert sum(1 for hit, _ in statuses if hit == "rename") >= 2, statuses


# ------------------------------------------------- a Ctrl-C whose exception a library swallowed
def _swallowed(signum: int):
    """What a C loop that checks signals and clears the error leaves: the handler ran, no exception."""
    def mark(*args, **kwargs):
        cli._signalled.append(signum)
    return mark


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_swallowed_interrupt_still_keeps_the_old_simulate_files(tmp_path, monkeypatch, capsys, signum, code):
    out = tmp_path / "out"
    out.mkdir()
    (out / "single_integrator.npz").write_bytes(b"old record")
    before = tree_hash(out)
    real = cli._png

    def png(fig):  # the figure is drawn, and during it a signal's exception is lost
        _swallowed(signum)()
        return real(fig)

    monkeypatch.setattr(cli, "_png", png)
    assert main(["simulate", str(SCENARIOS_DIR / "single_integrator.toml"), "--out", str(out)]) == code
    assert tree_hash(out) == before
    assert "interrupted by" in capsys.readouterr().err


def test_a_swallowed_interrupt_still_keeps_the_old_results_folder(tmp_path, monkeypatch, capsys):
    out = tmp_path / "res"
    old = old_folder(out)
    import cbf_lab.output.report as report

    real = report.write_report

    def write_report(*args, **kwargs):
        real(*args, **kwargs)
        _swallowed(signal.SIGTERM)()  # the report is written, the swap is next

    monkeypatch.setattr(report, "write_report", write_report)
    assert main(["reproduce", "--out", str(out)]) == 143
    assert tree_hash(out) == old and leftovers(out) == []
    assert "interrupted by SIGTERM" in capsys.readouterr().err
