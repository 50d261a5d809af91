"""The exact clearance of a whole fleet run: every robot pair and every robot-obstacle pair.

Independent of every CBF row: robot-obstacle clearance comes from
:func:`cbf_lab.simulation.exact_clearance` (the single-robot record's), robot-robot clearance
from :func:`cbf_lab.fleet.bodies.body_clearance` (exact distance of disjoint bodies; negative
exactly when they overlap). Computing every pair at every state is O(K N^2); instead, per
state, the disc gap (a lower bound of the exact clearance) selects the pairs that need it:

1. the pair with the smallest disc gap gets its exact clearance e_k;
2. every pair whose disc gap is below max(e_k, :data:`EXACT_BELOW`) gets its exact clearance.

Every other pair's exact clearance is at least its disc gap, which is then >= e_k and
>= EXACT_BELOW: so the minimum over pairs is exact, every overlap (disc gap < 0) is computed
exactly, and the stored value of a pair is exact whenever it is below EXACT_BELOW (else a
lower bound, the disc gap).
"""

from __future__ import annotations

import numpy as np

from cbf_lab.fleet.bodies import Body, body_clearance, pad_bodies, place
from cbf_lab.geometry.shapes import Shape
from cbf_lab.simulation import exact_clearance

__all__ = ["EXACT_BELOW", "robot_clearance", "obstacle_clearance"]

#: Robot pairs closer than this (disc gap) get their exact clearance, metres.
EXACT_BELOW = 0.5
#: Pairs per batch of the exact kernel (bounds the memory of one call).
_CHUNK = 4096


def robot_clearance(bodies: list[Body], poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clearance between every pair of robots at every recorded state.

    Parameters
    ----------
    bodies : list of Body
        The N bodies.
    poses : numpy.ndarray
        (K, N, 3) poses.

    Returns
    -------
    C : numpy.ndarray
        (K, N, N) metres, symmetric, NaN on the diagonal: exact below :data:`EXACT_BELOW` (and
        for the closest pair of each state), else the disc gap (a lower bound).
    pair_min : numpy.ndarray
        (K,) the smallest exact clearance over all pairs (NaN for a single robot).
    """
    K, N = poses.shape[:2]
    C = np.full((K, N, N), np.nan)
    if N < 2:
        return C, np.full(K, np.nan)
    pad = pad_bodies(bodies, [b.points() for b in bodies])
    radii = np.array([b.radius for b in bodies])
    i, j = np.triu_indices(N, 1)
    d = poses[:, i, :2] - poses[:, j, :2]
    dg = np.hypot(d[..., 0], d[..., 1]) - radii[i] - radii[j]          # (K, pairs)
    exact = np.full(dg.shape, np.nan)

    def compute(ks: np.ndarray, ps: np.ndarray) -> None:
        for a in range(0, len(ks), _CHUNK):
            kk, pp = ks[a:a + _CHUNK], ps[a:a + _CHUNK]
            A = place(pad.parts[i[pp]], poses[kk, i[pp]])
            B = place(pad.parts[j[pp]], poses[kk, j[pp]])
            exact[kk, pp] = body_clearance(A, B)

    ks = np.arange(K)
    closest = np.argmin(dg, axis=1)
    compute(ks, closest)
    e = exact[ks, closest]
    need = (dg < np.maximum(e, EXACT_BELOW)[:, None]) & np.isnan(exact)
    kk, pp = np.nonzero(need)
    compute(kk, pp)
    value = np.where(np.isnan(exact), dg, exact)
    C[:, i, j] = value
    C[:, j, i] = value
    return C, np.min(value, axis=1)


def obstacle_clearance(bodies: list[Body], shapes: list[Shape], poses: np.ndarray,
                       obstacle_position: np.ndarray) -> np.ndarray:
    """(K, N, n_obs) exact clearance of every robot's polygon to every obstacle, metres."""
    K, N = poses.shape[:2]
    if not shapes:
        return np.zeros((K, N, 0))
    return np.stack([exact_clearance(b.polygon(), shapes, poses[:, r], obstacle_position)
                     for r, b in enumerate(bodies)], axis=1)
