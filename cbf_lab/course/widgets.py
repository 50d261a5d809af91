"""Explorer panels of the notebooks: change a parameter, rerun the scenario, redraw it.

Every callback behind a widget is a plain function that can be called and tested without
a browser:

- :func:`with_obstacle_speed` returns a copy of a scenario whose obstacles move faster or
  slower (same paths, same stop lines);
- :func:`rerun` builds the modified :class:`~cbf_lab.params.Params` (with
  :func:`dataclasses.replace`, which validates) and the modified scenario, then simulates;
  it draws nothing;
- :func:`sweep` is the static counterpart of a slider: one :func:`rerun` per value;
- :func:`scenario_view` is the panels' view: :func:`rerun`, then
  :func:`cbf_lab.output.plotting.fig_run` (any outcome) at the state
  asked for (the end, the closest approach, or a time);
- :func:`scenario_panel` wires sliders to :func:`scenario_view` with the series' one panel
  mechanism, :class:`cbf_lab.course.panel.Panel` (sliders with ``continuous_update=False``,
  so a run starts when the slider is released, not on every pixel of the drag). With a
  time slider (``t0``), moving it only redraws the scene at that time (no new simulation);
  moving a parameter slider reruns the scenario and keeps the time.

Nothing here uses pyplot: figures are :class:`matplotlib.figure.Figure` objects.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import ipywidgets as widgets
import numpy as np
from matplotlib.figure import Figure

from cbf_lab.course.panel import Panel
from cbf_lab.errors import StateError
from cbf_lab.params import Params
from cbf_lab.output.plotting import fig_run
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario
from cbf_lab.simulation import simulate

__all__ = [
    "SLIDERS", "ScenarioView", "make_slider", "rerun",
    "scenario_panel", "scenario_view", "sweep", "with_obstacle_speed",
]

#: Names :func:`scenario_panel` knows how to make a control for, in display order: the gains of
#: eqs. (24b)-(24d), the slack weight, M, the obstacles' speed, dh/dt on or off, and the entries of
#: the control weight ``R = diag(R_1, R_2)`` of eq. (24a) (``R_1``: v_x or v, ``R_2``: v_y or omega).
SLIDERS = ("alpha", "gamma_d", "slack_weight", "M", "obstacle_speed_scale", "dh_dt", "gamma_theta", "R_1", "R_2")
_LOG = dict(base=10, readout_format=".3g")  # log sliders: min and max are exponents of 10
_CONTROLS = {  # name -> (widget, its settings)
    "alpha": (widgets.FloatSlider, dict(min=0.1, max=5.0, step=0.1, description="alpha (1/s)")),
    "gamma_d": (widgets.FloatSlider, dict(min=0.1, max=3.0, step=0.05, description="gamma_d (1/s)")),
    "slack_weight": (widgets.FloatLogSlider, dict(min=0, max=5, step=0.25, description="slack weight p", **_LOG)),
    "M": (widgets.IntSlider, dict(min=4, max=64, step=1, description="M (points/obstacle)")),
    "obstacle_speed_scale": (widgets.FloatSlider, dict(min=0.0, max=3.0, step=0.1, description="obstacle speed (x)")),
    "dh_dt": (widgets.Checkbox, dict(description="include dh/dt")),
    "gamma_theta": (widgets.FloatSlider, dict(min=0.1, max=10.0, step=0.1, description="gamma_theta (1/s)")),
    **{f"R_{j}": (widgets.FloatLogSlider, dict(min=-2, max=2, step=0.1, description=f"R entry {j} (weight)", **_LOG))
       for j in (1, 2)},
}


def with_obstacle_speed(scenario: Scenario, scale: float) -> Scenario:
    """A copy of ``scenario`` whose obstacles run along the same paths ``scale`` times as fast.

    Every obstacle's velocity is multiplied by ``scale`` and its acceleration by
    ``scale**2`` (so a curved path stays the same curve, only traversed faster); positions,
    shapes and stop rules are unchanged. Static obstacles stay static.

    Parameters
    ----------
    scenario : Scenario
        The original scenario (not modified: scenarios are frozen).
    scale : float
        Speed factor, >= 0 (0 freezes every obstacle at its start position).

    Returns
    -------
    Scenario

    Raises
    ------
    ValueError
        If ``scale`` is negative or not finite.
    """
    scale = float(scale)
    if not (np.isfinite(scale) and scale >= 0):
        raise ValueError(f"obstacle speed scale must be a finite number >= 0, got {scale!r}")
    obstacles = tuple(
        dataclasses.replace(o, velocity=o.velocity * scale, acceleration=o.acceleration * scale**2)
        for o in scenario.obstacles
    )
    return dataclasses.replace(scenario, obstacles=obstacles)


def rerun(
    scenario: Scenario,
    params: Params,
    *,
    alpha: float | None = None,
    gamma_d: float | None = None,
    slack_weight: float | None = None,
    M: int | None = None,
    obstacle_speed_scale: float | None = None,
    dh_dt: bool | None = None,
    R_1: float | None = None,
    R_2: float | None = None,
    solver: str | None = None,
    **overrides: Any,
) -> Record:
    """Simulate ``scenario`` again with some parameters changed (the panels' callback; draws nothing).

    Parameters
    ----------
    scenario : Scenario
        The scenario to run.
    params : Params
        The parameter set to start from (not modified).
    alpha, gamma_d, slack_weight : float or None
        New CBF gain, distance-CLF gain and slack weight (None: keep ``params``' value).
    M : int or None
        Collision points per obstacle.
    obstacle_speed_scale : float or None
        Multiply every obstacle's speed (see :func:`with_obstacle_speed`); None or 1 keeps it.
    dh_dt : bool or None
        False drops the time-varying term dh/dt of eq. (17).
    R_1, R_2 : float or None
        New first or second diagonal entry of the control weight ``R`` of eq. (24a).
    solver : str or None
        qpsolvers backend (None: ``params.solver``).
    **overrides
        Any other field of :class:`~cbf_lab.params.Params` (e.g. ``cbf="exact"``).

    Returns
    -------
    Record
        The run, whatever its outcome ("arrived", "collided", "timed_out", "deadlocked", "infeasible", ...).
        Unless ``name`` is overridden, its parameter-set name says what changed, e.g.
        ``"paper + dh_dt=False, obstacle speed x1.5"`` (figure titles show it).

    Raises
    ------
    cbf_lab.errors.ScenarioError
        If a new value is invalid (``dataclasses.replace`` validates the parameters).
    TypeError
        If an override names no field of Params.
    """
    changes = {k: v for k, v in (("alpha", alpha), ("gamma_d", gamma_d), ("slack_weight", slack_weight), ("M", M), ("dh_dt", dh_dt))
               if v is not None}
    # No casts: Params checks the types (M = 24.9 or dh_dt = "no" is refused, not truncated or coerced).
    changes.update(overrides)
    if R_1 is not None or R_2 is not None:
        changes["R"] = (params.R[0] if R_1 is None else R_1, params.R[1] if R_2 is None else R_2)
    changed = [f"{k}={_fmt(v)}" for k, v in changes.items() if k != "name" and getattr(params, k, v) != v]
    if obstacle_speed_scale is not None and float(obstacle_speed_scale) != 1.0:
        scenario = with_obstacle_speed(scenario, obstacle_speed_scale)
        changed.append(f"obstacle speed x{_fmt(float(obstacle_speed_scale))}")
    if changed and "name" not in changes:
        changes["name"] = f"{params.name} + {', '.join(changed)}"
    new_params = dataclasses.replace(params, **changes) if changes else params
    return simulate(scenario, new_params, solver=solver)


def _fmt(value: Any) -> str:
    """Short text of a parameter value for a run's name (floats with 3 significant digits)."""
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def sweep(scenario: Scenario, params: Params, name: str, values: Iterable[Any], **fixed: Any) -> list[Record]:
    """One :func:`rerun` per value of one parameter: the static figure behind a slider.

    Parameters
    ----------
    scenario : Scenario
    params : Params
    name : str
        A keyword of :func:`rerun` (``"alpha"``, ``"M"``, ``"obstacle_speed_scale"``, ...).
    values : iterable
        The values to try, in order.
    **fixed
        Further keywords passed to every :func:`rerun` (e.g. ``dh_dt=False``).

    Returns
    -------
    list of Record
        One record per value, in the order of ``values``.
    """
    return [rerun(scenario, params, **{name: v}, **fixed) for v in values]


def make_slider(name: str, value: Any) -> widgets.ValueWidget:
    """The control :func:`scenario_panel` uses for one parameter, starting at ``value``.

    Parameters
    ----------
    name : str
        One of :data:`SLIDERS`.
    value : float, int or bool
        Initial value (for ``slack_weight``, the slack weight p between 1 and 1e5, and for
        ``R_1`` / ``R_2`` a weight between 0.01 and 100, on log sliders).

    Returns
    -------
    ipywidgets.ValueWidget
        A slider (``continuous_update=False``) or, for ``dh_dt``, a checkbox.

    Raises
    ------
    ValueError
        For a name not in :data:`SLIDERS`.
    """
    if name not in _CONTROLS:
        raise ValueError(f"no slider for {name!r}; known: {', '.join(SLIDERS)}")
    kind, settings = _CONTROLS[name]
    common = dict(style={"description_width": "11em"}, layout=widgets.Layout(width="30em"))
    if kind is widgets.Checkbox:
        return kind(value=bool(value), **settings, **common)
    return kind(value=int(value) if kind is widgets.IntSlider else value, continuous_update=False, **settings, **common)


class ScenarioView(NamedTuple):
    """What :func:`scenario_view` returns: the run and its figure (the figure last, as a panel wants)."""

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
    params : Params
        Starting values of the sliders (``obstacle_speed_scale`` starts at 1, ``R_1`` and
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
