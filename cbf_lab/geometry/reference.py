"""Independent references for the RC-ESDF fields of :mod:`cbf_lab.geometry.shapes`.

- :func:`brute_force_sdf`: the signed distance of any shape by boundary sampling (no closed form
  of :mod:`cbf_lab.geometry.shapes` is used), to check a field of eqs. (21)-(22) against;
- :func:`rectangle_nonsmooth_distance`: the distance to the set where a rectangle's field is not
  differentiable (erratum 5: eq. (23)'s forward difference is only needed there).

shapely is imported on first use (:mod:`cbf_lab.lazy`), as in the other geometry modules.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cbf_lab.errors import ShapeError
from cbf_lab.geometry.shapes import Shape, as_points, positive
from cbf_lab.lazy import lazy_import

shapely = lazy_import("shapely")  # imported on first use, not by `import cbf_lab` (start-up time)

__all__ = ["brute_force_sdf", "rectangle_nonsmooth_distance"]

#: Query points compared with all boundary samples at once (bounds the (block, n_boundary) distance table).
BLOCK = 256


def brute_force_sdf(shape: Shape, points: ArrayLike, n_boundary: int = 60_000) -> np.ndarray:
    """Signed distance by brute force: the nearest of ``n_boundary`` boundary samples, GEOS's sign.

    Independent of the closed forms of :mod:`cbf_lab.geometry.shapes` (eqs. 21-22, corrected):
    the magnitude is the smallest distance to ``n_boundary`` points spread evenly (by arc length)
    along the shape's boundary, so it errs by at most half their spacing; the sign comes from
    shapely's point-in-polygon test (negative inside, the RC-ESDF's convention).

    Parameters
    ----------
    shape : cbf_lab.geometry.shapes.Shape
        Any shape whose region is one polygon without holes (a circle is its fine polygon,
        a union such as the paper's L its outline), body frame, metres.
    points : array_like, shape (N, 2)
        Query points in the same frame, metres; finite.
    n_boundary : int
        Number of boundary samples, >= 3; the error is at most half the perimeter over
        ``n_boundary``.

    Returns
    -------
    numpy.ndarray, shape (N,)
        Signed distance, metres (negative inside).

    Raises
    ------
    cbf_lab.errors.ShapeError
        If ``shape`` is not a Shape or its region is not one polygon without holes, ``points``
        is not (N, 2) or holds NaN or inf, or ``n_boundary`` is not an integer >= 3.
    """
    if not isinstance(shape, Shape):
        raise ShapeError(f"brute_force_sdf(): shape = {shape!r}: must be a cbf_lab.geometry.shapes.Shape")
    if isinstance(n_boundary, bool) or not isinstance(n_boundary, (int, np.integer)) or n_boundary < 3:
        raise ShapeError(f"brute_force_sdf(): n_boundary = {n_boundary!r}: must be an integer >= 3")
    q = as_points(points)
    geom = shape.to_shapely()
    if geom.geom_type != "Polygon" or len(geom.interiors):
        raise ShapeError(f"brute_force_sdf(): shape = {shape!r}: its region is a {geom.geom_type} "
                         f"with {len(getattr(geom, 'interiors', ()))} holes; one polygon without holes is needed")
    ring = np.asarray(geom.exterior.coords)
    seg = np.diff(ring, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    keep = lengths > 0.0  # a repeated vertex adds no boundary
    ring_start, seg, lengths = ring[:-1][keep], seg[keep], lengths[keep]
    cum = np.concatenate(([0.0], np.cumsum(lengths)))
    s = np.linspace(0.0, cum[-1], int(n_boundary), endpoint=False)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    samples = ring_start[k] + ((s - cum[k]) / lengths[k])[:, None] * seg[k]
    dist = np.empty(len(q))
    for start in range(0, len(q), BLOCK):  # blocks bound the memory; each block is one vectorised table
        block = q[start:start + BLOCK]
        d2 = ((block[:, None, :] - samples[None, :, :]) ** 2).sum(axis=2)
        dist[start:start + BLOCK] = np.sqrt(d2.min(axis=1))
    inside = shapely.contains_xy(geom, q[:, 0], q[:, 1])
    return np.where(inside, -dist, dist)


def _segment_distance(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) distance from points q (N, 2) to the nearest of the segments a[k]-b[k], (S, 2) each, metres."""
    e = b - a  # (S, 2)
    w = q[:, None, :] - a[None, :, :]  # (N, S, 2)
    len2 = (e * e).sum(axis=1)
    t = np.clip((w * e).sum(axis=2) / np.where(len2 > 0.0, len2, 1.0), 0.0, 1.0)  # a point-segment: t = 0
    d = w - t[..., None] * e
    return np.sqrt((d * d).sum(axis=2)).min(axis=1)


def rectangle_nonsmooth_distance(points: ArrayLike, half_length: float, half_width: float) -> np.ndarray:
    """Distance to the set where a centred rectangle's RC-ESDF (eq. 22, corrected) is not differentiable.

    That set (erratum 5: a closed-form gradient exists everywhere else, so eq. (23)'s forward
    difference is not needed) is the four corners and the medial axis inside the rectangle: for
    ``l_r >= w_r`` the four diagonals from the corners ``(+-l_r, +-w_r)`` to ``(+-(l_r - w_r), 0)``
    and the segment between those two points (a square's axis is its two diagonals; a tall
    rectangle's is the wide one's turned by 90 degrees).

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Body-frame points q_b, metres; finite.
    half_length, half_width : float
        ``l_r`` and ``w_r`` of eq. (22), metres, > 0.

    Returns
    -------
    numpy.ndarray, shape (N,)
        Distance to the non-smooth set, metres (0 on it).

    Raises
    ------
    cbf_lab.errors.ShapeError
        If ``points`` is not (N, 2) or holds NaN or inf, or a half size is not a positive finite number.
    """
    q = as_points(points)
    l, w = positive(half_length, "half_length"), positive(half_width, "half_width")
    if w > l:  # the axis of a tall rectangle is that of the wide one, turned by 90 degrees
        q, l, w = q[:, ::-1], w, l
    m = l - w
    corners = np.array([[l, w], [-l, w], [-l, -w], [l, -w]])
    ends = np.array([[m, 0.0], [-m, 0.0], [-m, 0.0], [m, 0.0]])
    a = np.vstack((corners, [[-m, 0.0]]))
    b = np.vstack((ends, [[m, 0.0]]))
    return _segment_distance(q, a, b)
