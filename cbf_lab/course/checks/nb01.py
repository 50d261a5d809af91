"""Checkers of notebook 01 (a point robot and a disc): the CBF row, the QP of eq. (24), one question, and the
CLF row alone in closed form (the effect of the slack weight)."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from cbf_lab.controller import CLFCBFQP
from cbf_lab.course import teaching
from cbf_lab.course.checks.common import QP, ROW_BUILDERS, compare_qp, library_qp, qp_hints
from cbf_lab.course.exercises import Wrong, as_array, compare, exercise, outputs, unpack
from cbf_lab.dynamics import SingleIntegrator
from cbf_lab.geometry import frames

#: What the point-robot solutions could call instead of writing the row and the QP themselves.
ROW_LIBRARY = ROW_BUILDERS + (
    "cbf_lab.course.teaching:point_robot_rows",
    "cbf_lab.geometry.shapes:Circle.sdf",
    "cbf_lab.geometry.frames:chain_rule",
    "cbf_lab.geometry.frames:pose_partials",
)
QP_LIBRARY = ROW_LIBRARY + QP + ("cbf_lab.course.teaching:point_robot_run",)


def _disc_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """A robot position outside a random disc: x, centre c, radius r (metres)."""
    c = rng.uniform(-5.0, 5.0, 2)
    r = rng.uniform(0.2, 2.0)
    angle, dist = rng.uniform(-np.pi, np.pi), r + rng.uniform(0.05, 4.0)
    return c + dist * frames.directions(np.array([angle]))[0], c, float(r)


@exercise("01.1", "the CBF row of a point robot and a disc (eqs. 10-11) in the form a u <= b",
          hide=ROW_LIBRARY, cases=25, passed="a_cbf, b_cbf agree with the library on {n} random states and discs")
def cbf_row(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    x, c, r = _disc_case(rng)
    alpha = float(rng.uniform(0.3, 3.0))
    rows = teaching.point_robot_rows(x, c, r)
    Lgh, h = rows.Lgh[0], float(rows.h[0])
    d = x - c
    outputs(student(x.copy(), c.copy(), r, alpha), ("a_cbf", (2,), -Lgh, [
        (Lgh, "sign: qpsolvers wants G u <= h, so L_g h u + alpha h >= 0 becomes -L_g h u <= alpha h"),
        (-d, "the gradient of |x - c| is the unit vector (x - c) / |x - c|"),
        (d, "the gradient of |x - c| is the unit vector (x - c) / |x - c|, and a_cbf = -L_g h"),
    ]), ("b_cbf", (), alpha * h, [
        (h, "the right-hand side is alpha h: the class-K term alpha(h) = alpha h is missing"),
        (-alpha * h, "sign: -L_g h u <= +alpha h"),
        (alpha * np.hypot(*d), "h = |x - c| - r: the radius is missing"),
    ]))


@exercise("01.2", "the QP of eq. (24) for the point robot in qpsolvers' standard form (P, q, G, h, lb, ub)",
          hide=QP_LIBRARY, cases=15, passed="(P, q, G, h, lb, ub) is the library's QP on {n} random cases")
def point_robot_qp(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    x, c, r = _disc_case(rng)
    goal = rng.uniform(-6.0, 6.0, 2)
    alpha, gamma = float(rng.uniform(0.3, 3.0)), float(rng.uniform(0.3, 3.0))
    R = tuple(rng.uniform(0.5, 4.0, 2))
    slack_weight = float(rng.uniform(10.0, 2000.0))
    u_max = float(rng.uniform(0.5, 3.0))
    controller = CLFCBFQP(SingleIntegrator(u_max=(u_max, u_max)), R, slack_weight, gamma_d=gamma,
                          gamma_theta=1.0, alpha=alpha)
    want = library_qp(controller, x, goal, teaching.point_robot_rows(x, c, r))
    got = student(x.copy(), goal.copy(), c.copy(), r, alpha, gamma, R, slack_weight, u_max)
    compare_qp(got, want, qp_hints(want, m=2, k=1, gamma=gamma, alpha=alpha))


@exercise("01.3", "L_g h of the point robot at x = (0, 0) for the disc c = (3, 4), r = 2", kind="question")
def lgh_by_hand(answer: Any) -> str:
    want = teaching.point_robot_rows((0.0, 0.0), (3.0, 4.0), 2.0).Lgh[0]
    a = np.asarray(answer, dtype=float).ravel() if not isinstance(answer, str) else np.zeros(0)
    if a.shape != (2,):
        raise Wrong("answer with two numbers, [L_g h]_x and [L_g h]_y")
    if np.allclose(a, want, atol=1e-3):
        return "correct: L_g h = (x - c)^T / |x - c|"
    if np.allclose(a, -want, atol=1e-3):
        raise Wrong("sign: h = |x - c| - r grows when the robot moves away from c")
    if np.allclose(a / max(float(np.hypot(*a)), 1e-300), want, atol=1e-3):
        raise Wrong("right direction, wrong length: the gradient of |x - c| is a unit vector")
    raise Wrong("not yet: g(x) is the identity, so L_g h is the gradient of |x - c| - r")


@exercise("01.4", "the CLF row alone in closed form: u* and the slack delta* for a slack weight p_s",
          hide=QP_LIBRARY, cases=20, passed="u* and delta* agree with the library's QP on {n} random cases")
def clf_only_qp(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    x, goal = rng.uniform(-5.0, 5.0, 2), rng.uniform(-5.0, 5.0, 2)
    e = x - goal
    if float(np.hypot(*e)) < 0.2:
        e = np.array([0.5, -0.3])
        goal = x - e
    gamma = float(rng.uniform(0.3, 3.0))
    R = rng.uniform(0.5, 4.0, 2)
    slack_weight = float(10.0 ** rng.uniform(-2.0, 3.5))
    # a disc far behind the robot (its CBF row inactive) and a box too wide to bind: the CLF row alone
    far = x + 50.0 * e / float(np.hypot(*e))
    controller = CLFCBFQP(SingleIntegrator(u_max=(1e3, 1e3)), tuple(R), slack_weight, gamma_d=gamma,
                          gamma_theta=1.0, alpha=1.0)
    solution = controller.solve(x, goal, teaching.point_robot_rows(x, far, 1.0))
    u_want, delta_want = solution.u, float(np.ravel(solution.delta)[0])
    u, delta = unpack(student(x.copy(), goal.copy(), gamma, R.copy(), slack_weight), ("u", "delta"))
    u, delta = as_array(u, "u", (2,)), as_array(delta, "delta", ())
    a, b = 2.0 * e, gamma * float(e @ e)
    s = float(a @ (a / R))
    compare("delta", delta, delta_want, [  # delta first: a wrong delta makes u wrong too
        (b / (1.0 + slack_weight * s), "the derivative of p_s delta^2 is 2 p_s delta: a factor 2 is missing"),
        (b / (1.0 + 2.0 * slack_weight * float(a @ (a * R))), "R^-1, not R: L_g V R^-1 L_g V^T divides by the weights"),
        (b, "delta = gamma V is the slack of u = 0: the QP trades some slack for speed"),
        (0.0, "the slack is never 0 while gamma V > 0: a little slack costs less than the last bit of speed"),
    ], atol=1e-8)
    compare("u", u, u_want, [
        (-u_want, "sign: u* = -2 p_s delta* R^-1 L_g V^T points towards the goal"),
        (-2.0 * slack_weight * delta_want * a * R, "R^-1, not R: divide by the control weights"),
        (-slack_weight * delta_want * a / R, "the derivative of p_s delta^2 is 2 p_s delta: a factor 2 is missing"),
    ], atol=1e-8)
