"""CBF rows of eqs. (15)-(20): values, Lie derivatives and dh/dt against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cbf_lab.barriers.cbf import CBFRows, cbf_margin, concatenate, point_rows, smallest_per_obstacle
from cbf_lab.dynamics import SingleIntegrator, Unicycle
from cbf_lab.errors import ArgumentError
from cbf_lab.geometry.frames import world_to_body
from cbf_lab.geometry.shapes import Circle, Rectangle, paper_L

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

REF = 23.0 / 30.0  # mean of the L's six vertices, (0.7667, 0.7667)

MODELS = {
    "single_integrator": SingleIntegrator((2.0, 2.0)),
    "single_integrator_turned": SingleIntegrator((2.0, 2.0), heading=0.3),
    "unicycle": Unicycle((2.0, 1.0)),
}
SHAPES = {
    "L_union": lambda: paper_L(model="union"),
    "L_polygon": lambda: paper_L(model="polygon"),
    "circle": lambda: Circle(0.6),
    "rectangle": lambda: Rectangle(0.9, 0.4),
}


def pose_of(model, x):
    if model.n == 3:
        return np.asarray(x[:2]), float(x[2])
    return np.asarray(x[:2]), float(model.heading)


def xdot_ref(model, x, u):
    if model.n == 2:
        return np.array([u[0], u[1]])
    return np.array([u[0] * math.cos(x[2]), u[0] * math.sin(x[2]), u[1]])


def h_ref(model, shape, x, q_w, offset=0.0):
    p, theta = pose_of(model, x)
    return shape.sdf(world_to_body(q_w, p, theta))[0] - offset


def total_derivative_fd(model, shape, x, u, q_w, v_w, eps):
    """d/dt h(x(t), q_w(t)) at t = 0, x moving along f + g u and the points with v_w."""
    xd = xdot_ref(model, x, u)
    hp = h_ref(model, shape, x + eps * xd, q_w + eps * v_w)
    hm = h_ref(model, shape, x - eps * xd, q_w - eps * v_w)
    return (hp - hm) / (2 * eps)


def random_state(rng, model):
    if model.n == 2:
        return rng.uniform(-5.0, 5.0, size=2)
    return np.array([*rng.uniform(-5.0, 5.0, size=2), rng.uniform(-math.pi, math.pi)])


# ---------------------------------------------------------------- values by hand
@pytest.mark.parametrize("robot_model", ["union", "polygon"])
def test_h_by_hand_geometry(robot_model):
    """A point 1 m to the right of the L's long edge, the robot at (5, 5), heading 0 and +90 deg."""
    shape = paper_L(model=robot_model)
    right_edge = 1.5 - REF  # body-frame x of the L's right edge
    q_b = np.array([[right_edge + 1.0, -0.5]])  # beside the edge y in [-REF, 0.8 - REF]
    # Single integrator, heading 0: world = p + q_b.
    x = np.array([5.0, 5.0])
    rows = point_rows(MODELS["single_integrator"], shape, x, x + q_b, np.zeros((1, 2)), np.array([0]))
    assert rows.h[0] == pytest.approx(1.0, abs=1e-12)
    # Moving the robot towards +x by v brings it closer: L_g h = (-1, 0).
    np.testing.assert_allclose(rows.Lgh[0], [-1.0, 0.0], atol=1e-12)
    # Unicycle facing +y: body (a, b) is world p + (-b, a).
    xu = np.array([5.0, 5.0, math.pi / 2])
    q_w = xu[:2] + np.array([[-q_b[0, 1], q_b[0, 0]]])
    rows = point_rows(MODELS["unicycle"], shape, xu, q_w, np.zeros((1, 2)), np.array([0]))
    assert rows.h[0] == pytest.approx(1.0, abs=1e-12)
    # The point lies ahead along the edge's normal (body +x, world +y): driving forward at v closes it at v.
    assert rows.Lgh[0, 0] == pytest.approx(-1.0, abs=1e-12)


def test_h_inside_the_L_by_hand():
    """At the reference point (inside the L): the exact polygon gives minus the distance to the
    inner corner (0.8, 0.8), the union of rectangles gives min(h1, h2) = -(0.8 - REF) (erratum 6)."""
    x = np.array([0.0, 0.0])
    q_w = np.zeros((1, 2))
    gap = 0.8 - REF
    poly = point_rows(MODELS["single_integrator"], paper_L(model="polygon"), x, q_w, np.zeros((1, 2)), np.array([0]))
    union = point_rows(MODELS["single_integrator"], paper_L(model="union"), x, q_w, np.zeros((1, 2)), np.array([0]))
    assert poly.h[0] == pytest.approx(-math.sqrt(2.0) * gap, abs=1e-12)
    assert union.h[0] == pytest.approx(-gap, abs=1e-12)


