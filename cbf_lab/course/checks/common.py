"""Helpers shared by the checkers: the library's QP (in qpsolvers' form), and its comparison."""

from __future__ import annotations

from typing import Any

import numpy as np
import qpsolvers

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.controller import CLFCBFQP
from cbf_lab.course.exercises import Wrong, close, unpack

#: The six arrays of qpsolvers' standard form, 1/2 z^T P z + q^T z, G z <= h, lb <= z <= ub.
QP_NAMES = ("P", "q", "G", "h", "lb", "ub")
#: The library's CBF row builders (with a single integrator, L_g h is dh/dp itself: the chain rule too).
ROW_BUILDERS = ("cbf_lab.barriers.cbf:point_rows", "cbf_lab.barriers.cbf:rows_from_body_gradient",
                "cbf_lab.barriers.cbf:rows_from_partials")
#: The library's QP of eq. (24): what a solution could call instead of building it.
QP = ("cbf_lab.controller:CLFCBFQP.__init__", "cbf_lab.controller:CLFCBFQP.solve",
      "cbf_lab.controller:CLFCBFQP.clf_rows", "cbf_lab.barriers.clf:V_d")


def library_qp(controller: CLFCBFQP, x: np.ndarray, goal: np.ndarray, rows: CBFRows) -> tuple[np.ndarray, ...]:
    """The (P, q, G, h, lb, ub) the library's controller hands to qpsolvers at state x.

    From :meth:`CLFCBFQP.qp`, the packing :meth:`CLFCBFQP.solve` uses, so it is exactly what
    the controller solves (dense arrays; the slacks' infinite bounds appear as +-inf here, the controller
    passes +-1e30, which the backends read as infinity).

    Parameters
    ----------
    controller : CLFCBFQP
    x : numpy.ndarray
        (n,) state.
    goal : numpy.ndarray
        (2,) or (3,) goal.
    rows : CBFRows
        The CBF rows of this step.

    Returns
    -------
    tuple of numpy.ndarray
        P (m+k, m+k), q (m+k,), G (k+N, m+k), h (k+N,), lb (m+k,), ub (m+k,).
    """
    return tuple(infinite_bounds(a) for a in controller.qp(x, goal, rows))


def infinite_bounds(a: np.ndarray) -> np.ndarray:
    """Entries with |a| >= 1e30 (a solver's stand-in for infinity) as +-inf."""
    a = np.array(a, dtype=float)
    big = np.abs(a) >= 1e30
    a[big] = np.sign(a[big]) * np.inf
    return a


def _sorted_rows(G: np.ndarray, h: np.ndarray) -> np.ndarray:
    Gh = np.column_stack((G, h))
    return Gh[np.lexsort(np.round(Gh, 9).T[::-1])]


def compare_qp(got: Any, want: tuple[np.ndarray, ...], hints: dict[str, list[tuple[tuple[np.ndarray, ...], str]]]) -> None:
    """Raise :class:`Wrong` unless the student's (P, q, G, h, lb, ub) is the library's QP.

    The rows of (G, h) may come in any order. ``hints[name]`` lists (mistaken QP, hint):
    when the student's ``name`` array matches the mistaken one, that hint is given.
    """
    n, rows = want[0].shape[0], want[2].shape[0]
    shapes = {"P": (n, n), "q": (n,), "G": (rows, n), "h": (rows,), "lb": (n,), "ub": (n,)}
    mine, ref = {}, dict(zip(QP_NAMES, want))
    for name, value in zip(QP_NAMES, unpack(got, QP_NAMES)):
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise Wrong(f"{name} should be an array of shape {shapes[name]}") from None
        if arr.shape != shapes[name]:
            raise Wrong(f"{name} has shape {arr.shape}, expected {shapes[name]} "
                        f"(z = (u, delta): {n} variables; {rows} inequality rows)")
        if np.isnan(arr).any():
            raise Wrong(f"{name} has NaN entries")
        mine[name] = infinite_bounds(arr)
    for name in ("P", "q", "lb", "ub"):
        if name in ("P", "q") and not np.all(np.isfinite(mine[name])):
            raise Wrong(f"{name} has infinite entries")
        if not close(mine[name], ref[name]):
            for mistake, hint in hints.get(name, []):
                if close(mine[name], dict(zip(QP_NAMES, mistake))[name]):
                    raise Wrong(f"{name}: {hint}")
            raise Wrong(f"{name} is not the library's {name}")
    if not (np.all(np.isfinite(mine["G"])) and np.all(np.isfinite(mine["h"]))):
        raise Wrong("G and h must be finite")
    Gh = _sorted_rows(mine["G"], mine["h"])
    if not close(Gh, _sorted_rows(ref["G"], ref["h"])):
        for mistake, hint in hints.get("G", []):
            m = dict(zip(QP_NAMES, mistake))
            if close(Gh, _sorted_rows(m["G"], m["h"])):
                raise Wrong(f"G, h: {hint}")
        raise Wrong("the rows (G, h) are not the library's (the order of the rows does not matter)")


def qp_hints(want: tuple[np.ndarray, ...], m: int, k: int, gamma: float, alpha: float) -> dict:
    """The usual mistakes in eq. (24)'s standard form, as (mistaken QP, hint) lists per array.

    Parameters
    ----------
    want : tuple of numpy.ndarray
        The library's (P, q, G, h, lb, ub).
    m, k : int
        Number of controls and of CLF slacks (the first k rows of G are the CLF rows).
    gamma, alpha : float
        The CLF and CBF gains of this case (chosen != 1 so a missing gain shows).
    """
    P, q, G, h, lb, ub = want

    def variant(**arrays: np.ndarray) -> tuple[np.ndarray, ...]:
        base = dict(zip(QP_NAMES, want))
        base.update(arrays)
        return tuple(base[n] for n in QP_NAMES)

    half = P.copy()
    half[m:, m:] /= 2.0
    cbf_sign = G.copy()
    cbf_sign[k:, :m] *= -1.0
    clf_sign = G.copy()
    clf_sign[:k, :m] *= -1.0
    slack_sign = G.copy()
    slack_sign[:k, m:] *= -1.0
    no_alpha = h.copy()
    no_alpha[k:] /= alpha
    no_gamma = h.copy()
    no_gamma[:k] /= gamma
    finite = lb.copy()
    finite[m:] = 0.0
    return {
        "P": [(variant(P=half), "factor 2: delta^T H delta = 1/2 delta^T (2H) delta, so P's slack block is 2H"),
              (variant(P=np.eye(P.shape[0])), "P is the objective's weight: diag(R, 2H), not the identity")],
        "lb": [(variant(lb=finite), "the slack is free below (eq. 24f has no bound on delta): use -inf")],
        "G": [(variant(G=cbf_sign), "sign of the CBF rows: L_g h u + alpha h >= 0 is -L_g h u <= alpha h in G z <= h"),
              (variant(G=clf_sign), "sign of the CLF row: L_g V u - delta <= -gamma V (L_f V = 0 here)"),
              (variant(G=slack_sign), "the slack relaxes the CLF row: its coefficient in G is -1"),
              (variant(h=no_alpha), "the CBF rows' right-hand side is alpha h (the gain is missing)"),
              (variant(h=no_gamma), "the CLF row's right-hand side is -gamma V (the gain is missing)")],
    }
