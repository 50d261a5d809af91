"""World <-> body frames and the chain rule of eqs. (15)-(20).

A robot at pose (p, theta) sees a world point q_w at the body-frame point

    q_b = R(theta)^T (q_w - p)                                   eq. (15)

with the rotation R(theta) of eq. (16). For any field h(q_b) (the RC-ESDF) the paper's
derivatives follow from the chain rule:

    dh/dp     = -R(theta) dh/dq_b                                eq. (19), first line
    dh/dtheta = (dq_b/dtheta)^T dh/dq_b,  dq_b/dtheta = R'(theta)^T (q_w - p)   eq. (19)
    dh/dq_w   =  R(theta) dh/dq_b                                eq. (20)

All functions are vectorised over N points: arrays of shape (N, 2).
"""

from __future__ import annotations

import numpy as np


def rotation(theta: float) -> np.ndarray:
    """R(theta) of eq. (16).

    Parameters
    ----------
    theta : float
        Heading in radians.

    Returns
    -------
    numpy.ndarray
        (2, 2) rotation matrix [[cos, -sin], [sin, cos]].
    """
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def rotation_derivative(theta: float) -> np.ndarray:
    """dR/dtheta = [[-sin, -cos], [cos, -sin]], shape (2, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[-s, -c], [c, -s]])


def world_to_body(q_w: np.ndarray, p: np.ndarray, theta: float) -> np.ndarray:
    """Body-frame coordinates of world points, eq. (15).

    Parameters
    ----------
    q_w : numpy.ndarray
        (N, 2) world points, metres.
    p : numpy.ndarray
        (2,) robot reference point, metres.
    theta : float
        Robot heading, radians.

    Returns
    -------
    numpy.ndarray
        (N, 2) body-frame points q_b = R(theta)^T (q_w - p).
    """
    # Row-vector form: q_b^T = (q_w - p)^T R.
    return (np.asarray(q_w, dtype=float) - p) @ rotation(theta)


def body_to_world(q_b: np.ndarray, p: np.ndarray, theta: float) -> np.ndarray:
    """World coordinates of body-frame points, q_w = p + R(theta) q_b; shapes (N, 2) -> (N, 2)."""
    return np.asarray(q_b, dtype=float) @ rotation(theta).T + p


def dqb_dtheta(q_w: np.ndarray, p: np.ndarray, theta: float) -> np.ndarray:
    """dq_b/dtheta = R'(theta)^T (q_w - p) for each point, shape (N, 2)."""
    return (np.asarray(q_w, dtype=float) - p) @ rotation_derivative(theta)


def chain_rule(
    grad_b: np.ndarray, q_w: np.ndarray, p: np.ndarray, theta: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's derivatives of h from its body-frame gradient, eqs. (19)-(20).

    Parameters
    ----------
    grad_b : numpy.ndarray
        (N, 2) dh/dq_b at each point.
    q_w : numpy.ndarray
        (N, 2) world points, metres.
    p : numpy.ndarray
        (2,) robot reference point, metres.
    theta : float
        Robot heading, radians.

    Returns
    -------
    dh_dp : numpy.ndarray
        (N, 2) = -R(theta) dh/dq_b.
    dh_dtheta : numpy.ndarray
        (N,) = (R'(theta)^T (q_w - p)) . dh/dq_b, metres per radian.
    dh_dqw : numpy.ndarray
        (N, 2) = R(theta) dh/dq_b.
    """
    dh_dqw = grad_b @ rotation(theta).T
    dh_dtheta = np.einsum("ij,ij->i", dqb_dtheta(q_w, p, theta), grad_b)
    return -dh_dqw, dh_dtheta, dh_dqw
