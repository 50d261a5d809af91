"""Seeded fleet scenes: the antipodal swap, a doorway, random fleets among random obstacles.

Every generator takes a seed and returns a :class:`~cbf_lab.fleet.scene.Fleet` checked like a
file (:func:`~cbf_lab.fleet.scene.fleet_from_mapping` on the mapping it builds, so a generated
scene can be written out as TOML with :func:`fleet_toml` and read back to the same fleet).
The robots are the paper's L (``L_VERTICES``, two rectangles ``L_PARTS``) in its own frame,
around the vertex mean.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cbf_lab.fleet.scene import Fleet, fleet_from_mapping
from cbf_lab.geometry.frames import directions

__all__ = ["L_VERTICES", "L_PARTS", "swap", "doorway", "random_fleet", "fleet_toml", "swap_radius"]

_L = np.array([[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]])
_REF = _L.mean(axis=0)
#: The paper's L in its own frame (reference point: the vertex mean), CCW, metres.
L_VERTICES = _L - _REF
#: Its two rectangles [xmin, ymin, xmax, ymax] in the same frame.
L_PARTS = np.array([[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5]]) - np.tile(_REF, 2)


def _robot(name: str, dynamics: str, start: Any, goal: Any) -> dict[str, Any]:
    return {"name": name, "dynamics": dynamics, "vertices": L_VERTICES.tolist(), "parts": L_PARTS.tolist(),
            "start": [float(v) for v in start], "goal": [float(v) for v in goal]}


def swap_radius(n: int) -> float:
    """The swap's circle radius for N robots: max(7, 0.45 N) metres (the study's)."""
    return max(7.0, 0.45 * n)


def swap(n: int, seed: int = 0, dynamics: str = "single_integrator", radius: float | None = None,
         t_max: float = 60.0) -> Fleet:
    """The antipodal swap: N robots evenly on a circle, each going to the opposite point, random headings.

    Parameters
    ----------
    n : int
        Robots (>= 1).
    seed : int
        Seeds the headings and a small jitter of the angles (at most 5 % of the spacing, so that neighbouring goals stay more than a disc apart at the study radius).
    dynamics : str
    radius : float or None
        Circle radius, metres (default :func:`swap_radius`).
    t_max : float
        Horizon, s.
    """
    rng = np.random.default_rng(seed)
    R = swap_radius(n) if radius is None else float(radius)
    spacing = 2 * math.pi / n
    a = np.arange(n) * spacing + rng.uniform(-0.05, 0.05, n) * spacing * (n > 1)
    heading = rng.uniform(-math.pi, math.pi, n)
    on_circle = directions(a)
    ca, sa = on_circle[:, 0], on_circle[:, 1]
    robots = [_robot(f"r{k}", dynamics, (R * ca[k], R * sa[k], heading[k]), (-R * ca[k], -R * sa[k]))
              for k in range(n)]
    return fleet_from_mapping({"name": f"swap{n}_seed{seed}", "t_max": t_max, "robots": robots},
                              f"<swap n={n} seed={seed}>")


def doorway(n: int = 4, seed: int = 0, width: float = 1.8, dynamics: str = "single_integrator",
            t_max: float = 60.0) -> Fleet:
    """A wall with one door at x = 0, and a file of N robots crossing it from left to right.

    The robots start in a column left of the door (2.6 m apart, a few centimetres off its axis,
    seeded), the first one in the column going farthest. The door's ``width`` (default 1.8 m)
    admits the L (1.5 m across at heading 0) but not its circumscribed disc (2 x 1.084 m): the
    disc baseline cannot pass it at all, the whole bodies can.
    """
    rng = np.random.default_rng(seed)
    wall = 0.4
    half = 12.0
    obstacles = [
        {"name": "wall south", "shape": "rectangle", "center": [0.0, -(width / 2 + half / 2)], "size": [wall, half]},
        {"name": "wall north", "shape": "rectangle", "center": [0.0, width / 2 + half / 2], "size": [wall, half]},
    ]
    robots = []
    for k in range(n):
        y = float(rng.uniform(-0.05, 0.05))
        heading = 0.0 if dynamics == "single_integrator" else float(rng.uniform(-0.1, 0.1))
        robots.append(_robot(f"r{k}", dynamics, (-2.5 - 2.6 * k, y, heading), (2.5 + 2.6 * (n - 1 - k), y)))
    return fleet_from_mapping({"name": f"doorway{n}_seed{seed}", "t_max": t_max, "obstacles": obstacles,
                               "robots": robots}, f"<doorway n={n} seed={seed}>")


def random_fleet(n: int, seed: int = 0, n_obstacles: int = 4, size: float = 12.0, dynamics: str = "single_integrator",
                 t_max: float = 60.0) -> Fleet:
    """N robots with random starts and goals in a size x size square among random static circles and boxes.

    Starts and goals are drawn at least 2.4 m apart from one another (two L discs) and 0.5 m clear of
    every obstacle; a draw that does not fit after many tries is retried with the next sub-seed.
    """
    rng = np.random.default_rng(seed)
    obstacles = []
    centres = []
    for k in range(n_obstacles):
        c = rng.uniform(-size / 2 + 2, size / 2 - 2, 2)
        if rng.random() < 0.5:
            r = float(rng.uniform(0.4, 0.9))
            obstacles.append({"name": f"circle {k}", "shape": "circle", "center": c.tolist(), "radius": r})
        else:
            s = rng.uniform(0.6, 1.8, 2)
            r = float(np.hypot(*s) / 2)
            obstacles.append({"name": f"box {k}", "shape": "rectangle", "center": c.tolist(), "size": s.tolist()})
        centres.append((c, r))
    pts: list[np.ndarray] = []

    def draw() -> np.ndarray:
        for _ in range(2000):
            p = rng.uniform(-size / 2, size / 2, 2)
            if all(np.hypot(*(p - q)) >= 2.4 for q in pts) and all(np.hypot(*(p - c)) >= r + 1.6 for c, r in centres):
                pts.append(p)
                return p
        raise ValueError(f"random_fleet: {n} robots do not fit in a {size:g} m square with {n_obstacles} obstacles")

    robots = []
    for k in range(n):
        s, g = draw(), draw()
        robots.append(_robot(f"r{k}", dynamics, (s[0], s[1], rng.uniform(-math.pi, math.pi)), g))
    return fleet_from_mapping({"name": f"random{n}_seed{seed}", "t_max": t_max, "obstacles": obstacles,
                               "robots": robots}, f"<random_fleet n={n} seed={seed}>")


def fleet_toml(fleet: Fleet, digits: int | None = None) -> str:
    """A scene file's text for a fleet of static obstacles (circles, rectangles, polygons), robots as given.

    ``digits``: round every number to this many decimals (None: exact, so the file reads back to
    the same fleet).
    """
    from cbf_lab.geometry.shapes import Circle, Rectangle

    def num(v: float) -> str:
        return repr(float(v) if digits is None else round(float(v), digits) + 0.0)

    def vec(v: Any) -> str:
        return "[" + ", ".join(num(x) for x in v) + "]"

    lines = [f'name = "{fleet.name}"', f"t_max = {num(fleet.t_max)}", ""]
    for o in fleet.obstacles:
        lines.append("[[obstacles]]")
        lines.append(f'name = "{o.name}"')
        if isinstance(o.shape, Circle):
            lines += ['shape = "circle"', f"center = {vec(o.position + np.asarray(o.shape.center))}",
                      f"radius = {num(o.shape.radius)}"]
        elif isinstance(o.shape, Rectangle):
            lines += ['shape = "rectangle"', f"center = {vec(o.position)}",
                      f"size = {vec([2 * o.shape.half_length, 2 * o.shape.half_width])}"]
        else:
            lines += ['shape = "polygon"', "vertices = [" + ", ".join(vec(v) for v in o.shape.vertices + o.position) + "]"]
        lines.append("")
    for r in fleet.robots:
        lines += ["[[robots]]", f'name = "{r.name}"', f'dynamics = "{r.dynamics}"',
                  "vertices = [" + ", ".join(vec(v) for v in r.body.vertices) + "]"]
        if len(r.body.boxes):
            lines.append("parts = [" + ", ".join(vec(b) for b in r.body.boxes) + "]")
        lines += [f"start = {vec(r.start)}", f"goal = {vec(r.goal)}", ""]
    return "\n".join(lines)
