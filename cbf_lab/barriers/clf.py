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

Both CLFs are functions of the pose (p, theta) (:meth:`cbf_lab.dynamics.RobotModel.pose`). For
a state that starts with the pose (``model.state_is_pose``: the paper's robots) dV/dx is
written out as above; for any other model dV/dx = dV/d(p, theta) J(x), with J the model's
``pose_jacobian``.
"""

from __future__ import annotations

import numpy as np

from cbf_lab.dynamics import RobotModel
from cbf_lab.geometry.frames import cos_sin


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
    if not model.state_is_pose:
        p = model.pose(x)[0]
        dx, dy = float(p[0] - goal[0]), float(p[1] - goal[1])
        dV = np.array((2.0 * dx, 2.0 * dy)) @ model.pose_jacobian(x)[:2]
    else:
        dx, dy = float(x[0] - goal[0]), float(x[1] - goal[1])
        dV = np.zeros(model.n)
        dV[0], dV[1] = 2.0 * dx, 2.0 * dy
    LfV = 0.0 if model.drift_free else float(dV @ model.f(x))
    return dx * dx + dy * dy, LfV, dV @ model.g(x)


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
        c, s = cos_sin(theta)
        dx, dy = float(goal[0] - p[0]), float(goal[1] - p[1])
        e = c * dy - s * dx
        dV = np.array((2.0 * e * s, -2.0 * e * c, 2.0 * e * (-s * dy - c * dx))) @ model.pose_jacobian(x)
        LfV = 0.0 if model.drift_free else float(dV @ model.f(x))
        return e * e, LfV, dV @ model.g(x)
    if model.n != 3:
        raise ValueError(f"V_theta needs a state with a heading (n = 3); {model.name} has n = {model.n}")
    c, s = cos_sin(x[2])
    dx, dy = float(goal[0] - x[0]), float(goal[1] - x[1])
    e = c * dy - s * dx
    dV = np.array((2.0 * e * s, -2.0 * e * c, 2.0 * e * (-s * dy - c * dx)))
    LfV = 0.0 if model.drift_free else float(dV @ model.f(x))
    return e * e, LfV, dV @ model.g(x)
