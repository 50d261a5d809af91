"""Tests of cbf_lab.geometry.clearance: exact distance between placed shapes, and minus the
penetration depth when they overlap."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from cbf_lab.geometry.clearance import MIN_DEPTH, clearance, clearance_many
from cbf_lab.errors import ShapeError
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Shape, Union, paper_L

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def exact_shapely(a: Shape, b: Shape) -> float:
    """Shapely distance on exact geometry (circles as points minus radius)."""
    def geom(s: Shape) -> tuple[shapely.Geometry, float]:
        if isinstance(s, Circle):
            return shapely.Point(s.center), s.radius
        return s.to_shapely(), 0.0

    ga, ra = geom(a)
    gb, rb = geom(b)
    return float(shapely.distance(ga, gb)) - ra - rb


# ---------------------------------------------------------------------------------------
# disjoint shapes: exact distance
# ---------------------------------------------------------------------------------------


def test_disjoint_rectangles() -> None:
    a = Rectangle.from_bounds(0, 0, 1, 1)
    assert clearance(a, Rectangle.from_bounds(3, 0, 4, 1)) == pytest.approx(2.0, abs=1e-14)
    assert clearance(a, Rectangle.from_bounds(2, 3, 3, 4)) == pytest.approx(np.hypot(1, 2), abs=1e-14)
    rotated = Rectangle(0.5, 0.5).transformed((3.0, 0.5), np.pi / 4)  # a diamond, corner at x = 3 - sqrt(0.5)
    assert clearance(a, rotated) == pytest.approx(2.0 - np.sqrt(0.5), abs=1e-14)


def test_circle_polygon_distance_uses_the_exact_field() -> None:
    square = Rectangle.from_bounds(0, 0, 1, 1)
    assert clearance(Circle(0.5, (3.0, 0.5)), square) == pytest.approx(1.5, abs=1e-14)
    # off a corner, in a direction between the buffered circle's vertices
    c = Circle(0.5, (1.0 + 2.0 * np.cos(0.3), 1.0 + 2.0 * np.sin(0.3)))
    assert abs(clearance(c, square) - 1.5) < 1e-14
    assert abs(clearance(square, c) - 1.5) < 1e-14
    # against the L as a union of rectangles and as a polygon
    for model in ("union", "polygon"):
        L = paper_L(model, reference=(0.0, 0.0))
        assert abs(clearance(Circle(0.2, (1.8, 1.8)), L) - (np.hypot(0.3, 1.0) - 0.2)) < 1e-14
        assert abs(clearance(Circle(0.2, (1.15, 1.15)), L) - 0.15) < 1e-14


def test_circle_circle() -> None:
    assert clearance(Circle(1.0), Circle(0.5, (3.0, 4.0))) == pytest.approx(3.5)
    assert clearance(Circle(1.0), Circle(0.5, (1.0, 0.0))) == pytest.approx(-0.5)
    assert clearance(Circle(1.0), Circle(0.5, (1.5, 0.0))) == 0.0


def test_touching_is_zero() -> None:
    a = Rectangle.from_bounds(0, 0, 1, 1)
    assert clearance(a, Rectangle.from_bounds(1, 0.5, 2, 2)) == 0.0
    assert clearance(a, Circle(0.5, (1.5, 0.5))) == 0.0
    L = paper_L("union", reference=(0.0, 0.0))
    assert clearance(L, Rectangle.from_bounds(0.8, 0.8, 2.0, 2.0)) == 0.0  # into the inner corner


def test_random_disjoint_placements_match_shapely() -> None:
    rng = np.random.default_rng(7)
    body_shapes = [
        paper_L("union"),
        paper_L("polygon"),
        Rectangle(1.0, 0.5),
        Polygon([(0, 0), (3, 0), (3, 2), (2, 2), (2, 1), (1, 1), (1, 2), (0, 2)]),
        Circle(0.85),
    ]
    n_checked = n_overlap = 0
    for _ in range(300):
        i, j = rng.integers(len(body_shapes), size=2)
        a = body_shapes[i].transformed(rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi))
        b = body_shapes[j].transformed(rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi))
        ref = exact_shapely(a, b)
        c = clearance(a, b)
        assert c == pytest.approx(clearance(b, a), abs=1e-12)
        if ref > 1e-9:
            n_checked += 1
            assert c == pytest.approx(ref, abs=1e-12)
        elif ref < -1e-9 or (a.to_shapely().intersection(b.to_shapely()).area > 1e-9):
            n_overlap += 1
            assert c < 0
    assert n_checked > 50 and n_overlap > 50


# ---------------------------------------------------------------------------------------
# overlapping shapes: minus the penetration depth
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["union", "polygon"])
@pytest.mark.parametrize("theta", [0.0, 0.3, -1.1])
def test_robot_corner_pushed_into_rectangle(model: str, theta: float) -> None:
    obstacle = Rectangle.from_bounds(0.0, 0.0, 2.0, 1.0)
    robot = paper_L(model)
    corners = paper_L("polygon").vertices @ _rot(theta).T
    # the robot's right-most convex corner, placed 0.05 m inside the obstacle's left edge
    k = np.argmax(corners[:, 0])
    p = np.array([0.05, 0.5]) - corners[k]
    placed = robot.transformed(p, theta)
    assert clearance(placed, obstacle) == pytest.approx(-0.05, abs=1e-3)
    assert clearance(obstacle, placed) == pytest.approx(-0.05, abs=1e-3)
    # and 0.05 m short of it: +0.05 exactly
    clear = robot.transformed(p - (0.1, 0.0), theta)
    assert clearance(clear, obstacle) == pytest.approx(0.05, abs=1e-12)


def test_rotated_corner_depth_is_exact_at_the_vertex() -> None:
    obstacle = Rectangle.from_bounds(0.0, 0.0, 2.0, 1.0)
    robot = Rectangle(0.5, 0.5).transformed((-np.sqrt(0.5) + 0.05, 0.5), np.pi / 4)
    assert clearance(robot, obstacle) == pytest.approx(-0.05, abs=1e-12)


def test_crossing_plus_is_negative() -> None:
    a = Rectangle(2.0, 0.2)
    b = Rectangle(0.2, 2.0)
    # no vertex of one lies inside the other, yet they overlap; the deepest boundary
    # point is the middle of a long edge, 0.2 m deep
    c = clearance(a, b)
    assert c < 0
    assert c == pytest.approx(-0.2, abs=1e-3)
    c_rot = clearance(a.transformed((0.1, 0.0), 0.4), b)
    assert c_rot < 0


def test_thin_overlap_is_still_negative() -> None:
    a = Rectangle(1.0, 1e-5)
    b = Rectangle(1e-5, 1.0)
    assert -1e-3 <= clearance(a, b) <= -MIN_DEPTH


def test_circle_overlap_is_centre_based() -> None:
    square = Rectangle.from_bounds(0, 0, 2, 2)
    # centre inside: depth = r + distance of the centre to the boundary
    assert clearance(Circle(0.3, (0.5, 1.0)), square) == pytest.approx(-0.8, abs=1e-14)
    assert clearance(square, Circle(0.3, (2.1, 1.0))) == pytest.approx(-0.2, abs=1e-14)


def test_shape_inside_another() -> None:
    big = Rectangle.from_bounds(0, 0, 4, 4)
    small = Rectangle.from_bounds(1.5, 1.0, 2.5, 2.0)
    # the deepest point of the small one's boundary is the middle of its top edge, 2 m deep
    assert clearance(big, small) == pytest.approx(-2.0, abs=1e-12)


def test_union_overlap_uses_the_whole_union() -> None:
    # two squares side by side make a 2 x 1 bar; the seam x = 1 is inside the bar
    bar = Union([Rectangle.from_bounds(0, 0, 1, 1), Rectangle.from_bounds(1, 0, 2, 1)])
    assert clearance(bar, Rectangle.from_bounds(0.5, 1.0, 1.5, 2.0)) == 0.0  # touches the top
    # a post reaching down to y = 0.5 across the seam is 0.5 m deep in the bar, although it
    # is only 0.1 m deep in either square (min of the parts' fields would say 0.1)
    post = Rectangle.from_bounds(0.9, 0.5, 1.1, 2.0)
    assert clearance(bar, post) == pytest.approx(-0.5, abs=1e-12)
    assert clearance(post, bar) == pytest.approx(-0.5, abs=1e-12)
    # disjoint: min over the parts
    assert clearance(bar, Circle(0.5, (3.0, 0.5))) == pytest.approx(0.5)


# ---------------------------------------------------------------------------------------
# clearance_many, errors, speed
# ---------------------------------------------------------------------------------------


def test_clearance_many() -> None:
    robot = paper_L("union").transformed((2.0, 2.0), 0.3)
    obstacles = [
        Circle(0.85, (3.0, 3.5)),
        Rectangle.from_bounds(7.5, 10, 9.5, 11),
        Rectangle.from_bounds(5, 3, 7, 4).transformed((0.0, 0.0), 0.0),
        Rectangle(1.0, 0.5).transformed((2.5, 2.0), 0.2),  # overlapping
    ]
    out = clearance_many(robot, obstacles)
    assert out.shape == (4,) and out.dtype == float
    np.testing.assert_allclose(out[:3], [exact_shapely(robot, o) for o in obstacles[:3]], atol=1e-12)
    assert out[3] < 0
    assert clearance_many(robot, []).shape == (0,)


def test_bad_arguments_raise() -> None:
    with pytest.raises(ShapeError, match="must be a Shape"):
        clearance(Circle(1.0), [(0, 0), (1, 0), (1, 1)])  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match=r"obstacles_world\[1\]"):
        clearance_many(Circle(1.0), [Circle(1.0, (5, 5)), "box"])  # type: ignore[list-item]


# ---------------------------------------------------------------- clearance_track
L_VERTICES = np.array([[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]])


def _random_obstacle(rng: np.random.Generator, kind: str):
    from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle

    if kind == "circle":
        return Circle(rng.uniform(0.2, 1.0), center=rng.uniform(-0.3, 0.3, 2))
    if kind == "rectangle":
        return Rectangle(rng.uniform(0.1, 1.0), rng.uniform(0.1, 1.0), center=rng.uniform(-0.3, 0.3, 2))
    angles = np.sort(rng.uniform(0.0, 2 * np.pi, rng.integers(3, 8)))
    radii = rng.uniform(0.3, 1.2)
    pts = np.column_stack((radii * np.cos(angles), radii * np.sin(angles)))
    hull = shapely.convex_hull(shapely.MultiPoint(pts))
    return Polygon(np.asarray(shapely.geometry.polygon.orient(hull).exterior.coords)[:-1])


def _shapely_clearance(robot_w, obs) -> float:
    """Independent reference: shapely's distance, or for a circle its centre's signed distance minus r."""
    from cbf_lab.geometry.shapes import Circle

    poly = shapely.Polygon(robot_w.vertices)
    if isinstance(obs, Circle):
        c = shapely.Point(obs.center)
        d = shapely.distance(poly.exterior, c)
        return (-d if poly.contains(c) else d) - obs.radius
    return shapely.distance(poly, shapely.Polygon(obs.vertices))


@pytest.mark.parametrize("kind", ["circle", "rectangle", "polygon"])
def test_clearance_track_matches_shapely_on_random_pairs(kind):
    """Closed-form clearance of the L to random obstacles at random poses, against shapely, to 1e-9.

    Both signs: circles overlap and clear in closed form; polygon pairs that do not meet are
    compared with shapely's distance, and those that meet must equal :func:`clearance` exactly
    (they take that path) and be <= 0.
    """
    from cbf_lab.geometry.clearance import clearance_track
    from cbf_lab.geometry.shapes import Polygon

    rng = np.random.default_rng({"circle": 1, "rectangle": 2, "polygon": 3}[kind])
    robot = Polygon(L_VERTICES)
    K, n_obs = 150, 3
    obstacles = [_random_obstacle(rng, kind) for _ in range(n_obs)]
    pose = np.column_stack((rng.uniform(-2, 2, (K, 2)), rng.uniform(-np.pi, np.pi, K)))
    positions = rng.uniform(-1.5, 2.5, (K, n_obs, 2))
    got = clearance_track(robot, obstacles, pose, positions)
    signs = set()
    for k in range(K):
        robot_w = robot.transformed(pose[k, :2], pose[k, 2])
        for i, obs in enumerate(obstacles):
            placed = obs.transformed(positions[k, i], 0.0)
            ref = _shapely_clearance(robot_w, placed)
            if kind == "circle" or ref > 0.0:
                assert got[k, i] == pytest.approx(ref, abs=1e-9), (k, i)
            else:
                assert got[k, i] == clearance(robot_w, placed)
                assert got[k, i] <= 0.0
            signs.add(np.sign(got[k, i]))
    assert {-1.0, 1.0} <= signs  # both signs were drawn


def test_clearance_track_equals_clearance_step_by_step():
    """Every branch (circle, polygon apart, polygon overlapping, union fallback) against the step-by-step definition."""
    from cbf_lab.geometry.clearance import clearance_track
    from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Union

    rng = np.random.default_rng(7)
    obstacles = [Circle(0.5), Rectangle(0.6, 0.3), _random_obstacle(rng, "polygon"),
                 Union([Rectangle(0.4, 0.2), Circle(0.3, center=(0.5, 0.0))])]
    for robot in (Polygon(L_VERTICES), Union([Rectangle.from_bounds(0, 0, 1.5, 0.8),
                                              Rectangle.from_bounds(0, 0, 0.8, 1.5)])):
        K = 60
        pose = np.column_stack((rng.uniform(-1, 1, (K, 2)), rng.uniform(-3, 3, K)))
        positions = rng.uniform(-1.0, 2.0, (K, len(obstacles), 2))
        got = clearance_track(robot, obstacles, pose, positions)
        for k in range(K):
            ref = clearance_many(robot.transformed(pose[k, :2], pose[k, 2]),
                                 [o.transformed(positions[k, i], 0.0) for i, o in enumerate(obstacles)])
            np.testing.assert_allclose(got[k], ref, rtol=0, atol=1e-12)
        assert (got < 0).any() and (got > 0).any()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_clearance_track_refuses_non_finite_poses(bad):
    from cbf_lab.geometry.clearance import clearance_track
    from cbf_lab.geometry.shapes import Circle, Polygon

    pose = np.zeros((3, 3))
    pose[1, 2] = bad
    with pytest.raises(ShapeError, match="finite"):
        clearance_track(Polygon(L_VERTICES), [Circle(0.5)], pose, np.ones((3, 1, 2)))
    positions = np.ones((3, 1, 2))
    positions[2, 0, 1] = bad
    with pytest.raises(ShapeError, match="finite"):
        clearance_track(Polygon(L_VERTICES), [Circle(0.5)], np.zeros((3, 3)), positions)


def test_clearance_track_refuses_wrong_shapes():
    from cbf_lab.geometry.clearance import clearance_track
    from cbf_lab.geometry.shapes import Circle, Polygon

    with pytest.raises(ShapeError, match=r"\(K, 1, 2\)"):
        clearance_track(Polygon(L_VERTICES), [Circle(0.5)], np.zeros((3, 3)), np.zeros((3, 2, 2)))
    with pytest.raises(ShapeError, match="Shape"):
        clearance_track(Polygon(L_VERTICES), ["circle"], np.zeros((3, 3)), np.zeros((3, 1, 2)))


# ------------------------------------------- the depth computes only the samples it needs
def _dense_depth(a: Shape, b: Shape) -> float:
    """The definition of the penetration depth, by brute force: every vertex and a sample every
    1 mm along every edge of each region (``ceil(length / 1 mm)`` per edge), the deepest inside the
    other's bounding box by the exact signed distance of its ring edges."""
    from cbf_lab.geometry.clearance import SAMPLE_SPACING, _region_edges
    from cbf_lab.geometry.shapes import signed_distance_to_rings

    def samples(a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
        e = a1 - a0
        n = np.maximum(1, np.ceil(np.hypot(e[:, 0], e[:, 1]) / SAMPLE_SPACING).astype(int))
        return np.concatenate([a0[i] + (np.arange(n[i]) / n[i])[:, None] * e[i] for i in range(len(a0))])

    def deepest(pts: np.ndarray, other: Shape, edges: tuple[np.ndarray, np.ndarray]) -> float:
        xmin, ymin, xmax, ymax = other.bounds
        pts = pts[(pts[:, 0] >= xmin) & (pts[:, 0] <= xmax) & (pts[:, 1] >= ymin) & (pts[:, 1] <= ymax)]
        return max(0.0, float(-signed_distance_to_rings(pts, *edges).min())) if len(pts) else 0.0

    ea, eb = _region_edges(a), _region_edges(b)
    return max(deepest(samples(*ea), b, eb), deepest(samples(*eb), a, ea))


def _random_placed(rng: np.random.Generator, kind: int) -> Shape:
    c, theta = rng.uniform(-1.2, 1.2, 2), rng.uniform(-np.pi, np.pi)
    if kind == 0:  # axis-aligned: edges parallel to the L's at heading 0 (flat depth profiles)
        return Rectangle(*rng.uniform(0.2, 1.5, 2), center=c)
    if kind == 1:  # a turned rectangle with vertices rounded to 1 mm (as the study's)
        return Polygon(np.round(Rectangle(*rng.uniform(0.2, 1.5, 2)).transformed(c, theta).vertices, 3))
    if kind == 2:
        return _random_obstacle(rng, "polygon").transformed(c, theta)
    return paper_L("union" if kind == 3 else "polygon").transformed(c, theta)


@pytest.mark.parametrize("robot_model", ["polygon", "union"])
def test_penetration_depth_is_the_dense_definition_bit_for_bit(robot_model):
    """_penetration_depth (coarse pass, then only the samples that can be deepest) against every sample."""
    from cbf_lab.geometry.clearance import _penetration_depth

    rng = np.random.default_rng(11 if robot_model == "polygon" else 12)
    robot = paper_L(robot_model)
    overlapping = 0
    for trial in range(120):
        obs = _random_placed(rng, trial % 5)
        heading = 0.0 if trial % 3 == 0 else rng.uniform(-np.pi, np.pi)
        placed = robot.transformed(rng.uniform(-0.6, 0.6, 2), heading)
        want = _dense_depth(placed, obs)
        assert _penetration_depth(placed, obs) == want, trial
        overlapping += want > 0.0
    assert overlapping > 60


def test_clearance_track_overlaps_equal_clearance_exactly():
    """Overlapping polygon steps (depths of all steps in one pass) are clearance()'s numbers bit for bit,
    for a polygon robot and a rectangle robot (placed as a Rectangle at heading 0, else a Polygon)."""
    from cbf_lab.geometry.clearance import clearance_track

    rng = np.random.default_rng(5)
    obstacles = [Rectangle(0.8, 0.4, center=(0.1, 0.2)), _random_placed(rng, 1), _random_obstacle(rng, "polygon")]
    K = 80
    for robot in (Polygon(L_VERTICES), Rectangle(0.7, 0.4, center=(0.2, 0.1))):
        pose = np.column_stack((rng.uniform(-0.8, 0.8, (K, 2)), np.where(np.arange(K) % 4 == 0, 0.0,
                                                                         rng.uniform(-3, 3, K))))
        positions = rng.uniform(-0.5, 0.5, (K, len(obstacles), 2))
        got = clearance_track(robot, obstacles, pose, positions)
        for k in range(K):
            placed = robot.transformed(pose[k, :2], pose[k, 2])
            for i, obs in enumerate(obstacles):
                ref = clearance(placed, obs.transformed(positions[k, i], 0.0))
                if ref < 0.0:
                    assert got[k, i] == ref, (k, i)
        assert (got < -1e-3).sum() > K


def test_triangles_tile_a_non_convex_polygon():
    """The depth's pieces: an ear-clipping triangulation (CCW triangles covering the polygon's area
    exactly once, the same region as shapely's); none for a convex polygon."""
    from cbf_lab.geometry.clearance import _triangles

    star = np.array([[np.cos(a) * r, np.sin(a) * r] for a, r in zip(np.linspace(0, 2 * np.pi, 10, endpoint=False),
                                                                      [1.0, 0.45] * 5)])
    for vertices in (L_VERTICES, star):
        tris = _triangles(vertices)
        assert tris is not None and len(tris) == len(vertices) - 2
        pieces = [shapely.Polygon(vertices[t]) for t in tris]
        assert all(shapely.Polygon(vertices[t]).exterior.is_ccw for t in tris)
        assert sum(p.area for p in pieces) == pytest.approx(shapely.Polygon(vertices).area, rel=1e-12)
        assert shapely.union_all(pieces).symmetric_difference(shapely.Polygon(vertices)).area < 1e-12
    assert _triangles(Rectangle(1.0, 0.5).vertices) is None
    assert _triangles(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.0]])) is None
