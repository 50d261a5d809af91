"""One step of the CLF-CBF-QP (eq. 24) of a two-input robot, drawn in its control plane.

Every row of eq. (24) is a half-plane of the input u = (u_1, u_2): the distance CLF (24b)
``L_g V u <= -L_f V - gamma_d V + delta``, each CBF row (24d) ``L_g h u >= -(L_f h + dh/dt + alpha h)``
and the input box (24e). :class:`ControlPlane` holds those rows and the QP's answer, with the
zero-slack feasible polygon and the KKT-cone test of a deadlock
(:func:`cbf_lab.liveness.detector.in_kkt_cone`); :func:`step_plane` rebuilds them at a recorded
step; :func:`draw_control_plane` / :func:`fig_control_plane` draw them (matplotlib, no pyplot).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch

from cbf_lab.barriers.cbf import smallest_per_obstacle
from cbf_lab.barriers.clf import V_d
from cbf_lab.errors import ArgumentError
from cbf_lab.liveness.detector import active_rows, in_kkt_cone
from cbf_lab.params import Params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario
from cbf_lab.simulation import make_cbf

__all__ = ["ControlPlane", "step_plane", "clip_halfplane", "draw_control_plane", "fig_control_plane"]

#: Rows whose value at u* is within this of zero count as active (m/s), as the detector's default.
ACTIVE_TOL = 1e-4


def _array(value: Any, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ArgumentError("ControlPlane()", name, value, "must be an array of numbers") from None
    if a.ndim != len(shape) or any(w is not None and g != w for g, w in zip(a.shape, shape)):
        raise ArgumentError("ControlPlane()", name, value, f"has shape {a.shape}; a two-input robot needs "
                            + "(" + ", ".join("N" if w is None else str(w) for w in shape) + ")")
    if not np.isfinite(a).all():
        raise ArgumentError("ControlPlane()", name, value, "holds NaN or inf")
    return a


@dataclasses.dataclass(frozen=True)
class ControlPlane:
    """The rows of one QP (eq. 24) of a two-input robot as half-planes of u, and the QP's answer.

    Attributes
    ----------
    LgV : numpy.ndarray, shape (2,)
        L_g V_d of the goal's distance CLF; its row (24b) is ``LgV . u <= clf_rhs + delta``.
    clf_rhs : float
        ``-L_f V - gamma_d V`` (m^2/s with V in m^2).
    Lgh : numpy.ndarray, shape (N, 2)
        L_g h of the CBF rows drawn (all, or the active ones); each row (24d) is ``Lgh_i . u >= -b_i``.
    b : numpy.ndarray, shape (N,)
        ``L_f h + dh/dt + alpha h`` of those rows, m/s.
    u_max : numpy.ndarray, shape (2,)
        The input box (24e) ``|u_i| <= u_max_i`` (m/s, or rad/s for a unicycle's turn rate).
    u : numpy.ndarray, shape (2,), or None
        The QP's answer u* (None: infeasible).
    delta : float or None
        Its CLF slack (None: infeasible or not recorded).
    step : int or None
        The recorded step, when the plane is one (drawn in the title).
    inside, residual : bool, float
        Computed: whether -L_g V lies in the cone of the rows' normals -L_g h (the KKT picture of a
        deadlock, :func:`cbf_lab.liveness.detector.in_kkt_cone`) and the relative residual of that fit.

    Raises
    ------
    cbf_lab.errors.ArgumentError
        An array of the wrong shape or holding NaN or inf, or a bound that is not positive.
    """

    LgV: np.ndarray
    clf_rhs: float
    Lgh: np.ndarray
    b: np.ndarray
    u_max: np.ndarray
    u: np.ndarray | None = None
    delta: float | None = None
    step: int | None = None
    inside: bool = dataclasses.field(init=False)
    residual: float = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        fix = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        fix("LgV", _array(self.LgV, "LgV", (2,)))
        fix("clf_rhs", float(_array(self.clf_rhs, "clf_rhs", ())))
        fix("Lgh", _array(self.Lgh, "Lgh", (None, 2)))
        fix("b", _array(self.b, "b", (len(self.Lgh),)))
        fix("u_max", _array(self.u_max, "u_max", (2,)))
        if np.any(self.u_max <= 0.0):
            raise ArgumentError("ControlPlane()", "u_max", self.u_max, "every bound must be > 0")
        if self.u is not None:
            fix("u", _array(self.u, "u", (2,)))
        if self.delta is not None:
            fix("delta", float(_array(self.delta, "delta", ())))
        inside, residual = in_kkt_cone(self.LgV, -self.Lgh)
        fix("inside", bool(inside))
        fix("residual", float(residual))

    def box(self) -> np.ndarray:
        """(4, 2) corners of the input box, counter-clockwise."""
        a, c = self.u_max
        return np.array([[-a, -c], [a, -c], [a, c], [-a, c]], dtype=float)

    def cbf_region(self, polygon: np.ndarray) -> np.ndarray:
        """The part (K, 2) of a convex ``polygon`` (V, 2) that every CBF row allows."""
        for a, b in zip(self.Lgh, self.b):
            polygon = clip_halfplane(polygon, -a, float(b))  # Lgh u >= -b  <=>  -Lgh u <= b
        return polygon

    def feasible_vertices(self) -> np.ndarray:
        """(K, 2) the zero-slack feasible set: box, every CBF row and the CLF row with delta = 0 (K = 0: empty)."""
        return clip_halfplane(self.cbf_region(self.box()), self.LgV, self.clf_rhs)


def step_plane(scenario: Scenario, params: Params, record: Record, k: int) -> ControlPlane:
    """The control plane of step k of a record: the rows its QP saw, only the active ones, and u*.

    The rows are rebuilt as the closed loop built them (:func:`cbf_lab.simulation.make_cbf`, the
    ``rows_per_obstacle`` smallest of each obstacle); a row is active when it holds with equality
    at the recorded u* within :data:`ACTIVE_TOL`. The CLF row is the true goal's (24b).

    Parameters
    ----------
    scenario : Scenario
        The scenario the record ran (a two-input robot).
    params : Params
        Its parameters.
    record : Record
        The run.
    k : int
        A step with a recorded control, 0 <= k < record.steps.

    Returns
    -------
    ControlPlane
        With ``step = k`` and ``delta = None`` (the record keeps no slack).

    Raises
    ------
    cbf_lab.errors.ArgumentError
        For a step outside the record, or a robot without two inputs.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < record.steps:
        raise ArgumentError("step_plane()", "k", k, f"is outside the record's steps 0..{record.steps - 1}")
    model = scenario.dynamics_model(params)
    builder = make_cbf(scenario, params, model, scenario.robot_shape(params.body_model))
    x = record.state[k]
    rows = smallest_per_obstacle(builder.rows(x, record.obstacle_position[k], record.obstacle_velocity[k]),
                                 params.rows_per_obstacle)
    u = record.control[k]
    mask = active_rows(rows, u, params.alpha, ACTIVE_TOL)
    V, LfV, LgV = V_d(model, x, scenario.goal)
    b = rows.Lfh + rows.dh_dt + params.alpha * rows.h
    return ControlPlane(LgV, float(-LfV - params.gamma_d * V), rows.Lgh[mask], b[mask], record.u_max, u,
                        step=int(k))


