"""Helpers of the course notebooks 01-02: the point-robot world, its pictures and explorer, the field maps.

Nothing here is a new method: every number comes from the library (the CBF rows of
:func:`cbf_lab.barriers.cbf.point_rows`, the QP of :class:`cbf_lab.controller.CLFCBFQP`, the
fields of :mod:`cbf_lab.geometry.shapes`, the CLFs of :mod:`cbf_lab.barriers.clf`). This module only puts
those pieces into the shapes a lesson needs and draws them. Figures are
:class:`matplotlib.figure.Figure` objects built without pyplot; a function that also
computes numbers returns them beside the figure (a small named tuple, figure last), never
attached to it. The explorers are :class:`cbf_lab.panels.panel.Panel` objects.

Notebook 01 (CLF and CBF on a point robot)
    :func:`point_robot_rows`, :func:`point_robot_run`, :func:`fig_safe_set`,
    :func:`control_plane_view`, :func:`point_robot_view` (the explorer's view),
    :func:`point_robot_explorer`.
Notebook 02 (the RC-ESDF)
    :func:`fig_sdf`.

The method's own references live in the library: the sampled reference field and the rectangle's
non-smooth set in :mod:`cbf_lab.geometry.reference`, the sampling-gap corner in
:mod:`cbf_lab.geometry.sampling_gap`, the margin m(n) in :func:`cbf_lab.barriers.cbf.cbf_margin`.
What a notebook says in a few lines of the library (finite differences, eq. (22) as printed beside
the corrected form, the run time of a notebook, a figure drawn once) is written in the notebook; the
graded checks live in :mod:`cbf_lab.course.checks`, which use :func:`point_robot_rows` as a reference.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import ipywidgets as widgets
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch
from numpy.typing import ArrayLike

from cbf_lab.barriers.cbf import CBFRows, point_rows
from cbf_lab.controller import CLFCBFQP
from cbf_lab.panels.panel import Panel
from cbf_lab.dynamics import SingleIntegrator
from cbf_lab.errors import SolverError
from cbf_lab.output.control_plane import ControlPlane, draw_control_plane, fig_control_plane
from cbf_lab.output.plotting import ROBOT_COLOR
from cbf_lab.geometry.shapes import Circle, Shape

__all__ = [
    "POINT_SCENE",
    "point_robot_rows",
    "point_robot_run",
    "fig_safe_set",
    "PlaneQP",
    "ControlPlaneView",
    "control_plane_view",
    "PointRobotView",
    "point_robot_view",
    "point_robot_explorer",
    "fig_sdf",
]

#: The point-robot world of notebook 01: start, goal, obstacle centre (metres), radius (m).
POINT_SCENE: dict[str, Any] = {
    "start": (0.0, 0.0),
    "goal": (6.0, 0.6),
    "center": (3.0, 0.2),
    "radius": 1.0,
    "extent": (-1.0, 7.0, -2.5, 3.0),
}

#: Fill colours of the safe set {h >= 0} and of the obstacle {h < 0}.
SAFE_COLOR = "#d8f0d8"
UNSAFE_COLOR = "#9e9e9e"


@dataclasses.dataclass(frozen=True)
class PlaneQP:
    """The numbers of one point-robot QP drawn in the control plane (eq. 24 without the heading CLF).

    Attributes
    ----------
    h : float
        CBF value ``|x - c| - r``, m.
    Lgh : numpy.ndarray, shape (2,)
        Its gradient ``L_g h`` (the CBF row is ``L_g h u >= -alpha h``), dimensionless.
    V : float
        Distance CLF ``|x - goal|^2``, m^2.
    LgV : numpy.ndarray, shape (2,)
        ``L_g V`` (the CLF row is ``L_g V u <= -gamma V + delta``), m.
    feasible_vertices : numpy.ndarray, shape (K, 2)
        The zero-slack feasible set (input box, CBF and CLF half-planes), m/s; K = 0 when empty.
    u : numpy.ndarray, shape (2,), or None
        The QP's answer u*, m/s (None: infeasible).
    delta : float or None
        Its CLF slack, m^2/s (None: infeasible).
    """

    h: float
    Lgh: np.ndarray
    V: float
    LgV: np.ndarray
    feasible_vertices: np.ndarray
    u: np.ndarray | None
    delta: float | None


class ControlPlaneView(NamedTuple):
    """What :func:`control_plane_view` returns (the figure last, as a panel wants)."""

    qp: PlaneQP
    figure: Figure


class PointRobotView(NamedTuple):
    """What :func:`point_robot_view` returns: first QP, closed loop, figure."""

    qp: PlaneQP
    run: dict[str, Any]
    figure: Figure


# ======================================================================================
# small shared helpers
# ======================================================================================


def _grid(extent: Sequence[float], resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X, Y (R, C) of a meshgrid over extent (m), C = resolution, R in proportion (>= 2); and the (R * C, 2) points."""
    xmin, xmax, ymin, ymax = (float(v) for v in extent)
    ny = max(2, int(round(resolution * (ymax - ymin) / (xmax - xmin))))
    X, Y = np.meshgrid(np.linspace(xmin, xmax, int(resolution)), np.linspace(ymin, ymax, ny))
    return X, Y, np.column_stack((X.ravel(), Y.ravel()))


