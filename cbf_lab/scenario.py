"""Scenarios: the robot, its goal and the obstacles, read from TOML (``data/scenarios/``).

A scenario file has the keys below (see ``data/scenarios/single_integrator.toml``)::

    name = "..."                      # identifier, used for output file names
    title = "..."                     # optional, for plots
    dynamics = "single_integrator"    # or "unicycle"
    snapshot_times = [0.0, 2.3, ...]  # optional, s, each >= 0, at most 8 of them (Fig. 2 / Fig. 4)
    cbf = "exact"                     # optional: this scenario's CBF method, overriding the
                                      # parameter set's ("sampled" or "exact")

    [robot]
    vertices = [[x, y], ...]          # the robot drawn at heading 0, CCW, metres
    parts = [[xmin, ymin, xmax, ymax], ...]  # optional: rectangles, same frame, whose union is the polygon
    heading = 0.0                     # start heading, rad: turns the robot about its reference point

    [goal]
    position = [x, y]                 # the goal of the reference point, metres (no heading: see below)

    [[obstacles]]
    name = "..."
    shape = "circle"                  # center = [x, y], radius = r
    # or shape = "polygon"            # vertices = [[x, y], ...] (CCW); reference point = vertex mean
    # or shape = "rectangle"          # center = [x, y], size = [length, width]
    velocity = [vx, vy]               # optional, m/s (default static)
    acceleration = [ax, ay]           # optional, m/s^2
    stop = { axis = "x", op = "<=", value = 0.5 }   # optional

Frames
    ``vertices`` and ``parts`` are body-frame geometry: the robot as it stands at heading 0,
    placed where it starts. The reference point p (the point the CLFs steer to the goal) is
    the mean of the vertices, as in the authors' configuration, and is the start position;
    ``[robot].heading`` turns the whole robot (vertices and parts alike) about p. So any start
    heading works with either body model ("union" of the parts or the "polygon").

The goal has no heading
    The controller of eq. (24) steers the position only: V_d (eq. 12) drives p to the goal
    and V_theta (eq. 13) turns the robot's x axis towards the goal position. Nothing steers
    to a final heading, so ``[goal].heading`` is refused (with a message saying it is not
    used) rather than read and ignored; :attr:`Scenario.goal` is the (2,) goal position.

Checks
    Every error names the file, the key and the value: a missing or unknown key (with a
    did-you-mean), a wrong type, NaN or an infinite number, a coordinate beyond
    :data:`~cbf_lab.config.MAX_COORDINATE`, more than :data:`~cbf_lab.config.MAX_SNAPSHOT_TIMES`
    snapshot times (the panels of the snapshot figure), a bad shape, ``parts`` whose union is not the
    polygon of ``vertices`` (to :data:`PARTS_TOLERANCE`), a goal inside a static obstacle, or
    an obstacle that starts overlapping the robot. What needs the parameters too (the horizon,
    the sizes, the dynamics of the parameter set, a goal an obstacle covers at the end) is
    checked by :func:`cbf_lab.preflight.check_run` before a run allocates anything.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from cbf_lab.config import (
    BODY_MODELS, CBF_METHODS, DYNAMICS, MAX_COORDINATE, MAX_SNAPSHOT_TIMES, OBSTACLE_SHAPES, STOP_AXES, STOP_OPS, Table, check_choice,
)
from cbf_lab.dynamics import ROBOT_MODELS, MovingObstacle, RobotModel, StopRule
from cbf_lab.errors import ScenarioError, ShapeError
from cbf_lab.files import safe_name
from cbf_lab.geometry.clearance import clearance
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Shape, Union
from cbf_lab.params import SCENARIOS_DIR, Params, read_toml
from cbf_lab.lazy import lazy_import

shapely = lazy_import("shapely")  # imported on first use, not by `import cbf_lab` (issue 12)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop problem: robot shape and start, goal, obstacles.

    Attributes
    ----------
    name : str
        Identifier (used for file names).
    title : str
        Human-readable title.
    dynamics : {"single_integrator", "unicycle"}
        Robot model.
    robot_vertices : numpy.ndarray
        (V, 2) robot polygon in the body frame (relative to the reference point, heading 0), CCW.
    robot_parts : tuple of numpy.ndarray
        Rectangles [xmin, ymin, xmax, ymax] in the body frame whose union is the robot (may be empty).
    start : numpy.ndarray
        (2,) start position of the reference point, metres.
    start_heading : float
        rad.
    goal : numpy.ndarray
        (2,) goal position (x_d, y_d) of the reference point, metres (the controller has no goal heading).
    obstacles : tuple of MovingObstacle
    snapshot_times : tuple of float
        Times of the paper's snapshot figure, s.
    source : str
        File the scenario came from.
    cbf : {"sampled", "exact"} or None
        The scenario's own CBF method; None (the default) leaves it to the parameters.
        :func:`cbf_lab.simulate.simulate` takes a per-call ``cbf`` that overrides both.
    """

    name: str
    title: str
    dynamics: str
    robot_vertices: np.ndarray
    robot_parts: tuple[np.ndarray, ...]
    start: np.ndarray
    start_heading: float
    goal: np.ndarray
    obstacles: tuple[MovingObstacle, ...]
    snapshot_times: tuple[float, ...] = ()
    source: str = "<dict>"
    cbf: str | None = None

    def robot_shape(self, model: str = "union") -> Shape:
        """The robot's RC-ESDF shape in its body frame.

        Parameters
        ----------
        model : {"union", "polygon"}
            "union": the union of the rectangle parts, h = min_i h_i (the paper's L);
            "polygon": the exact polygon of the vertices.
        """
        if model == "union":
            if not self.robot_parts:
                raise ScenarioError(self.source, "robot.parts", None,
                                    "body_model 'union' needs [robot].parts; give them or use body_model = 'polygon'")
            return Union([Rectangle.from_bounds(*part) for part in self.robot_parts])
        if model == "polygon":
            return Polygon(self.robot_vertices)
        check_choice(model, self.source, "body_model", BODY_MODELS)
        raise AssertionError(model)  # pragma: no cover - check_choice refused it

    def dynamics_model(self, params: Params) -> RobotModel:
        """The dynamics object with the bounds of ``params``."""
        cls = ROBOT_MODELS[self.dynamics]
        if self.dynamics == "single_integrator":
            return cls(u_max=params.u_max, heading=self.start_heading)
        return cls(u_max=params.u_max)

    def initial_state(self) -> np.ndarray:
        """(n,) start state: (x, y) or (x, y, theta)."""
        if self.dynamics == "single_integrator":
            return self.start.copy()
        return np.array([self.start[0], self.start[1], self.start_heading])


