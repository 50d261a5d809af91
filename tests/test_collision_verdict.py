"""One collision verdict, computed in one place (:mod:`cbf_lab.verdict`).

A run whose exact whole-body clearance goes below ``-COLLISION_TOL`` (1e-6 m) is "collided",
from Python, through ``Record.load``, in ``summary()``, in the report, in the study rows and
in the CLI (exit 6), and never "arrived". The three runs of the issue: S1 with M = 4 (drives
through the circle and "arrived"), ``large_obstacle`` with M = 3 (through the diamond) and an
exact-CBF run that starts inside an obstacle ("deadlocked"). A touch within the tolerance is not
a collision, at the same tolerance everywhere; a saved file whose stored verdict disagrees with
its arrays is refused; a file written before the verdict loads with the recomputed one.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cbf_lab import Record, load_params, load_scenario, simulate
from cbf_lab.cli import EXIT_CODES, main, run_outcome
from cbf_lab.errors import RecordError
from cbf_lab.study.bakeoff import BakeoffResult
from cbf_lab.output.plotting import verdict_note
from cbf_lab.output.report import claims
from cbf_lab.params import PARAMS_DIR
from cbf_lab.record import LOOP_OUTCOMES, OUTCOMES
from cbf_lab.study.results import RunResult
from cbf_lab.verdict import COLLISION_TOL, VERDICT_VERSION, collided, collision

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

TOL = COLLISION_TOL


def s1_m4() -> Record:
    """The issue's snippet: S1 with 4 points per obstacle drives its body through the circle."""
    return simulate(load_scenario("single_integrator"),
                    dataclasses.replace(load_params("paper", "single_integrator"), M=4))


def large_m3() -> Record:
    scenario = load_scenario("large_obstacle")
    return simulate(scenario, dataclasses.replace(load_params("paper", scenario.dynamics), M=3))


def exact_inside() -> Record:
    """S1 under the exact CBF with the circle moved onto the robot's start (a scenario file refuses that)."""
    s = load_scenario("single_integrator")
    circle = dataclasses.replace(s.obstacles[0], position=s.start + np.array([0.3, 0.2]))
    return simulate(dataclasses.replace(s, obstacles=(circle, s.obstacles[1]), allow_start_overlap=True),
                    load_params("paper", "single_integrator"), cbf="exact")


#: (builder, obstacle first hit, first step in collision, how the loop ended, deepest clearance to 1 cm)
CASES = {
    "s1_m4": (s1_m4, "circle", 14, "arrived", -1.10),
    "large_obstacle_m3": (large_m3, "diamond", 18, "arrived", -2.09),
    "exact_inside": (exact_inside, "circle", 0, "deadlocked", -0.68),
}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    build, name, step, loop, lowest = CASES[request.param]
    rec = build()
    assert round(float(rec.clearance.min()), 2) == lowest  # the premise: a deep overlap, measured
    return rec, name, step, loop


@pytest.fixture(scope="module")
def clean() -> Record:
    return simulate(load_scenario("single_integrator"), load_params("paper", "single_integrator"))


def first_below(clearance: np.ndarray) -> int:
    """The first recorded state whose clearance is below -TOL, by a plain loop (the test's own count)."""
    for k, row in enumerate(clearance):
        if any(v < -TOL for v in row):
            return k
    return -1


# ------------------------------------------------------------------------ the runs of the issue
def test_the_issue_runs_are_collided_from_python(case):
    rec, name, step, loop = case
    assert rec.outcome == "collided" and rec.collided and not rec.arrived and rec.arrival_time is None
    assert rec.loop_outcome == loop  # what the run would otherwise have been
    assert rec.outcome_step == step == first_below(rec.clearance)
    hit = rec.collision
    assert hit.obstacle_name == name and hit.step == step
    assert hit.depth == -rec.clearance.min() > 0.5
    assert rec.message.startswith(f"collided with {name} at step {step} (t = {rec.t[step]:.1f} s): exact clearance "
                                  f"< -1e-06 m; deepest {rec.clearance.min():.3f} m")
    assert f"loop outcome: {loop} at step {rec.loop_step}" in rec.message
    assert "outcome='collided'" in repr(rec)


