"""Verdicts cannot lie.

C1 and C6 ("reaches the goal while avoiding the obstacles") are "reproduced" only when the run
arrived without colliding (its outcome is not "collided": the exact clearance never went below
-COLLISION_TOL, :mod:`cbf_lab.verdict`) and every value stayed finite. A NaN or an infinity
anywhere in a record makes every claim drawn from it "invalid run: ... at step k", and
report.json stays strict JSON. The report is fed a real collision (S1 with M = 4 collision
points: it arrives with the body through the rectangle) and records with NaN and inf.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cbf_lab.output.report import claims, write_report
from cbf_lab.params import load_params
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import simulate

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

KEYS = ("single_integrator", "unicycle")
S1_CLAIMS = ("C1", "C2", "C3", "C4", "C5")


@pytest.fixture(scope="module")
def runs():
    return {key: simulate(load_scenario(key), load_params("paper", key)) for key in KEYS}


@pytest.fixture(scope="module")
def collided():
    """S1 with 4 points per obstacle: the sampled h says safe enough to arrive, the body overlaps."""
    params = dataclasses.replace(load_params("paper", "single_integrator"), M=4)
    rec = simulate(load_scenario("single_integrator"), params)
    assert rec.loop_outcome == "arrived" and rec.clearance.min() < -0.5  # the premise of the test, measured
    assert rec.outcome == "collided" and not rec.arrived
    return rec


def verdicts(records, extra=None) -> dict[str, str]:
    return {row["id"]: row["verdict"] for row in claims(records, extra)}


def with_value(rec, key: str, index: tuple, value: float):
    arr = getattr(rec, key).copy()
    arr[index] = value
    return dataclasses.replace(rec, **{key: arr})


def test_clean_runs_are_reproduced(runs):
    v = verdicts(runs)
    for claim in ("C1", "C2", "C3", "C6", "C7", "C8"):
        assert v[claim] == "reproduced", (claim, v[claim])


def test_arriving_through_an_obstacle_is_not_reproduced(runs, collided):
    v = verdicts({**runs, "single_integrator": collided})
    k, i = np.unravel_index(np.argmin(collided.clearance), collided.clearance.shape)
    assert v["C1"] == f"NOT reproduced: {collided.message}"
    assert v["C1"].startswith("NOT reproduced: collided with circle at step 14 (t = 1.4 s): exact clearance < -1e-06 m; "
                              f"deepest {collided.clearance[k, i]:.3f} m, with {collided.obstacle_names[i]} at step {k} "
                              f"(t = {collided.t[k]:.1f} s); loop outcome: arrived at step 163")
    assert v["C6"] == "reproduced"  # the other scenario is judged on its own record
    row = next(r for r in claims({**runs, "single_integrator": collided}) if r["id"] == "C1")
    assert f"min exact clearance {collided.clearance.min():.3f} m" in row["measured"]


def test_a_collision_of_an_arrived_unicycle_is_not_reproduced(runs):
    bad = with_value(runs["unicycle"], "clearance", (50, 1), -0.01)
    assert runs["unicycle"].arrived and bad.outcome == "collided" and not bad.arrived  # judged when built
    assert bad.loop_outcome == "arrived" and bad.outcome_step == 50
    v = verdicts({**runs, "unicycle": bad})
    assert v["C6"].startswith("NOT reproduced: collided with rectangle B at step 50 (t = 5.0 s): exact clearance "
                              "< -1e-06 m; deepest -0.010 m, with rectangle B at step 50 (t = 5.0 s); loop outcome: "
                              "arrived at step 197")


def test_not_arriving_is_not_reproduced(runs):
    rec = runs["single_integrator"]
    stalled = dataclasses.replace(rec, outcome="timed_out")
    assert verdicts({**runs, "single_integrator": stalled})["C1"] == f"NOT reproduced: timed out at step {rec.outcome_step}"


@pytest.mark.parametrize("key, index, value, words", [
    ("min_h", (12, 1), np.nan, "NaN in h at step 12 (obstacle rectangle)"),
    ("min_h", (40, 0), np.inf, "inf in h at step 40 (obstacle circle)"),
    ("clearance", (7, 0), np.nan, "NaN in exact clearance at step 7 (obstacle circle)"),
    ("clearance", (7, 1), -np.inf, "-inf in exact clearance at step 7 (obstacle rectangle)"),
    ("control", (3, 1), np.nan, "NaN in control at step 3"),
    ("state", (9, 0), np.inf, "inf in state at step 9"),
])
def test_non_finite_values_make_every_claim_of_the_run_invalid(runs, key, index, value, words):
    bad = with_value(runs["single_integrator"], key, index, value)
    assert bad.first_non_finite() == words
    v = verdicts({**runs, "single_integrator": bad})
    for claim in S1_CLAIMS:
        assert v[claim] == f"invalid run: {words}", (claim, v[claim])
    assert v["C6"] == "reproduced"


def test_the_earliest_non_finite_value_is_named(runs):
    bad = with_value(with_value(runs["single_integrator"], "min_h", (30, 0), np.nan), "clearance", (5, 1), np.nan)
    assert bad.first_non_finite() == "NaN in exact clearance at step 5 (obstacle rectangle)"
    assert runs["single_integrator"].first_non_finite() is None


def test_c12_with_a_nan_is_invalid(runs):
    c12 = [{"M": 4, "min_h": -0.3, "min_clearance": -1.1, "outcome": "collided", "invalid": None},
           {"M": 8, "min_h": float("nan"), "min_clearance": -0.2, "outcome": "collided", "invalid": None}]
    assert verdicts(runs, {"c12": c12})["C12"] == "invalid run: NaN or inf in its minima at M = 8"
    c12[1] = {**c12[1], "min_h": 0.0, "invalid": "NaN in h at step 3 (obstacle circle)"}
    assert verdicts(runs, {"c12": c12})["C12"] == "invalid run: NaN in h at step 3 (obstacle circle) at M = 8"
    c12[1]["invalid"] = None
    assert verdicts(runs, {"c12": c12})["C12"].startswith("shown: at M = 8 ")
    c12[1]["outcome"] = "timed_out"  # the verdict, not the clearance, says whether the body overlapped
    assert verdicts(runs, {"c12": c12})["C12"] == "not shown at these M"


def test_the_written_report_says_so_and_stays_strict_json(tmp_path, runs, collided):
    bad = with_value(runs["unicycle"], "min_h", (20, 0), np.nan)
    paths = write_report(tmp_path, {"single_integrator": collided, "unicycle": bad})
    assert paths == [tmp_path / "report.json", tmp_path / "report.md"]

    def refuse(constant):
        raise AssertionError(f"report.json holds {constant}")

    data = json.loads((tmp_path / "report.json").read_text(), parse_constant=refuse)
    assert data["scenarios"]["unicycle"]["non_finite"] == "NaN in h at step 20 (obstacle rectangle A)"
    assert data["scenarios"]["unicycle"]["min_h"][0] is None and data["scenarios"]["unicycle"]["min_h_overall"] is None
    assert data["scenarios"]["single_integrator"]["non_finite"] is None
    by_id = {row["id"]: row["verdict"] for row in data["claims"]}
    assert by_id["C1"].startswith("NOT reproduced: collided with circle at step 14")
    assert data["scenarios"]["single_integrator"]["outcome"] == "collided"
    assert data["scenarios"]["single_integrator"]["arrived"] is False
    assert by_id["C6"] == "invalid run: NaN in h at step 20 (obstacle rectangle A)"
    text = (tmp_path / "report.md").read_text()
    assert "| C6 |" in text and "invalid run: NaN in h at step 20 (obstacle rectangle A) |" in text
    c1 = next(line for line in text.splitlines() if line.startswith("| C1 |"))
    assert c1.endswith(" |") and "| NOT reproduced: collided with" in c1 and not c1.endswith("| reproduced |")
