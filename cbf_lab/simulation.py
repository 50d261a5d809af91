"""The closed loop: scenario + parameters -> :class:`~cbf_lab.record.Record`.

Per step k (t_k = k dt):

1. move every obstacle's collision points to their world positions at t_k;
2. build the CBF rows of all of them at once: the paper's sampled points
   (:class:`cbf_lab.barriers.cbf.SampledCBF`, ``params.cbf = "sampled"``) or the exact whole-body
   rows (:class:`cbf_lab.barriers.exact_cbf.ExactCBF`, ``params.cbf = "exact"``);
3. solve the CLF-CBF-QP of eq. (24) (:class:`cbf_lab.controller.CLFCBFQP`);
   (when it is infeasible and ``params.backup`` is not "none", the input of a backup policy whose
   rollout the exact clearance verifies, :mod:`cbf_lab.backup`; else the run ends "infeasible");
4. advance the robot with u held over the step (forward Euler by default, see
   :mod:`cbf_lab.dynamics`) and stop when the reference point is within the arrival
   tolerance of the goal.

The controller time recorded per step is steps 2 and 3 (row assembly plus QP solve).
The loop is deterministic: the same scenario and parameters give the same record, bit
for bit (wall-clock step times aside).

:func:`simulate` composes one function per job: :func:`make_controller` (the QP from the
parameters), :func:`make_cbf` (the row builder), :func:`obstacle_tracks` (eq. 3 over the
horizon), :func:`run_loop` (the loop above) and :func:`exact_clearance` (the score);
:func:`check_simulation` makes every check of :func:`simulate` without running.

The module is ``cbf_lab.simulation``; its function :func:`simulate` is exported as
``cbf_lab.simulate`` (``from cbf_lab import simulate``). The two names differ so that neither
hides the other: ``help(cbf_lab.simulation)`` shows this page, ``help(cbf_lab.simulate)`` the
function's.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from cbf_lab.backup import Backup, make_backup
from cbf_lab.barriers.cbf import CBFRows, SampledCBF, min_per_obstacle_steps, smallest_per_obstacle, track_rows
from cbf_lab.barriers.clf import V_d
from cbf_lab.controller import CLFCBFQP
from cbf_lab.dynamics import RobotModel, model_info, start_state, uses_heading_clf
from cbf_lab.errors import InfeasibleQPError, ModelError, SolverError, StateError
from cbf_lab.geometry.clearance import clearance_track
from cbf_lab.geometry.shapes import Polygon, Shape
from cbf_lab.liveness import Escape, EscapeContext, make_escape
from cbf_lab.liveness.detector import STATUSES, DeadlockDetector
from cbf_lab.params import Params
from cbf_lab.preflight import check_run
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario

if TYPE_CHECKING:  # imported by make_cbf when params.cbf asks (the parameter sets' default is "sampled")
    from cbf_lab.barriers.exact_cbf import ExactCBF
    from cbf_lab.barriers.scale_opt import ScaleOptCBF


def make_cbf(scenario: Scenario, params: Params, model: RobotModel,
             robot: Shape) -> SampledCBF | ExactCBF | ScaleOptCBF:
    """The row builder that ``params.cbf`` selects ("sampled": the paper's; "exact": whole-body;
    "scale_opt": the scale-optimisation baseline on ``params.scale_opt_shape``, h = beta - beta_min).

    Parameters
    ----------
    scenario : Scenario
    params : Params
    model : RobotModel
    robot : Shape
        Robot shape in its body frame.

    Returns
    -------
    SampledCBF, ExactCBF or ScaleOptCBF
        Each has ``rows(x, positions, velocities) -> CBFRows``, ``local`` and ``owner``.
    """
    shapes = [obs.shape for obs in scenario.obstacles]
    if params.cbf == "scale_opt":
        from cbf_lab.barriers.scale_opt import ScaleOptCBF

        return ScaleOptCBF(model, scenario.robot_vertices, tuple(scenario.robot_parts), shapes,
                           shape=params.scale_opt_shape, beta_min=params.beta_min, include_dh_dt=params.dh_dt,
                           band=params.scale_opt_band)
    if params.cbf == "exact":
        from cbf_lab.barriers.exact_cbf import ExactCBF

        return ExactCBF(model, robot, shapes, margin=params.margin, include_dh_dt=params.dh_dt,
                        discrete_guard=params.discrete_guard)
    return SampledCBF(model, robot, shapes, M=params.M, sampling=params.sampling,
                      exact_circles=params.exact_circles, margin=params.margin, include_dh_dt=params.dh_dt,
                      spacing=params.spacing)


def collision_points(scenario: Scenario, params: Params) -> SampledCBF:
    """The paper's collision points of a scenario (Sec. II-D, Fig. 1) as a :class:`SampledCBF`.

    Its ``local`` (N, 2), ``owner`` (N,) and ``offset`` (N,) are the points in their
    obstacles' frames, the obstacle of each point, and what is subtracted from its h.
    """
    sampled = dataclasses.replace(params, cbf="sampled")
    return make_cbf(scenario, sampled, scenario.dynamics_model(sampled), scenario.robot_shape(sampled.body_model))


def make_controller(model: RobotModel, params: Params, solver: str | None = None,
                    feasibility_tol: float = 1e-6, R: tuple[float, ...] | None = None) -> CLFCBFQP:
    """The CLF-CBF-QP of eq. (24) for one robot model under one parameter set.

    Parameters
    ----------
    model : RobotModel
    params : Params
        Gains R, slack_weight, gamma_d, gamma_theta, alpha and the QP options.
    solver : str or None
        qpsolvers backend; None uses ``params.solver``.
    feasibility_tol : float
        Largest accepted constraint violation of a QP solution.
    R : tuple of float or None
        (m,) diagonal of the control weight; None uses ``params.R``.

    Returns
    -------
    CLFCBFQP
        With the heading CLF (24c) when ``params.heading_clf`` and the model asks for it
        (:func:`cbf_lab.dynamics.uses_heading_clf`: of the paper's robots, the unicycle).
    """
    return CLFCBFQP(
        model, params.R if R is None else R, params.slack_weight, params.gamma_d, params.gamma_theta, params.alpha,
        solver=solver or params.solver, heading_clf=params.heading_clf and uses_heading_clf(model),
        drop_degenerate_heading_row=params.drop_degenerate_heading_row, feasibility_tol=feasibility_tol,
    )


def obstacle_tracks(scenario: Scenario, n_steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Every obstacle's reference point and velocity at t_k = k dt, k = 0..n_steps (eq. 3).

    Parameters
    ----------
    scenario : Scenario
    n_steps : int
        Number of steps.
    dt : float
        Step, s.

    Returns
    -------
    positions, velocities : numpy.ndarray
        (n_steps + 1, n_obs, 2), metres and m/s.
    """
    if not scenario.obstacles:
        return np.zeros((n_steps + 1, 0, 2)), np.zeros((n_steps + 1, 0, 2))
    traj = [obs.trajectory(n_steps, dt) for obs in scenario.obstacles]
    return np.stack([p for p, _ in traj], axis=1), np.stack([v for _, v in traj], axis=1)


@dataclasses.dataclass
class Trajectory:
    """What the closed loop produced, step by step (the lists grow by one per solved step).

    Attributes
    ----------
    states : list of numpy.ndarray
        (n,) states x_0 .. x_K.
    controls, slacks, V : list of numpy.ndarray
        Per step: u (m,), delta (k,), CLF values (k,).
    min_h : numpy.ndarray
        (steps, n_obs) smallest CBF value of each obstacle at each step, metres (filled when
        the loop ends, :func:`~cbf_lab.barriers.cbf.min_per_obstacle_steps`).
    step_time, max_violation : list of float
        Per step: rows + QP wall time (s), largest constraint violation of the solution.
    n_rows : list of int
        Per step: CBF rows given to the QP.
    liveness : list of int
        Per step: the deadlock detector's class (0 moving, 1 deadlocked; :mod:`cbf_lab.liveness`).
    backup : list of int
        Per step: 0 the QP's input, 1 a newly verified backup input, 2 the committed backup
        followed (the QP was infeasible; :mod:`cbf_lab.backup`).
    outcome : str
        How the loop ended: "arrived", "timed_out" (while moving), "deadlocked", "infeasible" or
        "solver_failure" (the :class:`Record` built from it turns it into "collided" when the
        exact clearance says so, :mod:`cbf_lab.verdict`).
    outcome_step : int
        Step of the outcome (for "deadlocked": the first step of the deadlock it ended in).
    message : str
        The solver's error message, if any.
    """

    states: list
    controls: list = dataclasses.field(default_factory=list)
    slacks: list = dataclasses.field(default_factory=list)
    V: list = dataclasses.field(default_factory=list)
    min_h: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 0)))
    step_time: list = dataclasses.field(default_factory=list)
    n_rows: list = dataclasses.field(default_factory=list)
    max_violation: list = dataclasses.field(default_factory=list)
    liveness: list = dataclasses.field(default_factory=list)
    backup: list = dataclasses.field(default_factory=list)
    outcome: str = "timed_out"
    outcome_step: int = 0
    message: str = ""


