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

One set of checks for a file and for code
    The reader takes the structure of the file (its tables, the allowed keys) and reads each
    value with the check of its field (:data:`FIELD_CHECKS`, and those of
    :mod:`cbf_lab.config` for obstacles); the :class:`Scenario` it builds is then checked by
    :meth:`Scenario.validate`, which runs those same checks again on the values it holds and the
    checks between fields (parts against vertices, obstacles against the start and the goal).
    ``Scenario(...)`` and ``dataclasses.replace(scenario, ...)`` run :meth:`Scenario.validate`
    too, so a value given in code is refused with the message a file gets: the file is
    ``"<Scenario>"`` and the key the one the file uses (:data:`FILE_KEYS`: ``goal`` is
    ``goal.position``, ``robot_parts`` is ``robot.parts``, ...). Lists and tuples are taken
    wherever arrays are. Obstacles check themselves
    (:class:`~cbf_lab.dynamics.MovingObstacle`, :class:`~cbf_lab.dynamics.StopRule`).
"""

from __future__ import annotations

from dataclasses import InitVar, dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from cbf_lab.config import (
    BODY_MODELS, CBF_METHODS, DYNAMICS, MAX_SNAPSHOT_TIMES, MISSING, OBSTACLE_SHAPES, STOP_AXES, STOP_OPS, Table,
    check_acceleration, check_boolean, check_boxes, check_choice, check_heading, check_label, check_numbers, check_point,
    check_polygon, check_radius, check_size, check_stop_value, check_string, check_velocity, polygon_shape,
)
from cbf_lab.dynamics import ROBOT_MODELS, MovingObstacle, RobotModel, StopRule
from cbf_lab.errors import ScenarioError, ShapeError
from cbf_lab.files import safe_name
from cbf_lab.geometry.clearance import clearance
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle, Shape, Union
from cbf_lab.params import SCENARIOS_DIR, Params, read_toml
from cbf_lab.lazy import lazy_import

shapely = lazy_import("shapely")  # imported on first use, not by `import cbf_lab` (start-up time)


@dataclass(frozen=True)
class Scenario:
    """A closed-loop problem: robot shape and start, goal, obstacles.

    Every value is checked when the scenario is built (``Scenario(...)``,
    ``dataclasses.replace(scenario, ...)`` or a file), by :meth:`validate`.

    Attributes
    ----------
    name : str
        Identifier (used for file names): a safe file name (:func:`cbf_lab.files.safe_name`).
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
        File the scenario came from ("<Scenario>" for one built in code).
    cbf : {"sampled", "exact"} or None
        The scenario's own CBF method; None (the default) leaves it to the parameters.
        :func:`cbf_lab.simulation.simulate` takes a per-call ``cbf`` that overrides both.
    allow_start_overlap : bool
        Init-only (not kept, not copied by ``dataclasses.replace``): True skips the check that no
        obstacle overlaps the robot at the start, for a study of a run that starts in collision
        (e.g. the exact CBF with h < 0 at t = 0). A file cannot ask for it.

    Raises
    ------
    ScenarioError
        On any value a scenario file would be refused for (see :meth:`validate`).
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
    source: str = "<Scenario>"
    cbf: str | None = None
    allow_start_overlap: InitVar[bool] = False

    def __post_init__(self, allow_start_overlap: bool) -> None:
        self.validate("<Scenario>", allow_start_overlap=allow_start_overlap)

    def validate(self, file: str, shown: Mapping[str, Any] | None = None, *,
                 allow_start_overlap: bool = False) -> None:
        """Check and normalise every value, then the values against one another.

        Each field goes through its check of :data:`FIELD_CHECKS` (the one the file reader uses),
        named by its key in a file (:data:`FILE_KEYS`); lists and tuples become float arrays
        (``robot_parts`` a tuple of (4,) arrays, ``obstacles`` and ``snapshot_times`` tuples).
        Then: ``robot_parts`` (if any) must make up the polygon of ``robot_vertices``; no
        obstacle may overlap the robot at its start pose (unless ``allow_start_overlap``), and
        the goal may not lie inside a static obstacle.

        Parameters
        ----------
        file : str
            Named in every message: the scenario file, or "<Scenario>" for values given in code.
        shown : mapping or None
            The value to quote for a field where it differs from the one held (the reader gives
            the parts as the file has them, before they are moved into the body frame).
        allow_start_overlap : bool
            Skip the check of the obstacles against the robot's start pose.

        Raises
        ------
        ScenarioError
            Naming the file, the key and the value.
        """
        polygon = None
        for field, check in FIELD_CHECKS.items():
            if field == "robot_vertices":  # check_polygon, keeping the polygon for the checks below
                vertices, polygon = polygon_shape(self.robot_vertices, file, FILE_KEYS[field])
                object.__setattr__(self, field, vertices)
            else:
                object.__setattr__(self, field, check(getattr(self, field), file, FILE_KEYS[field]))
        check_boolean(allow_start_overlap, file, "allow_start_overlap")
        # The checks between fields.
        assert polygon is not None
        if self.robot_parts:
            given = (shown or {}).get("robot_parts", self.robot_parts)
            check_parts_cover(file, polygon, np.asarray(self.robot_parts), given)
        robot_w = polygon.transformed(self.start, self.start_heading)
        for i, obs in enumerate(self.obstacles):
            placed = obs.shape.transformed(obs.position, 0.0)
            if not allow_start_overlap:
                gap = clearance(robot_w, placed)
                if gap < 0:
                    raise ScenarioError(file, f"{FILE_KEYS['obstacles']}[{i}]", obs.name,
                                        f"starts overlapping the robot (clearance {gap:.3g} m); move it away from the "
                                        f"robot's start pose")
            if obs.is_static and placed.sdf(self.goal[None, :])[0][0] < 0:
                raise ScenarioError(file, FILE_KEYS["goal"], self.goal.tolist(),
                                    f"lies inside the static obstacle obstacles[{i}] ({obs.name!r}): the robot can never "
                                    f"arrive; move the goal or the obstacle")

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
        check_choice(model, "Scenario.robot_shape()", "model", BODY_MODELS)  # the call's argument, not the file's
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


