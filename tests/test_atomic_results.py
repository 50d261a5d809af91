"""Results are written atomically; a failed or killed run leaves the old ones.

The guarantees are checked with real processes and real signals: ``python -m cbf_lab
reproduce --out DIR`` is interrupted (SIGINT, SIGTERM, SIGKILL) at chosen phases (before the
staging folder exists, while it fills, when the report is written, just after the swap) and
after seeded random delays; afterwards DIR is either byte for byte the old folder or a
complete new one whose files all come from one run. Two runs started at once into the same
folder never mix either.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import tree_hash

import cbf_lab.cli as cli
from cbf_lab.cli import REPRODUCE_FILES, main
from cbf_lab.errors import OutputError
from cbf_lab.files import atomic_write, results_folder, write_files
from cbf_lab.params import SCENARIOS_DIR, load_params
from cbf_lab.record import Record
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import simulate

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
REPRODUCE = [sys.executable, "-m", "cbf_lab", "reproduce", "--out"]


def old_folder(path: Path) -> dict[str, str]:
    """A stand-in for old results: every name reproduce writes, with recognisable content."""
    path.mkdir(parents=True)
    for name in REPRODUCE_FILES:
        (path / name).write_bytes(f"old {name}\n".encode())
    return tree_hash(path)


def leftovers(out: Path) -> list[str]:
    return sorted(e for e in os.listdir(out.parent) if e.startswith(f".{out.name}."))


def assert_complete_new(out: Path) -> None:
    """Every file of a reproduce run, and all of them from the same run."""
    assert sorted(os.listdir(out)) == sorted(REPRODUCE_FILES)
    for name in REPRODUCE_FILES:
        assert not (out / name).read_bytes().startswith(b"old "), f"{name} is from the old folder"
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == PNG_MAGIC, name
    report = json.loads((out / "report.json").read_text())
    assert "| C1 |" in (out / "report.md").read_text()
    for key in ("single_integrator", "unicycle"):
        rec = Record.load(out / f"{key}.npz")
        s = report["scenarios"][key]
        # Step times are wall clock: equal only if the report and the record are from one run.
        assert s["steps"] == rec.steps
        assert s["step_time_ms"]["median"] == pytest.approx(float(np.median(rec.step_time * 1e3)), rel=1e-12)


def assert_old_or_new(out: Path, old: dict[str, str]) -> str:
    if out.exists() and tree_hash(out) == old:
        return "old"
    assert_complete_new(out)
    return "new"


def wait_for(predicate, proc: subprocess.Popen, timeout: float = 120.0) -> bool:
    """Poll ``predicate`` every 2 ms; False when the process ended first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.002)
    raise AssertionError("timed out waiting for a phase")


def staging_has(name: str | None = None):
    """Phase: this run's staging folder exists (and holds ``name``)."""
    def phase(out: Path, pid: int):
        staging = out.parent / f".{out.name}.staging-{pid}"
        return lambda: staging.is_dir() and (name is None or (staging / name).exists())
    return phase


def swapped(out: Path, pid: int):
    """Phase: a new folder has replaced ``out`` (its inode changed)."""
    before = os.stat(out).st_ino
    return lambda: out.exists() and os.stat(out).st_ino != before


# ------------------------------------------------------------------ in-process guarantees
def test_a_failing_body_leaves_the_old_folder(tmp_path):
    out = tmp_path / "res"
    old = old_folder(out)
    with pytest.raises(RuntimeError, match="half-way"):
        with results_folder(out, REPRODUCE_FILES) as staging:
            (staging / "fig1.png").write_bytes(b"new")
            raise RuntimeError("half-way")
    assert tree_hash(out) == old
    assert leftovers(out) == []


def test_a_successful_body_replaces_the_folder_as_a_whole(tmp_path):
    out = tmp_path / "res"
    old_folder(out)
    with results_folder(out, REPRODUCE_FILES) as staging:
        (staging / "report.md").write_text("new")
        assert (out / "fig1.png").read_bytes().startswith(b"old")  # untouched while writing
    assert os.listdir(out) == ["report.md"] and (out / "report.md").read_text() == "new"
    assert leftovers(out) == [] and (tmp_path / "res.lock").is_file()


