"""cbf_lab.course.teaching: the helpers of notebooks 01-04, checked against independent numbers."""

from __future__ import annotations

import base64
import math

import numpy as np
import pytest
from matplotlib.figure import Figure
from scipy.optimize import minimize

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.course import teaching
from cbf_lab.panels.panel import Panel
from cbf_lab.errata import rectangle_sdf_as_printed
from cbf_lab.geometry.shapes import Circle, Rectangle
from cbf_lab.output.plotting import draw_scene

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

S = teaching.POINT_SCENE
START, GOAL, CENTER, RADIUS = (np.asarray(S[k], dtype=float) for k in ("start", "goal", "center", "radius"))


def legend_labels(ax) -> set[str]:
    legend = ax.get_legend()
    return {t.get_text() for t in legend.get_texts()} if legend is not None else set()


def grid(extent, resolution: int):
    """The maps' grid, built independently: C = resolution columns, rows in proportion to the window."""
    xmin, xmax, ymin, ymax = extent
    X, Y = np.meshgrid(np.linspace(xmin, xmax, resolution),
                       np.linspace(ymin, ymax, max(2, round(resolution * (ymax - ymin) / (xmax - xmin)))))
    return X, Y, np.column_stack((X.ravel(), Y.ravel()))


def shoelace(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))


