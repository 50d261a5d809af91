"""Time-varying CBF rows for all collision points at once, eqs. (15)-(20).

For a collision point q_w (world frame, moving with velocity v_o) and a robot at pose
(p, theta) with body-frame field h(q_b) (the RC-ESDF of the robot's shape):

    q_b      = R(theta)^T (q_w - p)                        eq. (15)
    dh/dp    = -R(theta) dh/dq_b                           eq. (19)
    dh/dtheta = (R'(theta)^T (q_w - p)) . dh/dq_b          eq. (19)
    dh/dq_w  =  R(theta) dh/dq_b                           eq. (20)
    dh/dt    =  dh/dq_w . v_o                              below eq. (17)

and the row of the time-varying CBF condition, eq. (18) / (24d):

    L_f h + L_g h u + dh/dt + alpha h >= 0.

Everything is vectorised over the N rows; nothing loops over points in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import RobotModel
from .frames import rotation, rotation_derivative


@dataclass(frozen=True)
class CBFRows:
    """The numbers one step of the QP needs from the CBFs (the controller sees nothing else).

    Attributes
    ----------
    h : numpy.ndarray
        (N,) CBF values h (RC-ESDF minus any offset and margin), metres.
    Lfh : numpy.ndarray
        (N,) L_f h, m/s.
    Lgh : numpy.ndarray
        (N, m) L_g h.
    dh_dt : numpy.ndarray
        (N,) partial time derivative from the obstacles' motion, m/s.
    obstacle : numpy.ndarray
        (N,) int, index of the obstacle each row belongs to.
    """

    h: np.ndarray
    Lfh: np.ndarray
    Lgh: np.ndarray
    dh_dt: np.ndarray
    obstacle: np.ndarray

    def __len__(self) -> int:
        return self.h.shape[0]

    def min_per_obstacle(self, n_obstacles: int) -> np.ndarray:
        """(n_obstacles,) smallest h of each obstacle's rows (inf for an obstacle with no rows)."""
        out = np.full(n_obstacles, np.inf)
        np.minimum.at(out, self.obstacle, self.h)
        return out

    def select(self, mask: np.ndarray) -> "CBFRows":
        """The rows where ``mask`` is True (or at the given indices)."""
        return CBFRows(self.h[mask], self.Lfh[mask], self.Lgh[mask], self.dh_dt[mask], self.obstacle[mask])


def point_rows(
    model: RobotModel,
    robot_shape,
    x: np.ndarray,
    q_w: np.ndarray,
    v_w: np.ndarray,
    obstacle: np.ndarray,
    offset: np.ndarray | float = 0.0,
    include_dh_dt: bool = True,
) -> CBFRows:
    """CBF rows of world points in the robot's RC-ESDF (the paper's construction).

    Parameters
    ----------
    model : RobotModel
        Robot dynamics.
    robot_shape : cbf_lab.shapes.Shape
        Robot shape in its body frame (relative to the reference point p).
    x : numpy.ndarray
        (n,) robot state.
    q_w : numpy.ndarray
        (N, 2) collision points in the world frame, metres.
    v_w : numpy.ndarray
        (N, 2) their velocities, m/s.
    obstacle : numpy.ndarray
        (N,) int, owner obstacle of each point.
    offset : float or numpy.ndarray
        Subtracted from the RC-ESDF: a safety margin, or a circle's radius when the point
        is its centre (h = RC-ESDF(centre) - r), metres.
    include_dh_dt : bool
        False drops the dh/dt term (a plain, time-invariant CBF), for the notebook that
        shows why the term is needed.

    Returns
    -------
    CBFRows
    """
    p, theta = model.pose(x)
    d = q_w - p
    R = rotation(theta)
    q_b = d @ R
    h, grad_b = robot_shape.sdf(q_b)
    dh_dqw = grad_b @ R.T
    dh_dtheta = np.einsum("ij,ij->i", d @ rotation_derivative(theta), grad_b)
    Lgh = model.lie_g_h(x, -dh_dqw, dh_dtheta)
    # L_f h = dh/dx f(x): zero for the paper's drift-free robots; kept general.
    f = model.f(x)
    if np.any(f):
        dh_dx = np.column_stack((-dh_dqw, dh_dtheta))[:, : model.n]
        Lfh = dh_dx @ f
    else:
        Lfh = np.zeros_like(h)
    dh_dt = np.einsum("ij,ij->i", dh_dqw, v_w) if include_dh_dt else np.zeros_like(h)
    return CBFRows(h - offset, Lfh, Lgh, dh_dt, obstacle)


def smallest_per_obstacle(rows: CBFRows, k: int) -> CBFRows:
    """Keep only the k rows of each obstacle with the smallest h (the authors' unicycle setting).

    Parameters
    ----------
    rows : CBFRows
        All rows.
    k : int
        Rows kept per obstacle; k <= 0 keeps everything.

    Returns
    -------
    CBFRows
        The kept rows, ordered by obstacle then by h.
    """
    if k <= 0:
        return rows
    order = np.lexsort((rows.h, rows.obstacle))
    owner = rows.obstacle[order]
    first = np.searchsorted(owner, owner, side="left")
    rank = np.arange(owner.size) - first
    return rows.select(order[rank < k])


def concatenate(parts: list[CBFRows]) -> CBFRows:
    """Stack several sets of rows into one."""
    if len(parts) == 1:
        return parts[0]
    return CBFRows(
        np.concatenate([r.h for r in parts]),
        np.concatenate([r.Lfh for r in parts]),
        np.concatenate([r.Lgh for r in parts]),
        np.concatenate([r.dh_dt for r in parts]),
        np.concatenate([r.obstacle for r in parts]),
    )
