"""Robot-centric Euclidean signed distance fields (RC-ESDF) of planar shapes.

Every shape is described in its own (body) frame. Its field ``sdf(q_b)`` returns the
signed distance ``h`` from body-frame points ``q_b`` to the shape's boundary (negative
inside, metres) and the gradient ``dh/dq_b``, both in closed form (eqs. 21-22 of the
paper, with errata 4 and 5 applied). ``transformed(p, theta)`` places a shape in the
world, ``v_w = p + R(theta) v_b``; ``sample_boundary`` gives the collision points of
Fig. 1.

Shapes are immutable: their arrays are read-only.

Classes
-------
Shape
    Abstract base class.
Circle, Rectangle, Polygon
    The primitive shapes.
Union
    Several shapes taken together; its field is the minimum of the parts' fields.

Functions
---------
paper_L
    The paper's L-shaped robot, as a union of two rectangles or as a 6-vertex polygon.
rectangle_sdf_as_printed
    Eq. (22) exactly as printed in the paper (wrong; kept to show erratum 4).

Kernels (public: the exact CBF and the clearance use them)
-----------------------------------------------------------
box_field, rectangles_sdf
    Closed-form fields of axis-aligned boxes (eq. 22, corrected), vectorised.
PolygonBatch
    The fields of several polygons at once, each point in its own polygon's field.
ring_edges, shapely_rings, signed_distance_to_rings
    Edges of a closed ring, the rings of a shapely geometry, the signed distance to them.
edge_field
    Point-segment offsets and the even-odd test of points against edges (the clearance's
    penetration depth evaluates its boundary samples with it, each against its own step's ring).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from cbf_lab.errors import ShapeError
from cbf_lab.geometry.frames import body_to_world, directions, rotation
from cbf_lab.lazy import lazy_import

if TYPE_CHECKING:  # annotations only (numpy.typing costs ~1 ms of start-up)
    from numpy.typing import ArrayLike

shapely = lazy_import("shapely")  # imported on first use, not by `import cbf_lab` (start-up time)

__all__ = [
    "Shape",
    "Circle",
    "Rectangle",
    "Polygon",
    "Union",
    "paper_L",
    "rectangle_sdf_as_printed",
]

#: Points closer than this to a polygon's boundary (metres) count as on it.
BOUNDARY_TOL = 1e-15

#: Edge pairs tested at once by the polygon validation (bounds its memory).
_PAIR_CHUNK = 200_000
#: Rings with more vertices are first checked for simplicity by shapely (GEOS).
_PAIR_CHECK_MAX = 64

#: Sample modes of :meth:`Shape.sample_boundary`.
SAMPLE_MODES = ("arc_length", "per_edge")

#: The paper's L-shaped robot at its start pose (world frame, CCW, metres).
PAPER_L_VERTICES = np.array(
    [[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]]
)
PAPER_L_VERTICES.flags.writeable = False


# --------------------------------------------------------------------------------------
# small private helpers
# --------------------------------------------------------------------------------------


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)  # always a copy
    a.flags.writeable = False
    return a


def as_points(points: ArrayLike) -> np.ndarray:
    """Validate query points: an (N, 2) float array of finite values."""
    q = np.asarray(points, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2:
        raise ShapeError(
            f"points must be an array of shape (N, 2), got shape {q.shape}; "
            "wrap a single point as [[x, y]]"
        )
    if not np.isfinite(q).all():
        bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
        raise ShapeError(f"points contain NaN or inf at rows {bad[:10].tolist()}")
    return q


def _as_vector2(value: ArrayLike, name: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (2,):
        raise ShapeError(f"{name} must be a pair (x, y), got shape {v.shape}: {value!r}")
    if not np.isfinite(v).all():
        raise ShapeError(f"{name} must be finite, got {value!r}")
    return v


def positive(value: object, name: str) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be a positive number of metres, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(x) or x <= 0.0:
        raise ShapeError(f"{name} must be a positive finite number of metres, got {value!r}")
    return x


def _check_count(M: object, name: str = "M") -> int:
    if isinstance(M, bool) or not isinstance(M, (int, np.integer)):
        raise ShapeError(f"{name} must be an integer >= 3, got {M!r} ({type(M).__name__})")
    if M < 3:
        raise ShapeError(f"{name} must be at least 3 to describe a boundary, got {M}")
    return int(M)


def _check_mode(mode: object) -> str:
    if mode not in SAMPLE_MODES:
        raise ShapeError(f"unknown sample mode {mode!r}; use one of {SAMPLE_MODES}")
    return str(mode)


def box_field(r: np.ndarray, halves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form signed distance of axis-aligned boxes (eq. 22 with errata 4 and 5).

    Parameters
    ----------
    r : numpy.ndarray
        (..., 2) points relative to their box's centre, r = q - c, metres.
    halves : numpy.ndarray
        (..., 2) half sizes (l_r, w_r) of each point's box, metres, broadcastable against r.

    Returns
    -------
    h : numpy.ndarray
        (...) signed distances, metres (negative inside).
    grad : numpy.ndarray
        (..., 2) gradients dh/dq (unit vectors; ties on the medial axis go to x).
    """
    d = np.abs(r) - halves
    dpos = np.maximum(d, 0.0)
    h_out = np.sqrt(np.einsum("...i,...i->...", dpos, dpos))
    dx, dy = d[..., 0], d[..., 1]
    x_axis = dx >= dy  # inside: the nearer edge is an x-edge (ties toward x)
    outside = h_out > 0.0
    h = np.where(outside, h_out, np.where(x_axis, dx, dy))
    # outside: dpos / h_out; inside: the unit normal of the nearest edge; then the sign of r
    # (copysign treats r = +0.0 as positive, matching sign(0) := +1).
    grad = dpos / np.where(outside, h_out, 1.0)[..., None]
    inside = ~outside
    grad[..., 0] += inside & x_axis
    grad[..., 1] += inside & ~x_axis
    np.copysign(grad, r, out=grad)
    return h, grad


