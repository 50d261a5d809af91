"""The exact whole-body CBF (cbf_lab.barriers.exact_cbf): rows against finite differences, min h against
the exact clearance, the corner that slips between samples, and the discrete-time guard."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.barriers.cbf import SampledCBF
from cbf_lab.geometry.clearance import clearance
from cbf_lab.dynamics import SingleIntegrator, Unicycle
from cbf_lab.barriers.exact_cbf import ExactCBF, discrete_guard_margin, robot_vertex_rows
from cbf_lab.scenario import scenario_from_mapping
from cbf_lab.errors import ShapeError
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Union, paper_L

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

MODELS = {
    "single_integrator": SingleIntegrator((2.0, 2.0)),
    "single_integrator_turned": SingleIntegrator((2.0, 2.0), heading=0.4),
    "unicycle": Unicycle((2.0, 1.0)),
}
#: Obstacle shapes in their own frames: convex, turned, non-convex (a U) and round.
OBSTACLES = {
    "rectangle": lambda: Rectangle(1.0, 0.5),
    "turned_rectangle": lambda: Rectangle(1.2, 0.4).transformed((0.0, 0.0), 0.7),
    "u_shape": lambda: Polygon([[-1, -1], [1, -1], [1, 1], [0.5, 1], [0.5, -0.4], [-0.5, -0.4], [-0.5, 1], [-1, 1]]),
    "circle": lambda: Circle(0.7),
}
L_WORLD = [[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]]
L_PARTS = [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5]]


def pose_of(model, x):
    return (np.asarray(x[:2]), float(x[2])) if model.n == 3 else (np.asarray(x[:2]), float(model.heading))


def xdot(model, x, u):
    if model.n == 2:
        return np.asarray(u, dtype=float)
    return np.array([u[0] * math.cos(x[2]), u[0] * math.sin(x[2]), u[1]])


def rotation(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def vertex_h(model, x, verts_b, shape, o):
    """h of each robot vertex in the obstacle's field, straight from the definition."""
    p, theta = pose_of(model, x)
    return shape.sdf(verts_b @ rotation(theta).T + p - o)[0]


def random_state(rng, model):
    xy = rng.uniform(-2.0, 2.0, size=2)
    return xy if model.n == 2 else np.array([*xy, rng.uniform(-math.pi, math.pi)])


# ------------------------------------------------------------ rows (b) against finite differences
@pytest.mark.parametrize("model_name", list(MODELS))
@pytest.mark.parametrize("obstacle", list(OBSTACLES))
def test_robot_vertex_rows_against_central_differences(model_name, obstacle):
    """L_g h u + dh/dt equals d/dt h along the robot's motion and the obstacle's, separately and together."""
    rng = np.random.default_rng([list(MODELS).index(model_name), list(OBSTACLES).index(obstacle)])
    model, shape = MODELS[model_name], OBSTACLES[obstacle]()
    verts = paper_L("polygon").vertices
    checked = 0
    for _ in range(25):
        x = random_state(rng, model)
        o = rng.uniform(-2.0, 2.0, size=2)
        v_o = rng.normal(scale=0.6, size=2)
        u = rng.uniform(-1.0, 1.0, size=model.m) * np.asarray(model.u_max)
        rows = robot_vertex_rows(model, x, verts, shape, o, v_o, obstacle=3, offset=0.05)
        np.testing.assert_allclose(rows.h, vertex_h(model, x, verts, shape, o) - 0.05, atol=1e-12)
        assert rows.Lgh.shape == (len(verts), model.m)
        np.testing.assert_array_equal(rows.obstacle, 3)
        np.testing.assert_array_equal(rows.Lfh, 0.0)
        xd = xdot(model, x, u)

        def fd(eps, robot=True, obst=True):
            a = vertex_h(model, x + eps * xd * robot, verts, shape, o + eps * v_o * obst)
            b = vertex_h(model, x - eps * xd * robot, verts, shape, o - eps * v_o * obst)
            return (a - b) / (2 * eps)

        smooth = np.abs(fd(1e-6) - fd(1e-5)) < 1e-6  # away from corners and medial axes
        checked += smooth.sum()
        np.testing.assert_allclose((rows.Lgh @ u + rows.dh_dt)[smooth], fd(1e-6)[smooth], atol=1e-6)
        np.testing.assert_allclose((rows.Lgh @ u)[smooth], fd(1e-6, obst=False)[smooth], atol=1e-6)
        np.testing.assert_allclose(rows.dh_dt[smooth], fd(1e-6, robot=False)[smooth], atol=1e-6)
    assert checked >= 0.8 * 25 * len(verts)


