"""Checkers of notebook 02 (the RC-ESDF): the circle field (eq. 21), the rectangle field and its
closed-form gradient (eq. 22 corrected, errata 4-5), a hand computation, a question on erratum 6, and
the depth a robot corner reaches behind the gap between two collision points (the sampling limit)."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from cbf_lab.course.exercises import Wrong, answered_choice, exercise, outputs
from cbf_lab.errata import rectangle_sdf_as_printed
from cbf_lab.geometry import sampling_gap
from cbf_lab.geometry.shapes import Circle, Rectangle

#: Every field the solutions could borrow instead of writing eq. (21) or (22).
FIELDS = (
    "cbf_lab.geometry.shapes:Circle.sdf",
    "cbf_lab.geometry.shapes:Rectangle.sdf",
    "cbf_lab.geometry.shapes:Polygon.sdf",
    "cbf_lab.geometry.shapes:Union.sdf",
    "cbf_lab.geometry.shapes:PolygonBatch.sdf",
    "cbf_lab.geometry.shapes:box_field",
    "cbf_lab.geometry.shapes:rectangles_sdf",
    "cbf_lab.geometry.shapes:_polygon_field",
    "cbf_lab.geometry.shapes:signed_distance_to_rings",
    "cbf_lab.errata:rectangle_sdf_as_printed",
    "cbf_lab.geometry.reference:brute_force_sdf",
    "cbf_lab.geometry.reference:rectangle_nonsmooth_distance",
)


@exercise("02.1", "the circle's RC-ESDF and its gradient (eq. 21), vectorised over N points", hide=FIELDS,
          cases=10, passed="h and grad agree with the library on {n} random radii and point sets")
def circle_sdf(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    r = float(rng.uniform(0.1, 2.0))
    q = rng.uniform(-3.0, 3.0, size=(int(rng.integers(1, 200)), 2))
    want_h, want_g = Circle(r).sdf(q)
    norm = np.hypot(q[:, 0], q[:, 1])
    outputs(student(q.copy(), r),
            ("h", (len(q),), want_h, [(norm, "h = |q_b| - r: the radius is missing"),
                                      (norm**2 - r**2, "h is a distance: |q_b| - r, not |q_b|^2 - r^2"),
                                      (-want_h, "sign: h is negative inside the circle, positive outside")]),
            ("grad", (len(q), 2), want_g, [(q, "the gradient of |q_b| is the unit vector q_b / |q_b|"),
                                           (-want_g, "sign: the gradient points away from the centre"),
                                           (2 * q, "that is the gradient of |q_b|^2; h = |q_b| - r")]))


@exercise("02.2", "the rectangle's RC-ESDF (eq. 22 corrected) and its closed-form gradient", hide=FIELDS,
          cases=10, passed="h and grad agree with the library on {n} random rectangles (points inside and outside)")
def rectangle_sdf(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    lr, wr = float(rng.uniform(0.2, 2.0)), float(rng.uniform(0.2, 2.0))
    q = rng.uniform((-3 * lr, -3 * wr), (3 * lr, 3 * wr), size=(int(rng.integers(50, 300)), 2))
    want_h, want_g = Rectangle(lr, wr).sdf(q)
    d = np.abs(q) - (lr, wr)
    squared = np.minimum(np.maximum(d[:, 0], d[:, 1]), 0.0) + (np.maximum(d, 0.0)**2).sum(axis=1)
    outputs(student(q.copy(), lr, wr), ("h", (len(q),), want_h, [
        (rectangle_sdf_as_printed(q, lr, wr), "that is eq. (22) as printed (erratum 4): use |q_x|, |q_y| and "
                                              "the square root in d_out"),
        (squared, "d_out is a distance: take the square root of max(d_x, 0)^2 + max(d_y, 0)^2 (erratum 4)"),
        (-want_h, "sign: h is negative inside the rectangle"),
    ]), ("grad", (len(q), 2), want_g, [
        (np.abs(want_g), "the gradient carries the sign of q: multiply by sign(q_x), sign(q_y)"),
        (np.where(want_h[:, None] < 0, 0.0, want_g), "inside, the gradient is the outward normal of the nearest "
                                                     "edge (erratum 5), not zero"),
        (-want_g, "sign: the gradient points out of the rectangle"),
    ]))


@exercise("02.3", "by hand: h, its gradient and the printed eq. (22) at q_b = (1.3, 0.9) for l_r = 1, w_r = 0.5",
          kind="question")
def by_hand(answer: Any) -> str:
    q = np.array([[1.3, 0.9]])
    h, g = Rectangle(1.0, 0.5).sdf(q)
    want = np.array([h[0], g[0, 0], g[0, 1], rectangle_sdf_as_printed(q, 1.0, 0.5)[0]])
    try:
        a = np.asarray(answer, dtype=float).ravel()
    except (TypeError, ValueError):
        raise Wrong("answer with four numbers [h, dh/dq_x, dh/dq_y, printed]") from None
    if a.shape != (4,):
        raise Wrong("answer with four numbers [h, dh/dq_x, dh/dq_y, printed]")
    names = ("h", "dh/dq_x", "dh/dq_y", "the printed formula's value")
    for i in range(4):
        if abs(a[i] - want[i]) > 1e-3:
            if i == 0 and abs(a[0] - want[0] ** 2) <= 1e-3:
                raise Wrong("h: that is d_out squared (the printed formula's mistake); take the square root")
            raise Wrong(f"{names[i]} is not right yet (to 1e-3)")
    return "correct"


@exercise("02.4", "erratum 6: where is min(h_1, h_2) the exact signed distance of the L?", kind="question")
def union_exact(answer: Any) -> str:
    return answered_choice(answer, "abc")  # the key and its hints are hidden tests (grading/tests.py)


@exercise("02.5", "the depth a robot corner of angle phi reaches between two collision points s apart",
          hide=("cbf_lab.geometry.shapes:Polygon.sdf", "cbf_lab.geometry.sampling_gap:corner_points_h",
                "cbf_lab.geometry.sampling_gap:corner_wedge"), cases=12,
          passed="the depths put both points exactly on the corner's edges (h = 0, library field) in {n} random cases")
def corner_depth(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    N = int(rng.integers(1, 30))
    s = rng.uniform(0.05, 1.0, N)
    phi = rng.uniform(0.6, 2.6, N)
    if N > 2:
        phi[0] = 0.5 * np.pi                                    # the right angle of the L is always among them
    # the library's field at the two points is linear in the depth here: its root from two evaluations
    h0 = np.array([sampling_gap.corner_points_h(0.0, f, si)[1] for si, f in zip(s, phi)])
    h1 = np.array([sampling_gap.corner_points_h(si, f, si)[1] for si, f in zip(s, phi)])
    outputs(student(s.copy(), phi.copy()), ("depth", (N,), -h0 * s / (h1 - h0), [
        (s / 2.0, "s/2 is the depth of a right angle only: a corner of angle phi is 2 d tan(phi/2) wide at depth d"),
        (s / (2.0 * np.tan(phi)), "the half-angle: each edge of the corner makes phi/2 with its bisector"),
        (0.5 * s * np.tan(0.5 * phi), "depth = half-width / tan(phi/2), not times: a sharper corner goes deeper"),
        (s / np.tan(0.5 * phi), "the two points are s apart: each is s/2 from the corner's bisector"),
    ]))
