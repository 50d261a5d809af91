"""The re-layout and everything after it keep the numbers the flat package produced.

``tests/data/pre_relayout_*`` were written by ``tests/data/make_pre_relayout_reference.sh`` from
commit e18b9ae (the package before the re-layout), running that commit's own code. Here the
current package reruns the same scenarios and ``reproduce``, and every trajectory and every
number of the report must agree to 1e-9.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.cli import main
from cbf_lab.verdict import COLLISION_TOL

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

DATA = Path(__file__).parent / "data"
REFERENCE = np.load(DATA / "pre_relayout_reference.npz")
REPORT = json.loads((DATA / "pre_relayout_report.json").read_text())
CASES = [(s, p) for s in ("single_integrator", "unicycle") for p in ("paper", "authors")]
ARRAYS = ("state", "control", "slack", "min_h", "clearance")


def same_outcome(new: str, old: str) -> bool:
    """Equal outcomes; the flat package had no "deadlocked": its stalls were "timed_out"."""
    return new == old or (old == "timed_out" and new == "deadlocked")


@pytest.mark.parametrize("scenario,pset", CASES)
def test_trajectories_equal_the_stored_reference(scenario, pset):
    rec = simulate(load_scenario(scenario), load_params(pset, scenario))
    assert same_outcome(rec.loop_outcome, str(REFERENCE[f"{scenario}.{pset}.outcome"]))
    for name in ARRAYS:
        old = REFERENCE[f"{scenario}.{pset}.{name}"]
        new = getattr(rec, name)
        assert new.shape == old.shape, (name, new.shape, old.shape)
        np.testing.assert_allclose(new, old, rtol=0, atol=1e-9, err_msg=f"{scenario}/{pset}: {name}")


#: The per-scenario numbers of report.json that the re-layout must not move.
NUMBERS = ("outcome_step", "arrival_time_s", "steps", "min_h", "min_h_overall", "min_h_step", "min_clearance",
           "u_min", "u_max", "bounds_respected")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "results"
    assert main(["reproduce", "--out", str(out)]) == 0
    return json.loads((out / "report.json").read_text())


@pytest.mark.parametrize("scenario", ["single_integrator", "unicycle"])
def test_report_numbers_equal_the_stored_reference(report, scenario):
    old, new = REPORT["scenarios"][scenario], report["scenarios"][scenario]
    assert same_outcome(new["outcome"], old["outcome"])
    for key in NUMBERS:
        np.testing.assert_allclose(np.asarray(new[key], float), np.asarray(old[key], float), rtol=0, atol=1e-9,
                                   err_msg=f"{scenario}: {key}")


def test_c12_rerun_equals_the_stored_reference(report):
    assert [r["M"] for r in report["c12"]] == [r["M"] for r in REPORT["c12"]]
    for old, new in zip(REPORT["c12"], report["c12"]):
        assert same_outcome(new["loop_outcome"], old["outcome"]), old["M"]  # the loop's: the old file has no verdict
        assert (new["outcome"] == "collided") == (new["min_clearance"] < -COLLISION_TOL), old["M"]
        for key in ("min_h", "min_clearance"):
            assert new[key] == pytest.approx(old[key], abs=1e-9), (old["M"], key)