# ---------------------------------------------------------------- against the shape and frames
@pytest.mark.parametrize("model_name", list(MODELS))
@pytest.mark.parametrize("shape_name", list(SHAPES))
@pytest.mark.parametrize("seed", range(3))
def test_h_equals_sdf_of_body_point_minus_offset(model_name, shape_name, seed):
    rng = np.random.default_rng(seed)
    model, shape = MODELS[model_name], SHAPES[shape_name]()
    x = random_state(rng, model)
    q_w = x[:2] + rng.uniform(-3.0, 3.0, size=(40, 2))
    v_w = rng.normal(size=(40, 2))
    owner = rng.integers(0, 3, size=40)
    offset = rng.uniform(0.0, 0.5, size=40)
    rows = point_rows(model, shape, x, q_w, v_w, owner, offset)
    np.testing.assert_allclose(rows.h, h_ref(model, shape, x, q_w, offset), atol=1e-12)
    np.testing.assert_array_equal(rows.obstacle, owner)
    assert rows.Lgh.shape == (40, model.m) and rows.Lfh.shape == (40,) and rows.dh_dt.shape == (40,)
    np.testing.assert_array_equal(rows.Lfh, 0.0)  # drift-free robots
    # A scalar offset is subtracted from every row.
    rows_s = point_rows(model, shape, x, q_w, v_w, owner, 0.1)
    np.testing.assert_allclose(rows_s.h, h_ref(model, shape, x, q_w, 0.1), atol=1e-12)


@pytest.mark.parametrize("model_name", list(MODELS))
@pytest.mark.parametrize("shape_name", list(SHAPES))
@pytest.mark.parametrize("seed", range(4))
def test_time_derivative_against_finite_differences(model_name, shape_name, seed):
    rng = np.random.default_rng(1000 + seed)
    model, shape = MODELS[model_name], SHAPES[shape_name]()
    N = 60
    x = random_state(rng, model)
    u = rng.uniform(-1.0, 1.0, size=model.m) * np.asarray(model.u_max)
    q_w = x[:2] + rng.uniform(-3.0, 3.0, size=(N, 2))
    v_w = rng.normal(scale=0.8, size=(N, 2))
    rows = point_rows(model, shape, x, q_w, v_w, np.zeros(N, dtype=int), 0.05)
    predicted = rows.Lfh + rows.Lgh @ u + rows.dh_dt

    fd1 = total_derivative_fd(model, shape, x, u, q_w, v_w, 1e-6)
    fd2 = total_derivative_fd(model, shape, x, u, q_w, v_w, 1e-5)
    smooth = np.abs(fd1 - fd2) < 1e-5  # away from corners, medial axes and min switches
    assert smooth.sum() >= 0.7 * N, "too few smooth points to test"
    np.testing.assert_allclose(predicted[smooth], fd1[smooth], atol=2e-5)

    # Robot motion alone (static points) and point motion alone (robot at rest).
    fd_robot = total_derivative_fd(model, shape, x, u, q_w, np.zeros_like(v_w), 1e-6)
    fd_points = total_derivative_fd(model, shape, x, np.zeros(model.m), q_w, v_w, 1e-6)
    np.testing.assert_allclose((rows.Lgh @ u)[smooth], fd_robot[smooth], atol=2e-5)
    np.testing.assert_allclose(rows.dh_dt[smooth], fd_points[smooth], atol=2e-5)


@pytest.mark.parametrize("model_name", list(MODELS))
@pytest.mark.parametrize("shape_name", ["L_union", "L_polygon"])
def test_dh_dt_zero_for_static_points_and_when_excluded(model_name, shape_name):
    rng = np.random.default_rng(7)
    model, shape = MODELS[model_name], SHAPES[shape_name]()
    x = random_state(rng, model)
    q_w = x[:2] + rng.uniform(-3.0, 3.0, size=(30, 2))
    owner = np.zeros(30, dtype=int)
    static = point_rows(model, shape, x, q_w, np.zeros((30, 2)), owner)
    np.testing.assert_array_equal(static.dh_dt, 0.0)

    v_w = rng.normal(size=(30, 2))
    with_term = point_rows(model, shape, x, q_w, v_w, owner)
    without = point_rows(model, shape, x, q_w, v_w, owner, include_dh_dt=False)
    np.testing.assert_array_equal(without.dh_dt, 0.0)
    assert np.any(np.abs(with_term.dh_dt) > 1e-3)  # the term is really there when moving
    np.testing.assert_array_equal(without.h, with_term.h)
    np.testing.assert_array_equal(without.Lgh, with_term.Lgh)
    np.testing.assert_array_equal(static.Lgh, with_term.Lgh)


