"""Scenarios from Python: a robot of any simple polygon (or union of rectangles), obstacles that
stand still, move at a constant velocity or follow a function of time.

The constructors check what they are given as a scenario file is checked (:mod:`cbf_lab.scenario`):

- :func:`circle_obstacle`, :func:`rectangle_obstacle`, :func:`polygon_obstacle`: a
  :class:`~cbf_lab.dynamics.MovingObstacle` at a world position, static, with a constant
  ``velocity`` (m/s) or with a ``motion(t) -> (positions, velocities)``;
- :func:`make_scenario`: the :class:`~cbf_lab.scenario.Scenario` of a robot, a goal and those
  obstacles. The robot polygon, its rectangle parts, the goal and the name go through the
  scenario reader (:func:`cbf_lab.scenario.scenario_from_mapping`); the obstacles are checked
  against the robot's start pose (no overlap) and the goal (not inside a static one).

A time-function obstacle's track and velocity are checked when a run starts
(:func:`cbf_lab.preflight.check_run` over the run's time grid). Give the result to
:func:`cbf_lab.simulate.simulate`, with ``dynamics=`` for a model of your own
(``docs/own_model.md``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cbf_lab.dynamics import Motion, MovingObstacle
from cbf_lab.errors import ScenarioError
from cbf_lab.geometry.clearance import clearance
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Shape
from cbf_lab.lazy import lazy_import
from cbf_lab.scenario import Scenario, scenario_from_mapping

shapely = lazy_import("shapely")

__all__ = ["circle_obstacle", "rectangle_obstacle", "polygon_obstacle", "make_scenario"]


def _place(shape: Shape, position: np.ndarray, velocity: object, motion: Motion | None, name: str) -> MovingObstacle:
    """The obstacle of ``shape`` at ``position`` (static or at ``velocity``), or following ``motion``."""
    if motion is None:
        return MovingObstacle(shape, position, np.zeros(2) if velocity is None else velocity, name=name)
    if velocity is not None:
        raise ScenarioError(f"<obstacle {name!r}>", "velocity", velocity,
                            "a motion function gives the velocity; give velocity or motion, not both")
    obs = MovingObstacle.following(shape, motion, name)
    if not np.allclose(obs.position, position, rtol=0.0, atol=1e-9):
        raise ScenarioError(f"<obstacle {name!r}>", "motion", getattr(motion, "__qualname__", motion),
                            f"starts at {obs.position.tolist()}, not at the obstacle's position {list(position)}; "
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
    ShapeError
        A radius that is not a positive finite number.
    ScenarioError
        Both ``velocity`` and ``motion``, or a motion that does not start at ``center``.
    ValueError
        A centre or velocity that is not 2 finite numbers.
    """
    return _place(Circle(radius), np.asarray(center, dtype=float), velocity, motion, name)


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
    """
    length, width = (float(v) for v in size)
    return _place(Rectangle(length / 2, width / 2), np.asarray(center, dtype=float), velocity, motion, name)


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
    ShapeError
        A polygon that is not simple, clockwise, degenerate or not finite.
    """
    v = np.asarray(vertices, dtype=float)
    Polygon(v)  # the checks, with the vertices as given
    position = v.mean(axis=0)
    return _place(Polygon(v - position), position, velocity, motion, name)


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
        at the start), no robot at all, parts whose union is not one polygon without holes, or
        an obstacle that is not a MovingObstacle.
    """
    file = f"<make_scenario {name!r}>"
    if robot_vertices is None:
        if not robot_parts:
            raise ScenarioError(file, "robot_vertices", None, "give the robot polygon, its rectangle parts, or both")
        union = shapely.union_all([shapely.box(*box) for box in robot_parts])
        if union.geom_type != "Polygon" or len(union.interiors):
            raise ScenarioError(file, "robot_parts", [list(b) for b in robot_parts],
                                "the union of the parts is not one polygon without holes; give robot_vertices")
        ring = np.asarray(union.simplify(0.0).exterior.coords)[:-1]
        x, y = ring[:, 0], ring[:, 1]
        if float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) < 0:  # twice the signed area
            ring = ring[::-1]  # counter-clockwise, as the scenario reader wants
        robot_vertices = ring.tolist()
    robot: dict = {"vertices": [list(map(float, v)) for v in robot_vertices], "heading": float(heading)}
    if robot_parts:
        robot["parts"] = [list(map(float, b)) for b in robot_parts]
    data = {"name": name, "title": title or name, "dynamics": dynamics, "robot": robot,
            "goal": {"position": [float(v) for v in goal]}, "snapshot_times": [float(t) for t in snapshot_times]}
    if cbf is not None:
        data["cbf"] = cbf
    base = scenario_from_mapping(data, file)
    obstacles = tuple(obstacles)
    robot_w = Polygon(base.robot_vertices).transformed(base.start, base.start_heading)
    for i, obs in enumerate(obstacles):
        if not isinstance(obs, MovingObstacle):
            raise ScenarioError(file, f"obstacles[{i}]", obs, "is not a MovingObstacle; build it with "
                                                             "circle_obstacle, rectangle_obstacle or polygon_obstacle")
        placed = obs.shape.transformed(obs.position, 0.0)
        gap = clearance(robot_w, placed)
        if gap < 0:
            raise ScenarioError(file, f"obstacles[{i}]", obs.name,
                                f"starts overlapping the robot (clearance {gap:.3g} m); move it away from the robot's "
                                f"start pose")
        if obs.is_static and placed.sdf(base.goal[None, :])[0][0] < 0:
            raise ScenarioError(file, "goal", base.goal.tolist(),
                                f"lies inside the static obstacle obstacles[{i}] ({obs.name!r}): the robot can never "
                                f"arrive; move the goal or the obstacle")
    return Scenario(name=base.name, title=base.title, dynamics=base.dynamics, robot_vertices=base.robot_vertices,
                    robot_parts=base.robot_parts, start=base.start, start_heading=base.start_heading, goal=base.goal,
                    obstacles=obstacles, snapshot_times=base.snapshot_times, source=file, cbf=base.cbf)
