"""Notebook 11's helpers: pictures of fleet runs, and the swap panel.

- :func:`fig_snapshots`: fleet runs' bodies at chosen times (:func:`cbf_lab.output.fleet_animation.draw_fleet`);
- :func:`swap_view` and :func:`swap_panel`: pick N, the mode and the seed of an antipodal swap,
  see the run (one :class:`cbf_lab.panels.panel.Panel`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Sequence

import ipywidgets as widgets
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from cbf_lab.errors import ArgumentError
from cbf_lab.fleet import simulate_fleet
from cbf_lab.fleet.generators import swap
from cbf_lab.fleet.modes import MODES
from cbf_lab.fleet.record import FleetRecord
from cbf_lab.output.fleet_animation import draw_fleet
from cbf_lab.panels.panel import Panel

__all__ = ["fig_snapshots", "SwapView", "swap_view", "swap_panel", "PANEL_NS"]

#: The robot counts the panel offers (run live: the larger ones take seconds).
PANEL_NS = (2, 4, 8, 16)


def _figure(width: float, height: float, ncols: int = 1) -> tuple[Figure, list]:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, ncols, k + 1) for k in range(ncols)]


def fig_snapshots(records: Sequence[FleetRecord], times: Sequence[float], titles: Sequence[str] | None = None,
                  size: float = 3.4) -> Figure:
    """A grid of fleet snapshots: one row per run, one column per time (the nearest recorded state).

    Parameters
    ----------
    records : sequence of FleetRecord
    times : sequence of float
        Seconds; a time after a run's end shows its last state.
    titles : sequence of str or None
        One per run (default: scene and mode).
    size : float
        Inches per panel.

    Returns
    -------
    Figure
        One extent for every panel (all runs' poses and goals). A run of the ``disc`` mode also
        shows each robot's circumscribed disc (dashed). Bodies (blue; red from a robot's first collision on), trails, goals (x) and obstacles (grey).
    """
    titles = list(titles) if titles is not None else [f"{r.scene} ({r.mode})" for r in records]
    pts = np.concatenate([np.concatenate((r.poses[..., :2].reshape(-1, 2), r.goals)) for r in records])
    lo, hi = pts.min(axis=0) - 1.5, pts.max(axis=0) + 1.5
    aspect = float((hi - lo)[1] / (hi - lo)[0])
    fig = Figure(figsize=(size * len(times), (size * aspect + 0.6) * len(records)), layout="constrained")
    FigureCanvasAgg(fig)
    for row, rec in enumerate(records):
        for col, t in enumerate(times):
            ax = fig.add_subplot(len(records), len(times), row * len(times) + col + 1)
            k = int(min(len(rec.t) - 1, np.searchsorted(rec.t, t - 1e-9)))
            draw_fleet(ax, rec, k, trail=len(rec.t))
            _draw_discs(ax, rec, k)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)", fontsize=8)
            ax.set_ylabel("y (m)", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_title(f"{titles[row]}, t = {rec.t[k]:.1f} s", fontsize=8)
    _legend(fig, any(r.mode == "disc" for r in records))
    return fig


def _draw_discs(ax, rec: FleetRecord, k: int) -> None:
    """Each robot's circumscribed disc at state k (dashed), for a run of the ``disc`` mode only."""
    if rec.mode != "disc":
        return
    for r in range(rec.n):
        radius = float(np.hypot(*rec.vertices[r, :rec.n_vertices[r]].T).max())
        ax.add_patch(Circle(rec.poses[k, r, :2], radius, fill=False, ls="--", lw=0.7, color="tab:purple"))


def _legend(fig: Figure, disc: bool = False) -> None:
    """One legend entry for every kind of mark :func:`draw_fleet` draws (proxies: it draws patches without labels)."""
    handles = [Patch(facecolor="tab:blue", edgecolor="k", alpha=0.8, label="robot body (L)"),
               Patch(facecolor="tab:red", edgecolor="k", alpha=0.8, label="robot after a collision"),
               Line2D([], [], color="tab:blue", lw=0.6, alpha=0.5, label="trail"),
               Line2D([], [], ls="none", marker="x", color="0.3", ms=4, label="goal"),
               Patch(facecolor="0.75", edgecolor="0.4", label="obstacle")]
    if disc:
        handles.append(Line2D([], [], ls="--", lw=0.7, color="tab:purple", label="circumscribed disc (the rows' body)"))
    fig.legend(handles=handles, fontsize=7, loc="outside lower center", ncols=len(handles))


class SwapView(NamedTuple):
    """What :func:`swap_view` returns: the run and its figure."""

    record: FleetRecord
    figure: Figure


def swap_view(n: int, mode: str, seed: int, t_max: float = 40.0) -> SwapView:
    """The antipodal swap of ``n`` L's (:func:`cbf_lab.fleet.generators.swap`) under ``mode``, drawn.

    Parameters
    ----------
    n : int
        Robots (1..64).
    mode : str
        One of :data:`cbf_lab.fleet.modes.MODES`.
    seed : int
        The swap's seed (headings and jitter), >= 0.
    t_max : float
        Horizon, s.

    Returns
    -------
    SwapView
        The record, and a figure: the last state with every trail (left), the smallest pair
        clearance over time (right); the title gives the success and safety counts.

    Raises
    ------
    ArgumentError
        ``n`` or ``seed`` out of range, or an unknown mode.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 64:
        raise ArgumentError("swap_view()", "n", n, "must be an integer in 1..64")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ArgumentError("swap_view()", "seed", seed, "must be an integer >= 0")
    rec = simulate_fleet(swap(int(n), int(seed), t_max=t_max), mode=mode)
    fig, (ax_map, ax_c) = _figure(11.0, 4.8, 2)
    draw_fleet(ax_map, rec, len(rec.t) - 1, trail=len(rec.t))
    _draw_discs(ax_map, rec, len(rec.t) - 1)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x (m)")
    ax_map.set_ylabel("y (m)")
    ax_map.set_title(f"last state, t = {rec.t[-1]:.1f} s", fontsize=9)

    if n > 1:
        ax_c.plot(rec.t, rec.pair_clearance, lw=1.2, label="smallest pair clearance")
    ax_c.axhline(0.0, color="k", lw=0.8, ls="--", label="collision level (0 m)")
    ax_c.set_xlabel("t (s)")
    ax_c.set_ylabel("clearance (m)")
    ax_c.set_title("the closest two robots", fontsize=9)
    ax_c.legend(fontsize=8)
    safe = int((~rec.collided).sum())
    _legend(fig, mode == "disc")
    fig.suptitle(f"swap of {n} ({mode}, seed {seed}): {int((rec.reached & ~rec.collided).sum())}/{n} succeeded, "
                 f"{safe}/{n} safe", fontsize=10)
    return SwapView(rec, fig)


def swap_panel(n: int = 4, mode: str = MODES[0], seed: int = 0, t_max: float = 40.0) -> Panel:
    """Pick N (:data:`PANEL_NS`), the mode and the seed of an antipodal swap; see the run (:func:`swap_view`)."""
    style, layout = {"description_width": "6em"}, widgets.Layout(width="30em")
    controls = {
        "n": widgets.Dropdown(options=list(PANEL_NS), value=n, description="robots N", style=style, layout=layout),
        "mode": widgets.Dropdown(options=list(MODES), value=mode, description="mode", style=style, layout=layout),
        "seed": widgets.IntSlider(value=seed, min=0, max=19, description="seed", continuous_update=False,
                                  style=style, layout=layout),
    }
    return Panel(functools.partial(swap_view, t_max=t_max), controls)