def _outline_patch(ax: Axes, vertices: np.ndarray, color: str = "black", lw: float = 1.5) -> None:
    ax.add_patch(PolygonPatch(vertices, closed=True, fill=False, edgecolor=color, lw=lw))


def _new_figure(ncols: int = 1, width: float = 6.4, height: float = 4.8) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(width, height), layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    return fig, list(axes)


# ======================================================================================
# notebook 01: a point robot and one disc
# ======================================================================================


def point_robot_rows(x: ArrayLike, center: ArrayLike, radius: float, u_max: float = 2.0) -> CBFRows:
    """The CBF row of a point robot (single integrator) and one disc obstacle.

    The point robot must keep ``h(x) = |x - c| - r >= 0``. In the paper's language: the
    RC-ESDF of a point robot is ``|q_b|``, and a disc is handled exactly as one
    collision point at its centre with the radius subtracted (the authors' circle
    model, ``h = RC-ESDF(centre) - r``). The library computes exactly that with
    :func:`cbf_lab.barriers.cbf.point_rows`, taking as "robot shape" the disc of radius ``r``
    around the robot's point: ``Circle(r).sdf(q_b) = |q_b| - r``.

    Parameters
    ----------
    x : array_like, shape (2,)
        Robot position (x, y), metres.
    center : array_like, shape (2,)
        Obstacle centre c, metres (static).
    radius : float
        Obstacle radius r, metres, > 0.
    u_max : float
        Input bound of the model (only used to build it), m/s.

    Returns
    -------
    CBFRows
        One row: ``h`` (1,) in metres, ``Lgh`` (1, 2) = ((x - c) / |x - c|)^T,
        ``Lfh`` = ``dh_dt`` = 0 (static obstacle, drift-free robot).
    """
    model = SingleIntegrator(u_max=(u_max, u_max))
    c = np.asarray(center, dtype=float).reshape(1, 2)
    return point_rows(model, Circle(radius), np.asarray(x, dtype=float), c, np.zeros((1, 2)),
                      np.zeros(1, dtype=int))


def _controller(alpha: float, gamma: float, u_max: float, R: Sequence[float], slack_weight: float) -> CLFCBFQP:
    model = SingleIntegrator(u_max=(u_max, u_max))
    return CLFCBFQP(model, R, slack_weight, gamma_d=gamma, gamma_theta=1.0, alpha=alpha)


