"""Scrub through a run: a time slider on the scenario panels.

:func:`cbf_lab.course.widgets.scenario_panel` redraws a scenario at the end of the run (or at
its closest approach). The panel here adds a **time** slider: moving it only redraws the
scene at that time (no new simulation), moving a parameter slider reruns the scenario and
keeps the time. Besides the parameters of :data:`cbf_lab.course.widgets.SLIDERS` it offers
the heading-CLF gain ``gamma_theta`` (eq. 24c) and the entries of the control weight
``R = diag(R_1, R_2)`` of eq. (24a) (``R_1``: v_x or v, ``R_2``: v_y or omega).

Plain, tested functions behind the widgets:

- :func:`state_at` the recorded state shown at a time (clamped to the run; says if clamped);
- :func:`params_with` the :class:`~cbf_lab.params.Params` of a set of slider values;
- :func:`draw_at` the panel's figure (scene, CBF values, controls) at a time;
- :func:`scrub_view` the panel's view: the run of a set of slider values (reused while only
  the time changes) and :func:`draw_at`;
- :func:`scrub_panel` the widget, a :class:`cbf_lab.course.panel.Panel` (the series' one
  panel mechanism).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any

import ipywidgets as widgets
from matplotlib.figure import Figure

from cbf_lab.course.panel import Panel
from cbf_lab.course.widgets import SLIDERS as PANEL_SLIDERS
from cbf_lab.course.widgets import draw, make_slider, rerun
from cbf_lab.errors import StateError
from cbf_lab.params import Params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario

__all__ = ["EXTRA_SLIDERS", "SLIDERS", "ScrubPanel", "draw_at", "make_extra_slider", "params_with", "scrub_panel",
           "scrub_view", "state_at"]

#: Controls this module adds to those of :func:`cbf_lab.course.widgets.make_slider`.
EXTRA_SLIDERS = ("gamma_theta", "R_1", "R_2")
#: Every parameter control :func:`scrub_panel` knows (the time slider is always there).
SLIDERS = tuple(PANEL_SLIDERS) + EXTRA_SLIDERS


def state_at(record: Record, t: float) -> tuple[int, bool]:
    """The recorded state shown at time ``t``.

    Parameters
    ----------
    record : Record
        A run of any outcome.
    t : float
        Time in s, >= 0.

    Returns
    -------
    k : int
        Index of the recorded state closest to ``t`` (:meth:`Record.index_at`).
    clamped : bool
        True when ``t`` lies after the run's last state by more than half a step (the run
        ended earlier: arrived, or stopped by an infeasible QP); the last state is shown.

    Raises
    ------
    cbf_lab.errors.StateError
        If ``t`` is not finite or negative.
    """
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise StateError(f"scrub: time must be a finite number >= 0 s, got {t!r}") from None
    if not (math.isfinite(t) and t >= 0):
        raise StateError(f"scrub: time must be a finite number >= 0 s, got {t!r}")
    k = record.index_at(t)
    dt = float(record.params.dt)
    return k, bool(t > record.t[-1] + dt / 2)


def params_with(params: Params, values: dict[str, Any]) -> dict[str, Any]:
    """Keyword arguments of :func:`cbf_lab.course.widgets.rerun` for a set of slider values.

    Parameters
    ----------
    params : Params
        The parameter set the panel started from (gives the other entry of ``R``).
    values : dict
        Slider values by name (:data:`SLIDERS`); ``R_1`` / ``R_2`` replace one diagonal
        entry of ``params.R``.

    Returns
    -------
    dict
        For ``rerun(scenario, params, **result)``: the panel's own sliders unchanged,
        ``gamma_theta`` as a float, and ``R`` as a tuple when ``R_1`` or ``R_2`` is given.

    Raises
    ------
    cbf_lab.errors.StateError
        For an unknown name, or an ``R`` entry that is not finite and > 0.
    """
    out: dict[str, Any] = {}
    R = list(params.R)
    for name, value in values.items():
        if name not in SLIDERS:
            raise StateError(f"scrub: no slider {name!r}; known: {', '.join(SLIDERS)}")
        if name in ("R_1", "R_2"):
            v = float(value)
            if not (math.isfinite(v) and v > 0):
                raise StateError(f"scrub: {name} must be a finite number > 0, got {value!r}")
            R[int(name[-1]) - 1] = v
            out["R"] = tuple(R)
        elif name == "gamma_theta":
            out["gamma_theta"] = float(value)
        else:
            out[name] = value
    return out


def make_extra_slider(name: str, value: float) -> widgets.ValueWidget:
    """The control for ``gamma_theta``, ``R_1`` or ``R_2`` (``continuous_update=False``).

    Parameters
    ----------
    name : str
        One of :data:`EXTRA_SLIDERS`.
    value : float
        Initial value.

    Returns
    -------
    ipywidgets.ValueWidget

    Raises
    ------
    cbf_lab.errors.StateError
        For another name.
    """
    common = dict(continuous_update=False, style={"description_width": "11em"}, layout=widgets.Layout(width="30em"))
    if name == "gamma_theta":
        return widgets.FloatSlider(value=value, min=0.1, max=10.0, step=0.1, description="gamma_theta (1/s)", **common)
    if name in ("R_1", "R_2"):
        return widgets.FloatLogSlider(value=value, base=10, min=-2, max=2, step=0.1,
                                      description=f"R entry {name[-1]} (weight)", readout_format=".3g", **common)
    raise StateError(f"scrub: no extra slider {name!r}; known: {', '.join(EXTRA_SLIDERS)}")


def draw_at(record: Record, t: float, *, title: str | None = None) -> Figure:
    """The scrub panel's figure: the scene at time ``t``, the CBF values and the controls.

    Parameters
    ----------
    record : Record
    t : float
        Time in s (>= 0); after the end of the run the last state is drawn and the scene's
        title says so.
    title : str or None
        First line of the figure title (None: the scenario's title).

    Returns
    -------
    matplotlib.figure.Figure
        :func:`cbf_lab.course.widgets.draw` at the state of :func:`state_at`; its CBF and
        control panels mark that time with a vertical line.

    Raises
    ------
    cbf_lab.errors.StateError
        If ``t`` is not finite or negative.
    """
    k, clamped = state_at(record, t)
    fig = draw(record, k, title=title)
    if clamped:
        ax = fig.axes[0]
        ax.set_title(f"{ax.get_title()} (run ended; asked for t = {float(t):.1f} s)")
    return fig


def scrub_view(
    scenario: Scenario,
    params: Params,
    *,
    t: float,
    title: str | None = None,
    fixed: dict[str, Any] | None = None,
    last: dict[tuple, Record] | None = None,
    **values: Any,
) -> tuple[Record, Figure]:
    """The scrub panel's view: the run of the slider ``values``, drawn at time ``t``.

    Parameters
    ----------
    scenario : Scenario
    params : Params
        The parameter set the panel started from.
    t : float
        Time of the scene, s (>= 0).
    title : str or None
        Figure title (None: the scenario's title).
    fixed : dict or None
        Further keywords for every :func:`cbf_lab.course.widgets.rerun`.
    last : dict or None
        The latest run by its slider values: a time change draws it again without a new
        simulation; other values replace it.
    **values
        Parameter slider values by name (:data:`SLIDERS`).

    Returns
    -------
    record : Record
    figure : matplotlib.figure.Figure
        :func:`draw_at` of the run at ``t``.

    Raises
    ------
    cbf_lab.errors.StateError
        For an unknown slider, a bad R entry or a bad time.
    """
    last = {} if last is None else last
    key = tuple(sorted(values.items()))
    if key not in last:
        run = rerun(scenario, params, **params_with(params, values), **(fixed or {}))
        last.clear()
        last[key] = run
    record = last[key]
    return record, draw_at(record, t, title=title)


class ScrubPanel(Panel):
    """The widget :func:`scrub_panel` returns: a :class:`cbf_lab.course.panel.Panel` whose view is :func:`scrub_view`.

    Attributes
    ----------
    record : Record
        The run of the current parameter values (the same object while only the time changes).
    controls, output, figure, runs
        As in :class:`cbf_lab.course.panel.Panel`; ``controls["t"]`` is the time slider.
    """

    @property
    def record(self) -> Record:
        """The run of the current parameter values."""
        return self.result[0]


def scrub_panel(
    scenario: Scenario,
    params: Params,
    sliders: Sequence[str] = ("alpha", "gamma_d", "M"),
    *,
    t0: float = 0.0,
    title: str | None = None,
    **fixed: Any,
) -> ScrubPanel:
    """A scenario panel with a time slider: scrub through the run, rerun it with other parameters.

    Parameters
    ----------
    scenario : Scenario
    params : Params
        Starting values of the parameter sliders.
    sliders : sequence of str
        Parameter controls, from :data:`SLIDERS` (``"gamma_theta"``, ``"R_1"``, ``"R_2"``
        as well as the panel's own).
    t0 : float
        Starting time of the time slider, s (0 to ``params.t_max``).
    title : str or None
        Figure title (None: the scenario's title).
    **fixed
        Further keywords for every :func:`cbf_lab.course.widgets.rerun`.

    Returns
    -------
    ScrubPanel
        Sliders (time last) above an Output widget. The figure is drawn once now; a time
        change redraws it, a parameter change reruns the scenario and redraws.

    Raises
    ------
    cbf_lab.errors.StateError
        For an unknown slider name or a ``t0`` outside [0, t_max].
    """
    for name in sliders:
        if name not in SLIDERS:
            raise StateError(f"scrub: no slider {name!r}; known: {', '.join(SLIDERS)}")
    t0 = float(t0)
    if not (math.isfinite(t0) and 0 <= t0 <= params.t_max):
        raise StateError(f"scrub: t0 must be in [0, {params.t_max:g}] s, got {t0!r}")
    start = {"obstacle_speed_scale": 1.0, "R_1": params.R[0], "R_2": params.R[1]}
    controls = {}
    for name in sliders:
        value = start[name] if name in start else getattr(params, name)
        controls[name] = make_extra_slider(name, value) if name in EXTRA_SLIDERS else make_slider(name, value)
    controls["t"] = widgets.FloatSlider(
        value=t0, min=0.0, max=params.t_max, step=params.dt, description="time t (s)", readout_format=".1f",
        continuous_update=False, style={"description_width": "11em"}, layout=widgets.Layout(width="30em"))
    view = functools.partial(scrub_view, scenario, params, title=title, fixed=fixed, last={})
    return ScrubPanel(view, controls)
