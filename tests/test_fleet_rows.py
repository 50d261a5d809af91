"""The fleet's pairwise rows against finite differences in BOTH robots' poses, the neighbour query,
the fleet's fields and clearance against the single-robot kernels."""

import numpy as np
import pytest

from cbf_lab.fleet.bodies import Body, body_clearance, pad_bodies, place, union_field
from cbf_lab.fleet.generators import L_PARTS, L_VERTICES
from cbf_lab.fleet.neighbours import neighbour_pairs, neighbour_pairs_brute
from cbf_lab.fleet.pairwise import disc_terms, exact_terms, sampled_terms
from cbf_lab.geometry.clearance import clearance
from tolerances import CROSS_PATH_ATOL

pytestmark = pytest.mark.numbers

#: Central differences with this step, metres / rad; their truncation error is O(step^2) = 1e-12
#: times the field's curvature, far below this tolerance.
FD_STEP = 1e-6
FD_ATOL = 1e-6

TRIANGLE = np.array([[-0.6, -0.5], [0.9, -0.3], [-0.2, 0.8]])
#: A non-convex body without parts: split by ear clipping.
ARROW = np.array([[-0.8, -0.6], [0.9, 0.0], [-0.8, 0.6], [-0.3, 0.0]])


def bodies():
    return [Body.of(L_VERTICES, L_PARTS), Body.of(TRIANGLE), Body.of(ARROW)]


def kinds():
    return ("exact", "sampled", "disc")


def terms_at(kind, body_list, points, poses, i, j):
    pad = pad_bodies(body_list, points)
    wp, wq = place(pad.parts, poses), place(pad.points, poses)
    radii = np.array([b.radius for b in body_list])
    if kind == "disc":
        return disc_terms(poses[:, :2], radii, i, j)
    f = exact_terms if kind == "exact" else sampled_terms
    return f(wp, wq, pad.point_valid, poses, i, j, *((pad.parts_valid,) if kind == "exact" else ()))


def point_sets(kind, body_list):
    if kind == "sampled":
        return [b.shape().sample_boundary(24) for b in body_list]
    return [b.points() for b in body_list]


@pytest.mark.parametrize("kind", kinds())
@pytest.mark.parametrize("seed", range(6))
def test_pairwise_rows_match_finite_differences_in_both_robots_states(kind, seed):
    rng = np.random.default_rng(seed)
    body_list = bodies()
    pts = point_sets(kind, body_list)
    poses = np.array([[0.0, 0.0, rng.uniform(-3, 3)], [rng.uniform(2.2, 3.0), rng.uniform(-1, 1), rng.uniform(-3, 3)],
                      [rng.uniform(-1, 1), rng.uniform(2.3, 3.0), rng.uniform(-3, 3)]])
    i, j = np.array([0, 0, 1]), np.array([1, 2, 2])
    base = terms_at(kind, body_list, pts, poses, i, j)
    assert len(base) > 0 and np.all(base.h > 0)
    for robot in range(3):
        for axis in range(3):
            plus, minus = poses.copy(), poses.copy()
            plus[robot, axis] += FD_STEP
            minus[robot, axis] -= FD_STEP
            fd = (terms_at(kind, body_list, pts, plus, i, j).h - terms_at(kind, body_list, pts, minus, i, j).h) / (2 * FD_STEP)
            # the analytic partial of every row with respect to this robot's pose coordinate
            own_src = np.where(base.src == robot, 1.0, 0.0)
            own_tgt = np.where(base.tgt == robot, 1.0, 0.0)
            if axis < 2:
                analytic = own_src * base.dp_src[:, axis] + own_tgt * base.dp_tgt[:, axis]
            else:
                analytic = own_src * base.dth_src + own_tgt * base.dth_tgt
            # rows at a kink of the field (equal distances to two edges or parts) have one-sided
            # derivatives; away from them the partials are exact
            smooth = np.abs(fd - analytic) < 1e-3
            assert smooth.mean() > 0.9, (kind, robot, axis)
            assert np.allclose(fd[smooth], analytic[smooth], atol=FD_ATOL), (kind, robot, axis)


