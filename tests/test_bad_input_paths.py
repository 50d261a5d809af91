"""Output paths are safe.

A scenario ``name`` names the output files and is never a path; ``--out ""`` and
``--solver ""`` (or a backend that is not installed) are refused. Every case checks the exit
status or the exception type, that the message names the file, key and value, that no
traceback is printed, and that nothing was written (a hash of the whole temporary tree).

Only regular files are read (a FIFO is refused without blocking), and a file that is
not UTF-8 (a byte-order mark, UTF-16, a stray byte) is refused with the file and the encoding.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from helpers import assert_names, tree_hash, write

from cbf_lab.cli import main
from cbf_lab.errors import ScenarioError
from cbf_lab.files import NAME_MAX, safe_name
from cbf_lab.params import SCENARIOS_DIR
from cbf_lab.scenario import load_scenario

S1 = (SCENARIOS_DIR / "single_integrator.toml").read_text()
ESCAPE = "../" * 2 + "escaped"  # two folders up from --out
BAD_NAMES = [ESCAPE, "/tmp/absolute", "", ".hidden", "a/b", "..", "a..b", "-dash", "x" * (NAME_MAX + 1),
             "sp ace", "tab\tname", "new\nline", "ü-umlaut"]


def with_name(name: str) -> str:
    """The S1 scenario file with another ``name`` (TOML basic string, escaped)."""
    escaped = name.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    assert 'name = "single_integrator"' in S1
    return S1.replace('name = "single_integrator"', f'name = "{escaped}"', 1)


def one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), captured.err
    return lines[0]


@pytest.mark.parametrize("name", BAD_NAMES)
def test_safe_name_refuses(name):
    with pytest.raises(ScenarioError) as info:
        safe_name(name, "my.toml")
    assert_names(info.value, "my.toml", "name", name)
    assert "plain file name" in str(info.value)


@pytest.mark.parametrize("name", [None, 3, ["a"]])
def test_safe_name_refuses_non_strings(name):
    with pytest.raises(ScenarioError) as info:
        safe_name(name, "my.toml")
    assert_names(info.value, "my.toml", "name", name)


@pytest.mark.parametrize("name", ["s1", "single_integrator", "My-Run.v2", "0", "x" * NAME_MAX])
def test_safe_name_accepts_plain_names(name):
    assert safe_name(name, "my.toml") == name


@pytest.mark.parametrize("name", [ESCAPE, "/tmp/absolute", "", ".hidden"])
def test_loader_refuses_a_path_as_name(tmp_path, name):
    path = write(tmp_path, with_name(name))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "name", name)


@pytest.mark.parametrize("name", [ESCAPE, "ABSOLUTE", "", ".hidden"])
def test_simulate_refuses_a_path_as_name_and_writes_nothing(tmp_path, capsys, name):
    work = tmp_path / "work"
    work.mkdir()
    name = str(tmp_path / "abs" / "x") if name == "ABSOLUTE" else name
    src = write(work, with_name(name), "scenario.toml")
    out = work / "deep" / "out"
    before = tree_hash(tmp_path)
    assert main(["simulate", str(src), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert str(src) in line and "'name'" in line and repr(name) in line, line
    assert tree_hash(tmp_path) == before


@pytest.mark.parametrize("argv, words", [
    (["reproduce", "--out", ""], ["--out", "empty"]),
    (["simulate", str(SCENARIOS_DIR / "single_integrator.toml"), "--out", ""], ["--out", "empty"]),
    (["study", "sampling", "--out", ""], ["--out", "empty"]),
    (["reproduce", "--out", "OUT", "--solver", ""], ["--solver", "empty"]),
    (["simulate", str(SCENARIOS_DIR / "single_integrator.toml"), "--out", "OUT", "--solver", ""], ["--solver", "empty"]),
    (["reproduce", "--out", "OUT", "--params", ""], ["--params", "empty"]),
    (["simulate", "", "--out", "OUT"], ["scenario", "empty"]),
    (["reproduce", "--out", "OUT", "--solver", "nosuch"], ["--solver", "'nosuch'", "daqp"]),
    (["simulate", str(SCENARIOS_DIR / "unicycle.toml"), "--out", "OUT", "--solver", "nosuch"], ["--solver", "'nosuch'"]),
    (["reproduce", "--out", "OUT", "--solver", "proxqp"], ["--solver", "'proxqp'"]),
])
def test_empty_or_unknown_options_are_refused(tmp_path, monkeypatch, capsys, argv, words):
    """Run from inside tmp_path: ``--out ""`` would otherwise mean the current folder."""
    monkeypatch.chdir(tmp_path)
    argv = [str(tmp_path / "OUT") if a == "OUT" else a for a in argv]
    before = tree_hash(tmp_path)
    assert status_of(argv) == 2
    line = one_error_line(capsys)
    for word in words:
        assert word in line, (word, line)
    assert tree_hash(tmp_path) == before


def status_of(argv: list[str]) -> int:
    """The exit status of ``python -m cbf_lab ARGV`` (argparse errors exit through SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_solver_of_the_parameter_file_is_checked_before_writing(tmp_path, capsys):
    params = (SCENARIOS_DIR.parent / "params" / "paper.toml").read_text()
    assert 'solver = "daqp"' in params
    bad = write(tmp_path, params.replace('solver = "daqp"', 'solver = "qpoases"', 1), "mine.toml")
    before = tree_hash(tmp_path)
    assert main(["reproduce", "--out", str(tmp_path / "res"), "--params", str(bad)]) == 2
    line = one_error_line(capsys)
    assert "'qpoases'" in line and "solver" in line, line
    assert tree_hash(tmp_path) == before


def test_real_process_refuses_a_path_name_with_one_line(tmp_path):
    """The same through ``python -m cbf_lab`` in a subprocess: exit 2, one line, no file outside."""
    src = write(tmp_path, with_name(ESCAPE), "s.toml")
    before = tree_hash(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "cbf_lab", "simulate", str(src), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    (line,) = proc.stderr.splitlines()
    assert repr(ESCAPE) in line and "'name'" in line and str(src) in line
    assert tree_hash(tmp_path) == before
    assert not list(tmp_path.parent.glob("escaped*"))  # where the name would have put escaped.npz


# ---------------------------------------------------------------- what a file is, and its encoding
S1_BYTES = (SCENARIOS_DIR / "single_integrator.toml").read_bytes()
PAPER_BYTES = (SCENARIOS_DIR.parent / "params" / "paper.toml").read_bytes()

ENCODINGS = [
    ("utf8-bom", lambda b: b"\xef\xbb\xbf" + b, "starts with a UTF-8 byte-order mark; save it as UTF-8 without BOM"),
    ("utf16-bom", lambda b: b.decode().encode("utf-16"), "starts with a UTF-16 byte-order mark; save it as UTF-8"),
    ("utf16be-bom", lambda b: b"\xfe\xff" + b.decode().encode("utf-16-be"), "starts with a UTF-16 byte-order mark"),
    ("utf32-bom", lambda b: b.decode().encode("utf-32"), "starts with a UTF-32 byte-order mark"),
    ("utf16-no-bom", lambda b: b.decode().encode("utf-16-le"), "a NUL byte at offset 1"),
    ("bad-byte", lambda b: b[:12] + b"\xff" + b[12:], "not UTF-8 text (byte 0xff at offset 12); save it as UTF-8"),
    ("latin-1", lambda b: b"# S\xfcd\n" + b, "not UTF-8 text (byte 0xfc at offset 3)"),
]


@pytest.mark.parametrize("make, words", [(m, w) for _, m, w in ENCODINGS], ids=[i for i, _, _ in ENCODINGS])
@pytest.mark.parametrize("role", ["scenario", "params", "seeds"])
def test_a_file_that_is_not_utf8_is_named(tmp_path, capsys, role, make, words):
    source = {"scenario": S1_BYTES, "params": PAPER_BYTES, "seeds": b"single_integrator = [0]\n"}[role]
    path = tmp_path / "enc.toml"
    assert make(source) != source
    path.write_bytes(make(source))
    out = tmp_path / "out"
    argv = {"scenario": ["simulate", str(path), "--out", str(out)],
            "params": ["reproduce", "--out", str(out), "--params", str(path)],
            "seeds": ["study", "sampling", "--out", str(out), "--seeds", str(path), "--n-jobs", "1"]}[role]
    before = tree_hash(tmp_path)
    assert status_of(argv) == 2
    line = one_error_line(capsys)
    assert line.startswith(f"error: {path}: ") and words in line, line
    assert tree_hash(tmp_path) == before


def test_a_bom_free_utf8_file_with_non_ascii_text_is_read(tmp_path):
    path = tmp_path / "umlaut.toml"
    path.write_bytes(S1_BYTES.replace(b'title = "S1', 'title = "Süd S1'.encode(), 1))
    assert load_scenario(path).title.startswith("Süd S1")


@pytest.mark.parametrize("role", ["scenario", "params", "seeds"])
def test_a_fifo_is_refused_without_blocking(tmp_path, role):
    """A named pipe no one writes to: refused at once (os.stat before opening), in a real process with a timeout."""
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    out = tmp_path / "out"
    argv = {"scenario": ["simulate", str(fifo), "--out", str(out)],
            "params": ["reproduce", "--out", str(out), "--params", str(fifo)],
            "seeds": ["study", "sampling", "--out", str(out), "--seeds", str(fifo), "--n-jobs", "1"]}[role]
    before = tree_hash(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "cbf_lab", *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    (line,) = proc.stderr.splitlines()
    assert line.startswith(f"error: {fifo}: ") and "is a FIFO (named pipe), not a regular file" in line, line
    assert tree_hash(tmp_path) == before


def test_a_fifo_that_appears_after_the_check_does_not_block(tmp_path, monkeypatch):
    """The race: the path passed os.stat as a regular file and is a FIFO when opened (O_NONBLOCK, then fstat)."""
    import cbf_lab.config as config

    fifo = tmp_path / "late.toml"
    os.mkfifo(fifo)
    real_stat = os.stat
    regular = real_stat(SCENARIOS_DIR / "single_integrator.toml")
    monkeypatch.setattr(config.os, "stat", lambda p, *a, **k: regular if str(p) == str(fifo) else real_stat(p, *a, **k))
    with pytest.raises(ScenarioError) as info:
        config.read_text_file(fifo, "scenario")
    assert "is a FIFO (named pipe), not a regular file" in str(info.value)


def test_a_fifo_record_is_refused(tmp_path):
    from cbf_lab.errors import RecordError
    from cbf_lab.record import Record

    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    with pytest.raises(RecordError, match="is a FIFO"):
        Record.load(fifo)
