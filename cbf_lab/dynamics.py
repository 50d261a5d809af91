"""Robot and obstacle models.

Robots are control-affine, x_dot = f(x) + g(x) u (eq. 4):

- :class:`SingleIntegrator`, eq. (1): x = (x, y), u = (v_x, v_y). The heading is fixed
  (the paper's single-integrator robot never turns), so theta is a constant of the model.
- :class:`Unicycle`, eq. (2): x = (x, y, theta), u = (v, omega).
- any other model: a subclass of :class:`RobotModel` (the dynamics protocol, below), given to
  :func:`cbf_lab.simulation.simulate` as ``dynamics=``; :mod:`cbf_lab.models` ships two
  (a unicycle steered by a look-ahead point, and a double integrator that is refused).

The dynamics protocol
---------------------
What the CBF rows (24d), the CLF rows (24b)-(24c), the loop and the record read from a model
(``docs/own_model.md`` has a worked example):

Required of every model
    ``name`` (str), ``n`` (state size), ``m`` (input size), ``control_names`` and
    ``control_units`` (m strings each), ``u_max`` (m positive numbers: the box
    ``|u_i| <= u_max[i]`` of eq. (24e)) and ``g(x)`` (n, m).
Required unless the state starts with the pose (``state_is_pose = False``)
    ``pose(x) -> (p, theta)``: the body frame the robot's shape is drawn in (its origin p,
    the reference point the CLF steers to the goal, in metres; its heading theta in
    radians); ``pose_jacobian(x)`` (3, n) = d(p_x, p_y, theta)/dx; and
    ``state_from_pose(p, theta)`` (n,), the start state of a robot at that pose.
    With the default ``state_is_pose = True`` the state is (x, y, theta, ...) and these three
    come from the base class.
Optional
    ``f(x)`` (n,) with ``drift_free = False`` for a model with drift; ``heading_clf`` (use the
    heading CLF (24c): needed when V_d alone cannot steer the reference point, as for the
    unicycle; default: n == 3); ``R`` (m,), the control weight of 1/2 u^T R u (default: the
    parameter set's R, which has 2 entries); faster ``lie_g_h`` / ``lie_f_h`` / ``step``.

Everything else follows: L_g h = [dh/dp, dh/dtheta] J(x) g(x) with J the pose Jacobian, the
chain rule of eq. (19) through the pose. The position CBF must have relative degree 1: some
input must move the pose directly (J g != 0). A model whose inputs act on velocities only (a
double integrator) has L_g h = 0 and is refused by :func:`check_model` with
:class:`~cbf_lab.errors.RelativeDegreeError`.

To run on a process pool (``concurrent.futures``, ``multiprocessing``) or on Dask, a model
is pickled to the workers: define its class at module level in an importable module (not in
a notebook cell, a function or ``__main__`` under "spawn"), and give it only picklable fields
(numbers, tuples, arrays; no lambdas, open files or locks). :func:`check_model` does not
pickle it; ``pickle.dumps(model)`` is the test.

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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cbf_lab.errors import ModelError, RelativeDegreeError, ScenarioError, StateError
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
    """The dynamics protocol: a control-affine robot x_dot = f(x) + g(x) u (eq. 4).

    Subclass it as a frozen dataclass (see the module docstring and ``docs/own_model.md``);
    :func:`check_model` says what a subclass lacks.

    Attributes
    ----------
    u_max : tuple of float
        (m,) symmetric input bounds, |u_i| <= u_max[i] (the paper's Table I), in the units of
        ``control_units``.
    name : str
        The model's name (class attribute), stored in the record as its ``dynamics``.
    n, m : int
        State and input sizes (class attributes).
    control_names, control_units : tuple of str
        (m,) names and units of the inputs, for the record and the figures (class attributes).
    drift_free : bool
        True when f(x) = 0 (both of the paper's robots): the L_f terms vanish.
    state_is_pose : bool
        True when x[:2] is the reference point p and x[2] (when n >= 3) the heading theta, so
        that :meth:`pose`, :meth:`pose_jacobian` and :meth:`state_from_pose` have their
        defaults; False for a model that defines them itself.
    heading_clf : bool or None
        Whether the controller uses the heading CLF (24c); None: when n == 3.
    """

    u_max: tuple[float, ...]
    name: ClassVar[str] = ""
    #: True when f(x) = 0 (both of the paper's robots): L_f terms vanish.
    drift_free: ClassVar[bool] = True
    n: ClassVar[int] = 0
    m: ClassVar[int] = 0
    control_names: ClassVar[tuple[str, ...]] = ()
    control_units: ClassVar[tuple[str, ...]] = ()
    #: x[:2] is the reference point and x[2] (n >= 3) the heading: pose() and its Jacobian by default.
    state_is_pose: ClassVar[bool] = True
    #: Use the heading CLF (24c); None: when n == 3 (the paper's rule).
    heading_clf: ClassVar[bool | None] = None

    def __post_init__(self) -> None:
        try:
            u_max = tuple(float(v) for v in self.u_max)
        except (TypeError, ValueError):
            u_max = ()
        if len(u_max) != self.m or not all(np.isfinite(v) and v > 0 for v in u_max):
            raise ModelError(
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
        raise NotImplementedError(f"{type(self).__name__} does not define g(x), the (n, m) input matrix")

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """Reference point p and heading theta of state x: the body frame of the robot's shape.

        Parameters
        ----------
        x : numpy.ndarray
            (n,) state.

        Returns
        -------
        p : numpy.ndarray
            (2,) reference point, metres (the body frame's origin; the CLF steers it to the goal).
        theta : float
            Heading, radians.
        """
        if self.state_is_pose and self.n >= 3:
            return x[:2], float(x[2])
        raise NotImplementedError(f"{type(self).__name__} does not define pose(x)")

    def pose_jacobian(self, x: np.ndarray) -> np.ndarray:
        """J(x) = d(p_x, p_y, theta)/dx, shape (3, n): how the pose moves with the state.

        The CBF's L_g h = [dh/dp, dh/dtheta] J(x) g(x) (eq. 19 through the pose). The default,
        for a state that starts with the pose, is [I_3 0] (the theta row zero when n = 2).
        """
        if self.state_is_pose:
            return np.eye(3, self.n)
        raise NotImplementedError(f"{type(self).__name__} does not define pose_jacobian(x)")

    def state_from_pose(self, p: np.ndarray, theta: float) -> np.ndarray:
        """The start state (n,) of a robot whose reference point is at p (2,), metres, heading theta, rad.

        The default, for a state that starts with the pose: (p_x, p_y, theta, 0, ...).
        """
        if self.state_is_pose and self.n >= 3:
            x = np.zeros(self.n)
            x[:2], x[2] = p, theta
            return x
        raise NotImplementedError(f"{type(self).__name__} does not define state_from_pose(p, theta)")

    def poses(self, states: np.ndarray) -> np.ndarray:
        """(K, 3) poses (p_x, p_y, theta) of K states (K, n), one :meth:`pose` call per state."""
        out = np.empty((len(states), 3))
        for k, x in enumerate(states):
            p, theta = self.pose(x)
            out[k, :2], out[k, 2] = p, theta
        return out

    def lie_g_h(self, x: np.ndarray, dh_dp: np.ndarray, dh_dtheta: np.ndarray) -> np.ndarray:
        """L_g h = dh/dx g(x) for N rows at once, from the pose partials of eq. (19).

        The default is [dh/dp, dh/dtheta] (J(x) g(x)), J = :meth:`pose_jacobian`.

        Parameters
        ----------
        x : numpy.ndarray
            (n,) state.
        dh_dp : numpy.ndarray
            (N, 2) dh/dp, dimensionless (metres per metre).
        dh_dtheta : numpy.ndarray
            (N,) dh/dtheta, metres per radian.

        Returns
        -------
        numpy.ndarray
            (N, m).
        """
        Jg = self.pose_jacobian(x) @ self.g(x)
        return dh_dp @ Jg[:2] + dh_dtheta[:, None] * Jg[2]

    def lie_f_h(self, x: np.ndarray, dh_dp: np.ndarray, dh_dtheta: np.ndarray) -> np.ndarray:
        """L_f h = dh/dx f(x) for N rows at once, (N,) m/s: [dh/dp, dh/dtheta] (J(x) f(x))."""
        Jf = self.pose_jacobian(x) @ self.f(x)
        return dh_dp @ Jf[:2] + dh_dtheta * Jf[2]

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
    heading_clf: ClassVar[bool | None] = False

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.eye(2)

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        return x[:2], self.heading

    def state_from_pose(self, p: np.ndarray, theta: float) -> np.ndarray:
        """(p_x, p_y): the heading is the model's fixed ``heading``, not a state."""
        return np.array(p, dtype=float)

    def poses(self, states: np.ndarray) -> np.ndarray:
        return np.column_stack((states[:, :2], np.full(len(states), self.heading)))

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
    heading_clf: ClassVar[bool | None] = True

    def g(self, x: np.ndarray) -> np.ndarray:
        c, s = cos_sin(x[2])
        return np.array(((c, 0.0), (s, 0.0), (0.0, 1.0)))

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        return x[:2], float(x[2])

    def poses(self, states: np.ndarray) -> np.ndarray:
        return np.column_stack((states[:, :2], states[:, 2]))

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

#: Members every model has (class attributes or properties), named in the error for an object
#: that is not a :class:`RobotModel`.
PROTOCOL = ("name", "n", "m", "control_names", "control_units", "u_max", "g", "pose", "pose_jacobian",
            "state_from_pose")
#: Relative tolerance of :func:`check_model`'s finite-difference check of the pose Jacobian.
JACOBIAN_RTOL = 1e-5


def _array(what: str, value: object, shape: tuple[int, ...], cls: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` with finite entries, or ModelError naming ``what``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"{cls}.{what} returned {type(value).__name__}, not an array of shape {shape}") from None
    if a.shape != shape:
        raise ModelError(f"{cls}.{what} has shape {a.shape}; expected {shape}")
    if not np.all(np.isfinite(a)):
        raise ModelError(f"{cls}.{what} is not finite: {np.array2string(a, precision=6)}")
    return a


def _call(model: RobotModel, what: str, *args: object) -> object:
    """``getattr(model, what)(*args)``, a NotImplementedError turned into a ModelError that says what to define."""
    try:
        return getattr(model, what)(*args)
    except NotImplementedError as exc:
        hint = ("define pose(x), pose_jacobian(x) and state_from_pose(p, theta), or keep state_is_pose = True "
                "for a state (x, y, theta, ...)" if what in ("pose", "pose_jacobian", "state_from_pose") else
                f"define {what}")
        raise ModelError(f"{exc}: {hint} (the dynamics protocol: cbf_lab.dynamics, docs/own_model.md)") from None


def check_model(model: object, x0: np.ndarray | None = None) -> None:
    """Check that ``model`` meets the dynamics protocol (see the module docstring), at state x0.

    Parameters
    ----------
    model : RobotModel
        The model to check.
    x0 : numpy.ndarray or None
        (n,) a state (the start state) at which f, g, the pose and its Jacobian are evaluated
        and compared with finite differences; None checks only the declarations.

    Raises
    ------
    ModelError
        An object that is not a :class:`RobotModel`; a name, size, names, units, bounds or R
        that do not agree with m; f, g, the pose or its Jacobian of the wrong shape, not finite,
        missing, or (the Jacobian) off its finite differences by more than
        :data:`JACOBIAN_RTOL`; ``drift_free`` with a nonzero f; ``state_is_pose`` with a
        Jacobian that is not [I 0]; a ``lie_g_h`` that disagrees with J g.
    RelativeDegreeError
        When J(x0) g(x0) = 0: no input moves the pose, so L_g h = 0 for every CBF row (the
        position CBF has relative degree 2, e.g. a double integrator).
    """
    if not isinstance(model, RobotModel):
        missing = [k for k in PROTOCOL if not hasattr(model, k)]
        lacks = f", which lacks {', '.join(missing)}" if missing else ""
        raise ModelError(f"dynamics must be a cbf_lab.dynamics.RobotModel (subclass it as a frozen dataclass, "
                         f"docs/own_model.md); got a {type(model).__name__}{lacks}")
    cls = type(model).__name__
    if not isinstance(model.name, str) or not model.name.isidentifier():
        raise ModelError(f"{cls}.name must be an identifier-like string (it names the record's dynamics), "
                         f"got {model.name!r}")
    for key in ("n", "m"):
        value = getattr(model, key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ModelError(f"{cls}.{key} must be an integer >= 1, got {value!r}")
    n, m = model.n, model.m
    for key in ("control_names", "control_units"):
        value = getattr(model, key)
        if not isinstance(value, (tuple, list)) or len(value) != m or not all(isinstance(v, str) for v in value):
            raise ModelError(f"{cls}.{key} must be {m} strings (one per input), got {value!r}")
    if len(model.u_max) != m:
        raise ModelError(f"{cls}.u_max has {len(model.u_max)} entries for m = {m} inputs")
    if model.heading_clf not in (None, True, False):
        raise ModelError(f"{cls}.heading_clf must be True, False or None, got {model.heading_clf!r}")
    R = getattr(model, "R", None)
    if R is not None:
        R = np.asarray(R, dtype=float)
        if R.shape != (m,) or not np.all(np.isfinite(R)) or np.any(R <= 0):
            raise ModelError(f"{cls}.R must be {m} positive finite numbers (the diagonal of the control weight), "
                             f"got {getattr(model, 'R')!r}")
    if x0 is None:
        return
    x = _array("state", x0, (n,), cls)
    g = _array("g(x)", _call(model, "g", x), (n, m), cls)
    f = _array("f(x)", _call(model, "f", x), (n,), cls)
    if model.drift_free and np.any(f):
        raise ModelError(f"{cls}.drift_free is True but f(x) = {f.tolist()} at the start state; set drift_free = False")
    J = _array("pose_jacobian(x)", _call(model, "pose_jacobian", x), (3, n), cls)
    if model.state_is_pose and not np.array_equal(J, np.eye(3, n)):
        raise ModelError(f"{cls}.state_is_pose is True but pose_jacobian(x) is not [I 0]; set state_is_pose = False "
                         f"and define pose, pose_jacobian and state_from_pose")
    _pose(model, x, cls)  # its shape and finiteness
    # The Jacobian against central differences of the pose, at x and at a nearby state (a
    # special x, e.g. theta = 0, can hide a wrong entry).
    nearby = x + 0.1 * np.random.default_rng(1).standard_normal(n)
    for where, xs in (("the start state", x), ("a state near it", nearby)):
        Js = J if xs is x else _array("pose_jacobian(x)", _call(model, "pose_jacobian", xs), (3, n), cls)
        fd = np.empty((3, n))
        for i in range(n):  # one column per state entry
            step = 1e-6 * max(1.0, abs(float(xs[i])))
            e = np.zeros(n)
            e[i] = step
            fd[:, i] = (_pose(model, xs + e, cls) - _pose(model, xs - e, cls)) / (2 * step)
        bad = np.abs(fd - Js) > JACOBIAN_RTOL * (1.0 + np.abs(Js))
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ModelError(f"{cls}.pose_jacobian(x)[{i}, {j}] = {Js[i, j]:.6g}, but the pose's finite difference "
                             f"is {fd[i, j]:.6g} at {where}: the Jacobian does not belong to pose(x)")
    Jg = J @ g
    if not np.any(np.abs(Jg) > 1e-12 * max(1.0, float(np.max(np.abs(J))) * float(np.max(np.abs(g), initial=1.0)))):
        raise RelativeDegreeError(
            f"{cls}: no input moves the pose (d pose/dx g(x) = 0 at the start state), so L_g h = 0 for every "
            f"collision point: the position CBF h of eq. (17) has relative degree 2 in this model (its inputs act "
            f"on velocities, as in a double integrator), and the row (24d) L_f h + L_g h u + dh/dt + alpha h >= 0 "
            f"has no u in it. It needs a higher-order CBF (HOCBF: psi_1 = h_dot + alpha_1 h, row psi_1_dot + "
            f"alpha_2 psi_1 >= 0) or an exponential CBF; cbf_lab builds relative-degree-1 rows only")
    rng = np.random.default_rng(0)
    dh_dp, dh_dtheta = rng.standard_normal((4, 2)), rng.standard_normal(4)
    own = _array("lie_g_h(x, dh_dp, dh_dtheta)", model.lie_g_h(x, dh_dp, dh_dtheta), (4, m), cls)
    ref = dh_dp @ Jg[:2] + dh_dtheta[:, None] * Jg[2]
    if not np.allclose(own, ref, rtol=1e-9, atol=1e-12):
        raise ModelError(f"{cls}.lie_g_h disagrees with [dh/dp, dh/dtheta] pose_jacobian(x) g(x) at the start "
                         f"state (largest difference {float(np.max(np.abs(own - ref))):.3g})")


def _pose(model: RobotModel, x: np.ndarray, cls: str) -> np.ndarray:
    """(3,) (p_x, p_y, theta) of ``model.pose(x)``, checked."""
    out = _call(model, "pose", x)
    if not (isinstance(out, tuple) and len(out) == 2):
        raise ModelError(f"{cls}.pose(x) must return (p, theta), got {type(out).__name__}")
    p = _array("pose(x)[0]", out[0], (2,), cls)
    theta = _array("pose(x)[1]", out[1], (), cls)
    return np.array((p[0], p[1], float(theta)))


def start_state(model: RobotModel, p: np.ndarray, theta: float) -> np.ndarray:
    """The model's start state at pose (p, theta), checked with :func:`check_model`.

    Parameters
    ----------
    model : RobotModel
    p : numpy.ndarray
        (2,) reference point, metres (a scenario's ``start``).
    theta : float
        Heading, rad (a scenario's ``start_heading``).

    Returns
    -------
    numpy.ndarray
        (n,) ``model.state_from_pose(p, theta)``.

    Raises
    ------
    ModelError, RelativeDegreeError
        As :func:`check_model`; also when ``pose(state_from_pose(p, theta))`` is not (p, theta)
        (to 1e-9).
    """
    check_model(model)
    cls = type(model).__name__
    x0 = _array("state_from_pose(p, theta)", _call(model, "state_from_pose", np.array(p, dtype=float), float(theta)),
                (model.n,), cls)
    check_model(model, x0)
    back = _pose(model, x0, cls)
    if not np.allclose(back, (p[0], p[1], theta), rtol=0.0, atol=1e-9):
        raise ModelError(f"{cls}: pose(state_from_pose(p, theta)) = {back.tolist()} is not the start pose "
                         f"{[float(p[0]), float(p[1]), float(theta)]}: the two do not invert each other")
    return x0


def model_info(model: RobotModel, R: np.ndarray | None = None) -> dict:
    """What a record stores about a model: name, n, m, control names and units, R, its class.

    Parameters
    ----------
    model : RobotModel
    R : numpy.ndarray or None
        (m,) the control weight a run used; None: the model's own ``R`` (if any).

    Returns
    -------
    dict
        ``{"name", "n", "m", "control_names", "control_units", "R", "class"}`` with plain
        Python values (``R`` None when the model has none; ``class`` "module:qualname").
    """
    R = getattr(model, "R", None) if R is None else R
    return {"name": model.name, "n": int(model.n), "m": int(model.m), "control_names": list(model.control_names),
            "control_units": list(model.control_units), "R": None if R is None else [float(v) for v in R],
            "class": f"{type(model).__module__}:{type(model).__qualname__}"}


def uses_heading_clf(model: RobotModel) -> bool:
    """Whether the controller should include the heading CLF (24c): ``model.heading_clf``, or n == 3 when None."""
    return model.n == 3 if model.heading_clf is None else bool(model.heading_clf)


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

    def __post_init__(self) -> None:
        """Check the rule (as a scenario file's ``stop = {axis, op, value}`` is checked).

        Raises
        ------
        ScenarioError
            ``axis`` not 0 or 1, ``op`` not "<=" or ">=", or ``value`` not a finite number.
        """
        from cbf_lab import config  # here: cbf_lab.config imports this module

        file = "<StopRule>"
        object.__setattr__(self, "axis", config.check_integer(self.axis, file, "axis", min=0, max=1))
        object.__setattr__(self, "op", config.check_choice(self.op, file, "op", config.STOP_OPS))
        object.__setattr__(self, "value", config.check_stop_value(self.value, file, "value"))

    def reached(self, position: np.ndarray) -> bool:
        """True once ``position`` (2,) satisfies the rule."""
        c = position[self.axis]
        return bool(c <= self.value) if self.op == "<=" else bool(c >= self.value)


#: Motion of an obstacle given as a function of time: ``motion(t) -> (positions, velocities)``
#: with t (T,) in s and both results (T, 2), metres and m/s (see :meth:`MovingObstacle.following`).
Motion = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
#: Step (s) of the one-sided differences that check a motion's velocity against its positions.
MOTION_CHECK_STEP = 1e-6
#: Tolerance of that check, m/s (relative to 1 + |v|).
MOTION_CHECK_RTOL = 1e-4


@dataclass(frozen=True)
class MovingObstacle:
    """An obstacle: a rigid shape that translates (eq. 3, or along a function of time).

    The shape is given in the obstacle's own frame, relative to its reference point
    ``position`` (for a rectangle, its centre); the obstacle does not rotate. It moves with
    velocity v_o and acceleration a_o (eq. 3), or, when ``motion`` is given (build it with
    :meth:`following`), along ``motion(t)``. The CBF's dh/dt = dh/dq_w . v_o (eq. 17) uses the
    velocity, so a motion's velocity must be the derivative of its position (checked).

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
    motion : callable or None
        ``motion(t) -> (positions, velocities)``: t (T,) times in s, positions (T, 2) in metres
        and velocities (T, 2) in m/s, vectorised over t. None: eq. (3). With a motion,
        ``position`` and ``velocity`` are its values at t = 0, and there is no acceleration
        or stop rule. A lambda works in this process; to send a scenario to a process pool or
        Dask, use a module-level function (or a picklable callable object).
    """

    shape: object
    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(2))
    stop: StopRule | None = None
    name: str = "obstacle"
    motion: Motion | None = None

    def __post_init__(self) -> None:
        """Check every value with the checks of a scenario file's obstacle (:mod:`cbf_lab.config`).

        Lists and tuples are taken where arrays are (kept as (2,) float arrays).

        Raises
        ------
        ScenarioError
            Naming the field (``"<MovingObstacle 'NAME'>: key 'velocity' = ...``): a name that
            is not a non-empty string of at most MAX_STRING_CHARS characters, a shape that is
            not a :class:`~cbf_lab.geometry.shapes.Shape`, a position, velocity or acceleration
            that is not 2 finite numbers within +-MAX_COORDINATE, a stop rule that is not a
            :class:`StopRule`, or a motion that is not a function starting at the position.
        """
        from cbf_lab import config  # here: cbf_lab.config imports this module
        from cbf_lab.geometry.shapes import Shape

        config.check_label(self.name, "<MovingObstacle>", "name")
        file = f"<MovingObstacle {self.name!r}>"
        if not isinstance(self.shape, Shape):
            raise ScenarioError(file, "shape", self.shape, "must be a Shape of cbf_lab.geometry.shapes (a Circle, "
                                                           "Rectangle or Polygon in the obstacle's frame)")
        object.__setattr__(self, "position", config.check_point(self.position, file, "position"))
        object.__setattr__(self, "velocity", config.check_velocity(self.velocity, file, "velocity"))
        object.__setattr__(self, "acceleration", config.check_acceleration(self.acceleration, file, "acceleration"))
        if self.stop is not None and not isinstance(self.stop, StopRule):
            raise ScenarioError(file, "stop", self.stop, "must be None or a StopRule(axis, op, value)")
        if self.motion is not None:
            if not callable(self.motion):
                raise self._motion_error(self.motion, "must be a function of time, motion(t) -> (positions, velocities)")
            if np.any(self.acceleration) or self.stop is not None:
                raise self._motion_error(self.motion, "replaces the acceleration and the stop rule; leave them out")
            p0, v0 = self.motion_at(np.zeros(1))
            if not (np.array_equal(p0[0], self.position) and np.array_equal(v0[0], self.velocity)):
                raise self._motion_error(self.motion, f"gives position {p0[0].tolist()} and velocity {v0[0].tolist()} "
                                                      f"at t = 0, not the obstacle's {self.position.tolist()}, "
                                                      f"{self.velocity.tolist()}; build it with "
                                                      f"MovingObstacle.following(shape, motion)")

    @classmethod
    def following(cls, shape: object, motion: Motion, name: str = "obstacle") -> "MovingObstacle":
        """An obstacle whose reference point follows a function of time.

        Parameters
        ----------
        shape : cbf_lab.geometry.shapes.Shape
            Shape in the obstacle frame (relative to its reference point).
        motion : callable
            ``motion(t) -> (positions, velocities)``, vectorised: t is a (T,) array of times
            in s, positions and velocities (T, 2) arrays in metres and m/s, the velocity the
            time derivative of the position (the CBF's dh/dt uses it; checked on the run's
            time grid by :meth:`trajectory`).
        name : str
            Label for plots and reports.

        Returns
        -------
        MovingObstacle
            With ``position`` and ``velocity`` the motion's values at t = 0.

        Raises
        ------
        ScenarioError
            If ``motion`` is not callable or does not return two finite (T, 2) arrays.

        Examples
        --------
        A disc of radius 0.5 m on a circle of radius 2 m about (5, 5), once every 2 pi / 0.3 s:

        >>> import numpy as np
        >>> from cbf_lab.geometry.shapes import Circle
        >>> def orbit(t):
        ...     c, s = np.cos(0.3 * t), np.sin(0.3 * t)
        ...     return np.column_stack((5 + 2 * c, 5 + 2 * s)), np.column_stack((-0.6 * s, 0.6 * c))
        >>> MovingObstacle.following(Circle(0.5), orbit, "orbiter").position.tolist()
        [7.0, 5.0]
        """
        probe = cls(shape, np.zeros(2), name=name)  # validates the name and the shape
        p0, v0 = probe._evaluate(motion, np.zeros(1))
        return cls(shape, p0[0], v0[0], name=name, motion=motion)

    def _motion_error(self, value: object, problem: str) -> ScenarioError:
        label = getattr(value, "__qualname__", None) or type(value).__name__
        return ScenarioError(f"<MovingObstacle {self.name!r}>", "motion", label, problem)

    def _evaluate(self, motion: object, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``motion(t)`` checked: two finite (T, 2) float arrays."""
        if not callable(motion):
            raise self._motion_error(motion, "must be a function of time, motion(t) -> (positions, velocities)")
        out = motion(t)
        if not (isinstance(out, tuple) and len(out) == 2):
            raise self._motion_error(motion, f"must return (positions, velocities), got a {type(out).__name__}")
        arrays = []
        for what, value in zip(("positions", "velocities"), out):
            a = np.asarray(value, dtype=float)
            if a.shape != (t.size, 2):
                hint = "; stack the coordinates with np.column_stack" if a.shape == (2, t.size) else ""
                raise self._motion_error(motion, f"returned {what} of shape {a.shape} for {t.size} times; expected "
                                                 f"({t.size}, 2) (motion is called with an array of times){hint}")
            if not np.all(np.isfinite(a)):
                k = int(np.argmax(~np.isfinite(a).all(axis=1)))
                raise self._motion_error(motion, f"returned non-finite {what} at t = {float(t[k]):.6g} s")
            arrays.append(a)
        return arrays[0], arrays[1]

    def motion_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference points (T, 2), metres, and velocities (T, 2), m/s, of the motion at times t (T,), s."""
        return self._evaluate(self.motion, np.asarray(t, dtype=float).reshape(-1))

    @property
    def is_static(self) -> bool:
        """True when the obstacle never moves."""
        return self.motion is None and not (np.any(self.velocity) or np.any(self.acceleration))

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

        Raises
        ------
        ScenarioError
            For a ``motion`` whose results are not finite (T, 2) arrays, or whose velocity is
            not the derivative of its position at some t_k (neither one-sided difference over
            :data:`MOTION_CHECK_STEP` agrees to :data:`MOTION_CHECK_RTOL`; a kink is allowed,
            a jump is not).
        """
        if self.motion is not None:
            return self._motion_track(n_steps, dt)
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

    def _motion_track(self, n_steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`trajectory` of an obstacle with a ``motion``: one vectorised call per time grid."""
        t = np.arange(n_steps + 1) * dt
        positions, velocities = self.motion_at(t)
        h = MOTION_CHECK_STEP
        ahead, _ = self.motion_at(t + h)
        behind, _ = self.motion_at(t - h)
        tol = MOTION_CHECK_RTOL * (1.0 + np.abs(velocities))
        forward = np.abs((ahead - positions) / h - velocities) <= tol
        backward = np.abs((positions - behind) / h - velocities) <= tol
        ok = (forward.all(axis=1) | backward.all(axis=1))
        if not ok.all():
            k = int(np.argmin(ok))
            raise self._motion_error(self.motion, f"gives velocity {velocities[k].tolist()} m/s at t = {t[k]:.6g} s, but "
                                                  f"its position changes at {((ahead[k] - positions[k]) / h).tolist()} "
                                                  f"m/s: the velocity must be the derivative of the position (the "
                                                  f"CBF's dh/dt uses it)")
        return positions, velocities