def test_robot_vertex_rows_static_obstacle_and_no_time_term():
    model, shape = MODELS["unicycle"], OBSTACLES["rectangle"]()
    x, verts, o = np.array([0.3, -2.0, 0.5]), paper_L("polygon").vertices, np.array([0.0, 1.0])
    static = robot_vertex_rows(model, x, verts, shape, o, np.zeros(2), 0)
    np.testing.assert_array_equal(static.dh_dt, 0.0)
    moving = robot_vertex_rows(model, x, verts, shape, o, np.array([0.3, -0.6]), 0)
    without = robot_vertex_rows(model, x, verts, shape, o, np.array([0.3, -0.6]), 0, include_dh_dt=False)
    assert np.abs(moving.dh_dt).max() > 0.1
    np.testing.assert_array_equal(without.dh_dt, 0.0)
    np.testing.assert_array_equal(without.h, moving.h)
    np.testing.assert_array_equal(without.Lgh, moving.Lgh)


def test_robot_vertex_row_by_hand():
    """A vertex 0.5 m below a rectangle's bottom edge: h = 0.5, moving up closes it, the obstacle moving down too."""
    model = MODELS["single_integrator"]
    shape = Rectangle(1.0, 0.5)  # bottom edge at y = -0.5 in its frame
    rows = robot_vertex_rows(model, np.array([0.0, -1.0]), np.array([[0.0, 0.0]]), shape,
                             np.zeros(2), np.array([0.0, -0.7]), 0)
    assert rows.h[0] == pytest.approx(0.5, abs=1e-15)
    np.testing.assert_allclose(rows.Lgh[0], [0.0, -1.0], atol=1e-15)
    assert rows.dh_dt[0] == pytest.approx(-0.7, abs=1e-15)


# ------------------------------------------------------------ min h = exact clearance
def random_disjoint_configs(rng, model, shape, n):
    """Robot states and obstacle positions where the L and the obstacle are apart (clearance > 1 mm)."""
    robot_b = paper_L("polygon")
    out = []
    while len(out) < n:
        x = random_state(rng, model)
        o = x[:2] + rng.uniform(-3.0, 3.0, size=2)
        p, theta = pose_of(model, x)
        c = clearance(robot_b.transformed(p, theta), shape.transformed(o, 0.0))
        if c > 1e-3:
            out.append((x, o, c))
    return out


@pytest.mark.parametrize("robot_model", ["union", "polygon"])
@pytest.mark.parametrize("model_name", ["single_integrator_turned", "unicycle"])
def test_min_h_equals_exact_clearance_when_disjoint(robot_model, model_name):
    """min over every row of an obstacle = the exact distance between robot and obstacle, to 1e-9 m."""
    rng = np.random.default_rng(11)
    model = MODELS[model_name]
    shapes = [f() for f in OBSTACLES.values()]
    cbf = ExactCBF(model, paper_L(robot_model), shapes)
    for j, shape in enumerate(shapes):
        for x, o, c in random_disjoint_configs(rng, model, shape, 40):
            positions = np.full((len(shapes), 2), 100.0) + 10.0 * np.arange(len(shapes))[:, None]  # others far away
            positions[j] = o
            rows = cbf.rows(x, positions, np.zeros_like(positions))
            assert rows.min_per_obstacle(len(shapes))[j] == pytest.approx(c, abs=1e-9), (j, x, o)


