"""Every failure is one clear line with a non-zero exit status.

- Every ``OSError`` (out is a file, out under a file, a read-only folder, a full disk, a folder
  named ``x.toml``) is ``error: PATH: reason`` with status 2, never a traceback.
- A scenario file with a ``.txt`` or ``.TOML`` suffix is "not a .toml file".
- ``study --out FILE`` is refused before the study runs; a Dask scheduler that does not answer
  is one line within 10 s.
- :meth:`Record.load` names the file and the problem for an empty, truncated, foreign or
  inconsistent ``.npz``.
- ``simulate`` exits 3 (infeasible), 4 (solver failure), 5 (timed out), 6 (collision or NaN),
  with the reason in one line; ``--help`` documents the codes.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import tree_hash, write

import cbf_lab.study.runner as runner
from cbf_lab.cli import EXIT_CODES, main, run_outcome
from cbf_lab.controller import CLFCBFQP
from cbf_lab.errors import RecordError, SolverError
from cbf_lab.params import PARAMS_DIR, SCENARIOS_DIR, load_params
from cbf_lab.record import Record
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import simulate

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

S1 = SCENARIOS_DIR / "single_integrator.toml"


def status_of(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def one_line(capsys, prefix: str = "error: ") -> str:
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err, captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(prefix), captured.err
    return lines[0]


COMMANDS = {
    "reproduce": lambda out: ["reproduce", "--out", str(out)],
    "simulate": lambda out: ["simulate", str(S1), "--out", str(out)],
    "study": lambda out: ["study", "sampling", "--out", str(out), "--methods", "M8", "--no-progress"],
}


@pytest.fixture
def no_study(monkeypatch):
    """The study must be refused before it runs: calling it fails the test."""
    def refuse(*a, **kw):
        raise AssertionError("the study ran although --out was bad")
    monkeypatch.setattr(runner, "sampling_study", refuse)


# ------------------------------------------------------------------ OSError -> one line, status 2
@pytest.mark.parametrize("command", COMMANDS)
def test_out_is_a_file(tmp_path, capsys, no_study, command):
    out = write(tmp_path, "not a folder", "results")
    before = tree_hash(tmp_path)
    assert status_of(COMMANDS[command](out)) == 2
    assert one_line(capsys) == f"error: {out}: exists and is not a folder; --out must be a folder"
    assert tree_hash(tmp_path) == before


@pytest.mark.parametrize("command", COMMANDS)
def test_out_under_a_file(tmp_path, capsys, no_study, command):
    blocker = write(tmp_path, "a file", "results")
    before = tree_hash(tmp_path)
    assert status_of(COMMANDS[command](blocker / "deeper" / "out")) == 2
    line = one_line(capsys)
    assert line.startswith(f"error: {blocker}: is a file, so the folder {blocker / 'deeper' / 'out'} cannot"), line
    assert tree_hash(tmp_path) == before


@pytest.fixture
def read_only(tmp_path):
    """A folder nobody may write into (root ignores mode bits, so as root: the immutable flag)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "keep.txt").write_text("kept")
    if os.geteuid() == 0:
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(ro)]).returncode:
            pytest.skip("running as root without chattr +i: cannot make a read-only folder")
        yield ro
        subprocess.run(["chattr", "-i", str(ro)], check=True)
    else:
        ro.chmod(0o555)
        yield ro
        ro.chmod(0o755)


@pytest.mark.parametrize("command", COMMANDS)
def test_read_only_folder(read_only, capsys, no_study, command):
    before = tree_hash(read_only)
    assert status_of(COMMANDS[command](read_only / "out")) == 2
    assert one_line(capsys) == f"error: {read_only}: permission denied: the folder is not writable"
    assert tree_hash(read_only) == before


def test_read_only_parent_of_existing_results(read_only, capsys, tmp_path):
    """The results folder itself is writable, the folder holding it (for the lock and staging) is not."""
    subprocess.run(["chattr", "-i", str(read_only)], check=False) if os.geteuid() == 0 else read_only.chmod(0o755)
    (read_only / "res").mkdir()
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i", str(read_only)], check=True)
    else:
        read_only.chmod(0o555)
    before = tree_hash(read_only)
    assert status_of(COMMANDS["reproduce"](read_only / "res")) == 2
    line = one_line(capsys)
    assert line.startswith(f"error: {read_only / 'res.lock'}: "), line
    assert line.endswith(("Operation not permitted", "Permission denied")), line
    assert tree_hash(read_only) == before


