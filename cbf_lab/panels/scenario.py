"""An explorer for any scenario: sliders for some parameters; each release reruns the scenario and redraws it.

- :func:`scenario_view` is the panels' view, a plain function that can be called and tested
  without a browser: :func:`cbf_lab.panels.rerun.rerun`, then
  :func:`cbf_lab.output.plotting.fig_run` (any outcome) at the state asked for (the end, the
  closest approach, or a time);
- :func:`scenario_panel` wires sliders (:func:`cbf_lab.panels.sliders.make_slider`) to
  :func:`scenario_view` with the one panel mechanism, :class:`cbf_lab.panels.panel.Panel`. With a
  time slider (``t0``), moving it only redraws the scene at that time (no new simulation);
  moving a parameter slider reruns the scenario and keeps the time.

Nothing here uses pyplot: figures are :class:`matplotlib.figure.Figure` objects.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any, NamedTuple

import ipywidgets as widgets
import numpy as np
from matplotlib.figure import Figure

from cbf_lab.errors import StateError
from cbf_lab.output.plotting import fig_run
from cbf_lab.panels.panel import Panel
from cbf_lab.panels.rerun import rerun
from cbf_lab.panels.sliders import SLIDERS, make_slider
from cbf_lab.params import Params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario

__all__ = ["ScenarioView", "scenario_panel", "scenario_view"]


class ScenarioView(NamedTuple):
    """What :func:`scenario_view` returns: the run and its figure (the figure last, as a panel wants).

    Attributes
    ----------
    record : Record
        The run of :func:`cbf_lab.panels.rerun.rerun`.
    figure : matplotlib.figure.Figure
        :func:`cbf_lab.output.plotting.fig_run` of that run at the state asked for.
    """

    record: Record
    figure: Figure


def scenario_view(
    scenario: Scenario,
    params: Params,
    *,
    focus: str = "end",
    t: float | None = None,
    title: str | None = None,
    last: dict[str, Record] | None = None,
    **changes: Any,
) -> ScenarioView:
    """The explorers' view: rerun the scenario with some parameters changed and draw the run.

    Parameters
    ----------
    scenario : Scenario
        The scenario to run (a shipped one or a file of your own, :func:`cbf_lab.load_scenario`).
    params : Params
        The parameter set to start from (not modified).
    focus : {"end", "closest"}
        State drawn in the scene panel when ``t`` is None: the last one, or the one with the
        smallest exact clearance (where a collision is deepest).
    t : float or None
        Time of the scene, s (>= 0): the recorded state closest to it; after the end of the
        run the last state is drawn and the scene's title says so.
    title : str or None
        Title of the figure (None: the scenario's title).
    last : dict or None
        The latest run by its changes: the same changes draw it again without a new
        simulation (a time slider's move); other changes replace it.
    **changes
        Keywords of :func:`rerun` (``alpha``, ``M``, ``obstacle_speed_scale``, ``dh_dt``, ``R_1``, ...).

    Returns
    -------
    ScenarioView
        ``record`` (the run of :func:`rerun`) and ``figure`` (:func:`cbf_lab.output.plotting.fig_run`).

    Raises
    ------
    ValueError
        For an unknown focus.
    cbf_lab.errors.StateError
        If ``t`` is not a finite number >= 0.
    cbf_lab.errors.ScenarioError
        If a changed value is invalid.
    """
    if focus not in ("end", "closest"):
        raise ValueError(f"focus must be 'end' or 'closest', got {focus!r}")
    if t is not None and not (isinstance(t, (int, float)) and np.isfinite(t) and t >= 0):
        raise StateError(f"scenario view: time must be a finite number >= 0 s, got {t!r}")
    key = repr(sorted(changes.items()))
    if last is None or key not in last:
        record = rerun(scenario, params, **changes)
        if last is not None:
            last.clear()
            last[key] = record
    record = last[key] if last is not None else record
    k = None
    if t is not None:
        k = record.index_at(t)
    elif focus == "closest" and record.clearance.size:
        k = int(np.argmin(record.clearance.min(axis=1)))
    fig = fig_run(record, k, title=title)
    if t is not None and t > record.t[-1] + record.params.dt / 2:
        ax = fig.axes[0]
        ax.set_title(f"{ax.get_title()} (run ended; asked for t = {float(t):.1f} s)")
    return ScenarioView(record, fig)


def scenario_panel(
    scenario: Scenario,
    params: Params,
    sliders: Sequence[str] = ("alpha", "gamma_d", "slack_weight", "M", "obstacle_speed_scale"),
    *,
    focus: str = "end",
    t0: float | None = None,
    title: str | None = None,
    **fixed: Any,
) -> Panel:
    """An explorer: sliders for some parameters; each release reruns the scenario and redraws it.

    Parameters
    ----------
    scenario : Scenario
        The scenario to explore (a shipped one or a file of your own, :func:`cbf_lab.load_scenario`).
    params : Params
        The parameter set to start from (not modified), and the starting values of the sliders (``obstacle_speed_scale`` starts at 1, ``R_1`` and
        ``R_2`` at the entries of ``params.R``).
    sliders : sequence of str
        Which controls to show, from :data:`SLIDERS`.
    focus : {"end", "closest"}
        State drawn in the scene panel (see :func:`scenario_view`) without a time slider.
    t0 : float or None
        With a number, a time slider (last, from 0 to ``params.t_max``, starting at ``t0`` s)
        scrubs through the run: moving it only redraws; a parameter slider reruns and keeps
        the time.
    title : str or None
        Title of the figure (None: the scenario's title).
    **fixed
        Further keywords for every :func:`rerun` (e.g. ``dh_dt=False``).

    Returns
    -------
    Panel
        The sliders above an Output widget that holds the figure of the first run already;
        ``result`` (a :class:`ScenarioView`: ``.record``, ``.figure``) is the latest run.

    Raises
    ------
    ValueError
        For an unknown slider name or focus.
    cbf_lab.errors.StateError
        For a ``t0`` outside [0, t_max].
    """
    if focus not in ("end", "closest"):
        raise ValueError(f"focus must be 'end' or 'closest', got {focus!r}")
    start = {"obstacle_speed_scale": 1.0, "R_1": params.R[0], "R_2": params.R[1]}
    controls = {}
    for name in sliders:
        if name not in SLIDERS:
            raise ValueError(f"no slider for {name!r}; known: {', '.join(SLIDERS)}")
        value = start[name] if name in start else getattr(params, name)
        controls[name] = make_slider(name, value)
    if t0 is not None:
        if not (isinstance(t0, (int, float)) and np.isfinite(t0) and 0 <= t0 <= params.t_max):
            raise StateError(f"scenario panel: t0 must be in [0, {params.t_max:g}] s, got {t0!r}")
        controls["t"] = widgets.FloatSlider(
            value=float(t0), min=0.0, max=params.t_max, step=params.dt, description="time t (s)",
            readout_format=".1f", continuous_update=False, style={"description_width": "11em"},
            layout=widgets.Layout(width="30em"))
    view = functools.partial(scenario_view, scenario, params, focus=focus, title=title, last={}, **fixed)
    return Panel(view, controls)