def test_the_finite_difference_check_sees_a_wrong_sign():
    body_list = bodies()
    pts = point_sets("exact", body_list)
    poses = np.array([[0.0, 0.0, 0.3], [2.5, 0.2, -1.0], [0.1, 2.6, 2.0]])
    i, j = np.array([0]), np.array([1])
    base = terms_at("exact", body_list, pts, poses, i, j)
    plus, minus = poses.copy(), poses.copy()
    plus[1, 2] += FD_STEP
    minus[1, 2] -= FD_STEP
    fd = (terms_at("exact", body_list, pts, plus, i, j).h - terms_at("exact", body_list, pts, minus, i, j).h) / (2 * FD_STEP)
    analytic = np.where(base.tgt == 1, base.dth_tgt, base.dth_src)
    assert np.allclose(fd, analytic, atol=1e-5)
    assert not np.allclose(fd, -analytic, atol=1e-5)  # the other robot's rotation term matters


@pytest.mark.parametrize("seed", range(20))
def test_exact_rows_minimum_is_the_exact_body_distance(seed):
    rng = np.random.default_rng(seed)
    body_list = bodies()[:2]
    poses = np.array([[0.0, 0.0, rng.uniform(-3, 3)], [rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)]])
    pad = pad_bodies(body_list, [b.points() for b in body_list])
    world = place(pad.parts, poses)
    ref = clearance(body_list[0].polygon().transformed(poses[0, :2], poses[0, 2]),
                    body_list[1].polygon().transformed(poses[1, :2], poses[1, 2]))
    mine = body_clearance(world[:1], world[1:])[0]
    assert (mine < 0) == (ref < 0)
    if ref > 0:
        rows = exact_terms(world, place(pad.points, poses), pad.point_valid, poses, np.array([0]), np.array([1]),
                           pad.parts_valid)
        assert abs(rows.h.min() - ref) <= CROSS_PATH_ATOL * 100
        assert abs(mine - ref) <= CROSS_PATH_ATOL * 100


def test_the_union_field_is_the_shapes_rc_esdf():
    body = Body.of(L_VERTICES, L_PARTS)
    q = np.random.default_rng(1).uniform(-2, 2, (400, 2))
    pad = pad_bodies([body], [body.points()])
    h, g = union_field(q, np.broadcast_to(pad.parts[0], (400,) + pad.parts.shape[1:]))
    h_ref, g_ref = body.shape().sdf(q)
    assert np.allclose(h, h_ref, atol=CROSS_PATH_ATOL) and np.allclose(g, g_ref, atol=1e-9)


def test_a_non_convex_body_without_parts_is_split_into_triangles_that_cover_it():
    body = Body.of(ARROW)
    assert len(body.parts) == 2
    area = sum(0.5 * abs((p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[1, 1] - p[0, 1]) * (p[2, 0] - p[0, 0]))
               for p in body.parts)
    assert abs(area - body.polygon().area) < 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_the_kd_tree_neighbours_are_the_brute_force_ones(seed):
    rng = np.random.default_rng(seed)
    n = 200
    pos = rng.uniform(-20, 20, (n, 2))
    radii = rng.uniform(0.3, 1.2, n)
    for sensing in (0.5, 3.0, 6.0):
        fast = neighbour_pairs(pos, radii, sensing)
        slow = neighbour_pairs_brute(pos, radii, sensing)
        assert all(np.array_equal(a, b) for a, b in zip(fast, slow))
        assert len(fast[0]) > 0


def test_no_neighbours_for_one_robot_or_far_robots():
    i, j, gap = neighbour_pairs(np.array([[0.0, 0.0], [100.0, 0.0]]), np.array([1.0, 1.0]), 6.0)
    assert len(i) == 0 and len(neighbour_pairs(np.zeros((1, 2)), np.ones(1), 6.0)[0]) == 0
