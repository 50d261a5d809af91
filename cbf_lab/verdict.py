"""The collision verdict: one test, one tolerance, used by every part of cbf_lab.

A run *collided* when its exact whole-body clearance (``Record.clearance``, the distance
between the robot's polygon and each obstacle's shape computed by
:mod:`cbf_lab.geometry.clearance`, independently of the CBF) goes below
``-COLLISION_TOL`` at any recorded state. A touch within the tolerance (a clearance between
``-COLLISION_TOL`` and 0, rounding noise of a robot sliding along an obstacle) is not a
collision.

Everything that states whether a run collided reads :func:`collision` (or the ``outcome``
of a :class:`~cbf_lab.record.Record`, which is set from it): the record itself, its
``summary()`` and ``repr``, the figure titles, the CLI's exit status 6 and its message, the
report's verdicts, the sampling study, the liveness bake-off and the course widgets. Depth
statistics at other thresholds (the studies' "below -1 mm") are *depths*, not verdicts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["COLLISION_TOL", "VERDICT_VERSION", "Collision", "collision", "collided", "depth_text", "row_outcome"]

#: Metres. A run collided when its exact clearance goes below ``-COLLISION_TOL``. Far above the
#: rounding of the clearance (about 1e-12 m: a 200-step closed loop ends a few 1e-12 m apart
#: across CPUs, CONVENTIONS.md) and far below any overlap that matters (1 micrometre).
COLLISION_TOL = 1e-6

#: Stored in a saved record's meta (``collision_tolerance``) with the tolerance: a file that
#: holds it must agree with the verdict recomputed from its arrays (``Record.load``).
VERDICT_VERSION = 1


def collided(min_clearance: float | np.ndarray) -> bool | np.ndarray:
    """Whether a smallest exact clearance is a collision: ``min_clearance < -COLLISION_TOL``.

    For result rows that keep only the smallest clearance of a run (the studies).

    Parameters
    ----------
    min_clearance : float or numpy.ndarray
        Metres, any shape. NaN is not a collision (a NaN run is "invalid", said elsewhere).

    Returns
    -------
    bool or numpy.ndarray of bool
        Of the shape of ``min_clearance``.
    """
    result = np.asarray(min_clearance, dtype=float) < -COLLISION_TOL
    return bool(result) if result.ndim == 0 else result


def row_outcome(outcome: str, min_clearance: float) -> str:
    """The verdict of a result row that stores only a run's outcome and smallest clearance.

    For the study and bake-off files written before the verdict (their "arrived" may hide a
    collision): "collided" when :func:`collided` says so, else ``outcome`` unchanged.
    """
    return "collided" if collided(min_clearance) else outcome


def depth_text(clearance: float) -> str:
    """A (negative) clearance in metres as text: 3 decimals (a millimetre), or 1e notation below 1 mm.

    So that an overlap of a few micrometres does not print as ``-0.000 m``.
    """
    c = float(clearance)
    if math.isfinite(c) and 0 < abs(c) < 5e-4:
        return f"{c:.1e} m"
    return f"{c:.3f} m"


@dataclass(frozen=True)
class Collision:
    """Where and how deep a run's body went into an obstacle.

    Attributes
    ----------
    step : int
        First recorded state k (t = k dt) whose exact clearance is below ``-COLLISION_TOL``.
    obstacle : int
        Index of the obstacle the robot overlaps at ``step`` (the deepest there).
    depth : float
        Deepest overlap over the whole run, metres (> COLLISION_TOL; ``-min(clearance)``).
    deepest_step : int
        Recorded state of the deepest overlap.
    deepest_obstacle : int
        Obstacle of the deepest overlap.
    obstacle_name, deepest_name : str
        The two obstacles' names ("obstacle i" when no names were given).
    time, deepest_time : float
        Times of ``step`` and ``deepest_step``, s (NaN when no times were given).
    """

    step: int
    obstacle: int
    depth: float
    deepest_step: int
    deepest_obstacle: int
    obstacle_name: str
    deepest_name: str
    time: float
    deepest_time: float

    @property
    def message(self) -> str:
        """One sentence, e.g. ``"collided with rectangle at step 23 (t = 2.3 s): exact clearance
        < -1e-06 m; deepest -1.104 m, with rectangle at step 41 (t = 4.1 s)"``."""
        return (f"collided with {self.obstacle_name} at step {self.step}{_at(self.time)}: exact clearance "
                f"< -{COLLISION_TOL:g} m; deepest {depth_text(-self.depth)}, with {self.deepest_name} "
                f"at step {self.deepest_step}{_at(self.deepest_time)}")


def _at(t: float) -> str:
    return "" if math.isnan(t) else f" (t = {t:.1f} s)"


def collision(source: Any, t: np.ndarray | None = None, names: Sequence[str] | None = None) -> Collision | None:
    """The collision verdict of a run: where its exact clearance first goes below ``-COLLISION_TOL``.

    Computed once per run from the whole clearance array (vectorised: one comparison, one
    ``argmax`` and one ``argmin``).

    Parameters
    ----------
    source : Record or numpy.ndarray
        A :class:`~cbf_lab.record.Record` (its ``clearance``, ``t`` and ``obstacle_names`` are
        used), or the (K, n_obs) exact clearance itself, metres (negative: overlap depth), one
        row per recorded state.
    t : numpy.ndarray or None
        (K,) times of the recorded states, s (only for an array ``source``; used in the message).
    names : sequence of str or None
        The n_obs obstacle names (only for an array ``source``).

    Returns
    -------
    Collision or None
        None when every clearance is >= ``-COLLISION_TOL`` (NaN entries do not count: a NaN
        run is reported as invalid by ``Record.first_non_finite``) or there are no obstacles.

    Raises
    ------
    ValueError
        The clearance is not two-dimensional.
    """
    if hasattr(source, "clearance"):
        clearance, t, names = source.clearance, source.t, source.obstacle_names
    else:
        clearance = source
    c = np.asarray(clearance, dtype=float)
    if c.ndim != 2:
        raise ValueError(f"collision(): clearance must be (K, n_obs), got shape {c.shape}")
    if c.size == 0:
        return None
    per_state = np.min(np.where(np.isnan(c), np.inf, c), axis=1)  # (K,) NaN never counts as a collision
    below = collided(per_state)
    if not below.any():
        return None
    k = int(np.argmax(below))
    i = int(np.argmin(np.where(np.isnan(c[k]), np.inf, c[k])))
    flat = int(np.argmin(np.where(np.isnan(c), np.inf, c)))
    dk, di = (int(v) for v in np.unravel_index(flat, c.shape))

    def name(j: int) -> str:
        return str(names[j]) if names is not None and j < len(names) else f"obstacle {j}"

    def time(j: int) -> float:
        return float(t[j]) if t is not None and j < len(t) else math.nan

    return Collision(step=k, obstacle=i, depth=float(-c[dk, di]), deepest_step=dk, deepest_obstacle=di,
                     obstacle_name=name(i), deepest_name=name(di), time=time(k), deepest_time=time(dk))
