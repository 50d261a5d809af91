"""Exact clearance between two shapes placed in the same (world) frame.

The CBF only sees sampled collision points; the clearance is the ground truth that tells
whether the shapes themselves touch, and by how much they overlap (section 5 of
docs/reference.md: sampling can let a robot corner push in between two samples).

Functions
---------
clearance
    Distance between two shapes, or minus their penetration depth when they overlap.
clearance_many
    The clearance of one robot to each of several obstacles.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cbf_lab.errors import ShapeError
from cbf_lab.geometry.frames import body_to_world, cross2, directions, unrotate_each
from cbf_lab.geometry.shapes import (
    Circle,
    Polygon,
    Rectangle,
    Shape,
    Union,
)
from cbf_lab.geometry.shapes import edge_field
from cbf_lab.geometry.shapes import ring_edges as _ring_edges
from cbf_lab.geometry.shapes import shapely_rings as _shapely_rings
from cbf_lab.geometry.shapes import signed_distance_to_rings as _signed_distance_to_rings
from cbf_lab.lazy import lazy_import

shapely = lazy_import("shapely")  # imported on first use, not by `import cbf_lab` (start-up time)

__all__ = ["clearance", "clearance_many", "clearance_track", "SAMPLE_SPACING", "MIN_DEPTH"]

#: Spacing (metres) of the boundary samples used for the penetration depth.
SAMPLE_SPACING = 1e-3

#: Smallest penetration depth reported (metres): an overlap thinner than the sampling
#: resolves still gives a negative clearance, ``-MIN_DEPTH``.
MIN_DEPTH = 1e-12

_CHUNK_ENTRIES = 262_144  # (points x edges) per block when evaluating samples against edges
#: Regions with at most this many vertices are bounded by their convex hull when the depth's
#: samples are clipped (:func:`_support_planes`), larger ones by their bounding box only.
_HULL_MAX_VERTICES = 32
#: Metres by which the clipping half-planes are widened: far above rounding (1e-15 m), so no
#: sample that the signed distance would call inside is ever left out.
_CLIP_MARGIN = 1e-6
#: Samples per edge of the depth's coarse pass (:func:`_penetration_depth`).
_COARSE_PER_EDGE = 4
#: A penetration depth above this (metres) is an overlap beyond any rounding: a boundary point
#: of one shape lies in the other's interior, so the interiors meet and :func:`clearance` is
#: minus the depth (:func:`clearance_track` then skips its other tests).
_SURE_DEPTH = 1e-9


def _flat_parts(shape: Shape) -> list[Shape]:
    """The primitive parts (Circle, Rectangle, Polygon) of a shape, unions flattened."""
    if isinstance(shape, Union):
        out: list[Shape] = []
        for part in shape.parts:
            out.extend(_flat_parts(part))
        return out
    return [shape]


def _pair_gap(p: Shape, q: Shape) -> float:
    """Exact distance between two primitive parts if disjoint, <= 0 if they intersect.

    Circle-circle and circle-polygon give ``signed distance - radius`` (negative when
    they overlap); polygon-polygon gives the shapely distance (0 when they intersect).
    """
    if isinstance(p, Circle) and isinstance(q, Circle):
        return float(np.hypot(*(p.center - q.center))) - p.radius - q.radius
    if isinstance(p, Circle):
        return float(q.sdf(p.center[None, :])[0][0]) - p.radius
    if isinstance(q, Circle):
        return float(p.sdf(q.center[None, :])[0][0]) - q.radius
    return float(shapely.distance(p.to_shapely(), q.to_shapely()))


def _pair_interiors_meet(p: Shape, q: Shape) -> bool:
    """Whether the interiors of two primitive parts intersect (exact for circles)."""
    if isinstance(p, Circle) or isinstance(q, Circle):
        return _pair_gap(p, q) < 0.0
    return bool(shapely.relate_pattern(p.to_shapely(), q.to_shapely(), "T********"))


def _region_edges(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points (E, 2) of every boundary edge of a polygonal shape's region.

    Rectangle and Polygon: their own edges. Union: every ring (exterior and holes) of the
    shapely union of its parts (circles inside a union as 256-gons).
    """
    if isinstance(shape, (Rectangle, Polygon)):
        return _ring_edges(np.asarray(shape.vertices))
    rings = _shapely_rings(shape.to_shapely())
    return np.concatenate(rings), np.concatenate([np.roll(r, -1, axis=0) for r in rings])


