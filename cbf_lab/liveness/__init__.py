"""Liveness of the CLF-CBF-QP: deadlock detection and escape methods (beyond the paper).

=============  ===========================================  ==================================
``escape``     class                                        what the CLF sees after a deadlock
=============  ===========================================  ==================================
``"none"``     :class:`~cbf_lab.liveness.escape.NoEscape`   the true goal (the paper)
``"tangent"``  :class:`~cbf_lab.liveness.tangent.TangentEscape`  a point along the active obstacle's tangent
``"perturb"``  :class:`~cbf_lab.liveness.perturb.PerturbEscape`  the goal direction turned (right-hand rule)
``"planner"``  :class:`~cbf_lab.liveness.planner.PlannerEscape`  a lattice A* path over motion primitives
=============  ===========================================  ==================================

No escape changes a CBF row: each one only chooses the goal the CLF rows (24b)-(24c) see.
"""

from __future__ import annotations

import importlib

from cbf_lab.liveness.detector import DeadlockDetector, in_kkt_cone
from cbf_lab.liveness.escape import Escape, EscapeContext, NoEscape

#: Where each escape method lives, by name (``Params.escape``, ``--escape``): (module, class).
#: Only the escape a run asks for is imported (:func:`escape_class`), so a simulation with
#: ``escape = "none"`` (every parameter set's default) never loads the other three.
ESCAPE_CLASSES: dict[str, tuple[str, str]] = {
    "none": ("cbf_lab.liveness.escape", "NoEscape"),
    "tangent": ("cbf_lab.liveness.tangent", "TangentEscape"),
    "perturb": ("cbf_lab.liveness.perturb", "PerturbEscape"),
    "planner": ("cbf_lab.liveness.planner", "PlannerEscape"),
}

#: Escape class name -> escape name: the classes that :func:`__getattr__` imports on first use.
#: It also provides ``ESCAPES``, the escape classes by name (``{"none": NoEscape, "tangent":
#: TangentEscape, ...}``, the order of :data:`ESCAPE_CLASSES`), which imports every escape module.
_LAZY = {cls: name for name, (_, cls) in ESCAPE_CLASSES.items()}

__all__ = ["ESCAPES", "ESCAPE_CLASSES", "DeadlockDetector", "Escape", "EscapeContext", "in_kkt_cone",
           "escape_class", "make_escape"]


def escape_class(name: str) -> type[Escape]:
    """The escape class of this name, its module imported now if it was not.

    Parameters
    ----------
    name : str
        One of :data:`ESCAPE_CLASSES` (``"none"``, ``"tangent"``, ``"perturb"``, ``"planner"``).

    Returns
    -------
    type
        A subclass of :class:`~cbf_lab.liveness.escape.Escape`.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones).
    """
    if name not in ESCAPE_CLASSES:
        raise ValueError(f"unknown escape {name!r}; use one of {', '.join(ESCAPE_CLASSES)}")
    module, cls = ESCAPE_CLASSES[name]
    return getattr(importlib.import_module(module), cls)


def make_escape(name: str, context: EscapeContext) -> Escape:
    """A fresh escape of this name for one run.

    Parameters
    ----------
    name : str
        One of :data:`ESCAPE_CLASSES`.
    context : EscapeContext
        What the escape may read about the run.

    Returns
    -------
    Escape

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones).
    """
    return escape_class(name)(context)


def __getattr__(name: str) -> object:
    """:data:`ESCAPES` and the escape classes, imported on first use (PEP 562)."""
    if name == "ESCAPES":
        escapes = {key: escape_class(key) for key in ESCAPE_CLASSES}
        globals()["ESCAPES"] = escapes
        return escapes
    if name in _LAZY:
        return escape_class(_LAZY[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | {"ESCAPES"} | set(_LAZY))
