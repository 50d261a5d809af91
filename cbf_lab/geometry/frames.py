"""World <-> body frames and the chain rule of eqs. (15)-(20): the package's only rotations.

A robot at pose (p, theta) sees a world point q_w at the body-frame point

    q_b = R(theta)^T (q_w - p)                                   eq. (15)

with the rotation R(theta) of eq. (16). For any field h(q_b) (the RC-ESDF) the paper's
derivatives follow from the chain rule:

    dh/dp     = -R(theta) dh/dq_b                                eq. (19), first line
    dh/dtheta = (dq_b/dtheta)^T dh/dq_b,  dq_b/dtheta = R'(theta)^T (q_w - p)   eq. (19)
    dh/dq_w   =  R(theta) dh/dq_b                                eq. (20)

Every other module takes cos/sin of an angle, R(theta), R'(theta) and the chain rule from
here. Point arrays are (N, 2) with one point per row ("row form": R v for every row v is
``v @ R.T``). The functions that take ``c, s`` (cos theta, sin theta) are the forms the
per-step CBF rows use: the trigonometry is taken once per step with :func:`cos_sin`.
"""

from __future__ import annotations

import math

import numpy as np


def cos_sin(theta: float) -> tuple[float, float]:
    """(cos theta, sin theta) of one angle in radians, as Python floats."""
    return math.cos(theta), math.sin(theta)


def directions(angles: np.ndarray) -> np.ndarray:
    """Unit vectors (cos a, sin a) of K angles (radians), shape (K, 2): R(a) e_x for each."""
    a = np.asarray(angles, dtype=float)
    return np.column_stack((np.cos(a), np.sin(a)))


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
    c, s = cos_sin(theta)
    return np.array(((c, -s), (s, c)))


def rotation_derivative(theta: float) -> np.ndarray:
    """dR/dtheta = [[-sin, -cos], [cos, -sin]], shape (2, 2)."""
    c, s = cos_sin(theta)
    return np.array(((-s, -c), (c, -s)))


def cross2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The z component of u x v for arrays of 2-vectors: (..., 2), (..., 2) -> (...), broadcasting."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def rotate(v: np.ndarray, c: float, s: float) -> np.ndarray:
    """R(theta) v for every row of v: (N, 2) -> (N, 2), with c, s = cos theta, sin theta."""
    return v @ np.array(((c, s), (-s, c)))


def unrotate(d: np.ndarray, c: float, s: float) -> np.ndarray:
    """R(theta)^T d for every row of d: (N, 2) -> (N, 2) (eq. (15) with d = q_w - p)."""
    return d @ np.array(((c, -s), (s, c)))


def rotate_derivative(v: np.ndarray, c: float, s: float) -> np.ndarray:
    """R'(theta) v = (-s v_x - c v_y, c v_x - s v_y) for every row of v: (N, 2) -> (N, 2)."""
    return v @ np.array(((-s, c), (-c, -s)))


def rotate_each(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """R(theta_i) v_i, each row by its own angle: v (N, 2), c and s (N,) -> (N, 2)."""
    out = np.empty_like(v)
    out[:, 0] = c * v[:, 0] - s * v[:, 1]
    out[:, 1] = s * v[:, 0] + c * v[:, 1]
    return out


def unrotate_each(d: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """R(theta_i)^T d_i, each row by its own angle: d (N, 2), c and s (N,) -> (N, 2)."""
    out = np.empty_like(d)
    out[:, 0] = c * d[:, 0] + s * d[:, 1]
    out[:, 1] = c * d[:, 1] - s * d[:, 0]
    return out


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
    return unrotate(np.asarray(q_w, dtype=float) - p, *cos_sin(theta))


def body_to_world(q_b: np.ndarray, p: np.ndarray, theta: float) -> np.ndarray:
    """World coordinates of body-frame points, q_w = p + R(theta) q_b; shapes (N, 2) -> (N, 2)."""
    return rotate(np.asarray(q_b, dtype=float), *cos_sin(theta)) + p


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
    return pose_partials(grad_b, np.asarray(q_w, dtype=float) - p, *cos_sin(theta))


def pose_partials(
    grad_b: np.ndarray, d: np.ndarray, c: float, s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`chain_rule` from the lever d = q_w - p and (cos theta, sin theta), eqs. (19)-(20).

    Uses R' = R J with J the quarter turn [[0, -1], [1, 0]] (it commutes with R), so
    dh/dtheta = d . J dh/dq_w = -(d x dh/dq_w): one rotation, not two.

    Parameters
    ----------
    grad_b : numpy.ndarray
        (N, 2) dh/dq_b.
    d : numpy.ndarray
        (N, 2) q_w - p, metres.
    c, s : float
        cos(theta), sin(theta).

    Returns
    -------
    dh_dp, dh_dtheta, dh_dqw : numpy.ndarray
        (N, 2), (N,), (N, 2), as in :func:`chain_rule`.
    """
    dh_dqw = rotate(grad_b, c, s)  # eq. (20)
    dh_dtheta = d[:, 1] * dh_dqw[:, 0] - d[:, 0] * dh_dqw[:, 1]
    return -dh_dqw, dh_dtheta, dh_dqw