def _exact_sdf(shape: Shape, points: np.ndarray) -> np.ndarray:
    """Exact signed distance (N,) of points to a shape's region (union: the whole region)."""
    if isinstance(shape, Circle):
        return np.hypot(*(points - shape.center).T) - shape.radius
    if isinstance(shape, (Rectangle, Polygon)):
        return shape.sdf(points)[0]
    a, b = _region_edges(shape)
    return _signed_distance_to_rings(points, a, b)


def _edge_counts(a: np.ndarray, b: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Edge vectors (..., E, 2) and samples per edge (..., E): ``ceil(length / spacing)``, at least 1.

    The dense boundary of a polygon is every vertex plus points at most ``spacing`` apart along
    every edge: sample ``j`` of edge ``i`` (``0 <= j < n_i``) is ``a_i + (j / n_i) (b_i - a_i)``.
    The penetration depth evaluates only the samples it needs (:func:`_sample_ranges`,
    :func:`_samples`), always by this formula.
    """
    e = b - a
    return e, np.maximum(1, np.ceil(np.hypot(e[..., 0], e[..., 1]) / spacing).astype(int))


def _edge_table(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`cbf_lab.geometry.shapes._edge_data` of the edges from ``a`` to ``b``, each (..., E, 2).

    The same elementwise operations, so the same numbers bit for bit, with any leading axes
    (one ring per step).
    """
    ax, ay, by = a[..., 0], a[..., 1], b[..., 1]
    ex, ey = b[..., 0] - ax, by - ay
    return ax, ay, by, ex, ey, 1.0 / (ex * ex + ey * ey), by > ay


def _triangles(vertices: np.ndarray) -> np.ndarray | None:
    """Ear-clipping triangulation (T, 3) of a simple CCW polygon's vertex indices; None if it is convex.

    Also None when no ear is found (degenerate input: collinear runs), and the region is then
    bounded by its hull only. A triangulation is a property of the vertex order, so it holds
    for every rigid placement of the polygon (computed once, used at every step).
    """
    v = np.asarray(vertices, dtype=float)
    V = len(v)
    if V > _HULL_MAX_VERTICES or (cross2(np.roll(v, -1, axis=0) - v, np.roll(v, -2, axis=0) - np.roll(v, -1, axis=0))
                                   >= 0.0).all():
        return None
    left = list(range(V))
    out = []
    while len(left) > 3:
        for m in range(len(left)):
            i0, i1, i2 = left[m - 1], left[m], left[(m + 1) % len(left)]
            corners = v[[i0, i1, i2]]
            edges = np.roll(corners, -1, axis=0) - corners
            if cross2(edges[0], edges[1]) <= 0.0:
                continue  # reflex or flat: not an ear
            others = v[[j for j in left if j not in (i0, i1, i2)]]
            side = (edges[:, None, 0] * (others[None, :, 1] - corners[:, None, 1])
                    - edges[:, None, 1] * (others[None, :, 0] - corners[:, None, 0]))
            if (side >= 0.0).all(axis=0).any():
                continue  # another vertex in (or on) the triangle
            out.append((i0, i1, i2))
            del left[m]
            break
        else:
            return None
    out.append(tuple(left))
    return np.array(out)


def _support_planes(vertices: np.ndarray, triangles: np.ndarray | None = None) -> tuple[np.ndarray | None, ...]:
    """Half-planes that bound a polygonal region whose boundary runs through these vertices, K sets at once.

    The outer bound holds every vertex: always the four sides of the bounding box; for at
    most :data:`_HULL_MAX_VERTICES` vertices also every line through two vertices with all
    the others on its left (up to 1e-12 of the size), so their intersection is the convex
    hull (pairs that are not such a line get a zero normal and an infinite offset: no
    constraint). A non-convex polygon also gets its triangles (:func:`_triangles`), whose
    union is the region itself.

    Parameters
    ----------
    vertices : numpy.ndarray
        (K, V, 2) vertices, metres.
    triangles : numpy.ndarray, optional
        (T, 3) vertex indices of a triangulation of the region (CCW), or None.

    Returns
    -------
    normals, offsets : numpy.ndarray
        (K, H, 2) outward unit normals and (K, H) offsets of the outer bound ``normal . x <= offset``
        (H = 4, or 4 + V^2).
    piece_normals, piece_offsets : numpy.ndarray or None
        (K, T, 3, 2) and (K, T, 3): the triangles' edges as half-planes; None without triangles.
    """
    K, V = vertices.shape[:2]
    lo, hi = vertices.min(axis=1), vertices.max(axis=1)
    box_normals = np.broadcast_to(np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]]), (K, 4, 2))
    box_offsets = np.stack((-lo[:, 0], hi[:, 0], -lo[:, 1], hi[:, 1]), axis=1)
    if V > _HULL_MAX_VERTICES:
        return box_normals, box_offsets, None, None
    d = vertices[:, None, :, :] - vertices[:, :, None, :]  # d[k, i, j] = v_j - v_i
    length = np.hypot(d[..., 0], d[..., 1])  # (K, V, V)
    w = vertices[:, None, None, :, :] - vertices[:, :, None, None, :]  # w[k, i, 0, m] = v_m - v_i
    left = d[..., None, 0] * w[..., 1] - d[..., None, 1] * w[..., 0]  # (K, V, V, V)
    tol = 1e-12 * (hi - lo).max(axis=1)
    ok = (length > 0.0) & (left >= -tol[:, None, None, None] * length[..., None]).all(axis=3)
    normals = np.stack((d[..., 1], -d[..., 0]), axis=-1) / np.where(ok, length, 1.0)[..., None]
    normals = np.where(ok[..., None], normals, 0.0)
    offsets = np.where(ok, np.einsum("kijx,kix->kij", normals, vertices), np.inf)
    hull = (np.concatenate((box_normals, normals.reshape(K, V * V, 2)), axis=1),
            np.concatenate((box_offsets, offsets.reshape(K, V * V)), axis=1))
    if triangles is None:
        return (*hull, None, None)
    corners = vertices[:, triangles]  # (K, T, 3, 2)
    edge = np.roll(corners, -1, axis=2) - corners
    piece_normals = np.stack((edge[..., 1], -edge[..., 0]), axis=-1) / np.hypot(edge[..., 0], edge[..., 1])[..., None]
    return (*hull, piece_normals, np.einsum("ktjx,ktjx->ktj", piece_normals, corners))