def point_robot_run(
    start: ArrayLike,
    goal: ArrayLike,
    center: ArrayLike,
    radius: float,
    alpha: float = 1.0,
    gamma: float = 1.0,
    u_max: float = 2.0,
    dt: float = 0.1,
    t_max: float = 15.0,
    R: Sequence[float] = (2.0, 2.0),
    slack_weight: float = 1000.0,
    tol: float = 0.05,
) -> dict[str, Any]:
    """Closed loop of the CLF-CBF-QP (eq. 24 without the heading CLF) for a point robot.

    Each step builds the one CBF row with :func:`point_robot_rows`, solves the QP with
    :class:`cbf_lab.controller.CLFCBFQP` and advances the single integrator with forward
    Euler, ``x_{k+1} = x_k + dt u_k``. It stops on arrival (within ``tol`` of the goal),
    at ``t_max`` or when the QP fails (then ``outcome`` says so).

    Parameters
    ----------
    start, goal, center : array_like, shape (2,)
        Start, goal and obstacle centre, metres.
    radius : float
        Obstacle radius, metres.
    alpha : float
        CBF gain, alpha(h) = alpha h, 1/s.
    gamma : float
        CLF gain, gamma(V) = gamma V, 1/s.
    u_max : float
        Box bound |u_x|, |u_y| <= u_max, m/s.
    dt, t_max : float
        Time step and horizon, s.
    R : sequence of float, length 2
        Diagonal of the control weight.
    slack_weight : float
        Slack weight.
    tol : float
        Arrival tolerance, metres.

    Returns
    -------
    dict
        ``t`` (K,) s; ``x`` (K, 2) m; ``h`` (K,) m, ``|x - c| - r`` at every state;
        ``u`` (K-1, 2) m/s; ``V`` (K-1,) m^2; ``delta`` (K-1,) CLF slack, m^2/s;
        ``outcome`` str ("arrived", "timed_out" or "infeasible"); ``arrived`` bool.
    """
    ctrl = _controller(alpha, gamma, u_max, R, slack_weight)
    goal = np.asarray(goal, dtype=float)
    center = np.asarray(center, dtype=float)
    x = np.asarray(start, dtype=float).copy()
    n_steps = int(round(t_max / dt))
    xs, us, Vs, ds = [x], [], [], []
    outcome = "timed_out"
    if np.hypot(*(x - goal)) <= tol:
        outcome, n_steps = "arrived", 0
    for k in range(n_steps):
        rows = point_robot_rows(x, center, radius, u_max)
        try:
            sol = ctrl.solve(x, goal, rows, step=k)
        except SolverError:
            outcome = "infeasible"
            break
        x = ctrl.model.step(x, sol.u, dt)
        xs.append(x)
        us.append(sol.u)
        Vs.append(sol.V[0])
        ds.append(sol.delta[0])
        if np.hypot(*(x - goal)) <= tol:
            outcome = "arrived"
            break
    X = np.array(xs)
    h = np.hypot(X[:, 0] - center[0], X[:, 1] - center[1]) - radius
    return {
        "t": np.arange(len(X)) * dt,
        "x": X,
        "h": h,
        "u": np.array(us).reshape(-1, 2),
        "V": np.array(Vs),
        "delta": np.array(ds),
        "outcome": outcome,
        "arrived": outcome == "arrived",
    }


