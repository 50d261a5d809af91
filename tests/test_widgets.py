"""The explorer panels (cbf_lab.panels: panel, rerun, sliders, scenario; with and without a time slider), headless.

A panel calls its view once when it is built and again on every change of a control's
value, also in plain pytest (no kernel), and puts the figure as PNG into its Output
widget's ``outputs``, the state a browser renders. So a panel's behaviour is tested by
setting ``.value`` and looking at what the view produced and at what the Output holds.
tests/test_browser_panels.py checks the same panels in a real browser.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import math
import struct

import ipywidgets as widgets
import numpy as np
import pytest
from matplotlib.figure import Figure

from cbf_lab.errors import ScenarioError, StateError
from cbf_lab.params import load_params
from cbf_lab.record import Record
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import simulate
from cbf_lab.output.plotting import fig_run
from cbf_lab.panels.panel import Panel, error_output, figure_of, figure_output
from cbf_lab.panels.rerun import rerun, sweep, with_obstacle_speed
from cbf_lab.panels.scenario import ScenarioView, scenario_panel, scenario_view
from cbf_lab.panels.sliders import SLIDERS, make_slider

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel


@pytest.fixture(scope="module")
def s1():
    return load_scenario("single_integrator"), load_params("paper", "single_integrator")


@pytest.fixture(scope="module")
def crossing():
    return load_scenario("crossing"), load_params("paper", "single_integrator")


def shown_png(panel: Panel) -> bytes:
    """The PNG a browser shows in the panel's Output widget (its one output), decoded."""
    (out,) = panel.output.outputs
    assert out["output_type"] == "display_data", out
    png = base64.b64decode(out["data"]["image/png"])
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    return png


def png_size(png: bytes) -> tuple[int, int]:
    """Width and height (pixels) from a PNG's IHDR chunk."""
    return struct.unpack(">II", png[16:24])


# ---------------------------------------------------------------------------- the panel mechanism
def line_view(slope: float, title: str = "line") -> Figure:
    """A tiny view for the mechanism's tests: a line of the given slope."""
    if not np.isfinite(slope):
        raise ValueError(f"slope must be finite, got {slope!r}")
    fig = Figure(figsize=(3.0, 2.0), dpi=50)
    ax = fig.subplots()
    ax.plot([0.0, 1.0], [0.0, slope])
    ax.set_ylim(-5.0, 5.0)
    ax.set_title(f"{title}: slope {slope:g}")
    return fig


def test_figure_of() -> None:
    fig = Figure()
    assert figure_of(fig) is fig
    assert figure_of((1, "data", fig)) is fig
    for bad in (None, (), (fig, 1), [1, fig], "figure"):
        with pytest.raises(TypeError, match="must return a Figure or a tuple ending in one"):
            figure_of(bad)


def test_figure_output_is_a_png_display_data() -> None:
    fig = line_view(1.0)
    out = figure_output(fig)
    assert out["output_type"] == "display_data" and out["metadata"] == {}
    assert out["data"]["text/plain"] == "<Figure size 150x100 with 1 Axes>"
    png = base64.b64decode(out["data"]["image/png"])
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    width, height = png_size(png)
    assert 0 < width <= 160 and 0 < height <= 110  # 3 x 2 in at 50 dpi, cropped to the artists
    assert figure_output(line_view(1.0))["data"]["image/png"] == out["data"]["image/png"]  # deterministic
    assert figure_output(line_view(-1.0))["data"]["image/png"] != out["data"]["image/png"]


def test_error_output() -> None:
    try:
        raise ValueError("slope must be finite, got nan")
    except ValueError as error:
        out = error_output(error)
    assert out["output_type"] == "error" and out["ename"] == "ValueError"
    assert out["evalue"] == "slope must be finite, got nan"
    assert out["traceback"][0].startswith("Traceback") and out["traceback"][-1].endswith(out["evalue"])


def test_panel_draws_now_and_on_every_change() -> None:
    slider = widgets.FloatSlider(value=1.0, min=-5.0, max=5.0, continuous_update=False)
    panel = Panel(functools.partial(line_view, title="demo"), {"slope": slider})
    assert isinstance(panel, widgets.VBox) and panel.children[1] is panel.output
    assert slider in panel.children[0].children
    # the figure is in the Output widget when the panel is built, before any slider moves
    assert panel.runs == 1 and panel.result is panel.figure
    assert panel.figure.axes[0].get_title() == "demo: slope 1"
    first = shown_png(panel)
    assert panel.values() == {"slope": 1.0}
    slider.value = -2.0
    assert panel.runs == 2 and panel.figure.axes[0].get_title() == "demo: slope -2"
    second = shown_png(panel)
    assert second != first
    slider.value = 1.0  # same values, same pixels
    assert shown_png(panel) == first


