"""Tests of cbf_lab.geometry.shapes: the RC-ESDF fields against brute force, their gradients
against finite differences, boundary sampling, and the validation of bad shapes."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from cbf_lab.errors import ShapeError
from cbf_lab.errata import rectangle_sdf_as_printed
from cbf_lab.geometry.shapes import (
    Circle,
    Polygon,
    Rectangle,
    Shape,
    Union,
    paper_L,
)

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

L_VERTICES = np.array([[0, 0], [1.5, 0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0, 1.5]], dtype=float)
L_REF = L_VERTICES.mean(axis=0)
U_VERTICES = np.array([[0, 0], [3, 0], [3, 2], [2, 2], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)


def star_vertices(n: int = 5, r_out: float = 1.0, r_in: float = 0.4) -> np.ndarray:
    a = np.pi / 2 + np.pi * np.arange(2 * n) / n
    r = np.where(np.arange(2 * n) % 2 == 0, r_out, r_in)
    return np.column_stack((r * np.cos(a), r * np.sin(a))) + (0.2, -0.1)


POLYGONS = {
    "L": L_VERTICES - L_REF,
    "U": U_VERTICES,
    "star": star_vertices(),
}


# ---------------------------------------------------------------------------------------
# independent brute force (written separately from the implementation)
# ---------------------------------------------------------------------------------------


def edge_distances(points: np.ndarray, verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, E) distance of each point to each edge, and (N, E, 2) the closest points."""
    dists, closest = [], []
    for i in range(len(verts)):
        a, b = verts[i], verts[(i + 1) % len(verts)]
        e = b - a
        t = np.clip((points - a) @ e / (e @ e), 0.0, 1.0)
        c = a + t[:, None] * e
        dists.append(np.linalg.norm(points - c, axis=1))
        closest.append(c)
    return np.array(dists).T, np.stack(closest, axis=1)


