"""How a pairwise row is shared between its two robots, and each robot's share as QP rows.

Every row of :class:`~cbf_lab.fleet.pairwise.PairTerms` concerns two robots. :func:`shares` gives
each of them its copy, with its own partials (to make L_g h = dh/dx_own g(x_own)) and the other
robot's (for dh/dt), then:

- ``reciprocal``: the robot's row is dh/dx_own g u_own >= -(alpha / 2) h: the CBFRows get h / 2
  and dh/dt = 0 (the controller multiplies h by alpha), as in barrier certificates;
- ``noncooperative``: dh/dx_own g u_own + dh/dx_other xdot_other >= -alpha h, with xdot_other the
  other robot's measured velocity (its pose change over the last step): dh/dt of the paper's
  eq. (17) with the other robot as the moving obstacle. For sampled rows a robot takes only its
  own field's rows h_ij (``own_field_only``), as the paper's obstacle rows.

Rows whose h is more than ``band`` above their pair's smallest h are dropped first
(:func:`prune`): with |relative speed| well under band / dt they cannot become the pair's
smallest within a step, so the barrier (the minimum over the rows) is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.dynamics import RobotModel
from cbf_lab.fleet.pairwise import PairTerms

__all__ = ["Shares", "prune", "shares", "ROW_BAND"]

#: Rows more than this far above their pair's smallest h are dropped, metres.
ROW_BAND = 1.0


def prune(terms: PairTerms, n_pairs: int, band: float = ROW_BAND) -> PairTerms:
    """The rows of ``terms`` within ``band`` metres of their pair's smallest h."""
    if len(terms) == 0:
        return terms
    low = np.full(n_pairs, np.inf)
    np.minimum.at(low, terms.pair, terms.h)
    keep = terms.h <= low[terms.pair] + band
    return PairTerms(*(getattr(terms, f)[keep] for f in
                       ("h", "src", "tgt", "pair", "dp_src", "dth_src", "dp_tgt", "dth_tgt")))


@dataclass(frozen=True)
class Shares:
    """Every robot's copy of the pairwise rows, sorted by robot.

    Attributes
    ----------
    h : numpy.ndarray
        (R,) the h the robot's QP sees (h / 2 when reciprocal; minus the pair's guard), metres.
    dh_dt : numpy.ndarray
        (R,) the other robot's motion term (0 when reciprocal), m/s.
    dp, dth : numpy.ndarray
        (R, 2), (R,) dh/dp and dh/dtheta of the robot's own pose.
    other : numpy.ndarray
        (R,) the other robot.
    start : numpy.ndarray
        (N + 1,) robot r's rows are ``start[r]:start[r + 1]``.
    """

    h: np.ndarray
    dh_dt: np.ndarray
    dp: np.ndarray
    dth: np.ndarray
    other: np.ndarray
    start: np.ndarray

    def rows(self, r: int, model: RobotModel, x: np.ndarray, n_obs: int) -> CBFRows:
        """Robot r's rows as :class:`~cbf_lab.barriers.cbf.CBFRows` (obstacle index n_obs + the other robot)."""
        a, b = int(self.start[r]), int(self.start[r + 1])
        dp, dth = self.dp[a:b], self.dth[a:b]
        h = self.h[a:b]
        return CBFRows(h, np.zeros_like(h), model.lie_g_h(x, dp, dth), self.dh_dt[a:b], n_obs + self.other[a:b])


def shares(terms: PairTerms, n_robots: int, sharing: str, velocities: np.ndarray, guard: np.ndarray,
           own_field_only: bool = False) -> Shares:
    """Each robot's share of every pairwise row (see the module docstring).

    Parameters
    ----------
    terms : PairTerms
    n_robots : int
    sharing : {"reciprocal", "noncooperative"}
    velocities : numpy.ndarray
        (N, 3) measured pose rates (x_dot, y_dot, theta_dot) of every robot.
    guard : numpy.ndarray
        (N,) each robot's discrete-time guard, metres; a pair's rows lose the sum of both.
    own_field_only : bool
        Keep only the rows of a robot's own field (sampled, non-cooperative).

    Returns
    -------
    Shares
    """
    owner = np.concatenate((terms.src, terms.tgt))
    other = np.concatenate((terms.tgt, terms.src))
    dp = np.concatenate((terms.dp_src, terms.dp_tgt))
    dth = np.concatenate((terms.dth_src, terms.dth_tgt))
    dp_o = np.concatenate((terms.dp_tgt, terms.dp_src))
    dth_o = np.concatenate((terms.dth_tgt, terms.dth_src))
    h = np.tile(terms.h - guard[terms.src] - guard[terms.tgt], 2)
    if own_field_only:
        keep = np.arange(len(owner)) >= len(terms)      # the copies whose owner is the target (its own field)
        owner, other, dp, dth, dp_o, dth_o, h = (v[keep] for v in (owner, other, dp, dth, dp_o, dth_o, h))
    if sharing == "reciprocal":
        h = 0.5 * h
        dh_dt = np.zeros_like(h)
    else:
        v = velocities[other]
        dh_dt = dp_o[:, 0] * v[:, 0] + dp_o[:, 1] * v[:, 1] + dth_o * v[:, 2]
    order = np.argsort(owner, kind="stable")
    start = np.searchsorted(owner[order], np.arange(n_robots + 1))
    return Shares(h[order], dh_dt[order], dp[order], dth[order], other[order], start)
