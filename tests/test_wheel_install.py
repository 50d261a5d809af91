"""The package works as a user installs it: a wheel, installed non-editable into a fresh venv.

The module fixture copies the repository's working tree (without .venv, .git, results, notebooks)
into a temporary folder, builds a wheel there with ``python -m build --wheel`` (an isolated build,
as on a fresh clone; the checkout itself is not touched), creates a fresh venv with no packages
and installs the wheel into it with pip, which resolves the core dependencies from pip's cache or
PyPI (``--no-compile``: modules are byte-compiled when first imported, which saves about 10 s of
CPU, since most of numpy, scipy and matplotlib is never imported). Every command then runs from a temporary directory outside the repository, with no
PYTHONPATH, so ``cbf_lab`` can only come from the new venv.

Marked ``slow`` (about 30 s on the project's 2-core machine when idle, most of it pip unpacking
numpy, scipy and matplotlib; 1.5-2 min when the machine is busy); ``make test`` runs it,
``pytest -m "not slow"`` leaves it out.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cbf_lab import Record, load_params, load_scenario, simulate
from test_core_imports import CORE_PROBE, run_probe

pytestmark = [pytest.mark.slow, pytest.mark.numbers]

ROOT = Path(__file__).resolve().parent.parent
#: Top-level entries of the checkout that a wheel build does not need (or that a build makes).
SKIP_TOP = {".venv", ".git", "build", "dist", "results", ".pytest_cache", "notebooks"}
CLAIMS = [f"C{i}" for i in range(1, 13)]
FIGS = [f"fig{i}.png" for i in range(1, 6)]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _ignore(folder: str, names: list[str]) -> set[str]:
    skip = {n for n in names if n in ("__pycache__", ".ipynb_checkpoints") or n.endswith(".egg-info")}
    if Path(folder) == ROOT:
        skip |= SKIP_TOP & set(names)
    return skip


def _run(cmd: list[str], timeout: float, **kwargs) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kwargs)
    assert proc.returncode == 0, (f"{' '.join(map(str, cmd))} failed (exit {proc.returncode}):\n"
                                  f"{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}")
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Iterator[SimpleNamespace]:
    """Build the wheel, install it into a fresh venv; return the paths and the environment to run in."""
    base = tmp_path_factory.mktemp("wheel")
    src, dist, venv, work = base / "src", base / "dist", base / "venv", base / "elsewhere"
    shutil.copytree(ROOT, src, symlinks=True, ignore=_ignore)
    _run([sys.executable, "-m", "build", "--wheel", "--outdir", str(dist), str(src)], timeout=600)
    wheels = sorted(dist.glob("cbf_lab-*.whl"))
    assert len(wheels) == 1, wheels
    # A venv with nothing in it; the project venv's pip installs into it (pip --python).
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], timeout=120)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-input", "--no-compile",
          "--disable-pip-version-check", str(wheels[0])], timeout=900)
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(MPLBACKEND="Agg", MPLCONFIGDIR=str(base / "mplconfig"), PYTHONNOUSERSITE="1")
    yield SimpleNamespace(wheel=wheels[0], venv=venv, python=str(python), work=work, env=env)
    shutil.rmtree(base)  # the venv is about 400 MB; pytest would keep the last three


def _cli(installed: SimpleNamespace, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    cmd = [installed.python, "-m", "cbf_lab", *args]
    if check:
        return _run(cmd, timeout=600, cwd=installed.work, env=installed.env)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=installed.work, env=installed.env)


def test_work_directory_is_outside_the_repository(installed) -> None:
    assert not installed.work.resolve().is_relative_to(ROOT)
    assert not (installed.work / "cbf_lab").exists()


def test_wheel_ships_every_data_file_and_nothing_but_the_package(installed) -> None:
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    data = {p.relative_to(ROOT).as_posix() for p in (ROOT / "cbf_lab" / "data").rglob("*")
            if p.is_file() and "__pycache__" not in p.parts}
    assert data, "no package data found in the checkout"
    assert data <= names, f"package data missing from the wheel: {sorted(data - names)}"
    assert all(n.startswith(("cbf_lab/", "cbf_lab-")) for n in names), sorted(names)
    # the course's hidden tests (grading/) and the instructor notebooks never ship
    assert not any(n.startswith(("grading/", "notebooks/")) or n.endswith(".ipynb") for n in names)


#: Solution lines the library or a self-check's hint also writes, word for word: too common to be a
#: solution (a difference, one rotation, an append, a matrix row). Every other one must not ship.
COMMON_LINES = {"d = x - c", "R = frames.rotation(theta)", "dx, dy = goal[0] - x[0], goal[1] - x[1]",
                "states.append(x)", "[0.0, 1.0]])",
                "e = x - goal", "if k <= 0:", "for k in range(n):", 'if sharing == "reciprocal":'}


def test_the_wheel_holds_no_solution_line_and_no_answer_key(installed) -> None:
    import nbformat

    from cbf_lab.course.edition import distinctive_solution_lines

    secrets = {line for nb in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
               for line in distinctive_solution_lines(nbformat.read(nb, as_version=4))} - COMMON_LINES
    assert len(secrets) >= 50, len(secrets)  # something to look for
    with zipfile.ZipFile(installed.wheel) as wheel:
        text = {n: wheel.read(n).decode("utf-8", errors="replace") for n in wheel.namelist()}
    leaked = sorted((line, n) for line in secrets for n, t in text.items() if line in t)
    assert not leaked, leaked[:5]
    # the hidden tests' multiple-choice keys and hints decide grades: not in the wheel either
    from cbf_lab.course.grading import load_hidden

    hints = [hint for _, _, by_letter in load_hidden(ROOT / "grading").CHOICES.values() for hint in by_letter.values()]
    assert hints, "no multiple-choice hints found in grading/tests.py"
    assert not [h for h in hints if any(h in t for t in text.values())]


def test_import_comes_from_the_venv_and_loads_no_notebook_library(installed) -> None:
    result = run_probe(installed.python, CORE_PROBE, cwd=str(installed.work), env=installed.env)
    assert Path(result["file"]).resolve().is_relative_to(installed.venv.resolve()), result["file"]
    assert result["loaded"] == [], f"the installed core imported {result['loaded']}"


def test_reproduce_from_another_directory(installed) -> None:
    out = installed.work / "reproduce"
    _cli(installed, "reproduce", "--out", str(out))
    for name in [*FIGS, "single_integrator.npz", "unicycle.npz", "report.md", "report.json"]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in FIGS:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC, name
    report = json.loads((out / "report.json").read_text())
    assert [c["id"] for c in report["claims"]] == CLAIMS
    for claim in report["claims"]:
        assert claim["paper"] and claim["measured"] and claim["verdict"], claim
    assert all(report["scenarios"][key]["arrived"] for key in ("single_integrator", "unicycle"))
    # The installed package computes what the checkout computes.
    for key in ("single_integrator", "unicycle"):
        here = simulate(load_scenario(key), load_params("paper", key))
        there = Record.load(out / f"{key}.npz")
        assert there.state.shape == here.state.shape, key
        np.testing.assert_allclose(there.state, here.state, rtol=0, atol=1e-9, err_msg=key)
        np.testing.assert_allclose(there.control, here.control, rtol=0, atol=1e-9, err_msg=key)


def test_simulate_a_shipped_scenario_by_name_and_by_its_resource_path(installed) -> None:
    _cli(installed, "simulate", "unicycle", "--out", str(installed.work / "by_name"))
    path = run_probe(installed.python, "import json; from importlib.resources import files; "
                     "print(json.dumps({'path': str(files('cbf_lab') / 'data' / 'scenarios' / 'crossing.toml')}))",
                     cwd=str(installed.work), env=installed.env)["path"]
    assert Path(path).resolve().is_relative_to(installed.venv.resolve()), path
    _cli(installed, "simulate", path, "--out", str(installed.work / "by_path"))
    for folder, name in (("by_name", "unicycle"), ("by_path", "crossing")):
        for suffix in (".npz", "_snapshots.png", "_cbf_controls.png"):
            f = installed.work / folder / f"{name}{suffix}"
            assert f.is_file() and f.stat().st_size > 0, f
        assert Record.load(installed.work / folder / f"{name}.npz").scenario == name


def test_unknown_scenario_lists_the_shipped_ones(installed) -> None:
    proc = _cli(installed, "simulate", "no_such_scenario", "--out", str(installed.work / "none"), check=False)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert "known: crossing, large_obstacle, single_integrator, unicycle" in lines[0], lines[0]
