"""The escape interface: what the closed loop asks an escape method each step.

An escape never touches a CBF row. Each step, before the QP of eq. (24) is solved, the loop
asks :meth:`Escape.goal` which goal the CLF rows (24b)-(24c) should see; the CBF rows (24d)
are passed unchanged, so every safety property of the CBF (and of the discrete-time guard)
holds for every escape exactly as without one. Only liveness changes.

:class:`EscapeContext` is what an escape may know about the run: the robot's shape, the
obstacles' shapes and tracks, the true goal and the parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.dynamics import RobotModel
from cbf_lab.geometry.shapes import Shape

CARROT = 4.0

__all__ = ["EscapeContext", "Escape", "NoEscape", "CARROT"]

#: Largest distance of a virtual goal from the robot, m. The CLF row (24b) asks for a decrease
#: gamma_d V_d, so a virtual goal D metres away drives the robot at about gamma_d D / 2 m/s: a
#: virtual goal as far as the true one (up to this cap) keeps the robot's speed.


@dataclass(frozen=True)
class EscapeContext:
    """What an escape may read about the run.

    Attributes
    ----------
    model : RobotModel
    robot : Shape
        The robot's exact polygon in its body frame.
    obstacles : list of Shape
        Obstacle shapes in their own frames.
    obstacle_position : numpy.ndarray
        (n_steps + 1, n_obs, 2) obstacle reference points over the horizon, m (eq. 3).
    goal : numpy.ndarray
        (3,) the true goal (x, y, heading).
    start_heading : float
        The robot's fixed heading when the state has none (single integrator), rad.
    dt : float
        Step, s.
    """

    model: RobotModel
    robot: Shape
    obstacles: list
    obstacle_position: np.ndarray
    goal: np.ndarray
    start_heading: float
    dt: float

    def heading(self, x: np.ndarray) -> float:
        """The robot's heading at state x (the fixed start heading for a state without one), rad."""
        return float(x[2]) if x.shape[0] >= 3 else self.start_heading

    def carrot(self, x: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """A virtual goal along ``direction`` from the robot, as far as the true goal (at most :data:`CARROT`).

        Parameters
        ----------
        x : numpy.ndarray
            (n,) state.
        direction : numpy.ndarray
            (2,) direction (any length > 0).

        Returns
        -------
        numpy.ndarray
            The goal (x, y[, heading]) for the CLF rows.
        """
        p = np.asarray(x[:2], dtype=float)
        reach = min(float(np.hypot(*(self.goal[:2] - p))), CARROT)
        d = np.asarray(direction, dtype=float)
        target = p + reach * d / float(np.hypot(d[0], d[1]))
        return np.concatenate((target, self.goal[2:]))

    def obstacles_at(self, k: int) -> list[Shape]:
        """The obstacles placed in the world at step k."""
        pos = self.obstacle_position[min(k, self.obstacle_position.shape[0] - 1)]
        return [s.transformed(pos[i], 0.0) for i, s in enumerate(self.obstacles)]


class Escape:
    """Base class: the CLF sees the true goal (no escape).

    Subclasses override :meth:`goal`. They keep their own state between steps; one instance
    serves one run (the loop builds a fresh one per :func:`~cbf_lab.simulation.simulate`).
    """

    name = "none"

    def __init__(self, context: EscapeContext) -> None:
        self.context = context

    def goal(self, k: int, x: np.ndarray, rows: CBFRows, deadlocked: bool) -> np.ndarray:
        """The goal the CLF rows see at step k.

        Parameters
        ----------
        k : int
            Step.
        x : numpy.ndarray
            (n,) state.
        rows : CBFRows
            The CBF rows of this step (read only; they go to the QP unchanged).
        deadlocked : bool
            Whether the detector classified the previous step as deadlocked.

        Returns
        -------
        numpy.ndarray
            (3,) goal (x, y, heading).
        """
        return self.context.goal


class NoEscape(Escape):
    """No escape: the paper's controller. Guarantees nothing about liveness."""