def test_union_rows_are_per_part():
    """Each rectangle of the L has its own rows (no CBF on min(h1, h2)): 2 parts x (obstacle vertices + robot vertices)."""
    model = MODELS["unicycle"]
    cbf = ExactCBF(model, paper_L("union"), [Rectangle(1.0, 0.5), Circle(0.5)])
    rows = cbf.rows(np.array([0.0, 0.0, 0.3]), np.array([[4.0, 0.0], [0.0, 4.0]]), np.zeros((2, 2)))
    # part rows: 4 rectangle vertices + 1 circle centre (a), 4 part vertices in the rectangle's field (b)
    assert len(rows) == 2 * (4 + 1 + 4)
    assert (rows.obstacle == 0).sum() == 2 * (4 + 4) and (rows.obstacle == 1).sum() == 2


def test_margin_and_guard_are_subtracted_from_every_row():
    model = MODELS["unicycle"]
    shapes = [Rectangle(1.0, 0.5), Circle(0.5)]
    args = (np.array([0.2, 0.1, 0.3]), np.array([[3.0, 0.5], [-0.5, 3.0]]), np.array([[0.1, 0.0], [0.0, -0.5]]))
    plain = ExactCBF(model, paper_L(), shapes).rows(*args)
    guarded = ExactCBF(model, paper_L(), shapes, margin=0.1, discrete_guard=0.05).rows(*args)
    np.testing.assert_allclose(guarded.h, plain.h - 0.15, atol=1e-15)
    np.testing.assert_array_equal(guarded.Lgh, plain.Lgh)
    np.testing.assert_array_equal(guarded.dh_dt, plain.dh_dt)


# ------------------------------------------------------------ what sampling misses
def test_corner_between_two_samples_is_seen_only_by_the_exact_rows():
    """The L's outer corner pushed 0.2 m into a 4 x 2 rectangle between two of its M = 8 samples."""
    model = MODELS["unicycle"]
    robot = paper_L("union")
    wall = Rectangle(2.0, 1.0)  # bottom edge y = -1; arc-length samples 1.5 m apart: x = -2, -0.5, 1.0 there
    corner_b = paper_L("polygon").vertices[0]  # the (0, 0) corner of the L, in the body frame
    theta = -3.0 * math.pi / 4.0  # turns that corner to point straight up (+y)
    tip = np.array([0.25, -1.0 + 0.2])
    p = tip - rotation(theta) @ corner_b
    x = np.array([*p, theta])
    o = np.zeros((1, 2))

    sampled = SampledCBF(model, robot, [wall], M=8).rows(x, o, np.zeros((1, 2)))
    exact = ExactCBF(model, robot, [wall]).rows(x, o, np.zeros((1, 2)))
    depth = clearance(paper_L("polygon").transformed(p, theta), wall)
    assert sampled.h.min() > 0.2  # every sampled point is well outside the robot
    assert depth == pytest.approx(-0.2, abs=1e-9)  # yet the corner is 0.2 m deep in the obstacle
    assert exact.h.min() == pytest.approx(-0.2, abs=1e-9)  # the robot-vertex row sees it


WALL = {
    "name": "wall", "dynamics": "single_integrator",
    "robot": {"vertices": L_WORLD, "parts": L_PARTS},
    "goal": {"position": [12.0, 10.0]},
    "obstacles": [{"name": "wall", "shape": "polygon", "vertices": [[1.5, 5.5], [5.5, 1.5], [6.5, 2.5], [2.5, 6.5]]}],
}


def test_closed_loop_sampled_penetrates_exact_does_not():
    """A wall across the path: at M = 24 the robot ends 0.19 m inside it with every sampled h > 0."""
    scenario = scenario_from_mapping(WALL)
    params = dataclasses.replace(load_params("paper", "single_integrator"), t_max=6.0)
    sampled = simulate(scenario, params)
    exact = simulate(scenario, dataclasses.replace(params, cbf="exact"))
    assert sampled.min_h.min() > 0 and sampled.clearance.min() < -0.1
    assert exact.clearance.min() > -1e-9
    np.testing.assert_allclose(exact.min_h[:, 0], exact.clearance[:-1, 0], atol=1e-9)  # h is the clearance