def run_loop(
    model: RobotModel,
    controller: CLFCBFQP,
    cbf: SampledCBF | ExactCBF,
    x0: np.ndarray,
    goal: np.ndarray,
    obstacle_position: np.ndarray,
    obstacle_velocity: np.ndarray,
    params: Params,
    raise_on_failure: bool = False,
    escape: Escape | None = None,
    backup: Backup | None = None,
) -> Trajectory:
    """The closed loop: rows, QP (eq. 24) and one integration step per dt, until arrival or the horizon.

    Parameters
    ----------
    model : RobotModel
    controller : CLFCBFQP
    cbf : SampledCBF or ExactCBF
        Row builder, ``rows(x, positions, velocities) -> CBFRows``.
    x0 : numpy.ndarray
        (n,) start state.
    goal : numpy.ndarray
        (2,) goal position (x_d, y_d), metres.
    obstacle_position, obstacle_velocity : numpy.ndarray
        (n_steps + 1, n_obs, 2) obstacle tracks (:func:`obstacle_tracks`).
    params : Params
        ``n_steps``, ``dt``, ``arrival_tolerance``, ``rows_per_obstacle``, ``integrator``.
    raise_on_failure : bool
        Re-raise a solver failure instead of recording it as the outcome.
    escape : Escape or None
        Picks the goal the CLF rows see each step (:mod:`cbf_lab.liveness`); the CBF rows go to
        the QP unchanged. None: the true goal.
    backup : Backup or None
        Picks the input of a step whose QP is infeasible from verified backup rollouts
        (:mod:`cbf_lab.backup`); the QP and its rows are unchanged. None: such a step ends the run
        "infeasible".

    Returns
    -------
    Trajectory

    Raises
    ------
    StateError
        If the start state or a later state is NaN or infinite.
    """
    x = x0
    if not np.all(np.isfinite(x)):
        raise StateError(f"start state is not finite: {x}; check the scenario's robot vertices and heading")
    run = Trajectory(states=[x], outcome_step=params.n_steps)
    detector = DeadlockDetector()
    n_steps, n_obs = params.n_steps, obstacle_position.shape[1]
    tol2 = params.arrival_tolerance**2
    where = None if model.state_is_pose else model.pose  # the reference point: x[:2], or the model's pose
    px, py = (x[:2] if where is None else where(x)[0]).tolist()
    gx, gy = goal[:2].tolist()
    if (px - gx) * (px - gx) + (py - gy) * (py - gy) <= tol2:
        run.outcome, run.outcome_step, n_steps = "arrived", 0, 0
    rows_at = track_rows(cbf, obstacle_position, obstacle_velocity)
    xl = x.tolist()
    min_h_rows: list[tuple[np.ndarray, np.ndarray]] = []  # (h, owner) per step, reduced after the loop
    for k in range(n_steps):
        t0 = time.perf_counter()
        rows: CBFRows = rows_at(k, x)
        qp_rows = smallest_per_obstacle(rows, params.rows_per_obstacle)
        clf_goal, used = goal, 0
        try:
            clf_goal = goal if escape is None else escape.goal(k, x, qp_rows, detector.deadlocked)
            sol = controller.solve(x, clf_goal, qp_rows, step=k)
            if backup is not None:
                backup.solved()
        except SolverError as exc:
            # Only an infeasible QP may be replaced, by a verified backup input (cbf_lab.backup).
            choice = backup.choose(k, x, qp_rows) if backup is not None and isinstance(exc, InfeasibleQPError) else None
            if choice is None:
                if raise_on_failure:
                    raise
                run.outcome = "infeasible" if isinstance(exc, InfeasibleQPError) else "solver_failure"
                run.outcome_step, run.message = k, str(exc)
                break
            sol, used = backup.solution(choice, controller, x, clf_goal), choice.code
        status = detector.update(float(np.hypot(px - gx, py - gy)), sol.u, float(sol.delta[0]),
                                 lambda: V_d(model, x, clf_goal)[2], qp_rows, params.alpha)
        run.step_time.append(time.perf_counter() - t0)
        run.liveness.append(STATUSES.index(status))
        run.backup.append(used)
        min_h_rows.append((rows.h, rows.obstacle))
        run.controls.append(sol.u)
        run.slacks.append(sol.delta)
        run.V.append(sol.V)
        run.n_rows.append(len(qp_rows))
        run.max_violation.append(sol.max_violation)
        x = model.step(x, sol.u, params.dt, params.integrator)
        run.states.append(x)
        xl = x.tolist()
        if not all(map(math.isfinite, xl)):
            raise StateError(f"state became non-finite at step {k + 1}: {x}")
        px, py = (xl[0], xl[1]) if where is None else where(x)[0].tolist()
        ex, ey = px - gx, py - gy
        if ex * ex + ey * ey <= tol2:  # np.sum((p - goal[:2]) ** 2) without the temporaries
            run.outcome, run.outcome_step = "arrived", k + 1
            break
    run.min_h = min_per_obstacle_steps(min_h_rows, n_obs)
    if run.outcome == "timed_out" and detector.deadlocked_since() is not None:
        run.outcome, run.outcome_step = "deadlocked", detector.deadlocked_since()
    return run


