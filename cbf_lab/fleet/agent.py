"""One robot of the fleet: its model, its CLF-CBF-QP (eq. 24) and its rows against the obstacles.

Each robot solves its own QP every step (decentralized) with :class:`cbf_lab.controller.CLFCBFQP`
built by :func:`cbf_lab.simulation.make_controller` from its dynamics' parameter set. Its CBF
rows are those against the scene's obstacles (the single-robot builders: ExactCBF, SampledCBF,
or the disc's obstacle distance) followed by the pairwise rows its mode gives it
(:mod:`cbf_lab.fleet.share`). A QP that has no solution is not hidden: the step is counted in the
record (``FleetRecord.infeasible``: 1 the robot braked, 2 it applied a verified backup input).

The fallback of an infeasible step (``fallback="backup"``: what :func:`~cbf_lab.fleet.simulate_fleet`
gives the reciprocal modes in a scene with obstacles) is :meth:`Agent.fallback`: each backup policy
of :mod:`cbf_lab.backup` (a constant input at a corner, an edge midpoint or the centre of the input
box, held for 1.5 s, or held for 1, 2, 3, 5 or 8 steps and then braking to the end of the 1.5 s:
:data:`SWITCH_STEPS`) scaled down to the largest fraction of itself that is no worse than
braking on the robot's pairwise rows (:func:`pair_scale`; so its reciprocal half of every pair
holds as braking would hold it), kept when its rollout is verified by the exact clearance against
the obstacles at their predicted positions (eq. 3); of these the one with the largest smallest
clearance, ties by the smallest CBF-row violation. With none verified, the robot keeps following
the rollout it committed to at the previous step (gatekeeper's commitment, as :mod:`cbf_lab.backup`),
within that rollout's verified horizon and while its input is still no worse than braking on the
pairwise rows; a step whose QP solves drops the commitment. Otherwise, or with ``fallback="brake"``,
the robot brakes (u = 0). Why: braking meets every reciprocal half but not a row against a *moving* obstacle; a
unicycle hit side-on (an obstacle's corner beside the middle of its long side, where v does not
move the side and omega barely does: L_g h ~ (0, small)) can have no input that meets the row, and braking lets the
obstacle drive into it. What it guarantees, and what not, is :mod:`cbf_lab.backup`'s (clearance at
the rollout's samples, for obstacles that keep their velocity, up to the committed horizon;
nothing about other robots beyond the pairwise rows at each step, no recursive feasibility).
"""

from __future__ import annotations

import numpy as np

from cbf_lab.backup import Backup
from cbf_lab.barriers.cbf import CBFRows, SampledCBF, concatenate
from cbf_lab.barriers.exact_cbf import ExactCBF, discrete_guard_margin, robot_vertex_rows
from cbf_lab.controller import CLFCBFQP
from cbf_lab.dynamics import ROBOT_MODELS, MovingObstacle, RobotModel
from cbf_lab.errors import InfeasibleQPError, SolverError
from cbf_lab.fleet.scene import FleetRobot
from cbf_lab.params import Params
from cbf_lab.simulation import make_controller

__all__ = ["Agent", "robot_model", "pair_scale", "FALLBACKS", "SWITCH_STEPS"]

#: What a robot does at a step whose QP has no solution (see the module docstring).
FALLBACKS = ("backup", "brake")
#: Steps after which a backup policy may brake within its horizon (besides holding its input to the end).
SWITCH_STEPS = (1, 2, 3, 5, 8)


def robot_model(robot: FleetRobot, params: Params) -> RobotModel:
    """The dynamics object of a fleet robot with the bounds of ``params`` (a single integrator keeps its start heading)."""
    cls = ROBOT_MODELS[robot.dynamics]
    if robot.dynamics == "single_integrator":
        return cls(u_max=params.u_max, heading=float(robot.start[2]))
    return cls(u_max=params.u_max)


def pair_scale(rows: CBFRows, n_obs: int, U: np.ndarray, alpha: float) -> np.ndarray:
    """The largest fraction s in [0, 1] of each input that is no worse than braking on the pairwise rows.

    A pairwise row (``rows.obstacle >= n_obs``) holds for u when c + L_g h u >= 0, with
    c = L_f h + dh/dt + alpha h. Its violation max(0, -(c + s L_g h u)) is convex in s, so the
    fractions s whose largest pairwise violation is at most braking's (s = 0), V_0 = max(0, -min c),
    are an interval [0, s_max]: s_max = min over the rows with L_g h u < 0 of (c + V_0) / -(L_g h u).
    In the reciprocal modes V_0 = 0 while every pair's h >= 0, so s u meets the robot's half of every
    pairwise row, as braking does.

    Parameters
    ----------
    rows : CBFRows
        The QP's rows (obstacle rows first, then the pairwise rows).
    n_obs : int
        Number of obstacles (the pairwise rows have ``obstacle >= n_obs``).
    U : numpy.ndarray
        (P, m) inputs.
    alpha : float
        Class-K gain of the rows, 1/s.

    Returns
    -------
    numpy.ndarray
        (P,) s_max, in [0, 1].
    """
    pair = rows.obstacle >= n_obs
    if not pair.any():
        return np.ones(U.shape[0])
    c = rows.Lfh[pair] + rows.dh_dt[pair] + alpha * rows.h[pair]  # (R,)
    v0 = max(0.0, -float(c.min()))
    rate = U @ rows.Lgh[pair].T  # (P, R)
    with np.errstate(divide="ignore", invalid="ignore"):
        limit = np.where(rate < 0.0, (c + v0)[None] / -rate, np.inf)
    return np.clip(limit.min(axis=1), 0.0, 1.0)


