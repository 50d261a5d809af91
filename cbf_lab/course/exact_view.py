"""Views of the exact whole-body CBF (notebook 09, beyond the paper): close-ups, clearance over time, explorer.

The exact rows are built by :mod:`cbf_lab.barriers.exact_cbf`; this module only draws them
(the notebook checks them itself, in a few lines of the library's API):

- :func:`corner_closeup` collects what the close-up figure of a robot corner between two
  collision points needs (:class:`CornerCloseup`: the sampled h of every point, the signed
  distance of every robot vertex in the obstacle's field, the exact clearance, the overlap);
  :func:`fig_corner_closeup` draws it;
- :func:`fig_clearance_runs` draws the exact clearance of several runs over time;
- :func:`exact_explorer` is the panel: a scenario of the seed set, a sampled run at a chosen M
  beside an exact run (:func:`explorer_view`, drawn by :func:`draw_pair`).

Nothing here uses pyplot: figures are :class:`matplotlib.figure.Figure` objects.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import ipywidgets as widgets
import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from cbf_lab.geometry.clearance import clearance
from cbf_lab.geometry.frames import body_to_world, world_to_body
from cbf_lab.study.generator import load_seed_set, random_scenario
from cbf_lab.params import MODELS, load_params
from cbf_lab.output.plotting import draw_polygon, draw_scene, scene_extent
from cbf_lab.record import Record
from cbf_lab.geometry.shapes import Shape
from cbf_lab.simulation import simulate
from cbf_lab.study.methods import Method, method_params
from cbf_lab.panels.panel import Panel

__all__ = [
    "CornerCloseup", "corner_closeup", "draw_pair", "exact_explorer",
    "explorer_view", "fig_clearance_runs", "fig_corner_closeup",
]


def _r3(value: float) -> float:
    """Round to 3 decimals, with -0.0 turned into 0.0 (for printed numbers)."""
    return round(float(value), 3) + 0.0


# ----------------------------------------------------------------------------- close-ups
@dataclass(frozen=True)
class CornerCloseup:
    """One configuration of a robot and one obstacle, with its collision points, for a close-up.

    Attributes
    ----------
    label : str
        What the configuration is (used in figure titles).
    pose : numpy.ndarray
        (3,) robot pose (x, y, theta), metres and radians.
    obstacle_position : numpy.ndarray
        (2,) obstacle reference point, metres.
    robot_field : Shape
        The robot's RC-ESDF shape in its body frame (the field the sampled CBF uses).
    robot_polygon : Shape
        The robot's exact polygon in its body frame.
    obstacle : Shape
        The obstacle in its own frame.
    robot_world : numpy.ndarray
        (V, 2) robot polygon vertices in the world, metres.
    obstacle_world : numpy.ndarray
        (K, 2) obstacle outline in the world, metres.
    samples : numpy.ndarray
        (N, 2) the obstacle's collision points in the world, metres.
    h : numpy.ndarray
        (N,) sampled CBF value of each point: RC-ESDF of the robot at the point minus its
        offset (a margin; a circle's radius when the point is its centre), metres.
    vertex_sdf : numpy.ndarray
        (V,) signed distance of each robot vertex in the obstacle's field, metres
        (negative: inside the obstacle).
    corner : int
        Index of the deepest robot vertex (smallest ``vertex_sdf``).
    between : tuple of int
        Indices into ``samples`` of the two neighbouring collision points on either side of
        the corner's closest boundary point (along the obstacle's boundary).
    clearance : float
        Exact clearance between the robot's polygon and the obstacle, metres (< 0: overlap).
    overlap : numpy.ndarray
        (P, 2) outline of the overlap of the two shapes (largest piece), empty (0, 2) if none.
    """

    label: str
    pose: np.ndarray
    obstacle_position: np.ndarray
    robot_field: Shape
    robot_polygon: Shape
    obstacle: Shape
    robot_world: np.ndarray
    obstacle_world: np.ndarray
    samples: np.ndarray
    h: np.ndarray
    vertex_sdf: np.ndarray
    corner: int
    between: tuple[int, int]
    clearance: float
    overlap: np.ndarray

    @property
    def depth(self) -> float:
        """Depth of the deepest robot vertex inside the obstacle, metres (<= 0 if none is inside)."""
        return float(-self.vertex_sdf[self.corner])

    @property
    def min_h(self) -> float:
        """Smallest sampled h over the obstacle's collision points, metres."""
        return float(self.h.min())

    @property
    def spacing(self) -> float:
        """Distance between the two collision points around the corner, metres."""
        a, b = self.samples[list(self.between)]
        return float(np.hypot(*(a - b)))