def _draw_world(ax: Axes, center: ArrayLike, radius: float, extent: Sequence[float]) -> None:
    """Safe set {h >= 0} (light green), obstacle {h < 0} (grey), h = 0 and h contours."""
    X, Y, pts = _grid(extent, 240)
    h = (np.hypot(pts[:, 0] - center[0], pts[:, 1] - center[1]) - radius).reshape(X.shape)
    ax.contourf(X, Y, h, levels=[h.min() - 1.0, 0.0, h.max() + 1.0], colors=[UNSAFE_COLOR, SAFE_COLOR])
    cs = ax.contour(X, Y, h, levels=[0.5, 1.0, 2.0, 3.0], colors="tab:green", linewidths=0.6, alpha=0.7)
    ax.clabel(cs, fmt="h = %.1f", fontsize=7)
    ax.contour(X, Y, h, levels=[0.0], colors="black", linewidths=1.8)
    ax.plot([], [], color="black", lw=1.8, label="h = 0 (boundary of C)")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def fig_safe_set(
    center: ArrayLike,
    radius: float,
    runs: Sequence[Mapping[str, Any]] = (),
    labels: Sequence[str] = (),
    goal: ArrayLike | None = None,
    extent: Sequence[float] = POINT_SCENE["extent"],
    title: str = "Safe set C = {h >= 0} of a point robot",
) -> Figure:
    """The safe set of a point robot and a disc, with closed-loop trajectories.

    Parameters
    ----------
    center : array_like, shape (2,)
        Disc centre, metres.
    radius : float
        Disc radius, metres.
    runs : sequence of dict
        Results of :func:`point_robot_run` (uses ``x`` (K, 2)), drawn as lines.
    labels : sequence of str
        One legend label per run.
    goal : array_like, shape (2,), optional
        Drawn as a silver dot.
    extent : (xmin, xmax, ymin, ymax)
        Plot window, metres.
    title : str
        Axes title.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: filled safe set (green) and obstacle (grey), the level set h = 0 in
        black, contours h = 0.5, 1, 2, 3 m, one line per run.
    """
    fig, (ax,) = _new_figure(width=7.0, height=5.0)
    _draw_world(ax, center, radius, extent)
    colors = ("tab:blue", "tab:orange", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:cyan")
    for i, run in enumerate(runs):
        X = run["x"]
        label = labels[i] if i < len(labels) else f"run {i}"
        ax.plot(X[:, 0], X[:, 1], "-", color=colors[i % len(colors)], lw=1.8, label=label)
        ax.plot(X[0, 0], X[0, 1], "o", color=colors[i % len(colors)], ms=4)
    if goal is not None:
        ax.plot(goal[0], goal[1], "o", color="silver", mec="black", ms=10, label="goal")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    return fig


def _control_plane(
    x: np.ndarray,
    goal: np.ndarray,
    center: np.ndarray,
    radius: float,
    alpha: float,
    gamma: float,
    u_max: float,
    R: Sequence[float],
    slack_weight: float,
) -> tuple[PlaneQP, ControlPlane]:
    """The point robot's QP at x: its numbers, and its rows as a control plane to draw."""
    rows = point_robot_rows(x, center, radius, u_max)
    ctrl = _controller(alpha, gamma, u_max, R, slack_weight)
    G, hc, V = ctrl.clf_rows(x, goal)
    b_cbf = rows.Lfh + rows.dh_dt + alpha * rows.h  # L_g h u >= -b (24d)
    try:
        sol = ctrl.solve(x, goal, rows)
    except SolverError:
        u, delta = None, None
    else:
        u, delta = sol.u.copy(), float(sol.delta[0])
    plane = ControlPlane(G[0, :2], float(hc[0]), rows.Lgh, b_cbf, (u_max, u_max), u, delta)
    qp = PlaneQP(h=float(rows.h[0]), Lgh=rows.Lgh[0].copy(), V=float(V[0]), LgV=plane.LgV.copy(),
                 feasible_vertices=plane.feasible_vertices(), u=u, delta=delta)
    return qp, plane


def control_plane_view(
    x: ArrayLike,
    goal: ArrayLike = POINT_SCENE["goal"],
    center: ArrayLike = POINT_SCENE["center"],
    radius: float = POINT_SCENE["radius"],
    alpha: float = 1.0,
    gamma: float = 1.0,
    u_max: float = 2.0,
    R: Sequence[float] = (2.0, 2.0),
    slack_weight: float = 1000.0,
    title: str | None = None,
) -> ControlPlaneView:
    """The QP's feasible set in the control plane (u_x, u_y) at one state, and its numbers.

    The figure is :func:`cbf_lab.output.control_plane.fig_control_plane` of the point robot's rows:
    the CBF half-plane ``L_g h u >= -alpha h`` (green), the CLF half-plane with
    zero slack ``L_g V u <= -gamma V`` (blue), the input box U (dashed), their
    intersection (gold, may be empty) and the QP's answer u* (red star); when the QP
    needs a slack delta > 0, the relaxed CLF line ``L_g V u = -gamma V + delta`` is dotted.

    Parameters
    ----------
    x : array_like, shape (2,)
        Robot position, metres.
    goal, center : array_like, shape (2,)
        Goal and obstacle centre, metres.
    radius : float
        Obstacle radius, metres.
    alpha, gamma : float
        CBF and CLF gains, 1/s.
    u_max : float
        Box bound, m/s.
    R : sequence of float, length 2
        Control weight diagonal.
    slack_weight : float
        Slack weight.
    title : str or None
        Axes title (a default quotes h, V and u*).

    Returns
    -------
    ControlPlaneView
        ``qp`` (:class:`PlaneQP`, the numbers drawn) and ``figure`` (one axes with the
        labelled artists above).
    """
    qp, plane = _control_plane(np.asarray(x, float), np.asarray(goal, float), np.asarray(center, float),
                               radius, alpha, gamma, u_max, R, slack_weight)
    return ControlPlaneView(qp, fig_control_plane(plane, title or _plane_title(qp)))


def _plane_title(qp: PlaneQP) -> str:
    us = "infeasible" if qp.u is None else f"u* = ({qp.u[0]:.2f}, {qp.u[1]:.2f}) m/s, delta = {qp.delta:.3g}"
    return f"Control plane: h = {qp.h:.2f} m, V = {qp.V:.2f} m^2\n{us}"


def point_robot_view(
    x: float,
    y: float,
    alpha: float = 1.0,
    gamma: float = 1.0,
    scene: Mapping[str, Any] = POINT_SCENE,
) -> PointRobotView:
    """The view of notebook 01's explorer: the world and the control plane for a robot at (x, y).

    Left: the safe set, the robot at (x, y) with the CBF gradient ``dh/dx`` as an arrow,
    and the closed loop started from there (:func:`point_robot_run`). Right: the control
    plane of the first step (:func:`control_plane_view`).

    Parameters
    ----------
    x, y : float
        Robot position, metres.
    alpha, gamma : float
        CBF and CLF gains, 1/s.
    scene : mapping
        ``goal``, ``center``, ``radius``, ``extent`` (default :data:`POINT_SCENE`).

    Returns
    -------
    PointRobotView
        ``qp`` (:class:`PlaneQP` of the first step), ``run`` (the closed loop of
        :func:`point_robot_run`) and ``figure`` (two axes).
    """
    goal = np.asarray(scene["goal"], float)
    center = np.asarray(scene["center"], float)
    radius = float(scene["radius"])
    pos = np.array([x, y], dtype=float)
    fig, (ax_w, ax_u) = _new_figure(2, width=12.0, height=5.0)
    _draw_world(ax_w, center, radius, scene["extent"])
    run = point_robot_run(pos, goal, center, radius, alpha=alpha, gamma=gamma)
    ax_w.plot(run["x"][:, 0], run["x"][:, 1], "-", color=ROBOT_COLOR, lw=1.8, label="closed loop from here")
    ax_w.plot(*pos, "o", color=ROBOT_COLOR, ms=8, label="robot")
    ax_w.plot(*goal, "o", color="silver", mec="black", ms=10, label="goal")
    rows = point_robot_rows(pos, center, radius)
    ax_w.quiver(*pos, *rows.Lgh[0], angles="xy", scale_units="xy", scale=1.0, color="tab:green",
                width=0.006, label="dh/dx")
    ax_w.set_title(f"World: h = {rows.h[0]:.2f} m, alpha = {alpha:.2f}, gamma = {gamma:.2f}; "
                   f"run {run['outcome']} at t = {run['t'][-1]:.1f} s", fontsize=9)
    ax_w.legend(loc="upper left", fontsize=7)
    qp, plane = _control_plane(pos, goal, center, radius, alpha, gamma, 2.0, (2.0, 2.0), 1000.0)
    draw_control_plane(ax_u, plane)
    ax_u.set_title(_plane_title(qp), fontsize=9)
    fig.suptitle("Point robot: where the robot is decides which controls are safe")
    return PointRobotView(qp, run, fig)


def point_robot_explorer(scene: Mapping[str, Any] = POINT_SCENE) -> Panel:
    """Sliders x, y, alpha, gamma (continuous_update=False) above the figure of :func:`point_robot_view`.

    Parameters
    ----------
    scene : mapping
        As in :func:`point_robot_view`.

    Returns
    -------
    cbf_lab.panels.panel.Panel
        ``controls`` are the sliders ``x``, ``y``, ``alpha``, ``gamma``; ``result`` is the
        current :class:`PointRobotView`, ``output`` shows its figure. Setting a slider's
        ``value`` redraws (also without a browser).
    """
    xmin, xmax, ymin, ymax = scene["extent"]
    common = dict(continuous_update=False, style={"description_width": "7em"}, layout=widgets.Layout(width="28em"))
    sliders = {
        "x": widgets.FloatSlider(value=3.0, min=xmin, max=xmax, step=0.1, description="x (m)", **common),
        "y": widgets.FloatSlider(value=1.7, min=ymin, max=ymax, step=0.1, description="y (m)", **common),
        "alpha": widgets.FloatLogSlider(value=1.0, base=10, min=-1, max=1, step=0.05, description="alpha (1/s)",
                                        **common),
        "gamma": widgets.FloatLogSlider(value=1.0, base=10, min=-1, max=1, step=0.05, description="gamma (1/s)",
                                        **common),
    }
    return Panel(functools.partial(point_robot_view, scene=scene), sliders)


# ======================================================================================
# notebook 02: the RC-ESDF
# ======================================================================================

FieldLike = Shape | Callable[[np.ndarray], Any]


def _field_value(field: FieldLike, points: np.ndarray) -> np.ndarray:
    out = field.sdf(points) if isinstance(field, Shape) else field(points)
    return np.asarray(out[0] if isinstance(out, tuple) else out, dtype=float)


def _forward_difference(field: FieldLike, q: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """(N, 2) forward-difference gradient, eq. (23), of a field at (N, 2) points (m)."""
    h0 = _field_value(field, q)
    return np.column_stack([(_field_value(field, q + step * e) - h0) / step for e in np.eye(2)])


def _outlines_of(field: FieldLike) -> list[np.ndarray]:
    if not isinstance(field, Shape):
        return []
    return [field.outline()]


def _draw_sdf(ax: Axes, field: FieldLike, extent: Sequence[float], title: str, *, resolution: int,
              arrows: int, vlim: float | None, outlines: Sequence[np.ndarray],
              outline_label: str = "the shape's outline") -> Any:
    X, Y, pts = _grid(extent, resolution)
    if isinstance(field, Shape):
        h, grad = field.sdf(pts)
    else:
        h = _field_value(field, pts)
        grad = _forward_difference(field, pts)
    H = h.reshape(X.shape)
    lim = vlim if vlim is not None else float(np.max(np.abs(H)))
    norm = TwoSlopeNorm(vmin=-lim, vcenter=0.0, vmax=lim) if H.min() < 0 < H.max() else None
    im = ax.pcolormesh(X, Y, H, cmap="RdBu", norm=norm, shading="auto",
                       vmin=None if norm else -lim, vmax=None if norm else lim)
    ax.contour(X, Y, H, levels=np.arange(-2.0, 4.01, 0.25), colors="black", linewidths=0.3, alpha=0.5)
    ax.contour(X, Y, H, levels=[0.0], colors="black", linewidths=2.0)
    ax.plot([], [], color="black", lw=2.0, label="h = 0 (zero level set)")
    ax.plot([], [], color="black", lw=0.3, alpha=0.5, label="contours every 0.25 m")
    for v in outlines:
        _outline_patch(ax, v, color="gold", lw=1.2)
    if len(outlines):
        ax.plot([], [], color="gold", lw=1.2, label=outline_label)
    ny, nx = X.shape
    si = max(1, ny // arrows)
    sj = max(1, nx // arrows)
    G = grad.reshape(ny, nx, 2)
    ax.quiver(X[::si, ::sj], Y[::si, ::sj], G[::si, ::sj, 0], G[::si, ::sj, 1], color="black",
              angles="xy", scale=arrows * 1.6, width=0.004, alpha=0.8, label="gradient dh/dq_b")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    ax.set_aspect("equal")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel("q_b,x (m)")
    ax.set_ylabel("q_b,y (m)")
    ax.set_title(title, fontsize=10)
    return im


def fig_sdf(
    fields: FieldLike | Sequence[FieldLike],
    extent: Sequence[float],
    titles: str | Sequence[str],
    suptitle: str | None = None,
    *,
    resolution: int = 161,
    arrows: int = 14,
    vlim: float | None = None,
    outlines: Sequence[np.ndarray] | None = None,
    outline_label: str = "the shape's outline",
) -> Figure:
    """Heat map(s) of RC-ESDF fields with the zero level set and gradient arrows.

    Parameters
    ----------
    fields : Shape or callable, or a sequence of them
        One panel per field. A Shape shows its closed-form ``sdf`` and gradient; a callable
        of (N, 2) points returning h (N,) gets its gradient by forward differences (eq. 23).
    extent : (xmin, xmax, ymin, ymax)
        Body-frame window, metres (the same for all panels).
    titles : str or sequence of str
        Panel titles.
    suptitle : str or None
        Figure title.
    resolution : int
        Grid points along x.
    arrows : int
        About this many arrows along each axis (the grid subsampled).
    vlim : float or None
        Colour limit |h| <= vlim (default: the largest |h| of each panel).
    outlines : sequence of (V, 2) arrays, or None
        Outlines drawn in gold on every panel (default: each Shape's own outline).
    outline_label : str
        The outlines' legend entry (each panel's legend also names the zero level set, the
        contours and the gradient arrows).

    Returns
    -------
    matplotlib.figure.Figure
        One axes per field plus a colour bar each ("h (m)").
    """
    many = isinstance(fields, (list, tuple))
    fl = list(fields) if many else [fields]
    tl = [titles] if isinstance(titles, str) else list(titles)
    if len(tl) != len(fl):
        raise ValueError(f"{len(fl)} fields but {len(tl)} titles")
    n = len(fl)
    aspect = (extent[3] - extent[2]) / (extent[1] - extent[0])
    fig, axes = _new_figure(n, width=4.8 * n, height=4.8 * aspect + 0.9)
    for ax, field, title in zip(axes, fl, tl):
        im = _draw_sdf(ax, field, extent, title, resolution=resolution, arrows=arrows, vlim=vlim,
                       outlines=_outlines_of(field) if outlines is None else outlines, outline_label=outline_label)
        fig.colorbar(im, ax=ax, label="h (m)", shrink=0.85)
    if suptitle:
        fig.suptitle(suptitle)
    return fig
