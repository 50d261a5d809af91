"""Notebook 09's helpers (cbf_lab.course.exact_view): close-ups, clearance over time, and the explorer, headless.

In plain pytest (no kernel) ipywidgets.interactive_output calls the callback once when the
panel is built and again on every change of a control's value (ipywidgets 8, widgets/interaction.py), so the
explorer is tested by setting ``.value`` and looking at what the callback produced.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from matplotlib.figure import Figure

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.course import exact_view as ev
from cbf_lab.panels.panel import Panel
from cbf_lab.barriers.exact_cbf import ExactCBF, discrete_guard_margin
from cbf_lab.dynamics import SingleIntegrator
from cbf_lab.study.generator import random_scenario
from cbf_lab.geometry.frames import rotation
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, paper_L
from cbf_lab.simulation import collision_points
from cbf_lab.study.methods import method_params

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

SEEDS = [(26, "single_integrator"), (5, "unicycle")]


@pytest.fixture(scope="module")
def seed26():
    scenario = random_scenario(26, "single_integrator")
    params = method_params(scenario, load_params("paper", "single_integrator"), "M24")
    return scenario, params, simulate(scenario, params)


def closeup_rows(cu):
    """The exact rows at a close-up's configuration (as notebook 09 builds them)."""
    cbf = ExactCBF(SingleIntegrator((1.0, 1.0), heading=float(cu.pose[2])), cu.robot_field, [cu.obstacle])
    return cbf.rows(cu.pose[:2].copy(), cu.obstacle_position[None, :], np.zeros((1, 2)))


# ---------------------------------------------------------------------------- close-ups
def static_example(depth: float = 0.2, M: int = 24) -> ev.CornerCloseup:
    """Notebook 09's static example: the L turned by 45 degrees, its right-angled corner ``depth`` m down into the
    top edge of a 4 m x 2 m rectangle, midway between the two collision points nearest to x = 0."""
    rect = Rectangle(2.0, 1.0)
    ring = rect.sample_boundary(M)
    top = np.sort(ring[np.abs(ring[:, 1] - 1.0) < 1e-9, 0])
    mid = 0.5 * (top[:-1] + top[1:])
    corner = np.array([mid[np.argmin(np.abs(mid))], 1.0 - depth])
    pose = np.append(corner - rotation(np.pi / 4) @ paper_L("polygon").vertices[0], np.pi / 4)
    return ev.corner_closeup(paper_L("union"), paper_L("polygon"), pose, rect, np.zeros(2), ring)


def test_the_static_example_hides_a_corner_between_two_positive_samples() -> None:
    cu = static_example(M=24, depth=0.2)
    assert cu.h.shape == (24,) and cu.samples.shape == (24, 2)
    assert cu.min_h > 0.0
    assert cu.clearance == pytest.approx(-0.2, abs=1e-9)
    assert cu.depth == pytest.approx(0.2, abs=1e-12) and cu.corner == 0
    # the two neighbours are adjacent points of the top edge, 0.5 m apart, either side of the corner
    a, b = cu.samples[list(cu.between)]
    assert a[1] == pytest.approx(1.0) and b[1] == pytest.approx(1.0)
    assert cu.spacing == pytest.approx(0.5)
    c = cu.robot_world[cu.corner]
    assert min(a[0], b[0]) < c[0] < max(a[0], b[0])
    # 45 degrees: each neighbour is (s/2 - depth) / sqrt(2) from the robot's edge
    np.testing.assert_allclose(cu.h[list(cu.between)], (0.25 - 0.2) / math.sqrt(2), atol=1e-12)
    assert len(cu.overlap) >= 3


def test_the_static_example_deeper_than_half_the_spacing_reaches_a_sample() -> None:
    assert static_example(depth=0.25).min_h == pytest.approx(0.0, abs=1e-12)
    assert static_example(depth=0.3).min_h < 0.0


