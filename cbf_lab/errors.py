"""The package's own exceptions.

Every error raised on bad input derives from :class:`CbfLabError`, so a caller can
catch the whole family at once; the input errors also derive from :class:`ValueError`
so that code written against the standard library's conventions keeps working.
"""

from __future__ import annotations

import numpy as np


class CbfLabError(Exception):
    """Base class of every exception raised by cbf_lab."""


class ShapeError(CbfLabError, ValueError):
    """A shape that cannot be built: a non-simple, degenerate or clockwise polygon,
    a non-positive radius, too few boundary samples, ..."""


#: A value longer than this many characters (as ``repr`` shows it) is cut in a message, so that
#: an error stays one readable line whatever the file holds (the full value stays in ``.value``).
MAX_SHOWN_CHARS = 300


def shown(value: object) -> str:
    """``repr(value)``, cut to about :data:`MAX_SHOWN_CHARS` characters with its length said."""
    text = repr(value)
    if len(text) <= MAX_SHOWN_CHARS:
        return text
    return f"{text[:MAX_SHOWN_CHARS - 60]}... ({len(text)} characters)"


class ScaleOptError(CbfLabError, ValueError):
    """Polygons the scale-optimisation baseline (:mod:`cbf_lab.barriers.scale_opt`) cannot use:
    not an (N, 2) array of finite numbers, not counter-clockwise and strictly convex, or a
    scaling centre that is not strictly inside the robot polygon."""


class ScenarioError(CbfLabError, ValueError):
    """A scenario or parameter file that is wrong: missing or unknown key, wrong type,
    impossible value, or an obstacle that starts overlapping the robot.

    The message is ``FILE: key 'KEY' = VALUE: PROBLEM``, with a long VALUE cut (:func:`shown`).

    Parameters
    ----------
    file : str
        The file (or "<dict>" for an in-memory mapping) the bad value came from.
    key : str
        Dotted path of the offending key, e.g. ``"obstacles[1].radius"``.
    value : object
        The offending value (``None`` for a missing key).
    problem : str
        What is wrong and how to fix it.
    """

    def __init__(self, file: str, key: str, value: object, problem: str) -> None:
        self.file = str(file)
        self.key = key
        self.value = value
        self.problem = problem
        super().__init__(f"{self.file}: key '{key}' = {shown(value)}: {problem}")


class ArgumentError(ScenarioError):
    """A bad value of a command-line flag or of a function's argument, e.g. ``study --t-max 1e-9``.

    The message is ``SOURCE: FLAG VALUE: PROBLEM`` for a flag (``study sampling: --t-max 1e-09:
    ...``) and ``SOURCE: NAME = VALUE: PROBLEM`` for an argument (``sampling_study(): t_max = 1e-09:
    ...``); ``file`` is the source, ``key`` the flag or argument.
    """

    def __init__(self, source: str, name: str, value: object, problem: str) -> None:
        super().__init__(source, name, value, problem)
        sep = " " if name.startswith("-") else " = "
        self.args = (f"{self.file}: {name}{sep}{shown(value)}: {problem}",)


class ScenarioWarning(UserWarning):
    """A scenario that runs but may not do what its author meant (e.g. a goal that a moving
    obstacle covers at the start)."""


class ModelError(CbfLabError, ValueError):
    """A robot model (:class:`cbf_lab.dynamics.RobotModel`) that the controller cannot use: a
    missing member of the dynamics protocol, f, g or the pose Jacobian of the wrong shape or
    not finite, input bounds of the wrong length, or names and units that do not match m."""


class RelativeDegreeError(ModelError):
    """A model whose inputs do not move the pose directly (L_g h = 0 for every CBF row, e.g. a
    double integrator): the position CBF of eq. (17) has relative degree 2, and its row (24d)
    has no input in it. It needs a higher-order (HOCBF) or exponential CBF."""


class StateError(CbfLabError, ValueError):
    """A state, control or time that is not finite (NaN or inf) or has the wrong shape."""


class SolverError(CbfLabError):
    """The QP of eq. (24) could not be solved.

    Attributes
    ----------
    step : int
        Simulation step at which the solve failed (-1 when called outside a simulation).
    state : numpy.ndarray
        Robot state at that step, shape (n,).
    min_h : float
        Smallest CBF value h over all collision points at that step, in metres.
    status : str
        What the backend reported.
    """

    def __init__(self, message: str, *, step: int, state: np.ndarray, min_h: float, status: str) -> None:
        self.step = int(step)
        self.state = np.asarray(state, dtype=float).copy()
        self.min_h = float(min_h)
        self.status = str(status)
        super().__init__(
            f"{message} at step {self.step} (state {np.array2string(self.state, precision=4)}, "
            f"smallest h {self.min_h:.4g} m): {self.status}"
        )


class InfeasibleQPError(SolverError):
    """The CLF-CBF-QP has no solution: the CBF rows and the input box cannot all hold."""


class RecordError(CbfLabError, ValueError):
    """A saved record (``.npz``) that cannot be read back: empty, truncated, not written by
    :meth:`cbf_lab.record.Record.save`, or with arrays whose lengths do not agree.

    Parameters
    ----------
    file : str
        The file that was read.
    problem : str
        What is wrong with it.
    """

    def __init__(self, file: str, problem: str) -> None:
        self.file = str(file)
        self.problem = problem
        super().__init__(f"{self.file}: {problem}")


class OutputError(CbfLabError):
    """An output folder that cannot be written as asked: it is a file, lies under a file,
    is not writable, holds files that are not results, or another run is writing it.

    Parameters
    ----------
    path : str
        The path concerned.
    problem : str
        What is wrong and how to fix it.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")
