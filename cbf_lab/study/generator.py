"""Random scenarios like the paper's, for studies at scale (beyond the paper).

:func:`random_scenario` draws one scenario from a seed: the paper's L-shaped robot at the
paper's start pose (heading 0, reference point (0.7667, 0.7667)), the paper's goal
(12, 10, heading 0), either dynamics, and 2-4 obstacles, each a circle or a rectangle
(axis-aligned or turned), static or moving in a straight line at 0.5-0.7 m/s like the
paper's (0.7, 0.6 and 0.55 m/s).

How the obstacles are placed (so that they matter)
--------------------------------------------------
The robot's CLF pulls it along the straight line from start to goal, so obstacles are
placed on or near that line:

* a static obstacle at the point ``start + t (goal - start) + o n`` of the line, with
  ``t ~ U(0.2, 0.85)`` along it and a lateral offset ``o ~ U(-1.5, 1.5)`` m along its
  normal ``n``;
* a moving obstacle crosses the line at such a point, at about the time the robot gets
  there: it heads across the line (within 35 degrees of the normal, from either side) and
  is started ``T`` seconds before the crossing, ``T = t |goal - start| / v_r`` with a
  guessed robot progress speed ``v_r ~ U(0.8, 1.8)`` m/s.

A draw is rejected and drawn again (from the same generator, so still deterministic) when
the obstacle would start less than 0.5 m from the robot, when a static obstacle comes
within 0.5 m of the robot's footprint at the goal, when a moving one's swept path over
:data:`HORIZON` seconds does (it would stand on the goal), when a moving one sweeps the
robot's start footprint within its first 3 s (an unavoidable hit), or when two static
obstacles start within 0.3 m of each other. Coordinates are rounded to 1 mm before the
checks, so the TOML text of a scenario (:func:`scenario_toml`) rebuilds it exactly.

Everything is drawn from ``numpy.random.default_rng(seed)``, so a seed gives the same
scenario on every machine and in every process. Every scenario goes through
:func:`cbf_lab.scenario.scenario_from_mapping`, so all of the package's validation applies.

Functions
---------
random_scenario
    The :class:`~cbf_lab.scenario.Scenario` of a seed.
scenario_mapping
    Its plain mapping (the parsed-TOML form).
scenario_toml
    Its TOML text (for ``python -m cbf_lab simulate``).
load_seed_set
    The seeded set of a study, from ``data/study/seeds.toml``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from cbf_lab.config import read_toml_file
from cbf_lab.errors import ScenarioError
from cbf_lab.params import DATA_DIR, MODELS
from cbf_lab.scenario import Scenario, scenario_from_mapping
from cbf_lab.geometry.frames import body_to_world, cos_sin
from cbf_lab.geometry.shapes import PAPER_L_VERTICES

__all__ = [
    "random_scenario",
    "scenario_mapping",
    "scenario_toml",
    "load_seed_set",
    "check_seed",
    "SEED_SET",
    "GOAL",
    "HORIZON",
]

#: The seed set of the sampling study (60 seeds, half of them for each robot model).
SEED_SET = DATA_DIR / "study" / "seeds.toml"

#: The paper's goal position (x_d, y_d), metres (the controller has no goal heading).
GOAL = (12.0, 10.0)

#: Horizon over which a moving obstacle must stay off the goal region, s (the paper's 20 s).
HORIZON = 20.0

#: The paper's L at the start pose: world vertices and its two rectangles [xmin, ymin, xmax, ymax].
_ROBOT_VERTICES = PAPER_L_VERTICES
_ROBOT_PARTS = ((0.0, 0.0, 1.5, 0.8), (0.0, 0.0, 0.8, 1.5))

_N_OBSTACLES = (2, 4)  # inclusive range
_RADIUS = (0.4, 1.0)  # circle radius, m
_LENGTH = (1.0, 3.0)  # rectangle length, m
_WIDTH = (0.6, 1.5)  # rectangle width, m
_ALONG = (0.2, 0.85)  # fraction of the start-goal line
_LATERAL = 1.5  # |offset| from the line, m
_SPEED = (0.5, 0.7)  # obstacle speed, m/s
_P_MOVING = 0.65  # probability that an obstacle moves (3 of the paper's 4 obstacles do)
_CROSS_ANGLE = math.radians(35.0)  # heading of a moving obstacle from the line's normal
_ROBOT_PROGRESS = (0.8, 1.8)  # guessed speed of the robot along the line, m/s
_START_GAP = 0.5  # obstacle to robot at t = 0, m
_GOAL_GAP = 0.5  # obstacle (or its swept path) to the robot's footprint at the goal, m
_START_SWEEP = 3.0  # s: a moving obstacle must not sweep the start footprint this early
_OBSTACLE_GAP = 0.3  # between two static obstacles at t = 0, m
_MAX_TRIES = 1000


def check_seed(seed: object) -> int:
    """Validate a seed: a non-negative integer (a bool is not a seed).

    Parameters
    ----------
    seed : int
        The seed (Python or numpy integer).

    Returns
    -------
    int

    Raises
    ------
    TypeError
        If ``seed`` is not an integer.
    ValueError
        If it is negative.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be a non-negative integer, got {seed!r} ({type(seed).__name__})")
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    return int(seed)


