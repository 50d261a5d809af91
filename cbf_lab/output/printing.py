"""Printing numbers so that what is printed means the same on every CPU.

A result that is zero in exact arithmetic (a residue, a cross product of orthogonal vectors, a
Lyapunov function on its zero set) comes out of floating point as rounding noise: ``0.0`` on one
machine, ``2.8e-17`` on another, depending on the BLAS kernel and numpy's SIMD loops. Printing
that noise makes a stored notebook output differ between machines although the method gives the
same answer. :func:`residue` prints such a number as the bound it is known to satisfy, and
:func:`magnitude` as an order-of-magnitude bin. (CONVENTIONS.md, "Numbers across machines".)
"""

from __future__ import annotations

import math

#: Below this, a residue is rounding noise for quantities of order 1 to 1e3 (about 4500 ulps of 1.0).
RESIDUE_FLOOR = 1e-12


def residue(x: float, floor: float = RESIDUE_FLOOR, digits: int = 1) -> str:
    """Text for a number that is zero in exact arithmetic: ``"< 1e-12"`` below ``floor``.

    Parameters
    ----------
    x : float
        The computed value (its magnitude is printed; a sign below ``floor`` carries no meaning).
    floor : float
        Magnitudes below this are printed as ``"< floor"`` (default :data:`RESIDUE_FLOOR`).
    digits : int
        Significant decimals of a value at or above ``floor``, in ``e`` notation.

    Returns
    -------
    str
        E.g. ``residue(2.8e-17) == "< 1e-12"``, ``residue(3.2e-5) == "3.2e-05"``.

    Raises
    ------
    ValueError
        ``x`` is NaN (a NaN is not small; it is printed nowhere as if it were).
    """
    x = float(x)
    if math.isnan(x):
        raise ValueError("residue(): the value is NaN")
    if abs(x) < floor:
        return f"< {floor:.0e}"
    return f"{x:.{digits}e}"


def magnitude(x: float, bins: tuple[float, ...] = (1e-6, 1e-5, 1e-2, 1e-1)) -> str:
    """Order-of-magnitude bin of a small non-negative number: ``"<= 1e-06"``, or ``"> 1e-01"``.

    Parameters
    ----------
    x : float
        A non-negative size (a distance, a violation, a difference between solvers).
    bins : tuple of float
        Increasing upper bounds; the first that holds ``x`` is printed.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        ``x`` is NaN or negative, or ``bins`` is empty or not increasing.
    """
    x = float(x)
    if math.isnan(x) or x < 0:
        raise ValueError(f"magnitude(): the value must be a non-negative number, got {x!r}")
    if not bins or any(b >= c for b, c in zip(bins, bins[1:])):
        raise ValueError(f"magnitude(): bins must be increasing and not empty, got {bins!r}")
    return next((f"<= {b:.0e}" for b in bins if x <= b), f"> {bins[-1]:.0e}")
