"""Deadlock detection for the CLF-CBF-QP of eq. (24): moving, deadlocked or infeasible.

Why a CLF-CBF-QP stalls
-----------------------
With z = (u, delta) the QP is min 1/2 u^T R u + p delta^2 subject to the distance CLF row
(24b), ``L_g V u - delta <= -L_f V - gamma_d V``, and the CBF rows (24d) written as
``a_i u <= b_i`` with ``a_i = -L_g h_i``. Its KKT stationarity in u reads

    R u + lambda L_g V + sum_i mu_i a_i = 0,      lambda = 2 p delta >= 0,  mu_i >= 0.

At u = 0 with the CLF slack active (lambda > 0) this says
``-L_g V = sum_i (mu_i / lambda) a_i``: minus the CLF gradient lies in the cone spanned by the
normals a_i of the active CBF rows. The QP then returns u = 0 at a point that is not the goal:
an undesired equilibrium on the boundary of the safe set (Reis, Aguiar and Tabuada 2021; Tan
and Dimarogonas 2024). A robot that slides along a wall has a tangential CLF component that
no CBF normal cancels, so -L_g V is outside the cone and the robot moves.

The detector
------------
:class:`DeadlockDetector` classifies every step from what the QP saw and returned:

* ``"deadlocked"``: the CLF slack is active (delta_d > ``slack_tol``), the robot is stalled
  (|u| < ``u_tol`` in every channel, or its distance to the goal shrank by less than
  ``progress_tol`` over the last ``window`` steps: a robot pinned to a moving obstacle and
  dragged along is stalled too), and minus the CLF gradient lies in the cone of the active
  CBF rows' normals (:func:`in_kkt_cone`, a non-negative least-squares fit);
* ``"infeasible"`` (code 2, kept in :data:`STATUSES` for the record's integer codes): the QP
  had no solution. The detector never classifies such a step: the closed loop of
  :func:`cbf_lab.simulation.simulate` stops there and says so in the Record's outcome;
* ``"moving"``: anything else.

A run that times out while deadlocked ends as ``"deadlocked at step k"``, k the first step of
the last uninterrupted deadlocked stretch (:meth:`DeadlockDetector.deadlocked_since`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cbf_lab.barriers.cbf import CBFRows

__all__ = ["STATUSES", "MOVING", "DEADLOCKED", "INFEASIBLE", "in_kkt_cone", "active_rows", "DeadlockDetector"]

MOVING, DEADLOCKED, INFEASIBLE = "moving", "deadlocked", "infeasible"
#: Per-step classes, in the order of their integer codes (``STATUSES.index(name)``).
STATUSES = (MOVING, DEADLOCKED, INFEASIBLE)


def in_kkt_cone(grad_V: np.ndarray, normals: np.ndarray, tol: float = 0.05) -> tuple[bool, float]:
    """Whether ``-grad_V`` lies in the cone {sum_i mu_i a_i : mu_i >= 0} of the rows' normals.

    Parameters
    ----------
    grad_V : numpy.ndarray
        (m,) L_g V of the distance CLF (24b) at the current state, in control space.
    normals : numpy.ndarray
        (N, m) normals a_i = -L_g h_i of the active CBF rows (written a_i u <= b_i).
    tol : float
        Largest accepted relative residual |sum mu_i a_i + grad_V| / |grad_V|.

    Returns
    -------
    inside : bool
        True when the relative residual of the non-negative least-squares fit is <= tol.
    residual : float
        That relative residual (0: exactly in the cone, 1: no row opposes the CLF at all).
        1.0 when there are no rows, 0.0 when grad_V is zero (at the CLF's minimum).
    """
    g = np.asarray(grad_V, dtype=float).reshape(-1)
    norm = float(np.linalg.norm(g))
    if norm == 0.0:
        return True, 0.0
    A = np.asarray(normals, dtype=float).reshape(-1, g.size)
    if A.shape[0] == 0:
        return False, 1.0
    scale = np.linalg.norm(A, axis=1)
    keep = scale > 0
    if not keep.any():
        return False, 1.0
    from scipy.optimize import nnls  # on first use: `import cbf_lab` does not load scipy

    mu, rnorm = nnls((A[keep] / scale[keep, None]).T, -g / norm)
    residual = float(rnorm)
    return residual <= tol, residual


#: :func:`_in_cone_2d` leaves a residual this close to the tolerance to :func:`in_kkt_cone` (NNLS).
_CLOSE_CALL = 1e-9
#: Up to this many rows :func:`_in_cone_2d` works on Python floats, above it on arrays (same formulas).
_FEW_ROWS = 8


def _in_cone_2d(grad_V: np.ndarray, normals: np.ndarray, tol: float) -> tuple[bool, float]:
    """:func:`in_kkt_cone` for two inputs in closed form (the detector's per-step test).

    In the plane the distance from the unit vector b = -grad_V / |grad_V| to the cone of unit
    normals a_i is 0 when b lies in the sector between two of them (``a_i x a_j > 0``,
    ``a_i x b >= 0``, ``b x a_j >= 0``; a planar cone is the union of such sectors), else the
    distance to the nearest ray, ``|a_i x b|`` when ``a_i . b > 0`` and 1 otherwise (the
    projection onto a closed planar cone that misses b lies on an extreme ray, a generator).
    That is the NNLS residual up to rounding (1e-15); a residual within :data:`_CLOSE_CALL`
    of ``tol`` is decided by :func:`in_kkt_cone` itself, so the verdict is always NNLS's.

    Parameters
    ----------
    grad_V : numpy.ndarray
        (2,) L_g V of the distance CLF.
    normals : numpy.ndarray
        (N, 2) normals of the active CBF rows.
    tol : float
        Largest accepted relative residual.

    Returns
    -------
    inside : bool
    residual : float
        As :func:`in_kkt_cone` (0.0 inside a sector; 1.0 with no rows or only zero rows).
    """
    gx, gy = float(grad_V[0]), float(grad_V[1])
    norm = math.hypot(gx, gy)
    if norm == 0.0:
        return True, 0.0
    bx, by = -gx / norm, -gy / norm
    if len(normals) <= _FEW_ROWS:  # a handful of active rows: plain floats beat numpy's per-call cost
        a = [(x / r, y / r) for x, y in normals.tolist() if (r := math.hypot(x, y)) > 0.0]
        if not a:
            return False, 1.0
        cross = [ax * by - ay * bx for ax, ay in a]  # a_i x b
        residual = min(abs(c) if ax * bx + ay * by > 0.0 else math.hypot(bx, by) for c, (ax, ay) in zip(cross, a))
        if residual > 0.0 and any(ci >= 0.0 and cj <= 0.0 and ai[0] * aj[1] - ai[1] * aj[0] > 0.0
                                  for ai, ci in zip(a, cross) for aj, cj in zip(a, cross)):
            residual = 0.0
    else:
        scale = np.hypot(normals[:, 0], normals[:, 1])
        keep = scale > 0
        if not keep.any():
            return False, 1.0
        an = normals[keep] / scale[keep, None]
        cross_n = an[:, 0] * by - an[:, 1] * bx
        ray = np.where(an[:, 0] * bx + an[:, 1] * by > 0.0, np.abs(cross_n), math.hypot(bx, by))
        residual = float(ray.min())
        if residual > 0.0:
            pair = an[:, None, 0] * an[None, :, 1] - an[:, None, 1] * an[None, :, 0]  # a_i x a_j
            if ((pair > 0.0) & (cross_n[:, None] >= 0.0) & (cross_n[None, :] <= 0.0)).any():
                residual = 0.0
    if abs(residual - tol) <= _CLOSE_CALL:
        return in_kkt_cone(grad_V, normals, tol)
    return residual <= tol, residual


def active_rows(rows: CBFRows, u: np.ndarray, alpha: float, tol: float = 1e-6) -> np.ndarray:
    """Boolean mask of the CBF rows (24d) that hold with equality (within ``tol``) at u.

    Parameters
    ----------
    rows : CBFRows
        The rows given to the QP.
    u : numpy.ndarray
        (m,) the QP's control.
    alpha : float
        The CBF gain, 1/s.
    tol : float
        Slack of a row counted as active, m/s.

    Returns
    -------
    numpy.ndarray
        (N,) bool.
    """
    slack = rows.Lfh + rows.Lgh @ u + rows.dh_dt + alpha * rows.h
    return slack <= tol


@dataclass
class DeadlockDetector:
    """Per-step classifier of the closed loop: moving, deadlocked or infeasible.

    Attributes
    ----------
    slack_tol : float
        The CLF slack delta_d counts as active above this, m^2/s.
    u_tol : float
        A control with every |u_j| below this counts as near zero (m/s, rad/s).
    progress_tol : float
        Stalled also when the distance to the goal shrank by less than this over ``window`` steps, m.
    window : int
        Steps of the progress window (10 steps = 1 s at dt = 0.1 s).
    active_tol : float
        A CBF row counts as active when its slack is below this, m/s.
    cone_tol : float
        Relative NNLS residual accepted by :func:`in_kkt_cone`.
    active_h : float
        Rows with h above this are never active (an inactive far row is not a wall), m.
    """

    slack_tol: float = 1e-6
    u_tol: float = 0.02
    progress_tol: float = 0.05
    window: int = 10
    active_tol: float = 1e-4
    cone_tol: float = 0.05
    active_h: float = 0.5
    status: list = field(default_factory=list)
    cone_residual: list = field(default_factory=list)
    _distances: deque = field(default_factory=deque, repr=False)

    def __post_init__(self) -> None:
        for name in ("slack_tol", "u_tol", "progress_tol", "active_tol", "cone_tol", "active_h"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"DeadlockDetector.{name} must be a finite number >= 0, got {value!r}")
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise ValueError(f"DeadlockDetector.window must be a positive integer, got {self.window!r}")

    def classify(self, distance: float, u: np.ndarray, delta_d: float, grad_V: np.ndarray | Callable[[], np.ndarray],
                 rows: CBFRows, alpha: float) -> tuple[str, float]:
        """Classify one solved step (does not change the detector's history).

        Parameters
        ----------
        distance : float
            The reference point's distance to the (true) goal at this step, m.
        u : numpy.ndarray
            (m,) the QP's control.
        delta_d : float
            The distance CLF's slack of the solution.
        grad_V : numpy.ndarray or callable
            (m,) L_g V_d at this state (of the goal the CLF row saw), or a function of no
            arguments that returns it (called only when the first two conditions hold).
        rows : CBFRows
            The CBF rows the QP saw.
        alpha : float
            CBF gain, 1/s.

        Returns
        -------
        status : str
            ``"moving"`` or ``"deadlocked"``.
        residual : float
            The KKT-cone residual (NaN when the first two conditions already fail); for two
            inputs in closed form (the NNLS residual of :func:`in_kkt_cone` to rounding, and
            always its verdict).
        """
        if not delta_d > self.slack_tol:
            return MOVING, float("nan")
        still = all(abs(v) < self.u_tol for v in np.asarray(u, dtype=float).tolist())  # False for a NaN
        if not still and len(self._distances) >= self.window:
            still = self._distances[0] - distance < self.progress_tol
        if not still:
            return MOVING, float("nan")
        mask = active_rows(rows, u, alpha, self.active_tol) & (rows.h <= self.active_h)
        normals = -rows.Lgh[mask]
        grad = np.asarray(grad_V() if callable(grad_V) else grad_V, dtype=float).reshape(-1)
        cone = _in_cone_2d if grad.size == 2 and normals.ndim == 2 and normals.shape[1] == 2 else in_kkt_cone
        inside, residual = cone(grad, normals, self.cone_tol)
        return (DEADLOCKED if inside else MOVING), residual

    def update(self, distance: float, u: np.ndarray, delta_d: float, grad_V: np.ndarray | Callable[[], np.ndarray],
               rows: CBFRows, alpha: float) -> str:
        """:meth:`classify` one step and append it to :attr:`status`; returns the status."""
        status, residual = self.classify(distance, u, delta_d, grad_V, rows, alpha)
        self._distances.append(float(distance))
        if len(self._distances) > self.window:
            self._distances.popleft()
        self.status.append(status)
        self.cone_residual.append(residual)
        return status

    @property
    def deadlocked(self) -> bool:
        """True when the last classified step was deadlocked."""
        return bool(self.status) and self.status[-1] == DEADLOCKED

    def deadlocked_since(self) -> int | None:
        """First step of the last uninterrupted deadlocked stretch that reaches the last step, or None."""
        if not self.deadlocked:
            return None
        k = len(self.status) - 1
        while k > 0 and self.status[k - 1] == DEADLOCKED:
            k -= 1
        return k

    def codes(self) -> np.ndarray:
        """(steps,) int8 index of each step's status in :data:`STATUSES`."""
        return np.array([STATUSES.index(s) for s in self.status], dtype=np.int8)
