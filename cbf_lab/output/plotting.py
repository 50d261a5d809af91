"""Figures 1-5 of the paper, and a run at one state (:func:`fig_run`), drawn from a
:class:`~cbf_lab.record.Record` (or a shape).

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot, so the
caller decides what to do with it (``fig.savefig(...)``, or leave it as a notebook cell's
last expression to show it). Nothing here simulates: the record holds everything drawn.

Only a run of the paper's own S1 or S2 is titled with the paper's figure numbers
(:func:`paper_figures`); any other scenario's figures say what they show instead. Titles name
the parameters by their label (``"paper (M=4)"``, :attr:`cbf_lab.params.Params.label`).

Conventions (the paper's captions): robot in blue with its trajectory as a blue line,
obstacles in black with their trajectories as black lines, the goal as a silver circle.
"""

from __future__ import annotations

import functools
import string
from typing import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Polygon as PolygonPatch

from cbf_lab.config import MAX_SNAPSHOT_TIMES
from cbf_lab.params import SCENARIOS_DIR
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario, load_scenario
from cbf_lab.simulation import obstacle_tracks

ROBOT_COLOR = "tab:blue"
OBSTACLE_COLOR = "black"
GOAL_COLOR = "silver"
#: The letters of the snapshot panels, (a) to (h): one per snapshot time (MAX_SNAPSHOT_TIMES).
PANEL_LETTERS = string.ascii_lowercase[:MAX_SNAPSHOT_TIMES]
OBSTACLE_COLORS = ("tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink")


def _figure(nrows: int = 1, ncols: int = 1, width: float = 6.4, height: float = 4.8) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width, height), layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    return fig, axes


def draw_polygon(ax: Axes, vertices: np.ndarray, *, color: str, fill: bool = False, alpha: float = 1.0,
                 label: str | None = None, lw: float = 1.5) -> None:
    """Draw a closed polygon (V, 2) on ``ax``."""
    ax.add_patch(PolygonPatch(vertices, closed=True, fill=fill, facecolor=color if fill else "none",
                              edgecolor=color, alpha=alpha, lw=lw, label=label))


def fig1_collision_points(shape, M: int = 24, sampling: str = "arc_length", title: str | None = None) -> Figure:
    """Fig. 1: an obstacle represented by M sampled collision points (blue dots).

    Parameters
    ----------
    shape : cbf_lab.geometry.shapes.Shape
        The obstacle, in its own frame (metres).
    M : int
        Number of collision points (Table I: 24).
    sampling : {"arc_length", "per_edge"}
        Placement of the points (see :meth:`Shape.sample_boundary`).
    title : str or None
        Figure title; a default names Fig. 1 and M.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, (ax,) = _figure(width=5.0, height=4.0)
    draw_polygon(ax, shape.outline(), color=OBSTACLE_COLOR, fill=True, alpha=0.25, label="obstacle")
    draw_polygon(ax, shape.outline(), color=OBSTACLE_COLOR)
    pts = shape.sample_boundary(M, mode=sampling)
    ax.plot(pts[:, 0], pts[:, 1], "o", color=ROBOT_COLOR, ms=5, label=f"collision points (M = {M})")
    ax.set_aspect("equal")
    xmin, ymin, xmax, ymax = shape.bounds
    pad = 0.15 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"Fig. 1: obstacle sampled as M = {M} collision points")
    ax.legend(loc="upper right", fontsize=8)
    return fig


def draw_scene(ax: Axes, record: Record, k: int, *, trail: bool = True, show_points: bool = False) -> None:
    """Draw the scene of recorded state k: robot, its trajectory so far, obstacles, goal.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    record : Record
    k : int
        Index of the recorded state.
    trail : bool
        Draw the trajectories up to k.
    show_points : bool
        Also draw the obstacles' collision points.
    """
    goal = record.goal
    ax.add_patch(CirclePatch(goal[:2], 0.3, color=GOAL_COLOR, zorder=1, label="goal"))
    n_obs = record.obstacle_position.shape[1]
    # one legend entry per kind, also when several runs are drawn on the same axes
    labelled = {line.get_label() for line in ax.get_lines()}
    path_labelled = "obstacle paths so far" in labelled
    points_labelled = "collision points" in labelled
    for i in range(n_obs):
        outline = record.obstacle_outline(i, k)
        draw_polygon(ax, outline, color=OBSTACLE_COLOR, fill=True, alpha=0.85,
                     label="obstacles" if i == 0 else None)
        if trail and np.ptp(record.obstacle_position[:, i], axis=0).any():
            path = record.obstacle_position[: k + 1, i]
            ax.plot(path[:, 0], path[:, 1], "-", color=OBSTACLE_COLOR, lw=1,
                    label=None if path_labelled else "obstacle paths so far")
            path_labelled = True
        if show_points:
            pts = record.collision_points[record.collision_owner == i] + record.obstacle_position[k, i]
            ax.plot(pts[:, 0], pts[:, 1], ".", color="tab:cyan", ms=3,
                    label=None if points_labelled else "collision points")
            points_labelled = True
    if trail:
        ax.plot(record.pose[: k + 1, 0], record.pose[: k + 1, 1], "-", color=ROBOT_COLOR, lw=1.5,
                label="robot trajectory")
    draw_polygon(ax, record.robot_outline(k), color=ROBOT_COLOR, fill=True, alpha=0.35, label="robot")
    draw_polygon(ax, record.robot_outline(k), color=ROBOT_COLOR)
    ax.plot(*record.pose[k, :2], "+", color=ROBOT_COLOR, ms=6, ls="none", label="robot reference point")


def scene_extent(records: Record | Sequence[Record], pad: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (2,) of a box around everything the runs show, metres.

    Parameters
    ----------
    records : Record or sequence of Record
        Robot paths, goals and obstacles (over their whole motion) are included.
    pad : float
        Margin added on every side, metres.
    """
    records = [records] if isinstance(records, Record) else list(records)
    pts = []
    for rec in records:
        pts += [rec.pose[:, :2], rec.goal[None, :2]]
        for i, outline in enumerate(rec.obstacle_outlines):
            pts += [rec.obstacle_position[:, i] + outline.min(axis=0), rec.obstacle_position[:, i] + outline.max(axis=0)]
    allp = np.vstack(pts)
    return allp.min(axis=0) - pad, allp.max(axis=0) + pad