def simulate(
    scenario: Scenario,
    params: Params,
    *,
    solver: str | None = None,
    raise_on_failure: bool = False,
    feasibility_tol: float = 1e-6,
    cbf: str | None = None,
    escape: str | None = None,
    dynamics: RobotModel | None = None,
) -> Record:
    """Run the closed loop of a scenario under one parameter set.

    Parameters
    ----------
    scenario : Scenario
        Robot, goal and obstacles.
    params : Params
        Controller and simulation parameters (see :class:`cbf_lab.params.Params`).
    solver : str or None
        qpsolvers backend; None uses ``params.solver``.
    raise_on_failure : bool
        Re-raise an infeasible QP or a solver failure instead of recording it as the
        outcome (the record then ends at that step).
    feasibility_tol : float
        Largest accepted constraint violation of a QP solution (see
        :class:`~cbf_lab.controller.CLFCBFQP`); ``inf`` to accept anything and only record it.
    cbf : {"sampled", "exact"} or None
        The CBF method for this call. None: the scenario's own ``cbf`` if its file sets one,
        else ``params.cbf``. The record's params show the method used.
    escape : {"none", "tangent", "perturb", "planner"} or None
        Deadlock escape for this call (:mod:`cbf_lab.liveness`); None uses ``params.escape``.
        An escape only changes the goal the CLF rows see; the CBF rows are never changed.
    dynamics : RobotModel or None
        Your own robot model (the dynamics protocol, :mod:`cbf_lab.dynamics`;
        ``docs/own_model.md``), used instead of the scenario's ``dynamics``. The scenario gives
        the robot's shape, its start pose (the model's ``state_from_pose``), the goal and the
        obstacles; the model gives the input box (its ``u_max``: ``params.u_max`` is not
        used) and, when it has one, the control weight ``R`` (else ``params.R``, which has 2
        entries). The record's ``dynamics`` is the model's name and its ``model`` describes
        it; its ``params`` are the ones used (``dynamics = None``, and for m = 2 the model's
        ``u_max`` and ``R``). A model that is not a state-is-pose model takes no escape.
        None: the scenario's single integrator or unicycle with the bounds of ``params``.

    Returns
    -------
    Record
        With outcome "collided" when the exact clearance went below
        ``-cbf_lab.verdict.COLLISION_TOL`` (1e-6 m) at some recorded state (judged by
        :func:`cbf_lab.verdict.collision` when the record is built; it takes precedence, and how
        the loop ended is kept in ``loop_outcome`` / ``loop_step``), else how the loop ended:
        "arrived", "timed_out" (while moving), "deadlocked" (from ``outcome_step`` on,
        :class:`~cbf_lab.liveness.detector.DeadlockDetector`), "infeasible" or "solver_failure",
        and the step; ``liveness`` holds the detector's class of every step.

    Raises
    ------
    ScenarioError
        Before anything is allocated, if :func:`cbf_lab.preflight.check_run` refuses the run
        (a parameter set for the other dynamics, too many steps or rows, too much memory, an
        obstacle running off to infinity, a goal covered at the end, a NaN feasibility_tol).
    StateError
        If the state becomes NaN or infinite.
    ModelError
        If ``dynamics`` does not meet the protocol (:func:`cbf_lab.dynamics.check_model`), or
        has m != 2 inputs and no ``R`` of its own.
    RelativeDegreeError
        If no input of ``dynamics`` moves the pose (L_g h = 0: a double integrator).
    """
    params, x0, R = _prepared(scenario, params, solver, feasibility_tol, cbf, escape, dynamics)
    if dynamics is None:
        model, x0 = scenario.dynamics_model(params), scenario.initial_state()
    else:
        model = dynamics
    solver = solver or params.solver
    controller = make_controller(model, params, solver, feasibility_tol, R)
    rows = make_cbf(scenario, params, model, scenario.robot_shape(params.body_model))
    obs_pos, obs_vel = obstacle_tracks(scenario, params.n_steps, params.dt)
    outline = Polygon(scenario.robot_vertices)  # the exact robot, validated once (escape and clearance)
    escaper = make_escape(params.escape, EscapeContext(model, outline,
                                                       [o.shape for o in scenario.obstacles], obs_pos, scenario.goal,
                                                       scenario.start_heading, params.dt))
    backup = make_backup(params.backup, model, outline, [o.shape for o in scenario.obstacles], obs_pos, obs_vel,
                         params.dt, params.integrator, params.alpha)
    run = run_loop(model, controller, rows, x0, scenario.goal, obs_pos, obs_vel, params, raise_on_failure, escaper,
                   backup)
    K = len(run.states)
    state = np.array(run.states)
    pose = model.poses(state)  # (K, 3); the paper's robots: state[:, :2] and theta (or the fixed heading)
    clearance = exact_clearance(outline, [o.shape for o in scenario.obstacles], pose,
                                obs_pos[:K])
    return _record(scenario, params, solver, model, controller, rows, run, state, pose, clearance,
                   obs_pos[:K], obs_vel[:K], own_model=dynamics is not None)