def corner_closeup(
    robot_field: Shape,
    robot_polygon: Shape,
    pose: np.ndarray,
    obstacle: Shape,
    obstacle_position: np.ndarray,
    samples_local: np.ndarray,
    offsets: np.ndarray | float = 0.0,
    label: str = "",
) -> CornerCloseup:
    """Collect a close-up of a robot pose against one obstacle and its collision points.

    Parameters
    ----------
    robot_field : Shape
        Robot RC-ESDF shape in its body frame (the sampled CBF's field: the paper's union).
    robot_polygon : Shape
        Robot's exact polygon in its body frame (for the vertices and the clearance).
    pose : numpy.ndarray
        (3,) robot pose (x, y, theta), metres and radians.
    obstacle : Shape
        Obstacle shape in its own frame.
    obstacle_position : numpy.ndarray
        (2,) obstacle reference point, metres.
    samples_local : numpy.ndarray
        (N, 2) the obstacle's collision points in its own frame, metres, in boundary order.
    offsets : float or numpy.ndarray
        (N,) or scalar subtracted from each point's RC-ESDF value (margin, circle radius), metres.
    label : str
        Description for figure titles.

    Returns
    -------
    CornerCloseup
    """
    pose = np.asarray(pose, dtype=float).reshape(3)
    o = np.asarray(obstacle_position, dtype=float).reshape(2)
    p, theta = pose[:2], float(pose[2])
    samples = np.asarray(samples_local, dtype=float).reshape(-1, 2) + o
    h = robot_field.sdf(world_to_body(samples, p, theta))[0] - np.asarray(offsets, dtype=float)
    robot_world = body_to_world(np.asarray(robot_polygon.vertices), p, theta)
    vertex_sdf = obstacle.sdf(robot_world - o)[0]
    corner = int(np.argmin(vertex_sdf))
    placed_robot = robot_polygon.transformed(p, theta)
    placed_obstacle = obstacle.transformed(o, 0.0)
    gap = float(clearance(placed_robot, placed_obstacle))
    obstacle_world = obstacle.outline() + o
    ring = shapely.LinearRing(obstacle_world)
    s = np.array([ring.project(shapely.Point(q)) for q in samples])
    s_c = ring.project(shapely.Point(robot_world[corner]))
    order = np.argsort(s)
    before = np.searchsorted(s[order], s_c, side="right") - 1  # -1 wraps to the last one
    between = (int(order[before % len(order)]), int(order[(before + 1) % len(order)]))
    inter = placed_robot.to_shapely().intersection(placed_obstacle.to_shapely())
    pieces = [g for g in getattr(inter, "geoms", [inter]) if isinstance(g, shapely.Polygon) and g.area > 0]
    overlap = (np.asarray(max(pieces, key=lambda g: g.area).exterior.coords)[:-1] if pieces else np.zeros((0, 2)))
    return CornerCloseup(label, pose, o, robot_field, robot_polygon, obstacle, robot_world, obstacle_world,
                         samples, h, vertex_sdf, corner, between, gap, overlap)