def test_closeup_rows_see_the_overlap_and_the_gap() -> None:
    cu = static_example(depth=0.2)
    assert closeup_rows(cu).h.min() == pytest.approx(cu.clearance, abs=1e-9)
    # lift the robot 0.5 m: disjoint, and the smallest row is the clearance (0.3 m)
    lifted = ev.corner_closeup(cu.robot_field, cu.robot_polygon, cu.pose + np.array([0.0, 0.5, 0.0]), cu.obstacle,
                               cu.obstacle_position, cu.obstacle.sample_boundary(24))
    assert lifted.clearance == pytest.approx(0.3, abs=1e-9) and len(lifted.overlap) == 0
    assert closeup_rows(lifted).h.min() == pytest.approx(lifted.clearance, abs=1e-9)


def test_corner_closeup_of_a_circle_and_offsets() -> None:
    field, polygon = paper_L("union"), paper_L("polygon")
    circle = Circle(1.0)
    pts = circle.sample_boundary(8)
    cu = ev.corner_closeup(field, polygon, np.array([0.0, 2.0, 0.0]), circle, np.zeros(2), pts, offsets=0.1)
    raw = ev.corner_closeup(field, polygon, np.array([0.0, 2.0, 0.0]), circle, np.zeros(2), pts)
    np.testing.assert_allclose(cu.h, raw.h - 0.1)
    assert cu.between[0] != cu.between[1]


def test_the_closeup_of_the_studys_worst_m24_run(seed26) -> None:
    scenario, params, rec = seed26
    k = int(np.argmin(rec.clearance.min(axis=1)))
    i = int(np.argmin(rec.clearance[k]))
    points = collision_points(scenario, params)
    mine = points.owner == i
    cu = ev.corner_closeup(scenario.robot_shape(params.body_model), Polygon(scenario.robot_vertices), rec.pose[k],
                           scenario.obstacles[i].shape, rec.obstacle_position[k, i], points.local[mine],
                           points.offset[mine])
    assert i == 3 and rec.t[k] == pytest.approx(6.1) and cu.h.shape == (24,)
    assert cu.min_h >= -1e-6 and cu.clearance < -0.14
    assert cu.depth == pytest.approx(-cu.clearance, abs=1e-9) and cu.depth < cu.spacing / 2
    assert np.all(cu.h[list(cu.between)] > 0)
    assert closeup_rows(cu).h.min() == pytest.approx(cu.clearance, abs=1e-9)


def test_fig_corner_closeup_is_a_figure_with_the_numbers_in_its_title() -> None:
    cu = static_example()
    fig = ev.fig_corner_closeup(cu)
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    assert "0.035" in ax.get_title() and "-0.200" in ax.get_title()
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert ev.fig_corner_closeup(cu, title="mine").axes[0].get_title() == "mine"


# ---------------------------------------------------------------------------- methods and runs over time
def test_method_params_follow_the_study() -> None:
    uni = random_scenario(5, "unicycle")
    p = load_params("paper", "unicycle")
    guarded = method_params(uni, p, "exact_guard")
    expected = discrete_guard_margin(uni.dynamics_model(p), uni.robot_shape(p.body_model), p.dt, p.alpha,
                                     [o.shape for o in uni.obstacles])
    assert guarded.cbf == "exact" and guarded.discrete_guard == pytest.approx(expected) and expected > 0.05
    assert guarded.name == "paper + exact_guard"
    si = load_scenario("single_integrator")
    assert method_params(si, load_params("paper", "single_integrator"), "exact_guard").discrete_guard == 0.0
    m8 = method_params(uni, p, "M8")
    assert (m8.cbf, m8.M) == ("sampled", 8)
    assert method_params(uni, p, "exact_guard0.01").discrete_guard == 0.01
    with pytest.raises(ValueError, match="unknown method"):
        method_params(uni, p, "nonsense")


