"""The planner escape's motion primitives, collision check, time budget and argument checks (issue 19)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from cbf_lab.dynamics import SingleIntegrator, Unicycle
from cbf_lab.geometry.shapes import PAPER_L_VERTICES, Circle, Polygon, Rectangle
from cbf_lab.liveness.escape import EscapeContext
from cbf_lab.liveness.planner import LatticeSearch, PlannerEscape, Scene, holonomic_primitives, unicycle_primitives

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

U_MAX = (2.0, 1.0)  # the paper's unicycle bounds (v m/s, omega rad/s)
DT = 0.1


def _context(model=None, obstacles=None, velocity=((0.0, 0.0), (0.0, -0.6)), n_steps=200):
    """A small scene: the paper's L (reference point at its vertex mean), a static box and a circle crossing."""
    model = model or Unicycle(u_max=U_MAX)
    robot = Polygon(PAPER_L_VERTICES - PAPER_L_VERTICES.mean(axis=0))
    shapes = obstacles or [Rectangle(0.5, 1.0), Circle(0.6)]
    start = np.array([(5.0, 0.5), (8.0, 6.0)])[:len(shapes)]
    vel = np.array(velocity)[:len(shapes)]
    t = np.arange(n_steps + 1) * DT
    track = start[None] + t[:, None, None] * vel[None]
    return EscapeContext(model, robot, shapes, track, np.array((10.0, 1.0, 0.0)), 0.0, DT)


def test_each_unicycle_primitive_is_a_unicycle_trajectory_within_the_input_bounds():
    prims = unicycle_primitives(2.0, U_MAX[1], 0.4, 0.2, 0.3, 1.1, obstacle_speed=0.7)
    assert np.all(np.abs(prims.u[:, 0]) <= U_MAX[0]) and np.all(np.abs(prims.u[:, 1]) <= U_MAX[1])
    assert (prims.u[:, 0] < 0).any() and (prims.u[:, 0] == 0).any()  # reversing arcs and turns in place
    model = Unicycle(u_max=U_MAX)
    n_sub = 200
    for u, T, tau, local in zip(prims.u, prims.duration, prims.tau, prims.local):
        assert tau[-1] == pytest.approx(T)
        x, t_now = np.zeros(3), 0.0
        for target, pose in zip(tau, local):
            h = (target - t_now) / n_sub
            for _ in range(n_sub):
                x = model.step(x, u, h, "rk4")
            t_now = target
            np.testing.assert_allclose(x, pose, atol=1e-9)


def test_edges_from_a_pose_are_the_primitives_moved_there():
    ctx = _context()
    esc = PlannerEscape(ctx)
    s = esc.start_search(0, np.array((1.0, 2.0, 0.7)))
    edges = s._edges(np.array((1.0, 2.0, 0.7)))
    model = Unicycle(u_max=U_MAX)
    for p, (u, tau) in enumerate(zip(esc.primitives.u, esc.primitives.tau)):
        x = np.array((1.0, 2.0, 0.7))
        t_now = 0.0
        for k, target in enumerate(tau):
            for _ in range(100):
                x = model.step(x, u, (target - t_now) / 100, "rk4")
            t_now = target
            np.testing.assert_allclose(x, edges[p, k], atol=1e-9)


def test_holonomic_primitives_are_single_integrator_moves_within_the_bounds():
    prims = holonomic_primitives(2.0, 0.25, 0.3)
    assert np.all(np.abs(prims.u) <= 2.0 + 1e-12)
    np.testing.assert_allclose(prims.local[:, -1, :2], prims.u * prims.duration[:, None], atol=1e-12)
    assert np.all(prims.local[..., 2] == 0.0)


def _path_clearances(ctx, poses, times):
    """Exact clearance of the robot polygon at each path pose to each obstacle at its predicted position."""
    scene = Scene(ctx, 0)
    pos = scene.positions(times)
    out = np.empty((len(poses), len(ctx.obstacles)))
    body = np.asarray(ctx.robot.vertices)
    for i, (x, y, th) in enumerate(poses):
        c, s = math.cos(th), math.sin(th)
        ring = np.column_stack((x + c * body[:, 0] - s * body[:, 1], y + s * body[:, 0] + c * body[:, 1]))
        for j, shape in enumerate(ctx.obstacles):
            out[i, j] = shapely.Polygon(ring).distance(shape.transformed(pos[i, j], 0.0).to_shapely())
    return out