def check_simulation(
    scenario: Scenario,
    params: Params,
    *,
    solver: str | None = None,
    feasibility_tol: float = 1e-6,
    cbf: str | None = None,
    escape: str | None = None,
    dynamics: RobotModel | None = None,
) -> Params:
    """Every check :func:`simulate` makes before it allocates, and the parameters it would run with.

    Takes the arguments of :func:`simulate` (see there) and runs nothing: a few milliseconds. A
    caller that starts many runs (:func:`cbf_lab.study.sweep.sweep`) checks them all this way first.

    Returns
    -------
    Params
        The parameters of the run (what its ``Record.params`` will be): ``params`` with the CBF
        method of ``cbf`` or the scenario, the ``escape``, and for a user's ``dynamics`` its
        ``u_max`` and ``R``.

    Raises
    ------
    ScenarioError, ModelError
        As :func:`simulate` would, before any run.
    """
    return _prepared(scenario, params, solver, feasibility_tol, cbf, escape, dynamics)[0]


def _prepared(scenario: Scenario, params: Params, solver: str | None, feasibility_tol: float, cbf: str | None,
              escape: str | None, dynamics: RobotModel | None
              ) -> tuple[Params, np.ndarray | None, tuple[float, ...] | None]:
    """The run's parameters, the start state of a user's model (None: the scenario's) and its R, all checked."""
    method = cbf or scenario.cbf
    if method is not None and method != params.cbf:
        params = dataclasses.replace(params, cbf=method)  # validates the name
    if escape is not None and escape != params.escape:
        params = dataclasses.replace(params, escape=escape)  # validates the name
    x0 = R = None
    if dynamics is not None:
        x0 = start_state(dynamics, scenario.start, scenario.start_heading)  # checks the protocol
        params, R = _params_for(dynamics, params)
    check_run(scenario, params, feasibility_tol=feasibility_tol, solver=solver)  # refuse before allocating
    return params, x0, R