def test_panel_keeps_what_the_view_returns_beside_the_figure() -> None:
    def view(n: int):
        return n * 2, line_view(float(n))

    panel = Panel(view, {"n": widgets.IntSlider(value=1, min=0, max=4)})
    assert panel.result[0] == 2 and panel.figure is panel.result[1]
    panel.controls["n"].value = 3
    assert panel.result[0] == 6 and panel.figure.axes[0].get_title() == "line: slope 3"


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_panel_shows_the_error_of_its_view(bad) -> None:
    """A view that raises: the traceback replaces the figure in the Output, and the error propagates."""
    control = widgets.FloatText(value=1.0)
    panel = Panel(line_view, {"slope": control})
    with pytest.raises(ValueError, match="slope must be finite"):
        control.value = bad
    (out,) = panel.output.outputs
    assert out["output_type"] == "error" and "slope must be finite" in out["evalue"]
    assert panel.runs == 1 and panel.figure.axes[0].get_title() == "line: slope 1"  # the last good draw
    control.value = 2.0
    assert panel.runs == 2 and shown_png(panel)


def test_panel_rejects_a_view_without_a_figure() -> None:
    with pytest.raises(TypeError, match="tuple ending in one"):
        Panel(lambda n: n, {"n": widgets.IntSlider(value=1)})


# ---------------------------------------------------------------------------- scenario edits
def test_with_obstacle_speed_scales_velocity_and_keeps_the_rest(s1) -> None:
    scenario, _ = s1
    fast = with_obstacle_speed(scenario, 2.0)
    assert fast is not scenario
    for old, new in zip(scenario.obstacles, fast.obstacles):
        np.testing.assert_array_equal(new.velocity, 2.0 * old.velocity)
        np.testing.assert_array_equal(new.position, old.position)
        assert new.shape is old.shape and new.stop == old.stop
    # the original is untouched
    np.testing.assert_array_equal(scenario.obstacles[1].velocity, [0.0, -0.7])
    frozen = with_obstacle_speed(scenario, 0.0)
    assert all(o.is_static for o in frozen.obstacles)


def test_with_obstacle_speed_scales_acceleration_quadratically(s1) -> None:
    scenario, _ = s1
    moving = dataclasses.replace(scenario.obstacles[1], acceleration=np.array([0.1, 0.2]))
    scenario = dataclasses.replace(scenario, obstacles=(scenario.obstacles[0], moving))
    fast = with_obstacle_speed(scenario, 3.0)
    np.testing.assert_allclose(fast.obstacles[1].acceleration, [0.9, 1.8])
    # same path, three times as fast: position at t/3 equals the original's at t
    slow_pos, _ = scenario.obstacles[1].trajectory(30, 0.1)
    fast_pos, _ = fast.obstacles[1].trajectory(10, 0.1)
    np.testing.assert_allclose(fast_pos[-1], slow_pos[-1], atol=1e-9)


@pytest.mark.parametrize("scale", [-1.0, float("nan"), float("inf")])
def test_with_obstacle_speed_rejects_bad_scale(s1, scale) -> None:
    with pytest.raises(ValueError, match="speed scale"):
        with_obstacle_speed(s1[0], scale)


# ---------------------------------------------------------------------------- rerun
def test_rerun_without_changes_is_simulate(s1) -> None:
    from cbf_lab.simulation import simulate

    scenario, params = s1
    a, b = rerun(scenario, params), simulate(scenario, params)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert a.outcome == b.outcome == "arrived"


def test_rerun_applies_every_parameter(s1) -> None:
    scenario, params = s1
    rec = rerun(scenario, params, alpha=2.0, gamma_d=0.5, slack_weight=100.0, M=12, dh_dt=True, obstacle_speed_scale=0.5)
    assert (rec.params.alpha, rec.params.gamma_d, rec.params.slack_weight, rec.params.M) == (2.0, 0.5, 100.0, 12)
    assert isinstance(rec.params.M, int)
    np.testing.assert_allclose(rec.obstacle_velocity[0, 1], [0.0, -0.35])
    assert rec.collision_points.shape == (24, 2)  # 12 per obstacle
    assert params.alpha == 1.0  # the input set is not modified


