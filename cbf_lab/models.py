"""Robot models beyond the paper's two, written through the dynamics protocol of :mod:`cbf_lab.dynamics`.

- :class:`LookAheadUnicycle`: the unicycle of eq. (2) steered by a point a distance l ahead of
  its wheel axle (the near-identity diffeomorphism). Its reference point moves as
  p_dot = [[cos theta, -l sin theta], [sin theta, l cos theta]] u, an invertible matrix for
  l > 0, so V_d (eq. 12) has relative degree 1 in both inputs and drives the robot to the
  goal alone: no heading CLF (24c).
- :class:`DoubleIntegrator`: a translating robot driven by its acceleration. No input moves
  its pose directly, so the position CBF has relative degree 2 and
  :func:`cbf_lab.simulation.simulate` refuses it (:class:`~cbf_lab.errors.RelativeDegreeError`):
  it is here to show the refusal and what a higher-order CBF would need.

Both are frozen dataclasses defined at module level, so they pickle (process pools, Dask).
``docs/own_model.md`` walks through writing such a model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cbf_lab.dynamics import RobotModel
from cbf_lab.errors import ModelError
from cbf_lab.geometry.frames import cos_sin, directions

__all__ = ["LookAheadUnicycle", "DoubleIntegrator"]


@dataclass(frozen=True)
class LookAheadUnicycle(RobotModel):
    """A unicycle whose reference point is a look-ahead point l metres ahead of the wheel axle.

    State x = (x_a, y_a, theta): the axle centre (metres) and the heading (rad); input
    u = (v, omega) in m/s and rad/s, as eq. (2): x_dot = (v cos theta, v sin theta, omega).
    The pose the robot's shape and the CLF use is the look-ahead point

        p = (x_a + l cos theta, y_a + l sin theta),      theta,

    so the scenario's reference point (the mean of the robot's vertices) is the look-ahead
    point and the axle is l behind it. With J = d(p, theta)/dx,

        J g = [[cos theta, -l sin theta], [sin theta, l cos theta], [0, 1]],

    whose first two rows are invertible: V_d alone steers p to the goal (``heading_clf`` is
    False), and L_g h = (dh/dp . (cos, sin), l dh/dp . (-sin, cos) + dh/dtheta).

    Attributes
    ----------
    u_max : tuple of float
        (v_max in m/s, omega_max in rad/s).
    lookahead : float
        l, metres (> 0).
    R : tuple of float or None
        (2,) control weight of (v, omega); None: the parameter set's R.
    """

    lookahead: float = 0.3
    R: tuple[float, ...] | None = None
    name: ClassVar[str] = "lookahead_unicycle"
    n: ClassVar[int] = 3
    m: ClassVar[int] = 2
    control_names: ClassVar[tuple[str, ...]] = ("v", "omega")
    control_units: ClassVar[tuple[str, ...]] = ("m/s", "rad/s")
    state_is_pose: ClassVar[bool] = False
    heading_clf: ClassVar[bool | None] = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.lookahead, bool) or not (isinstance(self.lookahead, (int, float))
                                                    and math.isfinite(self.lookahead) and self.lookahead > 0):
            raise ModelError(f"LookAheadUnicycle: lookahead must be a positive finite number of metres, "
                             f"got {self.lookahead!r}")
        object.__setattr__(self, "lookahead", float(self.lookahead))
        if self.R is not None:
            object.__setattr__(self, "R", tuple(float(v) for v in self.R))

    def g(self, x: np.ndarray) -> np.ndarray:
        """(3, 2) input matrix of eq. (2) at the axle state x."""
        c, s = cos_sin(float(x[2]))
        return np.array(((c, 0.0), (s, 0.0), (0.0, 1.0)))

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """The look-ahead point p (2,), metres, and the heading theta, rad."""
        c, s = cos_sin(float(x[2]))
        ell = self.lookahead
        return np.array((x[0] + ell * c, x[1] + ell * s)), float(x[2])

    def pose_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(3, 3) d(p_x, p_y, theta)/d(x_a, y_a, theta) = [[1, 0, -l sin], [0, 1, l cos], [0, 0, 1]]."""
        c, s = cos_sin(float(x[2]))
        ell = self.lookahead
        return np.array(((1.0, 0.0, -ell * s), (0.0, 1.0, ell * c), (0.0, 0.0, 1.0)))

    def state_from_pose(self, p: np.ndarray, theta: float) -> np.ndarray:
        """The axle state (3,) whose look-ahead point is p (2,), metres, at heading theta, rad."""
        c, s = cos_sin(float(theta))
        ell = self.lookahead
        return np.array((p[0] - ell * c, p[1] - ell * s, float(theta)))

    def poses(self, states: np.ndarray) -> np.ndarray:
        """(K, 3) look-ahead poses of K axle states (K, 3), at once."""
        out = np.empty((len(states), 3))
        out[:, :2] = states[:, :2] + self.lookahead * directions(states[:, 2])
        out[:, 2] = states[:, 2]
        return out

    def lie_g_h(self, x: np.ndarray, dh_dp: np.ndarray, dh_dtheta: np.ndarray) -> np.ndarray:
        """(N, 2) L_g h = (dh/dp . (c, s), l dh/dp . (-s, c) + dh/dtheta) for N rows at once."""
        c, s = cos_sin(float(x[2]))
        out = np.empty((dh_dtheta.shape[0], 2))
        out[:, 0] = dh_dp[:, 0] * c + dh_dp[:, 1] * s
        out[:, 1] = self.lookahead * (dh_dp[:, 1] * c - dh_dp[:, 0] * s) + dh_dtheta
        return out

    def xdot(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        c, s = cos_sin(float(x[2]))
        v, omega = np.asarray(u, dtype=float).tolist()
        return np.array((v * c, v * s, omega))


@dataclass(frozen=True)
class DoubleIntegrator(RobotModel):
    """A translating robot driven by its acceleration: x = (x, y, v_x, v_y), u = (a_x, a_y).

    x_dot = (v_x, v_y, 0, 0) + [[0, 0], [0, 0], [1, 0], [0, 1]] u: drift f(x) = (v, 0) and no
    input in the position's derivative. The pose is ((x, y), heading), with a fixed heading.
    Every CBF row has L_g h = dh/dp (dp/dx g) = 0, so the position CBF has relative degree 2:
    :func:`cbf_lab.dynamics.check_model` (and so :func:`cbf_lab.simulation.simulate`) refuses it
    with :class:`~cbf_lab.errors.RelativeDegreeError`. A higher-order CBF would use
    psi_1 = L_f h + dh/dt + alpha_1 h, whose row psi_1_dot + alpha_2 psi_1 >= 0 has u in it
    through L_g L_f h (it needs the Hessian of the RC-ESDF).

    Attributes
    ----------
    u_max : tuple of float
        (a_x_max, a_y_max), m/s^2.
    heading : float
        The fixed heading, rad.
    """

    heading: float = 0.0
    name: ClassVar[str] = "double_integrator"
    n: ClassVar[int] = 4
    m: ClassVar[int] = 2
    control_names: ClassVar[tuple[str, ...]] = ("a_x", "a_y")
    control_units: ClassVar[tuple[str, ...]] = ("m/s^2", "m/s^2")
    drift_free: ClassVar[bool] = False
    state_is_pose: ClassVar[bool] = False
    heading_clf: ClassVar[bool | None] = False

    def f(self, x: np.ndarray) -> np.ndarray:
        """(4,) drift (v_x, v_y, 0, 0)."""
        return np.array((x[2], x[3], 0.0, 0.0))

    def g(self, x: np.ndarray) -> np.ndarray:
        """(4, 2) input matrix: the inputs are the accelerations."""
        return np.array(((0.0, 0.0), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0)))

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """(x, y) and the fixed heading."""
        return np.asarray(x[:2], dtype=float), self.heading

    def pose_jacobian(self, x: np.ndarray) -> np.ndarray:
        """(3, 4): the position rows pick x and y; the heading is fixed (zero row)."""
        return np.eye(3, 4) * np.array((1.0, 1.0, 0.0))[:, None]

    def state_from_pose(self, p: np.ndarray, theta: float) -> np.ndarray:
        """(x, y, 0, 0): at rest at p. ``theta`` must be the model's heading."""
        return np.array((p[0], p[1], 0.0, 0.0))