def _params_for(model: RobotModel, params: Params) -> tuple[Params, tuple[float, ...]]:
    """The parameters a run of a user's model uses, and its control weight R (see :func:`simulate`)."""
    own = getattr(model, "R", None)
    R = tuple(float(v) for v in (params.R if own is None else own))
    if len(R) != model.m:
        raise ModelError(f"{type(model).__name__} has m = {model.m} inputs and no R of its own; params.R "
                         f"({list(params.R)}) has {len(params.R)} entries: give the model an attribute R with "
                         f"{model.m} positive numbers (the diagonal of the control weight 1/2 u^T R u)")
    if params.escape != "none" and not model.state_is_pose:
        raise ModelError(f"escape {params.escape!r} reads the pose from x[:2] and x[2]; {type(model).__name__} has "
                         f"state_is_pose = False: run it with escape = 'none'")
    if model.m == 2:
        return dataclasses.replace(params, dynamics=None, u_max=model.u_max, R=R), R
    return dataclasses.replace(params, dynamics=None), R


def _record(scenario: Scenario, params: Params, solver: str, model: RobotModel, controller: CLFCBFQP,
            rows: SampledCBF | ExactCBF, run: Trajectory, state: np.ndarray, pose: np.ndarray,
            clearance: np.ndarray, obs_pos: np.ndarray, obs_vel: np.ndarray, own_model: bool = False) -> Record:
    """The :class:`Record` of one run: its arrays shaped, the scenario's description attached.

    ``own_model``: the run used a model given to :func:`simulate` (``dynamics=``); the record's
    ``dynamics`` is then the model's name and ``model`` its description
    (:func:`cbf_lab.dynamics.model_info`, with the R the controller used).

    The loop's outcome goes in; the record judges it against the exact clearance
    (:func:`cbf_lab.verdict.collision`, in ``Record.__post_init__``) and says "collided" when it must.
    """
    n_obs = len(scenario.obstacles)
    V = np.array(run.V).reshape(-1, controller.k)
    return Record(
        scenario=scenario.name, title=scenario.title, dynamics=model.name if own_model else scenario.dynamics,
        params=params,
        solver=solver, t=np.round(np.arange(len(state)) * params.dt, 12), state=state, pose=pose,
        control=np.array(run.controls).reshape(-1, model.m), slack=np.array(run.slacks).reshape(-1, controller.k),
        V_d=V[:, 0], V_theta=V[:, 1] if controller.k > 1 else np.full(V.shape[0], np.nan),
        min_h=np.array(run.min_h, dtype=float).reshape(len(run.min_h), n_obs), clearance=clearance,
        obstacle_position=obs_pos.copy(), obstacle_velocity=obs_vel.copy(),
        step_time=np.array(run.step_time), n_rows=np.array(run.n_rows, dtype=int),
        max_violation=np.array(run.max_violation), goal=scenario.goal.copy(),
        robot_vertices=scenario.robot_vertices.copy(), u_max=model.u_max_array.copy(),
        collision_points=rows.local.copy(), collision_owner=rows.owner.copy(),
        obstacle_names=[o.name for o in scenario.obstacles],
        obstacle_outlines=[o.shape.outline() for o in scenario.obstacles],
        control_names=list(model.control_names), control_units=list(model.control_units),
        outcome=run.outcome, outcome_step=run.outcome_step, message=run.message,
        snapshot_times=list(scenario.snapshot_times), liveness=np.array(run.liveness, dtype=np.int8),
        backup=np.array(run.backup, dtype=np.int8),
        model=model_info(model, controller.P.diagonal()[:model.m]) if own_model else {},
    )


def exact_clearance(robot: Shape, obstacles: list[Shape], pose: np.ndarray, obstacle_position: np.ndarray) -> np.ndarray:
    """Exact clearance between the robot's shape and every obstacle's shape at each recorded state.

    Computed from the shapes themselves (:func:`cbf_lab.geometry.clearance.clearance_track`), not from the
    sampled points, so a robot corner that slips between two samples shows as a negative value.

    Parameters
    ----------
    robot : Shape
        Robot shape in its body frame (the exact polygon).
    obstacles : list of Shape
        Obstacle shapes in their own frames.
    pose : numpy.ndarray
        (K, 3) robot poses (x, y, theta).
    obstacle_position : numpy.ndarray
        (K, n_obs, 2) obstacle reference points.

    Returns
    -------
    numpy.ndarray
        (K, n_obs) clearance in metres, negative where the shapes overlap.
    """
    return clearance_track(robot, obstacles, pose, obstacle_position)  # all steps at once
