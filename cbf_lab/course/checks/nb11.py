"""Checkers of notebook 11 (many robots): one robot's share of a pairwise CBF row, reciprocal and
non-cooperative (:mod:`cbf_lab.fleet.share`), the closing speed it allows, and which row survives a robot
that does not cooperate."""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from cbf_lab.course.exercises import answered_choice, exercise, number, outputs
from cbf_lab.dynamics import Unicycle
from cbf_lab.fleet.pairwise import PairTerms
from cbf_lab.fleet.share import shares
from cbf_lab.geometry import frames

#: The library's sharing of a pairwise row, and the unicycle's L_g h that it calls.
SHARE = (
    "cbf_lab.fleet.share:shares",
    "cbf_lab.fleet.share:Shares.rows",
    "cbf_lab.dynamics:Unicycle.lie_g_h",
)
SHARINGS = ("reciprocal", "noncooperative")


def _case(rng: np.random.Generator, R: int) -> tuple:
    """R rows of one pair: h, dh/dx_i and dh/dx_j (pose partials), robot i's pose, j's pose rate, alpha."""
    h = rng.uniform(-0.05, 3.0, R)
    dh_dxi = np.column_stack((frames.directions(rng.uniform(-math.pi, math.pi, R)), rng.uniform(-1.5, 1.5, R)))
    dh_dxj = np.column_stack((frames.directions(rng.uniform(-math.pi, math.pi, R)), rng.uniform(-1.5, 1.5, R)))
    x_i = np.array([*rng.uniform(-8.0, 8.0, 2), rng.uniform(-math.pi, math.pi)])
    xdot_j = np.array([*rng.uniform(-2.0, 2.0, 2), rng.uniform(-1.0, 1.0)])
    alpha = float(rng.uniform(0.3, 3.0))
    return h, dh_dxi, dh_dxj, x_i, xdot_j, alpha


def library_row(h: np.ndarray, dh_dxi: np.ndarray, dh_dxj: np.ndarray, x_i: np.ndarray, xdot_j: np.ndarray,
                alpha: float, sharing: str) -> tuple[np.ndarray, np.ndarray]:
    """Robot i's rows a u_i >= b of the pair (i, j) = (0, 1) as the fleet's loop builds them.

    Parameters
    ----------
    h : numpy.ndarray
        (R,) the pair's rows h_ij, metres.
    dh_dxi, dh_dxj : numpy.ndarray
        (R, 3) dh/d(x, y, theta) of robot i's pose and of robot j's.
    x_i : numpy.ndarray
        (3,) robot i's pose (a unicycle).
    xdot_j : numpy.ndarray
        (3,) robot j's measured pose rate.
    alpha : float
        CBF gain, 1/s.
    sharing : {"reciprocal", "noncooperative"}

    Returns
    -------
    a : numpy.ndarray
        (R, 2) L_g h of robot i (its input (v, omega)).
    b : numpy.ndarray
        (R,) the right-hand side: -(alpha / 2) h (reciprocal) or -alpha h - dh/dx_j xdot_j (non-cooperative).
    """
    R = len(h)
    zeros, ones = np.zeros(R, dtype=int), np.ones(R, dtype=int)
    terms = PairTerms(h, zeros, ones, zeros, dh_dxi[:, :2], dh_dxi[:, 2], dh_dxj[:, :2], dh_dxj[:, 2])
    velocities = np.zeros((2, 3))
    velocities[1] = xdot_j
    rows = shares(terms, 2, sharing, velocities, np.zeros(2)).rows(0, Unicycle(u_max=(2.0, 1.0)), x_i, 0)
    return rows.Lgh, -(rows.Lfh + rows.dh_dt + alpha * rows.h)


@exercise("11.1", "a robot's share of a pairwise CBF row: reciprocal and non-cooperative", hide=SHARE, cases=16,
          passed="robot i's rows (a, b) agree with the library on {n} random pairs, 8 of each sharing")
