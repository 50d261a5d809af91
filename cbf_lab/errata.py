"""The paper's equations exactly as printed, where they are wrong: kept together, for the errata.

Nothing in the controller uses these; the notebooks and the tests call them to show each
erratum numerically beside the corrected form the library implements. The errata and their
evidence are listed in ``docs/reference.md`` (section 4).

- :func:`rectangle_sdf_as_printed`: eq. (22), erratum 4 (corrected: :meth:`cbf_lab.geometry.shapes.Rectangle.sdf`);
- :func:`V_theta_gradient_as_printed`: eq. (14), erratum 2 (corrected: :func:`cbf_lab.barriers.clf.V_theta`);
- :func:`LgV_theta_as_printed`: the row below eq. (14), erratum 3 (corrected: the same).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cbf_lab.geometry.frames import cos_sin
from cbf_lab.geometry.shapes import as_points, positive

if TYPE_CHECKING:  # annotations only (numpy.typing costs ~1 ms of start-up)
    from numpy.typing import ArrayLike


def rectangle_sdf_as_printed(points: ArrayLike, half_length: float, half_width: float) -> np.ndarray:
    """Eq. (22) of the paper exactly as printed -- which is NOT a signed distance.

    Implements, for a rectangle centred at the body origin::

        dx = q_x - l_r,  dy = q_y - w_r          (no absolute value)
        d_in  = min(max(dx, dy), 0)
        d_out = max(dx, 0)^2 + max(dy, 0)^2      (no square root)
        h = d_in + d_out

    Erratum 4: the correct field uses ``|q_x|, |q_y|`` and ``sqrt(d_out)``; see
    :meth:`Rectangle.sdf`. For ``l_r = 1, w_r = 0.5`` the printed formula gives ``h = 4``
    at ``q = (3, 0)`` (true distance 2) and ``h = -0.5`` at ``q = (-3, 0)``, a point 2 m
    outside the rectangle. Kept only for the notebook that shows the erratum.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Body-frame points, metres.
    half_length, half_width : float
        Half sizes ``l_r`` (along body x) and ``w_r`` (along body y), metres, > 0.

    Returns
    -------
    h : numpy.ndarray, shape (N,)
        The printed formula's value (metres for ``d_in``, metres^2 for ``d_out``).

    Raises
    ------
    ShapeError
        If a half size is not a positive finite number, or points are not (N, 2) finite.
    """
    q = as_points(points)
    lr = positive(half_length, "half_length")
    wr = positive(half_width, "half_width")
    dx = q[:, 0] - lr
    dy = q[:, 1] - wr
    d_in = np.minimum(np.maximum(dx, dy), 0.0)
    d_out = np.maximum(dx, 0.0) ** 2 + np.maximum(dy, 0.0) ** 2
    return d_in + d_out


def V_theta_gradient_as_printed(x: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """dV_theta/dx exactly as printed in eq. (14): 2 t_2 [...] with t_2 = 2e (a factor 2 too many).

    Kept only to show erratum 2 numerically; never used by the controller. Shape (3,).
    """
    c, s = cos_sin(x[2])
    dx, dy = goal[0] - x[0], goal[1] - x[1]
    t2 = 2.0 * (c * dy - s * dx)
    return 2.0 * t2 * np.array([s, -c, -s * dy - c * dx])


def LgV_theta_as_printed(x: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """L_g V_theta exactly as printed below eq. (14): [0, -sin(theta)(y_d - y) - cos(theta)(x_d - x)] (erratum 3). Shape (2,)."""
    c, s = cos_sin(x[2])
    return np.array([0.0, -s * (goal[1] - x[1]) - c * (goal[0] - x[0])])
