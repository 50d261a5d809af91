"""Notebook 10's helpers (cbf_lab.course.deadlock_view): runs side by side and the escape panel."""

from __future__ import annotations

import pytest

from cbf_lab.course import deadlock_view as view
from cbf_lab.study.deadlock_scenarios import deadlock_scenario
from cbf_lab.params import load_params
from cbf_lab.simulation import simulate
from cbf_lab.study.runner import method_params

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel


@pytest.fixture(scope="module")
def pocket():
    sc = deadlock_scenario(0, "single_integrator")
    p = method_params(sc, load_params("paper", sc.dynamics), "exact_guard")
    return sc, p, simulate(sc, p)


def test_figures_of_runs(pocket):
    sc, p, rec = pocket
    assert len(view.fig_escapes({"none": rec, "again": rec}).axes) == 2


def test_escape_panel_reruns_on_change(pocket):
    sc, p, _ = pocket
    panel = view.escape_panel({"pocket": (sc, p)}, escapes=("none", "planner"))
    assert panel.runs == 1 and panel.result[0].outcome == "deadlocked"
    panel.controls["escape"].value = "planner"
    assert panel.runs == 2 and panel.result[0].params.escape == "planner" and panel.result[0].outcome == "arrived"
    with pytest.raises(ValueError, match="unknown scenario"):
        view.escape_view({"pocket": (sc, p)}, "elsewhere", "none")
