"""Seeded scenarios built to deadlock a CLF-CBF-QP (the bake-off's deadlock set).

Three families, by ``seed % 3``, each on the straight line from the paper's start to its goal
(12, 10) that the distance CLF pulls the robot along, all obstacles static:

* ``0`` **pocket**: a U of three walls (0.3 m thick) opening toward the robot, 2.4-3.2 m wide
  and 1.5-2.5 m deep, its back wall across the line at 45-60 % of the way: the CLF's pull
  points into the back wall, the side walls stop any sideways slide: the classic trap;
* ``1`` **gap**: a wall across the line with a gap 0.15-0.35 m wider than the L's smallest
  width but narrower than its width at the start heading: the L must turn to pass (the
  single integrator, whose heading is fixed, has to go around a wall end, 2.5-3.5 m out);
* ``2`` **parked**: one circle (radius 0.8-1.5 m) or square (side 1.4-2.6 m, turned to face
  the line) centred on the line at 30-70 % of the way: the robot meets it head on.

Every coordinate comes from ``numpy.random.default_rng(seed)`` and is rounded to 1 mm; the
scenario goes through :func:`cbf_lab.scenario.scenario_from_mapping` (every validation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cbf_lab.params import MODELS
from cbf_lab.scenario import Scenario, scenario_from_mapping
from cbf_lab.study.generator import GOAL, check_seed, scenario_mapping
from cbf_lab.lazy import lazy_import

shapely = lazy_import("shapely")  # on first use: `import cbf_lab` stays light

__all__ = ["FAMILIES", "N_DEADLOCK_SCENARIOS", "deadlock_mapping", "deadlock_scenario", "deadlock_seeds",
           "smallest_width"]

FAMILIES = ("pocket", "gap", "parked")
#: Size of the bake-off's deadlock set: seeds 0..N-1, the even ones for the single integrator.
N_DEADLOCK_SCENARIOS = 20
WALL = 0.3


def deadlock_seeds(n: int = N_DEADLOCK_SCENARIOS) -> list[tuple[int, str]]:
    """The bake-off's deadlock set: (seed, dynamics) for seeds 0..n-1, even ones single integrator."""
    return [(s, MODELS[s % 2]) for s in range(n)]


def smallest_width(vertices: np.ndarray) -> float:
    """Smallest width of a polygon over all directions (the narrowest strip it fits through), m.

    Checked over the directions normal to the edges of its convex hull (where the minimum is).
    """
    hull = np.asarray(shapely.convex_hull(shapely.Polygon(vertices)).exterior.coords)[:-1]
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.column_stack((-edges[:, 1], edges[:, 0])) / np.hypot(edges[:, 0], edges[:, 1])[:, None]
    proj = hull @ normals.T  # (V, E)
    return float(np.min(proj.max(axis=0) - proj.min(axis=0)))


def _r(v: float) -> float:
    return round(float(v), 3)


def _box(center: np.ndarray, d: np.ndarray, n: np.ndarray, along: float, across: float) -> list[list[float]]:
    """Vertices of a rectangle centred at ``center``, ``along`` long in direction d, ``across`` in n."""
    a, b = 0.5 * along * d, 0.5 * across * n
    return [[_r(x), _r(y)] for x, y in (center - a - b, center + a - b, center + a + b, center - a + b)]


def deadlock_mapping(seed: int, dynamics: str) -> dict[str, Any]:
    """The mapping (parsed-TOML form) of the deadlock scenario of a seed (see the module docstring).

    Raises
    ------
    TypeError
        If ``seed`` is not an integer.
    ValueError
        If ``seed`` is negative or ``dynamics`` is unknown.
    """
    seed = check_seed(seed)
    base = scenario_mapping(0, dynamics)  # the robot, start and goal of every study scenario (checks dynamics)
    rng = np.random.default_rng(10_000 + seed)
    verts = np.asarray(base["robot"]["vertices"], dtype=float)
    start = verts.mean(axis=0)
    goal = np.asarray(GOAL[:2], dtype=float)
    line = goal - start
    length = float(np.hypot(*line))
    d = line / length
    n = np.array((-d[1], d[0]))
    family = FAMILIES[seed % 3]
    obstacles: list[dict[str, Any]] = []

    def wall(name: str, center: np.ndarray, along: float, across: float) -> None:
        obstacles.append({"name": name, "shape": "polygon", "vertices": _box(center, d, n, along, across),
                          "velocity": [0.0, 0.0]})

    if family == "pocket":
        width, depth = rng.uniform(2.4, 3.2), rng.uniform(1.5, 2.5)
        back = start + rng.uniform(0.45, 0.6) * line
        wall("pocket back wall", back + 0.5 * WALL * d, WALL, width + 2 * WALL)
        for side, label in ((1.0, "left"), (-1.0, "right")):
            wall(f"pocket {label} wall", back - 0.5 * depth * d + side * 0.5 * (width + WALL) * n, depth, WALL)
    elif family == "gap":
        robot_width = smallest_width(verts)
        gap = robot_width + rng.uniform(0.15, 0.35)
        centre = start + rng.uniform(0.4, 0.6) * line + rng.uniform(-0.3, 0.3) * n
        for side, label in ((1.0, "left"), (-1.0, "right")):
            span = rng.uniform(2.5, 3.5)
            wall(f"gap {label} wall", centre + side * (0.5 * gap + 0.5 * span) * n, WALL, span)
    else:
        centre = start + rng.uniform(0.3, 0.7) * line
        if rng.random() < 0.5:
            obstacles.append({"name": "parked circle", "shape": "circle", "center": [_r(centre[0]), _r(centre[1])],
                              "radius": _r(rng.uniform(0.8, 1.5)), "velocity": [0.0, 0.0]})
        else:
            side = rng.uniform(1.4, 2.6)
            wall("parked square", centre, side, side)
    return {
        "name": f"deadlock_{seed:04d}_{dynamics}",
        "title": f"deadlock scenario {seed} ({dynamics.replace('_', ' ')}): {family}",
        "dynamics": dynamics,
        "robot": base["robot"],
        "goal": base["goal"],
        "obstacles": obstacles,
    }


def deadlock_scenario(seed: int, dynamics: str) -> Scenario:
    """The :class:`~cbf_lab.scenario.Scenario` of :func:`deadlock_mapping`."""
    return scenario_from_mapping(deadlock_mapping(seed, dynamics),
                                 f"<deadlock_scenario seed={int(seed)} dynamics={dynamics}>")
