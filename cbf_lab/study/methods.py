"""The CBF methods the sampling study compares, as values: :class:`Method`.

==============================  ===================  ==================================================
``Method(...)``                 label (CLI, files)   CBF rows
==============================  ===================  ==================================================
``Method(M=24)``                ``M24``              the paper's sampled collision points, M per obstacle
``Method(spacing=0.1)``         ``spacing0.1``       sampled, ``ceil(perimeter / 0.1)`` points per obstacle
``Method("exact")``             ``exact``            the exact whole-body CBF (:mod:`cbf_lab.barriers.exact_cbf`)
``Method("exact", guard=True)`` ``exact_guard``      exact, with the discrete-time guard sized per scenario
``Method("exact", guard=0.02)`` ``exact_guard0.02``  exact, with a fixed 0.02 m guard
``Method("scale_opt", shape=S)`` ``scale_opt_S``     the scale-optimisation baseline on the L's S
                                                     ("naive", "hull", "parts"; :mod:`cbf_lab.barriers.scale_opt`)
==============================  ===================  ==================================================

:meth:`Method.parse` reads a label back (the CLI's ``--methods``, the saved study's method
names); :func:`method_params` gives the :class:`~cbf_lab.params.Params` of a method on a
scenario.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbf_lab.barriers.exact_cbf import discrete_guard_margin
from cbf_lab.config import CBF_METHODS, SCALE_OPT_SHAPES
from cbf_lab.params import Params
from cbf_lab.scenario import Scenario

__all__ = ["Method", "NAMED_METHODS", "DEFAULT_METHODS", "method_params"]


def _number_text(x: float) -> str:
    """A positive float as the shortest plain decimal that reads back to it ("0.1", "2", "0.00001")."""
    return np.format_float_positional(x, trim="-")


def _decimal(text: str) -> float | None:
    """The value of a plain decimal ("0.1", "2", ".5"), or None for anything else (signs, exponents)."""
    digits = text.replace(".", "", 1)
    return float(text) if digits.isascii() and digits.isdecimal() else None


@dataclass(frozen=True)
class Method:
    """One CBF method of the study: sampled at M points or at a spacing, or exact (with a guard).

    Attributes
    ----------
    cbf : {"sampled", "exact"}
        The row builder (``Params.cbf``).
    M : int or None
        Sampled: collision points per obstacle (>= 3), or None when ``spacing`` is given.
    spacing : float or None
        Sampled: metres of perimeter per collision point (> 0), or None when ``M`` is given.
    guard : bool or float
        Exact: the discrete-time guard in metres (> 0), True for the guard sized per
        scenario by :func:`~cbf_lab.barriers.exact_cbf.discrete_guard_margin`, False for none.
    shape : str or None
        Scale optimisation: the robot polygon(s), one of ``SCALE_OPT_SHAPES`` (``Params.scale_opt_shape``);
        None for the other methods.

    Raises
    ------
    ValueError
        For a combination that is not a method (both or neither of M and spacing for a
        sampled method, M or spacing with the exact one, a guard on a sampled one, M < 3,
        a spacing or guard that is not a positive finite number).
    """

    cbf: str = "sampled"
    M: int | None = None
    spacing: float | None = None
    guard: bool | float = False
    shape: str | None = None

    def __post_init__(self) -> None:
        if self.cbf not in CBF_METHODS:
            raise ValueError(f"method cbf must be one of {', '.join(CBF_METHODS)}, got {self.cbf!r}")
        if self.cbf == "scale_opt":
            if self.shape not in SCALE_OPT_SHAPES:
                raise ValueError(f"a scale_opt method needs shape one of {', '.join(SCALE_OPT_SHAPES)}, "
                                 f"got {self.shape!r}")
            if self.M is not None or self.spacing is not None or self.guard is not False:
                raise ValueError(f"the scale_opt method takes no M, spacing or guard, got M={self.M!r}, "
                                 f"spacing={self.spacing!r}, guard={self.guard!r}")
            return
        if self.shape is not None:
            raise ValueError(f"a shape is for the scale_opt method only, got shape={self.shape!r} with cbf={self.cbf!r}")
        if self.cbf == "sampled":
            if (self.M is None) == (self.spacing is None):
                raise ValueError(f"a sampled method needs exactly one of M and spacing, got M={self.M!r}, "
                                 f"spacing={self.spacing!r}")
            if self.M is not None and (isinstance(self.M, bool) or not isinstance(self.M, (int, np.integer))
                                       or self.M < 3):
                raise ValueError(f"method M must be an integer >= 3, got {self.M!r}")
            if self.spacing is not None and not _positive(self.spacing):
                raise ValueError(f"method spacing must be a positive finite number of metres, got {self.spacing!r}")
            if self.guard is not False:
                raise ValueError(f"a guard is for the exact method only, got guard={self.guard!r} with cbf='sampled'")
        else:
            if self.M is not None or self.spacing is not None:
                raise ValueError(f"the exact method takes no M or spacing, got M={self.M!r}, spacing={self.spacing!r}")
            if not (isinstance(self.guard, bool) or _positive(self.guard)):
                raise ValueError(f"method guard must be True, False or a positive finite number of metres, "
                                 f"got {self.guard!r}")

    @property
    def label(self) -> str:
        """The method's name in tables, files and on the command line ("M24", "exact_guard", ...)."""
        if self.cbf == "scale_opt":
            return f"scale_opt_{self.shape}"
        if self.cbf == "sampled":
            return f"M{self.M}" if self.M is not None else f"spacing{_number_text(float(self.spacing))}"
        if self.guard is True:
            return "exact_guard"
        return "exact" if self.guard is False else f"exact_guard{_number_text(float(self.guard))}"

    def __str__(self) -> str:
        return self.label

    @classmethod
    def parse(cls, text: "str | Method") -> Method:
        """The method a label names: ``"M<int>"`` (M >= 3), ``"spacing<metres>"``, ``"exact"``,
        ``"exact_guard"`` or ``"exact_guard<metres>"`` (plain decimals, > 0). A Method is returned as is.

        Raises
        ------
        ValueError
            If ``text`` is not a string or names no method.
        """
        if isinstance(text, Method):
            return text
        if not isinstance(text, str):
            raise ValueError(f"method must be a string, got {text!r}")
        value = None
        if text.startswith("scale_opt_") and text[len("scale_opt_"):] in SCALE_OPT_SHAPES:
            return cls("scale_opt", shape=text[len("scale_opt_"):])
        if text in ("exact", "exact_guard"):
            return cls("exact", guard=text == "exact_guard")
        if text.startswith("exact_guard"):
            value = _decimal(text[len("exact_guard"):])
            if value is not None and value > 0:
                return cls("exact", guard=value)
        elif text.startswith("spacing"):
            value = _decimal(text[len("spacing"):])
            if value is not None and value > 0:
                return cls(spacing=value)
        elif text.startswith("M") and text[1:].isascii() and text[1:].isdecimal() and int(text[1:]) >= 3:
            return cls(M=int(text[1:]))
        raise ValueError(f"unknown method {text!r}; use one of {', '.join(NAMED_METHODS)}, 'M<int>' (M >= 3), "
                         "'spacing<metres>' (> 0), 'exact_guard<metres>' (> 0) or "
                         f"'scale_opt_<{'|'.join(SCALE_OPT_SHAPES)}>'")

    def overrides(self) -> dict[str, Any]:
        """The :class:`~cbf_lab.params.Params` fields this method sets (a sized guard is left out: it
        depends on the scenario, see :func:`method_params`)."""
        if self.cbf == "scale_opt":
            return {"cbf": "scale_opt", "scale_opt_shape": self.shape}
        if self.cbf == "sampled":
            return {"cbf": "sampled", "M": self.M} if self.M is not None else {"cbf": "sampled", "spacing": self.spacing}
        if self.guard is False or self.guard is True:
            return {"cbf": "exact"}
        return {"cbf": "exact", "discrete_guard": float(self.guard)}