# ---------------------------------------------------------------- the checks of the fields
def _check_name(value: Any, file: str, key: str) -> str:
    """A name: a string of at most MAX_STRING_CHARS characters, and a safe file name."""
    return safe_name(check_label(value, file, key), file, key)


def _check_snapshot_times(value: Any, file: str, key: str) -> tuple[float, ...]:
    """Times >= 0 s, at most MAX_SNAPSHOT_TIMES of them (the panels of the snapshot figure)."""
    times = check_numbers(value, file, key, min=0.0, unit="s")
    if len(times) > MAX_SNAPSHOT_TIMES:
        raise ScenarioError(file, key, list(times),
                            f"{len(times)} times, but the snapshot figure has at most {MAX_SNAPSHOT_TIMES} panels "
                            f"((a) to (h); MAX_SNAPSHOT_TIMES in cbf_lab/config.py); keep at most {MAX_SNAPSHOT_TIMES}")
    return times


def _check_cbf(value: Any, file: str, key: str) -> str | None:
    """None (the parameters decide) or one of CBF_METHODS."""
    return None if value is None else check_choice(value, file, key, CBF_METHODS)


def _check_parts(value: Any, file: str, key: str) -> tuple[np.ndarray, ...]:
    """Rectangles [xmin, ymin, xmax, ymax] (any number, none too), as a tuple of (4,) float arrays."""
    return tuple(check_boxes(value, file, key))


def _check_obstacles(value: Any, file: str, key: str) -> tuple[MovingObstacle, ...]:
    """A list or tuple of :class:`~cbf_lab.dynamics.MovingObstacle` (each checked when it was built), as a tuple."""
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(file, key, value, "must be a tuple of MovingObstacle (from circle_obstacle, "
                                              "rectangle_obstacle or polygon_obstacle of cbf_lab.build)")
    for i, obs in enumerate(value):
        if not isinstance(obs, MovingObstacle):
            raise ScenarioError(file, f"{key}[{i}]", obs, "is not a MovingObstacle; build it with circle_obstacle, "
                                                          "rectangle_obstacle or polygon_obstacle (cbf_lab.build)")
    return tuple(value)


