"""Notebook helpers for notebook 10 (deadlocks and escapes): the control-plane picture, runs side by side, a panel.

Imports matplotlib and ipywidgets; nothing in the simulation imports this module.
"""

from __future__ import annotations

import functools
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

import ipywidgets as widgets
import numpy as np
from matplotlib.figure import Figure

from cbf_lab.barriers.cbf import smallest_per_obstacle
from cbf_lab.barriers.clf import V_d
from cbf_lab.panels.panel import Panel
from cbf_lab.liveness import ESCAPES
from cbf_lab.liveness.detector import active_rows, in_kkt_cone
from cbf_lab.output.plotting import draw_scene, fig_run, scene_extent
from cbf_lab.params import Params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario
from cbf_lab.simulation import make_cbf, simulate

__all__ = ["StepPicture", "step_picture", "fig_control_plane", "fig_escapes", "escape_panel", "escape_view"]


@dataclass
class StepPicture:
    """What the QP of eq. (24) saw and chose at one recorded step (single integrator: u = (v_x, v_y)).

    Attributes
    ----------
    k : int
        Step.
    u : numpy.ndarray
        (m,) the recorded control.
    LgV : numpy.ndarray
        (m,) L_g V_d of the true goal; the CLF half-plane is L_g V u <= -gamma_d V (without slack).
    clf_rhs : float
        -L_f V - gamma_d V.
    Lgh : numpy.ndarray
        (N, m) the active rows' L_g h; each row's half-plane is L_g h u >= -b.
    b : numpy.ndarray
        (N,) L_f h + dh/dt + alpha h of the active rows.
    residual : float
        Relative KKT-cone residual of -L_g V against the active normals -L_g h.
    inside : bool
        Whether -L_g V lies in their cone.
    u_max : numpy.ndarray
        (m,) input box.
    """

    k: int
    u: np.ndarray
    LgV: np.ndarray
    clf_rhs: float
    Lgh: np.ndarray
    b: np.ndarray
    residual: float
    inside: bool
    u_max: np.ndarray


def step_picture(scenario: Scenario, params: Params, record: Record, k: int) -> StepPicture:
    """Rebuild the rows of step k of a record and classify the step's KKT picture.

    Parameters
    ----------
    scenario : Scenario
        The scenario the record ran.
    params : Params
        Its parameters (the record's ``params`` as a Params).
    record : Record
    k : int
        A step with a recorded control (0 <= k < record.steps).

    Returns
    -------
    StepPicture
    """
    if not 0 <= k < record.steps:
        raise ValueError(f"step {k} is outside the record's 0..{record.steps - 1}")
    model = scenario.dynamics_model(params)
    builder = make_cbf(scenario, params, model, scenario.robot_shape(params.body_model))
    x = record.state[k]
    rows = smallest_per_obstacle(builder.rows(x, record.obstacle_position[k], record.obstacle_velocity[k]),
                                 params.rows_per_obstacle)
    u = record.control[k]
    mask = active_rows(rows, u, params.alpha, 1e-4)
    V, LfV, LgV = V_d(model, x, scenario.goal)
    inside, residual = in_kkt_cone(LgV, -rows.Lgh[mask])
    b = rows.Lfh + rows.dh_dt + params.alpha * rows.h
    return StepPicture(k, u, LgV, -LfV - params.gamma_d * V, rows.Lgh[mask], b[mask], residual, inside,
                       np.asarray(record.u_max, dtype=float))


