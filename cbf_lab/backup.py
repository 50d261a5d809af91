"""A verified backup input for a step whose CLF-CBF-QP has no solution (``params.backup``).

When :meth:`cbf_lab.controller.CLFCBFQP.solve` raises
:class:`~cbf_lab.errors.InfeasibleQPError` (no input in the box honours every CBF row: the L
sweeps a corner into an obstacle while it turns, or an obstacle closes in faster than the robot
can evade), the paper's loop stops ("infeasible"). With ``params.backup = "brake_turn"`` the loop
asks :meth:`Backup.fallback` instead, in the spirit of the backup-set methods (Gurriet et al.
2020, Chen et al. 2021 "backup CBFs") and of gatekeeper (Agrawal & Panagou 2023):

1. a small finite set of backup policies, each a constant input held over the horizon
   :data:`HORIZON` (1.5 s): every point of the grid ``{-1, 0, +1}^m * u_max`` of the input box.
   For the unicycle (v, omega) that is brake (0, 0), turn on the spot (0, +-w_max), and forward
   or reverse at +-v_max with omega in {-w_max, 0, +w_max}; for the single integrator, standing
   still and the eight compass directions at full speed;
2. each rolled out with the model's own step (:meth:`~cbf_lab.dynamics.RobotModel.step`, the
   loop's dt and integrator, so the rollout's states are the states the loop would record),
   with :data:`SUBSAMPLES` sub-samples inside every step (the same step over a fraction of dt);
3. scored by the exact whole-body clearance (:func:`cbf_lab.geometry.clearance.clearance_track`:
   the robot's polygon against every obstacle's shape) at every sample, the obstacles at their
   predicted positions ``p_i(t_k) + v_i(t_k) tau`` (eq. 3: straight lines at the known velocity);
4. a policy is *verified* when its smallest clearance over the rollout is >= 0. Of the verified
   ones the loop applies, for this step only, the input of the one with the largest smallest
   clearance; policies within :data:`TIE_TOL` of it are ranked by their largest CBF-row violation
   (the one closest to what the QP asked for).

Gatekeeper's commitment: the verified rollout is kept. At the next step, if the QP is again
infeasible and no new rollout verifies, the loop keeps following the committed one (its input,
still within its verified horizon); a step whose QP solves drops the commitment (the state
leaves the committed path). When neither a new nor a committed rollout exists, the loop ends
"infeasible" exactly as without a backup.

Nothing is hidden and no CBF row is changed: the QP is solved with all its rows every step, the
backup only replaces the input of a step whose QP had no solution, and ``Record.backup`` says
which steps (0 the QP's input, 1 a newly verified backup, 2 the committed one followed). Such a
step's ``max_violation`` is the largest CBF-row violation of the input applied (m/s) and its
slacks are the CLF slacks that input needs. The verdict stays :func:`cbf_lab.verdict.collision`'s.

What it guarantees
------------------
* Static obstacles: a verified rollout keeps the exact clearance >= 0 at every sample of the
  next :data:`HORIZON` seconds if the policy is followed; braking keeps the body where it is, so
  a robot that is clear at t_k (clearance > 0; a touch counts as not verified) always has a
  verified policy (braking, for the unicycle and the single integrator), so with static
  obstacles only the run never ends "infeasible" while it is clear.
* Obstacles moving in straight lines at known constant velocity (eq. 3): clearance >= 0 at the
  samples of the rollout horizon only, and only if the prediction holds (an obstacle that turns,
  speeds up or stops is not foreseen). Clearance at the recorded states of a committed rollout is
  guaranteed up to its horizon; after it, nothing is.
* Between samples (``dt / SUBSAMPLES`` = 25 ms apart at dt = 0.1 s) nothing is checked: a
  corner moving at most ``v_max + w_max * reach`` can dip by that speed times the spacing.
* Not recursive feasibility: a verified rollout says nothing about whether a verified one exists
  at the end of its horizon (a fast obstacle may corner the robot later), nor that the QP becomes
  feasible again. Only the commitment above carries a guarantee across steps, and only to the
  committed horizon.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.controller import CLFCBFQP, QPSolution
from cbf_lab.dynamics import RobotModel
from cbf_lab.geometry.clearance import clearance_track
from cbf_lab.geometry.shapes import Shape

__all__ = ["HORIZON", "SUBSAMPLES", "TIE_TOL", "BACKUP_CODES", "Backup", "BackupChoice", "policies", "make_backup"]

#: Seconds each backup policy is rolled out (and a committed rollout stays valid).
HORIZON = 1.5
#: Clearance samples per control step of a rollout (the step's end state is one of them).
SUBSAMPLES = 4
#: Metres within which two rollouts' smallest clearances count as a tie (then the smaller
#: CBF-row violation wins).
TIE_TOL = 1e-3
#: ``Record.backup`` codes: what the input of each step was.
BACKUP_CODES = {0: "the QP's solution", 1: "QP infeasible: a newly verified backup policy",
                2: "QP infeasible: the committed backup rollout followed"}


def policies(u_max: np.ndarray) -> np.ndarray:
    """The backup policies of an input box: every point of ``{-1, 0, +1}^m * u_max``.

    Parameters
    ----------
    u_max : numpy.ndarray
        (m,) symmetric input bounds.

    Returns
    -------
    numpy.ndarray
        (3^m, m) constant inputs, the zero input first. For m > 4, only zero and +-u_max along
        each axis (2 m + 1 rows).
    """
    u_max = np.asarray(u_max, dtype=float)
    m = u_max.shape[0]
    if m > 4:
        axes = np.vstack([np.zeros(m), np.diag(u_max), -np.diag(u_max)])
        return axes
    grid = np.array(sorted(itertools.product((0.0, 1.0, -1.0), repeat=m), key=lambda g: sum(map(abs, g))))
    return grid * u_max


@dataclass(frozen=True)
class BackupChoice:
    """The input a backup step applies.

    Attributes
    ----------
    u : numpy.ndarray
        (m,) input.
    code : int
        1 (newly verified) or 2 (the committed rollout), see :data:`BACKUP_CODES`.
    min_clearance : float
        Smallest exact clearance of the rollout it belongs to (from this step on), metres.
    violation : float
        Largest CBF-row violation of ``u`` at this step, m/s (> 0: the QP was infeasible).
    """

    u: np.ndarray
    code: int
    min_clearance: float
    violation: float


class Backup:
    """Backup policies rolled out and verified by the exact clearance (see the module docstring).

    Parameters
    ----------
    model : RobotModel
    robot : Shape
        The robot's exact polygon in its body frame.
    obstacles : list of Shape
        Obstacle shapes in their own frames.
    obstacle_position, obstacle_velocity : numpy.ndarray
        (n_steps + 1, n_obs, 2) obstacle tracks at t_k, metres and m/s (only the row of the
        current step is read: the prediction is made from it).
    dt : float
        Control step, s.
    integrator : str
        The loop's integrator (:meth:`RobotModel.step`).
    alpha : float
        The CBF gain of the QP, 1/s (for the CBF-row violation of a policy).
    horizon : float
        Rollout horizon, s.
    subsamples : int
        Clearance samples per step.
    """

    def __init__(self, model: RobotModel, robot: Shape, obstacles: list[Shape], obstacle_position: np.ndarray,
                 obstacle_velocity: np.ndarray, dt: float, integrator: str, alpha: float,
                 horizon: float = HORIZON, subsamples: int = SUBSAMPLES) -> None:
        self.model, self.robot, self.obstacles = model, robot, list(obstacles)
        self.obstacle_position, self.obstacle_velocity = obstacle_position, obstacle_velocity
        self.dt, self.integrator, self.alpha = float(dt), integrator, float(alpha)
        self.n_steps = max(1, int(round(horizon / dt)))
        self.subsamples = int(subsamples)
        self.u = policies(model.u_max_array)
        # (u, last step applied, brake from, valid to, clearance)
        self._committed: tuple[np.ndarray, int, int, int, float] | None = None
        self._warm_up()

    def _warm_up(self) -> None:
        """Load, before the loop's clock runs, what the first infeasible step needs: scipy's LP (the
        controller's :func:`~cbf_lab.controller.phase1_margin` tells infeasible from failed with it)
        and shapely (the exact clearance of touching shapes). An import is not part of a step."""
        from cbf_lab.controller import phase1_margin

        phase1_margin(np.ones((1, self.model.m)), np.zeros(1), self.model.u_min_array, self.model.u_max_array)
        from cbf_lab.geometry.clearance import shapely

        shapely.Point  # noqa: B018  (the lazy module runs on first attribute access)

    # ------------------------------------------------------------------ rollouts
    def rollout(self, x: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """States of every policy at every sample of the horizon.

        Parameters
        ----------
        x : numpy.ndarray
            (n,) state at t_k.
        u : numpy.ndarray or None
            (P, m) constant inputs to roll out; None: the policies (``self.u``).

        Returns
        -------
        numpy.ndarray
            (P, S, n) states, P policies, S = steps * subsamples samples at tau = j dt / subsamples,
            j = 1..S; sample ``i * subsamples - 1`` is the state after step i, as the loop records it.
        """
        model, dt, integ, sub = self.model, self.dt, self.integrator, self.subsamples
        inputs = self.u if u is None else u
        out = np.empty((inputs.shape[0], self.n_steps * sub, x.shape[0]))
        for p, u in enumerate(inputs):
            s = x
            for i in range(self.n_steps):
                for j in range(1, sub):
                    out[p, i * sub + j - 1] = model.step(s, u, dt * j / sub, integ)
                s = model.step(s, u, dt, integ)
                out[p, i * sub + sub - 1] = s
        return out

    def clearances(self, k: int, x: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """Smallest exact clearance of each policy's rollout from step k, metres.

        Parameters
        ----------
        k : int
            Step (the obstacles are predicted from their position and velocity at t_k).
        x : numpy.ndarray
            (n,) state at t_k.
        u : numpy.ndarray or None
            (P, m) constant inputs to roll out; None: the policies (``self.u``).

        Returns
        -------
        numpy.ndarray
            (P,) smallest clearance over every sample and obstacle (inf without obstacles); -inf
            for a rollout in which the robot touches or overlaps a polygonal obstacle (not measured).
        """
        return self.track_clearances(k, self.rollout(x, u))

    def track_clearances(self, k: int, states: np.ndarray) -> np.ndarray:
        """Smallest exact clearance of each rollout of states, from step k, metres.

        Parameters
        ----------
        k : int
            Step (the obstacles are predicted from their position and velocity at t_k).
        states : numpy.ndarray
            (P, S, n) states at the samples of :meth:`rollout` (tau = j dt / subsamples, j = 1..S).

        Returns
        -------
        numpy.ndarray
            (P,) as :meth:`clearances`.
        """
        P, S, n = states.shape
        if not self.obstacles:
            return np.full(P, np.inf)
        tau = self.dt / self.subsamples * np.arange(1, S + 1)  # (S,)
        predicted = self.obstacle_position[k][None] + tau[:, None, None] * self.obstacle_velocity[k][None]  # (S, o, 2)
        pose = self.model.poses(states.reshape(P * S, n))
        c = clearance_track(self.robot, self.obstacles, pose, np.tile(predicted, (P, 1, 1)), measure_overlap=False)
        return c.reshape(P, S, -1).min(axis=(1, 2))

    def violation(self, rows: CBFRows, u: np.ndarray) -> np.ndarray:
        """Largest CBF-row violation of each input, m/s: ``max_i max(0, -(L_g h_i u + L_f h_i + dh_i/dt + alpha h_i))``.

        Parameters
        ----------
        rows : CBFRows
            The rows of the QP at this step.
        u : numpy.ndarray
            (P, m) inputs.

        Returns
        -------
        numpy.ndarray
            (P,) violation, 0 where every row holds.
        """
        if len(rows) == 0:
            return np.zeros(u.shape[0])
        slack = u @ rows.Lgh.T + (rows.Lfh + rows.dh_dt + self.alpha * rows.h)[None]  # (P, N), >= 0 where held
        return np.maximum(0.0, -slack.min(axis=1))

    # ------------------------------------------------------------------ the loop's call
    def choose(self, k: int, x: np.ndarray, rows: CBFRows, u: np.ndarray | None = None,
               switch: Sequence[int] = (), keep: Callable[[np.ndarray], bool] | None = None) -> BackupChoice | None:
        """The backup input of step k, or None when no rollout, new or committed, is verified.

        Parameters
        ----------
        k : int
            Step whose QP is infeasible.
        x : numpy.ndarray
            (n,) state at t_k.
        rows : CBFRows
            The QP's CBF rows at this step (unchanged; only for ranking and the recorded violation).
        u : numpy.ndarray or None
            (P, m) constant inputs to choose from; None: the policies (``self.u``).
        switch : sequence of int
            Besides holding each input to the horizon, also hold it j steps and brake after, for each
            j here (j < the horizon's steps); a committed rollout brakes from its switch step on.
        keep : callable or None
            ``keep(u) -> bool``: whether the committed input may still be followed at this step
            (None: always, within its horizon).

        Returns
        -------
        BackupChoice or None
        """
        U = self.u if u is None else u
        P, H, sub = U.shape[0], self.n_steps, self.subsamples
        states = self.rollout(x, U)  # (P, S, n)
        steps = [j for j in switch if j < H]
        held = [states]
        for j in steps:  # braking freezes the state: every sample after step j is the state after step j
            s = states.copy()
            s[:, j * sub:] = states[:, j * sub - 1:j * sub]
            held.append(s)
        clear = self.track_clearances(k, np.concatenate(held) if steps else states)  # (P (1 + J),)
        ok = np.flatnonzero(clear >= 0.0)
        if ok.size:
            viol = self.violation(rows, U[ok % P])
            best = float(clear[ok].max())
            tied = np.flatnonzero(clear[ok] >= best - TIE_TOL)
            t = int(tied[np.argmin(viol[tied])])
            pick = int(ok[t])
            stop = H if pick < P else steps[pick // P - 1]
            self._committed = (U[pick % P], k, k + stop, k + H, float(clear[pick]))
            return BackupChoice(U[pick % P].copy(), 1, float(clear[pick]), float(viol[t]))
        c = self._committed
        self._committed = None
        if c is not None and c[1] == k - 1 and k < c[3]:  # followed without a break, still within its horizon
            v = c[0] if k < c[2] else np.zeros_like(c[0])
            if keep is None or keep(v):
                self._committed = (c[0], k, c[2], c[3], c[4])
                return BackupChoice(v.copy(), 2, c[4], float(self.violation(rows, v[None])[0]))
        return None

    def solution(self, choice: BackupChoice, controller: CLFCBFQP, x: np.ndarray, goal: np.ndarray) -> QPSolution:
        """The step's record entries for a backup input: u, the CLF slacks u needs, V and the violation.

        Parameters
        ----------
        choice : BackupChoice
        controller : CLFCBFQP
            For the CLF rows (24b)-(24c) at x.
        x : numpy.ndarray
            (n,) state.
        goal : numpy.ndarray
            The goal the CLF rows saw this step.

        Returns
        -------
        QPSolution
            ``delta`` (k,): ``max(0, L_g V_i u - b_i)`` of each CLF row (0 for a dropped row);
            ``max_violation``: the input's largest CBF-row violation, m/s.
        """
        G, b, V = controller.clf_rows(x, goal)
        m = self.model.m
        need = np.maximum(0.0, G[:, :m] @ choice.u - b)
        delta = np.zeros(V.shape[0])
        for r in range(G.shape[0]):  # each CLF row has its slack's -1 in one column
            delta[int(np.flatnonzero(G[r, m:])[0])] = need[r]
        return QPSolution(choice.u, delta, V, choice.violation)

    def solved(self) -> None:
        """The QP of this step solved: drop the commitment (the state leaves the committed path)."""
        self._committed = None


def make_backup(name: str, model: RobotModel, robot: Shape, obstacles: list[Shape], obstacle_position: np.ndarray,
                obstacle_velocity: np.ndarray, dt: float, integrator: str, alpha: float) -> Backup | None:
    """The backup of ``params.backup``: None for "none", else a :class:`Backup` (see its parameters)."""
    if name == "none":
        return None
    if name != "brake_turn":
        raise ValueError(f"unknown backup {name!r}; use 'none' or 'brake_turn'")
    return Backup(model, robot, obstacles, obstacle_position, obstacle_velocity, dt, integrator, alpha)
