"""Scenarios from Python: a robot of any simple polygon (or union of rectangles), obstacles that
stand still, move at a constant velocity or follow a function of time.

The constructors check what they are given as a scenario file is checked (:mod:`cbf_lab.scenario`):

- :func:`circle_obstacle`, :func:`rectangle_obstacle`, :func:`polygon_obstacle`: a
  :class:`~cbf_lab.dynamics.MovingObstacle` at a world position, static, with a constant
  ``velocity`` (m/s) or with a ``motion(t) -> (positions, velocities)``;
- :func:`make_scenario`: the :class:`~cbf_lab.scenario.Scenario` of a robot, a goal and those
  obstacles. The robot polygon, its rectangle parts, the goal and the name go through the
  scenario reader (:func:`cbf_lab.scenario.read_scenario_fields`), and the scenario through
  :meth:`Scenario.validate <cbf_lab.scenario.Scenario.validate>`, which checks the obstacles
  against the robot's start pose (no overlap) and the goal (not inside a static one).

Each value is checked with the check a scenario file's value gets (:mod:`cbf_lab.config`), and
refused with its message, naming the function and the obstacle (``<circle_obstacle 'c'>: key
'radius' = -1.0: ...``). Lists, tuples and arrays are taken alike.

A time-function obstacle's track and velocity are checked when a run starts
(:func:`cbf_lab.preflight.check_run` over the run's time grid). Give the result to
:func:`cbf_lab.simulation.simulate`, with ``dynamics=`` for a model of your own
(``docs/own_model.md``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cbf_lab.config import (
    check_boxes, check_label, check_point, check_radius, check_size, check_velocity, polygon_shape,
)
from cbf_lab.dynamics import Motion, MovingObstacle
from cbf_lab.errors import ScenarioError, ShapeError
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Shape
from cbf_lab.lazy import lazy_import
from cbf_lab.scenario import FILE_KEYS, Scenario, checked_scenario, read_scenario_fields

shapely = lazy_import("shapely")

__all__ = ["circle_obstacle", "rectangle_obstacle", "polygon_obstacle", "make_scenario"]


def _source(function: str, name: object) -> str:
    """The "file" of a constructor's messages, ``<circle_obstacle 'c'>``, once the name is checked."""
    check_label(name, f"<{function}>", "name")
    return f"<{function} {name!r}>"


def _place(file: str, shape: Shape, position: np.ndarray, velocity: object, motion: Motion | None,
           name: str) -> MovingObstacle:
    """The obstacle of ``shape`` at ``position`` (static or at ``velocity``), or following ``motion``."""
    if motion is None:
        velocity = np.zeros(2) if velocity is None else check_velocity(velocity, file, "velocity")
        return MovingObstacle(shape, position, velocity, name=name)
    if velocity is not None:
        raise ScenarioError(file, "velocity", velocity,
                            "a motion function gives the velocity; give velocity or motion, not both")
    obs = MovingObstacle.following(shape, motion, name)
    if not np.allclose(obs.position, position, rtol=0.0, atol=1e-9):
        raise ScenarioError(file, "motion", getattr(motion, "__qualname__", motion),
                            f"starts at {obs.position.tolist()}, not at the obstacle's position {position.tolist()}; "
                            f"give the position motion(0) has")
    return obs


def circle_obstacle(center: Sequence[float], radius: float, *, velocity: Sequence[float] | None = None,
                    motion: Motion | None = None, name: str = "circle") -> MovingObstacle:
    """A circular obstacle.

    Parameters
    ----------
    center : sequence of float
        (2,) the centre at t = 0 (its reference point), metres.
    radius : float
        Metres, > 0.
    velocity : sequence of float or None
        (2,) constant velocity, m/s; None: static (or the motion's).
    motion : callable or None
        ``motion(t) -> (positions, velocities)`` of the centre, vectorised over t (T,) in s,
        both results (T, 2) in metres and m/s (:meth:`MovingObstacle.following`); it must start
        at ``center``.
    name : str
        Label for plots and reports.

    Returns
    -------
    MovingObstacle

    Raises
    ------
    ScenarioError
        As a scenario file's circle is refused (a centre or velocity that is not 2 finite
        numbers within +-MAX_COORDINATE, a radius that is not a positive finite number, a bad
        name), both ``velocity`` and ``motion``, or a motion that does not start at ``center``.
    """
    file = _source("circle_obstacle", name)
    position = check_point(center, file, "center")
    return _place(file, Circle(check_radius(radius, file, "radius")), position, velocity, motion, name)


def rectangle_obstacle(center: Sequence[float], size: Sequence[float], *, velocity: Sequence[float] | None = None,
                       motion: Motion | None = None, name: str = "rectangle") -> MovingObstacle:
    """An axis-aligned rectangular obstacle (it translates, never turns).

    Parameters
    ----------
    center : sequence of float
        (2,) the centre at t = 0, metres.
    size : sequence of float
        (2,) length (along x) and width (along y), metres, > 0.
    velocity, motion, name
        As in :func:`circle_obstacle`.

    Returns
    -------
    MovingObstacle

    Raises
    ------
    ScenarioError
        As :func:`circle_obstacle`, and a size that is not 2 positive finite numbers (or too
        thin a rectangle).
    """
    file = _source("rectangle_obstacle", name)
    position = check_point(center, file, "center")
    length, width = check_size(size, file, "size")
    try:
        shape = Rectangle(length / 2, width / 2)
    except ShapeError as exc:  # too thin to have a normal
        raise ScenarioError(file, "size", [float(length), float(width)], str(exc)) from None
    return _place(file, shape, position, velocity, motion, name)