def _check_source(value: Any, file: str, key: str) -> str:
    return check_string(value, file, key, nonempty=False)


#: The check of each field of :class:`Scenario`, ``check(value, file, key) -> value``, in the
#: order a file is read: the file reader and :meth:`Scenario.validate` use these, and only these.
FIELD_CHECKS: dict[str, Callable[[Any, str, str], Any]] = {
    "name": _check_name,
    "title": check_label,
    "dynamics": lambda v, f, k: check_choice(v, f, k, DYNAMICS),
    "snapshot_times": _check_snapshot_times,
    "cbf": _check_cbf,
    "robot_vertices": check_polygon,
    "start_heading": check_heading,
    "robot_parts": _check_parts,
    "start": check_point,
    "goal": check_point,
    "obstacles": _check_obstacles,
    "source": _check_source,
}
#: The key of each field of :class:`Scenario` in a scenario file, named by the errors of a file and
#: of code alike (``start`` has none: a file's start is the mean of ``[robot].vertices``).
FILE_KEYS: dict[str, str] = {
    "name": "name", "title": "title", "dynamics": "dynamics", "snapshot_times": "snapshot_times", "cbf": "cbf",
    "robot_vertices": "robot.vertices", "start_heading": "robot.heading", "robot_parts": "robot.parts",
    "start": "start", "goal": "goal.position", "obstacles": "obstacles", "source": "source",
}


# ---------------------------------------------------------------- the file reader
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
    values, shown = read_scenario_fields(data, file)
    return checked_scenario(file, values, shown)