def test_summary_says_collided(case):
    rec, name, step, loop = case
    s = rec.summary()
    assert s["outcome"] == "collided" and s["arrived"] is False and s["collided"] is True
    assert s["outcome_step"] == step and s["loop_outcome"] == loop and s["arrival_time_s"] is None
    assert s["collision"]["step"] == step and s["collision"]["obstacle"] == name
    assert s["collision"]["depth_m"] == -rec.clearance.min()
    assert s["collision_tolerance_m"] == TOL
    assert s["message"] == rec.message


def test_cli_exit_status_and_reason(case):
    rec, *_ = case
    assert run_outcome(rec) == (6, rec.message)


def test_report_and_figure_titles(case, clean):
    rec, name, step, _ = case
    rows = {r["id"]: r for r in claims({"single_integrator": rec})}
    assert rows["C1"]["verdict"] == f"NOT reproduced: {rec.message}"
    assert rows["C1"]["measured"].startswith(f"collided (step {step}), loop outcome")
    assert verdict_note(rec) == f"\nCOLLISION with {name} at t = {rec.t[step]:.1f} s (step {step})"
    assert verdict_note(clean) == ""
    assert rec.outcome_text().startswith(f"COLLISION with {name} at t = {rec.t[step]:.1f} s (step {step}), loop outcome: ")


def test_a_saved_record_loads_collided(case, tmp_path):
    rec, *_ = case
    back = Record.load(rec.save(tmp_path / "run.npz"))
    assert (back.outcome, back.outcome_step, back.loop_outcome, back.loop_step, back.message) == (
        rec.outcome, rec.outcome_step, rec.loop_outcome, rec.loop_step, rec.message)
    assert back.summary()["outcome"] == "collided" and not back.arrived


# ------------------------------------------------------------------------ the CLI end to end
def params_file(tmp_path: Path, M: int) -> Path:
    text = (PARAMS_DIR / "paper.toml").read_text()
    assert "\nM = 24 " in text
    path = tmp_path / f"M{M}.toml"
    path.write_text(text.replace("\nM = 24 ", f"\nM = {M} ", 1))
    return path


@pytest.mark.parametrize("scenario, M, name", [("single_integrator", 4, "circle"), ("large_obstacle", 3, "diamond")])
def test_cli_simulate_exits_6_and_writes_a_collided_record(tmp_path, capsys, scenario, M, name):
    out = tmp_path / "out"
    status = main(["simulate", scenario, "--out", str(out), "--params", str(params_file(tmp_path, M)), "--no-figures"])
    captured = capsys.readouterr()
    assert status == 6
    rec = Record.load(out / f"{scenario}.npz")
    assert rec.outcome == "collided" and rec.loop_outcome == "arrived" and rec.collision.obstacle_name == name
    assert captured.err == f"{scenario}: {rec.message}\n"
    assert f"{scenario}: collided at step {rec.outcome_step} " in captured.out and "-- COLLISION: collided with" in captured.out


def test_help_states_the_tolerance():
    assert "exact clearance\n       below -1e-06 m, outcome \"collided\"" in EXIT_CODES


# ------------------------------------------------------------------------ the tolerance, the same everywhere
def touched(rec: Record, value: float, k: int = 40, i: int = 1) -> Record:
    """``rec`` with one clearance set to ``value`` (judged again when built)."""
    c = rec.clearance.copy()
    c[k, i] = value
    return dataclasses.replace(rec, clearance=c)


@pytest.mark.parametrize("value, expect", [(-0.5 * TOL, False), (-TOL, False), (-np.nextafter(TOL, 1.0), True),
                                           (-2 * TOL, True), (-1e-3, True)])
