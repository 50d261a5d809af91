"""cbf_lab.output.control_plane: one QP step's half-planes, checked against independent numbers."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from cbf_lab.errors import ArgumentError
from cbf_lab.output.control_plane import ControlPlane, clip_halfplane, fig_control_plane, step_plane
from cbf_lab.params import load_params
from cbf_lab.simulation import simulate
from cbf_lab.study.deadlock_scenarios import deadlock_scenario
from cbf_lab.study.runner import method_params

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel


def shoelace(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * abs(float(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def legend_labels(ax) -> set[str]:
    return {t.get_text() for t in ax.get_legend().get_texts()}


@pytest.fixture(scope="module")
def pocket():
    sc = deadlock_scenario(0, "single_integrator")
    p = method_params(sc, load_params("paper", sc.dynamics), "exact_guard")
    return sc, p, simulate(sc, p)


def test_clip_halfplane_of_a_square() -> None:
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    half = clip_halfplane(square, np.array([1.0, 0.0]), 0.0)  # x <= 0
    assert shoelace(half) == pytest.approx(2.0) and half[:, 0].max() == pytest.approx(0.0)
    corner = clip_halfplane(square, np.array([1.0, 1.0]), -1.0)  # x + y <= -1: the triangle below the diagonal
    assert shoelace(corner) == pytest.approx(0.5)
    assert len(clip_halfplane(square, np.array([1.0, 0.0]), -2.0)) == 0
    assert len(clip_halfplane(np.zeros((0, 2)), np.array([1.0, 0.0]), 0.0)) == 0


def test_feasible_set_is_the_grid_count_of_every_row() -> None:
    # two CBF rows, one CLF row, a box: the polygon's area against a count of grid points (independent)
    Lgh = np.array([[0.6, 0.8], [-1.0, 0.2]])
    b = np.array([0.5, 1.2])
    plane = ControlPlane(np.array([1.0, -2.0]), -1.5, Lgh, b, (2.0, 1.5))
    g1, g2 = np.linspace(-2, 2, 801), np.linspace(-1.5, 1.5, 601)
    U = np.stack(np.meshgrid(g1, g2), axis=-1).reshape(-1, 2)
    ok = np.all(U @ Lgh.T >= -b, axis=1) & (U @ plane.LgV <= plane.clf_rhs)
    assert shoelace(plane.feasible_vertices()) == pytest.approx(ok.mean() * 12.0, abs=0.02)


def test_the_kkt_cone_verdict() -> None:
    # -L_g V = (0, -1) between the normals (-1, -1) and (1, -1): inside; with one normal (1, 0): outside
    inside = ControlPlane((0.0, 1.0), -1.0, np.array([[1.0, 1.0], [-1.0, 1.0]]), (0.0, 0.0), (1.0, 1.0), (0.0, 0.0))
    assert inside.inside and inside.residual == pytest.approx(0.0, abs=1e-9)
    outside = ControlPlane((0.0, 1.0), -1.0, np.array([[-1.0, 0.0]]), (0.0,), (1.0, 1.0), (0.0, 0.0))
    assert not outside.inside and outside.residual == pytest.approx(1.0)


@pytest.mark.parametrize("field, value", [
    ("LgV", (np.nan, 1.0)), ("LgV", (1.0, 2.0, 3.0)), ("clf_rhs", np.inf), ("Lgh", [[np.inf, 0.0]]),
    ("b", (1.0, 2.0)), ("u_max", (1.0, 0.0)), ("u", (np.nan, 0.0)), ("delta", np.nan),
])
def test_bad_rows_are_refused(field, value) -> None:
    good = dict(LgV=(1.0, 0.0), clf_rhs=-1.0, Lgh=[[0.0, 1.0]], b=(0.5,), u_max=(1.0, 1.0), u=(0.0, 0.0), delta=0.1)
    with pytest.raises(ArgumentError, match=rf"^ControlPlane\(\): {field} = "):
        ControlPlane(**{**good, field: value})


def test_step_plane_of_a_deadlock_is_in_the_cone(pocket):
    sc, p, rec = pocket
    assert rec.outcome == "deadlocked"
    plane = step_plane(sc, p, rec, rec.steps - 1)
    assert plane.inside and plane.residual < 0.05 and len(plane.b) >= 1 and plane.step == rec.steps - 1
    # the recorded control satisfies every active row with equality (within the active tolerance)
    assert np.all(np.abs(plane.Lgh @ plane.u + plane.b) <= 1e-4)
    fig = fig_control_plane(plane, title="t: ", normals=True)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_title().startswith(f"t: step {rec.steps - 1}: ") and "inside the cone" in ax.get_title()
    assert {"the rows' normals -L_g h", "-L_g V, the CLF's pull", "input box U (24e)"} <= legend_labels(ax)
    assert ax.get_xlabel() == "u_x (m/s)" and ax.get_ylabel() == "u_y (m/s)"
    for k in (rec.steps, -1, 1.5):
        with pytest.raises(ArgumentError, match="outside the record"):
            step_plane(sc, p, rec, k)


def test_step_plane_of_a_free_step_is_outside_the_cone(pocket):
    sc, p, rec = pocket
    plane = step_plane(sc, p, rec, 0)  # at the start nothing blocks the way
    assert not plane.inside and plane.residual == pytest.approx(1.0)


def test_figure_without_normals_and_an_infeasible_qp() -> None:
    plane = ControlPlane((1.0, 0.0), -5.0, np.array([[1.0, 0.0]]), (-3.0,), (2.0, 2.0))  # u_x >= 3: outside the box
    ax = fig_control_plane(plane, "none").axes[0]
    assert ax.get_title() == "none" and any("infeasible" in t.get_text() for t in ax.texts)
    assert "the rows' normals -L_g h" not in legend_labels(ax) and "feasible set (delta = 0)" not in legend_labels(ax)