# ------------------------------------------------------------ discrete time
@pytest.mark.parametrize("obstacle", ["rectangle", "turned_rectangle", "circle"])
def test_single_integrator_euler_step_never_loses(obstacle):
    """Translation only, convex parts and obstacles: every row is convex along the step, so the
    linear prediction h + dt (L_g h u + dh/dt) is a lower bound of h after the step."""
    rng = np.random.default_rng(5)
    model, shape, dt = MODELS["single_integrator"], OBSTACLES[obstacle](), 0.1
    cbf = ExactCBF(model, paper_L("union"), [shape])
    for _ in range(200):
        x = random_state(rng, model)
        o = x + rng.uniform(-2.5, 2.5, size=2)
        v_o = rng.normal(scale=0.6, size=2)
        u = rng.uniform(-2.0, 2.0, size=2)
        now = cbf.rows(x, o[None], v_o[None])
        after = cbf.rows(x + dt * u, (o + dt * v_o)[None], v_o[None])
        assert np.all(after.h >= now.h + dt * (now.Lgh @ u + now.dh_dt) - 1e-12)


def test_unicycle_turning_loses_at_most_the_centripetal_term():
    """Turning in place at omega: a robot vertex's row loses at most dt^2 omega^2 |v_b| / 2."""
    rng = np.random.default_rng(8)
    model, dt = MODELS["unicycle"], 0.1
    verts = paper_L("polygon").vertices
    bound = 0.5 * dt**2 * np.hypot(verts[:, 0], verts[:, 1])
    worst = 0.0
    for _ in range(300):
        x = random_state(rng, model)
        o = x[:2] + rng.uniform(-2.5, 2.5, size=2)
        shape = OBSTACLES["rectangle"]()
        u = np.array([0.0, rng.choice([-1.0, 1.0])])
        now = robot_vertex_rows(model, x, verts, shape, o, np.zeros(2), 0)
        after = robot_vertex_rows(model, x + dt * xdot(model, x, u), verts, shape, o, np.zeros(2), 0)
        loss = now.h + dt * (now.Lgh @ u) - after.h
        assert np.all(loss <= bound + 1e-12)
        worst = max(worst, float((loss / bound).max()))
    assert worst > 0.5  # the bound is nearly reached: the loss is real


def test_discrete_guard_margin():
    L = paper_L("union")
    r_max = math.hypot(23 / 30, 23 / 30)  # the L's (0, 0) corner, farthest from the reference point
    assert discrete_guard_margin(MODELS["unicycle"], L, 0.1, 1.0) == pytest.approx(0.1 * r_max / 2, rel=1e-12)
    assert discrete_guard_margin(MODELS["unicycle"], L, 0.1, 2.0) == pytest.approx(0.1 * r_max / 4, rel=1e-12)
    with_circle = discrete_guard_margin(MODELS["unicycle"], L, 0.1, 1.0, [Rectangle(1, 1), Circle(0.5)])
    assert with_circle == pytest.approx(0.1 * (r_max + 0.5) / 2, rel=1e-12)
    assert discrete_guard_margin(MODELS["single_integrator"], L, 0.1, 1.0) == 0.0
    for bad in (0.0, -0.1, math.nan, True):
        with pytest.raises(ValueError, match="dt must be"):
            discrete_guard_margin(MODELS["unicycle"], L, bad, 1.0)
    with pytest.raises(ValueError, match="alpha must be"):
        discrete_guard_margin(MODELS["unicycle"], L, 0.1, 0.0)


# ---------------------------------------------------------------- the one-pass fast path
def _fast_and_general(scenario, margin=0.05, guard=0.01):
    from cbf_lab.barriers.exact_cbf import ExactCBF

    params = load_params("paper", scenario.dynamics)
    model = scenario.dynamics_model(params)
    shapes = [o.shape for o in scenario.obstacles]
    fast = ExactCBF(model, scenario.robot_shape("union"), shapes, margin=margin, discrete_guard=guard)
    general = ExactCBF(model, scenario.robot_shape("union"), shapes, margin=margin, discrete_guard=guard,
                       fast_path=False)
    return model, fast, general