def _check_dynamics(dynamics: object) -> str:
    if dynamics not in MODELS:
        raise ValueError(f"unknown dynamics {dynamics!r}; use one of {', '.join(MODELS)}")
    return str(dynamics)


def _r(x: float) -> float:
    """Round to 1 mm (and to a plain float), so the TOML text rebuilds the scenario exactly."""
    return float(round(float(x), 3)) + 0.0  # + 0.0 turns -0.0 into 0.0


def _rectangle_vertices(center: np.ndarray, length: float, width: float, angle: float) -> np.ndarray:
    """(4, 2) CCW corners of a length x width rectangle turned by ``angle`` about ``center``."""
    half = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.array([length / 2, width / 2])
    return body_to_world(half, center, angle)


def _draw_obstacle(rng: np.random.Generator, index: int, start: np.ndarray, goal: np.ndarray) -> dict[str, Any]:
    """One obstacle's mapping (see the module docstring), before the rejection checks."""
    line = goal - start
    length = float(np.hypot(*line))
    d = line / length
    n = np.array([-d[1], d[0]])
    kind = "circle" if rng.random() < 0.5 else "rectangle"
    moving = bool(rng.random() < _P_MOVING)
    t = rng.uniform(*_ALONG)
    offset = rng.uniform(-_LATERAL, _LATERAL)
    point = start + t * line + offset * n
    velocity = np.zeros(2)
    if moving:
        speed = rng.uniform(*_SPEED)
        side = 1.0 if rng.random() < 0.5 else -1.0
        angle = rng.uniform(-_CROSS_ANGLE, _CROSS_ANGLE)
        ca, sa = cos_sin(angle)
        heading = side * (ca * n + sa * d)
        velocity = speed * heading
        crossing_time = t * length / rng.uniform(*_ROBOT_PROGRESS)
        point = point - velocity * crossing_time
    name = f"{'moving' if moving else 'static'} {kind} {index}"
    out: dict[str, Any] = {"name": name}
    if kind == "circle":
        out.update(shape="circle", center=[_r(point[0]), _r(point[1])], radius=_r(rng.uniform(*_RADIUS)))
    else:
        size = (rng.uniform(*_LENGTH), rng.uniform(*_WIDTH))
        turned = rng.random() < 0.5
        angle = rng.uniform(0.0, math.pi) if turned else 0.0
        center = np.array([_r(point[0]), _r(point[1])])
        if turned:
            vertices = _rectangle_vertices(center, size[0], size[1], angle)
            out.update(shape="polygon", vertices=[[_r(x), _r(y)] for x, y in vertices])
        else:
            out.update(shape="rectangle", center=center.tolist(), size=[_r(size[0]), _r(size[1])])
    out["velocity"] = [_r(velocity[0]), _r(velocity[1])]
    return out