def test_rerun_names_what_changed(s1) -> None:
    scenario, params = s1
    assert rerun(scenario, params).params.name == "paper"
    assert rerun(scenario, params, alpha=1.0, M=24, obstacle_speed_scale=1.0).params.name == "paper"
    rec = rerun(scenario, params, alpha=2.5, dh_dt=False, obstacle_speed_scale=1.5)
    assert rec.params.name == "paper + alpha=2.5, dh_dt=False, obstacle speed x1.5"
    assert rerun(scenario, params, M=8, name="sparse").params.name == "sparse"


def test_rerun_overrides_other_fields_and_validates(s1) -> None:
    scenario, params = s1
    rec = rerun(scenario, params, t_max=1.0)
    assert rec.params.t_max == 1.0 and rec.outcome == "timed_out" and rec.steps == 10
    with pytest.raises(ScenarioError, match="alpha"):
        rerun(scenario, params, alpha=-1.0)
    with pytest.raises(TypeError):
        rerun(scenario, params, no_such_field=1)


def test_rerun_without_dh_dt_collides_on_s1(s1) -> None:
    """The notebook-03 claim: S1 without dh/dt overlaps the moving rectangle, then the QP is infeasible."""
    scenario, params = s1
    rec = rerun(scenario, params, dh_dt=False)
    assert rec.outcome == "collided" and rec.loop_outcome == "infeasible"  # the collision takes precedence
    assert rec.outcome_step == 57 and rec.loop_step == 58
    assert rec.clearance[:, 1].min() < -0.1
    assert rerun(scenario, params).clearance.min() > 0.4


def test_sweep(crossing) -> None:
    scenario, params = crossing
    with_term = sweep(scenario, params, "obstacle_speed_scale", [0.5, 1.5])
    without = sweep(scenario, params, "obstacle_speed_scale", [0.5, 1.5], dh_dt=False)
    assert [r.params.dh_dt for r in without] == [False, False]
    np.testing.assert_allclose([r.obstacle_velocity[0, 0, 1] for r in with_term], [-0.5, -1.5])
    assert all(r.clearance.min() > 0 for r in with_term)
    assert without[0].clearance.min() > 0 > without[1].clearance.min()


# ---------------------------------------------------------------------------- drawing
def test_outcome_text_for_each_outcome(s1) -> None:
    scenario, params = s1
    assert rerun(scenario, params).outcome_text().startswith("arrived at t = 13.5 s; min clearance 0.47")
    timed = rerun(scenario, params, t_max=1.0).outcome_text()
    assert timed.startswith("timed out at t = 1.0 s")
    bad = rerun(scenario, params, dh_dt=False).outcome_text()
    assert bad == ("COLLISION with rectangle at t = 5.7 s (step 57), loop outcome: QP infeasible at t = 5.8 s (step 58); "
                   "min clearance -0.133 m")


@pytest.mark.parametrize("change", [{}, {"t_max": 1.0}, {"dh_dt": False}])
def test_draw_any_outcome(s1, change) -> None:
    scenario, params = s1
    rec = rerun(scenario, params, **change)
    fig = fig_run(rec)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 3
    assert rec.outcome_text() in fig.get_suptitle()
    for ax in fig.axes:
        assert ax.get_xlabel() and ax.get_ylabel() and ax.get_title()
    fig.canvas.draw()  # renders without error


def test_draw_a_run_that_failed_at_the_first_step(s1) -> None:
    """A record with no control step (infeasible at step 0) still draws, titled with the outcome."""
    scenario, params = s1
    rec = rerun(scenario, params, dh_dt=False)
    empty = dataclasses.replace(
        rec, t=rec.t[:1], state=rec.state[:1], pose=rec.pose[:1], control=rec.control[:0], slack=rec.slack[:0],
        V_d=rec.V_d[:0], V_theta=rec.V_theta[:0], min_h=rec.min_h[:0], clearance=rec.clearance[:1],
        obstacle_position=rec.obstacle_position[:1], obstacle_velocity=rec.obstacle_velocity[:1],
        step_time=rec.step_time[:0], n_rows=rec.n_rows[:0], max_violation=rec.max_violation[:0], outcome_step=0,
        outcome="infeasible",  # the first state is clear: no collision, so the loop's outcome is the verdict
    )
    assert empty.outcome == "infeasible" and not empty.collided
    fig = fig_run(empty)
    assert "QP infeasible at t = 0.0 s (step 0)" in fig.get_suptitle()
    fig.canvas.draw()


def test_draw_state_marker_and_title(s1) -> None:
    scenario, params = s1
    rec = rerun(scenario, params)
    fig = fig_run(rec, 23, title="Fig. 2 explorer")
    assert fig.axes[0].get_title() == "scene at t = 2.3 s"
    assert fig.get_suptitle().startswith("Fig. 2 explorer [paper parameters]\narrived at t = 13.5 s")
    assert fig.axes[0].get_xlabel() == "x (m)"


