"""Checkers of notebook 06 (S2, the unicycle): f and g of eq. (2), the heading error e of eq. (13)
vectorised over many states, a question on what V_d alone asks of omega, and the authors' row selection
(the k rows of smallest h per obstacle)."""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from cbf_lab.barriers import cbf, clf
from cbf_lab.course.exercises import Wrong, answered_choice, exercise, outputs
from cbf_lab.dynamics import Unicycle
from cbf_lab.geometry import frames

DYNAMICS = (
    "cbf_lab.dynamics:Unicycle.f",
    "cbf_lab.dynamics:Unicycle.g",
    "cbf_lab.dynamics:Unicycle.xdot",
    "cbf_lab.dynamics:Unicycle.step",
    "cbf_lab.dynamics:Unicycle.lie_g_h",
)
HEADING = ("cbf_lab.barriers.clf:heading_error", "cbf_lab.barriers.clf:heading_terms", "cbf_lab.barriers.clf:V_theta")


@exercise("06.1", "the unicycle's drift f(x) and input matrix g(x) (eq. 2)", hide=DYNAMICS, cases=25,
          passed="f and g agree with the library on {n} random states")
def f_and_g(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    model = Unicycle(u_max=(2.0, 1.0))
    x = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-math.pi, math.pi)])
    c, s = frames.cos_sin(x[2])
    outputs(student(x.copy()), ("f", (3,), model.f(x), []), ("g", (3, 2), model.g(x), [
        (np.array(((s, 0.0), (c, 0.0), (0.0, 1.0))), "cos and sin swapped: x_dot = v cos(theta), y_dot = v sin(theta)"),
        (np.array(((c, 0.0), (s, 0.0), (0.0, 0.0))), "omega drives theta: theta_dot = omega, g[2, 1] = 1"),
        (np.array(((0.0, c), (0.0, s), (1.0, 0.0))), "the columns are (v, omega) in that order"),
    ]))


@exercise("06.2", "the heading error e of eq. (13) for N states at once (vectorised)", hide=HEADING, cases=10,
          passed="e agrees with the library on {n} random sets of states and goals")
def heading_error(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    N = int(rng.integers(1, 100))
    X = np.column_stack((rng.uniform(-10, 10, (N, 2)), rng.uniform(-math.pi, math.pi, N)))
    goal = rng.uniform(-10, 10, 2)
    want = np.array([clf.heading_error(x, goal) for x in X])
    d = frames.directions(X[:, 2])
    along = d[:, 0] * (goal[0] - X[:, 0]) + d[:, 1] * (goal[1] - X[:, 1])
    outputs(student(X.copy(), goal.copy()), ("e", (N,), want, [
        (-want, "sign: e = cos(theta)(y_d - y) - sin(theta)(x_d - x), the goal's body-frame y coordinate"),
        (along, "that is the goal's distance along the heading (body-frame x); e is the offset across it"),
        (want**2, "that is V_theta = e^2; e itself is asked for"),
    ]))


@exercise("06.3", "with V_d alone and no CBF active, which omega does the QP choose?", kind="question")
def omega_without_heading_clf(answer: Any) -> str:
    return answered_choice(answer, "abc")  # the key and its hints are hidden tests (grading/tests.py)


SELECTION = ("cbf_lab.barriers.cbf:smallest_per_obstacle",)


def _library_mask(h: np.ndarray, obstacle: np.ndarray, k: int) -> np.ndarray:
    """The rows the library keeps, as a mask (the values of h are distinct in every case drawn)."""
    rows = cbf.CBFRows(h, np.zeros_like(h), np.zeros((h.size, 2)), np.zeros_like(h), obstacle)
    return np.isin(h, cbf.smallest_per_obstacle(rows, k).h)


@exercise("06.4", "keep the k rows of smallest h per obstacle (the authors' rows_per_obstacle)", hide=SELECTION,
          cases=12, passed="the mask agrees with the library on {n} random sets of rows")
def keep_rows(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    n_obs = int(rng.integers(1, 5))
    N = int(rng.integers(n_obs, 60))
    obstacle = np.sort(rng.integers(0, n_obs, N)) if i % 2 else rng.integers(0, n_obs, N)
    h = rng.permutation(np.round(rng.uniform(-0.5, 5.0, N), 6) + np.arange(N) * 1e-7)  # distinct values
    k = int(rng.integers(-1, 9)) if i else 0
    want = _library_mask(h, obstacle, k)
    got = np.asarray(student(h.copy(), obstacle.copy(), k))
    if got.shape != (N,):
        raise Wrong(f"return a mask of shape ({N},), one entry per row, got shape {got.shape}")
    if got.dtype != bool:  # the grader reads outputs back as JSON numbers: 0/1 is a mask too
        if not (np.issubdtype(got.dtype, np.number) and np.isin(got, (0, 1)).all()):
            raise Wrong(f"return a boolean mask (True: the row is kept), got dtype {got.dtype}")
        got = got.astype(bool)
    if np.array_equal(got, want):
        return
    if k <= 0:
        raise Wrong(f"k = {k} <= 0 keeps every row (rows_per_obstacle = 0 in the paper's set)")
    overall = np.zeros(N, dtype=bool)
    overall[np.argsort(h)[:k]] = True
    if np.array_equal(got, overall):
        raise Wrong(f"that keeps the {k} smallest rows over all obstacles; keep {k} per obstacle")
    if np.array_equal(got, _library_mask(-h, obstacle, k)):
        raise Wrong("that keeps the rows of largest h; the QP needs the closest points, smallest h")
    bad = int(np.flatnonzero(got != want)[0])
    raise Wrong(f"case {i + 1}: k = {k}, row {bad} (obstacle {obstacle[bad]}, h = {h[bad]:.6g} m): expected "
                f"{bool(want[bad])}, got {bool(got[bad])}")