# ------------------------------------------------------------------ shared
# ------------------------------------------------------------------ notebook 01
@pytest.mark.parametrize("seed", range(5))
def test_point_robot_rows_is_the_disc_cbf(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x, c = rng.uniform(-5, 5, 2), rng.uniform(-5, 5, 2)
    r = float(rng.uniform(0.1, 2.0))
    rows = teaching.point_robot_rows(x, c, r)
    d = x - c
    assert rows.h.shape == (1,) and rows.Lgh.shape == (1, 2)
    assert rows.h[0] == pytest.approx(math.hypot(*d) - r, abs=1e-12)
    assert np.allclose(rows.Lgh[0], d / math.hypot(*d), atol=1e-12)
    assert rows.Lfh[0] == 0.0 and rows.dh_dt[0] == 0.0
    # L_g h of the single integrator is the gradient of h: finite differences of |x - c| - r
    h = lambda y: math.hypot(*(y - c)) - r  # noqa: E731
    fd = np.array([(h(x + e) - h(x - e)) / 2e-6 for e in np.eye(2) * 1e-6])
    assert np.allclose(rows.Lgh[0], fd, atol=1e-6)


def test_point_robot_run_is_safe_and_arrives() -> None:
    run = teaching.point_robot_run(START, GOAL, CENTER, RADIUS, alpha=1.0, gamma=1.0)
    K = len(run["t"])
    assert run["x"].shape == (K, 2) and run["h"].shape == (K,)
    assert run["u"].shape == (K - 1, 2) and run["V"].shape == (K - 1,) and run["delta"].shape == (K - 1,)
    assert run["arrived"] and run["outcome"] == "arrived"
    assert np.hypot(*(run["x"][-1] - GOAL)) <= 0.05
    assert np.all(run["h"] >= -1e-9)
    assert np.allclose(run["h"], np.hypot(*(run["x"] - CENTER).T) - RADIUS)
    assert np.all(np.abs(run["u"]) <= 2.0 + 1e-9)
    # forward Euler of the single integrator
    assert np.allclose(np.diff(run["x"], axis=0), 0.1 * run["u"])
    # V is V_d at each state where a control was computed
    assert np.allclose(run["V"], np.sum((run["x"][:-1] - GOAL) ** 2, axis=1))
    # convex h and alpha dt <= 1: h_{k+1} >= (1 - alpha dt) h_k
    assert np.all(run["h"][1:] >= 0.9 * run["h"][:-1] - 1e-9)


@pytest.mark.parametrize("alpha", [0.2, 2.0, 10.0])
def test_point_robot_run_safe_for_any_alpha_with_alpha_dt_le_1(alpha: float) -> None:
    run = teaching.point_robot_run(START, GOAL, CENTER, RADIUS, alpha=alpha)
    assert run["h"].min() >= -1e-9


def test_point_robot_run_smaller_alpha_keeps_further_away() -> None:
    mins = [teaching.point_robot_run(START, GOAL, CENTER, RADIUS, alpha=a)["h"].min() for a in (0.2, 1.0, 5.0)]
    assert mins[0] > mins[1] > mins[2] > 0


def test_point_robot_run_reports_infeasible_start_inside() -> None:
    run = teaching.point_robot_run(CENTER + (0.5, 0.0), GOAL, CENTER, RADIUS, alpha=10.0)
    assert run["outcome"] == "infeasible" and not run["arrived"]
    assert len(run["t"]) == 1 and run["u"].shape == (0, 2)


def test_point_robot_run_already_at_goal() -> None:
    run = teaching.point_robot_run(GOAL, GOAL, CENTER, RADIUS)
    assert run["arrived"] and run["u"].shape == (0, 2)


def test_fig_safe_set_draws_runs() -> None:
    runs = [teaching.point_robot_run(START, GOAL, CENTER, RADIUS, alpha=a) for a in (0.5, 2.0)]
    fig = teaching.fig_safe_set(CENTER, RADIUS, runs, ["a", "b"], goal=GOAL, title="T")
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    assert ax.get_title() == "T" and ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert {"a", "b", "goal", "h = 0 (boundary of C)"} <= legend_labels(ax)
    line = next(ln for ln in ax.get_lines() if ln.get_label() == "a")
    assert np.allclose(line.get_xydata(), runs[0]["x"])


def _qp_reference(x, alpha=1.0, gamma=1.0, u_max=2.0, p=1000.0):
    """The QP solved independently (scipy SLSQP) from the hand formulas of h and V."""
    d = x - CENTER
    h, Lgh = math.hypot(*d) - RADIUS, d / math.hypot(*d)
    V, LgV = float(np.sum((x - GOAL) ** 2)), 2 * (x - GOAL)
    cons = [
        {"type": "ineq", "fun": lambda z: Lgh @ z[:2] + alpha * h},
        {"type": "ineq", "fun": lambda z: z[2] - LgV @ z[:2] - gamma * V},
    ]
    res = minimize(lambda z: z[0] ** 2 + z[1] ** 2 + p * z[2] ** 2, np.array([0.0, 0.0, 50.0]), method="SLSQP",
                   bounds=[(-u_max, u_max)] * 2 + [(None, None)], constraints=cons,
                   options={"ftol": 1e-14, "maxiter": 500})
    return res.x, (h, Lgh, V, LgV)


@pytest.mark.parametrize("x", [(3.05, 1.66), (0.0, 0.0), (4.5, -1.0)])
def test_fig_control_plane_numbers_and_artists(x) -> None:
    x = np.asarray(x, dtype=float)
    view = teaching.control_plane_view(x)
    info, fig = view
    assert isinstance(info, teaching.PlaneQP) and view.figure is fig and isinstance(fig, Figure)
    assert not hasattr(fig, "qp_info")  # the numbers are returned, not attached to the figure
    z_ref, (h, Lgh, V, LgV) = _qp_reference(x)
    assert info.h == pytest.approx(h) and np.allclose(info.Lgh, Lgh)
    assert info.V == pytest.approx(V) and np.allclose(info.LgV, LgV)
    assert np.allclose(info.u, z_ref[:2], atol=1e-4)
    assert info.delta == pytest.approx(z_ref[2], abs=1e-4)
    ax = fig.axes[0]
    labels = legend_labels(ax)
    assert {"CBF (24d): L_g h u = -(alpha h + L_f h + dh/dt)", "CLF (24b): L_g V u = -L_f V - gamma V",
            "input box U (24e)", f"chosen u* = ({info.u[0]:.3f}, {info.u[1]:.3f})"} <= labels
    star = next(ln for ln in ax.get_lines() if ln.get_label().startswith("chosen u*"))
    assert np.allclose(star.get_xydata()[0], info.u)
    assert ax.get_xlabel() == "u_x (m/s)" and ax.get_ylabel() == "u_y (m/s)"
    # the feasible polygon: box & CBF & CLF (zero slack), checked by counting grid points
    g = np.linspace(-2, 2, 401)
    U = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    ok = (U @ Lgh >= -h) & (U @ LgV <= -V)
    area_grid = ok.mean() * 16.0
    verts = info.feasible_vertices
    area_poly = shoelace(verts) if len(verts) >= 3 else 0.0
    assert area_poly == pytest.approx(area_grid, abs=0.05)
    assert ("feasible set (delta = 0)" in labels) == (len(verts) >= 3)


def test_control_plane_view_start_needs_slack_and_mid_does_not() -> None:
    start = teaching.control_plane_view(START).qp
    mid = teaching.control_plane_view((3.05, 1.66)).qp
    assert len(start.feasible_vertices) == 0 and start.delta > 1.0
    assert len(mid.feasible_vertices) >= 3 and mid.delta < 1e-3


def test_control_plane_view_infeasible_inside() -> None:
    qp, fig = teaching.control_plane_view(CENTER + (0.2, 0.0), alpha=10.0)
    assert qp.u is None and qp.delta is None
    assert any("infeasible" in t.get_text() for t in fig.axes[0].texts)


def test_point_robot_view_two_panels() -> None:
    view = teaching.point_robot_view(3.0, 1.7, alpha=1.0, gamma=1.0)
    assert isinstance(view, teaching.PointRobotView)
    assert isinstance(view.figure, Figure) and len(view.figure.axes) == 2
    assert not hasattr(view.figure, "run") and not hasattr(view.figure, "qp_info")
    assert view.run["arrived"] and np.allclose(view.run["x"][0], (3.0, 1.7))
    assert view.qp.h == pytest.approx(math.hypot(3.0 - 3.0, 1.7 - 0.2) - 1.0)


def shown_png(panel) -> bytes:
    """The PNG a browser shows in the panel's Output widget (its one output), decoded."""
    (out,) = panel.output.outputs
    assert out["output_type"] == "display_data", out
    png = base64.b64decode(out["data"]["image/png"])
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    return png


def test_point_robot_explorer_headless() -> None:
    w = teaching.point_robot_explorer()
    assert isinstance(w, Panel) and w.output in w.children
    sliders = list(w.controls.values())
    assert list(w.controls) == ["x", "y", "alpha", "gamma"]
    assert [s.description for s in sliders] == ["x (m)", "y (m)", "alpha (1/s)", "gamma (1/s)"]
    assert all(s.continuous_update is False for s in sliders)
    first = w.result
    assert isinstance(first, teaching.PointRobotView) and w.figure is first.figure
    # what a browser shows: the first figure is in the Output widget before any slider moves
    first_png = shown_png(w)
    sliders[0].value = 1.0
    second = w.result
    assert second is not first and w.runs == 2
    assert np.allclose(second.run["x"][0], (1.0, sliders[1].value))
    assert not np.allclose(second.qp.u, first.qp.u)
    second_png = shown_png(w)
    assert second_png != first_png
    sliders[2].value = 5.0
    assert w.result is not second and w.figure.axes[0].get_title().count("alpha = 5.00") == 1
    assert shown_png(w) not in (first_png, second_png)


# ------------------------------------------------------------------ notebook 02
def test_fig_sdf_panels_and_errors() -> None:
    rect = Rectangle(1.0, 0.5)
    fig = teaching.fig_sdf(rect, (-2, 2, -1.5, 1.5), "one", resolution=41, arrows=5)
    assert isinstance(fig, Figure) and len(fig.axes) == 2  # the map and its colour bar
    assert fig.axes[0].get_title() == "one" and fig.axes[0].get_xlabel() == "q_b,x (m)"
    printed = lambda q: rectangle_sdf_as_printed(q, 1.0, 0.5)  # noqa: E731
    fig2 = teaching.fig_sdf([rect, printed], (-2, 2, -1.5, 1.5), ["a", "b"], suptitle="S", resolution=41, vlim=2.0)
    assert len(fig2.axes) == 4 and fig2.get_suptitle() == "S"
    mesh = fig2.axes[0].collections[0]
    X, Y, pts = grid((-2, 2, -1.5, 1.5), 41)
    assert np.allclose(np.asarray(mesh.get_array()).ravel(), rect.sdf(pts)[0])
    with pytest.raises(ValueError):
        teaching.fig_sdf([rect, rect], (-1, 1, -1, 1), ["only one"])
    # every line and marker has a legend entry, the gold outline under the name it is given
    fig3 = teaching.fig_sdf(printed, (-2, 2, -1.5, 1.5), "p", resolution=41, outlines=[rect.vertices],
                            outline_label="the rectangle itself")
    labels = [t.get_text() for t in fig3.axes[0].get_legend().get_texts()]
    assert labels == ["h = 0 (zero level set)", "contours every 0.25 m", "the rectangle itself", "gradient dh/dq_b"]


# ------------------------------------------------------------------ notebooks 02-04: the checkers' references, legends
def test_a_scene_names_every_line_and_marker_it_draws() -> None:
    # notebook 04 draws the last state of each run with draw_scene and a legend
    rec = simulate(load_scenario("single_integrator"), load_params("paper", "single_integrator"))
    ax = Figure().subplots()
    draw_scene(ax, rec, rec.t.size - 1)
    labels = [t.get_text() for t in ax.legend().get_texts()]
    assert {"obstacle paths so far", "robot reference point", "robot trajectory", "robot", "obstacles", "goal"} <= set(labels)
    assert labels.count("obstacle paths so far") == 1
