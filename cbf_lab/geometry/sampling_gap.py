"""The sampling gap: how deep a robot corner reaches between two sampled collision points.

The CBF rows (24d) keep every sampled point of an obstacle outside the robot, not the robot out
of the obstacle (``docs/reference.md``, section 5): a convex corner of interior angle phi can push
in between two samples s apart on a straight edge while both sampled h stay >= 0, down to the depth
``s / (2 tan(phi / 2))`` (s/2 for a right angle). :func:`corner_wedge` builds that corner,
:func:`corner_points_h` gives the RC-ESDF (eq. 22's polygon form) of the two points against it.
"""

from __future__ import annotations

import math

import numpy as np

from cbf_lab.errors import ShapeError
from cbf_lab.geometry.frames import cos_sin
from cbf_lab.geometry.shapes import Polygon, positive

__all__ = ["corner_wedge", "corner_points_h"]


def _finite(value: object, name: str) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be a finite number of metres, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(x):
        raise ShapeError(f"{name} must be a finite number of metres, got {value!r}")
    return x


def _angle(phi: object) -> float:
    try:
        x = float(phi)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ShapeError(f"phi must be an interior angle in (0, pi) rad, got {phi!r}") from None
    if isinstance(phi, bool) or not (0.0 < x < math.pi):  # NaN fails the comparison too
        raise ShapeError(f"phi must be an interior angle in (0, pi) rad, got {phi!r}")
    return x


def corner_wedge(depth: float, phi: float, s: float) -> Polygon:
    """A convex robot corner of interior angle ``phi`` whose apex is ``depth`` below the line y = 0.

    The obstacle's edge is the line y = 0 with two collision points at (+-s/2, 0); the corner's
    two edges are long enough that both points are nearest to them (not to the far edge).

    Parameters
    ----------
    depth : float
        Depth of the apex below y = 0, metres (negative: above the line); finite.
    phi : float
        Interior angle of the corner, rad, in (0, pi).
    s : float
        Spacing of the two collision points, metres, > 0.

    Returns
    -------
    cbf_lab.geometry.shapes.Polygon
        A triangle (counter-clockwise), opening upwards, symmetric about the y axis, apex (0, -depth).

    Raises
    ------
    cbf_lab.errors.ShapeError
        If ``depth`` is not finite, ``phi`` not in (0, pi) or ``s`` not a positive finite number.
    """
    d, phi, s = _finite(depth, "depth"), _angle(phi), positive(s, "s")
    c, s_half = cos_sin(0.5 * phi)
    length = (abs(d) + 4.0 * s) / float(c)
    apex = np.array([0.0, -d])
    side = length * np.array([float(s_half), float(c)])
    return Polygon(np.array([apex, apex + side, apex + side * np.array([-1.0, 1.0])]))


def corner_points_h(depth: float, phi: float, s: float) -> np.ndarray:
    """The RC-ESDF h of the corner :func:`corner_wedge` at the two collision points (+-s/2, 0).

    Both are >= 0 (the sampled CBF sees nothing) while ``depth <= s / (2 tan(phi / 2))``: that
    depth, zero at both points, is the sampling gap of two points s apart.

    Parameters
    ----------
    depth, phi, s : float
        As for :func:`corner_wedge` (m, rad, m).

    Returns
    -------
    numpy.ndarray, shape (2,)
        h of the points (-s/2, 0) and (s/2, 0), metres (0: on the corner's edges, negative: inside),
        from :meth:`cbf_lab.geometry.shapes.Polygon.sdf`.

    Raises
    ------
    cbf_lab.errors.ShapeError
        As for :func:`corner_wedge`.
    """
    wedge = corner_wedge(depth, phi, s)
    half = 0.5 * float(s)
    return wedge.sdf(np.array([[-half, 0.0], [half, 0.0]]))[0]