def shared_row(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    sharing = SHARINGS[i % 2]
    R = int(rng.integers(1, 25))
    h, dxi, dxj, x_i, xdot_j, alpha = _case(rng, R)
    a_want, b_want = library_row(h, dxi, dxj, x_i, xdot_j, alpha, sharing)
    heading = np.array(frames.cos_sin(x_i[2]))
    dh_dt = dxj @ xdot_j
    b_mistakes = [
        (-alpha * h, "reciprocal: each robot takes only its half of the decay, b = -(alpha / 2) h"),
        (-0.5 * alpha * h - dh_dt, "reciprocal: robot j's motion is its own half of the joint condition; "
                                   "robot i's row has no dh/dx_j xdot_j term"),
        (-alpha * h - dh_dt, "that is the non-cooperative row; reciprocal is b = -(alpha / 2) h"),
        (0.5 * alpha * h, "sign: L_g h u_i >= -(alpha / 2) h"),
    ] if sharing == "reciprocal" else [
        (-alpha * h, "non-cooperative: robot j is a moving obstacle, its motion enters as dh/dt = "
                     "dh/dx_j xdot_j (eq. 17), b = -alpha h - dh/dx_j xdot_j"),
        (-alpha * h + dh_dt, "sign of dh/dt: L_g h u_i + dh/dx_j xdot_j >= -alpha h, so it is subtracted"),
        (-0.5 * alpha * h - dh_dt, "non-cooperative: robot i alone keeps h >= 0, with the full alpha h"),
        (-0.5 * alpha * h, "that is the reciprocal row; non-cooperative is b = -alpha h - dh/dx_j xdot_j"),
        (alpha * h + dh_dt, "sign: the row is L_g h u_i >= -alpha h - dh/dt"),
    ]
    outputs(student(h.copy(), dxi.copy(), dxj.copy(), x_i.copy(), xdot_j.copy(), alpha, sharing),
            (f"a ({sharing})", (R, 2), a_want, [
                (-a_want, "sign: the row is L_g h u_i >= b, so a = +L_g h = dh/dx_i g(x_i)"),
                (np.column_stack((dxj[:, :2] @ heading, dxj[:, 2])),
                 "a uses robot i's own partials dh/dx_i: robot j's enter only through its motion"),
                (dxi[:, :2], "robot i is a unicycle: its input is (v, omega), L_g h = [dh/dp . (cos theta, sin theta), "
                             "dh/dtheta]"),
                (np.column_stack((dxi[:, :2] @ heading, np.zeros(R))), "omega turns robot i: the second column of a "
                                                                       "is dh/dtheta"),
            ]), (f"b ({sharing})", (R,), b_want, b_mistakes))


@exercise("11.2", "how fast may robot i close in on a robot coming at it? (non-cooperative; h = 0.6 m, 0.5 m/s, "
                  "alpha = 1)", kind="question")
def closing_speed(answer: Any) -> str:
    # robot i at the left, heading along +x, robot j to its right coming at 0.5 m/s; the closest points on the
    # line of centres: dh/dp_i = (-1, 0), dh/dp_j = (+1, 0); no turning term
    h, alpha = np.array([0.6]), 1.0
    dh_dxi, dh_dxj = np.array([[-1.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]])
    x_i, xdot_j = np.zeros(3), np.array([-0.5, 0.0, 0.0])
    a, b = library_row(h, dh_dxi, dh_dxj, x_i, xdot_j, alpha, "noncooperative")
    a_half, b_half = library_row(h, dh_dxi, dh_dxj, x_i, xdot_j, alpha, "reciprocal")
    speed = float(b[0] / a[0, 0])              # a v >= b with a < 0: v <= b / a
    return number(answer, speed, 1e-3, [
        (float(b_half[0] / a_half[0, 0]), "that is the reciprocal half, alpha h / 2; the non-cooperative row takes "
                                          "the full alpha h and subtracts robot j's approach"),
        (float(alpha * h[0]), "alpha h is the whole budget of the pair; robot j's approach at 0.5 m/s uses part of it"),
        (float(alpha * h[0] + 0.5), "sign: robot j coming closer leaves robot i less, not more"),
    ])


@exercise("11.3", "robot j ignores robot i and keeps its velocity: which of robot i's rows keeps the pair safe?",
          kind="question")
def which_row(answer: Any) -> str:
    return answered_choice(answer, "abc")  # the key and its hints are hidden tests (grading/tests.py)
