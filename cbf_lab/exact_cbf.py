"""An exact whole-body CBF for polygons and circles: no sampling gap (beyond the paper).

The paper keeps every *sampled point of an obstacle* out of the robot. Nothing keeps the
robot's own corners out of the obstacle, so a convex corner of the robot can push in
between two samples with every sampled h >= 0 (C12; paper-facts.md section 5). This
module builds, for each part P of the robot (each rectangle of the paper's L, or the whole
polygon) and each obstacle O, two kinds of rows:

(a) **obstacle vertices in the part's RC-ESDF**: the paper's rows of eq. (18), but on the
    vertices of O only (:func:`cbf_lab.cbf.point_rows`). A circle obstacle gives one row,
    its centre, with h = RC-ESDF(centre) - radius, which is exactly the distance between
    the circle and the part.

(b) **robot vertices in the obstacle's field**: each vertex v_b of P, at the world point
    v_w = p + R(theta) v_b, is measured in the obstacle's own signed distance field
    sdf_O, in the obstacle frame that translates with O (reference point o(t), velocity v_o):

        h      = sdf_O(v_w - o(t)),                 g = grad sdf_O (world axes)
        dh/dp  = g
        dh/dtheta = g . R'(theta) v_b,              R' = [[-sin, -cos], [cos, -sin]]
        dh/dt  = -g . v_o

Why this is exact
-----------------
For two disjoint simple polygons A and B (convex or not) the distance between them is the
smallest distance between an edge of A and an edge of B, and the distance between two
segments that do not cross is always attained at an endpoint of one of them. So

    dist(A, B) = min( min_{a in vert(A)} dist(a, B), min_{b in vert(B)} dist(b, A) ),

which is the smallest h over the rows (a) and (b). While all rows stay >= 0 the polygons
stay disjoint: two polygons that start apart can only come to overlap by first touching,
and at the first touch some vertex lies on the other's boundary, i.e. some row is 0. The
CBF conditions (one per row, each a valid CBF on its own smooth piece) keep every row
>= 0 in continuous time, so the robot never overlaps the obstacle, whatever the sampling.

Per-part rows matter for a union: a CBF on min(h_1, h_2) has a kink where the parts meet
and its first-order condition lets an obstacle's corner slide into the notch of the L.

Near contact several vertices tie (an edge of the robot parallel to an edge of the
obstacle: both end vertices of one edge are at the same distance). Every tied row is in
the QP at once, so the constraint set is the intersection of their half-planes: a little
conservative, never unsafe. The field gradient of a vertex that sits exactly on the
medial axis of a shape (equidistant from two edges) switches between the two normals;
the row set is still correct on either side, but the QP can chatter there.

In discrete time (forward Euler at dt = 0.1 s) the continuous-time guarantee can be
broken by up to O(dt^2) per step; :class:`ExactCBF` offers a ``discrete_guard`` that
adds the step's worst-case second-order motion to the margin (see its docstring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .cbf import CBFRows, concatenate, point_rows
from .dynamics import RobotModel
from .shapes import Circle, Shape, Union


def robot_vertex_rows(
    model: RobotModel,
    x: np.ndarray,
    vertices_b: np.ndarray,
    obstacle_shape: Shape,
    obstacle_position: np.ndarray,
    obstacle_velocity: np.ndarray,
    obstacle: int,
    offset: float = 0.0,
    include_dh_dt: bool = True,
) -> CBFRows:
    """Rows (b): the robot's vertices in one obstacle's signed distance field.

    Parameters
    ----------
    model : RobotModel
        Robot dynamics.
    x : numpy.ndarray
        (n,) robot state.
    vertices_b : numpy.ndarray
        (V, 2) robot (part) vertices in the body frame, metres.
    obstacle_shape : Shape
        Obstacle shape in its own frame (relative to its reference point).
    obstacle_position : numpy.ndarray
        (2,) obstacle reference point o(t), metres.
    obstacle_velocity : numpy.ndarray
        (2,) its velocity v_o, m/s.
    obstacle : int
        Obstacle index stored in the rows.
    offset : float
        Safety margin subtracted from h, metres.
    include_dh_dt : bool
        Include dh/dt = -g . v_o.

    Returns
    -------
    CBFRows
        V rows.
    """
    p, theta = model.pose(x)
    c, s = math.cos(theta), math.sin(theta)
    R = np.array(((c, -s), (s, c)))
    v_w = vertices_b @ R.T + p
    h, g = obstacle_shape.sdf(v_w - obstacle_position)
    # dh/dtheta = g . R'(theta) v_b with R' v_b = (-s vx - c vy, c vx - s vy)
    dR_v = vertices_b @ np.array(((-s, c), (-c, -s)))
    dh_dtheta = g[:, 0] * dR_v[:, 0] + g[:, 1] * dR_v[:, 1]
    Lgh = model.lie_g_h(x, g, dh_dtheta)
    Lfh = np.zeros_like(h) if model.drift_free else np.column_stack((g, dh_dtheta))[:, : model.n] @ model.f(x)
    if include_dh_dt:
        dh_dt = -(g @ obstacle_velocity)
    else:
        dh_dt = np.zeros_like(h)
    return CBFRows(h - offset, Lfh, Lgh, dh_dt, np.full(h.shape[0], obstacle))


@dataclass
class ExactCBF:
    """Row builder of the exact whole-body CBF for one robot and a list of obstacles.

    Parameters
    ----------
    model : RobotModel
    robot : Shape
        Robot shape in its body frame: a Union (each part gets its own rows) or a single
        polygonal shape.
    obstacles : list of Shape
        Obstacle shapes in their own frames (polygons, rectangles or circles).
    margin : float
        Safety margin subtracted from every row, metres.
    include_dh_dt : bool
        Include the time-varying terms.
    discrete_guard : float
        Extra margin in metres added to every row to cover what one forward-Euler step
        can lose against the continuous-time condition (0: none). A value sized from the
        step and the speeds is ``dt * (v_max_robot + v_max_obstacle)`` scaled by a factor
        (see the study in :mod:`cbf_lab.study`).
    """

    model: RobotModel
    robot: Shape
    obstacles: list[Shape]
    margin: float = 0.0
    include_dh_dt: bool = True
    discrete_guard: float = 0.0

    def __post_init__(self) -> None:
        self.parts = list(self.robot.parts) if isinstance(self.robot, Union) else [self.robot]
        self.part_vertices = [part.vertices for part in self.parts]
        # Rows (a): each obstacle's vertices (or a circle's centre with offset r).
        local, owner, offset = [], [], []
        self._vertex_obstacles = []
        for i, shape in enumerate(self.obstacles):
            if isinstance(shape, Circle):
                local.append(np.asarray(shape.center, dtype=float).reshape(1, 2))
                offset.append(np.array([shape.radius]))
            else:
                verts = shape.vertices
                local.append(verts)
                offset.append(np.zeros(len(verts)))
                self._vertex_obstacles.append(i)
            owner.append(np.full(len(local[-1]), i))
        self.local = np.vstack(local) if local else np.zeros((0, 2))
        self.owner = np.concatenate(owner) if owner else np.zeros(0, dtype=int)
        self.offset = (np.concatenate(offset) if offset else np.zeros(0)) + self.margin + self.discrete_guard

    def rows(self, x: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> CBFRows:
        """All rows at state x with the obstacles at ``positions`` (n_obs, 2), moving at ``velocities``."""
        q_w = self.local + positions[self.owner]
        v_w = velocities[self.owner]
        out = []
        extra = self.margin + self.discrete_guard
        for part, verts in zip(self.parts, self.part_vertices):
            out.append(point_rows(self.model, part, x, q_w, v_w, self.owner, self.offset, self.include_dh_dt))
            for i in self._vertex_obstacles:
                out.append(robot_vertex_rows(self.model, x, verts, self.obstacles[i], positions[i], velocities[i],
                                             i, extra, self.include_dh_dt))
        return concatenate(out)