class Agent:
    """A robot's controller and obstacle rows.

    Parameters
    ----------
    robot : FleetRobot
    params : Params
        The parameter set of its dynamics.
    rows : {"exact", "sampled", "disc"}
        The mode's kind of rows (also against obstacles).
    obstacles : sequence of MovingObstacle
    solver : str or None
        QP backend (None: the parameter set's).
    tracks : tuple of numpy.ndarray or None
        The obstacles' (n_steps + 1, n_obs, 2) positions (m) and velocities (m/s) at every t_k, for
        the backup's prediction; None: no backup (the robot brakes when its QP has no solution).
    fallback : {"backup", "brake"}
        See the module docstring; "backup" needs ``tracks`` and obstacles.

    Attributes
    ----------
    model : RobotModel
    controller : CLFCBFQP
    guard : float
        Metres added to the robot's share of each pairwise row's offset: for a unicycle the
        discrete-time guard of :func:`~cbf_lab.barriers.exact_cbf.discrete_guard_margin`, else 0.
    backup : Backup or None
        The backup policies of an infeasible step (None: the robot brakes).
    """

    def __init__(self, robot: FleetRobot, params: Params, rows: str, obstacles: tuple[MovingObstacle, ...],
                 solver: str | None = None, tracks: tuple[np.ndarray, np.ndarray] | None = None,
                 fallback: str = "backup") -> None:
        self.robot = robot
        self.params = params
        self.model = robot_model(robot, params)
        self.controller: CLFCBFQP = make_controller(self.model, params, solver)
        self.n_obs = len(obstacles)
        self.kind = rows
        shapes = [o.shape for o in obstacles]
        self.shapes = shapes
        body = robot.body.shape()
        self.guard = discrete_guard_margin(self.model, robot.body.polygon(), params.dt, params.alpha) \
            if rows != "disc" else 0.0
        self.builder = None
        if shapes and rows == "exact":
            self.builder = ExactCBF(self.model, body, shapes, margin=params.margin, include_dh_dt=params.dh_dt,
                                    discrete_guard=params.discrete_guard + self.guard)
        elif shapes and rows == "sampled":
            self.builder = SampledCBF(self.model, body, shapes, M=params.M, sampling=params.sampling,
                                      exact_circles=params.exact_circles, margin=params.margin,
                                      include_dh_dt=params.dh_dt, spacing=params.spacing)
        self._origin = np.zeros((1, 2))
        self.backup: Backup | None = None
        if fallback == "backup" and shapes and tracks is not None:
            self.backup = Backup(self.model, robot.body.polygon(), shapes, tracks[0], tracks[1], params.dt,
                                 params.integrator, params.alpha)

    def state(self, pose: np.ndarray) -> np.ndarray:
        """(n,) the model's state at a pose (x, y, theta)."""
        return pose[:2].copy() if self.model.n == 2 else pose.copy()

    def obstacle_rows(self, x: np.ndarray, positions: np.ndarray, velocities: np.ndarray) -> CBFRows | None:
        """The rows against every obstacle at one instant (None without obstacles).

        Parameters
        ----------
        x : numpy.ndarray
            (n,) state.
        positions, velocities : numpy.ndarray
            (n_obs, 2) obstacle reference points (m) and velocities (m/s).
        """
        if not self.n_obs:
            return None
        if self.builder is not None:
            return self.builder.rows(x, positions, velocities)
        r = self.robot.body.radius
        return concatenate([robot_vertex_rows(self.model, x, self._origin, shape, positions[i], velocities[i], i,
                                              offset=r + self.params.margin, include_dh_dt=self.params.dh_dt)
                            for i, shape in enumerate(self.shapes)])

    def solve(self, x: np.ndarray, goal: np.ndarray, rows: CBFRows, step: int) -> tuple[np.ndarray, int]:
        """The QP's input, or the fallback's when the QP has no solution.

        Returns
        -------
        u : numpy.ndarray
            (m,) input.
        code : int
            0 the QP's solution; 1 no solution, the robot brakes (u = 0); 2 no solution, a
            verified backup input (:meth:`fallback`).
        """
        try:
            u = self.controller.solve(x, goal, rows, step).u
            if self.backup is not None:
                self.backup.solved()  # the state leaves a committed backup path
            return u, 0
        except (InfeasibleQPError, SolverError) as exc:
            u = self.fallback(step, x, rows) if isinstance(exc, InfeasibleQPError) else None
            return (np.zeros(self.model.m), 1) if u is None else (u, 2)

    def fallback(self, step: int, x: np.ndarray, rows: CBFRows) -> np.ndarray | None:
        """The verified backup input of an infeasible step, or None (brake); see the module docstring.

        Parameters
        ----------
        step : int
            Step k (the obstacles are predicted from t_k).
        x : numpy.ndarray
            (n,) state.
        rows : CBFRows
            The QP's rows: the obstacle rows (obstacle index < n_obs), then the pairwise rows.

        Returns
        -------
        numpy.ndarray or None
            (m,) input, or None when no policy is verified (or there is no backup).
        """
        b = self.backup
        if b is None:
            return None
        U = b.u * pair_scale(rows, self.n_obs, b.u, b.alpha)[:, None]  # (P, m), the zero input first
        choice = b.choose(step, x, rows, U, SWITCH_STEPS,
                          keep=lambda u: bool(pair_scale(rows, self.n_obs, u[None], b.alpha)[0] >= 1.0))
        return None if choice is None else choice.u
