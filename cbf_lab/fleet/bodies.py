"""Robot bodies of a fleet as convex parts, placed in the world, and the kernels on them.

A fleet robot's body is a simple polygon in its own frame (reference point at the origin) and a
list of convex parts whose union is that polygon: the rectangles of the scene file's ``parts``,
or the polygon itself when it is convex, or its ear-clipping triangles otherwise. Every robot's
parts are padded to one array ``(P, E, 2)`` (a short part repeats its last vertex, a robot with
fewer parts repeats its first part), so that one vectorised pass serves every pair of robots.

Kernels (all vectorised over many queries at once, no per-pair Python loop):

- :func:`convex_field`: the exact signed distance of points to placed convex polygons, with its
  world gradient (outside: distance to the nearest edge point; inside: minus the distance to the
  nearest edge line, exact for a convex polygon);
- :func:`union_field`: the minimum over a robot's parts (the paper's union RC-ESDF, h = min_i h_i);
- :func:`convex_clearance`: the exact signed distance of two placed convex polygons (the
  separating-axis test for overlap depth, vertex-edge distances when apart), so that
  :func:`body_clearance` (the minimum over part pairs) is the exact distance of two disjoint
  bodies and is negative exactly when they overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbf_lab.geometry.frames import directions, rotate_each
from cbf_lab.geometry.shapes import Polygon, Rectangle, Shape, Union

__all__ = ["Body", "convex_parts", "place", "convex_field", "union_field", "convex_clearance", "body_clearance",
           "pad_bodies", "Padded"]


def _is_convex(v: np.ndarray) -> bool:
    e = np.roll(v, -1, axis=0) - v
    cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
    return bool((cross >= -1e-12 * float(np.abs(v).max() + 1.0) ** 2).all())


def _ear_clip(v: np.ndarray) -> list[np.ndarray]:
    """Triangles (each (3, 2), CCW) of a simple CCW polygon by ear clipping (O(V^3); V is small)."""
    idx = list(range(len(v)))
    out = []
    guard = 0
    while len(idx) > 3 and guard < 10 * len(v) ** 2:
        guard += 1
        for k in range(len(idx)):
            a, b, c = idx[k - 1], idx[k], idx[(k + 1) % len(idx)]
            pa, pb, pc = v[a], v[b], v[c]
            cross = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0])
            if cross <= 0:
                continue
            others = [v[j] for j in idx if j not in (a, b, c)]
            inside = False
            for q in others:
                d1 = (pb[0] - pa[0]) * (q[1] - pa[1]) - (pb[1] - pa[1]) * (q[0] - pa[0])
                d2 = (pc[0] - pb[0]) * (q[1] - pb[1]) - (pc[1] - pb[1]) * (q[0] - pb[0])
                d3 = (pa[0] - pc[0]) * (q[1] - pc[1]) - (pa[1] - pc[1]) * (q[0] - pc[0])
                if d1 >= 0 and d2 >= 0 and d3 >= 0:
                    inside = True
                    break
            if not inside:
                out.append(np.array([pa, pb, pc]))
                del idx[k]
                break
    out.append(v[idx])
    return out


def convex_parts(vertices: np.ndarray, parts: np.ndarray | None = None) -> list[np.ndarray]:
    """The convex parts of a body: its rectangles, the polygon itself if convex, else ear-clipped triangles.

    Parameters
    ----------
    vertices : numpy.ndarray
        (V, 2) simple CCW polygon in the body frame, metres.
    parts : numpy.ndarray or None
        (B, 4) rectangles ``[xmin, ymin, xmax, ymax]`` in the same frame (their union is the polygon).

    Returns
    -------
    list of numpy.ndarray
        Each (E_k, 2), a CCW convex polygon.
    """
    if parts is not None and len(parts):
        return [np.array([[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]], dtype=float) for b in parts]
    v = np.asarray(vertices, dtype=float)
    return [v.copy()] if _is_convex(v) else _ear_clip(v)


@dataclass(frozen=True)
class Body:
    """One robot's body in its frame.

    Attributes
    ----------
    vertices : numpy.ndarray
        (V, 2) the simple CCW polygon, metres (reference point at the origin).
    parts : tuple of numpy.ndarray
        Convex CCW parts (each (E_k, 2)) whose union is the polygon.
    boxes : numpy.ndarray
        (B, 4) the scene's rectangles (empty when the polygon was split by :func:`convex_parts`).
    radius : float
        Circumscribed radius about the reference point: the largest vertex distance, metres.
    """

    vertices: np.ndarray
    parts: tuple[np.ndarray, ...]
    boxes: np.ndarray
    radius: float

    @classmethod
    def of(cls, vertices: np.ndarray, boxes: np.ndarray | None = None) -> "Body":
        """The body of a polygon (and its optional rectangles)."""
        v = np.asarray(vertices, dtype=float)
        b = np.zeros((0, 4)) if boxes is None else np.asarray(boxes, dtype=float).reshape(-1, 4)
        parts = tuple(convex_parts(v, b))
        return cls(v, parts, b, float(np.hypot(v[:, 0], v[:, 1]).max()))

    def shape(self) -> Shape:
        """The body as a cbf_lab Shape: a Union of axis-aligned Rectangles when it has boxes, else its Polygon."""
        if len(self.boxes):
            return Union([Rectangle((b[2] - b[0]) / 2, (b[3] - b[1]) / 2, np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]))
                          for b in self.boxes])
        return Polygon(self.vertices)

    def polygon(self) -> Polygon:
        """The exact polygon as a Shape."""
        return Polygon(self.vertices)

    def points(self) -> np.ndarray:
        """(Q, 2) every distinct vertex of the parts: the points of the exact pairwise rows."""
        pts = np.vstack(self.parts)
        _, first = np.unique(np.round(pts, 12), axis=0, return_index=True)
        return pts[np.sort(first)]


@dataclass(frozen=True)
class Padded:
    """Every robot's parts and points in one padded array.

    Attributes
    ----------
    parts : numpy.ndarray
        (N, P, E, 2) part vertices in each body frame (padding repeats a part's last vertex or the first part).
    points : numpy.ndarray
        (N, Q, 2) query points (padding repeats the first point).
    n_points : numpy.ndarray
        (N,) how many of the Q points are real.
    """

    parts: np.ndarray
    parts_valid: np.ndarray
    points: np.ndarray
    n_points: np.ndarray

    @property
    def point_valid(self) -> np.ndarray:
        """(N, Q) True for a real point."""
        return np.arange(self.points.shape[1])[None, :] < self.n_points[:, None]


def pad_bodies(bodies: list[Body], points: list[np.ndarray]) -> Padded:
    """Pad every body's parts to (P, E) and the given point sets to Q (see :class:`Padded`)."""
    N = len(bodies)
    P = max(len(b.parts) for b in bodies)
    E = max(len(p) for b in bodies for p in b.parts)
    Q = max(len(p) for p in points)
    parts = np.empty((N, P, E, 2))
    valid = np.zeros((N, P), dtype=bool)
    pts = np.empty((N, Q, 2))
    for n, body in enumerate(bodies):
        for k in range(P):
            part = body.parts[k] if k < len(body.parts) else body.parts[0]
            parts[n, k, :len(part)] = part
            parts[n, k, len(part):] = part[-1]
            valid[n, k] = k < len(body.parts)
        pts[n, :len(points[n])] = points[n]
        pts[n, len(points[n]):] = points[n][0]
    return Padded(parts, valid, pts, np.array([len(p) for p in points]))


def place(local: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Body-frame points of each robot placed at its pose.

    Parameters
    ----------
    local : numpy.ndarray
        (N, ..., 2) points in each robot's frame, metres.
    poses : numpy.ndarray
        (N, 3) poses (x, y, theta).

    Returns
    -------
    numpy.ndarray
        (N, ..., 2) world points p + R(theta) q.
    """
    N = local.shape[0]
    cs = directions(poses[:, 2])
    per = int(np.prod(local.shape[1:-1], dtype=int))
    flat = local.reshape(N * per, 2)
    c = np.repeat(cs[:, 0], per)
    s = np.repeat(cs[:, 1], per)
    out = rotate_each(flat, c, s).reshape(local.shape)
    return out + poses[:, None, :2].reshape((N,) + (1,) * (local.ndim - 2) + (2,))


def _edges(poly: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Start points a (..., E, 2), edge vectors e, squared lengths (..., E) and unit outward normals of CCW polygons."""
    a = poly
    e = np.roll(poly, -1, axis=-2) - poly
    len2 = e[..., 0] ** 2 + e[..., 1] ** 2
    inv = np.where(len2 > 0, 1.0 / np.sqrt(np.where(len2 > 0, len2, 1.0)), 0.0)
    n = np.stack((e[..., 1] * inv, -e[..., 0] * inv), axis=-1)
    return a, e, len2, n


def convex_field(q: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance of points to convex polygons (both in world coordinates), and its gradient.

    Parameters
    ----------
    q : numpy.ndarray
        (..., 2) query points, metres.
    poly : numpy.ndarray
        (..., E, 2) CCW convex polygons, one per point (broadcast with ``q``); a zero-length edge
        (padding) is ignored.

    Returns
    -------
    h : numpy.ndarray
        (...,) signed distance, metres: > 0 outside, < 0 inside (minus the distance to the boundary).
    g : numpy.ndarray
        (..., 2) dh/dq: the unit vector from the nearest boundary point outside, the nearest edge's
        outward normal inside.
    """
    a, e, len2, n = _edges(poly)
    d = q[..., None, :] - a                                  # (..., E, 2)
    side = d[..., 0] * n[..., 0] + d[..., 1] * n[..., 1]     # signed distance to each edge line
    side = np.where(len2 > 0, side, -np.inf)
    t = np.clip((d[..., 0] * e[..., 0] + d[..., 1] * e[..., 1]) / np.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    r = d - t[..., None] * e                                 # from the nearest point of each edge to q
    dist2 = np.where(len2 > 0, r[..., 0] ** 2 + r[..., 1] ** 2, np.inf)
    k_out = np.argmin(dist2, axis=-1)
    k_in = np.argmax(side, axis=-1)
    s_max = np.take_along_axis(side, k_in[..., None], axis=-1)[..., 0]
    outside = s_max > 0
    dist = np.sqrt(np.take_along_axis(dist2, k_out[..., None], axis=-1)[..., 0])
    r_best = np.take_along_axis(r, k_out[..., None, None], axis=-2)[..., 0, :]
    n_best = np.take_along_axis(n, k_in[..., None, None], axis=-2)[..., 0, :]
    safe = np.where(dist > 0, dist, 1.0)
    g = np.where(outside[..., None], r_best / safe[..., None], n_best)
    return np.where(outside, dist, s_max), g


def union_field(q: np.ndarray, parts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The union field h = min over parts of :func:`convex_field` (the paper's union RC-ESDF), with its gradient.

    Parameters
    ----------
    q : numpy.ndarray
        (..., 2) points, metres.
    parts : numpy.ndarray
        (..., P, E, 2) the convex parts of one body per point, placed in the world.

    Returns
    -------
    h, g : numpy.ndarray
        (...,) and (..., 2).
    """
    h, g = convex_field(q[..., None, :], parts)              # (..., P), (..., P, 2)
    k = np.argmin(h, axis=-1)
    return (np.take_along_axis(h, k[..., None], axis=-1)[..., 0],
            np.take_along_axis(g, k[..., None, None], axis=-2)[..., 0, :])


def convex_clearance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Exact signed distance of pairs of placed convex polygons.

    Parameters
    ----------
    A, B : numpy.ndarray
        (..., E, 2) CCW convex polygons in world coordinates (zero-length padding edges allowed).

    Returns
    -------
    numpy.ndarray
        (...,) metres: the distance when apart (the smallest vertex-edge distance, both ways); minus
        the penetration depth (the separating-axis overlap, the smallest over both polygons' edge
        normals) when they overlap.
    """
    def separation(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
        a, _, len2, n = _edges(P)                            # (..., E, 2)
        # (..., E_P, E_Q): offset of each vertex of Q along each edge normal of P
        s = ((Q[..., None, :, 0] - a[..., :, None, 0]) * n[..., :, None, 0]
             + (Q[..., None, :, 1] - a[..., :, None, 1]) * n[..., :, None, 1])
        best = np.min(s, axis=-1)
        return np.max(np.where(len2 > 0, best, -np.inf), axis=-1)

    sep = np.maximum(separation(A, B), separation(B, A))

    def vertex_edge(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
        a, e, len2, _ = _edges(P)
        d = Q[..., :, None, :] - a[..., None, :, :]          # (..., V_Q, E_P, 2)
        t = np.clip((d[..., 0] * e[..., None, :, 0] + d[..., 1] * e[..., None, :, 1])
                    / np.where(len2 > 0, len2, 1.0)[..., None, :], 0.0, 1.0)
        r = d - t[..., None] * e[..., None, :, :]
        dist2 = r[..., 0] ** 2 + r[..., 1] ** 2
        return np.min(dist2, axis=(-1, -2))

    apart = np.sqrt(np.minimum(vertex_edge(A, B), vertex_edge(B, A)))
    return np.where(sep > 0, apart, sep)


def body_clearance(parts_a: np.ndarray, parts_b: np.ndarray) -> np.ndarray:
    """Exact clearance of pairs of placed bodies: the minimum of :func:`convex_clearance` over part pairs.

    Parameters
    ----------
    parts_a, parts_b : numpy.ndarray
        (C, P, E, 2) the parts of the two bodies of each of C pairs, in world coordinates.

    Returns
    -------
    numpy.ndarray
        (C,) metres: the exact distance of disjoint bodies; negative exactly when they overlap.
    """
    A = parts_a[:, :, None]                                  # (C, P, 1, E, 2)
    B = parts_b[:, None, :]                                  # (C, 1, P, E, 2)
    A, B = np.broadcast_arrays(A, B)
    return convex_clearance(A, B).reshape(len(parts_a), -1).min(axis=1)
