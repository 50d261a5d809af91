"""Notebook 10's helpers (cbf_lab.course.deadlock_view): the KKT picture of a deadlock and the escape panel."""

from __future__ import annotations

import numpy as np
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


def test_step_picture_of_a_deadlock_is_in_the_cone(pocket):
    sc, p, rec = pocket
    assert rec.outcome == "deadlocked"
    pic = view.step_picture(sc, p, rec, rec.steps - 1)
    assert pic.inside and pic.residual < 0.05 and len(pic.b) >= 1
    # the recorded control satisfies every active row with equality (within the active tolerance)
    assert np.all(np.abs(pic.Lgh @ pic.u + pic.b) <= 1e-4)
    fig = view.fig_control_plane(pic, title="t: ")
    assert "inside the cone" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="outside the record"):
        view.step_picture(sc, p, rec, rec.steps)


def test_step_picture_of_a_free_step_is_outside_the_cone(pocket):
    sc, p, rec = pocket
    pic = view.step_picture(sc, p, rec, 0)  # at the start nothing blocks the way
    assert not pic.inside and pic.residual == pytest.approx(1.0)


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