def clip_halfplane(polygon: np.ndarray, a: np.ndarray, b: float) -> np.ndarray:
    """The part of a convex polygon where ``a . u <= b`` (Sutherland-Hodgman).

    Parameters
    ----------
    polygon : numpy.ndarray, shape (K, 2)
        Vertices in order (K = 0: empty).
    a : numpy.ndarray, shape (2,)
        Normal of the half-plane.
    b : float
        Its offset.

    Returns
    -------
    numpy.ndarray, shape (K', 2)
        The clipped polygon's vertices, in the same order (K' = 0: empty).
    """
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(poly) == 0:
        return poly
    s = poly @ np.asarray(a, dtype=float) - float(b)  # (K,) signed: <= 0 inside
    nxt = np.roll(np.arange(len(poly)), -1)
    out: list[np.ndarray] = []
    for i, j in zip(range(len(poly)), nxt):  # K <= a few dozen vertices: a loop over edges
        if s[i] <= 0:
            out.append(poly[i])
        if (s[i] < 0 < s[j]) or (s[j] < 0 < s[i]):
            t = s[i] / (s[i] - s[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out).reshape(-1, 2)


def _square(L: float) -> np.ndarray:
    return np.array([[-L, -L], [L, -L], [L, L], [-L, L]], dtype=float)


def _draw_line(ax: Axes, a: np.ndarray, b: float, L: float, **style: Any) -> None:
    """The line a . u = b across the window [-L, L]^2 (only the legend entry if a = 0)."""
    n = float(np.hypot(*a))
    if n < 1e-12:
        ax.plot([], [], **style)
        return
    u0 = a * b / n**2
    d = np.array([-a[1], a[0]]) / n
    seg = u0 + np.outer([-4 * L, 4 * L], d)
    ax.plot(seg[:, 0], seg[:, 1], **style)


def _window(plane: ControlPlane) -> float:
    """Half-width L (input units) of the square window: the box, and the CLF row's edge when it is near."""
    big = float(np.max(plane.u_max))
    edge = abs(plane.clf_rhs) / max(float(np.linalg.norm(plane.LgV)), 1e-12)  # distance of the CLF line from 0
    return max(1.6 * big, min(1.15 * edge, 4.0 * big))


def draw_control_plane(ax: Axes, plane: ControlPlane, *, normals: bool = False,
                       xlabel: str = "u_x (m/s)", ylabel: str = "u_y (m/s)") -> None:
    """Draw a :class:`ControlPlane` on ``ax``: half-planes, box, feasible set, u*, optionally the KKT cone.

    Shaded: where every CBF row allows u (green), where the CLF row allows it with zero slack
    (blue), their intersection with the box (gold, the zero-slack feasible set, when not empty).
    Lines: the CBF rows' boundaries (green), the CLF row's (blue; dotted where the QP's slack
    moves it), the box (dashed). The QP's answer u* is a red star (or a note when infeasible);
    with ``normals`` the rows' normals -L_g h (red arrows) and the CLF's pull -L_g V (blue arrow).

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Target axes (its title is left to the caller).
    plane : ControlPlane
        What to draw.
    normals : bool
        Draw the KKT picture's arrows.
    xlabel, ylabel : str
        Axis labels with units.
    """
    L = _window(plane)
    view = _square(L)
    box = plane.box()
    cbf_region = plane.cbf_region(view)
    clf_region = clip_halfplane(view, plane.LgV, plane.clf_rhs)
    feasible = plane.feasible_vertices()
    if len(cbf_region) >= 3:
        ax.add_patch(PolygonPatch(cbf_region, closed=True, facecolor="tab:green", alpha=0.12, lw=0,
                                  label="CBF allows (every row)"))
    if len(clf_region) >= 3:
        ax.add_patch(PolygonPatch(clf_region, closed=True, facecolor="tab:blue", alpha=0.12, lw=0,
                                  label="CLF allows (delta = 0)"))
    if len(feasible) >= 3:
        ax.add_patch(PolygonPatch(feasible, closed=True, facecolor="gold", alpha=0.6, edgecolor="goldenrod",
                                  lw=1, label="feasible set (delta = 0)"))
    ax.add_patch(PolygonPatch(box, closed=True, fill=False, edgecolor="black", ls="--", lw=1.2,
                              label="input box U (24e)"))
    for j, (a, b) in enumerate(zip(plane.Lgh, plane.b)):
        _draw_line(ax, -a, float(b), L, color="tab:green", lw=2,
                   label="CBF (24d): L_g h u = -(alpha h + L_f h + dh/dt)" if j == 0 else None)
        if normals and np.linalg.norm(a) > 0:
            n = -a / np.linalg.norm(a)
            ax.annotate("", xy=0.6 * L * n, xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:red"})
    if normals and len(plane.Lgh):
        ax.plot([], [], color="tab:red", lw=1, label="the rows' normals -L_g h")
    _draw_line(ax, plane.LgV, plane.clf_rhs, L, color="tab:blue", lw=2, label="CLF (24b): L_g V u = -L_f V - gamma V")
    if normals and np.linalg.norm(plane.LgV) > 0:
        d = -plane.LgV / np.linalg.norm(plane.LgV)
        ax.annotate("", xy=0.8 * L * d, xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 2})
        ax.plot([], [], color="tab:blue", lw=2, label="-L_g V, the CLF's pull")
    if plane.u is None:
        ax.text(0.5, 0.95, "QP infeasible: no u in U meets the CBF rows", transform=ax.transAxes,
                ha="center", va="top", color="tab:red", bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
    else:
        if plane.delta is not None and plane.delta > 1e-9:
            _draw_line(ax, plane.LgV, plane.clf_rhs + plane.delta, L, color="tab:blue", lw=1.2, ls=":",
                       label="CLF relaxed by the QP's delta")
        ax.plot(*plane.u, "*", color="tab:red", ms=14, mec="black",
                label=f"chosen u* = ({plane.u[0]:.3f}, {plane.u[1]:.3f})")
    ax.plot(0, 0, "+", color="black", ms=8)
    ax.set_xlim(-L, L)
    ax.set_ylim(-L, L)
    ax.set_aspect("equal")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=7)


def fig_control_plane(plane: ControlPlane, title: str = "", *, normals: bool = False,
                      xlabel: str = "u_x (m/s)", ylabel: str = "u_y (m/s)") -> Figure:
    """A figure of one :func:`draw_control_plane` axes.

    Parameters
    ----------
    plane : ControlPlane
        What to draw.
    title : str
        The axes title; with ``normals`` it is followed by the step and the KKT verdict
        ("-L_g V inside/outside the cone of the active normals (residual r)").
    normals, xlabel, ylabel
        As for :func:`draw_control_plane`.

    Returns
    -------
    matplotlib.figure.Figure
        One axes.
    """
    fig = Figure(figsize=(6.0, 5.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    draw_control_plane(ax, plane, normals=normals, xlabel=xlabel, ylabel=ylabel)
    if normals:
        verdict = "inside" if plane.inside else "outside"
        step = "" if plane.step is None else f"step {plane.step}: "
        title = (f"{title}{step}-L_g V {verdict} the cone of the active normals "
                 f"(residual {plane.residual:.3f})")
    ax.set_title(title, fontsize=10)
    return fig