def polygon_obstacle(vertices: Sequence[Sequence[float]], *, velocity: Sequence[float] | None = None,
                     motion: Motion | None = None, name: str = "polygon") -> MovingObstacle:
    """A polygonal obstacle: any simple polygon, its reference point the mean of its vertices.

    Parameters
    ----------
    vertices : sequence of (x, y)
        (V, 2) world vertices at t = 0, counter-clockwise, metres.
    velocity : sequence of float or None
        (2,) constant velocity, m/s.
    motion : callable or None
        As in :func:`circle_obstacle`, for the vertex mean (it must start there).
    name : str
        Label.

    Returns
    -------
    MovingObstacle

    Raises
    ------
    ScenarioError
        As a scenario file's polygon is refused: not (V, 2) finite numbers, too many vertices,
        not simple, clockwise or degenerate (the message of
        :class:`~cbf_lab.geometry.shapes.Polygon`); and as :func:`circle_obstacle`.
    """
    file = _source("polygon_obstacle", name)
    v, _ = polygon_shape(vertices, file, "vertices")
    position = v.mean(axis=0)
    return _place(file, Polygon(v - position), position, velocity, motion, name)


def make_scenario(
    name: str,
    *,
    goal: Sequence[float],
    robot_vertices: Sequence[Sequence[float]] | None = None,
    robot_parts: Sequence[Sequence[float]] | None = None,
    heading: float = 0.0,
    obstacles: Sequence[MovingObstacle] = (),
    dynamics: str = "unicycle",
    title: str | None = None,
    snapshot_times: Sequence[float] = (),
    cbf: str | None = None,
) -> Scenario:
    """A scenario built in Python, checked as a scenario file is.

    Parameters
    ----------
    name : str
        Identifier (file names).
    goal : sequence of float
        (2,) goal of the reference point, metres.
    robot_vertices : sequence of (x, y) or None
        (V, 2) the robot polygon drawn at heading 0 where it starts, counter-clockwise, metres;
        its reference point is the mean of the vertices. None: the outline of ``robot_parts``.
    robot_parts : sequence of (xmin, ymin, xmax, ymax) or None
        Rectangles (same frame) whose union is the robot: the paper's RC-ESDF
        (``body_model = "union"``). None: no parts (use ``body_model = "polygon"``).
    heading : float
        Start heading, rad: turns the robot about its reference point.
    obstacles : sequence of MovingObstacle
        From :func:`circle_obstacle`, :func:`rectangle_obstacle`, :func:`polygon_obstacle`
        (or :class:`~cbf_lab.dynamics.MovingObstacle` directly).
    dynamics : {"single_integrator", "unicycle"}
        The paper's robot for a run without ``dynamics=`` (and the parameter table it reads).
    title : str or None
        For plots; None: the name.
    snapshot_times : sequence of float
        Times of the snapshot figure, s.
    cbf : {"sampled", "exact"} or None
        The scenario's own CBF method.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Anything a scenario file would be refused for (a bad name, polygon, parts that do not
        make up the polygon, a goal inside a static obstacle, an obstacle overlapping the robot
        at the start; with the file's keys, e.g. ``goal.position``), no robot at all, parts
        whose union is not one polygon without holes, or an obstacle that is not a
        MovingObstacle.
    """
    file = f"<make_scenario {name!r}>"
    if robot_vertices is None:
        if robot_parts is None or not len(robot_parts):
            raise ScenarioError(file, FILE_KEYS["robot_vertices"], None,
                                "give the robot polygon, its rectangle parts, or both")
        boxes = check_boxes(robot_parts, file, FILE_KEYS["robot_parts"])
        union = shapely.union_all(shapely.box(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]))
        if union.geom_type != "Polygon" or len(union.interiors):
            raise ScenarioError(file, FILE_KEYS["robot_parts"], boxes.tolist(),
                                "the union of the parts is not one polygon without holes; give robot_vertices")
        ring = np.asarray(union.simplify(0.0).exterior.coords)[:-1]
        x, y = ring[:, 0], ring[:, 1]
        if float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) < 0:  # twice the signed area
            ring = ring[::-1]  # counter-clockwise, as the scenario reader wants
        robot_vertices = ring
    robot: dict = {"vertices": robot_vertices, "heading": heading}
    if robot_parts is not None:
        robot["parts"] = robot_parts
    data = {"name": name, "title": name if title is None else title, "dynamics": dynamics, "robot": robot,
            "goal": {"position": goal}, "snapshot_times": snapshot_times}
    if cbf is not None:
        data["cbf"] = cbf
    values, shown = read_scenario_fields(data, file)
    values["obstacles"] = obstacles if isinstance(obstacles, (list, tuple)) else tuple(obstacles)
    return checked_scenario(file, values, shown)
