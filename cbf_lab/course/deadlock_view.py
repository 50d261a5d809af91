"""Notebook helpers for notebook 10 (deadlocks and escapes): runs side by side, a panel.

The control plane of a step is :mod:`cbf_lab.output.control_plane` (``step_plane``, ``fig_control_plane``).

Imports matplotlib and ipywidgets; nothing in the simulation imports this module.
"""

from __future__ import annotations

import functools
import textwrap
from collections.abc import Sequence

import ipywidgets as widgets
from matplotlib.figure import Figure

from cbf_lab.panels.panel import Panel
from cbf_lab.liveness import ESCAPES
from cbf_lab.output.plotting import draw_scene, fig_run, scene_extent
from cbf_lab.params import Params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario
from cbf_lab.simulation import simulate

__all__ = ["fig_escapes", "escape_panel", "escape_view"]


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