# ---------------------------------------------------------------------------- panel
def test_make_slider_kinds() -> None:
    for name in SLIDERS:
        w = make_slider(name, 1 if name != "dh_dt" else True)
        assert isinstance(w, widgets.ValueWidget)
        if name != "dh_dt":
            assert w.continuous_update is False
    assert isinstance(make_slider("M", 24), widgets.IntSlider)
    assert isinstance(make_slider("slack_weight", 1000.0), widgets.FloatLogSlider)
    assert make_slider("slack_weight", 1000.0).value == pytest.approx(1000.0)
    assert isinstance(make_slider("dh_dt", True), widgets.Checkbox)
    with pytest.raises(ValueError, match="no slider"):
        make_slider("beta", 1.0)


def test_scenario_view(crossing) -> None:
    scenario, params = crossing
    view = scenario_view(scenario, params, focus="closest", title="bar", dh_dt=False)
    assert isinstance(view, ScenarioView) and figure_of(view) is view.figure
    assert view.record.params.dh_dt is False
    k = int(np.argmin(view.record.clearance.min(axis=1)))
    assert view.figure.axes[0].get_title() == f"scene at t = {view.record.t[k]:.1f} s"
    assert view.figure.get_suptitle().startswith("bar [paper + dh_dt=False parameters]")
    end = scenario_view(scenario, params)
    assert end.figure.axes[0].get_title() == f"scene at t = {end.record.t[-1]:.1f} s"
    with pytest.raises(ValueError, match="focus"):
        scenario_view(scenario, params, focus="middle")


def test_panel_reruns_on_slider_change(s1) -> None:
    scenario, params = s1
    panel = scenario_panel(scenario, params)
    assert isinstance(panel, Panel) and isinstance(panel, widgets.VBox)
    assert set(panel.controls) == {"alpha", "gamma_d", "slack_weight", "M", "obstacle_speed_scale"}
    assert panel.output in panel.children and isinstance(panel.output, widgets.Output)
    # the view ran once at creation, with the parameter set's values, and its figure is shown
    assert panel.runs == 1
    first_record, first_figure, first_png = panel.result.record, panel.figure, shown_png(panel)
    assert isinstance(first_record, Record) and isinstance(first_figure, Figure)
    assert first_record.params.M == 24 and first_record.arrived
    np.testing.assert_allclose(first_record.obstacle_velocity[0, 1], [0.0, -0.7])

    panel.controls["obstacle_speed_scale"].value = 2.0
    assert panel.runs == 2
    assert panel.result.record is not first_record and panel.figure is not first_figure
    assert shown_png(panel) != first_png
    np.testing.assert_allclose(panel.result.record.obstacle_velocity[0, 1], [0.0, -1.4])
    assert not np.array_equal(panel.result.record.pose[: first_record.t.size][-1], first_record.pose[-1])

    panel.controls["M"].value = 8
    assert panel.runs == 3 and panel.result.record.params.M == 8
    assert panel.result.record.collision_points.shape == (16, 2)
    np.testing.assert_allclose(panel.result.record.obstacle_velocity[0, 1], [0.0, -1.4])  # other sliders kept


def test_panel_title_follows_outcome_and_fixed_keywords(crossing) -> None:
    scenario, params = crossing
    panel = scenario_panel(scenario, params, sliders=("obstacle_speed_scale", "dh_dt"), focus="closest")
    assert set(panel.controls) == {"obstacle_speed_scale", "dh_dt"}
    assert "COLLISION" not in panel.figure.get_suptitle()
    panel.controls["obstacle_speed_scale"].value = 1.5
    assert "COLLISION" not in panel.figure.get_suptitle()
    panel.controls["dh_dt"].value = False
    assert panel.result.record.params.dh_dt is False
    title = panel.figure.get_suptitle()
    assert "QP infeasible" in title and "COLLISION" in title
    # focus="closest": the scene shows the state of the smallest clearance
    k = int(np.argmin(panel.result.record.clearance.min(axis=1)))
    assert panel.figure.axes[0].get_title() == f"scene at t = {panel.result.record.t[k]:.1f} s"

    fixed = scenario_panel(scenario, params, sliders=("obstacle_speed_scale",), dh_dt=False, title="no dh/dt")
    assert fixed.result.record.params.dh_dt is False
    assert fixed.figure.get_suptitle().startswith("no dh/dt [paper + dh_dt=False parameters]")