#: The paper's two experiments, by scenario file name: (snapshots figure, CBF and controls figure).
PAPER_FIGURES = {"single_integrator": (2, 3), "unicycle": (4, 5)}
#: Metres (m/s for velocities): how far a record's geometry may be from the shipped file's and
#: still be the paper's experiment (a record saved on another machine differs in the last bits).
PAPER_GEOMETRY_ATOL = 1e-9


@functools.lru_cache(maxsize=len(PAPER_FIGURES))
def _shipped_scenario(name: str) -> Scenario:
    return load_scenario(SCENARIOS_DIR / f"{name}.toml")


def paper_figures(record: Record) -> tuple[int, int] | None:
    """The paper's figure numbers of a run of S1 or S2, or None for any other scenario.

    A record is the paper's experiment when its scenario has the name of the shipped file
    (``data/scenarios/single_integrator.toml``, ``unicycle.toml``), its robot is that file's
    (not a model of your own), and its geometry is the file's: the robot's outline and start
    pose, the goal, the obstacles' names, outlines and tracks (reference points and velocities
    at every recorded time), within :data:`PAPER_GEOMETRY_ATOL`. A scenario of your own, a copy
    of S1 with one obstacle moved or its speed scaled, is not titled as one of the paper's
    figures. The parameters may differ (the title names them).

    Returns
    -------
    tuple of int or None
        (2, 3) for S1 (Fig. 2 snapshots, Fig. 3 CBF values and controls), (4, 5) for S2.
    """
    numbers = PAPER_FIGURES.get(record.scenario)
    if numbers is None or record.model:
        return None
    paper = _shipped_scenario(record.scenario)
    if record.dynamics != paper.dynamics or list(record.obstacle_names) != [o.name for o in paper.obstacles]:
        return None
    K = record.t.shape[0]
    positions, velocities = obstacle_tracks(paper, K - 1, record.params.dt)
    pairs = [(record.robot_vertices, paper.robot_vertices), (record.goal, paper.goal),
             (record.pose[0], np.array([*paper.start, paper.start_heading])),
             (record.obstacle_position, positions), (record.obstacle_velocity, velocities),
             *zip(record.obstacle_outlines, [o.shape.outline() for o in paper.obstacles])]
    same = all(a.shape == b.shape and np.allclose(a, b, rtol=0.0, atol=PAPER_GEOMETRY_ATOL) for a, b in pairs)
    return numbers if same else None


