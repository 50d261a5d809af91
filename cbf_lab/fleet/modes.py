"""The fleet's modes: how each robot sees the others, and how a pairwise constraint is shared.

A mode is ``"<rows>-<sharing>"`` or one of two references:

============================  ==========================================================================
``exact-reciprocal``          the default (the best whole-body mode measured): the exact symmetric
                              barrier (every part vertex of each robot against every convex part of
                              the other, both ways; the minimum is the bodies' exact distance), each robot enforcing
                              half of it: dh/dx_i g_i u_i >= -(alpha / 2) h (barrier certificates)
``exact-noncooperative``      the same rows, each robot treating the other as an obstacle moving at
                              its measured velocity: dh/dx_i g_i u_i + dh/dx_j xdot_j >= -alpha h
``sampled-reciprocal``        the paper's collision points: h_ij (j's boundary samples in i's RC-ESDF)
                              and h_ji, each robot enforcing its halves of both
``sampled-noncooperative``    h_ij only, with dh/dt from j's points' measured velocity: the paper's
                              moving-obstacle rows (eq. 17) with the other robot as the obstacle
``centralized``               one QP over all robots' inputs (each robot's CLF rows and slacks; every
                              pair's exact rows as joint rows dh/dx_i g_i u_i + dh/dx_j g_j u_j >= -alpha h)
``disc``                      the anchors' baseline: each robot its circumscribed disc, against robots
                              (h = |p_i - p_j| - r_i - r_j, reciprocal halves) and obstacles (the
                              obstacle's signed distance at p minus r)
============================  ==========================================================================

What each mode guarantees, and what it does not
-----------------------------------------------
All modes, whatever they guarantee, are judged by the one verdict
(:mod:`cbf_lab.verdict`) on the exact clearance of the real bodies (not the discs, not the rows).

- **reciprocal** (exact, sampled, disc): when every robot's QP is feasible and every robot applies
  its input, the two halves add up to the joint condition dh_ij/dt >= -alpha h_ij, so h_ij stays
  >= 0 in continuous time. In discrete time (forward Euler, u held over dt) every exact row (a
  vertex against one convex part of the other robot) is convex in the two robots' translations,
  so for single integrators each row keeps h(k+1) >= (1 - alpha dt) h(k) >= 0, and so does their
  minimum, the bodies' distance (rows pruned by :func:`cbf_lab.fleet.share.prune` are more than
  1 m clear). Sampled rows take the minimum over the robot's parts (the paper's union RC-ESDF),
  which is not convex, besides the sampling gap. For unicycles the rotation loses up to
  :func:`cbf_lab.barriers.exact_cbf.discrete_guard_margin` per robot, added to the rows as a guard
  (an estimate, not a bound). Braking (u = 0) always meets
  a robot's half (0 >= -alpha h / 2), so a robot whose QP is infeasible keeps the pair safe by
  braking, or by any input no worse than braking on its pairwise rows: it applies a backup input
  so scaled whose rollout is verified clear of the obstacles at their predicted positions, and
  brakes only when none is (:meth:`cbf_lab.fleet.agent.Agent.fallback`). Braking alone is not safe
  against a *moving obstacle*: a unicycle hit side-on (a corner beside the middle of its long side,
  where v does not move the side and omega barely does) has no input meeting the obstacle's row. Not guaranteed: a robot that does not cooperate (its half is then not enough), a neighbour
  beyond the sensing radius moving faster than the radius allows for (R_s = 5 m at dt = 0.1 s and
  |u| <= 2.83 m/s leaves 8 steps), sampled rows between their samples (the paper's sampling gap).
- **non-cooperative**: each robot alone keeps h_ij >= 0 against the other's *measured* velocity;
  but both assume the other keeps its velocity and neither does, so the assumption is broken by
  construction at every step where both act; no guarantee, measured instead. Its QP can be
  infeasible (a fast neighbour); the robot then brakes, which is not safe against a moving body.
- **centralized**: the joint rows are the reference that both approximate; safe under the
  same conditions as reciprocal (with the whole fleet's feasibility), and its cost grows with N.
- **disc**: safe for the discs, hence for the bodies inside them; it refuses every gap narrower
  than a disc (the doorway), which is the point of the comparison.

Rows against obstacles: exact modes use :class:`~cbf_lab.barriers.exact_cbf.ExactCBF`, sampled modes
:class:`~cbf_lab.barriers.cbf.SampledCBF` (M = the parameter set's), the disc its obstacle distance.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["MODES", "DEFAULT_MODE", "Mode", "mode_of"]

MODES = ("exact-reciprocal", "exact-noncooperative", "sampled-reciprocal", "sampled-noncooperative", "centralized",
         "disc")
DEFAULT_MODE = "exact-reciprocal"


@dataclass(frozen=True)
class Mode:
    """A parsed mode.

    Attributes
    ----------
    name : str
        One of :data:`MODES`.
    rows : {"exact", "sampled", "disc"}
        The pairwise rows.
    sharing : {"reciprocal", "noncooperative", "centralized"}
        How a pairwise row is shared.
    """

    name: str
    rows: str
    sharing: str


def mode_of(name: str | None, source: str = "simulate_fleet()", key: str = "mode") -> Mode:
    """The :class:`Mode` of a name (None: :data:`DEFAULT_MODE`).

    Raises
    ------
    ArgumentError
        Not one of :data:`MODES`.
    """
    from cbf_lab.errors import ArgumentError

    name = DEFAULT_MODE if name is None else name
    if name not in MODES:
        raise ArgumentError(source, key, name, f"is not a fleet mode; use one of {', '.join(MODES)}")
    if name == "centralized":
        return Mode(name, "exact", "centralized")
    if name == "disc":
        return Mode(name, "disc", "reciprocal")
    rows, sharing = name.split("-")
    return Mode(name, rows, sharing)