@pytest.mark.parametrize("name", ["single_integrator", "unicycle"])
def test_fast_path_equals_general_rows(name):
    """S1/S2 (L of rectangles, axis-aligned box obstacles, a circle) take the one-pass path,
    and it gives the same rows as the general per-part, per-obstacle path."""
    scenario = load_scenario(name)
    model, fast, general = _fast_and_general(scenario)
    assert fast._fast and not general._fast
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = scenario.initial_state() + rng.normal(0.0, 2.0, model.n)
        pos = np.array([o.position for o in scenario.obstacles]) + rng.normal(0.0, 1.0, (len(scenario.obstacles), 2))
        vel = rng.normal(0.0, 1.0, (len(scenario.obstacles), 2))
        a, b = fast.rows(x, pos, vel), general.rows(x, pos, vel)
        assert len(a) == len(b)
        ka, kb = np.lexsort((a.h, a.obstacle)), np.lexsort((b.h, b.obstacle))
        np.testing.assert_array_equal(a.obstacle[ka], b.obstacle[kb])
        np.testing.assert_allclose(a.h[ka], b.h[kb], atol=1e-12)
        np.testing.assert_allclose(a.Lgh[ka], b.Lgh[kb], atol=1e-12)
        np.testing.assert_allclose(a.dh_dt[ka], b.dh_dt[kb], atol=1e-12)


def test_fast_path_takes_turned_rectangles():
    """A rectangle obstacle at a fixed angle is a box for the fast path too."""
    from cbf_lab.barriers.exact_cbf import _box
    from cbf_lab.geometry.shapes import Polygon

    a = 0.4
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    box = np.array([[-1.0, -0.5], [1.0, -0.5], [1.0, 0.5], [-1.0, 0.5]]) @ R.T
    centre, halves, angle = _box(Polygon(box))
    np.testing.assert_allclose(centre, 0.0, atol=1e-12)
    np.testing.assert_allclose(halves, [1.0, 0.5])
    assert angle == pytest.approx(a)
    assert _box(Polygon([[0.0, 0.0], [2.0, 0.0], [2.5, 1.0], [0.5, 1.0]])) is None  # a parallelogram


@pytest.mark.parametrize("robot_model", ["union", "polygon"])
def test_general_path_rows_b_are_robot_vertex_rows(robot_model):
    """The general path's one-pass rows (b) are, bit for bit, robot_vertex_rows of each polygonal obstacle
    (a Rectangle obstacle measured in the Polygon field of its vertices, equal to its box field to 1e-15 m)."""
    model = MODELS["unicycle"]
    shapes = [OBSTACLES["u_shape"](), Circle(0.5), OBSTACLES["turned_rectangle"](), Rectangle(1.0, 0.5)]
    robot = paper_L(robot_model)
    cbf = ExactCBF(model, robot, shapes, margin=0.02, fast_path=False)
    rng = np.random.default_rng(4)
    verts = np.vstack([part.vertices for part in (robot.parts if robot_model == "union" else [robot])])
    for _ in range(10):
        x = random_state(rng, model)
        pos = rng.uniform(-3.0, 3.0, size=(len(shapes), 2))
        vel = rng.normal(size=(len(shapes), 2))
        rows = cbf.rows(x, pos, vel)
        b = rows.select(slice(len(rows) - 3 * len(verts), None))
        for k, i in enumerate((0, 2, 3)):
            field = Polygon(shapes[i].vertices) if isinstance(shapes[i], Rectangle) else shapes[i]  # as the batch
            ref = robot_vertex_rows(model, x, verts, field, pos[i], vel[i], i, 0.02)
            got = b.select(slice(k * len(verts), (k + 1) * len(verts)))
            for name in ("h", "Lfh", "Lgh", "dh_dt", "obstacle"):
                np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))


def test_exact_cbf_refuses_other_obstacle_shapes():
    with pytest.raises(ShapeError, match="exact CBF obstacle 1 must be a Circle, Rectangle or Polygon"):
        ExactCBF(MODELS["unicycle"], paper_L(), [Circle(1.0), Union([Rectangle(1, 1), Circle(0.5)])])