def test_panel_rejects_unknown_names(s1) -> None:
    scenario, params = s1
    with pytest.raises(ValueError, match="no slider"):
        scenario_panel(scenario, params, sliders=("beta",))
    with pytest.raises(ValueError, match="focus"):
        scenario_panel(scenario, params, focus="middle")


# ---------------------------------------------------------------------------- the time slider (scrub through a run)
@pytest.fixture(scope="module")
def s1_record(s1):
    return simulate(*s1)


def test_view_at_a_time_marks_it_and_the_end(s1, s1_record) -> None:
    scenario, params = s1
    last: dict = {}
    view = scenario_view(scenario, params, t=4.5, last=last)
    np.testing.assert_array_equal(view.record.state, s1_record.state)
    assert view.figure.axes[0].get_title() == "scene at t = 4.5 s"
    vlines = [ln.get_xdata()[0] for ln in view.figure.axes[1].lines if ln.get_linestyle() == ":"]
    assert 4.5 in vlines
    late = scenario_view(scenario, params, t=18.0, last=last)   # S1 arrives at 13.5 s
    assert late.record is view.record                           # the same changes: no new simulation
    assert late.figure.axes[0].get_title() == f"scene at t = {s1_record.t[-1]:.1f} s (run ended; asked for t = 18.0 s)"
    at_end = scenario_view(scenario, params, t=float(s1_record.t[-1]), last=last)
    assert "run ended" not in at_end.figure.axes[0].get_title()


@pytest.mark.parametrize("t", [math.nan, math.inf, -0.1, "soon"])
def test_view_refuses_bad_times(s1, t) -> None:
    with pytest.raises(StateError, match="time"):
        scenario_view(*s1, t=t)


def test_rerun_sets_one_entry_of_R(s1) -> None:
    scenario, params = s1
    assert params.R == (2.0, 2.0)
    short = dataclasses.replace(params, t_max=0.5)
    assert rerun(scenario, short, R_2=0.5).params.R == (2.0, 0.5)
    assert rerun(scenario, short, R_1=1.0, R_2=3.0).params.R == (1.0, 3.0)
    for bad in ({"R_1": 0.0}, {"R_2": -1.0}, {"R_1": math.nan}, {"R_2": math.inf}):
        with pytest.raises(ScenarioError, match="'R'"):
            rerun(scenario, short, **bad)


def test_time_slider_redraws_without_rerunning(s1) -> None:
    scenario, params = s1
    panel = scenario_panel(scenario, params, sliders=("alpha",), t0=2.3)
    assert list(panel.controls) == ["alpha", "t"] and panel.runs == 1   # the time slider last; one figure
    assert panel.figure.axes[0].get_title() == "scene at t = 2.3 s"
    first, png = panel.result.record, shown_png(panel)
    panel.controls["t"].value = 4.5
    assert panel.runs == 2 and panel.result.record is first                   # redrawn, not rerun
    assert panel.figure.axes[0].get_title() == "scene at t = 4.5 s" and shown_png(panel) != png
    panel.controls["alpha"].value = 0.5                                 # a parameter reruns and keeps the time
    assert panel.runs == 3 and panel.result.record is not first and panel.result.record.params.alpha == 0.5
    assert panel.figure.axes[0].get_title() == "scene at t = 4.5 s"


def test_panel_record_with_an_R_slider_equals_a_direct_simulation(s1) -> None:
    scenario, params = s1
    panel = scenario_panel(scenario, params, sliders=("gamma_d", "R_1"), t0=0.0)
    panel.controls["R_1"].value = 1.0
    direct = simulate(scenario, dataclasses.replace(params, R=(1.0, 2.0)))
    np.testing.assert_array_equal(panel.result.record.state, direct.state)


def test_unicycle_panel_has_gamma_theta_and_R_sliders() -> None:
    scenario, params = load_scenario("unicycle"), load_params("paper", "unicycle")
    panel = scenario_panel(scenario, params, sliders=("gamma_theta", "R_2"), t0=5.4)
    assert panel.controls["gamma_theta"].value == params.gamma_theta
    assert panel.controls["R_2"].value == pytest.approx(params.R[1])
    assert all(not c.continuous_update for c in panel.controls.values())
    panel.controls["gamma_theta"].value = 1.0
    assert panel.result.record.params.gamma_theta == 1.0 and panel.runs == 2


def test_panel_refuses_times_outside_the_run(s1) -> None:
    scenario, params = s1
    for t0 in (-1.0, 25.0, math.nan):
        with pytest.raises(StateError, match="t0"):
            scenario_panel(scenario, params, t0=t0)