@pytest.mark.parametrize("model", [Unicycle(u_max=U_MAX), SingleIntegrator(u_max=(2.0, 2.0))])
def test_a_planned_path_keeps_the_margin_to_the_predicted_obstacles(model):
    ctx = _context(model)
    esc = PlannerEscape(ctx)
    x0 = np.array((0.0, 1.0, 0.0)) if model.n == 3 else np.array((0.0, 1.0))
    search = esc.start_search(0, x0)
    assert search.run(lambda: False) == "found"
    poses, times, speeds = search.path()
    assert np.hypot(*(poses[-1, :2] - ctx.goal[:2])) <= esc.goal_tolerance
    assert np.all(np.diff(times) > 0) and np.all(speeds <= U_MAX[0] + 1e-12)
    clear = _path_clearances(ctx, poses, times)
    assert clear[1:].min() > esc.margin * (1 - 0.01)  # the grown obstacles' 16-gon joins: within 1 % of the margin
    # the straight line is blocked by the box: the path goes around it
    assert np.abs(poses[:, 1] - 1.0).max() > 0.5


def test_the_budget_cuts_each_step_and_the_search_resumes_to_the_one_shot_path():
    ctx = _context()
    now = [0.0]

    tick = 2.0**-10  # a fake clock: about 1 ms per call (a power of two: the differences are exact)

    def clock():
        now[0] += tick
        return now[0]

    budgeted = PlannerEscape(ctx, budget=5 * tick, expansions=10**6, first_budget=5 * tick, first_expansions=10**6,
                             clock=clock)
    x0 = np.array((0.0, 1.0, 0.0))
    steps = 0
    expanded = []
    while budgeted.path is None:
        budgeted.goal(0 if steps == 0 else steps, x0, None, False)
        expanded.append(budgeted.search.expanded if budgeted.search is not None else None)
        steps += 1
        assert steps < 500
    assert steps > 3 and budgeted.clock_cuts >= steps - 1
    # each step: the budget is 5 clock calls after the step's first read, one per expansion
    counts = [e for e in expanded if e is not None]
    assert counts and all(b - a <= 5 for a, b in zip([0] + counts, counts))
    oneshot = PlannerEscape(ctx)
    s = oneshot.start_search(0, x0)
    assert s.run(lambda: False) == "found"
    poses, times, speeds = s.path()
    np.testing.assert_array_equal(budgeted.path_poses, poses)
    np.testing.assert_array_equal(budgeted.path_times, times)


def test_the_expansion_limit_makes_the_search_deterministic_whatever_the_clock():
    ctx = _context()
    a = PlannerEscape(ctx, expansions=3, clock=lambda: 0.0)
    b = PlannerEscape(ctx, expansions=3, clock=iter(np.arange(0.0, 1e3, 1e-6)).__next__)
    x0 = np.array((0.0, 1.0, 0.0))
    for k in range(400):
        ga, gb = a.goal(k, x0, None, False), b.goal(k, x0, None, False)
        np.testing.assert_array_equal(ga, gb)
        if a.path is not None:
            break
    assert a.path is not None and a.search_steps > 1
    np.testing.assert_array_equal(a.path_poses, b.path_poses)