def test_a_folder_of_other_files_is_never_replaced(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    before = tree_hash(out)
    assert main(["reproduce", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    (line,) = err.splitlines()
    assert line.startswith(f"error: {out}: holds thesis.tex") and "Traceback" not in err
    assert tree_hash(out) == before and leftovers(out) == []


def test_failure_in_the_unicycle_part_leaves_the_old_folder(tmp_path, monkeypatch, capsys):
    """S1 is written into staging, then S2 fails on a full disk: the old results stay, whole."""
    out = tmp_path / "res"
    old = old_folder(out)
    real = cli.simulate

    def failing(scenario, params, **kw):
        if scenario.dynamics == "unicycle":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "unicycle.npz"))
        return real(scenario, params, **kw)

    monkeypatch.setattr(cli, "simulate", failing)
    assert main(["reproduce", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    (line,) = err.splitlines()
    assert line == f"error: {out / 'unicycle.npz'}: No space left on device"
    assert tree_hash(out) == old and leftovers(out) == []


def test_stale_staging_and_a_set_aside_folder_are_repaired(tmp_path):
    """What a SIGKILL can leave: a half-filled staging folder; or, on the two-rename fallback,
    the old folder set aside and no folder at all. The next run cleans and repairs first."""
    out = tmp_path / "res"
    stale = tmp_path / ".res.staging-99999"
    stale.mkdir()
    (stale / "fig1.png").write_bytes(b"half")
    aside = tmp_path / ".res.old-99998"
    old = old_folder(aside)
    with pytest.raises(RuntimeError):
        with results_folder(out, REPRODUCE_FILES):
            assert tree_hash(out) == old  # the set-aside folder is back in place
            raise RuntimeError("stop")
    assert tree_hash(out) == old and leftovers(out) == []


def test_a_second_run_is_refused_while_the_lock_is_held(tmp_path, capsys):
    out = tmp_path / "res"
    old = old_folder(out)
    with open(tmp_path / "res.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        fh.write("4242\n")
        fh.flush()
        assert main(["reproduce", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    (line,) = err.splitlines()
    assert line.startswith(f"error: {tmp_path / 'res.lock'}: another run (pid 4242) is writing {out}")
    assert tree_hash(out) == old and leftovers(out) == []
    with pytest.raises(OutputError, match="another run"):
        with open(tmp_path / "res.lock", "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            with results_folder(out, REPRODUCE_FILES):
                pass


def test_record_save_is_atomic_and_returns_the_path(tmp_path, monkeypatch):
    rec = simulate(load_scenario("single_integrator"), load_params("paper", "single_integrator"))
    assert rec.save(tmp_path / "run1") == tmp_path / "run1.npz"
    assert rec.save(tmp_path / "run2.npz") == tmp_path / "run2.npz"
    assert rec.save(tmp_path / "run3.tar") == tmp_path / "run3.tar.npz"
    assert sorted(os.listdir(tmp_path)) == ["run1.npz", "run2.npz", "run3.tar.npz"]
    before = tree_hash(tmp_path)

    def broken(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError) as info:
        rec.save(tmp_path / "run1.npz")
    assert info.value.filename == str(tmp_path / "run1.npz")  # the message names the file
    assert tree_hash(tmp_path) == before  # the old file intact, no temporary left
    monkeypatch.undo()
    np.testing.assert_array_equal(Record.load(tmp_path / "run1.npz").state, rec.state)


def test_write_files_renames_only_when_all_are_written(tmp_path):
    (tmp_path / "a").write_text("old a")
    (tmp_path / "b").write_text("old b")
    before = tree_hash(tmp_path)

    def fail(fh):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_files({tmp_path / "a": lambda fh: fh.write(b"new a"), tmp_path / "b": fail})
    assert tree_hash(tmp_path) == before
    atomic_write(tmp_path / "a", lambda fh: fh.write(b"new a"))
    assert (tmp_path / "a").read_text() == "new a" and sorted(os.listdir(tmp_path)) == ["a", "b"]


def test_simulate_failing_half_way_leaves_its_old_files(tmp_path, monkeypatch, capsys):
    """simulate writes NAME.npz and two figures; a failure while drawing the second leaves all three old."""
    out = tmp_path / "o"
    assert main(["simulate", str(SCENARIOS_DIR / "unicycle.toml"), "--out", str(out)]) == 0
    capsys.readouterr()
    before = tree_hash(out)
    import cbf_lab.output.plotting as plotting

    def broken(record, *a, **kw):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(out / "unicycle_cbf_controls.png"))

    monkeypatch.setattr(plotting, "fig_cbf_controls", broken)
    assert main(["simulate", str(SCENARIOS_DIR / "unicycle.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {out / 'unicycle_cbf_controls.png'}: Read-only file system\n"
    assert tree_hash(out) == before


# ------------------------------------------------------------------ real processes, real signals
def _interrupt(out: Path, when, sig: int) -> tuple[subprocess.Popen, str, bool]:
    """Start reproduce, wait for the phase ``when`` (or a delay in s), send ``sig``."""
    proc = subprocess.Popen([*REPRODUCE, str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if isinstance(when, float):
        time.sleep(when)
        reached = proc.poll() is None
    else:
        reached = wait_for(when(out, proc.pid), proc)
    if reached:
        proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=120)
    return proc, stderr, reached


def test_signals_at_every_phase_leave_old_or_new(tmp_path):
    out = tmp_path / "res"
    old = old_folder(out)
    rng = random.Random(20261216)
    phases = [
        ("SIGKILL while staging fills", staging_has("single_integrator.npz"), signal.SIGKILL),
        ("SIGINT before staging (imports, validation)", 0.9, signal.SIGINT),
        ("SIGTERM when the staging folder appears", staging_has(), signal.SIGTERM),
        ("SIGTERM while figures are drawn", staging_has("fig2.png"), signal.SIGTERM),
        ("SIGINT when report.json is staged (next: the swap)", staging_has("report.json"), signal.SIGINT),
        ("SIGINT at a random moment", rng.uniform(0.5, 6.0), signal.SIGINT),
        ("SIGINT just after the swap", swapped, signal.SIGINT),
    ]
    outcomes = []
    for label, when, sig in phases:
        current = tree_hash(out)
        proc, stderr, reached = _interrupt(out, when, sig)
        state = assert_old_or_new(out, current)
        code = {signal.SIGKILL: -9, signal.SIGINT: 130, signal.SIGTERM: 143}[sig]
        # Once the new folder is in place the run may already be past main(): a signal then ends
        # the interpreter with Python's default SIGINT exit (-2), with the results complete.
        allowed = {code, 0, -sig} if state == "new" else {code}
        if isinstance(when, float):  # may land during the imports, before the CLI's handlers exist
            allowed.add(-sig)
        assert proc.returncode in allowed, (label, proc.returncode, stderr)
        if not isinstance(when, float) and sig != signal.SIGKILL:  # past the imports: one line, no traceback
            assert "Traceback" not in stderr, (label, stderr)
            if proc.returncode > 0:  # the CLI handled the signal: one line
                (line,) = stderr.splitlines()
                assert line.startswith("error: interrupted by"), (label, stderr)
            if proc.returncode:  # handled, or (new results already in) Python's default exit
                assert leftovers(out) == [], (label, leftovers(out))
        outcomes.append((label, reached, state))
    assert all(reached for _, reached, _ in outcomes[:4]), outcomes  # every targeted phase was hit
    # report.json is staged a few milliseconds before the swap: on a loaded machine the poller may
    # see it only once the run is over. Then the run completed, and its folder must be the new one.
    assert outcomes[4][1] or outcomes[4][2] == "new", outcomes
    # Up to the figures the run could only keep the old folder (the report.json phase is a few
    # milliseconds before the swap, so either is right there).
    assert [state for _, _, state in outcomes[:4]] == ["old"] * 4, outcomes
    # The last run swapped its results in; the SIGKILL's staging folder is long gone.
    assert outcomes[-1][1:] == (True, "new"), outcomes
    assert leftovers(out) == [] and old != tree_hash(out)


def test_two_runs_at_once_never_mix(tmp_path):
    out = tmp_path / "res"
    old_folder(out)
    procs = [subprocess.Popen([*REPRODUCE, str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [(p.wait(timeout=180), p.communicate()[1]) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    for code, err in results:
        assert "Traceback" not in err
        if code == 2:
            (line,) = err.splitlines()
            assert "another run (pid" in line and str(out) in line
    assert_complete_new(out)
    assert leftovers(out) == []


def test_a_ctrl_c_during_the_interpreters_shutdown_prints_nothing(tmp_path):
    """After the run (results complete), a SIGINT that lands while Python shuts down is ignored:
    no traceback from threading's or atexit's hooks, the run's own exit status. The SIGINT is
    sent from an atexit hook, the last moment of the interpreter's life."""
    hook = ("import atexit, os, runpy, signal, sys; "
            "atexit.register(lambda: os.kill(os.getpid(), signal.SIGINT)); "
            f"sys.argv = ['cbf_lab', 'simulate', {str(SCENARIOS_DIR / 'single_integrator.toml')!r}, "
            f"'--out', {str(tmp_path / 'out')!r}, '--no-figures']; "
            "runpy.run_module('cbf_lab', run_name='__main__', alter_sys=True)")
    done = subprocess.run([sys.executable, "-c", hook], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr, done.stderr
    assert (tmp_path / "out").is_dir()
