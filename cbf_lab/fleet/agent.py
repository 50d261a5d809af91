"""One robot of the fleet: its model, its CLF-CBF-QP (eq. 24) and its rows against the obstacles.

Each robot solves its own QP every step (decentralized) with :class:`cbf_lab.controller.CLFCBFQP`
built by :func:`cbf_lab.simulation.make_controller` from its dynamics' parameter set. Its CBF
rows are those against the scene's obstacles (the single-robot builders: ExactCBF, SampledCBF,
or the disc's obstacle distance) followed by the pairwise rows its mode gives it
(:mod:`cbf_lab.fleet.share`). A QP that has no solution is not hidden: the robot brakes (u = 0)
for that step, and the step is counted in the record (``FleetRecord.infeasible``).
"""

from __future__ import annotations

import numpy as np

from cbf_lab.barriers.cbf import CBFRows, SampledCBF, concatenate
from cbf_lab.barriers.exact_cbf import ExactCBF, discrete_guard_margin, robot_vertex_rows
from cbf_lab.controller import CLFCBFQP
from cbf_lab.dynamics import ROBOT_MODELS, MovingObstacle, RobotModel
from cbf_lab.errors import InfeasibleQPError, SolverError
from cbf_lab.fleet.scene import FleetRobot
from cbf_lab.params import Params
from cbf_lab.simulation import make_controller

__all__ = ["Agent", "robot_model"]


def robot_model(robot: FleetRobot, params: Params) -> RobotModel:
    """The dynamics object of a fleet robot with the bounds of ``params`` (a single integrator keeps its start heading)."""
    cls = ROBOT_MODELS[robot.dynamics]
    if robot.dynamics == "single_integrator":
        return cls(u_max=params.u_max, heading=float(robot.start[2]))
    return cls(u_max=params.u_max)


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

    Attributes
    ----------
    model : RobotModel
    controller : CLFCBFQP
    guard : float
        Metres added to the robot's share of each pairwise row's offset: for a unicycle the
        discrete-time guard of :func:`~cbf_lab.barriers.exact_cbf.discrete_guard_margin`, else 0.
    """

    def __init__(self, robot: FleetRobot, params: Params, rows: str, obstacles: tuple[MovingObstacle, ...],
                 solver: str | None = None) -> None:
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

    def solve(self, x: np.ndarray, goal: np.ndarray, rows: CBFRows, step: int) -> tuple[np.ndarray, bool]:
        """The QP's input, or (zeros, False) when the QP has no solution (the robot brakes).

        Returns
        -------
        u : numpy.ndarray
            (m,) input.
        solved : bool
        """
        try:
            return self.controller.solve(x, goal, rows, step).u, True
        except (InfeasibleQPError, SolverError):
            return np.zeros(self.model.m), False
