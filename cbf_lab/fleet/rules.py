"""Deadlock resolution in a fleet: rules on the goal the CLF sees (never a CBF row).

A symmetric swap through the centre is the classic deadlock of CBF-QPs (Grover, Liu and Sycara,
WAFR 2020): the CLFs pull every robot to the centre and the pairwise rows cancel them. They
resolve it with a right-hand-rule perturbation. Here two rules act on the goal each CLF sees:

1. **right-hand rule, before a deadlock forms** (:func:`right_hand_goals`): a robot with an
   *oncoming* neighbour ahead (disc gap at most :data:`RH_REACH`, within :data:`RH_CONE` of its
   goal direction, and that neighbour's own goal direction pointing back at least
   :data:`RH_ONCOMING` against it) that is still more than :data:`RH_NEAR` from its goal steers
   to its goal direction turned clockwise by :data:`RH_ANGLE`, as far away as the goal. Every
   robot does the same, so the swap becomes a roundabout; a robot that has arrived (or a parked
   one) is not oncoming, so the rule does not make robots circle an arrived neighbour;
2. **stall escape, after one** (:class:`Resolver`): a robot that has come less than
   :data:`STALL_SPEED` x :data:`STALL_TIME` closer to its goal in the last :data:`STALL_TIME` s
   while farther than its arrival tolerance + :data:`STALL_NEAR` from it (stalled, or crawling
   in a knot of robots) steers for :data:`ESCAPE_TIME` s to its goal
   direction turned by a right angle, clockwise first, anticlockwise on its next stall (the
   perturbation of :mod:`cbf_lab.liveness.perturb`, per robot).

Guarantees and limits: only the CLF's goal changes; every CBF row is passed unchanged, so safety
is the mode's (:mod:`cbf_lab.fleet.modes`). Neither rule guarantees arrival (a robot can be
held in a pocket of arrived neighbours or walls); the study measures how often.
"""

from __future__ import annotations

import math

import numpy as np

from cbf_lab.geometry.frames import cos_sin, rotate

__all__ = ["RESOLVERS", "RH_ANGLE", "RH_REACH", "RH_CONE", "RH_NEAR", "RH_ONCOMING", "STALL_SPEED", "STALL_TIME",
           "STALL_NEAR", "ESCAPE_TIME", "right_hand_goals", "Resolver"]

RESOLVERS = ("rhr", "none")
#: Turn of the goal direction, rad (clockwise).
RH_ANGLE = math.pi / 4
#: A neighbour whose disc gap is at most this far counts, metres.
RH_REACH = 5.0
#: ... when it lies within this angle of the goal direction, rad.
RH_CONE = math.radians(60.0)
#: ... and its own goal direction makes at least this angle with ours (oncoming), rad.
RH_ONCOMING = math.radians(60.0)
#: No turn within this distance of the goal, metres (so the rule never keeps a robot from arriving).
RH_NEAR = 1.5
#: A robot whose distance to its goal shrinks slower than this is stalled, m/s.
STALL_SPEED = 0.1
#: ... after this long, s.
STALL_TIME = 2.0
#: ... unless it is within its arrival tolerance plus this of its goal, metres.
STALL_NEAR = 0.2
#: How long a stall escape lasts, s.
ESCAPE_TIME = 2.0


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.hypot(v[:, 0], v[:, 1])
    return v / np.where(n > 0, n, 1.0)[:, None], n


def right_hand_goals(positions: np.ndarray, goals: np.ndarray, i: np.ndarray, j: np.ndarray, gap: np.ndarray,
                     angle: float = RH_ANGLE, reach: float = RH_REACH, cone: float = RH_CONE,
                     near: float = RH_NEAR, oncoming: float = RH_ONCOMING) -> np.ndarray:
    """The goal each robot's CLF sees under the right-hand rule (rule 1 of the module docstring).

    Parameters
    ----------
    positions, goals : numpy.ndarray
        (N, 2) reference points and true goals, metres.
    i, j, gap : numpy.ndarray
        (K,) neighbour pairs and their disc gaps (:func:`cbf_lab.fleet.neighbours.neighbour_pairs`).
    angle, reach, cone, near, oncoming : float
        See the module's constants.

    Returns
    -------
    numpy.ndarray
        (N, 2) goals: the true goal, or for a robot with an oncoming neighbour ahead the point
        ``p + R(-angle) (goal - p)``.
    """
    seen = goals.copy()
    if len(i) == 0:
        return seen
    a = np.concatenate((i, j))
    b = np.concatenate((j, i))
    close = np.concatenate((gap, gap)) <= reach
    d = goals - positions
    unit, dist = _unit(d)
    to_other, _ = _unit(positions[b] - positions[a])
    ahead = (unit[a, 0] * to_other[:, 0] + unit[a, 1] * to_other[:, 1]) >= cos_sin(cone)[0]
    against = (unit[a, 0] * unit[b, 0] + unit[a, 1] * unit[b, 1]) <= cos_sin(oncoming)[0]
    active = close & ahead & against & (dist[a] > near) & (dist[b] > near)
    blocked = np.zeros(len(goals), dtype=bool)
    blocked[a[active]] = True
    if blocked.any():
        c, s = cos_sin(-angle)
        seen[blocked] = positions[blocked] + rotate(d[blocked], c, s)
    return seen


class Resolver:
    """Both rules of the module docstring, with the per-robot state the stall escape needs.

    Parameters
    ----------
    n : int
        Robots.
    dt : float
        Step, s.
    tolerance : numpy.ndarray
        (N,) arrival tolerances, metres.
    rule : {"rhr", "none"}
        "none": the true goals, always.
    """

    def __init__(self, n: int, dt: float, tolerance: np.ndarray, rule: str = "rhr") -> None:
        self.rule = rule
        self.dt = dt
        self.tolerance = np.asarray(tolerance, dtype=float)
        self.until = np.full(n, -1)                  # last step of the current escape
        self.side = np.ones(n)                       # +1 clockwise, -1 anticlockwise
        self.stall_steps = max(1, int(round(STALL_TIME / dt)))
        self.escape_steps = max(1, int(round(ESCAPE_TIME / dt)))
        self.history = np.full((self.stall_steps + 1, n), np.nan)   # distance to the goal, the last steps
        self.escapes = 0

    def goals(self, k: int, positions: np.ndarray, velocities: np.ndarray, goals: np.ndarray, i: np.ndarray,
              j: np.ndarray, gap: np.ndarray) -> np.ndarray:
        """(N, 2) the goals the CLFs see at step k (see the module docstring)."""
        if self.rule == "none":
            return goals
        seen = right_hand_goals(positions, goals, i, j, gap)
        d = goals - positions
        dist = np.hypot(d[:, 0], d[:, 1])
        self.history = np.roll(self.history, -1, axis=0)
        self.history[-1] = dist
        progress = self.history[0] - dist                        # NaN during the first STALL_TIME
        far = dist > self.tolerance + STALL_NEAR
        start = far & (progress < STALL_SPEED * STALL_TIME) & (k > self.until + self.stall_steps)
        if start.any():
            again = start & (k - self.until <= self.escape_steps + 2 * self.stall_steps) & (self.until >= 0)
            self.side[again] = -self.side[again]
            self.until[start] = k + self.escape_steps
            self.escapes += int(start.sum())
        on = k <= self.until
        for sign in (1.0, -1.0):
            turn = on & (self.side == sign)
            if turn.any():
                c, s = cos_sin(-sign * math.pi / 2)
                seen[turn] = positions[turn] + rotate(d[turn], c, s)
        return seen