def fig_control_plane(pic: StepPicture, title: str = "") -> Figure:
    """The u-plane at one step: input box, CLF half-plane, active CBF half-planes, the KKT cone, u*.

    Two-input robots only (the single integrator's (v_x, v_y), or the unicycle's (v, omega)).
    """
    if pic.u.shape != (2,):
        raise ValueError("the control-plane picture needs a robot with two inputs")
    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    # far enough to show the CLF half-plane's edge, at distance |clf_rhs| / |L_g V| from u = 0
    edge = abs(pic.clf_rhs) / max(float(np.linalg.norm(pic.LgV)), 1e-12)
    lim = max(1.25 * float(np.max(pic.u_max)), min(1.15 * edge, 4.0 * float(np.max(pic.u_max))))
    g = np.linspace(-lim, lim, 401)
    U1, U2 = np.meshgrid(g, g)
    box = (np.abs(U1) <= pic.u_max[0]) & (np.abs(U2) <= pic.u_max[1])
    ok = box.copy()
    for a, b in zip(pic.Lgh, pic.b):
        ok &= a[0] * U1 + a[1] * U2 >= -b
    ax.contourf(U1, U2, ok.astype(float), levels=(0.5, 1.5), colors=("C2",), alpha=0.25)
    clf = pic.LgV[0] * U1 + pic.LgV[1] * U2 <= pic.clf_rhs
    ax.contourf(U1, U2, clf.astype(float), levels=(0.5, 1.5), colors=("C0",), alpha=0.25)
    ax.contour(U1, U2, box.astype(float), levels=(0.5,), colors="k", linewidths=0.8)
    for j, (a, b) in enumerate(zip(pic.Lgh, pic.b)):
        ax.contour(U1, U2, a[0] * U1 + a[1] * U2 + b, levels=(0.0,), colors="C3", linewidths=1.5)
        n = -a / np.linalg.norm(a)
        ax.annotate("", xy=0.6 * lim * n, xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "C3"})
    d = -pic.LgV / np.linalg.norm(pic.LgV)
    ax.annotate("", xy=0.8 * lim * d, xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "C0", "lw": 2})
    ax.text(*(0.85 * lim * d), r"$-L_gV$", color="C0")
    ax.plot(*pic.u, "k*", ms=14, label=f"QP's u* = ({pic.u[0]:.3f}, {pic.u[1]:.3f})")
    ax.plot([], [], color="C3", label="active CBF rows (24d) and their normals $-L_gh$")
    ax.fill([], [], color="C0", alpha=0.25, label="CLF half-plane (24b) without slack")
    ax.fill([], [], color="C2", alpha=0.25, label="safe controls (every CBF row, box)")
    ax.plot([], [], color="k", lw=0.8, label="input box (24e)")
    ax.plot([], [], color="C0", lw=2, label="$-L_gV$, the CLF's pull")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("$u_1$ (m/s)")
    ax.set_ylabel("$u_2$ (m/s or rad/s)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    verdict = "inside" if pic.inside else "outside"
    ax.set_title(f"{title}step {pic.k}: $-L_gV$ {verdict} the cone of the active normals "
                 f"(residual {pic.residual:.3f})", fontsize=10)
    return fig


def fig_escapes(records: dict[str, Record], title: str = "", key: str = "escape") -> Figure:
    """The same scenario under several escapes: one scene panel per run, at its last state, with its path.

    ``key`` names what the dict's keys are (each panel is titled ``"<key> = <name>"``).
    """
    names = list(records)
    fig = Figure(figsize=(4.2 * len(names), 4.6), layout="constrained")
    lo, hi = scene_extent(list(records.values()), pad=1.0)
    for j, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), j + 1)
        rec = records[name]
        draw_scene(ax, rec, rec.t.size - 1)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        if j == 0:
            ax.set_ylabel("y (m)")
        ax.set_title(f"{key} = {name}\n" + textwrap.fill(rec.outcome_text(), 48), fontsize=8)  # wrapped: no overlap
        if j == 0:
            ax.legend(loc="lower right", fontsize=6)   # draw_scene labels every line and marker
    fig.suptitle(title or next(iter(records.values())).title)
    return fig


def escape_view(scenarios: dict[str, tuple[Scenario, Params]], label: str, escape: str) -> tuple[Record, Figure]:
    """The view of :func:`escape_panel`: the run of scenario ``label`` under its parameters and ``escape``, and its figure.

    Raises
    ------
    ValueError
        For a label not in ``scenarios``.
    """
    if label not in scenarios:
        raise ValueError(f"unknown scenario {label!r}; known: {', '.join(scenarios)}")
    scenario, params = scenarios[label]
    record = simulate(scenario, params, escape=escape)
    return record, fig_run(record, title=f"{label}, escape = {escape}")


def escape_panel(scenarios: dict[str, tuple[Scenario, Params]], escapes: Sequence[str] = tuple(ESCAPES),
                 start: tuple[str, str] | None = None) -> Panel:
    """Pick a scenario and an escape, see the run (:func:`cbf_lab.output.plotting.fig_run`).

    Parameters
    ----------
    scenarios : dict of str to (Scenario, Params)
        The choices, by label.
    escapes : sequence of str
        Escape names.
    start : (str, str) or None
        Initial (label, escape); None: the first of each.
    """
    labels = list(scenarios)
    first = start or (labels[0], escapes[0])
    style, layout = {"description_width": "8em"}, widgets.Layout(width="32em")
    controls = {
        "label": widgets.Dropdown(options=labels, value=first[0], description="scenario", style=style, layout=layout),
        "escape": widgets.Dropdown(options=list(escapes), value=first[1], description="escape", style=style,
                                   layout=layout),
    }
    return Panel(functools.partial(escape_view, scenarios), controls)