def test_a_touch_within_the_tolerance_is_not_a_collision_anywhere(clean, tmp_path, value, expect):
    assert clean.outcome == "arrived" and clean.clearance.min() > 0.4
    rec = touched(clean, value)
    assert rec.collided is expect and rec.arrived is not expect and (rec.collision is not None) is expect
    assert collided(float(rec.clearance.min())) is expect
    assert run_outcome(rec)[0] == (6 if expect else 0)
    assert rec.summary()["collided"] is expect
    assert Record.load(rec.save(tmp_path / "t.npz")).collided is expect
    c1 = next(r for r in claims({"single_integrator": rec}) if r["id"] == "C1")["verdict"]
    assert (c1 == "reproduced") is not expect
    assert ("COLLISION" in rec.outcome_text()) is expect
    assert (verdict_note(rec) != "") is expect
    # the study's and the bake-off's rows of an older file, judged again from their smallest clearance
    row = {"seed": 0, "dynamics": "single_integrator", "method": "M24", "outcome": "arrived", "outcome_step": 135,
           "steps": 135, "min_clearance": value, "min_clearance_step": 40, "min_clearance_obstacle": 1, "min_h": 0.4,
           "points_per_obstacle": 24.0, "max_qp_violation": 0.0, "discrete_guard": 0.0, "median_step_ms": 0.1}
    assert RunResult.from_dict(row).collided is expect
    run = {"set": "study", "seed": 0, "dynamics": "single_integrator", "method": "M24", "escape": "none",
           "outcome": "arrived", "outcome_step": 135, "min_clearance": value, "arrival_time": 13.5, "path_length": 15.0,
           "median_step_ms": 0.1, "p95_step_ms": 0.2, "max_step_ms": 1.0}
    old = BakeoffResult.from_json({"meta": {}, "pairs": ["M24+none"], "runs": [run]})
    assert (old.runs[0].outcome == "collided") is expect and old.runs[0].loop_outcome == "arrived"
    assert old.table("study")[0]["collided"] == int(expect) and old.table("study")[0]["arrived"] == int(not expect)


def test_collision_of_an_array():
    c = np.array([[0.3, 1.0], [-0.5 * TOL, 0.2], [0.1, -0.02], [-0.5, 0.4], [np.nan, 0.1]])
    hit = collision(c, t=np.arange(5) * 0.1, names=["a", "b"])
    assert (hit.step, hit.obstacle, hit.obstacle_name, hit.deepest_step, hit.deepest_obstacle) == (2, 1, "b", 3, 0)
    assert hit.depth == 0.5 and hit.time == pytest.approx(0.2)
    assert collision(np.array([[0.1, -0.5 * TOL], [np.nan, 0.0]])) is None  # a touch and a NaN: no collision
    assert collision(np.zeros((4, 0))) is None
    assert collision(np.array([[-np.inf]])).depth == np.inf
    with pytest.raises(ValueError, match=r"\(K, n_obs\)"):
        collision(np.zeros(3))


def test_outcomes_list_the_verdict():
    assert OUTCOMES[1] == "collided" and "collided" not in LOOP_OUTCOMES
    assert set(OUTCOMES) == {"collided", *LOOP_OUTCOMES}


def test_a_record_cannot_claim_a_collision_its_clearance_does_not_show(clean):
    with pytest.raises(RecordError, match="outcome 'collided', but the exact clearance never goes below -1e-06 m"):
        dataclasses.replace(clean, outcome="collided")
    with pytest.raises(RecordError, match="outcome 'collided' with loop_outcome ''"):
        dataclasses.replace(touched(clean, -0.1), loop_outcome="", outcome="collided")
    with pytest.raises(RecordError, match="outcome 'collided' at step 3, but the first step in collision is 40"):
        dataclasses.replace(touched(clean, -0.1), outcome_step=3)


# ------------------------------------------------------------------------ saved files
def npz_arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def rewrite(path: Path, arrays: dict, meta: dict) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **{**arrays, "meta": np.array(json.dumps(meta))})
    return path