def _positive(value: object) -> bool:
    return (isinstance(value, (int, float, np.floating)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0)


#: The study's methods by label, in table order.
NAMED_METHODS: dict[str, Method] = {m.label: m for m in (
    Method(M=8), Method(M=16), Method(M=24), Method(M=48), Method(spacing=0.1), Method("exact"),
    Method("exact", guard=True),
)}

#: The methods of the issue's study, in table order, and the exact CBF with its guard.
DEFAULT_METHODS: tuple[Method, ...] = tuple(NAMED_METHODS.values())


def method_params(scenario: Scenario, params: Params, method: Method | str) -> Params:
    """The parameters of one study method on one scenario (as :func:`cbf_lab.study.runner.run_one` sets them).

    Parameters
    ----------
    scenario : Scenario
    params : Params
        The parameter set to start from.
    method : Method or str
        The method, or its label (:meth:`Method.parse`); a sized guard (``"exact_guard"``) is
        :func:`cbf_lab.barriers.exact_cbf.discrete_guard_margin` of this scenario.

    Returns
    -------
    Params
        Named ``"<set> + <label>"``.

    Raises
    ------
    ValueError
        For an unknown method label.
    """
    method = Method.parse(method)
    overrides = method.overrides()
    if method.guard is True:
        overrides["discrete_guard"] = discrete_guard_margin(
            scenario.dynamics_model(params), scenario.robot_shape(params.body_model), params.dt, params.alpha,
            [o.shape for o in scenario.obstacles])
    return dataclasses.replace(params, **overrides, name=f"{params.name} + {method.label}")