@pytest.mark.parametrize("name", ["resolution", "margin", "speed", "duration", "turn_cost", "weight", "lookahead",
                                  "reach", "goal_tolerance", "pad", "check_every", "max_deviation",
                                  "replan_every", "stall_time", "stall_distance", "headings", "expansions",
                                  "max_expansions", "batch", "ramp", "sync_gain", "speed_gap", "first_expansions"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_or_infinite_parameters_raise_a_value_error_naming_them(name, bad):
    with pytest.raises(ValueError, match=rf"PlannerEscape: {name} must be"):
        PlannerEscape(_context(), **{name: bad})


@pytest.mark.parametrize("name", ["budget", "first_budget"])
@pytest.mark.parametrize("bad", [math.nan, -math.inf, 0.0, -1.0])
def test_a_clock_budget_is_positive_or_inf(name, bad):
    with pytest.raises(ValueError, match=rf"PlannerEscape: {name} must be"):
        PlannerEscape(_context(), **{name: bad})


def test_by_default_no_clock_cuts_a_search():
    calls = []

    def clock() -> float:  # a clock that races: one hour per call
        calls.append(None)
        return 3600.0 * len(calls)

    a = PlannerEscape(_context(), clock=clock)
    b = PlannerEscape(_context())
    x0 = np.array((0.0, 1.0, 0.0))
    for k in range(400):
        np.testing.assert_array_equal(a.goal(k, x0, None, False), b.goal(k, x0, None, False))
        if a.path is not None:
            break
    assert a.path is not None and a.clock_cuts == 0
    np.testing.assert_array_equal(a.path_poses, b.path_poses)


def test_a_clock_that_is_not_callable_is_refused():
    with pytest.raises(ValueError, match="clock must be a callable"):
        PlannerEscape(_context(), clock=0.0)


def _straight_path(esc, n=101, length=10.0):
    """Give ``esc`` a straight path along y = 1 at the plan's speed (timed from step 0)."""
    x = np.linspace(0.0, length, n)
    poses = np.column_stack((x, np.ones(n), np.zeros(n)))
    times = x / esc.plan_speed
    esc._adopt(poses, times, np.full(n, esc.plan_speed))
    esc.sched = (0, 0)


def test_timed_tracking_slows_a_robot_ahead_of_the_schedule_and_hurries_one_behind():
    ctx = _context(obstacles=[Circle(0.3)], velocity=((0.0, 0.0),))
    esc = PlannerEscape(ctx, tracking="timed")
    _straight_path(esc)
    k = 20  # 2 s: the schedule expects the robot at 2 s x plan speed
    due = 2.0 * esc.plan_speed
    reach = {}
    for name, s in (("ahead", due + 1.0), ("on time", due), ("behind", due - 1.0)):
        p = np.array((s, 1.0))
        esc.index = 0
        esc._progress(p)
        goal = esc._target(np.array((s, 1.0, 0.0)), p, k)
        reach[name] = float(np.hypot(*(goal[:2] - p)))
    assert reach["ahead"] < reach["on time"] < reach["behind"]
    # on time: the plain pursuit distance (reach x the plan's speed)
    assert reach["on time"] == pytest.approx(esc.reach * esc.plan_speed)
    pursuit = PlannerEscape(ctx, tracking="pursuit")
    _straight_path(pursuit)
    p = np.array((due + 1.0, 1.0))
    pursuit._progress(p)
    assert float(np.hypot(*(pursuit._target(np.array((*p, 0.0)), p, k)[:2] - p))) == pytest.approx(reach["on time"])


def test_a_moving_obstacle_needs_the_extra_speed_gap_a_static_one_does_not():
    # one circle, 1.2 m to the right of the robot's reference point at every step: moving at 0.6 m/s or static
    for velocity, expect_extra in ((((0.0, 0.0),), False), (((0.6, 0.0),), True)):
        ctx = _context(obstacles=[Circle(0.3)], velocity=velocity, model=SingleIntegrator(u_max=(2.0, 2.0)))
        esc = PlannerEscape(ctx, speed_gap=0.8)
        np.testing.assert_allclose(esc.extra, [0.8 * 0.6 if expect_extra else 0.0], atol=1e-9)
    scene = Scene(ctx, 0, extra=esc.extra)
    track = ctx.obstacle_position
    c0 = scene.clearance(np.array((track[0, 0, 0] - 2.0, track[0, 0, 1], 0.0)))
    pose = np.array([(track[0, 0, 0] - 2.0, track[0, 0, 1], 0.0)])
    gap = c0 - 0.2  # the plain gap holds, the gap plus the full extra (0.48 m) does not
    assert scene.clearance_ok(pose, np.zeros(1), gap, 0.0)[0]
    assert not scene.clearance_ok(pose, np.zeros(1), gap, 1.0)[0]


def test_the_first_search_step_gets_its_own_quota():
    ctx = _context()
    x0 = np.array((0.0, 1.0, 0.0))
    esc = PlannerEscape(ctx, expansions=3, first_expansions=7, clock=lambda: 0.0)
    esc.goal(0, x0, None, False)
    assert esc.search is not None and esc.search.expanded == 7  # step 0: the robot is at rest, waiting
    esc.goal(1, x0, None, False)
    assert esc.search is None or esc.search.expanded == 10  # then the per-step quota
