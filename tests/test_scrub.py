"""cbf_lab.course.scrub: the time slider on a scenario panel, headless.

Outside a kernel, ``observe`` callbacks run synchronously when a control's ``.value`` is
set, so the panel is tested by setting values and looking at what it drew and ran.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from matplotlib.figure import Figure

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.course import scrub
from cbf_lab.errors import StateError

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel


@pytest.fixture(scope="module")
def s1():
    return load_scenario("single_integrator"), load_params("paper", "single_integrator")


@pytest.fixture(scope="module")
def s1_record(s1):
    return simulate(*s1)


def test_state_at_picks_the_closest_state_and_flags_the_end(s1_record) -> None:
    rec = s1_record                                   # arrives at 13.5 s
    assert scrub.state_at(rec, 2.3) == (23, False)
    assert scrub.state_at(rec, 2.34) == (23, False)
    assert scrub.state_at(rec, rec.t[-1]) == (rec.t.size - 1, False)
    assert scrub.state_at(rec, 19.0) == (rec.t.size - 1, True)


@pytest.mark.parametrize("t", [math.nan, math.inf, -0.1, "soon"])
def test_state_at_refuses_bad_times(s1_record, t) -> None:
    with pytest.raises(StateError, match="time"):
        scrub.state_at(s1_record, t)


def test_draw_at_marks_the_time_and_the_end(s1_record) -> None:
    fig = scrub.draw_at(s1_record, 4.5)
    assert isinstance(fig, Figure)
    assert fig.axes[0].get_title() == "scene at t = 4.5 s"
    vlines = [ln.get_xdata()[0] for ln in fig.axes[1].lines if ln.get_linestyle() == ":"]
    assert 4.5 in vlines
    late = scrub.draw_at(s1_record, 18.0)
    assert "run ended; asked for t = 18.0 s" in late.axes[0].get_title()


def test_params_with_sets_one_entry_of_R(s1) -> None:
    _, params = s1
    assert params.R == (2.0, 2.0)
    out = scrub.params_with(params, {"R_2": 0.5, "alpha": 2.0, "gamma_theta": 4})
    assert out == {"R": (2.0, 0.5), "alpha": 2.0, "gamma_theta": 4.0}
    assert scrub.params_with(params, {"R_1": 1.0, "R_2": 3.0})["R"] == (1.0, 3.0)


@pytest.mark.parametrize("values", [{"R_1": 0.0}, {"R_2": -1.0}, {"R_1": math.nan}, {"R_2": math.inf}, {"speed": 1.0}])
def test_params_with_refuses_bad_values(s1, values) -> None:
    with pytest.raises(StateError):
        scrub.params_with(s1[1], values)


def test_time_slider_redraws_without_rerunning(s1) -> None:
    scenario, params = s1
    panel = scrub.scrub_panel(scenario, params, sliders=("alpha",), t0=2.3)
    assert panel.runs == 1                            # figures drawn
    assert panel.figure.axes[0].get_title() == "scene at t = 2.3 s"
    first = panel.record
    png = panel.output.outputs[0]["data"]["image/png"]
    panel.controls["t"].value = 4.5
    assert panel.runs == 2 and panel.record is first  # redrawn, not rerun
    assert panel.figure.axes[0].get_title() == "scene at t = 4.5 s"
    assert panel.output.outputs[0]["data"]["image/png"] != png
    # a parameter change reruns and keeps the time
    panel.controls["alpha"].value = 0.5
    assert panel.runs == 3 and panel.record is not first
    assert panel.record.params.alpha == 0.5
    assert panel.figure.axes[0].get_title() == "scene at t = 4.5 s"


def test_panel_record_equals_a_direct_simulation(s1) -> None:
    scenario, params = s1
    panel = scrub.scrub_panel(scenario, params, sliders=("gamma_d", "R_1"))
    panel.controls["R_1"].value = 1.0
    direct = simulate(scenario, dataclasses.replace(params, R=(1.0, 2.0)))
    np.testing.assert_array_equal(panel.record.state, direct.state)


def test_unicycle_panel_has_gamma_theta_and_R_sliders() -> None:
    scenario, params = load_scenario("unicycle"), load_params("paper", "unicycle")
    panel = scrub.scrub_panel(scenario, params, sliders=("gamma_theta", "R_2"), t0=5.4)
    assert panel.controls["gamma_theta"].value == params.gamma_theta
    assert panel.controls["R_2"].value == pytest.approx(params.R[1])
    assert all(not c.continuous_update for c in panel.controls.values())
    panel.controls["gamma_theta"].value = 1.0
    assert panel.record.params.gamma_theta == 1.0 and panel.runs == 2


def test_panel_refuses_unknown_sliders_and_times(s1) -> None:
    scenario, params = s1
    with pytest.raises(StateError, match="no slider 'beta'"):
        scrub.scrub_panel(scenario, params, sliders=("beta",))
    for t0 in (-1.0, 25.0, math.nan):
        with pytest.raises(StateError, match="t0"):
            scrub.scrub_panel(scenario, params, t0=t0)
    with pytest.raises(StateError):
        scrub.make_extra_slider("alpha", 1.0)
