"""Command line: ``reproduce`` and ``simulate`` outputs, and one-line errors with exit status 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbf_lab.cli import main
from cbf_lab.params import SCENARIOS_DIR

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

FIGS = [f"fig{i}.png" for i in range(1, 6)]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SCENARIO_KEYS = {"arrived", "arrival_time_s", "steps", "min_h", "min_h_overall", "min_clearance", "u_min",
                 "u_max", "bounds_respected", "step_time_ms", "solver"}
DIMS = {"single_integrator": (2, 2, 2), "unicycle": (3, 2, 2)}  # n, m, n_obs


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    status = main(["reproduce", "--out", str(out)])
    return status, out


def test_reproduce_returns_zero_and_writes_everything(reproduced):
    status, out = reproduced
    assert status == 0
    for name in [*FIGS, "single_integrator.npz", "unicycle.npz", "report.md", "report.json"]:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
    for name in FIGS:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC, name


def test_report_json_shape(reproduced):
    _, out = reproduced
    report = json.loads((out / "report.json").read_text())
    assert set(report["scenarios"]) == {"single_integrator", "unicycle"}
    for key, summary in report["scenarios"].items():
        assert SCENARIO_KEYS <= set(summary), key
        assert set(summary["step_time_ms"]) >= {"mean", "median", "p95", "max"}
        assert summary["arrived"] is True
        assert summary["bounds_respected"] is True
        n_obs = DIMS[key][2]
        assert len(summary["min_h"]) == n_obs and len(summary["min_clearance"]) == n_obs
        assert summary["min_h_overall"] == pytest.approx(min(summary["min_h"]))
        assert summary["min_h_overall"] > 0
        st = summary["step_time_ms"]
        assert 0 < st["median"] <= st["p95"] <= st["max"] and 0 < st["mean"] <= st["max"]
        assert isinstance(summary["solver"], str) and summary["solver"]
    # The paper's timings (C4, C9: 0.0116 s and 0.018 s)
    assert report["paper"]["step_time_ms"] == {"single_integrator": 11.6, "unicycle": 18.0}


def test_report_agrees_with_records(reproduced):
    _, out = reproduced
    report = json.loads((out / "report.json").read_text())
    for key, (n, m, n_obs) in DIMS.items():
        with np.load(out / f"{key}.npz", allow_pickle=False) as data:
            t, state, control = data["t"], data["state"], data["control"]
            min_h, clearance, obs = data["min_h"], data["clearance"], data["obstacle_position"]
        K = t.shape[0]
        assert t.shape == (K,)
        assert state.shape == (K, n)
        assert control.shape == (K - 1, m)
        assert min_h.shape == (K - 1, n_obs)
        assert clearance.shape == (K, n_obs)
        assert obs.shape == (K, n_obs, 2)
        s = report["scenarios"][key]
        assert s["steps"] == K - 1
        assert s["arrival_time_s"] == pytest.approx(t[-1])
        np.testing.assert_allclose(s["min_h"], min_h.min(axis=0))
        np.testing.assert_allclose(s["min_clearance"], clearance.min(axis=0))
        np.testing.assert_allclose(s["u_min"], control.min(axis=0))
        np.testing.assert_allclose(s["u_max"], control.max(axis=0))


def test_report_md_lists_the_claims(reproduced):
    _, out = reproduced
    text = (out / "report.md").read_text()
    for claim in ("C1", "C2", "C3", "C4", "C6", "C7", "C8", "C9", "C11", "C12"):
        assert f"| {claim} |" in text, claim


def test_simulate_file_writes_its_files(tmp_path, capsys):
    src = SCENARIOS_DIR / "unicycle.toml"
    out = tmp_path / "sim"
    assert main(["simulate", str(src), "--out", str(out)]) == 0
    for name in ("unicycle.npz", "unicycle_snapshots.png", "unicycle_cbf_controls.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    with np.load(out / "unicycle.npz", allow_pickle=False) as data:
        assert data["state"].shape[1] == 3
    assert capsys.readouterr().err == ""


def test_simulate_file_with_an_infeasible_first_step(tmp_path, capsys):
    """A run that is infeasible at step 0 is a recorded outcome, not bad input, and not a crash:
    a 2 m x 4 m wall 0.05 m from the robot, closing at 50 m/s. The record is written, the
    reason (step, state, smallest h, backend status) is one line, and the exit status is 3."""
    text = (SCENARIOS_DIR / "single_integrator.toml").read_text()
    text = text[: text.index("[[obstacles]]")].replace('name = "single_integrator"', 'name = "crush"', 1)
    text += '[[obstacles]]\nname = "wall"\nshape = "rectangle"\ncenter = [2.55, 0.75]\nsize = [2.0, 4.0]\nvelocity = [-50.0, 0.0]\n'
    src = tmp_path / "crush.toml"
    src.write_text(text)
    out = tmp_path / "o"
    status = main(["simulate", str(src), "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 3, captured.err
    assert "infeasible" in captured.out
    (line,) = captured.err.splitlines()
    assert line.startswith(f"{src}: infeasible:"), line
    for part in ("at step 0", "state [0.7667 0.7667]", "smallest h 0.05 m", "backend 'daqp'"):
        assert part in line, (part, line)
    assert (out / "crush.npz").is_file()
    with np.load(out / "crush.npz", allow_pickle=False) as data:
        assert data["control"].shape == (0, 2)


# ---------------------------------------------------------------- bad input
def assert_one_error_line(capsys):
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error:"), err
    return lines[0]


def test_missing_file(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    assert main(["simulate", str(missing), "--out", str(tmp_path / "o")]) == 2
    line = assert_one_error_line(capsys)
    assert "nope.toml" in line


def test_misspelled_key(tmp_path, capsys):
    text = (SCENARIOS_DIR / "single_integrator.toml").read_text().replace("velocity = [0.0, -0.7]", "velocty = [0.0, -0.7]")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    assert main(["simulate", str(bad), "--out", str(tmp_path / "o")]) == 2
    line = assert_one_error_line(capsys)
    assert "velocty" in line and "bad.toml" in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("command", ["simulate", "reproduce"])
def test_unknown_params(tmp_path, capsys, command):
    argv = ["simulate", str(SCENARIOS_DIR / "single_integrator.toml")] if command == "simulate" else ["reproduce"]
    assert main([*argv, "--out", str(tmp_path / "o"), "--params", "nonsense"]) == 2
    line = assert_one_error_line(capsys)
    assert "nonsense" in line


def test_progress_line_flags_a_collision(tmp_path, capsys):
    """A run whose robot body overlaps an obstacle says so and exits 6; a clean run does neither."""
    assert main(["simulate", str(SCENARIOS_DIR / "large_obstacle.toml"), "--out", str(tmp_path)]) == 6
    captured = capsys.readouterr()
    assert "COLLISION" in captured.out
    assert "collided with diamond at step" in captured.err and "exact clearance < -1e-06 m; deepest -" in captured.err
    assert "large_obstacle: collided at step" in captured.out
    assert main(["simulate", str(SCENARIOS_DIR / "single_integrator.toml"), "--out", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "COLLISION" not in captured.out and captured.err == ""
