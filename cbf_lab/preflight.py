"""Checks of one run (a scenario with a parameter set) before it spends time or memory.

:func:`cbf_lab.simulation.simulate` calls :func:`check_run` first, so the Python API, the CLI,
the widgets and the study refuse alike, before a single array of the run is allocated:

- a parameter set read for the other robot (``params.dynamics`` is not the scenario's);
- more than :data:`~cbf_lab.config.MAX_ROWS_PER_STEP` CBF rows per step (``M`` points per
  obstacle, or ``perimeter / spacing`` when ``spacing`` > 0);
- an estimated memory (record, obstacle tracks, per-step rows) over
  :data:`~cbf_lab.config.MAX_MEMORY_BYTES`; the number of steps is bounded by
  :class:`~cbf_lab.params.Params` itself (:data:`~cbf_lab.config.MAX_STEPS`);
- an obstacle that leaves +-:data:`~cbf_lab.config.MAX_COORDINATE` within the horizon (its
  motion would make the clearance non-finite);
- a goal that an obstacle covers at the end of the horizon (the robot can never arrive);
- ``sampling = "per_edge"`` on a scenario with a sampled circle (a circle has no edges);
- a ``feasibility_tol`` that is NaN or negative, an empty ``solver`` name.

A goal that a moving obstacle covers at t = 0 but leaves is allowed, with a
:class:`~cbf_lab.errors.ScenarioWarning`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from cbf_lab.barriers.cbf import boundary_length
from cbf_lab.config import MAX_COORDINATE, MAX_MEMORY_BYTES, MAX_ROWS_PER_STEP, check_string
from cbf_lab.dynamics import ROBOT_MODELS, MovingObstacle
from cbf_lab.errors import ScenarioError, ScenarioWarning
from cbf_lab.geometry.shapes import Circle
from cbf_lab.params import Params
from cbf_lab.scenario import Scenario

#: Python overhead per recorded step (list entries and small arrays), bytes, in the memory estimate.
STEP_OVERHEAD_BYTES = 1024
#: Floats kept per CBF row while a step is built (h, gradients, dh/dt, the QP's G row, ...).
FLOATS_PER_ROW = 16


@dataclass(frozen=True)
class RunSize:
    """The work and memory a run will need, estimated before it starts.

    Attributes
    ----------
    steps : int
        Control steps, round(t_max / dt).
    rows_per_step : int
        CBF rows per step over all obstacles (collision points for the sampled CBF).
    rows_per_obstacle : tuple of int
        The same per obstacle, in the scenario's order.
    memory_bytes : int
        Record, obstacle tracks and one step's rows, bytes.
    """

    steps: int
    rows_per_step: int
    rows_per_obstacle: tuple[int, ...]
    memory_bytes: int


def rows_per_obstacle(scenario: Scenario, params: Params) -> tuple[int, ...]:
    """CBF rows per step of each obstacle, as :class:`~cbf_lab.barriers.cbf.SampledCBF` builds them.

    Sampled: 1 for a circle with ``exact_circles``; else ``M``, or, when ``spacing`` > 0,
    ``max(3, ceil(perimeter / spacing))`` (rounded up to a multiple of the edges for
    ``"per_edge"``). Exact: two rows per robot part (an upper bound). Scale optimisation: per
    robot polygon, four (one per active piece; four at a corner-on-corner kink) with
    ``scale_opt_band`` 0, else two per candidate piece, 2 (K + V) for an obstacle of K
    vertices (a circle: its 16-gon) and a robot polygon of V (an upper bound).
    """
    if params.cbf == "scale_opt":
        from cbf_lab.barriers.scale_opt import CIRCLE_SIDES, robot_pieces

        polygons = robot_pieces(scenario.robot_vertices, tuple(scenario.robot_parts), params.scale_opt_shape)
        if params.scale_opt_band == 0:
            return tuple(4 * len(polygons) for _ in scenario.obstacles)
        out = []
        for obs in scenario.obstacles:
            k = CIRCLE_SIDES if isinstance(obs.shape, Circle) else len(obs.shape.vertices)
            out.append(sum(2 * (k + len(v)) for v, _ in polygons))
        return tuple(out)
    if params.cbf == "exact":
        n_parts = len(scenario.robot_parts) if params.body_model == "union" else 1
        return tuple(2 * max(1, n_parts) for _ in scenario.obstacles)
    out = []
    for obs in scenario.obstacles:
        if params.exact_circles and isinstance(obs.shape, Circle):
            out.append(1)
        elif params.spacing > 0:
            perimeter, edges = boundary_length(obs.shape)
            ratio = perimeter / params.spacing
            n = max(3, math.ceil(ratio - 1e-9)) if ratio < 1e15 else int(1e15)
            if params.sampling == "per_edge" and edges:
                n = edges * math.ceil(n / edges)
            out.append(n)
        else:
            out.append(params.M)
    return tuple(out)


def estimate_run(scenario: Scenario, params: Params) -> RunSize:
    """Steps, rows per step and memory of a run (see :class:`RunSize`), without allocating it.

    Parameters
    ----------
    scenario : Scenario
    params : Params

    Returns
    -------
    RunSize
    """
    steps = params.n_steps
    per_obstacle = rows_per_obstacle(scenario, params)
    rows = int(sum(per_obstacle))
    model = ROBOT_MODELS[scenario.dynamics]
    n_obs = len(scenario.obstacles)
    # Per recorded step: state, pose, control, two slacks, two V, t, step time, rows, violation,
    # and per obstacle: min h, clearance, position and velocity.
    floats_per_step = model.n + 3 + model.m + 2 + 2 + 4 + 6 * n_obs
    record = (steps + 1) * (8 * floats_per_step + STEP_OVERHEAD_BYTES)
    tracks = 3 * (steps + 1) * n_obs * 4 * 8  # per-obstacle tracks, their stack, the record's copy
    step_rows = 8 * FLOATS_PER_ROW * rows
    return RunSize(steps, rows, per_obstacle, int(record + tracks + step_rows))


def obstacle_track(obs: MovingObstacle, n_steps: int, dt: float) -> np.ndarray:
    """(n_steps + 1, 2) reference points at t_k = k dt in closed form (the check's copy of the motion).

    p_k = p_0 + v k dt + a (k dt)^2 / 2 until the stop rule is first met, then constant: the same
    motion :meth:`~cbf_lab.dynamics.MovingObstacle.trajectory` steps through (eq. 3), computed
    at once so that a long horizon is checked in milliseconds. An obstacle with a ``motion``
    function: its own track (one vectorised call, with its velocity checked).
    """
    if obs.motion is not None:
        return obs.trajectory(n_steps, dt)[0]
    t = np.arange(n_steps + 1)[:, None] * dt
    with np.errstate(over="ignore", invalid="ignore"):
        p = obs.position + obs.velocity * t + 0.5 * obs.acceleration * t * t
    if obs.stop is not None:
        c = p[:, obs.stop.axis]
        reached = c <= obs.stop.value if obs.stop.op == "<=" else c >= obs.stop.value
        if reached.any():
            first = int(np.argmax(reached))
            p[first:] = p[first]
    return p


def check_run(scenario: Scenario, params: Params, *, feasibility_tol: float = 1e-6,
              solver: str | None = None) -> RunSize:
    """Refuse a run that cannot be right or cannot fit, before anything is allocated.

    Parameters
    ----------
    scenario : Scenario
    params : Params
    feasibility_tol : float
        :func:`~cbf_lab.simulation.simulate`'s tolerance: >= 0, ``inf`` allowed, NaN refused.
    solver : str or None
        A backend name given to the call (None: ``params.solver``).

    Returns
    -------
    RunSize
        The estimate that passed.

    Raises
    ------
    ScenarioError
        Naming the file, the key and the value (see the module docstring for the checks).

    Warns
    -----
    ScenarioWarning
        When a moving obstacle covers the goal at t = 0 (it leaves it later).
    """
    _check_call(scenario, params, feasibility_tol, solver)
    size = _check_size(scenario, params)
    _check_obstacle_paths(scenario, params, size)
    return size


def _check_call(scenario: Scenario, params: Params, feasibility_tol: float, solver: str | None) -> None:
    """The arguments of the call: parameters read for this dynamics, the tolerance, the backend's name, the sampling."""
    file = scenario.source
    if params.dynamics is not None and params.dynamics != scenario.dynamics:
        raise ScenarioError(f"parameter set {params.name!r}", "dynamics", params.dynamics,
                            f"this parameter set was read for the {params.dynamics} but scenario {scenario.name!r} "
                            f"({file}) is a {scenario.dynamics}; load it with "
                            f"load_params({params.name!r}, {scenario.dynamics!r})")
    if not isinstance(feasibility_tol, (int, float)) or isinstance(feasibility_tol, bool) \
            or math.isnan(feasibility_tol) or feasibility_tol < 0:
        raise ScenarioError("simulate()", "feasibility_tol", feasibility_tol,
                            "must be a number >= 0 (inf accepts any solution); NaN would switch the check off")
    if solver is not None:
        check_string(solver, "simulate()", "solver")

    if params.cbf == "sampled" and params.sampling == "per_edge" and not params.exact_circles:
        circles = [i for i, o in enumerate(scenario.obstacles) if isinstance(o.shape, Circle)]
        if circles:
            raise ScenarioError(f"parameter set {params.name!r}", "sampling", params.sampling,
                                f"scenario {scenario.name!r} has a circle (obstacles[{circles[0]}]), which has no edges "
                                f"to sample per edge; use sampling = 'arc_length' or exact_circles = true")


def _check_size(scenario: Scenario, params: Params) -> RunSize:
    """The run's estimate against MAX_ROWS_PER_STEP and MAX_MEMORY_BYTES; returns the estimate."""
    size = estimate_run(scenario, params)
    if size.rows_per_step > MAX_ROWS_PER_STEP:
        key, value = ("spacing", params.spacing) if params.spacing > 0 and params.cbf == "sampled" else ("M", params.M)
        raise ScenarioError(f"parameter set {params.name!r}", key, value,
                            f"gives {size.rows_per_step:.3g} CBF rows per step on scenario {scenario.name!r} "
                            f"(per obstacle: {', '.join(f'{n:.3g}' for n in size.rows_per_obstacle)}), over the limit "
                            f"of {MAX_ROWS_PER_STEP} (MAX_ROWS_PER_STEP in cbf_lab/config.py); use fewer points")
    if size.memory_bytes > MAX_MEMORY_BYTES:
        raise ScenarioError(f"parameter set {params.name!r}", "t_max / dt", size.steps,
                            f"{size.steps} steps x {len(scenario.obstacles)} obstacles need about "
                            f"{size.memory_bytes / 2**30:.3g} GiB, over the limit of {MAX_MEMORY_BYTES / 2**30:g} GiB "
                            f"(MAX_MEMORY_BYTES in cbf_lab/config.py); use a larger dt or a smaller t_max")
    return size


def _check_obstacle_paths(scenario: Scenario, params: Params, size: RunSize) -> None:
    """Each obstacle's path over the horizon: finite and within MAX_COORDINATE, off the goal at the end.

    Warns (:class:`ScenarioWarning`) when a moving obstacle covers the goal at t = 0, attributed
    to the frame two above :func:`check_run` as before the split (``simulate``, via ``_prepared``).
    """
    file, goal = scenario.source, np.asarray(scenario.goal[:2], dtype=float)
    for i, obs in enumerate(scenario.obstacles):
        track = obstacle_track(obs, size.steps, params.dt)
        reach = float(np.max(np.abs(track))) if np.all(np.isfinite(track)) else math.inf
        if not reach <= MAX_COORDINATE:
            k = int(np.argmax(~np.isfinite(track).all(axis=1) | (np.abs(track) > MAX_COORDINATE).any(axis=1)))
            raise ScenarioError(file, f"obstacles[{i}]", obs.name,
                                f"moves beyond +-{MAX_COORDINATE:g} m (MAX_COORDINATE in cbf_lab/config.py) at "
                                f"t = {k * params.dt:.6g} s (velocity {obs.velocity.tolist()}, acceleration "
                                f"{obs.acceleration.tolist()}{', a motion function' if obs.motion is not None else ''}); its "
                                f"clearance would not be finite: slow it down")
        if _covers(obs, track[-1], goal):
            raise ScenarioError(file, "goal.position", goal.tolist(),
                                f"is inside obstacle obstacles[{i}] ({obs.name!r}) at the end of the horizon "
                                f"(t = {size.steps * params.dt:.6g} s): the robot can never arrive; move the goal or "
                                f"the obstacle's path")
        if not obs.is_static and _covers(obs, track[0], goal):
            warnings.warn(f"{file}: goal {goal.tolist()} is inside obstacle obstacles[{i}] ({obs.name!r}) at t = 0; "
                          f"the robot can arrive only once it has moved away", ScenarioWarning, stacklevel=4)


def _covers(obs: MovingObstacle, position: np.ndarray, goal: np.ndarray) -> bool:
    """True when the obstacle, at ``position``, has the goal point strictly inside."""
    return bool(obs.shape.sdf((goal - position)[None, :])[0][0] < 0)