def figure_title(record: Record, what: str, fig_number: int | None, paper_index: int) -> str:
    """A figure's title: ``"Fig. 2: <title> [paper (M=4) parameters]"`` for the paper's experiment,
    ``"<what>: <title> [...]"`` for any other scenario (:func:`paper_figures`), and the verdict.

    ``fig_number`` given: that number, whatever the scenario. ``paper_index``: 0 for the
    snapshots, 1 for the CBF values and controls.
    """
    numbers = paper_figures(record) if fig_number is None else None
    head = (f"Fig. {fig_number}" if fig_number is not None else
            f"Fig. {numbers[paper_index]}" if numbers is not None else what)
    return f"{head}: {record.title} [{record.params.label} parameters]{verdict_note(record)}"


def verdict_note(record: Record) -> str:
    """The end of a figure title: ``"\\nCOLLISION with circle at t = 1.4 s (step 14)"`` for a collided run, else "".

    Reads the record's verdict (``outcome``, set by :func:`cbf_lab.verdict.collision`).
    """
    hit = record.collision if record.collided else None
    if hit is None:
        return ""
    return f"\nCOLLISION with {hit.obstacle_name} at t = {hit.time:.1f} s (step {hit.step})"


def fig_snapshots(record: Record, times: Sequence[float] | None = None, fig_number: int | None = None) -> Figure:
    """Fig. 2 / Fig. 4: four snapshots of the run at the paper's times.

    Parameters
    ----------
    record : Record
    times : sequence of float or None
        Snapshot times in s; None uses the scenario's ``snapshot_times`` (Fig. 2: 0.0, 2.3,
        4.5, 12.2 s; Fig. 4: 0.0, 5.4, 14.2, 19.8 s), at most
        :data:`~cbf_lab.config.MAX_SNAPSHOT_TIMES`. A time after the run ends shows the
        last state, and its panel title says so.
    fig_number : int or None
        Figure number for the title; None: the paper's (2 for S1, 4 for S2) when the record is
        the paper's experiment (:func:`paper_figures`), else no number ("Snapshots: ...").

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        For more than :data:`~cbf_lab.config.MAX_SNAPSHOT_TIMES` times.
    """
    times = list(times if times is not None else (record.snapshot_times or np.linspace(0, record.t[-1], 4)))
    if len(times) > MAX_SNAPSHOT_TIMES:
        raise ValueError(f"fig_snapshots: {len(times)} snapshot times, at most {MAX_SNAPSHOT_TIMES} panels "
                         f"((a) to ({PANEL_LETTERS[-1]}); MAX_SNAPSHOT_TIMES in cbf_lab/config.py)")
    n = len(times)
    ncols = 2 if n > 1 else 1
    nrows = int(np.ceil(n / ncols))
    fig, axes = _figure(nrows, ncols, width=10.0, height=4.3 * nrows)
    lo, hi = scene_extent(record)
    xlim, ylim = (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))
    for j, (ax, tq) in enumerate(zip(axes, times)):
        k = record.index_at(tq)
        draw_scene(ax, record, k)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        note = "" if abs(record.t[k] - tq) < 1e-9 else f" (run ended: t = {record.t[k]:.1f} s)"
        ax.set_title(f"({PANEL_LETTERS[j]}) t = {tq:.1f} s{note}")
        if j == 0:
            ax.legend(loc="lower right", fontsize=7)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(figure_title(record, "Snapshots", fig_number, 0))
    return fig


def plot_cbf(ax: Axes, record: Record) -> None:
    """Smallest CBF value of each obstacle over time (Fig. 3a / 5a) on ``ax``."""
    t = record.t[: record.min_h.shape[0]]
    for i, name in enumerate(record.obstacle_names):
        ax.plot(t, record.min_h[:, i], color=OBSTACLE_COLORS[i % len(OBSTACLE_COLORS)], label=f"{name}")
    ax.axhline(0.0, color="black", ls="--", lw=1, label="h = 0")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("min_j h_ij (m)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)


def plot_controls(ax: Axes, record: Record) -> None:
    """Controls over time with their bounds as dashed lines (Fig. 3b / 5b) on ``ax``."""
    t = record.t[: record.control.shape[0]]
    palette = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
    colors = [palette[j % len(palette)] for j in range(len(record.control_names))]  # any number of inputs
    for j, (name, unit) in enumerate(zip(record.control_names, record.control_units)):
        ax.step(t, record.control[:, j], where="post", color=colors[j], label=f"{name} ({unit})")
    bounds = sorted(set(float(b) for b in record.u_max))
    for j, b in enumerate(record.u_max):
        style = dict(color="black" if len(bounds) == 1 else colors[j], ls="--", lw=1)
        ax.axhline(b, **style, label="bounds" if j == 0 else None)
        ax.axhline(-b, **style)
    ax.set_xlabel("t (s)")
    units = list(dict.fromkeys(record.control_units))  # in order, once each
    ax.set_ylabel(f"control ({', '.join(units)})")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)