# ---------------------------------------------------------------- row selection
def synthetic_rows(rng, counts):
    owner = np.concatenate([np.full(c, i) for i, c in enumerate(counts)])
    rng.shuffle(owner)
    N = owner.size
    h = rng.normal(size=N)
    # Tie the other fields to h so a misaligned selection shows.
    return CBFRows(h, 10.0 * h, np.column_stack((h, -h)), 100.0 * h, owner)


@pytest.mark.parametrize("k", [1, 3, 6])
def test_smallest_per_obstacle(k):
    rng = np.random.default_rng(k)
    counts = [20, 2, 0, 9]  # obstacle 1 has fewer than k rows for k > 2, obstacle 2 none
    rows = synthetic_rows(rng, counts)
    kept = smallest_per_obstacle(rows, k)
    for i, c in enumerate(counts):
        mine = kept.h[kept.obstacle == i]
        assert mine.size == min(k, c)
        np.testing.assert_array_equal(np.sort(mine), np.sort(rows.h[rows.obstacle == i])[: min(k, c)])
    assert len(kept) == sum(min(k, c) for c in counts)
    np.testing.assert_array_equal(kept.Lfh, 10.0 * kept.h)
    np.testing.assert_array_equal(kept.Lgh, np.column_stack((kept.h, -kept.h)))
    np.testing.assert_array_equal(kept.dh_dt, 100.0 * kept.h)


def test_smallest_per_obstacle_nonpositive_k_keeps_all():
    rows = synthetic_rows(np.random.default_rng(0), [5, 4])
    for k in (0, -1):
        kept = smallest_per_obstacle(rows, k)
        assert len(kept) == len(rows)
        np.testing.assert_array_equal(np.sort(kept.h), np.sort(rows.h))


def test_min_per_obstacle():
    rng = np.random.default_rng(3)
    counts = [7, 1, 0, 4]
    rows = synthetic_rows(rng, counts)
    got = rows.min_per_obstacle(len(counts))
    assert got.shape == (4,)
    for i in range(4):
        mine = [h for h, o in zip(rows.h, rows.obstacle) if o == i]
        assert got[i] == (min(mine) if mine else math.inf)


def test_concatenate_stacks_rows():
    rng = np.random.default_rng(4)
    a, b = synthetic_rows(rng, [3]), synthetic_rows(rng, [0, 2])
    both = concatenate([a, b])
    assert len(both) == 5
    np.testing.assert_array_equal(both.h, np.concatenate((a.h, b.h)))
    np.testing.assert_array_equal(both.obstacle, np.concatenate((a.obstacle, b.obstacle)))


def test_the_cbf_margin_is_the_box_support_plus_dh_dt() -> None:
    # independent: sup over the box of -n . u is reached at the corner u = -sign(n) u_max
    rng = np.random.default_rng(5)
    angles = rng.uniform(-np.pi, np.pi, 40)
    n = np.column_stack((np.cos(angles), np.sin(angles)))
    u_max, v_o = np.array([2.0, 1.0]), np.array([0.3, -2.5])
    corners = -np.sign(n) * u_max
    want = np.einsum("ij,ij->i", -n, corners) + n @ v_o
    assert np.allclose(cbf_margin(n, u_max, v_o), want, atol=1e-12)
    assert cbf_margin(np.array([[0.0, 1.0]]), (2.0, 2.0), (0.0, -2.0))[0] == pytest.approx(0.0, abs=1e-12)
    assert cbf_margin(np.array([1.0, 0.0]), (2.0, 2.0), (-0.5, 0.0)).shape == (1,)  # one normal


@pytest.mark.parametrize("normals, u_max, v_o, key", [
    ([[np.nan, 1.0]], (2.0, 2.0), (0.0, 0.0), "normals"),
    ([[0.0, 1.0, 0.0]], (2.0, 2.0), (0.0, 0.0), "normals"),
    ([[0.0, 1.0]], (2.0, np.inf), (0.0, 0.0), "u_max"),
    ([[0.0, 1.0]], (2.0, 0.0), (0.0, 0.0), "u_max"),
    ([[0.0, 1.0]], (2.0,), (0.0, 0.0), "u_max"),
    ([[0.0, 1.0]], (2.0, 2.0), (np.nan, 0.0), "v_o"),
    ([[0.0, 1.0]], (2.0, 2.0), "fast", "v_o"),
])
def test_the_cbf_margin_refuses_bad_input(normals, u_max, v_o, key) -> None:
    with pytest.raises(ArgumentError, match=rf"^cbf_margin\(\): {key} = "):
        cbf_margin(normals, u_max, v_o)