def brute_sdf(geom: shapely.Geometry, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact signed distance by shapely, and a mask of points safely off the boundary."""
    dist = shapely.distance(geom.boundary, shapely.points(points))
    inside = shapely.contains_xy(geom, points[:, 0], points[:, 1])
    return np.where(inside, -dist, dist), dist > 1e-9


def smooth_mask(points: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Points away from the non-smooth sets of a polygon's exact field.

    Skips points within 1e-3 of the boundary or of a vertex, and points where a second
    edge with a different closest point is within 1e-4 of the nearest distance (the
    medial axis).
    """
    d, c = edge_distances(points, verts)
    k = np.argmin(d, axis=1)
    rows = np.arange(len(points))
    d0 = d[rows, k]
    same = np.linalg.norm(c - c[rows, k][:, None, :], axis=2) <= 1e-9
    rival = np.where(same, np.inf, d).min(axis=1)
    near_vertex = np.linalg.norm(points[:, None, :] - verts[None], axis=2).min(axis=1) < 1e-3
    return (d0 >= 1e-3) & (rival - d0 >= 1e-4) & ~near_vertex


def random_points(shape: Shape, n: int, seed: int, margin: float = 1.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = shape.bounds
    return rng.uniform((xmin - margin, ymin - margin), (xmax + margin, ymax + margin), size=(n, 2))


def central_fd(shape: Shape, points: np.ndarray, step: float = 1e-6) -> np.ndarray:
    g = np.empty_like(points)
    for j in range(2):
        e = np.zeros(2)
        e[j] = step
        g[:, j] = (shape.sdf(points + e)[0] - shape.sdf(points - e)[0]) / (2 * step)
    return g


def one_sided_fd(shape: Shape, points: np.ndarray, step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    h0 = shape.sdf(points)[0]
    fwd, bwd = np.empty_like(points), np.empty_like(points)
    for j in range(2):
        e = np.zeros(2)
        e[j] = step
        fwd[:, j] = (shape.sdf(points + e)[0] - h0) / step
        bwd[:, j] = (h0 - shape.sdf(points - e)[0]) / step
    return fwd, bwd


# ---------------------------------------------------------------------------------------
# values
# ---------------------------------------------------------------------------------------


def test_circle_sdf_value_and_sign() -> None:
    c = Circle(0.85, (3.0, 3.5))
    q = random_points(c, 5000, seed=1)
    h, grad = c.sdf(q)
    assert h.shape == (5000,) and grad.shape == (5000, 2)
    expected = np.sqrt(((q - (3.0, 3.5)) ** 2).sum(axis=1)) - 0.85
    np.testing.assert_allclose(h, expected, atol=1e-14)
    # the sign agrees with shapely's (buffered) disc away from its 1e-4 approximation error
    inside = shapely.contains_xy(c.to_shapely(), q[:, 0], q[:, 1])
    far = np.abs(expected) > 1e-3
    assert np.array_equal(h[far] < 0, inside[far])
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-14)


def test_circle_gradient_at_centre_is_x() -> None:
    h, grad = Circle(2.0, (1.0, -1.0)).sdf([[1.0, -1.0]])
    assert h[0] == -2.0
    assert grad[0].tolist() == [1.0, 0.0]


def test_rectangle_sdf_matches_brute_force() -> None:
    r = Rectangle(1.0, 0.5, center=(0.3, -0.2))
    q = random_points(r, 5000, seed=2)
    h, grad = r.sdf(q)
    exact, off = brute_sdf(shapely.Polygon(r.vertices), q)
    np.testing.assert_allclose(h, exact, atol=1e-12)
    assert np.array_equal(h[off] < 0, exact[off] < 0)
    assert (h < 0).sum() > 500  # enough points inside to mean something
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(POLYGONS))
def test_polygon_sdf_matches_brute_force(name: str) -> None:
    verts = POLYGONS[name]
    poly = Polygon(verts)
    q = random_points(poly, 5000, seed=3)
    h, grad = poly.sdf(q)
    exact, off = brute_sdf(shapely.Polygon(verts), q)
    np.testing.assert_allclose(h, exact, atol=1e-12)
    assert np.array_equal(h[off] < 0, exact[off] < 0)
    assert (h < 0).sum() > 300
    # independent per-edge formula, too
    np.testing.assert_allclose(np.abs(h), edge_distances(q, verts)[0].min(axis=1), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-12)


def test_union_L_exact_outside_and_a_bound_inside() -> None:
    L = paper_L("union")
    q = random_points(L, 8000, seed=4)
    h, _ = L.sdf(q)
    exact, off = brute_sdf(shapely.Polygon(L_VERTICES - L_REF), q)
    outside = exact > 1e-9
    inside = (exact < 0) & off
    assert outside.sum() > 1000 and inside.sum() > 500
    np.testing.assert_allclose(h[outside], exact[outside], atol=1e-12)
    assert np.array_equal(h[off] < 0, exact[off] < 0)
    # erratum 6: inside, min of the parts' fields is an upper bound of the true (negative)
    # signed distance: exact <= h <= 0 ...
    assert np.all(h[inside] <= 0)
    assert np.all(h[inside] >= exact[inside] - 1e-12)
    # ... and only a bound: it under-estimates the depth somewhere
    assert np.max(h[inside] - exact[inside]) > 1e-2


def test_union_and_polygon_models_of_L_agree_outside() -> None:
    q = random_points(paper_L(), 4000, seed=5)
    hu, gu = paper_L("union").sdf(q)
    hp, gp = paper_L("polygon").sdf(q)
    out = hp > 1e-9
    np.testing.assert_allclose(hu[out], hp[out], atol=1e-12)
    np.testing.assert_allclose(gu[out], gp[out], atol=1e-9)
    assert np.array_equal(hu < 0, hp < 0)


def test_union_of_mixed_parts_is_min_of_parts() -> None:
    parts = [Circle(0.5, (0, 0)), Rectangle(0.5, 0.2, (1.0, 0.0)), Polygon(POLYGONS["star"] + (0, 1))]
    u = Union(parts)
    q = random_points(u, 2000, seed=6)
    h, grad = u.sdf(q)
    H = np.stack([p.sdf(q)[0] for p in parts])
    G = np.stack([p.sdf(q)[1] for p in parts])
    k = np.argmin(H, axis=0)
    np.testing.assert_array_equal(h, H.min(axis=0))
    np.testing.assert_array_equal(grad, G[k, np.arange(len(q))])


def test_rectangle_boundary_and_medial_axis_conventions() -> None:
    r = Rectangle(1.0, 0.5)
    h, g = r.sdf([[1.0, 0.0], [0.0, -0.5], [1.0, 0.5], [0.0, 0.0], [-0.2, 0.1]])
    np.testing.assert_array_equal(h[:3], 0.0)
    assert g[0].tolist() == [1.0, 0.0]  # right edge
    assert g[1].tolist() == [0.0, -1.0]  # bottom edge
    assert g[2].tolist() == [1.0, 0.0]  # corner: tie goes to x
    assert h[3] == -0.5 and g[3].tolist() == [0.0, 1.0]  # centre: nearest edges are y = +-0.5; sign(0) = +1
    assert h[4] == pytest.approx(-0.4) and g[4].tolist() == [0.0, 1.0]  # nearest edge y = +0.5
    # on the medial axis (dx == dy) the tie goes to x
    hm, gm = r.sdf([[0.75, 0.25], [-0.75, -0.25]])
    np.testing.assert_allclose(hm, -0.25)
    assert gm.tolist() == [[1.0, 0.0], [-1.0, 0.0]]


def test_polygon_boundary_gradient_is_outward_normal() -> None:
    poly = Polygon(U_VERTICES)
    pts = np.array([[1.5, 0.0], [3.0, 1.0], [1.5, 1.0], [1.0, 1.5], [2.0, 1.5]])
    h, g = poly.sdf(pts)
    np.testing.assert_array_equal(h, 0.0)
    np.testing.assert_allclose(g, [[0, -1], [1, 0], [0, 1], [1, 0], [-1, 0]], atol=1e-15)


def test_sdf_accepts_empty_and_rejects_bad_points() -> None:
    for shape in (Circle(1.0), Rectangle(1, 1), Polygon(U_VERTICES), paper_L()):
        h, g = shape.sdf(np.zeros((0, 2)))
        assert h.shape == (0,) and g.shape == (0, 2)
        with pytest.raises(ShapeError, match=r"shape \(N, 2\)"):
            shape.sdf([1.0, 2.0])
        with pytest.raises(ShapeError, match="NaN or inf"):
            shape.sdf([[0.0, np.nan]])


# ---------------------------------------------------------------------------------------
# the misprinted eq. (22)
# ---------------------------------------------------------------------------------------


def test_printed_eq22_is_not_a_distance() -> None:
    r = Rectangle(1.0, 0.5)
    q = np.array([[3.0, 0.0], [-3.0, 0.0], [0.0, -2.0]])
    printed = rectangle_sdf_as_printed(q, 1.0, 0.5)
    correct = r.sdf(q)[0]
    np.testing.assert_allclose(correct, [2.0, 2.0, 1.5])
    assert printed[0] == 4.0  # squared: 2^2
    assert printed[1] == -0.5  # says "inside" for a point 2 m outside
    assert printed[2] < 0  # likewise below the rectangle
    # it agrees with the correct field only in the quadrant q >= 0, and there only inside
    inner = np.array([[0.5, 0.2], [0.9, 0.1]])
    np.testing.assert_allclose(rectangle_sdf_as_printed(inner, 1.0, 0.5), r.sdf(inner)[0])
    with pytest.raises(ShapeError, match="half_length"):
        rectangle_sdf_as_printed(q, 0.0, 0.5)


# ---------------------------------------------------------------------------------------
# gradients against central finite differences (erratum 5)
# ---------------------------------------------------------------------------------------


def _check_gradient(shape: Shape, q: np.ndarray, keep: np.ndarray) -> None:
    assert keep.mean() > 0.5, "the skip rules left too few points"
    q = q[keep]
    _, grad = shape.sdf(q)
    fwd, bwd = one_sided_fd(shape, q)
    np.testing.assert_allclose(fwd, bwd, atol=2e-3)  # no kink where kept (a kink differs by O(1))
    np.testing.assert_allclose(grad, central_fd(shape, q), atol=1e-6)


def test_circle_gradient_matches_fd() -> None:
    c = Circle(0.85, (3.0, 3.5))
    q = random_points(c, 3000, seed=10)
    _check_gradient(c, q, np.linalg.norm(q - c.center, axis=1) > 1e-3)


def test_rectangle_gradient_matches_fd() -> None:
    r = Rectangle(1.0, 0.5, center=(0.3, -0.2))
    q = random_points(r, 4000, seed=11)
    _check_gradient(r, q, smooth_mask(q, np.asarray(r.vertices)))


@pytest.mark.parametrize("name", sorted(POLYGONS))
def test_polygon_gradient_matches_fd(name: str) -> None:
    poly = Polygon(POLYGONS[name])
    q = random_points(poly, 4000, seed=12)
    _check_gradient(poly, q, smooth_mask(q, POLYGONS[name]))


def test_union_gradient_matches_fd() -> None:
    L = paper_L("union")
    q = random_points(L, 4000, seed=13)
    parts = [np.asarray(p.vertices) for p in L.parts]
    keep = smooth_mask(q, parts[0]) & smooth_mask(q, parts[1])
    h_parts = [brute_sdf(shapely.Polygon(v), q)[0] for v in parts]
    keep &= np.abs(h_parts[0] - h_parts[1]) >= 1e-4  # where min() switches part
    _check_gradient(L, q, keep)


def test_rotated_shapes_gradient_matches_fd() -> None:
    for shape in (Rectangle(1.0, 0.5, (0.2, 0.1)), Polygon(POLYGONS["star"])):
        placed = shape.transformed((1.0, -2.0), 0.7)
        assert isinstance(placed, Polygon)
        q = random_points(placed, 3000, seed=14)
        _check_gradient(placed, q, smooth_mask(q, np.asarray(placed.vertices)))


# ---------------------------------------------------------------------------------------
# transforms, outlines, properties
# ---------------------------------------------------------------------------------------


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@pytest.mark.parametrize(
    "shape",
    [Circle(0.5, (0.3, 0.1)), Rectangle(1.0, 0.5, (0.2, 0.0)), Polygon(U_VERTICES), paper_L("union")],
    ids=["circle", "rectangle", "polygon", "union"],
)
def test_transformed_field_is_the_body_field(shape: Shape) -> None:
    p, theta = np.array([2.0, -1.0]), 0.9
    world = shape.transformed(p, theta)
    qb = random_points(shape, 2000, seed=20)
    qw = p + qb @ _rot(theta).T
    hb, gb = shape.sdf(qb)
    hw, gw = world.sdf(qw)
    np.testing.assert_allclose(hw, hb, atol=1e-12)
    keep = np.abs(hb) > 1e-6
    np.testing.assert_allclose(gw[keep], gb[keep] @ _rot(theta).T, atol=1e-9)


def test_transformed_types() -> None:
    r = Rectangle(1.0, 0.5, (0.5, 0.0))
    moved = r.transformed((1.0, 2.0), 0.0)
    assert isinstance(moved, Rectangle)
    assert moved.center.tolist() == [1.5, 2.0] and moved.half_length == 1.0 and moved.half_width == 0.5
    assert isinstance(r.transformed((0, 0), 0.1), Polygon)
    assert isinstance(Circle(1.0).transformed((1, 1), 2.0), Circle)
    np.testing.assert_allclose(Circle(1.0, (1.0, 0.0)).transformed((1, 1), np.pi / 2).center, [1.0, 2.0])
    u = paper_L().transformed((3.0, 4.0), 0.5)
    assert isinstance(u, Union) and all(isinstance(p, Polygon) for p in u.parts)
    assert all(isinstance(p, Rectangle) for p in paper_L().transformed((3.0, 4.0), 0.0).parts)
    with pytest.raises(ShapeError, match="theta"):
        r.transformed((0, 0), float("nan"))
    with pytest.raises(ShapeError, match="p must be"):
        r.transformed((0, 0, 0), 0.0)


def test_paper_L_models_and_reference() -> None:
    poly = paper_L("polygon")
    np.testing.assert_allclose(poly.vertices, L_VERTICES - [0.7666666666666667] * 2)
    np.testing.assert_allclose(L_REF, [0.76667, 0.76667], atol=1e-5)
    union = paper_L("union")
    np.testing.assert_allclose(union.outline(), poly.vertices, atol=1e-12)
    np.testing.assert_allclose(union.bounds, poly.bounds, atol=1e-12)
    assert union.area == pytest.approx(1.76, abs=1e-12) and poly.area == pytest.approx(1.76, abs=1e-12)
    at_origin = paper_L("polygon", reference=(0.0, 0.0))
    np.testing.assert_allclose(at_origin.vertices, L_VERTICES)
    with pytest.raises(ShapeError, match="unknown L model"):
        paper_L("convex")


def test_outlines() -> None:
    c = Circle(2.0, (1.0, 1.0))
    o = c.outline(16)
    assert o.shape == (16, 2)
    np.testing.assert_allclose(np.linalg.norm(o - c.center, axis=1), 2.0)
    assert c.outline().shape == (128, 2)
    for shape in (Rectangle(1, 0.5), Polygon(U_VERTICES), paper_L()):
        v = shape.outline()
        assert not np.allclose(v[0], v[-1])
        assert shapely.Polygon(v).is_valid and shapely.LinearRing(v).is_ccw
    np.testing.assert_array_equal(Polygon(U_VERTICES).outline(), U_VERTICES)
    # a union whose outline has collinear points where the parts meet
    u = Union([Rectangle.from_bounds(0, 0, 1, 1), Rectangle.from_bounds(1, 0, 2, 1)])
    np.testing.assert_allclose(u.outline(), [[0, 0], [2, 0], [2, 1], [0, 1]])
    with pytest.raises(ShapeError, match="connected"):
        Union([Rectangle(1, 1), Rectangle(1, 1, (5, 0))]).outline()


def test_properties() -> None:
    c = Circle(2.0, (1.0, -1.0))
    assert c.vertices.shape == (0, 2)
    assert c.area == pytest.approx(4 * np.pi) and c.bounds == (-1.0, -3.0, 3.0, 1.0)
    assert c.to_shapely().area == pytest.approx(4 * np.pi, rel=2e-4)  # a 256-gon
    r = Rectangle.from_bounds(7.5, 10, 9.5, 11)
    assert (r.half_length, r.half_width) == (1.0, 0.5) and r.center.tolist() == [8.5, 10.5]
    assert r.area == 2.0 and r.bounds == (7.5, 10.0, 9.5, 11.0)
    np.testing.assert_array_equal(r.vertices, [[7.5, 10], [9.5, 10], [9.5, 11], [7.5, 11]])
    p = Polygon(U_VERTICES)
    assert p.area == pytest.approx(5.0) and p.bounds == (0.0, 0.0, 3.0, 2.0)
    assert paper_L().vertices.shape == (8, 2)
    with pytest.raises(ValueError):
        p.vertices[0, 0] = 1.0  # read-only
    with pytest.raises(ShapeError, match="empty rectangle"):
        Rectangle.from_bounds(1, 0, 0, 1)


# ---------------------------------------------------------------------------------------
# boundary sampling
# ---------------------------------------------------------------------------------------


def arc_positions(points: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Arc-length position of boundary points, from vertex 0, CCW (independent)."""
    d, _ = edge_distances(points, verts)
    lengths = np.linalg.norm(np.roll(verts, -1, axis=0) - verts, axis=1)
    cum = np.concatenate(([0.0], np.cumsum(lengths)))
    # an end corner belongs to the next edge: take the first edge within 1e-12
    # whose end point is not the point itself
    ends = np.roll(verts, -1, axis=0)
    not_end = np.linalg.norm(points[:, None, :] - ends[None], axis=2) > 1e-12
    k = np.argmax((d < 1e-12) & not_end, axis=1)
    return cum[k] + np.linalg.norm(points - verts[k], axis=1)


@pytest.mark.parametrize(
    "shape",
    [Rectangle(1.0, 0.5, (0.3, 0.2)), Polygon(U_VERTICES), paper_L("polygon"), Polygon(POLYGONS["star"])],
    ids=["rectangle", "U", "L", "star"],
)
@pytest.mark.parametrize("M", [3, 24, 101])
def test_arc_length_samples_are_on_boundary_and_even(shape: Shape, M: int) -> None:
    pts = shape.sample_boundary(M)
    assert pts.shape == (M, 2)
    assert np.abs(shape.sdf(pts)[0]).max() < 1e-12
    verts = np.asarray(shape.vertices)
    s = arc_positions(pts, verts)
    perimeter = shapely.Polygon(verts).length
    np.testing.assert_allclose(s, perimeter * np.arange(M) / M, atol=1e-12)
    np.testing.assert_array_equal(pts[0], verts[0])


def test_rectangle_24_samples_include_corners() -> None:
    r = Rectangle(1.0, 0.5)  # 2 x 1
    pts = r.sample_boundary(24)
    assert pts.shape == (24, 2)
    np.testing.assert_array_equal(pts[[0, 8, 12, 20]], [[-1, -0.5], [1, -0.5], [1, 0.5], [-1, 0.5]])
    spacing = np.linalg.norm(np.diff(np.vstack((pts, pts[:1])), axis=0), axis=1)
    np.testing.assert_allclose(spacing, 0.25, atol=1e-15)


def test_per_edge_20_on_rectangle() -> None:
    r = Rectangle.from_bounds(7.5, 10, 9.5, 11)
    pts = r.sample_boundary(20, mode="per_edge")
    assert pts.shape == (20, 2)
    assert np.abs(r.sdf(pts)[0]).max() < 1e-12
    assert len(np.unique(pts, axis=0)) == 20
    for corner in r.vertices:  # each corner exactly once
        assert np.sum(np.all(pts == corner, axis=1)) == 1
    # 5 per edge, starting at the edge's first vertex, evenly spaced along it
    for i, (a, b) in enumerate(zip(r.vertices, np.roll(r.vertices, -1, axis=0))):
        np.testing.assert_allclose(pts[5 * i : 5 * i + 5], a + np.arange(5)[:, None] / 5 * (b - a))


def test_per_edge_on_polygon_and_union() -> None:
    pts = paper_L("polygon").sample_boundary(24, mode="per_edge")
    assert pts.shape == (24, 2)
    np.testing.assert_array_equal(pts[::4], paper_L("polygon").vertices)
    np.testing.assert_allclose(paper_L("union").sample_boundary(24, mode="per_edge"), pts, atol=1e-12)
    np.testing.assert_allclose(paper_L("union").sample_boundary(48), paper_L("polygon").sample_boundary(48), atol=1e-12)


def test_circle_samples() -> None:
    c = Circle(0.85, (3.0, 3.5))
    pts = c.sample_boundary(24)
    a = 2 * np.pi * np.arange(24) / 24
    np.testing.assert_allclose(pts, np.column_stack((3 + 0.85 * np.cos(a), 3.5 + 0.85 * np.sin(a))))
    assert np.abs(c.sdf(pts)[0]).max() < 1e-12


# ---------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("vertices", "match"),
    [
        ([(0, 0), (1, 1), (1, 0), (0, 1)], r"not simple.*edge 0 .* edge 2"),  # bow-tie
        ([(0, 0), (2, 0), (2, 2), (1, 0), (0, 2)], r"not simple.*edge 0 .* edge 2"),  # vertex touches an edge
        ([(0, 0), (2, 0), (1, 0), (1, 1)], r"not simple.*edges 0 and 1 overlap"),  # spike
        ([(0, 0), (1, 1), (2, 2)], r"degenerate.*collinear"),
        ([(0, 0), (1, 1), (3, 3), (2, 2)], r"degenerate.*collinear"),
        ([(0, 0), (0, 1), (1, 1), (1, 0)], r"clockwise.*reverse the vertex order"),
        ([(0, 0), (1, 0), (1, 0), (1, 1)], r"zero-length edge.*vertices 1 .* and 2 .*repeated"),
        ([(0, 0), (1, 0), (1, 1), (0, 0)], r"zero-length edge.*do not close the polygon"),
        ([(0, 0), (1, 0)], r"at least 3 vertices"),
        ([(0, 0), (1, np.inf), (1, 1)], r"finite.*vertices \[1\]"),
        ([[0, 0, 0], [1, 0, 0], [1, 1, 0]], r"shape \(V, 2\)"),
    ],
    ids=["bow-tie", "touch", "spike", "collinear", "collinear4", "clockwise", "repeated", "closed", "two", "inf", "3d"],
)
def test_bad_polygons_raise(vertices: list, match: str) -> None:
    with pytest.raises(ShapeError, match=match):
        Polygon(vertices)


def test_long_polygon_validation() -> None:
    a = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    v = np.column_stack((np.cos(a), np.sin(a)))
    assert Polygon(v).area == pytest.approx(np.pi, rel=1e-4)
    v[[10, 20]] = v[[20, 10]]
    with pytest.raises(ShapeError, match=r"not simple.*edge 9 .* edge 20"):
        Polygon(v)
    with pytest.raises(ShapeError, match="clockwise"):
        Polygon(np.column_stack((np.cos(a), np.sin(a)))[::-1])


def test_shape_error_is_value_error() -> None:
    with pytest.raises(ValueError):
        Polygon([(0, 0), (1, 1), (2, 2)])


@pytest.mark.parametrize("radius", [0.0, -1.0, float("nan"), float("inf"), "big"])
def test_bad_radius_raises(radius: object) -> None:
    with pytest.raises(ShapeError, match="radius must be a positive"):
        Circle(radius)  # type: ignore[arg-type]


def test_bad_rectangle_raises() -> None:
    with pytest.raises(ShapeError, match="half_length"):
        Rectangle(0.0, 1.0)
    with pytest.raises(ShapeError, match="half_width"):
        Rectangle(1.0, -1.0)
    with pytest.raises(ShapeError, match="center"):
        Rectangle(1.0, 1.0, center=(np.nan, 0.0))


@pytest.mark.parametrize("M", [2, 0, -5, 24.0, "24", True])
def test_bad_sample_count_raises(M: object) -> None:
    for shape in (Circle(1.0), Rectangle(1, 1), paper_L()):
        with pytest.raises(ShapeError, match="M must be"):
            shape.sample_boundary(M)  # type: ignore[arg-type]


def test_per_edge_needs_divisible_count() -> None:
    with pytest.raises(ShapeError, match="not a multiple of 4 edges"):
        Rectangle(1, 1).sample_boundary(22, mode="per_edge")
    with pytest.raises(ShapeError, match="not a multiple of 6 edges"):
        paper_L("polygon").sample_boundary(20, mode="per_edge")
    with pytest.raises(ShapeError, match="Circle has no edges"):
        Circle(1.0).sample_boundary(24, mode="per_edge")
    with pytest.raises(ShapeError, match="unknown sample mode"):
        Rectangle(1, 1).sample_boundary(24, mode="uniform")


def test_bad_union_raises() -> None:
    with pytest.raises(ShapeError, match="at least one part"):
        Union([])
    with pytest.raises(ShapeError, match="part 1 is not a Shape"):
        Union([Circle(1.0), "circle"])  # type: ignore[list-item]


def test_validation_agrees_with_shapely_on_random_polygons() -> None:
    rng = np.random.default_rng(30)
    n_simple = 0
    for _ in range(400):
        v = rng.uniform(-1, 1, size=(int(rng.integers(4, 8)), 2))
        ring = shapely.LinearRing(v)
        if ring.is_simple:
            n_simple += 1
            if ring.is_ccw:
                Polygon(v)
            else:
                with pytest.raises(ShapeError, match="clockwise"):
                    Polygon(v)
        else:
            with pytest.raises(ShapeError, match="not simple"):
                Polygon(v)
    assert 20 < n_simple < 380


def test_polygon_batch_equals_each_polygon():
    """PolygonBatch: each point in its own polygon's field, the same numbers as Polygon.sdf."""
    from cbf_lab.geometry.shapes import PolygonBatch

    polys = [Polygon([[0.0, 0.0], [2.0, 0.0], [2.5, 1.0], [0.5, 1.0]]),
             paper_L(model="polygon"),
             Polygon([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])]
    rng = np.random.default_rng(11)
    owner = rng.integers(0, len(polys), 300)
    pts = rng.uniform(-3.0, 3.0, (300, 2))
    h, g = PolygonBatch(polys, owner).sdf(pts)
    for i, poly in enumerate(polys):
        hi, gi = poly.sdf(pts[owner == i])
        np.testing.assert_array_equal(h[owner == i], hi)
        np.testing.assert_array_equal(g[owner == i], gi)
    with pytest.raises(ShapeError, match="300 points"):
        PolygonBatch(polys, owner).sdf(pts[:10])


def test_a_refused_polygon_is_refused_every_time_and_a_valid_one_is_remembered():
    """The validation cache keeps only arrays that passed: a bow-tie fails on every construction."""
    from cbf_lab.geometry import shapes

    bow_tie = [(0.0, 0.0), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)]
    for _ in range(2):
        with pytest.raises(ShapeError, match="not simple"):
            shapes.Polygon(bow_tie)
    square = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]) + 0.123
    first = shapes.Polygon(square)
    assert square.tobytes() in shapes._VALID_POLYGONS
    second = shapes.Polygon(square)
    assert np.array_equal(first.vertices, second.vertices) and first.vertices is not second.vertices
