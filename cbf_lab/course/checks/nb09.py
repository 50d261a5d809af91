"""Checker of notebook 09 (the exact whole-body CBF): a question that counts the exact rows an obstacle adds."""

from __future__ import annotations

from typing import Any

import numpy as np

from cbf_lab.barriers.exact_cbf import ExactCBF
from cbf_lab.course.exercises import exercise, number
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
