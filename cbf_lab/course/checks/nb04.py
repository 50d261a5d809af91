"""Checkers of notebook 04 (the CLFs): V_d of the unicycle with its Lie derivatives (eq. 12), V_theta
with its gradient and L_g V_theta (eqs. 13-14, errata 2-3), L_g V_theta by hand, and the turn rate the
heading CLF row (24c) asks for (erratum 3 in the closed loop)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

import numpy as np

from cbf_lab import errata
from cbf_lab.barriers import clf
from cbf_lab.course.exercises import Wrong, exercise, outputs
from cbf_lab.dynamics import RobotModel, Unicycle
from cbf_lab.geometry import frames

CLFS = (
    "cbf_lab.barriers.clf:V_d",
    "cbf_lab.barriers.clf:V_theta",
    "cbf_lab.barriers.clf:heading_error",
    "cbf_lab.barriers.clf:distance_terms",
    "cbf_lab.barriers.clf:heading_terms",
    "cbf_lab.errata:V_theta_gradient_as_printed",
    "cbf_lab.errata:LgV_theta_as_printed",
    "cbf_lab.controller:CLFCBFQP.clf_rows",
)


@dataclass(frozen=True)
class _EveryDirection(RobotModel):
    """x_dot = u with n = m = 3: its L_g V is the library's gradient dV/dx itself (for the reference)."""

    name: ClassVar[str] = "every_direction"
    n: ClassVar[int] = 3
    m: ClassVar[int] = 3

    def g(self, x: np.ndarray) -> np.ndarray:
        return np.eye(3)


def _states(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-math.pi, math.pi)])
    return x, rng.uniform(-10, 10, 2)


@exercise("04.1", "V_d of the unicycle and its Lie derivatives L_f V_d, L_g V_d (eq. 12)", hide=CLFS, cases=25,
          passed="V_d, L_f V_d and L_g V_d agree with the library on {n} random states and goals")