def fig_cbf_controls(record: Record, fig_number: int | None = None) -> Figure:
    """Fig. 3 / Fig. 5: (a) CBF values over time, (b) controls over time with bounds.

    Parameters
    ----------
    record : Record
    fig_number : int or None
        Figure number for the title; None: the paper's (3 for S1, 5 for S2) when the record is
        the paper's experiment (:func:`paper_figures`), else no number ("CBF values and controls: ...").

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, (ax_h, ax_u) = _figure(1, 2, width=11.0, height=4.0)
    plot_cbf(ax_h, record)
    ax_h.set_title("(a) Changes in CBFs")
    plot_controls(ax_u, record)
    ax_u.set_title("(b) Changes in control variables")
    fig.suptitle(figure_title(record, "CBF values and controls", fig_number, 1))
    return fig


def fig_clearance(record: Record, title: str | None = None) -> Figure:
    """Exact clearance (robot polygon to obstacle shape) beside the sampled min h, over time.

    A negative clearance with a positive sampled h is the pass-through of C12.
    """
    fig, (ax,) = _figure(width=7.0, height=4.0)
    t_h = record.t[: record.min_h.shape[0]]
    for i, name in enumerate(record.obstacle_names):
        c = OBSTACLE_COLORS[i % len(OBSTACLE_COLORS)]
        ax.plot(record.t, record.clearance[:, i], color=c, label=f"{name}: exact clearance")
        ax.plot(t_h, record.min_h[:, i], color=c, ls=":", label=f"{name}: sampled min h")
    ax.axhline(0.0, color="black", ls="--", lw=1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_title(title or f"Exact clearance vs sampled h: {record.title}{verdict_note(record)}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def fig_run(record: Record, k: int | None = None, *, title: str | None = None) -> Figure:
    """A run at one state: its scene then, its CBF values and its controls over time (the explorers' figure).

    Parameters
    ----------
    record : Record
        A run of any outcome; one that stopped early is drawn up to its last state.
    k : int or None
        Recorded state shown in the scene panel (None: the last one). The CBF and control
        panels mark its time with a vertical line.
    title : str or None
        First line of the figure title (None: the scenario's title), followed by the
        parameter-set name; the second line is always the outcome (:meth:`Record.outcome_text`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    last = record.t.size - 1
    k = last if k is None else int(np.clip(k, 0, last))
    fig = Figure(figsize=(12.0, 6.4), layout="constrained")
    axes = fig.subplot_mosaic([["scene", "cbf"], ["scene", "u"]], width_ratios=(1.25, 1.0))
    ax_s, ax_h, ax_u = axes["scene"], axes["cbf"], axes["u"]
    draw_scene(ax_s, record, k)
    lo, hi = scene_extent(record, pad=1.0)
    ax_s.set_xlim(lo[0], hi[0])
    ax_s.set_ylim(lo[1], hi[1])
    ax_s.set_aspect("equal")
    ax_s.set_xlabel("x (m)")
    ax_s.set_ylabel("y (m)")
    ax_s.set_title(f"scene at t = {record.t[k]:.1f} s")
    ax_s.legend(loc="lower right", fontsize=7)
    plot_cbf(ax_h, record)
    ax_h.set_title("smallest CBF value per obstacle")
    plot_controls(ax_u, record)
    ax_u.set_title("controls")
    for ax in (ax_h, ax_u):
        ax.axvline(record.t[k], color="grey", lw=0.8, ls=":")
        ax.set_xlim(0.0, max(float(record.t[-1]), record.params.dt))
    name = record.params.name
    fig.suptitle(f"{title or record.title} [{name} parameters]\n{record.outcome_text()}")
    return fig
