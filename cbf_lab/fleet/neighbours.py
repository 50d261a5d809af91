"""Who sees whom: the pairs of robots within the sensing radius, from a spatial query.

Robot j is a neighbour of robot i when the gap of their circumscribed discs,
``|p_i - p_j| - r_i - r_j``, is at most the sensing radius R_s (so the exact bodies are at
least that gap apart when they are not neighbours). The pairs come from a KD-tree over the
reference points (:class:`scipy.spatial.cKDTree`, queried once per step at R_s + 2 max r), then
the disc gap is checked exactly: the cost per step is O(N log N + pairs), so a robot's cost grows
with its neighbours, not with N. :func:`neighbour_pairs_brute` is the O(N^2) reference the
tests compare with.
"""

from __future__ import annotations

import numpy as np

__all__ = ["neighbour_pairs", "neighbour_pairs_brute", "disc_gaps"]


def disc_gaps(positions: np.ndarray, radii: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Gap of the circumscribed discs of pairs (i, j): ``|p_i - p_j| - r_i - r_j``, metres, shape (K,)."""
    d = positions[i] - positions[j]
    return np.hypot(d[:, 0], d[:, 1]) - radii[i] - radii[j]


def _sorted(i: np.ndarray, j: np.ndarray, gap: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    order = np.lexsort((j, i))
    return i[order], j[order], gap[order]


def neighbour_pairs(positions: np.ndarray, radii: np.ndarray, sensing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair of robots within the sensing radius, by a KD-tree query.

    Parameters
    ----------
    positions : numpy.ndarray
        (N, 2) reference points, metres.
    radii : numpy.ndarray
        (N,) circumscribed radii about the reference points, metres.
    sensing : float
        Sensing radius R_s, metres (on the disc gap).

    Returns
    -------
    i, j : numpy.ndarray
        (K,) int, i < j, sorted by (i, j).
    gap : numpy.ndarray
        (K,) disc gaps, metres, each <= ``sensing``.
    """
    n = len(positions)
    if n < 2:
        empty = np.zeros(0, dtype=int)
        return empty, empty, np.zeros(0)
    from scipy.spatial import cKDTree  # here: import cbf_lab never loads scipy

    pairs = cKDTree(positions).query_pairs(float(sensing) + 2.0 * float(radii.max()), output_type="ndarray")
    if len(pairs) == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty, np.zeros(0)
    i = np.minimum(pairs[:, 0], pairs[:, 1]).astype(int)
    j = np.maximum(pairs[:, 0], pairs[:, 1]).astype(int)
    gap = disc_gaps(positions, radii, i, j)
    keep = gap <= sensing
    return _sorted(i[keep], j[keep], gap[keep])


def neighbour_pairs_brute(positions: np.ndarray, radii: np.ndarray, sensing: float
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`neighbour_pairs` by checking all N (N - 1) / 2 pairs (the reference of the tests)."""
    i, j = np.triu_indices(len(positions), 1)
    gap = disc_gaps(positions, radii, i, j)
    keep = gap <= sensing
    return _sorted(i[keep], j[keep], gap[keep])