def fig_corner_closeup(closeup: CornerCloseup, *, pad: float = 0.55, title: str | None = None) -> Figure:
    """Zoomed figure of a robot corner between two collision points.

    Draws the obstacle (grey), the robot's polygon (blue), the overlap (red), every collision
    point coloured by the sign of its sampled h (with its value next to the points near the
    corner) and the deepest robot vertex (red star).

    Parameters
    ----------
    closeup : CornerCloseup
    pad : float
        Half size of the zoomed window around the corner, metres.
    title : str, optional
        Figure title (default: the label, the smallest sampled h and the clearance).

    Returns
    -------
    matplotlib.figure.Figure
        One Axes, x and y in metres (world frame).
    """
    fig = Figure(figsize=(7.5, 5.6), layout="constrained")
    ax = fig.subplots()
    draw_polygon(ax, closeup.obstacle_world, color="black", fill=True, alpha=0.25, label="obstacle")
    draw_polygon(ax, closeup.obstacle_world, color="black")
    draw_polygon(ax, closeup.robot_world, color="tab:blue", fill=True, alpha=0.3, label="robot (exact polygon)")
    draw_polygon(ax, closeup.robot_world, color="tab:blue")
    if len(closeup.overlap):
        draw_polygon(ax, closeup.overlap, color="tab:red", fill=True, alpha=0.6,
                     label=f"overlap, {closeup.depth:.3f} m deep")
    c = closeup.robot_world[closeup.corner]
    near = np.hypot(*(closeup.samples - c).T) <= 1.5 * pad
    ok = closeup.h >= 0
    ax.plot(*closeup.samples[ok].T, "o", color="tab:cyan", mec="black", ms=8, label="collision point, h >= 0")
    if (~ok).any():
        ax.plot(*closeup.samples[~ok].T, "o", color="tab:orange", mec="black", ms=8, label="collision point, h < 0")
    for q, hv in zip(closeup.samples[near], closeup.h[near]):
        ax.annotate(f"h = {_r3(hv):.3f}", q, xytext=(6, 6), textcoords="offset points", fontsize=8)
    a, b = closeup.samples[list(closeup.between)]
    ax.plot([a[0], b[0]], [a[1], b[1]], ":", color="tab:cyan", lw=1.5)
    ax.plot(*c, "*", color="tab:red", mec="black", ms=16, label="deepest robot corner")
    ax.set_xlim(c[0] - pad, c[0] + pad)
    ax.set_ylim(c[1] - pad, c[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ax.set_title(title or f"{closeup.label}: min sampled h {_r3(closeup.min_h):.3f} m, "
                 f"exact clearance {_r3(closeup.clearance):.3f} m", fontsize=10)
    return fig


# ----------------------------------------------------------------------------- runs over time
def _plot_clearance(ax: Axes, records: Mapping[str, Record], t_mark: float | None = None, show_h: bool = True) -> None:
    for j, (label, rec) in enumerate(records.items()):
        colour = f"C{j}"
        ax.plot(rec.t, rec.clearance.min(axis=1), color=colour, lw=1.8, label=f"{label}: exact clearance")
        if show_h and rec.min_h.size:
            ax.plot(rec.t[: rec.min_h.shape[0]], rec.min_h.min(axis=1), color=colour, ls=":", lw=1.2,
                    label=f"{label}: min CBF value h")
    ax.axhline(0.0, color="black", lw=1, ls="--", label="zero distance (contact)")
    if t_mark is not None:
        ax.axvline(t_mark, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def fig_clearance_runs(
    records: Mapping[str, Record], title: str | None = None, ylim: tuple[float, float] | None = None,
    show_h: bool = True,
) -> Figure:
    """Smallest exact clearance (over the obstacles) of several runs over time, with their min h dotted.

    Parameters
    ----------
    records : mapping of str to Record
        Runs by label.
    title : str, optional
        Figure title.
    ylim : (float, float), optional
        y range in metres (to zoom in on the contact).
    show_h : bool
        Also draw each run's smallest CBF value h (dotted).

    Returns
    -------
    matplotlib.figure.Figure
        One Axes: t in s, distance in m.
    """
    fig = Figure(figsize=(8.0, 4.0), layout="constrained")
    ax = fig.subplots()
    _plot_clearance(ax, records, show_h=show_h)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_title(title or "Exact clearance over time")
    return fig


# ----------------------------------------------------------------------------- the explorer
def _method_label(record: Record) -> str:
    """Short name of a run's CBF: "sampled, M = 24", "sampled, 0.1 m spacing", "exact", "exact + guard 0.054 m"."""
    prm = record.params
    if prm.cbf == "exact":
        return "exact" + (f" + guard {prm.discrete_guard:.3f} m" if prm.discrete_guard > 0 else "")
    if prm.spacing > 0:
        return f"sampled, {prm.spacing:g} m spacing"
    return f"sampled, M = {prm.M}"


def draw_pair(sampled: Record, exact: Record, k: int | None = None, t: float | None = None,
              title: str | None = None) -> Figure:
    """A sampled run beside an exact run of the same scenario, and their exact clearance over time.

    Parameters
    ----------
    sampled, exact : Record
        The two runs.
    k : int, optional
        Recorded state drawn in both scenes (clamped to each run's length).
    t : float, optional
        Time drawn in both scenes, s (used when ``k`` is None; default: the end of each run).
    title : str, optional
        First line of the title (default: the scenario's title).

    Returns
    -------
    matplotlib.figure.Figure
        Three Axes: the sampled run's scene (with its collision points), the exact run's scene
        (with the obstacle vertices of its rows (a)), and the smallest exact clearance of both
        runs over time (m), with a vertical line at the time shown.
    """
    fig = Figure(figsize=(15.0, 5.0), layout="constrained")
    axes = fig.subplots(1, 3, width_ratios=(1.0, 1.0, 1.1))
    lo, hi = scene_extent([sampled, exact], pad=1.0)
    shown = []
    for ax, rec in zip(axes[:2], (sampled, exact)):
        last = rec.t.size - 1
        if k is not None:
            kk = int(np.clip(k, 0, last))
        elif t is not None:
            kk = rec.index_at(t)
        else:
            kk = last
        shown.append(float(rec.t[kk]))
        draw_scene(ax, rec, kk, show_points=True)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        gap = rec.clearance[kk].min() if rec.clearance.size else math.inf
        head, _, tail = rec.outcome_text().partition("; ")
        ax.set_title(f"{_method_label(rec)}: t = {rec.t[kk]:.1f} s, clearance {_r3(gap):.3f} m\n{head}\n{tail}",
                     fontsize=8)
    axes[0].legend(loc="lower right", fontsize=7)
    _plot_clearance(axes[2], {_method_label(sampled): sampled, _method_label(exact): exact}, t_mark=shown[0])
    axes[2].set_title("smallest exact clearance over the obstacles", fontsize=9)
    fig.suptitle(title or sampled.title)
    return fig


def explorer_view(
    scenario_key: tuple[int, str],
    M: int,
    exact_method: str = "exact",
    focus: str = "closest",
    t: float = 20.0,
    params: str = "paper",
    cache: dict | None = None,
) -> tuple[Record, Record, Figure]:
    """The explorer's callback: run (or reuse) both runs of a seed's scenario and draw them.

    Parameters
    ----------
    scenario_key : (int, str)
        ``(seed, dynamics)`` of :func:`cbf_lab.study.generator.random_scenario`.
    M : int
        Collision points per obstacle of the sampled run.
    exact_method : {"exact", "exact_guard"}
        The exact run's method (see :func:`cbf_lab.study.methods.method_params`).
    focus : {"closest", "slider"}
        Scene state: the sampled run's smallest exact clearance (both panels at that time),
        or the time ``t``.
    t : float
        Time of the scenes when ``focus`` is "slider", s.
    params : str
        Parameter set name.
    cache : dict, optional
        Runs by (seed, dynamics, method, params): a run is simulated once per key.

    Returns
    -------
    sampled : Record
    exact : Record
    figure : matplotlib.figure.Figure
        From :func:`draw_pair`.

    Raises
    ------
    ValueError
        For an unknown focus, dynamics or method.
    """
    if focus not in ("closest", "slider"):
        raise ValueError(f"focus must be 'closest' or 'slider', got {focus!r}")
    seed, dyn = scenario_key
    if dyn not in MODELS:
        raise ValueError(f"unknown dynamics {dyn!r}; use one of {', '.join(MODELS)}")
    cache = {} if cache is None else cache
    runs = []
    for method in (Method(M=int(M)), Method.parse(exact_method)):
        key = (int(seed), dyn, method.label, params)
        if key not in cache:
            scenario = random_scenario(int(seed), dyn)
            cache[key] = simulate(scenario, method_params(scenario, load_params(params, dyn), method))
        runs.append(cache[key])
    sampled, exact = runs
    if focus == "closest":
        t = float(sampled.t[int(np.argmin(sampled.clearance.min(axis=1)))])
    title = (f"seed {seed} ({dyn.replace('_', ' ')}): sampled min clearance {_r3(sampled.clearance.min()):.3f} m, "
             f"exact min clearance {_r3(exact.clearance.min()):.3f} m")
    return sampled, exact, draw_pair(sampled, exact, t=t, title=title)


def exact_explorer(
    seeds: Sequence[tuple[int, str]] | None = None,
    start: tuple[int, str] | None = None,
    M: int = 24,
    params: str = "paper",
) -> Panel:
    """Pick a scenario of the seed set and M: the sampled run beside the exact one.

    Parameters
    ----------
    seeds : sequence of (int, str), optional
        The scenarios offered (default: the study's seed set).
    start : (int, str), optional
        The scenario shown first (default: the first one).
    M : int
        Starting M of the sampled run (the slider runs from 4 to 64).
    params : str
        Parameter set name.

    Returns
    -------
    Panel
        Calls :func:`explorer_view` now and on every change (``result``: its tuple
        ``(sampled, exact, figure)``); sliders have ``continuous_update=False``.

    Raises
    ------
    ValueError
        If ``start`` is not among the options.
    """
    seeds = load_seed_set() if seeds is None else seeds
    options = [(f"seed {seed}, {dyn.replace('_', ' ')}", (int(seed), dyn)) for seed, dyn in seeds]
    values = [v for _, v in options]
    start = values[0] if start is None else (int(start[0]), start[1])
    if start not in values:
        raise ValueError(f"start {start!r} is not among the scenarios offered")
    t_max = load_params(params, start[1]).t_max
    style = {"description_width": "10em"}
    layout = widgets.Layout(width="32em")
    controls: dict[str, widgets.ValueWidget] = {
        "scenario_key": widgets.Dropdown(options=options, value=start, description="scenario", style=style,
                                         layout=layout),
        "M": widgets.IntSlider(value=int(M), min=4, max=64, step=1, description="M (sampled run)",
                               continuous_update=False, style=style, layout=layout),
        "exact_method": widgets.Dropdown(options=[("exact", "exact"), ("exact + discrete-time guard", "exact_guard")],
                                         value="exact", description="exact run", style=style, layout=layout),
        "focus": widgets.Dropdown(options=[("closest approach (sampled)", "closest"), ("time slider", "slider")],
                                  value="closest", description="scenes at", style=style, layout=layout),
        "t": widgets.FloatSlider(value=t_max, min=0.0, max=t_max, step=0.1, description="t (s)",
                                 continuous_update=False, style=style, layout=layout),
    }
    cache: dict = {}
    return Panel(functools.partial(explorer_view, params=params, cache=cache), controls)
