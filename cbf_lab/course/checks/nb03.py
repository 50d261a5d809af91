"""Checkers of notebook 03 (time-varying CBFs): the chain rule of eqs. (19)-(20), one time-varying
CBF row with its dh/dt term for the unicycle (eqs. 17-18, 24d), a question on dh/dt, and the
input-bound margin m(n) of Definition 3 (how fast may an obstacle be before h stops being a CBF)."""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from cbf_lab.barriers.cbf import cbf_margin, point_rows, rows_from_body_gradient
from cbf_lab.course.checks import common
from cbf_lab.course.exercises import exercise, number, outputs
from cbf_lab.dynamics import SingleIntegrator, Unicycle
from cbf_lab.geometry import frames
from cbf_lab.geometry.shapes import Circle

#: The row builders compute the chain rule too (with a single integrator, L_g h is dh/dp itself).
ROW_BUILDERS = common.ROW_BUILDERS + ("cbf_lab.barriers.cbf:SampledCBF.rows",)
CHAIN = (
    "cbf_lab.geometry.frames:chain_rule",
    "cbf_lab.geometry.frames:pose_partials",
    "cbf_lab.geometry.frames:dqb_dtheta",
) + ROW_BUILDERS
ROWS = CHAIN + (
    "cbf_lab.dynamics:Unicycle.lie_g_h",
)


def _case(rng: np.random.Generator, n: int) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """A pose (p, theta), N world points and N random unit body-frame gradients."""
    p = rng.uniform(-5.0, 5.0, 2)
    theta = float(rng.uniform(-math.pi, math.pi))
    q_w = p + rng.uniform(-3.0, 3.0, size=(n, 2))
    angle = rng.uniform(-math.pi, math.pi, n)
    return p, theta, q_w, frames.directions(angle)


@exercise("03.1", "the chain rule of eqs. (19)-(20): dh/dp, dh/dtheta and dh/dq_w from dh/dq_b", hide=CHAIN,
          cases=15, passed="dh/dp, dh/dtheta and dh/dq_w agree with the library on {n} random poses and point sets")
