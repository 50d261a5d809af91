"""The centralized reference: one QP over every robot's input (and CLF slacks) at once.

Decision variable z = (u_0, delta_0, u_1, delta_1, ...): each robot's input and its CLF slacks,
with each robot's own objective 1/2 u^T R u + delta^T H delta and CLF rows (24b)-(24c) from its
:class:`~cbf_lab.controller.CLFCBFQP` (:meth:`~cbf_lab.controller.CLFCBFQP.clf_rows`), each robot's
rows against the obstacles, and every pairwise row once as a joint row

    dh/dx_i g_i u_i + dh/dx_j g_j u_j >= -alpha h     (no split of responsibility)

solved by daqp (the project's default backend, called as :mod:`cbf_lab.controller` calls it).
Its cost grows with N: it is the reference the decentralized modes approximate, not a fleet
controller. When the joint QP has no solution every robot brakes for the step.
"""

from __future__ import annotations

from ctypes import c_int

import numpy as np

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.controller import SLACK_BOUND
from cbf_lab.fleet.agent import Agent
from cbf_lab.fleet.pairwise import PairTerms

__all__ = ["solve_joint"]


def solve_joint(agents: list[Agent], states: list[np.ndarray], goals: np.ndarray, obstacle_rows: list[CBFRows | None],
                terms: PairTerms, guard: np.ndarray, alpha: float) -> tuple[np.ndarray, bool]:
    """The joint QP's inputs.

    Parameters
    ----------
    agents : list of Agent
    states : list of numpy.ndarray
        Each robot's (n,) state.
    goals : numpy.ndarray
        (N, 2) the goals the CLFs see.
    obstacle_rows : list of CBFRows or None
        Each robot's rows against the obstacles.
    terms : PairTerms
        The pairwise rows (each once).
    guard : numpy.ndarray
        (N,) discrete-time guards, metres.
    alpha : float
        Class-K gain of the joint rows, 1/s.

    Returns
    -------
    U : numpy.ndarray
        (N, 2) inputs (zeros when unsolved).
    solved : bool
    """
    import daqp

    N = len(agents)
    widths = [a.controller.P.shape[0] for a in agents]
    offsets = np.concatenate(([0], np.cumsum(widths)))
    nz = int(offsets[-1])
    P = np.zeros((nz, nz))
    lb, ub = np.empty(nz), np.empty(nz)
    blocks_A, blocks_b = [], []
    for r, a in enumerate(agents):
        o, w = offsets[r], widths[r]
        P[o:o + w, o:o + w] = a.controller.P
        lb[o:o + w], ub[o:o + w] = a.controller.lb, a.controller.ub
        G, h, _ = a.controller.clf_rows(states[r], goals[r])
        A = np.zeros((G.shape[0], nz))
        A[:, o:o + w] = G
        blocks_A.append(A)
        blocks_b.append(h)
        rows = obstacle_rows[r]
        if rows is not None and len(rows):
            A = np.zeros((len(rows), nz))
            A[:, o:o + a.model.m] = -rows.Lgh
            blocks_A.append(A)
            blocks_b.append(alpha * rows.h + rows.Lfh + rows.dh_dt)
    if len(terms):
        A = np.zeros((len(terms), nz))
        for r, a in enumerate(agents):
            o, m = offsets[r], a.model.m
            for mask, dp, dth in ((terms.src == r, terms.dp_src, terms.dth_src),
                                  (terms.tgt == r, terms.dp_tgt, terms.dth_tgt)):
                if mask.any():
                    A[mask, o:o + m] -= a.model.lie_g_h(states[r], dp[mask], dth[mask])
        blocks_A.append(A)
        blocks_b.append(alpha * (terms.h - guard[terms.src] - guard[terms.tgt]))
    A = np.vstack(blocks_A)
    b = np.concatenate(blocks_b)
    bupper = np.concatenate((ub, b))
    blower = np.concatenate((lb, np.full(len(b), -SLACK_BOUND)))
    sense = np.zeros(nz + len(b), dtype=c_int)
    z, _, exitflag, _ = daqp.solve(P, np.zeros(nz), A, bupper, blower, sense)
    U = np.zeros((N, 2))
    if exitflag <= 0 or not np.all(np.isfinite(z)):
        return U, False
    for r, a in enumerate(agents):
        U[r, :a.model.m] = z[offsets[r]:offsets[r] + a.model.m]
    return U, True
