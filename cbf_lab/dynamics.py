"""Robot and obstacle models.

Robots are control-affine, x_dot = f(x) + g(x) u (eq. 4):

- :class:`SingleIntegrator`, eq. (1): x = (x, y), u = (v_x, v_y). The heading is fixed
  (the paper's single-integrator robot never turns), so theta is a constant of the model.
- :class:`Unicycle`, eq. (2): x = (x, y, theta), u = (v, omega).

Obstacles follow the double integrator of eq. (3) (with the erratum: the last entry is
a_oy, not a_ox), optionally with a stop rule as in the authors' scenarios.

Time integration
----------------
The simulation advances the robot with a zero-order hold on u over each step dt. The
default is forward Euler, x_{k+1} = x_k + dt (f(x_k) + g(x_k) u_k), which is what the
paper's simulation does at dt = 0.1 s. ``integrator="rk4"`` gives classical Runge-Kutta
under the same hold (for the single integrator both are exact). Obstacles move exactly
under constant acceleration within a step: p_{k+1} = p_k + v_k dt + a dt^2 / 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cbf_lab.errors import StateError
from cbf_lab.geometry.frames import cos_sin

INTEGRATORS = ("euler", "rk4")


def _finite_list(name: str, value: np.ndarray) -> list[float]:
    """The entries of a small 1-D array (a state or a control) as floats; StateError if one is NaN or infinite."""
    values = np.asarray(value, dtype=float).reshape(-1).tolist()
    if not all(map(math.isfinite, values)):
        raise StateError(f"{name} is not finite: {np.array2string(np.asarray(value), precision=6)}")
    return values


@dataclass(frozen=True)
class RobotModel:
    """Common interface of the robot dynamics (see the subclasses).

    Attributes
    ----------
    u_max : tuple of float
        Symmetric input bounds, |u_i| <= u_max[i] (the paper's Table I).
    """

    u_max: tuple[float, ...]
    name: ClassVar[str] = ""
    #: True when f(x) = 0 (both of the paper's robots): L_f terms vanish.
    drift_free: ClassVar[bool] = True
    n: ClassVar[int] = 0
    m: ClassVar[int] = 0
    control_names: ClassVar[tuple[str, ...]] = ()
    control_units: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        u_max = tuple(float(v) for v in self.u_max)
        if len(u_max) != self.m or not all(np.isfinite(v) and v > 0 for v in u_max):
            raise ValueError(
                f"{type(self).__name__}: u_max must be {self.m} positive finite numbers, got {self.u_max!r}"
            )
        object.__setattr__(self, "u_max", u_max)

    @property
    def u_min_array(self) -> np.ndarray:
        """(m,) lower input bounds, -u_max."""
        return -np.asarray(self.u_max)

    @property
    def u_max_array(self) -> np.ndarray:
        """(m,) upper input bounds."""
        return np.asarray(self.u_max)

    def f(self, x: np.ndarray) -> np.ndarray:
        """Drift f(x), shape (n,). Zero for both of the paper's robots."""
        return np.zeros(self.n)

    def g(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Input matrix g(x), shape (n, m)."""
        raise NotImplementedError

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:  # pragma: no cover - abstract
        """Reference point p (2,) in metres and heading theta in radians of state x."""
        raise NotImplementedError

    def lie_g_h(self, x: np.ndarray, dh_dp: np.ndarray, dh_dtheta: np.ndarray) -> np.ndarray:
        """L_g h = dh/dx g(x) for N rows at once, from the pose partials of eq. (19).

        Parameters
        ----------
        x : numpy.ndarray
            (n,) state.
        dh_dp : numpy.ndarray
            (N, 2) dh/dp.
        dh_dtheta : numpy.ndarray
            (N,) dh/dtheta.

        Returns
        -------
        numpy.ndarray
            (N, m).
        """
        raise NotImplementedError  # pragma: no cover - abstract

    def xdot(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """f(x) + g(x) u, shape (n,)."""
        return self.f(x) + self.g(x) @ u

    def _euler(self, x: list[float], u: list[float], dt: float) -> tuple[float, ...] | None:
        """x + dt xdot(x, u) on Python floats (x and u as lists) for a model that writes it out (the
        same roundings as the array expression), or None: :meth:`step` then evaluates the arrays."""
        return None

    def step(self, x: np.ndarray, u: np.ndarray, dt: float, integrator: str = "euler") -> np.ndarray:
        """Advance one step of length dt (seconds) with u held constant.

        Parameters
        ----------
        x : numpy.ndarray
            (n,) state.
        u : numpy.ndarray
            (m,) control.
        dt : float
            Step in seconds.
        integrator : {"euler", "rk4"}
            Forward Euler (the paper's choice) or classical Runge-Kutta 4.

        Returns
        -------
        numpy.ndarray
            (n,) next state.

        Raises
        ------
        StateError
            If x or u is not finite.
        """
        xl, ul = _finite_list("state", x), _finite_list("control", u)
        if integrator == "euler":
            fast = self._euler(xl, ul, dt)
            return x + dt * self.xdot(x, u) if fast is None else np.array(fast)
        if integrator == "rk4":
            k1 = self.xdot(x, u)
            k2 = self.xdot(x + 0.5 * dt * k1, u)
            k3 = self.xdot(x + 0.5 * dt * k2, u)
            k4 = self.xdot(x + dt * k3, u)
            return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")


@dataclass(frozen=True)
class SingleIntegrator(RobotModel):
    """Single integrator of eq. (1): (x_dot, y_dot) = (v_x, v_y).

    Attributes
    ----------
    u_max : tuple of float
        (vx_max, vy_max) in m/s.
    heading : float
        The robot's fixed heading theta in radians (0 in the paper).
    """

    heading: float = 0.0
    name: ClassVar[str] = "single_integrator"
    n: ClassVar[int] = 2
    m: ClassVar[int] = 2
    control_names: ClassVar[tuple[str, ...]] = ("v_x", "v_y")
    control_units: ClassVar[tuple[str, ...]] = ("m/s", "m/s")

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.eye(2)

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        return x[:2], self.heading

    def lie_g_h(self, x: np.ndarray, dh_dp: np.ndarray, dh_dtheta: np.ndarray) -> np.ndarray:
        return dh_dp

    def xdot(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(u, dtype=float)

    def _euler(self, x: list[float], u: list[float], dt: float) -> tuple[float, ...] | None:
        (x0, x1), (u0, u1) = x, u
        return x0 + dt * u0, x1 + dt * u1


@dataclass(frozen=True)
class Unicycle(RobotModel):
    """Unicycle of eq. (2): (x_dot, y_dot, theta_dot) = (v cos theta, v sin theta, omega).

    Attributes
    ----------
    u_max : tuple of float
        (v_max in m/s, w_max in rad/s).
    """

    name: ClassVar[str] = "unicycle"
    n: ClassVar[int] = 3
    m: ClassVar[int] = 2
    control_names: ClassVar[tuple[str, ...]] = ("v", "omega")
    control_units: ClassVar[tuple[str, ...]] = ("m/s", "rad/s")

    def g(self, x: np.ndarray) -> np.ndarray:
        c, s = cos_sin(x[2])
        return np.array(((c, 0.0), (s, 0.0), (0.0, 1.0)))

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        return x[:2], float(x[2])

    def lie_g_h(self, x: np.ndarray, dh_dp: np.ndarray, dh_dtheta: np.ndarray) -> np.ndarray:
        c, s = cos_sin(x[2])
        out = np.empty((dh_dtheta.shape[0], 2))
        out[:, 0] = dh_dp[:, 0] * c + dh_dp[:, 1] * s
        out[:, 1] = dh_dtheta
        return out

    def xdot(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        c, s = cos_sin(x[2])
        v, omega = np.asarray(u, dtype=float).tolist()
        return np.array((v * c, v * s, omega))

    def _euler(self, x: list[float], u: list[float], dt: float) -> tuple[float, ...] | None:
        (x0, x1, theta), (v, omega) = x, u
        c, s = cos_sin(theta)
        return x0 + dt * (v * c), x1 + dt * (v * s), theta + dt * omega


ROBOT_MODELS: dict[str, type[RobotModel]] = {"single_integrator": SingleIntegrator, "unicycle": Unicycle}


@dataclass(frozen=True)
class StopRule:
    """Stop an obstacle (v = a = 0 from then on) once its reference point crosses a line.

    The authors' scenario S2 uses, e.g., "stops once its centre reaches x <= 0.5".

    Attributes
    ----------
    axis : int
        0 for x, 1 for y.
    op : {"<=", ">="}
        Comparison of the coordinate with ``value``.
    value : float
        Threshold in metres.
    """

    axis: int
    op: str
    value: float

    def reached(self, position: np.ndarray) -> bool:
        """True once ``position`` (2,) satisfies the rule."""
        c = position[self.axis]
        return bool(c <= self.value) if self.op == "<=" else bool(c >= self.value)


@dataclass(frozen=True)
class MovingObstacle:
    """An obstacle of eq. (3): a rigid shape translating with velocity v_o and acceleration a_o.

    The shape is given in the obstacle's own frame, relative to its reference point
    ``position`` (for a rectangle, its centre); the obstacle does not rotate.

    Attributes
    ----------
    shape : cbf_lab.geometry.shapes.Shape
        Shape in the obstacle frame.
    position : numpy.ndarray
        (2,) initial reference point, metres.
    velocity : numpy.ndarray
        (2,) initial velocity, m/s.
    acceleration : numpy.ndarray
        (2,) constant acceleration, m/s^2 (zero in the paper's scenarios).
    stop : StopRule or None
        Optional rule after which the obstacle stays still.
    name : str
        Label for plots and reports.
    """

    shape: object
    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(2))
    stop: StopRule | None = None
    name: str = "obstacle"

    def __post_init__(self) -> None:
        for attr in ("position", "velocity", "acceleration"):
            value = np.asarray(getattr(self, attr), dtype=float)
            if value.shape != (2,) or not np.all(np.isfinite(value)):
                raise ValueError(f"obstacle {self.name!r}: {attr} must be 2 finite numbers, got {value!r}")
            object.__setattr__(self, attr, value)

    @property
    def is_static(self) -> bool:
        """True when the obstacle never moves."""
        return not (np.any(self.velocity) or np.any(self.acceleration))

    def trajectory(self, n_steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference point and velocity at t_k = k dt, k = 0..n_steps.

        Parameters
        ----------
        n_steps : int
            Number of steps.
        dt : float
            Step in seconds.

        Returns
        -------
        positions : numpy.ndarray
            (n_steps + 1, 2), metres.
        velocities : numpy.ndarray
            (n_steps + 1, 2), m/s. Zero from the step at which the stop rule is reached.
        """
        positions = np.empty((n_steps + 1, 2))
        velocities = np.empty((n_steps + 1, 2))
        if not np.any(self.acceleration):
            # Constant velocity: the loop below sums p_k + v dt one step at a time; cumsum
            # adds in the same order, so the same numbers bit for bit, without the loop. A
            # stop rule freezes the track from the first step whose point reaches it.
            positions[0] = self.position
            positions[1:] = self.velocity * dt
            np.cumsum(positions, axis=0, out=positions)
            velocities[:] = self.velocity
            if self.stop is not None:
                c = positions[:, self.stop.axis]
                hit = np.flatnonzero(c <= self.stop.value if self.stop.op == "<=" else c >= self.stop.value)
                if hit.size and hit[0] == 0:
                    positions[:] = self.position
                    velocities[:] = 0.0
                elif hit.size:
                    j = int(hit[0])
                    positions[j + 1:] = positions[j]
                    velocities[j:] = 0.0
            return positions, velocities
        p, v, a = self.position.copy(), self.velocity.copy(), self.acceleration.copy()
        stopped = self.stop is not None and self.stop.reached(p)
        if stopped:
            v, a = np.zeros(2), np.zeros(2)
        for k in range(n_steps + 1):
            positions[k], velocities[k] = p, v
            p = p + v * dt + 0.5 * a * dt * dt
            v = v + a * dt
            if not stopped and self.stop is not None and self.stop.reached(p):
                stopped = True
                v, a = np.zeros(2), np.zeros(2)
        return positions, velocities