def _obstacle_geometry(obs: dict[str, Any], shift: np.ndarray | None = None) -> shapely.Geometry:
    """The obstacle at t = 0 (plus ``shift``) as a shapely geometry (circles as 64-gons)."""
    dv = np.zeros(2) if shift is None else shift
    if obs["shape"] == "circle":
        return shapely.Point(*(np.asarray(obs["center"]) + dv)).buffer(obs["radius"], quad_segs=16)
    if obs["shape"] == "rectangle":
        (cx, cy), (length, width) = np.asarray(obs["center"]) + dv, obs["size"]
        return shapely.box(cx - length / 2, cy - width / 2, cx + length / 2, cy + width / 2)
    return shapely.Polygon(np.asarray(obs["vertices"]) + dv)


def _swept(obs: dict[str, Any], duration: float) -> shapely.Geometry:
    """Region covered by the (convex) obstacle moving at its velocity for ``duration`` s."""
    shift = np.asarray(obs["velocity"]) * duration
    return shapely.convex_hull(shapely.union(_obstacle_geometry(obs), _obstacle_geometry(obs, shift)))


def _acceptable(obs: dict[str, Any], placed: list[dict[str, Any]], robot: shapely.Geometry,
                goal_region: shapely.Geometry) -> bool:
    geom = _obstacle_geometry(obs)
    if geom.distance(robot) < _START_GAP:
        return False
    moving = any(obs["velocity"])
    if moving:
        if _swept(obs, HORIZON).distance(goal_region) < _GOAL_GAP:
            return False
        if _swept(obs, _START_SWEEP).distance(robot) < _START_GAP:
            return False
    else:
        if geom.distance(goal_region) < _GOAL_GAP:
            return False
        for other in placed:
            if not any(other["velocity"]) and geom.distance(_obstacle_geometry(other)) < _OBSTACLE_GAP:
                return False
    return True


def scenario_mapping(seed: int, dynamics: str) -> dict[str, Any]:
    """The mapping (parsed-TOML form) of the random scenario of a seed.

    Parameters
    ----------
    seed : int
        Non-negative integer; the scenario is drawn from ``numpy.random.default_rng(seed)``.
    dynamics : {"single_integrator", "unicycle"}
        Robot model.

    Returns
    -------
    dict
        Keys as in a scenario file (see :mod:`cbf_lab.scenario`); every coordinate is a
        float rounded to 1 mm.

    Raises
    ------
    TypeError
        If ``seed`` is not an integer.
    ValueError
        If ``seed`` is negative or ``dynamics`` is unknown.
    RuntimeError
        If no acceptable placement is found for an obstacle (not seen for any seed so far).
    """
    seed = check_seed(seed)
    dynamics = _check_dynamics(dynamics)
    rng = np.random.default_rng(seed)
    robot = shapely.Polygon(_ROBOT_VERTICES)
    start = np.asarray(_ROBOT_VERTICES).mean(axis=0)
    goal = np.array(GOAL[:2])
    goal_region = shapely.Polygon(np.asarray(_ROBOT_VERTICES) - start + goal)
    n_obstacles = int(rng.integers(_N_OBSTACLES[0], _N_OBSTACLES[1] + 1))
    obstacles: list[dict[str, Any]] = []
    for i in range(n_obstacles):
        for _ in range(_MAX_TRIES):
            obs = _draw_obstacle(rng, i, start, goal)
            if _acceptable(obs, obstacles, robot, goal_region):
                obstacles.append(obs)
                break
        else:  # pragma: no cover - never seen
            raise RuntimeError(f"seed {seed}: found no acceptable placement for obstacle {i} in {_MAX_TRIES} draws")
    kinds = ", ".join(o["name"].rsplit(" ", 1)[0] for o in obstacles)
    return {
        "name": f"random_{seed:04d}_{dynamics}",
        "title": f"random scenario {seed} ({dynamics.replace('_', ' ')}): {kinds}",
        "dynamics": dynamics,
        "robot": {
            "vertices": [[float(x), float(y)] for x, y in _ROBOT_VERTICES],
            "parts": [list(p) for p in _ROBOT_PARTS],
            "heading": 0.0,
        },
        "goal": {"position": [GOAL[0], GOAL[1]]},
        "obstacles": obstacles,
    }