def read_scenario_fields(data: Mapping[str, Any], file: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """The fields of a :class:`Scenario` read from a parsed scenario file, not yet checked together.

    The structure of the file (tables, allowed and refused keys) is checked here, and each value
    read with the check of its field (:data:`FIELD_CHECKS`) so that a refusal quotes the file's
    own value; the robot is moved into its body frame. :func:`checked_scenario` does the rest.

    Parameters
    ----------
    data : mapping
        Parsed TOML.
    file : str
        Name used in error messages.

    Returns
    -------
    values : dict
        Every field of :class:`Scenario` (``source`` is ``file``).
    shown : dict
        Values as the file has them where they differ from the fields (``robot_parts``).

    Raises
    ------
    ScenarioError
        A missing, unknown or refused key, or a value its field's check refuses.
    """
    def read(table: Table, key: str, field: str, default: Any, expected: str) -> Any:
        return table.read(key, FIELD_CHECKS[field], default, expected)

    top = Table(data, file)
    top.allow(_TOP_KEYS)
    name = read(top, "name", "name", MISSING, "a string")
    values: dict[str, Any] = {"name": name, "title": read(top, "title", "title", name, "a string")}
    values["dynamics"] = read(top, "dynamics", "dynamics", MISSING, f"one of {', '.join(DYNAMICS)}")
    values["snapshot_times"] = read(top, "snapshot_times", "snapshot_times", (), "a list of numbers")
    values["cbf"] = read(top, "cbf", "cbf", None, f"one of {', '.join(CBF_METHODS)}")

    robot = top.table("robot")
    robot.allow(_ROBOT_KEYS)
    vertices = read(robot, "vertices", "robot_vertices", MISSING, "a list of [x, y] vertices")
    values["start_heading"] = read(robot, "heading", "start_heading", 0.0, "a finite number")
    parts = np.asarray(read(robot, "parts", "robot_parts", (), "a list of [xmin, ymin, xmax, ymax]")).reshape(-1, 4)
    # Body frame: relative to the reference point (the vertex mean); vertices and parts are the
    # robot drawn at heading 0, and the start heading turns both about the reference point.
    start = vertices.mean(axis=0)
    values["robot_vertices"] = vertices - start
    values["robot_parts"] = tuple(parts - np.tile(start, 2))
    values["start"] = start

    goal = top.table("goal")
    goal.allow(_GOAL_KEYS, _GOAL_REFUSED)
    values["goal"] = read(goal, "position", "goal", MISSING, "a list of 2 numbers")
    values["obstacles"] = tuple(obstacle_from_table(t) for t in top.tables("obstacles"))
    values["source"] = file
    return values, {"robot_parts": parts.tolist()}


def checked_scenario(file: str, values: Mapping[str, Any], shown: Mapping[str, Any] | None = None) -> Scenario:
    """The :class:`Scenario` of ``values`` (every field), checked by :meth:`Scenario.validate` with
    its errors naming ``file``.

    Parameters
    ----------
    file : str
        Named in every message (the scenario file, or e.g. ``"<make_scenario 'l'>"``).
    values : mapping
        Every field of :class:`Scenario`.
    shown : mapping or None
        See :meth:`Scenario.validate`.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        As :meth:`Scenario.validate`.
    """
    scenario = Scenario.__new__(Scenario)
    for field in FILE_KEYS:
        object.__setattr__(scenario, field, values[field])
    scenario.validate(file, shown)
    return scenario


def check_parts_cover(file: str, polygon: Polygon, parts_b: np.ndarray, shown: Any, key: str = FILE_KEYS["robot_parts"],
                      vertices_key: str = "[robot].vertices") -> None:
    """Refuse ``[robot].parts`` whose union is not the polygon of ``[robot].vertices`` (both in one frame).

    ``key`` and ``vertices_key`` name the two keys in the message (a fleet's ``robots[i].parts``)."""
    union = shapely.union_all(shapely.box(parts_b[:, 0], parts_b[:, 1], parts_b[:, 2], parts_b[:, 3]))
    outline = shapely.Polygon(polygon.vertices)
    # Discrete Hausdorff distance of the outlines, densified so that edges count, not only vertices;
    # and the area either one has and the other has not (a gap between parts has no far vertex).
    gap = float(shapely.hausdorff_distance(union.boundary, outline.boundary, densify=0.01))
    uncovered = float(outline.difference(union).area)
    outside = float(union.difference(outline).area)
    if not (gap <= PARTS_TOLERANCE and uncovered + outside <= PARTS_TOLERANCE * outline.length):
        raise ScenarioError(
            file, key, [list(map(float, p)) for p in shown],
            f"the union of the parts is not the robot polygon {vertices_key} (outlines {gap:.3g} m apart; "
            f"{uncovered:.3g} m^2 of the robot uncovered, {outside:.3g} m^2 of parts outside it): the CBF would "
            f"protect a different robot; give parts whose union is the polygon, in the same frame as the vertices")


def obstacle_from_table(t: Table) -> MovingObstacle:
    """One ``[[obstacles]]`` table, each value read with the check its obstacle field has
    (:class:`~cbf_lab.dynamics.MovingObstacle` runs the same checks again); a fleet's scene reads its
    obstacles with it too (:mod:`cbf_lab.fleet.scene`)."""
    kind = t.choice("shape", OBSTACLE_SHAPES)
    t.allow(_OBSTACLE_KEYS[kind])
    name = t.read("name", check_label, t.path, "a string")
    try:
        if kind == "circle":
            position = t.read("center", check_point, MISSING, "a list of 2 numbers")
            shape: Shape = Circle(t.read("radius", check_radius, MISSING, "a finite number"))
        elif kind == "rectangle":
            position = t.read("center", check_point, MISSING, "a list of 2 numbers")
            size = t.read("size", check_size, MISSING, "a list of 2 numbers")
            shape = Rectangle(size[0] / 2, size[1] / 2)
        else:
            vertices = t.polygon("vertices")
            position = vertices.mean(axis=0)
            shape = Polygon(vertices - position)
    except ShapeError as exc:  # e.g. a rectangle too thin to have a normal
        raise ScenarioError(t.file, t.path, name, str(exc)) from None
    velocity = t.read("velocity", check_velocity, np.zeros(2), "a list of 2 numbers")
    acceleration = t.read("acceleration", check_acceleration, np.zeros(2), "a list of 2 numbers")
    stop = None
    if "stop" in t:
        st = t.table("stop", "{axis, op, value}")
        st.allow({"axis", "op", "value"})
        axis = st.choice("axis", STOP_AXES)
        op = st.choice("op", STOP_OPS)
        stop = StopRule(STOP_AXES.index(axis), op, st.read("value", check_stop_value, MISSING, "a finite number"))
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
