"""Fleet scenes: N whole-body robots among the obstacles of a scenario, read from TOML (``data/fleet/``).

A scene file has::

    name = "..."                          # identifier, used for output file names
    t_max = 60.0                          # optional horizon, s (default 60 for a fleet)

    [[obstacles]]                         # exactly as in a scenario file (cbf_lab.scenario)
    name = "wall"
    shape = "rectangle"                   # or "circle", "polygon"; velocity, acceleration, stop optional
    center = [0.0, 0.0]
    size = [1.0, 4.0]

    [[robots]]
    name = "r0"
    dynamics = "single_integrator"        # or "unicycle"
    vertices = [[x, y], ...]              # the body polygon in ITS OWN frame, CCW, around the
                                          # reference point (0, 0) that the CLF steers
    parts = [[xmin, ymin, xmax, ymax]]    # optional: rectangles in the same frame, whose union is the body
    start = [x, y, heading]               # metres, metres, rad
    goal = [x, y]                         # metres

Unlike a scenario's ``[robot]`` table (which draws the L in the world at its start and takes
its vertex mean as the reference point), a fleet robot's ``vertices`` are already in the body
frame: (0, 0) is its reference point, and ``start`` places it.

Checks (each a one-line :class:`~cbf_lab.errors.ScenarioError` naming the file, the key and the
value, with the checks of :mod:`cbf_lab.config` and :mod:`cbf_lab.scenario`): unknown or missing
keys, NaN and +-inf, a wrong type, a polygon that is not simple or not counter-clockwise,
``parts`` whose union is not the polygon, two robots with one name, robots that overlap one
another or an obstacle at their start poses (exact clearance), a goal inside a static obstacle,
and more than :data:`MAX_ROBOTS` robots.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from cbf_lab.config import (DYNAMICS, MAX_COORDINATE, MISSING, Table, check_finite_float, check_label, polygon_shape)
from cbf_lab.dynamics import MovingObstacle
from cbf_lab.errors import ScenarioError
from cbf_lab.fleet.bodies import Body, body_clearance, pad_bodies, place
from cbf_lab.geometry.clearance import clearance
from cbf_lab.params import DATA_DIR, read_toml
from cbf_lab.scenario import check_parts_cover, obstacle_from_table

__all__ = ["FleetRobot", "Fleet", "load_fleet", "fleet_from_mapping", "FLEET_DIR", "MAX_ROBOTS", "DEFAULT_T_MAX"]

#: The shipped scenes.
FLEET_DIR = DATA_DIR / "fleet"
#: At most this many robots in a scene.
MAX_ROBOTS = 1024
#: A fleet's horizon when the scene gives none, s.
DEFAULT_T_MAX = 60.0
#: The longest horizon a scene may ask for, s.
MAX_T_MAX = 3600.0

_TOP_KEYS = {"name", "title", "t_max", "obstacles", "robots"}
_ROBOT_KEYS = {"name", "dynamics", "vertices", "parts", "start", "goal"}


@dataclass(frozen=True)
class FleetRobot:
    """One robot of a fleet.

    Attributes
    ----------
    name : str
    dynamics : {"single_integrator", "unicycle"}
    body : Body
        Its polygon (body frame, reference point at the origin), convex parts and circumscribed radius.
    start : numpy.ndarray
        (3,) start pose (x, y, heading), metres and rad; a single integrator keeps this heading.
    goal : numpy.ndarray
        (2,) goal of the reference point, metres.
    """

    name: str
    dynamics: str
    body: Body
    start: np.ndarray
    goal: np.ndarray


@dataclass(frozen=True)
class Fleet:
    """A fleet scene: robots, obstacles and the horizon.

    Attributes
    ----------
    name : str
    robots : tuple of FleetRobot
    obstacles : tuple of MovingObstacle
    t_max : float
        Horizon, s.
    source : str
        The file it was read from (or ``"<dict>"`` / a generator's label).
    title : str
    """

    name: str
    robots: tuple[FleetRobot, ...]
    obstacles: tuple[MovingObstacle, ...]
    t_max: float = DEFAULT_T_MAX
    source: str = "<dict>"
    title: str = ""

    @property
    def n(self) -> int:
        """Number of robots."""
        return len(self.robots)


def _robot(t: Table) -> FleetRobot:
    t.allow(_ROBOT_KEYS)
    name = t.read("name", check_label, MISSING, "a string")
    dynamics = t.choice("dynamics", DYNAMICS)
    raw = t.data.get("vertices")
    vertices = t.polygon("vertices")
    _, polygon = polygon_shape(vertices, t.file, t.where("vertices"))
    boxes = t.boxes("parts", np.zeros((0, 4)))
    if len(boxes):
        check_parts_cover(t.file, polygon, boxes, boxes.tolist(), key=t.where("parts"),
                          vertices_key=t.where("vertices"))
    start = t.vector("start", 3)
    goal = t.vector("goal", 2)
    radius = float(np.hypot(vertices[:, 0], vertices[:, 1]).max())
    if radius > 100.0:
        raise ScenarioError(t.file, t.where("vertices"), raw,
                            f"reaches {radius:.3g} m from the reference point (0, 0): the vertices are in the robot's "
                            "own frame, around its reference point, not in the world; give them relative to it "
                            "(at most 100 m away)")
    return FleetRobot(name, dynamics, Body.of(vertices, boxes), start, goal)


def fleet_from_mapping(data: Mapping[str, Any], file: str = "<dict>") -> Fleet:
    """Build and check a :class:`Fleet` from a parsed scene file (see the module docstring).

    Parameters
    ----------
    data : mapping
        Parsed TOML.
    file : str
        Named in every message.

    Returns
    -------
    Fleet

    Raises
    ------
    ScenarioError
        Naming the file, the key and the value (see the module docstring for every check).
    """
    top = Table(data, file)
    top.allow(_TOP_KEYS)
    name = top.read("name", check_label, MISSING, "a string")
    title = top.read("title", check_label, name, "a string")
    t_max = top.read("t_max", lambda v, f, k: check_finite_float(v, f, k, positive=True, max=MAX_T_MAX, unit="s"),
                     DEFAULT_T_MAX, "a finite number")
    obstacles = tuple(obstacle_from_table(t) for t in top.tables("obstacles"))
    tables = top.tables("robots")
    if not tables:
        raise ScenarioError(file, "robots", None, "missing: a fleet needs at least one [[robots]] table")
    if len(tables) > MAX_ROBOTS:
        raise ScenarioError(file, "robots", f"<{len(tables)} tables>",
                            f"at most {MAX_ROBOTS} robots (MAX_ROBOTS in cbf_lab/fleet/scene.py)")
    robots = tuple(_robot(t) for t in tables)
    fleet = Fleet(name, robots, obstacles, t_max, file, title)
    check_fleet(fleet, file)
    return fleet


def check_fleet(fleet: Fleet, file: str) -> None:
    """The checks between a fleet's robots and obstacles (names, start overlaps, goals), named by the file's keys.

    Raises
    ------
    ScenarioError
        Two robots with one name; robots overlapping one another or an obstacle at the start
        (exact clearance < 0); a goal inside a static obstacle; a coordinate beyond MAX_COORDINATE.
    """
    seen: dict[str, int] = {}
    for i, r in enumerate(fleet.robots):
        if r.name in seen:
            raise ScenarioError(file, f"robots[{i}].name", r.name, f"is also the name of robots[{seen[r.name]}]; "
                                                                   "give every robot its own name")
        seen[r.name] = i
        if np.abs(r.start[:2]).max() + r.body.radius > MAX_COORDINATE:
            raise ScenarioError(file, f"robots[{i}].start", r.start.tolist(), f"beyond +-{MAX_COORDINATE:g} m")
    bodies = [r.body for r in fleet.robots]
    pad = pad_bodies(bodies, [b.points() for b in bodies])
    starts = np.array([r.start for r in fleet.robots])
    world = place(pad.parts, starts)
    radii = np.array([b.radius for b in bodies])
    n = len(bodies)
    if n > 1:
        i, j = np.triu_indices(n, 1)
        near = np.hypot(*(starts[i, :2] - starts[j, :2]).T) <= radii[i] + radii[j]
        i, j = i[near], j[near]
        if len(i):
            gaps = body_clearance(world[i], world[j])
            bad = np.flatnonzero(gaps < 0)
            if len(bad):
                a, b = int(i[bad[0]]), int(j[bad[0]])
                raise ScenarioError(file, f"robots[{b}].start", fleet.robots[b].start.tolist(),
                                    f"robot {fleet.robots[b].name!r} starts overlapping robot {fleet.robots[a].name!r} "
                                    f"(robots[{a}]; exact clearance {gaps[bad[0]]:.3g} m); move one of them")
    for k, obs in enumerate(fleet.obstacles):
        placed = obs.shape.transformed(obs.position, 0.0)
        for i, r in enumerate(fleet.robots):
            if np.hypot(*(r.start[:2] - obs.position)) > r.body.radius + _reach(obs) + 1e-9:
                continue
            gap = clearance(r.body.polygon().transformed(r.start[:2], float(r.start[2])), placed)
            if gap < 0:
                raise ScenarioError(file, f"obstacles[{k}]", obs.name,
                                    f"starts overlapping robot {r.name!r} (robots[{i}]; clearance {gap:.3g} m); move "
                                    "it away from the robot's start pose")
        if obs.is_static:
            goals = np.array([r.goal for r in fleet.robots])
            inside = placed.sdf(goals)[0] < 0
            if inside.any():
                i = int(np.argmax(inside))
                raise ScenarioError(file, f"robots[{i}].goal", fleet.robots[i].goal.tolist(),
                                    f"lies inside the static obstacle obstacles[{k}] ({obs.name!r}): the robot can "
                                    "never arrive; move the goal or the obstacle")


def _reach(obs: MovingObstacle) -> float:
    """The farthest point of an obstacle's shape from its reference point, metres."""
    x0, y0, x1, y1 = obs.shape.bounds
    return float(np.hypot(max(abs(x0), abs(x1)), max(abs(y0), abs(y1))))


def load_fleet(path: str | Path) -> Fleet:
    """Load a fleet scene by name (a file in ``data/fleet/``) or from a TOML path.

    Parameters
    ----------
    path : str or pathlib.Path
        E.g. ``"swap8"`` or ``"my/scene.toml"``.

    Returns
    -------
    Fleet

    Raises
    ------
    ScenarioError
        A bad file (see the module docstring); one line naming the file, the key and the value.
    """
    file, data = read_toml(path, FLEET_DIR, "scene")
    return fleet_from_mapping(data, str(file))
