"""A scenario run again with some parameters changed: the explorers' callback, drawing nothing.

- :func:`with_obstacle_speed` returns a copy of a scenario whose obstacles move faster or
  slower (same paths, same stop lines);
- :func:`rerun` builds the modified :class:`~cbf_lab.params.Params` (with
  :func:`dataclasses.replace`, which validates) and the modified scenario, then simulates;
- :func:`sweep` is the static counterpart of a slider: one :func:`rerun` per value.

Nothing here imports ipywidgets or matplotlib: a slider's move costs this plus drawing
(:mod:`cbf_lab.panels.scenario`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any

import numpy as np

from cbf_lab.params import Params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario
from cbf_lab.simulation import simulate

__all__ = ["rerun", "sweep", "with_obstacle_speed"]


def with_obstacle_speed(scenario: Scenario, scale: float) -> Scenario:
    """A copy of ``scenario`` whose obstacles run along the same paths ``scale`` times as fast.

    Every obstacle's velocity (m/s, shape (2,)) is multiplied by ``scale`` and its
    acceleration (m/s^2, shape (2,)) by ``scale**2`` (so a curved path stays the same curve,
    only traversed faster); positions, shapes and stop rules are unchanged. Static obstacles
    stay static.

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
        New CBF gain (1/s), distance-CLF gain (1/s) and slack weight (None: keep ``params``' value).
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
        The scenario to run.
    params : Params
        The parameter set to start from (not modified).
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