def refused(path: Path) -> str:
    with pytest.raises(RecordError) as info:
        Record.load(path)
    assert info.value.file == str(path)
    return info.value.problem


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    rec = s1_m4()
    path = rec.save(tmp_path_factory.mktemp("verdict") / "s1_m4.npz")
    arrays = npz_arrays(path)
    return rec, arrays, json.loads(str(arrays["meta"]))


def test_a_new_file_stores_the_verdict(saved):
    rec, _, meta = saved
    assert meta["outcome"] == "collided" and meta["outcome_step"] == rec.outcome_step == 14
    assert meta["loop_outcome"] == "arrived" and meta["loop_step"] == rec.loop_step
    assert meta["collision_tolerance"] == TOL and meta["verdict_version"] == VERDICT_VERSION


@pytest.mark.parametrize("edit, words", [
    (lambda m: m.update(outcome="arrived", outcome_step=m["loop_step"]),
     "stored outcome 'arrived' at step 163 disagrees with the verdict of its arrays, 'collided' at step 14: collided "
     "with circle at step 14"),
    (lambda m: m.update(outcome_step=20), "outcome 'collided' at step 20, but the first step in collision is 14"),
    (lambda m: m.update(loop_outcome="exploded"), "outcome 'collided' with loop_outcome 'exploded'"),
    (lambda m: m.update(collision_tolerance="tight"), "meta 'collision_tolerance' = 'tight' is not a float"),
    (lambda m: m.update(collision_tolerance=1e-3, outcome="arrived", outcome_step=163),
     "(the file was judged with a tolerance of 0.001 m); the file was changed after it was written"),
])
def test_a_tampered_file_is_refused(saved, tmp_path, edit, words):
    _, arrays, meta = saved
    meta = json.loads(json.dumps(meta))
    edit(meta)
    assert words in refused(rewrite(tmp_path / "tampered.npz", arrays, meta))


def test_a_clean_file_claiming_a_collision_is_refused(clean, tmp_path):
    path = clean.save(tmp_path / "clean.npz")
    arrays = npz_arrays(path)
    meta = json.loads(str(arrays["meta"]))
    meta.update(outcome="collided", loop_outcome="arrived")
    assert "outcome 'collided', but the exact clearance never goes below -1e-06 m" in refused(
        rewrite(path, arrays, meta))


def test_arrays_edited_under_a_stored_verdict_are_refused(clean, tmp_path):
    path = clean.save(tmp_path / "clean.npz")
    arrays = npz_arrays(path)
    arrays["clearance"] = arrays["clearance"].copy()
    arrays["clearance"][50, 0] = -0.3
    assert "stored outcome 'arrived' at step 135 disagrees with the verdict of its arrays, 'collided' at step 50" in (
        refused(rewrite(path, arrays, json.loads(str(arrays["meta"])))))


def test_an_older_file_loads_with_the_recomputed_verdict(saved, tmp_path):
    """A file written before the verdict: outcome "arrived", no verdict keys (the format of that version)."""
    rec, arrays, meta = saved
    old = {k: v for k, v in meta.items() if k not in ("loop_outcome", "loop_step", "collision_tolerance",
                                                         "verdict_version")}
    old.update(outcome="arrived", outcome_step=rec.loop_step, message="")
    back = Record.load(rewrite(tmp_path / "old.npz", arrays, old))
    assert (back.outcome, back.outcome_step, back.loop_outcome, back.loop_step) == ("collided", 14, "arrived", 163)
    assert back.message == rec.message and not back.arrived
    assert run_outcome(back) == (6, rec.message)
    # and an older file of a clean run keeps its outcome
    clean_old = {**old, "outcome": "arrived"}
    clean_arrays = {**arrays, "clearance": np.abs(arrays["clearance"]) + 0.1}
    again = Record.load(rewrite(tmp_path / "old_clean.npz", clean_arrays, clean_old))
    assert again.outcome == "arrived" and again.loop_step == 163 and again.message == ""
