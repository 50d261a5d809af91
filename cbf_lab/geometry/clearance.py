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
from cbf_lab.geometry.frames import directions, unrotate_each
from cbf_lab.geometry.shapes import (
    Circle,
    Polygon,
    Rectangle,
    Shape,
    Union,
)
from cbf_lab.geometry.shapes import ring_edges as _ring_edges
from cbf_lab.geometry.shapes import shapely_rings as _shapely_rings
from cbf_lab.geometry.shapes import signed_distance_to_rings as _signed_distance_to_rings
from cbf_lab.lazy import lazy_import

shapely = lazy_import("shapely")  # imported on first use, not by `import cbf_lab` (issue 12)

__all__ = ["clearance", "clearance_many", "clearance_track", "SAMPLE_SPACING", "MIN_DEPTH"]

#: Spacing (metres) of the boundary samples used for the penetration depth.
SAMPLE_SPACING = 1e-3

#: Smallest penetration depth reported (metres): an overlap thinner than the sampling
#: resolves still gives a negative clearance, ``-MIN_DEPTH``.
MIN_DEPTH = 1e-12

_CHUNK_ENTRIES = 262_144  # (points x edges) per block when evaluating samples against edges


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


def _dense_boundary(a: np.ndarray, b: np.ndarray, spacing: float) -> np.ndarray:
    """Every vertex plus points at most ``spacing`` apart along every edge, shape (K, 2)."""
    e = b - a
    n = np.maximum(1, np.ceil(np.hypot(e[:, 0], e[:, 1]) / spacing).astype(int))
    edge = np.repeat(np.arange(len(a)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(int(n.sum())) - start) / n[edge]
    return a[edge] + t[:, None] * e[edge]


def _max_depth(samples: np.ndarray, other: Shape, edges: tuple[np.ndarray, np.ndarray]) -> float:
    """``max(0, max(-sdf_other(x)))`` over boundary samples x, with the other's region edges.

    Only samples inside the other's bounding box can be inside it; they are evaluated in
    blocks of at most ``_CHUNK_ENTRIES`` (point, edge) pairs.
    """
    xmin, ymin, xmax, ymax = other.bounds
    box = (
        (samples[:, 0] >= xmin) & (samples[:, 0] <= xmax) & (samples[:, 1] >= ymin) & (samples[:, 1] <= ymax)
    )
    pts = samples[box]
    chunk = max(1, _CHUNK_ENTRIES // len(edges[0]))
    best = 0.0
    for i in range(0, len(pts), chunk):
        best = max(best, float(-_signed_distance_to_rings(pts[i : i + chunk], *edges).min()))
    return best


def _penetration_depth(a: Shape, b: Shape) -> float:
    """Depth of the deepest boundary point of either shape inside the other, metres (>= 0)."""
    if isinstance(a, Circle):
        return a.radius - float(_exact_sdf(b, a.center[None, :])[0])
    if isinstance(b, Circle):
        return b.radius - float(_exact_sdf(a, b.center[None, :])[0])
    ea, eb = _region_edges(a), _region_edges(b)
    sa = _dense_boundary(*ea, SAMPLE_SPACING)
    sb = _dense_boundary(*eb, SAMPLE_SPACING)
    return max(_max_depth(sa, b, eb), _max_depth(sb, a, ea))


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


def clearance_track(robot: Shape, obstacles: Sequence[Shape], pose: np.ndarray,
                    obstacle_position: np.ndarray) -> np.ndarray:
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
        for k in np.flatnonzero(exact):
            out[k, i] = clearance(robot.transformed(pose[k, :2], pose[k, 2]), obs.transformed(pos[k], 0.0))
        # The closed forms agree with clearance() to rounding (a few 1e-16 m); the smallest
        # clearance of each obstacle, which studies and reports quote, is taken from clearance()
        # itself, so that number is the step-by-step definition's, bit for bit.
        k = int(np.argmin(out[:, i]))
        if not exact[k]:
            out[k, i] = clearance(robot.transformed(pose[k, :2], pose[k, 2]), obs.transformed(pos[k], 0.0))
    return out