def test_fig_clearance_runs() -> None:
    scenario, params = load_scenario("single_integrator"), load_params("paper", "single_integrator")
    short = dataclasses.replace(params, t_max=2.0)
    runs = {"a": simulate(scenario, short), "b": simulate(scenario, dataclasses.replace(short, M=8))}
    fig = ev.fig_clearance_runs(runs, title="T", ylim=(-0.5, 1.0))
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_title() == "T" and ax.get_ylim() == (-0.5, 1.0)
    assert len(ax.get_lines()) == 5  # 2 runs x (clearance, min h) + the 0 line
    assert len(ev.fig_clearance_runs(runs, show_h=False).axes[0].get_lines()) == 3


# ---------------------------------------------------------------------------- the explorer
def test_draw_pair_three_panels() -> None:
    scenario, params = load_scenario("unicycle"), load_params("paper", "unicycle")
    short = dataclasses.replace(params, t_max=3.0)
    sampled = simulate(scenario, short)
    exact = simulate(scenario, dataclasses.replace(short, cbf="exact", t_max=2.0))
    fig = ev.draw_pair(sampled, exact, t=1.0, title="pair")
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    assert fig.get_suptitle() == "pair"
    assert "t = 1.0 s" in fig.axes[0].get_title() and "t = 1.0 s" in fig.axes[1].get_title()
    # past the end of the shorter run: each scene clamps to its own last state
    fig = ev.draw_pair(sampled, exact, k=25)
    assert "t = 2.5 s" in fig.axes[0].get_title() and "t = 2.0 s" in fig.axes[1].get_title()
    assert fig.axes[2].get_xlabel() == "t (s)" and fig.axes[2].get_ylabel() == "distance (m)"


def test_explorer_view_caches_runs_and_validates() -> None:
    cache: dict = {}
    sampled, exact, fig = ev.explorer_view((26, "single_integrator"), 24, cache=cache)
    assert isinstance(fig, Figure) and len(cache) == 2
    assert sampled.params.M == 24 and sampled.params.cbf == "sampled" and exact.params.cbf == "exact"
    assert "t = 6.1 s" in fig.axes[0].get_title()  # focus "closest": the sampled run's deepest overlap
    again, exact2, _ = ev.explorer_view((26, "single_integrator"), 24, focus="slider", t=3.0, cache=cache)
    assert again is sampled and exact2 is exact and len(cache) == 2
    with pytest.raises(ValueError, match="focus"):
        ev.explorer_view((26, "single_integrator"), 24, focus="middle", cache=cache)
    with pytest.raises(ValueError, match="dynamics"):
        ev.explorer_view((26, "bicycle"), 24, cache=cache)


def test_exact_explorer_headless() -> None:
    panel = ev.exact_explorer(SEEDS, start=(26, "single_integrator"), M=24)
    assert isinstance(panel, Panel)
    assert panel.runs == 1 and panel.result[0] is not None and panel.result[1] is not None
    assert set(panel.controls) == {"scenario_key", "M", "exact_method", "focus", "t"}
    assert tuple(panel.controls["scenario_key"].options) == (
        ("seed 26, single integrator", (26, "single_integrator")), ("seed 5, unicycle", (5, "unicycle")))
    assert not panel.controls["M"].continuous_update and not panel.controls["t"].continuous_update
    first_fig, first_exact = panel.figure, panel.result[1]

    panel.controls["M"].value = 8  # a new sampled run; the exact run comes from the cache
    assert panel.runs == 2 and panel.result[0].params.M == 8
    assert panel.result[1] is first_exact and panel.figure is not first_fig
    assert len(panel.view.keywords["cache"]) == 3

    panel.controls["focus"].value = "slider"
    panel.controls["t"].value = 5.0
    assert "t = 5.0 s" in panel.figure.axes[0].get_title()

    panel.controls["scenario_key"].value = (5, "unicycle")
    assert panel.result[0].dynamics == "unicycle" and panel.result[1].dynamics == "unicycle"
    assert panel.result[1].params.discrete_guard == 0.0
    panel.controls["exact_method"].value = "exact_guard"
    assert panel.result[1].params.discrete_guard > 0.05 and panel.result[0].params.M == 8
    assert panel.runs == 6

    with pytest.raises(ValueError, match="not among"):
        ev.exact_explorer(SEEDS, start=(1, "unicycle"))