def random_scenario(seed: int, dynamics: str) -> Scenario:
    """The random scenario of a seed (see the module docstring for how it is drawn).

    Parameters
    ----------
    seed : int
        Non-negative integer (Python or numpy); the same seed gives the same scenario.
    dynamics : {"single_integrator", "unicycle"}
        Robot model.

    Returns
    -------
    Scenario
        Named ``random_<seed:04d>_<dynamics>``; built by
        :func:`~cbf_lab.scenario.scenario_from_mapping`, so it passed every validation.

    Raises
    ------
    TypeError
        If ``seed`` is not an integer.
    ValueError
        If ``seed`` is negative or ``dynamics`` is unknown.
    """
    data = scenario_mapping(seed, dynamics)
    return scenario_from_mapping(data, f"<random_scenario seed={int(seed)} dynamics={dynamics}>")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")  # pragma: no cover


def scenario_toml(seed: int, dynamics: str) -> str:
    """TOML text of the random scenario of a seed, readable by :func:`~cbf_lab.scenario.load_scenario`.

    Parameters
    ----------
    seed : int
        Non-negative integer.
    dynamics : {"single_integrator", "unicycle"}
        Robot model.

    Returns
    -------
    str
        A scenario file (see :mod:`cbf_lab.scenario`) that rebuilds :func:`random_scenario`
        exactly.
    """
    data = scenario_mapping(seed, dynamics)
    lines = [f"# Random scenario of seed {int(seed)} (cbf_lab.study.generator.random_scenario)."]
    for key in ("name", "title", "dynamics"):
        lines.append(f"{key} = {_toml_value(data[key])}")
    for table in ("robot", "goal"):
        lines.append(f"\n[{table}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in data[table].items())
    for obs in data["obstacles"]:
        lines.append("\n[[obstacles]]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in obs.items())
    return "\n".join(lines) + "\n"


def load_seed_set(path: str | Path | None = None) -> list[tuple[int, str]]:
    """The (seed, dynamics) pairs of a seed-set file, sorted by seed.

    The file (default ``data/study/seeds.toml``) has one list of seeds per robot model::

        single_integrator = [0, 2, 4, ...]
        unicycle = [1, 3, 5, ...]

    Parameters
    ----------
    path : str or pathlib.Path, optional
        The seed-set file; default :data:`SEED_SET`.

    Returns
    -------
    list of (int, str)
        ``(seed, dynamics)`` pairs, ordered by seed then dynamics.

    Raises
    ------
    ScenarioError
        If the file is missing, refused by :func:`cbf_lab.config.read_toml_file` (not a
        regular file, too large, not UTF-8, not TOML, ...), has an unknown key or a seed that
        is not a non-negative integer, or lists a (seed, dynamics) pair twice.
    """
    path = Path(SEED_SET if path is None else path)
    if not path.exists():
        raise ScenarioError(str(path), "seeds", str(path), "seed-set file not found")
    data = read_toml_file(path, "seeds")  # a regular UTF-8 file within the limits of cbf_lab.config
    pairs: list[tuple[int, str]] = []
    for key, value in data.items():
        if key in ("name", "description"):
            continue
        if key not in MODELS:
            raise ScenarioError(str(path), key, value, f"unknown key; allowed: name, description, {', '.join(MODELS)}")
        if not isinstance(value, list):
            raise ScenarioError(str(path), key, value, "must be a list of seeds")
        for seed in value:
            try:
                pairs.append((check_seed(seed), key))
            except (TypeError, ValueError) as exc:
                raise ScenarioError(str(path), key, seed, str(exc)) from None
    seen: set[tuple[int, str]] = set()
    for pair in pairs:
        if pair in seen:
            raise ScenarioError(str(path), pair[1], pair[0], "seed listed twice")
        seen.add(pair)
    if not pairs:
        raise ScenarioError(str(path), "seeds", None, f"no seeds: give lists {' and/or '.join(MODELS)}")
    return sorted(pairs)
