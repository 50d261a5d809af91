"""The two control Lyapunov functions of Sec. III-A, eqs. (12)-(14), in corrected form.

Distance CLF, eq. (12):

    V_d(x) = (x - x_d)^2 + (y - y_d)^2,        dV_d/dp = 2 (p - p_d)

Heading CLF, eq. (13), with the robot-frame lateral error e:

    e = cos(theta) (y_d - y) - sin(theta) (x_d - x),      V_theta = e^2

    dV_theta/dx = 2 e [sin(theta), -cos(theta), -sin(theta)(y_d - y) - cos(theta)(x_d - x)]

Errata 2-3: the paper writes the gradient as 2 t_2 [...] with t_2 = 2e (a factor 2 too
many) and L_g V_theta = [0, -sin(theta)(y_d - y) - cos(theta)(x_d - x)] (the factor 2e
missing). The functions here use the correct expressions above; tests check them
against finite differences of V along the dynamics.

Each function returns (V, L_f V, L_g V) with L_f V = dV/dx f(x) and L_g V = dV/dx g(x).

The formulas themselves live once, in the scalar kernels :func:`distance_terms` and
:func:`heading_terms` (V and dV/d(p, theta) from Python floats): :func:`V_d` and
:func:`V_theta` call them, and so do the controller's fused rows for the paper's robots
(:meth:`cbf_lab.controller.CLFCBFQP._make_clf`), which skip the arrays of dV/dx and g(x)
these functions build per call.

Both CLFs are functions of the pose (p, theta) (:meth:`cbf_lab.dynamics.RobotModel.pose`). For
a state that starts with the pose (``model.state_is_pose``: the paper's robots) dV/dx is
written out as above; for any other model dV/dx = dV/d(p, theta) J(x), with J the model's
``pose_jacobian``.
"""

from __future__ import annotations

import numpy as np

from cbf_lab.dynamics import RobotModel
from cbf_lab.geometry.frames import cos_sin


def distance_terms(px: float, py: float, gx: float, gy: float) -> tuple[float, float, float]:
    """V_d of eq. (12) and dV_d/dp from the position p = (px, py) and the goal's (gx, gy).

    The one definition of the distance CLF's math: :func:`V_d` and the controller's fused
    rows (:meth:`cbf_lab.controller.CLFCBFQP._make_clf`) both call it, on Python floats, so
    the two paths round alike.

    Returns
    -------
    tuple of float
        (V_d, dV_d/dx, dV_d/dy) = (dx^2 + dy^2, 2 dx, 2 dy) with (dx, dy) = p - p_d.
    """
    dx, dy = px - gx, py - gy
    return dx * dx + dy * dy, 2.0 * dx, 2.0 * dy


def heading_terms(c: float, s: float, ex: float, ey: float) -> tuple[float, float, float, float]:
    """V_theta of eq. (13) and dV_theta/d(p, theta), corrected (errata 2-3).

    The one definition of the heading CLF's math, called by :func:`V_theta` and by the
    controller's fused rows (:meth:`cbf_lab.controller.CLFCBFQP._make_clf`).

    Parameters
    ----------
    c, s : float
        cos(theta), sin(theta) of the heading.
    ex, ey : float
        The goal relative to the robot: x_d - x, y_d - y, metres.

    Returns
    -------
    tuple of float
        (V_theta, dV/dx, dV/dy, dV/dtheta) = (e^2, 2 e s, -2 e c, 2 e (-s ey - c ex)) with
        e = c ey - s ex.
    """
    e = c * ey - s * ex
    return e * e, 2.0 * e * s, -2.0 * e * c, 2.0 * e * (-s * ey - c * ex)


def V_d(model: RobotModel, x: np.ndarray, goal: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Distance CLF of eq. (12) and its Lie derivatives.

    Parameters
    ----------
    model : RobotModel
        Robot dynamics (gives f, g and the pose: x[:2] for the paper's robots).
    x : numpy.ndarray
        (n,) state; its pose's p (x[:2] for the paper's robots) is the reference point, metres.
    goal : numpy.ndarray
        (2,) or (3,) goal (x_d, y_d[, theta_d]); only the position is used.

    Returns
    -------
    V : float
        V_d in m^2.
    LfV : float
        L_f V_d (zero for both of the paper's robots).
    LgV : numpy.ndarray
        (m,) L_g V_d. Single integrator: 2 (p - p_d); unicycle: [2 (p - p_d) . (cos, sin), 0].
    """
    p = model.pose(x)[0] if not model.state_is_pose else x
    V, dVdx, dVdy = distance_terms(float(p[0]), float(p[1]), float(goal[0]), float(goal[1]))
    if not model.state_is_pose:
        dV = np.array((dVdx, dVdy)) @ model.pose_jacobian(x)[:2]
    else:
        dV = np.zeros(model.n)
        dV[0], dV[1] = dVdx, dVdy
    LfV = 0.0 if model.drift_free else float(dV @ model.f(x))
    return V, LfV, dV @ model.g(x)


def heading_error(x: np.ndarray, goal: np.ndarray) -> float:
    """e = cos(theta)(y_d - y) - sin(theta)(x_d - x): the goal's lateral offset in the body frame, metres."""
    c, s = cos_sin(x[2])
    return float(c * (goal[1] - x[1]) - s * (goal[0] - x[0]))


def V_theta(model: RobotModel, x: np.ndarray, goal: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Heading CLF of eq. (13) and its Lie derivatives, corrected (errata 2-3).

    V_theta is zero when the robot's x axis points at the goal (or straight away from it);
    it only makes sense for a model whose heading turns (the unicycle).

    Parameters
    ----------
    model : RobotModel
        Robot dynamics with n = 3 (x, y, theta), or any model with ``state_is_pose = False``.
    x : numpy.ndarray
        (n,) state: (x, y, theta) for the paper's unicycle.
    goal : numpy.ndarray
        (2,) or (3,) goal; only its position is used.

    Returns
    -------
    V : float
        V_theta in m^2.
    LfV : float
        L_f V_theta (zero for the unicycle).
    LgV : numpy.ndarray
        (m,) L_g V_theta = [0, 2 e (-sin(theta)(y_d - y) - cos(theta)(x_d - x))] for the unicycle.
    """
    if not model.state_is_pose:
        p, theta = model.pose(x)
    elif model.n != 3:
        raise ValueError(f"V_theta needs a state with a heading (n = 3); {model.name} has n = {model.n}")
    else:
        p, theta = x, x[2]
    c, s = cos_sin(theta)
    V, *grad = heading_terms(c, s, float(goal[0] - p[0]), float(goal[1] - p[1]))
    dV = np.array(grad)
    if not model.state_is_pose:
        dV = dV @ model.pose_jacobian(x)
    LfV = 0.0 if model.drift_free else float(dV @ model.f(x))
    return V, LfV, dV @ model.g(x)
