"""Checkers of notebook 09 (the exact whole-body CBF): a question that counts the exact rows an obstacle adds, and
the vertex lemma (the distance of two disjoint convex polygons from their vertices) vectorised."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from cbf_lab.barriers.exact_cbf import ExactCBF
from cbf_lab.course.exercises import Wrong, exercise, number
from cbf_lab.geometry import frames
from cbf_lab.geometry.clearance import clearance
from cbf_lab.geometry.shapes import Polygon
from cbf_lab.params import load_params
from cbf_lab.scenario import load_scenario

#: The triangle of the question, in its own frame (m).
TRIANGLE = np.array([[0.0, 0.0], [1.2, 0.0], [0.4, 0.9]])


@exercise("09.1", "how many exact rows does a triangular obstacle add to the QP of the L at every step?", kind="question")
def triangle_rows(answer: Any) -> str:
    scenario = load_scenario("single_integrator")
    params = load_params("paper", "single_integrator")
    robot = scenario.robot_shape("union")
    exact = ExactCBF(scenario.dynamics_model(params), robot, [Polygon(TRIANGLE)])
    rows = exact.rows(scenario.initial_state(), np.array([[6.0, 5.0]]), np.zeros((1, 2)))
    n_parts, n_vertices = len(exact.parts), len(TRIANGLE)
    robot_vertices = sum(len(part.vertices) for part in exact.parts)
    return number(answer, len(rows), 1e-9, [
        (n_vertices * n_parts, "those are rows (a) alone: add rows (b), the robot's vertices in the triangle's field"),
        (robot_vertices, "those are rows (b) alone: add rows (a), the triangle's vertices in each part's RC-ESDF"),
        (n_vertices + robot_vertices, "rows (a) are per part of the robot: each of the L's two rectangles sees the "
                                      "triangle's vertices in its own RC-ESDF"),
        (n_vertices * n_parts + n_vertices * robot_vertices, "rows (b) are the robot's vertices, one row each, in the "
                                                            "one field of the triangle"),
        (16, "16 is a rectangle's count (4 vertices); a triangle has 3"),
        (24, "24 is the paper's M, the sampled CBF's points; the exact rows need no sampling"),
    ])


LEMMA = (
    "cbf_lab.geometry.clearance:clearance",
    "cbf_lab.geometry.clearance:clearance_many",
    "cbf_lab.geometry.shapes:Polygon.sdf",
    "cbf_lab.geometry.shapes:Rectangle.sdf",
)


def _convex(rng: np.random.Generator, centre: np.ndarray, radius: float) -> np.ndarray:
    """A random convex polygon (3-7 vertices on a circle, counter-clockwise), (n, 2) in m."""
    n = int(rng.integers(3, 8))
    step = 2.0 * np.pi / n
    angles = rng.uniform(0.0, 2.0 * np.pi) + step * np.arange(n) + rng.uniform(-0.3, 0.3, n) * step
    return centre + radius * frames.directions(angles)


def _to_edges(points: np.ndarray, vertices: np.ndarray) -> float:
    """Smallest distance from the points (k, 2) to the polygon's edges (a hint's alternative), m.

    Through the library's polygon field (|sdf| is the distance to the boundary), so that the checker
    does not ship a line of the exercise's solution.
    """
    return float(np.abs(Polygon(vertices).sdf(points)[0]).min())


@exercise("09.2", "the distance of two disjoint convex polygons from their vertices (the vertex lemma)", hide=LEMMA,
          cases=15, passed="the distance agrees with the exact clearance on {n} random pairs of disjoint convex polygons")
def polygon_distance(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    r_a, r_b = rng.uniform(0.3, 2.0, 2)
    c_a = rng.uniform(-5.0, 5.0, 2)
    direction = frames.directions(np.array([rng.uniform(0.0, 2.0 * np.pi)]))[0]
    A = _convex(rng, c_a, r_a)           # within r_a of c_a, B within r_b of its centre: disjoint
    B = _convex(rng, c_a + direction * (r_a + r_b + rng.uniform(0.05, 2.0)), r_b)
    want = clearance(Polygon(A), Polygon(B))
    try:
        got = float(student(A.copy(), B.copy()))
    except (TypeError, ValueError):
        raise Wrong("return the distance as one number (a float, in m)") from None
    if not np.isfinite(got):
        raise Wrong(f"case {i + 1}: the distance is a finite number, got {got}")
    if abs(got - want) <= 1e-9 * max(1.0, want):
        return
    hints = [
        (float(np.linalg.norm(A[:, None, :] - B[None], axis=-1).min()), "that is the closest pair of vertices; a "
         "vertex's closest point on the other polygon can lie inside an edge (project onto each edge segment)"),
        (_to_edges(A, B), "only A's vertices against B's edges: the distance can be attained at a vertex of B "
                          "against an edge of A (take the smaller of both directions)"),
        (_to_edges(B, A), "only B's vertices against A's edges: the distance can be attained at a vertex of A "
                          "against an edge of B (take the smaller of both directions)"),
    ]
    same = [abs(got - value) <= 1e-9 * max(1.0, value) and abs(value - want) > 1e-9 for value, _ in hints]
    if same[0] and (same[1] or same[2]):  # both readings fit this case: name both
        raise Wrong(f"case {i + 1}: that is the closest pair of vertices, and one direction's answer: project each "
                    f"vertex onto the other polygon's edge segments, in both directions, and take the smallest")
    for hit, (_, hint) in zip(same, hints):
        if hit:
            raise Wrong(f"case {i + 1}: {hint}")
    raise Wrong(f"case {i + 1}: A = {np.round(A, 3).tolist()}, B = {np.round(B, 3).tolist()}: expected "
                f"{want:.9f} m, got {got:.9f} m")