def v_d(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    x, goal = _states(rng)
    V, LfV, LgV = clf.V_d(Unicycle(u_max=(2.0, 1.0)), x, goal)
    outputs(student(x.copy(), goal.copy()), ("V", (), V, [(math.sqrt(V), "V_d is the squared distance (eq. 12)")]),
            ("LfV", (), LfV, []), ("LgV", (2,), LgV, [
                (2 * (x[:2] - goal), "that is the single integrator's L_g V_d; the unicycle's g(x) maps (v, omega) "
                                     "to (v cos theta, v sin theta, omega)"),
                (-LgV, "sign: dV_d/dp = 2 (p - p_d)"),
                (LgV / 2, "a factor 2: dV_d/dp = 2 (p - p_d)"),
            ]))


@exercise("04.2", "V_theta, its gradient dV_theta/dx and L_g V_theta (eqs. 13-14, corrected)", hide=CLFS, cases=25,
          passed="V_theta, its gradient and L_g V_theta agree with the library on {n} random states and goals")
def v_theta(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    x, goal = _states(rng)
    V, _, LgV = clf.V_theta(Unicycle(u_max=(2.0, 1.0)), x, goal)
    grad = clf.V_theta(_EveryDirection(u_max=(1.0, 1.0, 1.0)), x, goal)[2]
    e = clf.heading_error(x, goal)
    c, s = frames.cos_sin(x[2])
    along = c * (goal[0] - x[0]) + s * (goal[1] - x[1])
    outputs(student(x.copy(), goal.copy()), ("V", (), V, [
        (along**2, "e is the goal's offset across the heading: e = cos(theta)(y_d - y) - sin(theta)(x_d - x)"),
        (abs(e), "V_theta = e^2"),
    ]), ("grad", (3,), grad, [
        (errata.V_theta_gradient_as_printed(x, goal), "that is eq. (14) as printed: 2 t_2 with t_2 = 2e is a "
                                                      "factor 2 too many (erratum 2)"),
        (grad / (2 * e) if e else grad, "the chain rule: dV_theta/dx = 2 e de/dx (the factor 2e is missing)"),
        (-grad, "sign: check de/dx term by term"),
    ]), ("LgV", (2,), LgV, [
        (errata.LgV_theta_as_printed(x, goal), "that is the row printed below eq. (14): it misses the factor 2e "
                                               "(erratum 3)"),
        (grad[:2], "L_g V = dV/dx g(x): multiply the gradient by the unicycle's g(x) (3 x 2)"),
        (2 * LgV, "a factor 2 too many (erratum 2's printed gradient?)"),
    ]))


@exercise("04.3", "L_g V_theta by hand at (0, 0, 0) with the goal (3, 4)", kind="question")
def lgv_by_hand(answer: Any) -> str:
    want = clf.V_theta(Unicycle(u_max=(2.0, 1.0)), np.zeros(3), np.array([3.0, 4.0]))[2]
    e = clf.heading_error(np.zeros(3), np.array([3.0, 4.0]))
    try:
        a = np.asarray(answer, dtype=float).ravel()
    except (TypeError, ValueError):
        raise Wrong("answer with two numbers [per unit v, per unit omega]") from None
    if a.shape != (2,):
        raise Wrong("answer with two numbers [per unit v, per unit omega]")
    if np.allclose(a, want, atol=1e-3):
        return "correct: L_g V_theta = [0, 2 e (-sin(theta)(y_d - y) - cos(theta)(x_d - x))]"
    if np.allclose(a, want / (2 * e), atol=1e-3):
        raise Wrong("that is the paper's printed row (erratum 3): it misses the factor 2 e")
    if np.allclose(a, 2 * want, atol=1e-3):
        raise Wrong("a factor 2 too many: that is the printed gradient of eq. (14) (erratum 2)")
    if abs(a[0]) > 1e-3:
        raise Wrong("the first entry: V_theta does not change when the robot drives along its own x axis")
    raise Wrong("not yet: chain rule, dV_theta/dtheta = 2 e de/dtheta, then multiply by g(x)")


@exercise("04.4", "the turn rate the heading CLF row (24c) asks for with zero slack, vectorised over N states",
          hide=CLFS, cases=12, passed="omega agrees with the library's heading CLF on {n} random goals and sets of states")
def heading_turn_rate(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    model = Unicycle(u_max=(2.0, 1.0))
    N = int(rng.integers(1, 30))
    goal = rng.uniform(-5.0, 5.0, 2)
    # the goal ahead of every state (at least 0.5 m along the heading) and off its line (|e| >= 0.1 m)
    bearing = rng.uniform(-math.pi, math.pi, N)
    ahead, lateral = rng.uniform(0.5, 6.0, N), rng.choice([-1.0, 1.0], N) * rng.uniform(0.1, 3.0, N)
    heading, side = frames.directions(bearing), frames.directions(bearing + 0.5 * math.pi)
    X = np.column_stack((goal - ahead[:, None] * heading - lateral[:, None] * side, bearing))
    gamma_theta = float(rng.uniform(0.5, 5.0))
    parts = [clf.V_theta(model, x, goal) for x in X]
    want = np.array([-gamma_theta * V / LgV[1] for V, _, LgV in parts])
    e = np.array([clf.heading_error(x, goal) for x in X])
    printed = np.array([-gamma_theta * V / errata.LgV_theta_as_printed(x, goal)[1] for (V, _, _), x in zip(parts, X)])
    outputs(student(X.copy(), goal.copy(), gamma_theta), ("omega", (N,), want, [
        (printed, "erratum 3: that is the paper's printed L_g V_theta, which misses the factor 2e (and with it the "
                  "sign of e)"),
        (-want, "sign: with the goal on the robot's left (e > 0) the row asks for a left turn, omega > 0"),
        (2.0 * want, "V_theta = e^2, so its omega entry is 2e de/dtheta: a factor 2 is missing"),
        (gamma_theta * e, "omega = -gamma_theta V_theta / [L_g V_theta]_omega: divide by the omega entry of L_g V_theta"),
    ]))