def rectangles_sdf(
    q: np.ndarray, centers: np.ndarray, halves: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form fields of P axis-aligned rectangles at N points (see :meth:`Rectangle.sdf`).

    Parameters
    ----------
    q : numpy.ndarray
        (N, 2) points, metres.
    centers, halves : numpy.ndarray
        (P, 2) centres and half sizes of the rectangles, metres.

    Returns
    -------
    h : numpy.ndarray
        (P, N) signed distances, metres.
    grad : numpy.ndarray
        (P, N, 2) gradients dh/dq.
    """
    return box_field(q[None, :, :] - centers[:, None, :], halves[:, None, :])


def ring_edges(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points, each (E, 2), of the edges of a closed ring of (E, 2) vertices."""
    return vertices, np.concatenate((vertices[1:], vertices[:1]))


def _edge_data(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-edge constants used by :func:`edge_field`, for edges from a (E, 2) to b (E, 2).

    Returns ``(ax, ay, by, ex, ey, inv_len2, up)``, each (E,): start point, end y, edge
    vector, 1 / squared length (no zero-length edge allowed) and ``by > ay``.
    """
    ax, ay, by = a[:, 0].copy(), a[:, 1].copy(), b[:, 1].copy()
    ex, ey = b[:, 0] - ax, by - ay
    return ax, ay, by, ex, ey, 1.0 / (ex * ex + ey * ey), by > ay


def edge_field(
    q: np.ndarray, edges: tuple[np.ndarray, ...], mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Point-segment offsets and even-odd inside test of N points against E edges.

    Parameters
    ----------
    q : numpy.ndarray, shape (N, 2)
        Points, metres.
    edges : tuple
        :func:`_edge_data` of the edges of one or more closed rings, each (E,); or the same
        arrays (N, E), one row of edges per point (every operation is elementwise, so a
        point gets the same numbers as against its own ring alone).
    mask : (N, E) bool, optional
        Which edges each point sees (the others get d2 = inf and never cross): several
        polygons' edges stacked, each point measured against its own polygon only.

    Returns
    -------
    d2 : (N, E) squared distance from each point to each edge, metres^2.
    dx, dy : (N, E) components of ``q - closest point of the edge``, metres.
    t : (N, E) parameter of that closest point along the edge, in [0, 1].
    inside : (N,) bool, even-odd rule: a ray from the point towards +x crosses an odd
        number of edges. No division: the side of an edge is the sign of a cross product.
    """
    ax, ay, by, ex, ey, inv_len2, up = edges
    qy = q[:, 1:2]
    wx = q[:, 0:1] - ax
    wy = qy - ay
    t = np.minimum(np.maximum((wx * ex + wy * ey) * inv_len2, 0.0), 1.0)
    dx = wx - t * ex
    dy = wy - t * ey
    d2 = dx * dx + dy * dy
    crosses = ((ay > qy) != (by > qy)) & ((ex * wy - ey * wx > 0.0) == up)
    if mask is not None:
        d2 = np.where(mask, d2, np.inf)
        crosses &= mask
    return d2, dx, dy, t, np.logical_xor.reduce(crosses, axis=1)


def _polygon_field(
    q: np.ndarray, edges: tuple[np.ndarray, ...], normals: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) and gradient (N, 2) of points to polygon edges (see Polygon.sdf).

    ``normals`` (E, 2) are the edges' outward unit normals; ``mask`` as in :func:`edge_field`.
    """
    N = len(q)
    d2, dx, dy, t, inside = edge_field(q, edges, mask)
    rows = np.arange(N)
    k = np.argmin(d2, axis=1)
    dist = np.sqrt(d2[rows, k])
    sign = np.where(inside, -1.0, 1.0)
    on = dist <= BOUNDARY_TOL
    h = np.where(on, 0.0, sign * dist)
    tk = t[rows, k]
    use_normal = on | ((tk > 0.0) & (tk < 1.0))
    scale = sign / np.where(use_normal, 1.0, dist)
    radial = np.column_stack((dx[rows, k] * scale, dy[rows, k] * scale))
    grad = np.where(use_normal[:, None], normals[k], radial)
    return h, grad


class PolygonBatch:
    """The fields of several polygons at once, each query point in its own polygon's field.

    ``PolygonBatch(polygons, owner).sdf(points)[i]`` equals
    ``polygons[owner[i]].sdf(points[i:i+1])``: one vectorised pass instead of a call per
    polygon (the exact CBF's robot-vertex rows use it). The edges of all polygons are
    stacked once; each point sees only its own polygon's edges.

    Parameters
    ----------
    polygons : sequence of Polygon
    owner : numpy.ndarray
        (N,) int, index into ``polygons`` of each query point (fixed for the batch).
    """

    def __init__(self, polygons: Sequence["Polygon"], owner: ArrayLike) -> None:
        self.polygons = list(polygons)
        self.owner = np.asarray(owner, dtype=int)
        self._edges = tuple(np.concatenate(parts) for parts in zip(*(poly._edges for poly in self.polygons)))
        self._normals = np.vstack([poly._normals for poly in self.polygons])
        edge_owner = np.concatenate([np.full(len(poly._normals), i) for i, poly in enumerate(self.polygons)])
        self._mask = self.owner[:, None] == edge_owner[None, :]

    def sdf(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances (N,) in metres and gradients (N, 2) of the N points, each in its polygon's frame."""
        q = as_points(points)
        if q.shape[0] != self.owner.shape[0]:
            raise ShapeError(f"PolygonBatch built for {self.owner.shape[0]} points, got {q.shape[0]}")
        return _polygon_field(q, self._edges, self._normals, self._mask)


def signed_distance_to_rings(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact signed distance (N,) from points to a polygonal region given by all its ring edges.

    The region may have several rings (holes, several components); the sign comes from an
    even-odd test over all of them, the value from the nearest edge.
    """
    if len(q) == 0:
        return np.zeros(0)
    d2, _, _, _, inside = edge_field(q, _edge_data(a, b))
    dist = np.sqrt(d2.min(axis=1))
    return np.where(inside, -dist, dist)


def _sample_ring(vertices: np.ndarray, M: int, mode: str) -> np.ndarray:
    """M points on the closed ring through (E, 2) CCW vertices; see Shape.sample_boundary."""
    a, b = ring_edges(vertices)
    e = b - a
    E = len(vertices)
    if mode == "per_edge":
        if M % E != 0:
            raise ShapeError(
                f"per_edge sampling needs M divisible by the number of edges: M = {M} "
                f"is not a multiple of {E} edges; use M = {E * max(1, round(M / E))} "
                "or mode='arc_length'"
            )
        n = M // E
        t = np.arange(n) / n
        return (a[:, None, :] + t[None, :, None] * e[:, None, :]).reshape(M, 2)
    lengths = np.hypot(e[:, 0], e[:, 1])
    cum = np.concatenate(([0.0], np.cumsum(lengths)))
    s = cum[-1] * np.arange(M) / M
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, E - 1)
    frac = (s - cum[k]) / lengths[k]
    return a[k] + frac[:, None] * e[k]


def _clean_ring(vertices: np.ndarray, sin_tol: float = 1e-9) -> np.ndarray:
    """Drop repeated vertices and vertices in the middle of a straight run of a closed ring."""
    v = np.asarray(vertices, dtype=float)
    scale = max(float(np.ptp(v, axis=0).max()), 1e-300)
    while len(v) > 3:
        prev = np.roll(v, 1, axis=0)
        e1 = v - prev
        len1 = np.hypot(e1[:, 0], e1[:, 1])
        dup = len1 <= 1e-12 * scale
        if dup.any():
            v = v[~dup]
            continue
        e2 = np.roll(v, -1, axis=0) - v
        len2 = np.hypot(e2[:, 0], e2[:, 1])
        cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        dot = e1[:, 0] * e2[:, 0] + e1[:, 1] * e2[:, 1]
        straight = (np.abs(cross) <= sin_tol * len1 * len2) & (dot > 0.0)
        if not straight.any():
            break
        # per pass, drop only the first vertex of each run of consecutive candidates, so
        # that a vertex is never judged against a neighbour dropped in the same pass
        idx = np.flatnonzero(straight)
        keep_run = np.zeros(len(v), dtype=bool)
        keep_run[idx[1:][np.diff(idx) == 1]] = True
        straight &= ~keep_run
        v = v[~straight]
    return v


def shapely_rings(geom: shapely.Geometry) -> list[np.ndarray]:
    """Every ring (exterior and holes) of a polygonal shapely geometry, as (K, 2) arrays."""
    rings: list[np.ndarray] = []
    for poly in shapely.get_parts(geom):
        if poly.geom_type != "Polygon" or poly.is_empty:
            continue
        for ring in (poly.exterior, *poly.interiors):
            rings.append(np.asarray(ring.coords)[:-1])
    return rings


# --------------------------------------------------------------------------------------
# shapes
# --------------------------------------------------------------------------------------


class Shape(abc.ABC):
    """A planar shape in its own (body) frame, with its signed distance field.

    Subclasses: :class:`Circle`, :class:`Rectangle`, :class:`Polygon`, :class:`Union`.
    All lengths are metres. Instances are immutable.
    """

    _shapely_cache: shapely.Geometry | None = None

    @abc.abstractmethod
    def sdf(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance field (RC-ESDF) and its gradient at body-frame points.

        Parameters
        ----------
        points : array_like, shape (N, 2)
            Points ``q_b`` in the shape's frame, metres. N may be 0.

        Returns
        -------
        h : numpy.ndarray, shape (N,)
            Signed distance to the boundary, metres: negative inside, 0 on, positive
            outside.
        grad : numpy.ndarray, shape (N, 2)
            ``dh/dq_b`` (a unit vector where ``h`` is differentiable).

        Raises
        ------
        ShapeError
            If ``points`` is not an (N, 2) array of finite numbers.
        """

    @abc.abstractmethod
    def sample_boundary(self, M: int, mode: str = "arc_length") -> np.ndarray:
        """Collision points on the boundary (Fig. 1 of the paper).

        Parameters
        ----------
        M : int
            Number of points, >= 3.
        mode : {"arc_length", "per_edge"}
            ``"arc_length"``: M points evenly spaced by arc length along the boundary,
            counter-clockwise, starting at vertex 0. ``"per_edge"``: ``M / E`` points
            evenly spaced on each of the E edges, starting at the edge's first vertex
            (each corner appears once); M must be a multiple of E.

        Returns
        -------
        numpy.ndarray, shape (M, 2)
            Body-frame points, metres.

        Raises
        ------
        ShapeError
            If M is not an integer >= 3, the mode is unknown, or (per_edge) M is not a
            multiple of the number of edges or the shape has no edges.
        """

    @abc.abstractmethod
    def outline(self, resolution: int = 128) -> np.ndarray:
        """Counter-clockwise boundary vertices, for plotting (not closed: last != first).

        Parameters
        ----------
        resolution : int
            Number of vertices of a circle's outline (>= 3); ignored by polygonal shapes.

        Returns
        -------
        numpy.ndarray, shape (K, 2)
            Body-frame vertices, metres.
        """

    @abc.abstractmethod
    def transformed(self, p: ArrayLike, theta: float) -> Shape:
        """The shape placed in the world: every point maps to ``v_w = p + R(theta) v_b``.

        Parameters
        ----------
        p : array_like, shape (2,)
            Position of the body origin in the world, metres.
        theta : float
            Heading, radians.

        Returns
        -------
        Shape
            Circle -> Circle; Rectangle -> Rectangle if ``theta == 0`` exactly, else
            Polygon; Polygon -> Polygon; Union -> Union of the transformed parts.

        Raises
        ------
        ShapeError
            If ``p`` is not a finite pair or ``theta`` is not finite.
        """

    @abc.abstractmethod
    def _build_shapely(self) -> shapely.Geometry: ...

    def to_shapely(self) -> shapely.Geometry:
        """The shape as a shapely geometry (cached), for plotting and intersection tests.

        A circle is approximated by ``Point(c).buffer(r, quad_segs=64)``; polygonal shapes
        are exact.

        Returns
        -------
        shapely.Geometry
            A ``Polygon`` (or a ``MultiPolygon`` for a disconnected :class:`Union`).
        """
        if self._shapely_cache is None:
            self._shapely_cache = self._build_shapely()
        return self._shapely_cache

    @property
    @abc.abstractmethod
    def vertices(self) -> np.ndarray:
        """Vertices, shape (V, 2), metres, read-only (CCW for a single polygonal shape)."""

    @property
    @abc.abstractmethod
    def area(self) -> float:
        """Area, m^2."""

    @property
    @abc.abstractmethod
    def bounds(self) -> tuple[float, float, float, float]:
        """Axis-aligned bounding box ``(xmin, ymin, xmax, ymax)`` in the shape's frame, metres."""


def _check_pose(p: ArrayLike, theta: float) -> tuple[np.ndarray, float]:
    pv = _as_vector2(p, "p")
    try:
        th = float(theta)
    except (TypeError, ValueError):
        raise ShapeError(f"theta must be a finite angle in radians, got {theta!r}") from None
    if not math.isfinite(th):
        raise ShapeError(f"theta must be a finite angle in radians, got {theta!r}")
    return pv, th


class Circle(Shape):
    """A disc of radius ``r`` centred at ``c`` (eq. 21 of the paper).

    Parameters
    ----------
    radius : float
        Radius ``r``, metres, finite and > 0.
    center : array_like, shape (2,)
        Centre ``c`` in the shape's frame, metres.

    Raises
    ------
    ShapeError
        If the radius is not a positive finite number or the centre is not a finite pair.
    """

    def __init__(self, radius: float, center: ArrayLike = (0.0, 0.0)) -> None:
        self._radius = positive(radius, "radius")
        self._center = _readonly(_as_vector2(center, "center"))

    @property
    def radius(self) -> float:
        """Radius ``r``, metres."""
        return self._radius

    @property
    def center(self) -> np.ndarray:
        """Centre ``c``, shape (2,), metres (read-only)."""
        return self._center

    def __repr__(self) -> str:
        return f"Circle(radius={self._radius!r}, center={tuple(self._center.tolist())!r})"

    def sdf(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance ``h = |q - c| - r`` and its gradient ``(q - c) / |q - c|``.

        At ``q == c`` exactly, where the gradient is undefined, ``grad = (1, 0)``.

        Parameters
        ----------
        points : array_like, shape (N, 2)
            Body-frame points, metres.

        Returns
        -------
        h : numpy.ndarray, shape (N,)
            Signed distance, metres (negative inside).
        grad : numpy.ndarray, shape (N, 2)
            ``dh/dq_b``, unit vectors.

        Raises
        ------
        ShapeError
            If ``points`` is not an (N, 2) array of finite numbers.
        """
        q = as_points(points)
        r = q - self._center
        n = np.hypot(r[:, 0], r[:, 1])
        at_centre = n == 0.0
        grad = r / np.where(at_centre, 1.0, n)[:, None]
        grad[at_centre] = (1.0, 0.0)
        return n - self._radius, grad

    def sample_boundary(self, M: int, mode: str = "arc_length") -> np.ndarray:
        """``M`` points ``c + r (cos a_k, sin a_k)`` at angles ``a_k = 2 pi k / M``.

        Parameters
        ----------
        M : int
            Number of points, >= 3.
        mode : {"arc_length"}
            Only ``"arc_length"``: a circle has no edges, so ``"per_edge"`` is an error.

        Returns
        -------
        numpy.ndarray, shape (M, 2)
            Body-frame points, metres, counter-clockwise from angle 0.

        Raises
        ------
        ShapeError
            If M is not an integer >= 3 or the mode is not ``"arc_length"``.
        """
        M = _check_count(M)
        if _check_mode(mode) == "per_edge":
            raise ShapeError("a Circle has no edges: per_edge sampling is undefined; use mode='arc_length'")
        return self._ring(M)

    def _ring(self, K: int) -> np.ndarray:
        a = 2.0 * np.pi * np.arange(K) / K
        return self._center + self._radius * directions(a)

    def outline(self, resolution: int = 128) -> np.ndarray:
        """``resolution`` points on the circle, counter-clockwise from angle 0.

        Parameters
        ----------
        resolution : int
            Number of vertices, >= 3.

        Returns
        -------
        numpy.ndarray, shape (resolution, 2)
            Body-frame vertices, metres.

        Raises
        ------
        ShapeError
            If resolution is not an integer >= 3.
        """
        return self._ring(_check_count(resolution, "resolution"))

    def transformed(self, p: ArrayLike, theta: float) -> Circle:
        """The circle placed in the world: centre ``p + R(theta) c``, same radius.

        Parameters
        ----------
        p : array_like, shape (2,)
            Position of the body origin in the world, metres.
        theta : float
            Heading, radians.

        Returns
        -------
        Circle
            The placed circle.

        Raises
        ------
        ShapeError
            If ``p`` is not a finite pair or ``theta`` is not finite.
        """
        pv, th = _check_pose(p, theta)
        return Circle(self._radius, pv + rotation(th) @ self._center)

    def _build_shapely(self) -> shapely.Geometry:
        return shapely.Point(self._center).buffer(self._radius, quad_segs=64)

    @property
    def vertices(self) -> np.ndarray:
        """A circle has no vertices: an empty array of shape (0, 2)."""
        return np.zeros((0, 2))

    @property
    def area(self) -> float:
        """Area ``pi r^2``, m^2."""
        return math.pi * self._radius**2

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(cx - r, cy - r, cx + r, cy + r)``, metres."""
        cx, cy = self._center
        r = self._radius
        return (float(cx - r), float(cy - r), float(cx + r), float(cy + r))


class Rectangle(Shape):
    """An axis-aligned rectangle (in its own frame): ``|q_x - c_x| <= l_r, |q_y - c_y| <= w_r``.

    Parameters
    ----------
    half_length : float
        Half size ``l_r`` along the frame's x axis, metres, > 0.
    half_width : float
        Half size ``w_r`` along the frame's y axis, metres, > 0 (the paper's "half weight").
    center : array_like, shape (2,)
        Centre ``c``, metres.

    Raises
    ------
    ShapeError
        If a half size is not a positive finite number or the centre is not a finite pair.
    """

    def __init__(self, half_length: float, half_width: float, center: ArrayLike = (0.0, 0.0)) -> None:
        self._half = _readonly(
            [positive(half_length, "half_length"), positive(half_width, "half_width")]
        )
        self._center = _readonly(_as_vector2(center, "center"))
        l, w = self._half
        self._vertices = _readonly(self._center + np.array([[-l, -w], [l, -w], [l, w], [-l, w]]))

    @classmethod
    def from_bounds(cls, xmin: float, ymin: float, xmax: float, ymax: float) -> Rectangle:
        """The rectangle ``[xmin, xmax] x [ymin, ymax]``.

        Parameters
        ----------
        xmin, ymin, xmax, ymax : float
            Bounds, metres; ``xmax > xmin`` and ``ymax > ymin``.

        Returns
        -------
        Rectangle
            Its :attr:`vertices` and :attr:`bounds` are exactly the given bounds (the
            centre and half sizes are rounded to the nearest float).

        Raises
        ------
        ShapeError
            If the bounds are not finite or the rectangle is empty.
        """
        b = np.array([xmin, ymin, xmax, ymax], dtype=float)
        if not np.isfinite(b).all():
            raise ShapeError(f"rectangle bounds must be finite, got {tuple(b.tolist())}")
        if not (b[2] > b[0] and b[3] > b[1]):
            raise ShapeError(
                f"empty rectangle bounds (xmin, ymin, xmax, ymax) = {tuple(b.tolist())}: "
                "need xmax > xmin and ymax > ymin"
            )
        rect = cls(0.5 * (b[2] - b[0]), 0.5 * (b[3] - b[1]), (0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])))
        # keep the corners exactly as given (c +- half may differ from them by an ulp)
        rect._vertices = _readonly([[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]])
        return rect

    @property
    def half_length(self) -> float:
        """Half size ``l_r`` along x, metres."""
        return float(self._half[0])

    @property
    def half_width(self) -> float:
        """Half size ``w_r`` along y, metres."""
        return float(self._half[1])

    @property
    def center(self) -> np.ndarray:
        """Centre ``c``, shape (2,), metres (read-only)."""
        return self._center

    def __repr__(self) -> str:
        return (
            f"Rectangle(half_length={self.half_length!r}, half_width={self.half_width!r}, "
            f"center={tuple(self._center.tolist())!r})"
        )

    def sdf(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Closed-form signed distance and gradient (eq. 22 with errata 4 and 5).

        With ``d = |q - c| - (l_r, w_r)`` (componentwise) and ``s = sign(q - c)``
        (``sign(0) = +1``):

        * outside (``dx > 0`` or ``dy > 0``): ``h = sqrt(max(dx,0)^2 + max(dy,0)^2)``,
          ``grad = s * max(d, 0) / h`` (unit vector from the closest boundary point);
        * inside or on the boundary: ``h = max(dx, dy) <= 0`` and ``grad = s`` along the
          axis of the max (outward normal of the nearest edge). On the medial axis
          (``dx == dy``), where the gradient is undefined, the tie goes to x.

        Parameters
        ----------
        points : array_like, shape (N, 2)
            Body-frame points, metres.

        Returns
        -------
        h : numpy.ndarray, shape (N,)
            Signed distance, metres (negative inside).
        grad : numpy.ndarray, shape (N, 2)
            ``dh/dq_b``, unit vectors.

        Raises
        ------
        ShapeError
            If ``points`` is not an (N, 2) array of finite numbers.
        """
        h, grad = rectangles_sdf(as_points(points), self._center[None, :], self._half[None, :])
        return h[0], grad[0]

    def sample_boundary(self, M: int, mode: str = "arc_length") -> np.ndarray:
        """Collision points on the rectangle, CCW from the corner ``c - (l_r, w_r)``.

        See :meth:`Shape.sample_boundary`. With ``"arc_length"`` a 2 x 1 rectangle and
        ``M = 24`` has its 4 corners among the samples; ``"per_edge"`` with ``M = 20``
        gives 5 points per edge, corners included once (the authors' configuration).

        Parameters
        ----------
        M : int
            Number of points, >= 3 (a multiple of 4 for ``"per_edge"``).
        mode : {"arc_length", "per_edge"}

        Returns
        -------
        numpy.ndarray, shape (M, 2)
            Body-frame points, metres.

        Raises
        ------
        ShapeError
            If M is not an integer >= 3, the mode is unknown, or (per_edge) 4 does not
            divide M.
        """
        return _sample_ring(self._vertices, _check_count(M), _check_mode(mode))

    def outline(self, resolution: int = 128) -> np.ndarray:
        """The 4 corners, CCW from the corner ``c - (l_r, w_r)`` (a copy of :attr:`vertices`).

        Parameters
        ----------
        resolution : int
            Ignored (a polygonal shape's outline is its vertices).

        Returns
        -------
        numpy.ndarray, shape (4, 2)
            Body-frame vertices, metres, counter-clockwise, not closed.
        """
        return self._vertices.copy()

    def transformed(self, p: ArrayLike, theta: float) -> Rectangle | Polygon:
        """The rectangle placed in the world: ``v_w = p + R(theta) v_b``.

        Parameters
        ----------
        p : array_like, shape (2,)
            Position of the body origin in the world, metres.
        theta : float
            Heading, radians.

        Returns
        -------
        Rectangle or Polygon
            A Rectangle centred at ``p + c`` if ``theta == 0`` exactly, else the rotated
            rectangle as a Polygon (CCW from the image of the corner ``c - (l_r, w_r)``).

        Raises
        ------
        ShapeError
            If ``p`` is not a finite pair or ``theta`` is not finite.
        """
        pv, th = _check_pose(p, theta)
        if th == 0.0:
            return Rectangle(self.half_length, self.half_width, pv + self._center)
        return Polygon._trusted(body_to_world(self._vertices, pv, th))

    def _build_shapely(self) -> shapely.Geometry:
        return shapely.Polygon(self._vertices)

    @property
    def vertices(self) -> np.ndarray:
        """The 4 corners, shape (4, 2), CCW from ``c - (l_r, w_r)`` (read-only)."""
        return self._vertices

    @property
    def area(self) -> float:
        """Area ``4 l_r w_r``, m^2."""
        return float(4.0 * self._half[0] * self._half[1])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(cx - l_r, cy - w_r, cx + l_r, cy + w_r)``, metres (from_bounds: as given)."""
        v = self._vertices
        return (float(v[0, 0]), float(v[0, 1]), float(v[2, 0]), float(v[2, 1]))


class Polygon(Shape):
    """A simple polygon (convex or not) given by its vertices in counter-clockwise order.

    Parameters
    ----------
    vertices : array_like, shape (V, 2)
        V >= 3 vertices in CCW order, metres; the polygon closes by itself (do not repeat
        the first vertex at the end).

    Raises
    ------
    ShapeError
        If the array is not (V, 2), has fewer than 3 vertices or non-finite values, has
        a zero-length edge (repeated consecutive vertices, including last == first),
        all vertices are collinear (zero area), the polygon is not simple (two edges
        cross, touch or overlap) or the vertices are in clockwise order. The message
        names the offending vertices or edges and how to fix it.

    Notes
    -----
    Edge ``i`` runs from vertex ``i`` to vertex ``(i + 1) % V``. Validation tolerances are
    relative to the polygon's size (1e-12). Polygons with more than 64 vertices are checked
    for simplicity by shapely first; the vectorised pairwise edge test, which names the
    offending edges, runs only when that check fails (and always for smaller polygons).
    """

    def __init__(self, vertices: ArrayLike) -> None:
        self._set(_validated_polygon(vertices))

    @classmethod
    def _trusted(cls, vertices: np.ndarray) -> Polygon:
        """Build without validation, for vertices known to be valid (rigid motions of one)."""
        self = cls.__new__(cls)
        self._set(vertices)
        return self

    def _set(self, vertices: np.ndarray) -> None:
        self._vertices = _readonly(vertices)
        a, b = ring_edges(self._vertices)
        e = b - a
        self._edges = _edge_data(a, b)
        self._normals = np.column_stack((e[:, 1], -e[:, 0])) / np.hypot(e[:, 0], e[:, 1])[:, None]

    def __repr__(self) -> str:
        return f"Polygon({np.array2string(self._vertices, separator=', ', precision=6)})"

    def sdf(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Exact signed distance to the boundary and its gradient.

        ``|h|`` is the minimum over edges of the point-segment distance (vectorised over
        (N, E)); the sign comes from an even-odd crossing test (negative inside). Inside,
        ``h`` is minus the distance to the boundary, so it is exact on both sides.

        The gradient is the outward unit normal of the nearest edge when the closest
        point lies strictly inside that edge, and ``sign * (q - closest) / |q - closest|``
        when the closest point is a vertex. On the boundary (distance <= 1e-15 m) it is
        the outward normal of the nearest edge (at a vertex, of the first nearest edge).

        Parameters
        ----------
        points : array_like, shape (N, 2)
            Body-frame points, metres.

        Returns
        -------
        h : numpy.ndarray, shape (N,)
            Signed distance, metres (negative inside).
        grad : numpy.ndarray, shape (N, 2)
            ``dh/dq_b``, unit vectors.

        Raises
        ------
        ShapeError
            If ``points`` is not an (N, 2) array of finite numbers.
        """
        q = as_points(points)
        N = len(q)
        if N == 0:
            return np.zeros(0), np.zeros((0, 2))
        return _polygon_field(q, self._edges, self._normals)

    def sample_boundary(self, M: int, mode: str = "arc_length") -> np.ndarray:
        """Collision points on the boundary, CCW from vertex 0; see :meth:`Shape.sample_boundary`.

        Parameters
        ----------
        M : int
            Number of points, >= 3 (a multiple of the number of edges for ``"per_edge"``).
        mode : {"arc_length", "per_edge"}

        Returns
        -------
        numpy.ndarray, shape (M, 2)
            Body-frame points, metres.

        Raises
        ------
        ShapeError
            If M is not an integer >= 3, the mode is unknown, or (per_edge) the number
            of edges does not divide M.
        """
        return _sample_ring(self._vertices, _check_count(M), _check_mode(mode))

    def outline(self, resolution: int = 128) -> np.ndarray:
        """The vertices (a copy of :attr:`vertices`).

        Parameters
        ----------
        resolution : int
            Ignored (a polygonal shape's outline is its vertices).

        Returns
        -------
        numpy.ndarray, shape (V, 2)
            Body-frame vertices, metres, counter-clockwise, not closed.
        """
        return self._vertices.copy()

    def transformed(self, p: ArrayLike, theta: float) -> Polygon:
        """The polygon placed in the world: vertices ``p + R(theta) v``.

        Parameters
        ----------
        p : array_like, shape (2,)
            Position of the body origin in the world, metres.
        theta : float
            Heading, radians.

        Returns
        -------
        Polygon
            The placed polygon (still CCW and simple, so not re-validated).

        Raises
        ------
        ShapeError
            If ``p`` is not a finite pair or ``theta`` is not finite.
        """
        pv, th = _check_pose(p, theta)
        return Polygon._trusted(body_to_world(self._vertices, pv, th))

    def _build_shapely(self) -> shapely.Geometry:
        return shapely.Polygon(self._vertices)

    @property
    def vertices(self) -> np.ndarray:
        """Vertices, shape (V, 2), CCW, metres (read-only)."""
        return self._vertices

    @property
    def area(self) -> float:
        """Area by the shoelace formula, m^2 (> 0)."""
        return _signed_area(self._vertices)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the vertices, metres."""
        lo = self._vertices.min(axis=0)
        hi = self._vertices.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _signed_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.6g}" for x in v) + ")"


#: Vertex arrays (as bytes) that passed :func:`_validated_polygon`, most recent last: a run
#: builds the same robot polygon several times, and its checks take about 60 numpy calls.
_VALID_POLYGONS: dict[bytes, None] = {}
_VALID_POLYGONS_MAX = 256


def _validated_polygon(vertices: ArrayLike) -> np.ndarray:
    """Check that vertices form a simple CCW polygon; return them as a float (V, 2) array.

    A vertex array that passed before (the same numbers, bit for bit) is not checked again.
    """
    v = _vertex_array(vertices)
    key = v.tobytes()
    if key in _VALID_POLYGONS:
        return v
    scale = float(np.ptp(v, axis=0).max())
    a, b = ring_edges(v)
    e = b - a
    _check_edges_and_collinearity(v, e, scale)
    _check_simple(v, a, b, e, scale)
    _check_orientation(v, scale)
    if len(_VALID_POLYGONS) >= _VALID_POLYGONS_MAX:
        del _VALID_POLYGONS[next(iter(_VALID_POLYGONS))]
    _VALID_POLYGONS[key] = None
    return v


def _vertex_array(vertices: ArrayLike) -> np.ndarray:
    """(V, 2) float array of V >= 3 finite vertices, or ShapeError naming what is wrong."""
    try:
        v = np.array(vertices, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"polygon vertices must be an array of numbers of shape (V, 2): {exc}") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise ShapeError(
            f"polygon vertices must have shape (V, 2), got shape {v.shape}; "
            "give one (x, y) pair per vertex"
        )
    if len(v) < 3:
        raise ShapeError(f"a polygon needs at least 3 vertices, got {len(v)}")
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if len(bad):
        raise ShapeError(
            f"polygon vertices must be finite: vertices {bad.tolist()} contain NaN or inf"
        )
    return v


def _check_edges_and_collinearity(v: np.ndarray, e: np.ndarray, scale: float) -> None:
    """ShapeError on a zero-length edge (repeated vertices) or when all vertices are collinear."""
    V = len(v)
    lengths = np.hypot(e[:, 0], e[:, 1])
    zero = np.flatnonzero(lengths <= 1e-12 * scale)
    if len(zero):
        i = int(zero[0])
        j = (i + 1) % V
        hint = (
            "do not close the polygon: drop the last vertex, which repeats the first"
            if j == 0
            else "remove the repeated vertex"
        )
        raise ShapeError(
            f"polygon has a zero-length edge: vertices {i} {_fmt(v[i])} and {j} {_fmt(v[j])} "
            f"are repeated consecutive vertices; {hint}"
        )
    d = v - v[0]
    far = int(np.argmax(np.hypot(d[:, 0], d[:, 1])))
    cross = d[:, 0] * d[far, 1] - d[:, 1] * d[far, 0]
    if np.all(np.abs(cross) <= 1e-12 * scale * scale):
        raise ShapeError(
            f"degenerate polygon: all {V} vertices are collinear (zero area); "
            "a polygon needs at least three non-collinear vertices"
        )


def _check_orientation(v: np.ndarray, scale: float) -> None:
    """ShapeError unless the signed area is clearly positive (counter-clockwise vertices)."""
    area = _signed_area(v)
    if abs(area) <= 1e-12 * scale * scale:
        raise ShapeError(f"degenerate polygon: zero area ({area:.3g} m^2)")
    if area < 0:
        raise ShapeError(
            "polygon vertices are in clockwise order (signed area "
            f"{area:.6g} m^2 < 0); reverse the vertex order (vertices[::-1]) to make it "
            "counter-clockwise"
        )


def _check_simple(v: np.ndarray, a: np.ndarray, b: np.ndarray, e: np.ndarray, scale: float) -> None:
    """Raise ShapeError if two edges of the ring intersect, touch or overlap (non-simple)."""
    V = len(v)
    eps = 1e-12 * scale * scale  # tolerance on cross products (m^2)
    # adjacent edges i, i+1 overlap if they are collinear and the boundary doubles back
    e2 = np.roll(e, -1, axis=0)
    cross_adj = e[:, 0] * e2[:, 1] - e[:, 1] * e2[:, 0]
    dot_adj = e[:, 0] * e2[:, 0] + e[:, 1] * e2[:, 1]
    back = np.flatnonzero((np.abs(cross_adj) <= eps) & (dot_adj < 0))
    if len(back):
        i = int(back[0])
        j = (i + 1) % V
        raise ShapeError(
            f"polygon is not simple (self-intersecting): edges {i} and {j} overlap, the "
            f"boundary doubles back at vertex {j} {_fmt(v[j])}; remove the spike or "
            "reorder the vertices so that the boundary does not cross or touch itself"
        )
    if V < 4:
        return
    if V > _PAIR_CHECK_MAX and shapely.LinearRing(v).is_simple:
        return  # long rings: GEOS's O(V log V) test; the pairwise test only names the edges
    i_all, j_all = np.triu_indices(V, k=2)
    keep = ~((i_all == 0) & (j_all == V - 1))  # edges 0 and V-1 are adjacent
    i_all, j_all = i_all[keep], j_all[keep]
    for start in range(0, len(i_all), _PAIR_CHUNK):  # bounded memory for long rings
        _check_edge_pairs(v, a, b, i_all[start : start + _PAIR_CHUNK], j_all[start : start + _PAIR_CHUNK], scale)


def _check_edge_pairs(
    v: np.ndarray, a: np.ndarray, b: np.ndarray, i_idx: np.ndarray, j_idx: np.ndarray, scale: float
) -> None:
    """Raise ShapeError if one of the edge pairs (i_idx[k], j_idx[k]) intersects or touches."""
    V = len(v)
    eps = 1e-12 * scale * scale
    p1, p2, p3, p4 = a[i_idx], b[i_idx], a[j_idx], b[j_idx]

    def orient(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        val = (p[:, 0] - o[:, 0]) * (q[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (q[:, 0] - o[:, 0])
        return np.where(np.abs(val) <= eps, 0.0, np.sign(val))

    def on_segment(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        # q (collinear with o-p) lies within the bounding box of segment o-p
        tol = 1e-12 * scale
        return (
            (np.minimum(o[:, 0], p[:, 0]) - tol <= q[:, 0])
            & (q[:, 0] <= np.maximum(o[:, 0], p[:, 0]) + tol)
            & (np.minimum(o[:, 1], p[:, 1]) - tol <= q[:, 1])
            & (q[:, 1] <= np.maximum(o[:, 1], p[:, 1]) + tol)
        )

    o1, o2 = orient(p1, p2, p3), orient(p1, p2, p4)
    o3, o4 = orient(p3, p4, p1), orient(p3, p4, p2)
    hit = ((o1 * o2 < 0) & (o3 * o4 < 0)) | (
        ((o1 == 0) & on_segment(p1, p2, p3))
        | ((o2 == 0) & on_segment(p1, p2, p4))
        | ((o3 == 0) & on_segment(p3, p4, p1))
        | ((o4 == 0) & on_segment(p3, p4, p2))
    )
    if hit.any():
        k = int(np.flatnonzero(hit)[0])
        i, j = int(i_idx[k]), int(j_idx[k])
        raise ShapeError(
            f"polygon is not simple (self-intersecting): edge {i} {_fmt(v[i])}->{_fmt(v[(i + 1) % V])} "
            f"and edge {j} {_fmt(v[j])}->{_fmt(v[(j + 1) % V])} intersect or touch; reorder the "
            "vertices so that the boundary does not cross or touch itself (a bow-tie has "
            "two vertices swapped), or split the shape into a Union of simple polygons"
        )


class Union(Shape):
    """Several shapes taken together (e.g. the paper's L as two rectangles).

    The field is ``h = min_i h_i`` over the parts, with the gradient of the part that
    attains the minimum (the first such part on ties). Outside the union this is the
    exact signed distance; inside, where parts overlap, it is only a bound:
    ``h_exact <= h <= 0`` (its magnitude under-estimates the depth, erratum 6). Only its
    sign matters for safety.

    Parameters
    ----------
    parts : sequence of Shape
        At least one shape, all in the same frame.

    Raises
    ------
    ShapeError
        If ``parts`` is empty or contains something that is not a Shape.
    """

    def __init__(self, parts: Sequence[Shape]) -> None:
        parts = tuple(parts)
        if not parts:
            raise ShapeError("a Union needs at least one part, got none")
        for i, part in enumerate(parts):
            if not isinstance(part, Shape):
                raise ShapeError(f"Union part {i} is not a Shape: {part!r}")
        self._parts = parts
        self._rects: tuple[np.ndarray, np.ndarray] | None = None
        if all(isinstance(part, Rectangle) for part in parts):  # batched fast path
            self._rects = (
                np.array([part.center for part in parts]),  # type: ignore[attr-defined]
                np.array([(part.half_length, part.half_width) for part in parts]),  # type: ignore[attr-defined]
            )

    @property
    def parts(self) -> tuple[Shape, ...]:
        """The parts, in the order given."""
        return self._parts

    def __repr__(self) -> str:
        return f"Union([{', '.join(repr(p) for p in self._parts)}])"

    def sdf(self, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``h = min_i h_i(q)`` and the gradient of the minimising part.

        Exact signed distance outside the union; inside, a bound
        ``h_exact <= h <= 0`` (erratum 6 of the paper).

        Parameters
        ----------
        points : array_like, shape (N, 2)
            Body-frame points, metres.

        Returns
        -------
        h : numpy.ndarray, shape (N,)
            Field value, metres (negative inside).
        grad : numpy.ndarray, shape (N, 2)
            ``dh/dq_b`` of the minimising part (first part on ties).

        Raises
        ------
        ShapeError
            If ``points`` is not an (N, 2) array of finite numbers.
        """
        q = as_points(points)
        if len(self._parts) == 1:
            return self._parts[0].sdf(q)
        if self._rects is not None:
            H, G = rectangles_sdf(q, *self._rects)
        else:
            hs, gs = zip(*(part.sdf(q) for part in self._parts))
            H, G = np.stack(hs), np.stack(gs)
        if H.shape[0] == 2:  # the paper's L: a cheaper select than argmin + fancy indexing
            second = H[1] < H[0]
            return np.where(second, H[1], H[0]), np.where(second[:, None], G[1], G[0])
        k = np.argmin(H, axis=0)
        rows = np.arange(len(q))
        return H[k, rows], G[k, rows]

    def _outline_polygon(self) -> Polygon:
        geom = self.to_shapely()
        if geom.geom_type != "Polygon":
            raise ShapeError(
                f"the Union's parts do not form one connected region ({geom.geom_type} with "
                f"{shapely.get_num_geometries(geom)} pieces): its outline is undefined"
            )
        ring = np.asarray(shapely.geometry.polygon.orient(geom, 1.0).exterior.coords)[:-1]
        ring = _clean_ring(ring)
        start = np.lexsort((ring[:, 0], ring[:, 1]))[0]  # lowest, then leftmost vertex
        return Polygon(np.roll(ring, -start, axis=0))

    def sample_boundary(self, M: int, mode: str = "arc_length") -> np.ndarray:
        """Collision points on the union's outline (see :meth:`outline`).

        The outline is treated as a Polygon; see :meth:`Shape.sample_boundary` (``"per_edge"``
        counts the outline's edges). Holes of the union are not sampled.

        Parameters
        ----------
        M : int
            Number of points, >= 3.
        mode : {"arc_length", "per_edge"}

        Returns
        -------
        numpy.ndarray, shape (M, 2)
            Body-frame points, metres, CCW from the outline's vertex 0.

        Raises
        ------
        ShapeError
            As :meth:`Polygon.sample_boundary`, or if the parts are not connected.
        """
        M = _check_count(M)
        mode = _check_mode(mode)
        return self._outline_polygon().sample_boundary(M, mode)

    def outline(self, resolution: int = 128) -> np.ndarray:
        """Exterior of the union of the parts, CCW, from its lowest (then leftmost) vertex.

        Computed with shapely (circles approximated by 256-gons, so ``resolution`` is
        ignored); repeated vertices and vertices in the middle of straight edges are
        removed, and holes are ignored.

        Returns
        -------
        numpy.ndarray, shape (K, 2)
            Body-frame vertices, metres.

        Raises
        ------
        ShapeError
            If the parts do not form one connected region.
        """
        return self._outline_polygon().vertices.copy()

    def transformed(self, p: ArrayLike, theta: float) -> Union:
        """The Union of the parts, each placed with ``p + R(theta) v``.

        Parameters
        ----------
        p : array_like, shape (2,)
            Position of the body origin in the world, metres.
        theta : float
            Heading, radians.

        Returns
        -------
        Union
            The placed union (rectangles become polygons unless ``theta == 0``).

        Raises
        ------
        ShapeError
            If ``p`` is not a finite pair or ``theta`` is not finite.
        """
        pv, th = _check_pose(p, theta)
        return Union([part.transformed(pv, th) for part in self._parts])

    def _build_shapely(self) -> shapely.Geometry:
        return shapely.unary_union([part.to_shapely() for part in self._parts])

    @property
    def vertices(self) -> np.ndarray:
        """Vertices of every part concatenated in part order, shape (V, 2) (circles add none)."""
        return np.concatenate([part.vertices for part in self._parts], axis=0)

    @property
    def area(self) -> float:
        """Area of the union (overlaps counted once), m^2, via shapely (circles as 256-gons)."""
        return float(self.to_shapely().area)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Bounding box of all the parts, metres."""
        b = np.array([part.bounds for part in self._parts])
        return (float(b[:, 0].min()), float(b[:, 1].min()), float(b[:, 2].max()), float(b[:, 3].max()))


def paper_L(model: str = "union", reference: ArrayLike | None = None) -> Shape:
    """The paper's L-shaped robot, in its body frame.

    At the start pose the L has the vertices ``(0,0) (1.5,0) (1.5,0.8) (0.8,0.8)
    (0.8,1.5) (0,1.5)`` and is the union of ``[0,1.5] x [0,0.8]`` and
    ``[0,0.8] x [0,1.5]``. Its body frame has its origin at ``reference`` and the same
    axes (start heading 0).

    Parameters
    ----------
    model : {"union", "polygon"}
        ``"union"``: Union of the two Rectangles (the paper's construction); its field
        ``min(h_1, h_2)`` is the exact signed distance outside the L but only a bound
        inside (erratum 6; only its sign matters for safety). ``"polygon"``: the exact
        6-vertex Polygon, whose field is exact everywhere.
    reference : array_like, shape (2,), optional
        The robot's reference point ``p`` at the start pose, metres. Default: the mean
        of the six vertices, ``(0.76667, 0.76667)`` (the paper rounds it to 0.76).

    Returns
    -------
    Shape
        A :class:`Union` or a :class:`Polygon`, shifted by ``-reference``.

    Raises
    ------
    ShapeError
        If ``model`` is not "union" or "polygon", or ``reference`` is not a finite pair.
    """
    ref = PAPER_L_VERTICES.mean(axis=0) if reference is None else _as_vector2(reference, "reference")
    if model == "union":
        return Union(
            [
                Rectangle(0.75, 0.4, np.array([0.75, 0.4]) - ref),
                Rectangle(0.4, 0.75, np.array([0.4, 0.75]) - ref),
            ]
        )
    if model == "polygon":
        return Polygon(PAPER_L_VERTICES - ref)
    raise ShapeError(f"unknown L model {model!r}; use 'union' or 'polygon'")