@pytest.mark.parametrize("command", ["reproduce", "simulate"])
def test_full_disk(tmp_path, capsys, monkeypatch, command):
    out = tmp_path / "out"

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    assert status_of(COMMANDS[command](out)) == 2
    line = one_line(capsys)
    name = "single_integrator.npz"
    where = out.parent / f".{out.name}.staging-{os.getpid()}" / name if command == "reproduce" else out / name
    assert line == f"error: {where}: No space left on device"
    assert not (out / name).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == (["out.lock"] if command == "reproduce" else ["out"])


def test_a_folder_named_like_a_toml_file(tmp_path, capsys):
    folder = tmp_path / "x.toml"
    folder.mkdir()
    before = tree_hash(tmp_path)
    assert status_of(["simulate", str(folder), "--out", str(tmp_path / "o")]) == 2
    assert one_line(capsys) == (f"error: {folder}: key 'scenario' = {str(folder)!r}: is a folder, not a regular "
                                "file; give a .toml file")
    assert status_of(["reproduce", "--out", str(tmp_path / "o"), "--params", str(folder)]) == 2
    assert one_line(capsys) == (f"error: {folder}: key 'parameter_set' = {str(folder)!r}: is a folder, not a regular "
                                "file; give a .toml file")
    assert tree_hash(tmp_path) == before