_TOP_KEYS = {"name", "title", "dynamics", "snapshot_times", "robot", "goal", "obstacles", "cbf"}
_ROBOT_KEYS = {"vertices", "parts", "heading"}
_GOAL_KEYS = {"position"}
_GOAL_REFUSED = {
    "heading": "is not used: the controller has no goal heading (V_d of eq. (12) steers the reference point to "
               "the goal position, V_theta of eq. (13) turns the robot towards that position), so the robot "
               "ends with whatever heading it arrives with; remove the key",
}
_MOTION_KEYS = {"name", "shape", "velocity", "acceleration", "stop"}
_OBSTACLE_KEYS = {
    "circle": _MOTION_KEYS | {"center", "radius"},
    "polygon": _MOTION_KEYS | {"vertices"},
    "rectangle": _MOTION_KEYS | {"center", "size"},
}
#: The union of ``[robot].parts`` must match the polygon of ``[robot].vertices`` to this many
#: metres: the Hausdorff distance of the two outlines, and the area one covers and the other
#: does not, divided by the perimeter.
PARTS_TOLERANCE = 1e-6


def scenario_from_mapping(data: Mapping[str, Any], file: str = "<dict>") -> Scenario:
    """Build and validate a :class:`Scenario` from a parsed scenario file.

    Parameters
    ----------
    data : mapping
        Parsed TOML (see the module docstring for the keys).
    file : str
        Name used in error messages.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        On any missing, unknown or mistyped key, NaN or infinite number, bad shape,
        ``[robot].parts`` that do not make up ``[robot].vertices``, a ``[goal].heading``,
        a goal inside a static obstacle, or an obstacle overlapping the robot at the start.
    """
    top = Table(data, file)
    top.allow(_TOP_KEYS)
    name = safe_name(top.string("name"), file)
    title = top.string("title", name)
    dynamics = top.choice("dynamics", DYNAMICS)
    snapshots = top.numbers("snapshot_times", (), min=0.0, unit="s")
    if len(snapshots) > MAX_SNAPSHOT_TIMES:
        raise ScenarioError(file, "snapshot_times", list(snapshots),
                            f"{len(snapshots)} times, but the snapshot figure has at most {MAX_SNAPSHOT_TIMES} panels "
                            f"((a) to (h); MAX_SNAPSHOT_TIMES in cbf_lab/config.py); keep at most {MAX_SNAPSHOT_TIMES}")
    cbf = top.choice("cbf", CBF_METHODS, None)

    robot = top.table("robot")
    robot.allow(_ROBOT_KEYS)
    vertices = robot.polygon("vertices")
    heading = robot.finite_float("heading", 0.0, unit="rad")
    parts = robot.boxes("parts", np.zeros((0, 4)))
    # Body frame: relative to the reference point (the vertex mean); vertices and parts are the
    # robot drawn at heading 0, and the start heading turns both about the reference point.
    start = vertices.mean(axis=0)
    vertices_b = vertices - start
    parts_b = parts - np.tile(start, 2)
    if len(parts):
        _check_parts_cover(file, vertices_b, parts_b, parts)

    goal_t = top.table("goal")
    goal_t.allow(_GOAL_KEYS, _GOAL_REFUSED)
    goal = goal_t.vector("position", 2)

    obstacles = tuple(_obstacle(t) for t in top.tables("obstacles"))

    scenario = Scenario(
        name=name, title=title, dynamics=dynamics, robot_vertices=vertices_b, robot_parts=tuple(parts_b),
        start=start, start_heading=heading, goal=goal, obstacles=obstacles, snapshot_times=snapshots, source=file,
        cbf=cbf,
    )
    robot_w = Polygon(vertices_b).transformed(start, heading)
    for i, obs in enumerate(obstacles):
        placed = obs.shape.transformed(obs.position, 0.0)
        gap = clearance(robot_w, placed)
        if gap < 0:
            raise ScenarioError(file, f"obstacles[{i}]", obs.name,
                                f"starts overlapping the robot (clearance {gap:.3g} m); move it away from the robot's start pose")
        if obs.is_static and placed.sdf(goal[None, :])[0][0] < 0:
            raise ScenarioError(file, "goal.position", goal.tolist(),
                                f"lies inside the static obstacle obstacles[{i}] ({obs.name!r}): the robot can never "
                                f"arrive; move the goal or the obstacle")
    return scenario