def chain_rule(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    N = int(rng.integers(1, 40))
    p, theta, q_w, grad_b = _case(rng, N)
    dp, dth, dqw = frames.chain_rule(grad_b, q_w, p, theta)
    R, Rp = frames.rotation(theta), frames.rotation_derivative(theta)
    outputs(student(grad_b.copy(), q_w.copy(), p.copy(), theta), ("dh_dp", (N, 2), dp, [
        (-dp, "sign: q_b = R^T (q_w - p) decreases when p increases, so dh/dp = -R dh/dq_b"),
        (-grad_b @ R, "rotate with R, not R^T: dh/dp = -R(theta) dh/dq_b (in row form: -grad_b @ R.T)"),
        (-grad_b, "the gradient lives in the body frame: rotate it into the world with R(theta)"),
    ]), ("dh_dtheta", (N,), dth, [
        (-dth, "sign of dh/dtheta: dq_b/dtheta = R'(theta)^T (q_w - p)"),
        (np.einsum("ij,ij->i", (q_w - p) @ Rp.T, grad_b), "transpose: dq_b/dtheta = R'(theta)^T (q_w - p), "
                                                          "row form (q_w - p) @ R'(theta)"),
    ]), ("dh_dqw", (N, 2), dqw, [
        (-dqw, "sign: moving the point away from the robot increases h, dh/dq_w = +R dh/dq_b"),
        (grad_b @ R, "rotate with R, not R^T: dh/dq_w = R(theta) dh/dq_b (row form grad_b @ R.T)"),
    ]))


@exercise("03.2", "the time-varying CBF rows of the unicycle with their dh/dt term (eqs. 17-18, 24d)", hide=ROWS,
          cases=15, passed="the rows (a, b) agree with the library on {n} random states, points and velocities")
def tv_rows(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    N = int(rng.integers(1, 40))
    p, theta, q_w, grad_b = _case(rng, N)
    x = np.array([p[0], p[1], theta])
    h = rng.uniform(-0.2, 3.0, N)
    v_o = rng.uniform(-1.5, 1.5, size=(N, 2))
    alpha = float(rng.uniform(0.3, 3.0))
    rows = rows_from_body_gradient(Unicycle(u_max=(2.0, 1.0)), x, q_w - p, h, grad_b, *frames.cos_sin(theta), v_o,
                                   np.zeros(N, dtype=int))
    a_want, b_want = -rows.Lgh, rows.Lfh + rows.dh_dt + alpha * rows.h
    dp = frames.chain_rule(grad_b, q_w, p, theta)[0]
    outputs(student(x.copy(), q_w.copy(), v_o.copy(), h.copy(), grad_b.copy(), alpha), ("a", (N, 2), a_want, [
        (-a_want, "sign: L_g h u + dh/dt + alpha h >= 0 is -L_g h u <= dh/dt + alpha h"),
        (dp, "the unicycle's input is (v, omega): L_g h = [dh/dp . (cos theta, sin theta), dh/dtheta], "
             "and a = -L_g h"),
        (-dp, "the unicycle's input is (v, omega): L_g h = [dh/dp . (cos theta, sin theta), dh/dtheta]"),
        (np.column_stack((a_want[:, 0], np.zeros(N))), "omega turns the robot: the second column is -dh/dtheta"),
    ]), ("b", (N,), b_want, [
        (alpha * h, "the dh/dt term is missing: dh/dt = dh/dq_w . v_o (eq. 17)"),
        (alpha * h - rows.dh_dt, "sign of dh/dt: it is added, b = dh/dt + alpha h"),
        (alpha * h + np.einsum("ij,ij->i", grad_b, v_o), "dh/dt = dh/dq_w . v_o with the world-frame "
                                                          "gradient dh/dq_w = R(theta) dh/dq_b"),
        (h + rows.dh_dt, "the class-K term is alpha h"),
    ]))


@exercise("03.3", "the slowest escape: how fast must the robot move away? (h = 0.4 m, point at 1.5 m/s, alpha = 1)",
          kind="question")
def escape_speed(answer: Any) -> str:
    # a point 0.4 m outside a disc-shaped robot of radius 0.5, moving straight at it at 1.5 m/s
    model = SingleIntegrator(u_max=(5.0, 5.0))
    rows = point_rows(model, Circle(0.5), np.zeros(2), np.array([[0.9, 0.0]]), np.array([[-1.5, 0.0]]),
                      np.zeros(1, dtype=int))
    alpha = 1.0
    speed = -(rows.dh_dt[0] + alpha * rows.h[0]) / float(np.hypot(*rows.Lgh[0]))
    return number(answer, speed, 1e-3, [
        (1.5, "1.5 m/s is the point's speed; the CBF allows h to fall at alpha h = 0.4 m/s, so less is needed"),
        (1.9, "alpha h is what h may lose per second: it reduces the speed needed, it does not add to it"),
        (0.4, "that is alpha h; the point still approaches at 1.5 m/s"),
    ])


@exercise("03.4", "the input-bound margin m(n) of Definition 3 at the boundary h = 0 (single integrator, box U)",
          hide=("cbf_lab.barriers.cbf:cbf_margin",) + ROW_BUILDERS, cases=15,
          passed="m(n) agrees with the library's CBF rows on {n} random boxes, velocities and sets of normals")
def margin(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    N = int(rng.integers(1, 60))
    normals = frames.directions(rng.uniform(-math.pi, math.pi, N))
    u_max = rng.uniform(0.5, 3.0, 2)
    v_o = rng.uniform(-3.0, 3.0, 2)
    outputs(student(normals.copy(), u_max.copy(), v_o.copy()), ("m", (N,), cbf_margin(normals, u_max, v_o), [
        (normals @ u_max + normals @ v_o, "sup over the box: each component gives |n_i| u_max_i (the robot can "
                                          "push either way)"),
        (np.abs(normals) @ u_max - normals @ v_o, "sign of dh/dt: a point moving along n, away from the robot, "
                                                   "raises h, so dh/dt = +n . v_o"),
        (np.full(N, float(np.hypot(*u_max))) + normals @ v_o, "the box is not a disc: sup_u -n . u over the box "
                                                               "is sum_i |n_i| u_max_i"),
        (np.abs(normals) @ u_max, "the moving point adds dh/dt = n . v_o"),
    ]))