@pytest.mark.parametrize("suffix", [".txt", ".TOML", ".Toml", ".toml.bak"])
def test_a_scenario_with_another_suffix_is_not_a_toml_file(tmp_path, capsys, suffix):
    src = write(tmp_path, S1.read_text(), f"mine{suffix}")
    before = tree_hash(tmp_path)
    assert status_of(["simulate", str(src), "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert line.startswith(f"error: {src}: key 'scenario' = '{src}': not a .toml file"), line
    assert "no such scenario" not in line
    assert tree_hash(tmp_path) == before


def test_a_parameter_file_with_another_suffix(tmp_path, capsys):
    src = write(tmp_path, (PARAMS_DIR / "paper.toml").read_text(), "mine.txt")
    assert status_of(["reproduce", "--out", str(tmp_path / "o"), "--params", str(src)]) == 2
    assert "key 'parameter_set'" in (line := one_line(capsys)) and "not a .toml file" in line


def test_a_silent_dask_scheduler_is_one_line_within_10_s(tmp_path, capsys):
    """A port that accepts connections and never speaks (distributed alone would wait forever)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    accepted: list[socket.socket] = []
    threading.Thread(target=lambda: [accepted.append(server.accept()[0]) for _ in range(8)], daemon=True).start()
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    start = time.monotonic()
    try:
        status = status_of(["study", "sampling", "--out", str(tmp_path / "o"), "--scheduler", address,
                            "--methods", "M8", "--no-progress"])
    finally:
        server.close()
        for conn in accepted:
            conn.close()
    assert time.monotonic() - start < 10.0
    assert status == 2
    assert one_line(capsys) == f"error: {address}: the Dask scheduler did not answer within 5 s"
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ Record.load
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    rec = simulate(load_scenario("unicycle"), load_params("paper", "unicycle"))
    path = rec.save(tmp_path_factory.mktemp("rec") / "good.npz")
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    return rec, path, arrays


def rewrite(tmp_path: Path, arrays: dict, name: str = "bad.npz", meta=None, **changes) -> Path:
    out = dict(arrays)
    if meta is not None:
        out["meta"] = np.array(json.dumps(meta))
    out.update(changes)
    path = tmp_path / name
    with open(path, "wb") as fh:
        np.savez(fh, **out)
    return path


def meta_of(arrays: dict) -> dict:
    return json.loads(str(arrays["meta"]))


def load_error(path: Path) -> str:
    with pytest.raises(RecordError) as info:
        Record.load(path)
    assert info.value.file == str(path)
    assert str(info.value).startswith(f"{path}: ")
    return info.value.problem


def test_load_round_trip_is_exact(saved):
    rec, path, _ = saved
    back = Record.load(path)
    assert back.params == rec.params
    np.testing.assert_array_equal(back.state, rec.state)


def test_load_empty_file(tmp_path):
    assert "empty file" in load_error(write(tmp_path, "", "empty.npz"))


def test_load_truncated_file(tmp_path, saved):
    _, path, _ = saved
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 10, 30):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(data[:cut])
        assert "truncated or corrupt" in load_error(bad), cut


def test_load_corrupt_member(tmp_path, saved):
    _, path, _ = saved
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(64)  # zeros over compressed data
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(bytes(data))
    assert "truncated or corrupt" in load_error(bad) or "not a saved record" in load_error(bad)


def test_load_foreign_files(tmp_path):
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.arange(3))
    assert "no 'meta' entry" in load_error(foreign)
    text = write(tmp_path, "time,x\n0,1\n", "text.npz")
    assert "not a saved record" in load_error(text)
    npy = tmp_path / "array.npz"
    with open(npy, "wb") as fh:
        np.save(fh, np.arange(3))
    assert "single .npy array" in load_error(npy)


def test_load_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        Record.load(tmp_path / "nope.npz")


@pytest.mark.parametrize("edit, words", [
    (lambda m: m.pop("outcome"), "meta has no 'outcome'"),
    (lambda m: m.update(outcome_step="3"), "meta 'outcome_step' = '3' is not a int"),
    (lambda m: m.update(outcome_step=True), "meta 'outcome_step' = True is not a int"),
    (lambda m: m.update(outcome="crashed"), "outcome 'crashed' is not one of"),
    (lambda m: m.update(outcome_step=10_000), "outcome_step 10000 is outside"),
    (lambda m: m.update(surprise=1), "meta has unknown key 'surprise'"),
    (lambda m: m.update(dynamics="hovercraft"), "dynamics 'hovercraft'"),
    (lambda m: m["params"].update(alpha=-1.0), "meta.params.alpha = -1.0"),
    (lambda m: m["params"].update(nonsense=1), "meta.params has unknown key 'nonsense'"),
    (lambda m: m["params"].pop("alpha"), "meta.params is incomplete"),
    (lambda m: m.update(n_obstacles=3), "array 'obstacle_outline_2' is missing"),
    (lambda m: m["obstacle_names"].pop(), "array 'min_h' has shape"),
    (lambda m: m["control_units"].pop(), "control units for 2 control names"),
])
def test_load_inconsistent_meta(tmp_path, saved, edit, words):
    _, _, arrays = saved
    meta = meta_of(arrays)
    edit(meta)
    assert words in load_error(rewrite(tmp_path, arrays, meta=meta))


def test_load_meta_not_json(tmp_path, saved):
    _, _, arrays = saved
    bad = rewrite(tmp_path, {**arrays, "meta": np.array("{not json")})
    assert "'meta' is not valid JSON" in load_error(bad)


@pytest.mark.parametrize("key, change, words", [
    ("state", lambda a: a[:-1], "array 'state' has shape"),
    ("t", lambda a: a[:-1], "array 'state' has shape"),
    ("control", lambda a: a[:-2], "array 'control' has shape"),
    ("min_h", lambda a: a[:, :1], "array 'min_h' has shape"),
    ("clearance", lambda a: a[1:], "array 'clearance' has shape"),
    ("obstacle_position", lambda a: a[:, :, :1], "array 'obstacle_position' has shape"),
    ("step_time", lambda a: a[:3], "array 'step_time' has shape"),
    ("goal", lambda a: a[:1], "array 'goal' has shape (1,); expected (2,)"),
    ("t", lambda a: np.zeros((0,)), "array 't' has shape (0,)"),
    ("state", lambda a: a.astype(str), "array 'state' has shape"),
    ("collision_owner", lambda a: a + 5, "'collision_owner' names obstacles outside 0..1"),
    ("robot_vertices", lambda a: a[:2], "array 'robot_vertices' has shape (2, 2)"),
])
def test_load_mismatched_arrays(tmp_path, saved, key, change, words):
    """Refused on load, with the array and the shapes, not found by an IndexError later."""
    _, _, arrays = saved
    problem = load_error(rewrite(tmp_path, arrays, **{key: change(arrays[key])}))
    assert words in problem, problem


# ------------------------------------------------------------------ simulate's exit statuses
def test_help_documents_the_exit_statuses(capsys):
    assert status_of(["simulate", "--help"]) == 0
    text = capsys.readouterr().out
    assert EXIT_CODES.splitlines()[0] in text
    for code, word in ((0, "arrived"), (2, "bad input"), (3, "infeasible"), (4, "failed"), (5, "timed out"),
                       (6, "overlapped"), (130, "SIGINT")):
        assert any(line.strip().startswith(f"{code} ") and word in line for line in text.splitlines()), (code, word)
    assert "143 by SIGTERM" in text


def test_solver_failure_exits_4_with_the_reason(tmp_path, capsys, monkeypatch):
    real = CLFCBFQP.solve

    def failing(self, x, goal, rows, step=-1):
        if step == 5:
            raise SolverError("backend failed", step=step, state=x, min_h=float(rows.h.min()), status="backend 'daqp': exitflag -7")
        return real(self, x, goal, rows, step=step)

    monkeypatch.setattr(CLFCBFQP, "solve", failing)
    out = tmp_path / "o"
    assert status_of(["simulate", str(S1), "--out", str(out)]) == 4
    line = one_line(capsys, prefix=f"{S1}: solver failure: backend failed at step 5 (state [")
    assert "smallest h" in line and "exitflag -7" in line
    rec = Record.load(out / "single_integrator.npz")
    assert rec.outcome == "solver_failure" and rec.outcome_step == 5 and rec.steps == 5


def test_timed_out_exits_5_with_the_reason(tmp_path, capsys):
    text = (PARAMS_DIR / "paper.toml").read_text()
    assert "t_max = 20.0" in text
    short = write(tmp_path, text.replace("t_max = 20.0", "t_max = 1.0", 1), "short.toml")
    assert status_of(["simulate", str(S1), "--out", str(tmp_path / "o"), "--params", str(short)]) == 5
    line = one_line(capsys, prefix=f"{S1}: timed out while moving:")
    assert "t_max = 1 s (10 steps)" in line and "distance to the goal" in line
    assert (tmp_path / "o" / "single_integrator.npz").is_file()


def test_non_finite_run_is_unsafe_whatever_its_outcome():
    rec = simulate(load_scenario("single_integrator"), load_params("paper", "single_integrator"))
    assert run_outcome(rec) == (0, "")
    h = rec.min_h.copy()
    h[7, 1] = np.nan
    assert run_outcome(dataclasses.replace(rec, min_h=h)) == (6, "invalid run: NaN in h at step 7 (obstacle rectangle)")
    clearance = rec.clearance.copy()
    clearance[3, 0] = -0.2
    status, reason = run_outcome(dataclasses.replace(rec, clearance=clearance, outcome="timed_out"))
    assert status == 6 and reason.startswith("collided with circle at step 3 (t = 0.3 s): exact clearance < -1e-06 m; "
                                             "deepest -0.200 m")


def test_a_closed_scheduler_port_is_one_line_naming_the_address(tmp_path, capsys):
    """Nothing listens there: distributed's own message, said as the scheduler address's error."""
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    address = f"tcp://127.0.0.1:{probe.getsockname()[1]}"
    probe.close()  # the port is now closed
    status = status_of(["study", "bakeoff", "--out", str(tmp_path / "o"), "--scheduler", address,
                        "--methods", "M8", "--escape", "none", "--sets", "paper", "--no-progress"])
    assert status == 2
    line = one_line(capsys)
    # distributed retries a refused connection until its timeout: which of the two ends first
    # depends on the machine's load, and both say what is wrong with that address
    assert line.startswith(f"error: {address}: "), line
    assert ("no Dask scheduler could be reached there (" in line and "check the" in line) or \
        line.endswith("the Dask scheduler did not answer within 5 s"), line
    assert not (tmp_path / "o").exists()