def _check_parts_cover(file: str, vertices_b: np.ndarray, parts_b: np.ndarray, parts: np.ndarray) -> None:
    """Refuse ``[robot].parts`` whose union is not the polygon of ``[robot].vertices``."""
    union = shapely.union_all([shapely.box(*box) for box in parts_b])
    polygon = shapely.Polygon(vertices_b)
    # Discrete Hausdorff distance of the outlines, densified so that edges count, not only vertices;
    # and the area either one has and the other has not (a gap between parts has no far vertex).
    gap = float(shapely.hausdorff_distance(union.boundary, polygon.boundary, densify=0.01))
    uncovered = float(polygon.difference(union).area)
    outside = float(union.difference(polygon).area)
    if not (gap <= PARTS_TOLERANCE and uncovered + outside <= PARTS_TOLERANCE * polygon.length):
        raise ScenarioError(
            file, "robot.parts", parts.tolist(),
            f"the union of the parts is not the robot polygon [robot].vertices (outlines {gap:.3g} m apart; "
            f"{uncovered:.3g} m^2 of the robot uncovered, {outside:.3g} m^2 of parts outside it): the CBF would "
            f"protect a different robot; give parts whose union is the polygon, in the same frame as the vertices")


def _obstacle(t: Table) -> MovingObstacle:
    kind = t.choice("shape", OBSTACLE_SHAPES)
    t.allow(_OBSTACLE_KEYS[kind])
    name = t.string("name", t.path)
    try:
        if kind == "circle":
            position = t.vector("center", 2)
            radius = t.finite_float("radius", positive=True, max=MAX_COORDINATE, unit="metres")
            shape: Shape = Circle(radius)
        elif kind == "rectangle":
            position = t.vector("center", 2)
            size = t.vector("size", 2, positive=True, unit="metres, length and width")
            shape = Rectangle(size[0] / 2, size[1] / 2)
        else:
            vertices = t.polygon("vertices")
            position = vertices.mean(axis=0)
            shape = Polygon(vertices - position)
    except ShapeError as exc:  # e.g. a rectangle too thin to have a normal
        raise ScenarioError(t.file, t.path, name, str(exc)) from None
    velocity = t.vector("velocity", 2, np.zeros(2), unit="m/s")
    acceleration = t.vector("acceleration", 2, np.zeros(2), unit="m/s^2")
    stop = None
    if "stop" in t:
        st = t.table("stop", "{axis, op, value}")
        st.allow({"axis", "op", "value"})
        axis = st.choice("axis", STOP_AXES)
        op = st.choice("op", STOP_OPS)
        stop = StopRule(STOP_AXES.index(axis), op, st.finite_float("value", unit="metres"))
    return MovingObstacle(shape, position, velocity, acceleration, stop, name)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (a file in ``data/scenarios/``) or from a TOML path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        E.g. ``"single_integrator"``, ``"unicycle"`` or ``"my/scenario.toml"``.

    Returns
    -------
    Scenario
    """
    path, data = read_toml(name_or_path, SCENARIOS_DIR, "scenario")
    return scenario_from_mapping(data, str(path))
