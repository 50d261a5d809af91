"""Pairwise CBF terms between robots: h and its partials with respect to BOTH robots' poses.

Every row is a point of one robot (the *source*) measured in the field of another (the *target*):

    w = p_s + R(theta_s) b        (the point, b in the source's frame)
    h = F_t(w)                    (the target's union field, :func:`cbf_lab.fleet.bodies.union_field`,
                                   placed at the target's pose; g = dF_t/dw in world axes)

so that, with cross(r, g) = r_x g_y - r_y g_x,

    dh/dp_s = g,    dh/dtheta_s = cross(w - p_s, g)       (the point moves with the source)
    dh/dp_t = -g,   dh/dtheta_t = -cross(w - p_t, g)      (the field moves with the target)

Two kinds of rows use it:

- *exact*: every vertex of each robot's convex parts against every convex part of the other,
  both ways (one row per vertex and part: the signed distance to one convex polygon). For
  disjoint bodies the smallest h over these rows is the exact distance of the two bodies (the
  closest pair of two convex polygons always has a vertex), and it is the same set of rows for
  both robots: one symmetric barrier h_ij = h_ji, whose row gradients are the witness-point
  gradients. Each row is convex in the two robots' translations; a row per part (not the
  minimum over the parts) keeps that when the nearest part changes within a step;
- *sampled*: the paper's collision points, M points on the other robot's boundary in this
  robot's RC-ESDF. This h_ij is NOT h_ji (robot i's field at j's points is not j's field at i's),
  so a shared (reciprocal) constraint takes both: each robot enforces its halves of h_ij and of h_ji.

:func:`disc_terms` gives the baseline of the anchors: circumscribed discs, h = |p_i - p_j| - r_i - r_j.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbf_lab.fleet.bodies import convex_field, union_field
from cbf_lab.geometry.frames import cross2

__all__ = ["PairTerms", "field_terms", "exact_terms", "sampled_terms", "disc_terms", "concatenate_terms"]


@dataclass(frozen=True)
class PairTerms:
    """Rows between robots, each with the partials of h with respect to both robots' poses.

    Attributes
    ----------
    h : numpy.ndarray
        (R,) metres.
    src, tgt : numpy.ndarray
        (R,) int: the robot whose point the row measures, and the robot whose field measures it.
    pair : numpy.ndarray
        (R,) int: index of the neighbour pair (i < j) the row belongs to.
    dp_src, dp_tgt : numpy.ndarray
        (R, 2) dh/dp of the source and of the target.
    dth_src, dth_tgt : numpy.ndarray
        (R,) dh/dtheta of the source and of the target, metres / rad.
    """

    h: np.ndarray
    src: np.ndarray
    tgt: np.ndarray
    pair: np.ndarray
    dp_src: np.ndarray
    dth_src: np.ndarray
    dp_tgt: np.ndarray
    dth_tgt: np.ndarray

    def __len__(self) -> int:
        return self.h.shape[0]


def field_terms(world_parts: np.ndarray, world_points: np.ndarray, point_valid: np.ndarray, poses: np.ndarray,
                src: np.ndarray, tgt: np.ndarray, pair: np.ndarray, parts_valid: np.ndarray | None = None) -> PairTerms:
    """Rows of the source robots' points in the target robots' fields, for many directed pairs at once.

    Parameters
    ----------
    world_parts : numpy.ndarray
        (N, P, E, 2) every robot's convex parts placed in the world, metres.
    world_points : numpy.ndarray
        (N, Q, 2) every robot's query points placed in the world, metres.
    point_valid : numpy.ndarray
        (N, Q) bool, False for padding.
    poses : numpy.ndarray
        (N, 3) poses (x, y, theta).
    src, tgt, pair : numpy.ndarray
        (D,) int: the directed pairs (source, target) and the neighbour pair of each.
    parts_valid : numpy.ndarray or None
        (N, P) bool. None: one row per point in the target's union field (the minimum over its
        parts, the paper's union RC-ESDF). Given: one row per point and real part of the target,
        each the exact signed distance to one convex polygon.

    Returns
    -------
    PairTerms
        In the order of the directed pairs, then points (then parts).
    """
    Q = world_points.shape[1]
    w = world_points[src]                                     # (D, Q, 2)
    parts = world_parts[tgt]                                  # (D, P, E, 2)
    valid = point_valid[src]                                  # (D, Q)
    if parts_valid is None:
        h, g = union_field(w, np.broadcast_to(parts[:, None], (len(tgt), Q) + parts.shape[1:]))
    else:
        P = parts.shape[1]
        h, g = convex_field(w[:, :, None, :], parts[:, None])  # (D, Q, P), (D, Q, P, 2)
        valid = valid[:, :, None] & parts_valid[tgt][:, None, :]
        w = np.broadcast_to(w[:, :, None, :], (len(tgt), Q, P, 2))
    shape = valid.shape
    h, g, w = h[valid], g[valid], w[valid]
    expand = (slice(None),) + (None,) * (len(shape) - 1)
    s = np.broadcast_to(src[expand], shape)[valid]
    t = np.broadcast_to(tgt[expand], shape)[valid]
    k = np.broadcast_to(pair[expand], shape)[valid]
    ps, pt = poses[s, :2], poses[t, :2]
    return PairTerms(h, s, t, k, g, cross2(w - ps, g), -g, -cross2(w - pt, g))


def exact_terms(world_parts: np.ndarray, world_vertices: np.ndarray, vertex_valid: np.ndarray, poses: np.ndarray,
                i: np.ndarray, j: np.ndarray, parts_valid: np.ndarray) -> PairTerms:
    """The exact symmetric rows of neighbour pairs (i, j): each part vertex of i against each convex part of j, and
    each of j's against each of i's.

    Parameters
    ----------
    world_parts : numpy.ndarray
        (N, P, E, 2) placed convex parts.
    world_vertices : numpy.ndarray
        (N, Q, 2) placed distinct part vertices (:meth:`cbf_lab.fleet.bodies.Body.points`).
    vertex_valid : numpy.ndarray
        (N, Q) bool.
    poses : numpy.ndarray
        (N, 3).
    i, j : numpy.ndarray
        (K,) the neighbour pairs.
    parts_valid : numpy.ndarray
        (N, P) bool, False for a padding part.

    Returns
    -------
    PairTerms
        For disjoint bodies, the minimum h over a pair's rows is their exact distance; every row
        is the signed distance of a point to one convex polygon, a convex function of the two
        robots' translations (so a forward-Euler step of single integrators cannot overshoot it).
    """
    k = np.arange(len(i))
    return field_terms(world_parts, world_vertices, vertex_valid, poses, np.concatenate((i, j)), np.concatenate((j, i)),
                       np.concatenate((k, k)), parts_valid)


def sampled_terms(world_parts: np.ndarray, world_samples: np.ndarray, sample_valid: np.ndarray, poses: np.ndarray,
                  i: np.ndarray, j: np.ndarray) -> PairTerms:
    """The paper's rows of neighbour pairs: j's boundary samples in i's RC-ESDF (h_ij) and i's in j's (h_ji).

    A row with ``tgt == r`` is robot r's own field at the other's points (h_rj, the paper's
    moving-obstacle rows); a row with ``src == r`` is the other's field at r's points (h_jr).
    """
    k = np.arange(len(i))
    return field_terms(world_parts, world_samples, sample_valid, poses, np.concatenate((j, i)), np.concatenate((i, j)),
                       np.concatenate((k, k)))


def disc_terms(positions: np.ndarray, radii: np.ndarray, i: np.ndarray, j: np.ndarray) -> PairTerms:
    """Circumscribed-disc rows h = |p_i - p_j| - r_i - r_j (one per pair; no heading enters).

    Parameters
    ----------
    positions : numpy.ndarray
        (N, 2).
    radii : numpy.ndarray
        (N,).
    i, j : numpy.ndarray
        (K,) the neighbour pairs.

    Returns
    -------
    PairTerms
        Source i, target j: dh/dp_i = n, dh/dp_j = -n with n the unit vector from p_j to p_i.
    """
    d = positions[i] - positions[j]
    dist = np.hypot(d[:, 0], d[:, 1])
    n = d / np.where(dist > 0, dist, 1.0)[:, None]
    z = np.zeros(len(i))
    return PairTerms(dist - radii[i] - radii[j], i, j, np.arange(len(i)), n, z, -n, z.copy())


def concatenate_terms(parts: list[PairTerms]) -> PairTerms:
    """One PairTerms of several."""
    return PairTerms(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                       ("h", "src", "tgt", "pair", "dp_src", "dth_src", "dp_tgt", "dth_tgt")))