def _clip(a: np.ndarray, e: np.ndarray, normals: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Liang-Barsky: the parameter range [t_lo, t_hi] of segments ``a + t e`` (t in [0, 1]) with
    ``normal . x <= bound`` for every half-plane (last axis of ``normals``, ``bound``); empty when t_lo > t_hi."""
    num = bound - np.sum(a[..., None, :] * normals, axis=-1)  # kept: t den <= num
    den = np.sum(e[..., None, :] * normals, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / den
    t_hi = np.minimum(1.0, np.where(den > 0.0, ratio, np.inf).min(axis=-1))
    t_lo = np.maximum(0.0, np.where(den < 0.0, ratio, -np.inf).max(axis=-1))
    return np.where(((den == 0.0) & (num < 0.0)).any(axis=-1), 2.0, t_lo), t_hi


def _sample_ranges(a: np.ndarray, b: np.ndarray, spacing: float, planes: tuple[np.ndarray | None, ...],
                   depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Which samples of the dense boundary (:func:`_edge_counts`) can lie at least ``depth`` inside the region of ``planes``.

    A point x of a region at depth d (its distance to the region's boundary) is at least d
    inside every supporting line of the region (the perpendicular from x to the line
    crosses the boundary), so ``normal . x <= offset - d`` for every plane of the outer bound
    of :func:`_support_planes`; and it lies in one of the region's triangles, if given. Each
    edge is clipped (Liang-Barsky) to those half-planes, moved out by :data:`_CLIP_MARGIN`,
    once per triangle (a range per edge and triangle; a sample in two ranges counts once in a
    maximum); its samples in a clipped parameter range, one more at each end, are kept. Every
    sample left out is either outside the region or less deep than ``depth``, by far more than
    rounding (its signed distance is below ``depth - _CLIP_MARGIN / 2``).

    Parameters
    ----------
    a, b : numpy.ndarray
        (K, E, 2) start and end points of the edges, one ring per step, metres.
    spacing : float
        Sample spacing, metres.
    planes : tuple
        :func:`_support_planes` of the other region at each step.
    depth : numpy.ndarray
        (K,) depth (>= 0) below which samples are not wanted at each step, metres.

    Returns
    -------
    e : numpy.ndarray
        (K, E, 2) edge vectors.
    n : numpy.ndarray
        (K, E) samples per edge (as :func:`_edge_counts` gives them).
    j0, count : numpy.ndarray
        (K, E, P) first kept sample of each edge in each of the P ranges (P = 1, or one per
        triangle) and how many follow it (0: none).
    """
    e, n = _edge_counts(a, b, spacing)
    normals, offsets, piece_normals, piece_offsets = planes
    t_lo, t_hi = _clip(a, e, normals[:, None], (offsets + (_CLIP_MARGIN - depth)[:, None])[:, None, :])
    t_lo, t_hi = t_lo[..., None], t_hi[..., None]  # (K, E, 1)
    if piece_normals is not None:
        p_lo, p_hi = _clip(a[:, :, None], e[:, :, None], piece_normals[:, None], piece_offsets[:, None] + _CLIP_MARGIN)
        t_lo, t_hi = np.maximum(t_lo, p_lo), np.minimum(t_hi, p_hi)  # (K, E, T)
    nn = n[..., None]
    j0 = np.maximum(0, np.floor(np.minimum(t_lo, 1.0) * nn).astype(int) - 1)
    j1 = np.minimum(nn - 1, np.ceil(np.maximum(t_hi, 0.0) * nn).astype(int) + 1)
    return e, n, j0, np.where(t_lo <= t_hi, np.maximum(0, j1 - j0 + 1), 0)


def _samples(a: np.ndarray, ranges: tuple[np.ndarray, ...], stride: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The samples of :func:`_sample_ranges`' ranges, by the formula of the dense boundary (:func:`_edge_counts`).

    Parameters
    ----------
    a : numpy.ndarray
        (K, E, 2) start points of the edges, metres.
    ranges : tuple of numpy.ndarray
        :func:`_sample_ranges` of these edges.
    stride : int, optional
        Take only every ``max(1, count // stride)``-th sample of each range and its last one
        (a coarse pass, about ``stride`` per range); None: all of them.

    Returns
    -------
    points : numpy.ndarray
        (N, 2) samples, metres (a sample in two ranges appears twice).
    step : numpy.ndarray
        (N,) int, the step (index into K) of each sample.
    """
    e, n, j0, count = ranges
    K, E, P = count.shape
    j0, count = j0.reshape(-1), count.reshape(-1)
    step_size = np.ones_like(count) if stride is None else np.maximum(1, count // stride)
    taken = np.where(count > 0, (count - 1) // step_size + 1 + ((count - 1) % step_size > 0), 0)
    rng = np.repeat(np.arange(len(count)), taken)  # index into (K, E, P)
    k = np.arange(int(taken.sum())) - np.repeat(np.cumsum(taken) - taken, taken)
    j = np.minimum(j0[rng] + k * step_size[rng], j0[rng] + count[rng] - 1)
    edge = rng // P  # index into (K, E)
    t = j / n.reshape(-1)[edge]
    return a.reshape(-1, 2)[edge] + t[:, None] * e.reshape(-1, 2)[edge], edge // E


def _max_depths(points: np.ndarray, step: np.ndarray, edges: tuple[np.ndarray, ...], bounds: np.ndarray) -> np.ndarray:
    """Per step, ``max(0, max(-sdf_other(x)))`` over the samples x of that step, metres.

    The signed distance is that of :func:`cbf_lab.geometry.shapes.signed_distance_to_rings`
    (the same operations, each sample against its own step's ring); only samples inside the
    other's bounding box count, as in the step-by-step definition. Evaluated in blocks of at
    most ``_CHUNK_ENTRIES`` (point, edge) pairs.

    Parameters
    ----------
    points : numpy.ndarray
        (N, 2) samples, metres.
    step : numpy.ndarray
        (N,) step of each sample.
    edges : tuple of numpy.ndarray
        :func:`_edge_table` of the other region's edges, each (K, E).
    bounds : numpy.ndarray
        (K, 4) the other's ``(xmin, ymin, xmax, ymax)`` at each step.

    Returns
    -------
    numpy.ndarray
        (K,) depths, metres (>= 0).
    """
    lo, hi = bounds[step, :2], bounds[step, 2:]
    box = (points[:, 0] >= lo[:, 0]) & (points[:, 0] <= hi[:, 0]) & (points[:, 1] >= lo[:, 1]) & (points[:, 1] <= hi[:, 1])
    pts, st = points[box], step[box]
    best = np.zeros(len(bounds))
    chunk = max(1, _CHUNK_ENTRIES // edges[0].shape[1])
    for i in range(0, len(pts), chunk):
        s = st[i : i + chunk]
        d2, _, _, _, inside = edge_field(pts[i : i + chunk], tuple(x[s] for x in edges))
        dist = np.sqrt(d2.min(axis=1))
        np.maximum.at(best, s, np.where(inside, dist, -dist))  # -sdf
    return best


def _penetration_depths(ea: tuple[np.ndarray, np.ndarray], eb: tuple[np.ndarray, np.ndarray],
                        bounds_a: np.ndarray, bounds_b: np.ndarray, triangles_a: np.ndarray | None = None,
                        triangles_b: np.ndarray | None = None) -> np.ndarray:
    """Penetration depth of two polygonal regions at K steps: the deepest 1 mm boundary sample.

    At each step, ``max(max_{x in dA} -sdf_B(x), max_{y in dB} -sdf_A(y), 0)`` over the
    samples of the dense boundary of :func:`_edge_counts` (every vertex, edges every :data:`SAMPLE_SPACING`),
    found without computing most of them: a coarse pass (about :data:`_COARSE_PER_EDGE`
    samples of each edge where it can be inside the other region) gives a depth that some
    sample reaches; then only the samples that can be at least that deep are evaluated
    (:func:`_sample_ranges`). Every sample is computed by the same formula and measured by
    the same signed distance, so each step's result is the full pass's bit for bit.

    Parameters
    ----------
    ea, eb : tuple of numpy.ndarray
        Start and end points, each (K, E_a, 2) and (K, E_b, 2), of every edge of each
        region at each step (the same number of edges at every step), metres.
    bounds_a, bounds_b : numpy.ndarray
        (K, 4) each region's ``(xmin, ymin, xmax, ymax)`` at each step, metres.
    triangles_a, triangles_b : numpy.ndarray, optional
        (T, 3) :func:`_triangles` of a non-convex region's ring (indices into its edges' start
        points), so that only samples inside the region itself are computed; None: bounded
        by the hull only.

    Returns
    -------
    numpy.ndarray
        (K,) depths, metres (>= 0).
    """
    K = len(bounds_a)
    pa, pb = _support_planes(ea[0], triangles_a), _support_planes(eb[0], triangles_b)
    ta, tb = _edge_table(*ea), _edge_table(*eb)
    zero = np.zeros(K)

    def deepest(depth: np.ndarray, stride: int | None) -> np.ndarray:
        in_b = _max_depths(*_samples(ea[0], _sample_ranges(*ea, SAMPLE_SPACING, pb, depth), stride), tb, bounds_b)
        in_a = _max_depths(*_samples(eb[0], _sample_ranges(*eb, SAMPLE_SPACING, pa, depth), stride), ta, bounds_a)
        return np.maximum(in_b, in_a)

    coarse = deepest(zero, _COARSE_PER_EDGE)
    return np.maximum(coarse, deepest(coarse, None))


def _penetration_depth(a: Shape, b: Shape) -> float:
    """Depth of the deepest boundary point of either shape inside the other, metres (>= 0).

    Circles: from the centre (see :func:`clearance`); polygonal shapes: the deepest of the
    1 mm boundary samples, :func:`_penetration_depths` of this one pair.
    """
    if isinstance(a, Circle):
        return a.radius - float(_exact_sdf(b, a.center[None, :])[0])
    if isinstance(b, Circle):
        return b.radius - float(_exact_sdf(a, b.center[None, :])[0])
    (a0, a1), (b0, b1) = _region_edges(a), _region_edges(b)
    ta, tb = (_triangles(s.vertices) if isinstance(s, (Rectangle, Polygon)) else None for s in (a, b))
    return float(_penetration_depths((a0[None], a1[None]), (b0[None], b1[None]), np.array([a.bounds]),
                                     np.array([b.bounds]), ta, tb)[0])


def _check_shape(s: object, name: str) -> Shape:
    if not isinstance(s, Shape):
        raise ShapeError(f"{name} must be a Shape (Circle, Rectangle, Polygon or Union), got {s!r}")
    return s


def clearance(a: Shape, b: Shape) -> float:
    """Exact clearance between two shapes given in the same (world) frame, metres.

    Place body-frame shapes with :meth:`Shape.transformed` first.

    Definition
    ----------
    * If the shapes do not overlap (their interiors do not intersect): the Euclidean
      distance between them, ``min |x - y|`` over ``x`` in A and ``y`` in B (0 when they
      touch). Polygon-polygon: shapely's distance on the exact polygons. Circle-shape:
      ``sdf_B(c) - r`` with the closed-form field of B at the centre (not the buffered
      shapely circle). Circle-circle: ``|c1 - c2| - r1 - r2``. Unions: the minimum over
      pairs of parts.
    * If they overlap: minus the penetration depth, the depth of the deepest boundary
      point of either shape inside the other,
      ``max( max_{x in dA} -sdf_B(x), max_{y in dB} -sdf_A(y) )``, with the exact signed
      distance of each region (for a union, of the whole union region, not the bound
      ``min_i h_i``). Vertices are checked exactly and edges sampled every 1 mm, so the
      depth is exact where a vertex is deepest and otherwise within 0.5 mm. For a circle
      the deepest point is found from its centre: ``depth = r - sdf_B(c)``, which is
      never smaller than the depth of B's boundary inside the circle (sdf is
      1-Lipschitz), so circle-shape clearance is ``sdf_B(c) - r`` in both cases. An
      overlap too thin for the sampling to resolve is reported as ``-MIN_DEPTH``
      (-1e-12 m), so the sign of the result always tells whether they overlap.

    Whether the shapes overlap is decided on the unions (exactly: two unions' interiors
    meet iff the interiors of two of their parts do). A circle inside a Union (not a
    circle on its own) is handled as a 256-gon when the depth is computed.

    Parameters
    ----------
    a, b : Shape
        The two shapes, in the same frame.

    Returns
    -------
    float
        Distance (>= 0) if they do not overlap, minus the penetration depth (< 0) if
        they do. Symmetric in ``a`` and ``b``.

    Raises
    ------
    ShapeError
        If ``a`` or ``b`` is not a Shape.
    """
    a = _check_shape(a, "a")
    b = _check_shape(b, "b")
    pa, pb = _flat_parts(a), _flat_parts(b)
    gap = min(_pair_gap(p, q) for p in pa for q in pb)
    if gap > 0.0:
        return gap
    if isinstance(a, Circle) and isinstance(b, Circle):
        return gap
    if not any(_pair_interiors_meet(p, q) for p in pa for q in pb):
        return 0.0  # they touch
    return -max(_penetration_depth(a, b), MIN_DEPTH)


def clearance_many(robot_world: Shape, obstacles_world: Sequence[Shape]) -> np.ndarray:
    """Clearance (see :func:`clearance`) of a robot to each obstacle, all in the world frame.

    Parameters
    ----------
    robot_world : Shape
        The robot placed in the world (``robot.transformed(p, theta)``).
    obstacles_world : sequence of Shape
        The obstacles at the same time, in the world frame.

    Returns
    -------
    numpy.ndarray, shape (n_obs,)
        Clearance to each obstacle, metres (negative when overlapping).

    Raises
    ------
    ShapeError
        If the robot or an obstacle is not a Shape.
    """
    robot_world = _check_shape(robot_world, "robot_world")
    return np.array([clearance(robot_world, _check_shape(o, f"obstacles_world[{i}]"))
                     for i, o in enumerate(obstacles_world)], dtype=float)


# --------------------------------------------------------------------------- all steps at once
def _min_point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) smallest distance |p - segment(a, b)| of each step, points p (K, n, 2), segments a, b (K, m, 2).

    On the x and y components separately (a trailing axis of length 2 makes every numpy call,
    einsum above all, several times slower at these sizes), the square root taken once, of the
    minimum (sqrt is monotone: the same number as the minimum of the square roots).
    """
    K = p.shape[0]
    ax, ay = a[:, None, :, 0], a[:, None, :, 1]  # (K, 1, m)
    ex, ey = b[:, None, :, 0] - ax, b[:, None, :, 1] - ay
    wx, wy = p[:, :, None, 0] - ax, p[:, :, None, 1] - ay  # (K, n, m)
    t = wx * ex
    t += wy * ey
    t /= ex * ex + ey * ey
    np.clip(t, 0.0, 1.0, out=t)
    wx -= t * ex
    wy -= t * ey
    wx *= wx
    wy *= wy
    wx += wy
    return np.sqrt(wx.reshape(K, -1).min(axis=1))


def _edges_meet(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """(K,) whether any edge of ring A (K, ma, 2 start/end) touches or crosses any edge of ring B (K, mb, 2).

    Closed segments, orientation test: a pair meets when each segment's end points are not
    strictly on one side of the other's line (collinear pairs are counted as meeting, which
    only sends them to the exact path). On x and y components, as :func:`_point_segment_distance`.
    """
    p1x, p1y = a0[:, :, None, 0], a0[:, :, None, 1]  # (K, ma, 1)
    p2x, p2y = a1[:, :, None, 0], a1[:, :, None, 1]
    q1x, q1y = b0[:, None, :, 0], b0[:, None, :, 1]  # (K, 1, mb)
    q2x, q2y = b1[:, None, :, 0], b1[:, None, :, 1]
    eax, eay, ebx, eby = p2x - p1x, p2y - p1y, q2x - q1x, q2y - q1y

    def cross(ux, uy, vx, vy):
        return ux * vy - uy * vx

    o1 = cross(eax, eay, q1x - p1x, q1y - p1y)
    o1 *= cross(eax, eay, q2x - p1x, q2y - p1y)
    o3 = cross(ebx, eby, p1x - q1x, p1y - q1y)
    o3 *= cross(ebx, eby, p2x - q1x, p2y - q1y)
    return ((o1 <= 0.0) & (o3 <= 0.0)).any(axis=(1, 2))


def _inside(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) even-odd test of one point per step (K, 2) against a ring's edges a, b (K, m, 2)."""
    px, py = points[:, None, 0], points[:, None, 1]
    ax, ay, bx, by = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    straddle = (ay > py) != (by > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
    return (straddle & (px < x_cross)).sum(axis=1) % 2 == 1


def _world_vertices(vertices: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(K, V, 2) body-frame vertices placed at every pose (K, 3): p + R(theta) v."""
    cs = directions(pose[:, 2])
    c, s = cs[:, 0, None], cs[:, 1, None]
    vx, vy = vertices[None, :, 0], vertices[None, :, 1]
    return np.stack((pose[:, 0, None] + c * vx - s * vy, pose[:, 1, None] + s * vx + c * vy), axis=-1)


def _placed_vertices(shape: Rectangle | Polygon, p: np.ndarray, theta: np.ndarray | None) -> np.ndarray:
    """(K, V, 2) vertices of ``shape.transformed(p[k], theta[k])`` at every step, bit for bit.

    As :meth:`Rectangle.transformed` and :meth:`Polygon.transformed` place them: a Rectangle
    at heading exactly 0 (``theta`` None: translation only, all steps) as ``(p + c) + (+-l, +-w)``,
    for all such steps at once; anything else through
    :func:`cbf_lab.geometry.frames.body_to_world` step by step, the very call of those methods
    (its matrix product is not re-derived).
    """
    K = len(p)
    angles = np.zeros(K) if theta is None else np.asarray(theta, dtype=float)
    v = np.asarray(shape.vertices, dtype=float)
    out = np.empty((K, len(v), 2))
    still = angles == 0.0 if isinstance(shape, Rectangle) else np.zeros(K, dtype=bool)
    if still.any():
        half = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * np.array(
            [shape.half_length, shape.half_width])
        out[still] = (p[still] + shape.center)[:, None, :] + half[None, :, :]
    for k in np.flatnonzero(~still):
        out[k] = body_to_world(v, p[k], float(angles[k]))
    return out


def _track_depths(robot: Rectangle | Polygon, obs: Rectangle | Polygon, pose: np.ndarray,
                  position: np.ndarray) -> np.ndarray:
    """(K,) :func:`_penetration_depth` of the placed robot and obstacle at K steps, in one pass."""
    rw = _placed_vertices(robot, pose[:, :2], pose[:, 2])
    ow = _placed_vertices(obs, position, None)

    def edges_bounds(v: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
        return (v, np.roll(v, -1, axis=1)), np.concatenate((v.min(axis=1), v.max(axis=1)), axis=1)

    (ea, ba), (eb, bb) = edges_bounds(rw), edges_bounds(ow)
    return _penetration_depths(ea, eb, ba, bb, _triangles(robot.vertices), _triangles(obs.vertices))


def clearance_track(robot: Shape, obstacles: Sequence[Shape], pose: np.ndarray,
                    obstacle_position: np.ndarray, *, measure_overlap: bool = True) -> np.ndarray:
    """:func:`clearance` of a moving robot to translating obstacles at every step, in closed form.

    The same numbers as calling :func:`clearance` on the placed shapes step by step (to
    rounding), computed for all K steps at once with numpy where the shapes allow it:

    * polygonal robot (Rectangle or Polygon, convex or not) and circle obstacle:
      ``sdf_robot(R(theta)^T (c - p)) - r`` at all steps in one call, both signs (the
      circle rule of :func:`clearance`);
    * polygonal robot and Rectangle / Polygon obstacle: where no edge of one meets an edge
      of the other and neither contains the other, the shapes are disjoint and their
      distance is the smallest vertex-to-edge distance either way (a polygon's nearest
      point to a disjoint polygon is a vertex of one of them): ``(K, V_robot, E_obs)`` and
      ``(K, V_obs, E_robot)`` point-segment distances. Steps where the edges meet or one
      contains the other (touching or overlapping) are handed to :func:`clearance`, which
      decides touch against overlap exactly and measures the penetration depth;
    * anything else (a Union robot or obstacle): :func:`clearance` step by step.

    The smallest clearance of each obstacle is then recomputed with :func:`clearance`, so
    the minimum a study or a report quotes is the step-by-step number bit for bit (the
    other steps agree with it to a few 1e-16 m).

    Parameters
    ----------
    robot : Shape
        Robot shape in its body frame.
    obstacles : sequence of Shape
        Obstacle shapes in their own frames (they translate, they do not rotate).
    pose : numpy.ndarray
        (K, 3) robot poses (x, y, theta), metres and radians.
    obstacle_position : numpy.ndarray
        (K, n_obs, 2) obstacle reference points, metres.
    measure_overlap : bool
        False: a step where a polygonal robot and a polygonal obstacle touch, cross or contain
        one another gets ``-inf`` instead of its exact clearance (no penetration depth, which is
        the costly part), and the smallest clearance is not recomputed step by step. For a
        yes/no "clear at every step" with the gap of the clear steps (:mod:`cbf_lab.backup`).

    Returns
    -------
    numpy.ndarray
        (K, n_obs) clearance, metres, negative where the shapes overlap.

    Raises
    ------
    ShapeError
        If the robot or an obstacle is not a Shape, or the poses or positions are not finite
        arrays of the shapes above.
    """
    robot = _check_shape(robot, "robot")
    pose = np.asarray(pose, dtype=float)
    obstacle_position = np.asarray(obstacle_position, dtype=float)
    K, n_obs = pose.shape[0] if pose.ndim == 2 else -1, len(obstacles)
    if pose.ndim != 2 or pose.shape[1] != 3 or obstacle_position.shape != (K, n_obs, 2):
        raise ShapeError(f"pose must be (K, 3) and obstacle_position (K, {n_obs}, 2), got {pose.shape} "
                         f"and {obstacle_position.shape}")
    if not (np.isfinite(pose).all() and np.isfinite(obstacle_position).all()):
        raise ShapeError("pose and obstacle_position must be finite (NaN or inf found)")
    out = np.empty((K, n_obs))
    polygonal = isinstance(robot, (Rectangle, Polygon))
    if polygonal and K:
        rv = np.asarray(robot.vertices, dtype=float)
        rw = _world_vertices(rv, pose)  # (K, V, 2)
        rw_next = np.roll(rw, -1, axis=1)
        robot_reach = float(np.hypot(rv[:, 0], rv[:, 1]).max())  # every vertex within this of p
    for i, raw in enumerate(obstacles):
        obs = _check_shape(raw, f"obstacles[{i}]")
        pos = obstacle_position[:, i]
        if not K:
            continue
        if polygonal and isinstance(obs, Circle):
            centre = obs.center[None, :] + pos - pose[:, :2]
            cs = directions(pose[:, 2])
            body = unrotate_each(centre, cs[:, 0], cs[:, 1])  # R(theta_k)^T (c_k - p_k)
            out[:, i] = robot.sdf(body)[0] - obs.radius
            exact = np.zeros(K, dtype=bool)
        elif polygonal and isinstance(obs, (Rectangle, Polygon)):
            ov = np.asarray(obs.vertices, dtype=float)
            ow = ov[None, :, :] + pos[:, None, :]
            ow_next = np.roll(ow, -1, axis=1)
            gap = np.minimum(_min_point_segment_distance(rw, ow, ow_next),
                             _min_point_segment_distance(ow, rw, rw_next))
            # Touching, crossing or containment needs the bounding circles (about p and about the
            # obstacle's reference point) to meet: only those steps are tested.
            reach = robot_reach + float(np.hypot(ov[:, 0], ov[:, 1]).max())
            centres = pose[:, :2] - pos
            near = np.flatnonzero(np.hypot(centres[:, 0], centres[:, 1]) <= reach * (1.0 + 1e-9) + 1e-12)
            exact = np.zeros(K, dtype=bool)
            if near.size:
                r0, r1, o0, o1 = rw[near], rw_next[near], ow[near], ow_next[near]
                exact[near] = _edges_meet(r0, r1, o0, o1) | _inside(r0[:, 0], o0, o1) | _inside(o0[:, 0], r0, r1)
            out[:, i] = gap
        else:
            exact = np.ones(K, dtype=bool)
            out[:, i] = 0.0
        steps = np.flatnonzero(exact)
        if not measure_overlap and polygonal and isinstance(obs, (Rectangle, Polygon)):
            out[steps, i] = -np.inf  # touching or overlapping: at most 0, not measured
            continue
        if polygonal and isinstance(obs, (Rectangle, Polygon)) and len(steps):
            # overlapping polygons: the depth of all these steps in one pass; where it is clearly
            # positive, clearance() would return exactly -depth (the interiors meet), else ask it
            depth = _track_depths(robot, obs, pose[steps], pos[steps])
            sure = depth > _SURE_DEPTH
            out[steps[sure], i] = -depth[sure]
            steps = steps[~sure]
        for k in steps:
            out[k, i] = clearance(robot.transformed(pose[k, :2], pose[k, 2]), obs.transformed(pos[k], 0.0))
        # The closed forms agree with clearance() to rounding (a few 1e-16 m); the smallest
        # clearance of each obstacle, which studies and reports quote, is taken from clearance()
        # itself, so that number is the step-by-step definition's, bit for bit.
        k = int(np.argmin(out[:, i]))
        if not exact[k]:
            out[k, i] = clearance(robot.transformed(pose[k, :2], pose[k, 2]), obs.transformed(pos[k], 0.0))
    return out
