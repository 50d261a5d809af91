"""One typed reader for the package's TOML files, the allowed choices and the size limits.

Parameter sets (:mod:`cbf_lab.params`) and scenarios (:mod:`cbf_lab.scenario`) are read
through :class:`Table`: a parsed TOML table that knows its file and the dotted path of its
keys, and reads each value with one typed method (:meth:`Table.finite_float`,
:meth:`Table.integer`, :meth:`Table.boolean`, :meth:`Table.choice`, :meth:`Table.vector`,
:meth:`Table.polygon`, ...). Every refusal is a :class:`~cbf_lab.errors.ScenarioError`
whose one-line message names the file, the key, the value, what is wrong and how to fix it.
The same ``check_*`` functions validate values that come from code
(``dataclasses.replace(params, ...)``, ``Scenario(...)``, ``MovingObstacle(...)``), so a file
and a call are refused alike: :func:`check_polygon`, :func:`check_boxes`, :func:`check_label`
and the checks of a scenario's values (:data:`check_point`, :data:`check_velocity`,
:data:`check_radius`, ...) are shared by the scenario reader and the objects it builds.

Numbers are checked completely: NaN and +-inf are refused explicitly (a comparison such as
``x < 0`` is False for NaN, so a range test alone would let NaN through); ``True`` is not a
number, ``24.9`` (or ``24.0``) is not an integer, ``"no"`` or ``0`` is not a boolean.

The lists of allowed choices (:data:`DYNAMICS`, :data:`SAMPLING`, :data:`CBF_METHODS`,
:data:`BODY_MODELS`, :data:`INTEGRATORS`, :data:`OBSTACLE_SHAPES`) and the size limits
(:data:`MAX_STEPS`, :data:`MAX_ROWS_PER_STEP`, :data:`MAX_POLYGON_VERTICES`,
:data:`MAX_MEMORY_BYTES`, :data:`MAX_COORDINATE`, :data:`MAX_SNAPSHOT_TIMES`) are written here once.

Files
    :func:`read_toml_file` reads every TOML file of the package's input, with these limits,
    each refused with one line naming the file and saying how to fix it:

    - only a regular file is read (a FIFO, a device or a folder is refused before it is
      opened, so reading never blocks);
    - at most :data:`MAX_TOML_BYTES` bytes (16 MiB);
    - UTF-8 text without a byte-order mark (TOML is UTF-8; a UTF-8 BOM is refused too, as
      :mod:`tomllib` does, rather than skipped, and a UTF-16 or UTF-32 file is named as
      such); a NUL byte or an invalid UTF-8 sequence is refused with its offset;
    - arrays and tables nested at most :data:`MAX_TOML_DEPTH` (64) deep;
    - every string and key at most :data:`MAX_STRING_CHARS` (1000) characters.
"""

from __future__ import annotations

import itertools
import math
import os
import stat
import tomllib
from pathlib import Path
from functools import partial
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from cbf_lab.dynamics import INTEGRATORS, ROBOT_MODELS
from cbf_lab.errors import ScenarioError, ShapeError
from cbf_lab.geometry.shapes import SAMPLE_MODES, Polygon

# ---------------------------------------------------------------- allowed choices
#: Robot dynamics: eq. (1) and eq. (2).
DYNAMICS: tuple[str, ...] = tuple(ROBOT_MODELS)
#: How the M collision points are placed on an obstacle's boundary (the modes of
#: :meth:`cbf_lab.geometry.shapes.Shape.sample_boundary`).
SAMPLING: tuple[str, ...] = tuple(SAMPLE_MODES)
#: The paper's sampled collision points, the exact whole-body CBF, or the scale-optimisation
#: baseline (:mod:`cbf_lab.barriers.scale_opt`).
CBF_METHODS = ("sampled", "exact", "scale_opt")
#: The robot polygon(s) the scale-optimisation baseline is given (:class:`cbf_lab.barriers.scale_opt.ScaleOptCBF`).
SCALE_OPT_SHAPES = ("naive", "hull", "parts")
#: Deadlock escape methods (:mod:`cbf_lab.liveness`); "none" is the paper's controller.
ESCAPES = ("none", "tangent", "perturb", "planner")
#: Fallback when the QP of a step is infeasible (:mod:`cbf_lab.backup`); "none" ends the run
#: "infeasible" (the paper's controller).
BACKUPS = ("none", "brake_turn")
#: The robot's RC-ESDF: the union of its rectangle parts (the paper) or its exact polygon.
BODY_MODELS = ("union", "polygon")
#: Integration of the robot's motion over a step (re-exported from :mod:`cbf_lab.dynamics`).
INTEGRATORS = INTEGRATORS
#: Obstacle shapes of a scenario file.
OBSTACLE_SHAPES = ("circle", "polygon", "rectangle")
#: Stop rule of an obstacle: the coordinate and the comparison.
STOP_AXES = ("x", "y")
STOP_OPS = ("<=", ">=")

# ---------------------------------------------------------------- size limits
#: At most this many control steps per run, round(t_max / dt) (the paper's runs have 200).
MAX_STEPS = 1_000_000
#: At most this many CBF rows (collision points over all obstacles) per step (the paper: 48).
MAX_ROWS_PER_STEP = 100_000
#: At most this many vertices in one polygon (the robot's or an obstacle's).
MAX_POLYGON_VERTICES = 10_000
#: At most this much memory, in bytes, for a run's record, obstacle tracks and per-step rows.
MAX_MEMORY_BYTES = 4 * 2**30
#: Every scenario coordinate, and every obstacle position over the horizon, stays within
#: +- this many metres (squared distances must stay far from overflow).
MAX_COORDINATE = 1e6
#: At most this many snapshot times in a scenario: the panels (a) to (h) of the snapshot
#: figure (Fig. 2 / Fig. 4, :func:`cbf_lab.output.plotting.fig_snapshots`).
MAX_SNAPSHOT_TIMES = 8

# ---------------------------------------------------------------- file limits
#: At most this many bytes in a TOML file (parameter set, scenario, seed set); checked on the
#: file's size before it is read, and again on what is read.
MAX_TOML_BYTES = 16 * 2**20
#: At most this many arrays and tables nested in one another in a TOML file (``a = [[1]]`` is
#: 2 deep; the shipped files are at most 3 deep). Deeper files are refused, not parsed until
#: the interpreter's recursion limit.
MAX_TOML_DEPTH = 64
#: At most this many characters in any string or key of a TOML file (a title, a name, a
#: description): a figure draws titles and names, and a message quotes them.
MAX_STRING_CHARS = 1000

#: Marks a key without a default (reading it when absent is an error).
MISSING: Any = type("Missing", (), {"__repr__": lambda self: "MISSING"})()

Check = Callable[[Any, str, str], Any]


def _is_number(value: Any) -> bool:
    """An int or float (Python or numpy), not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _range_text(positive: bool, min: float | None, max: float | None, unit: str) -> str:
    parts = []
    if positive:
        parts.append("> 0")
    if min is not None:
        parts.append(f">= {min:g}")
    if max is not None:
        parts.append(f"<= {max:g}")
    text = " and ".join(parts)
    return (f" {text}" if text else "") + (f" ({unit})" if unit else "")


def _non_finite_text(value: float) -> str:
    return "NaN" if math.isnan(value) else "infinite"


# ---------------------------------------------------------------- value checks
def check_finite_float(value: Any, file: str, key: str, *, positive: bool = False, min: float | None = None,
                       max: float | None = None, unit: str = "") -> float:
    """A finite float, optionally > 0 and within [min, max].

    Parameters
    ----------
    value : object
        The value to check (int or float, Python or numpy; not bool).
    file, key : str
        Where it came from, for the message.
    positive : bool
        Require value > 0.
    min, max : float or None
        Inclusive bounds.
    unit : str
        Unit named in the message ("metres", "s", ...).

    Returns
    -------
    float

    Raises
    ------
    ScenarioError
        Not a number, NaN, +-inf, or out of range.
    """
    wanted = f"must be a finite number{_range_text(positive, min, max, unit)}"
    if not _is_number(value):
        raise ScenarioError(file, key, value, wanted)
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(file, key, value, f"{wanted}; got {_non_finite_text(x)}")
    if (positive and not x > 0) or (min is not None and x < min) or (max is not None and x > max):
        raise ScenarioError(file, key, value, wanted)
    return x


def check_integer(value: Any, file: str, key: str, *, min: int | None = None, max: int | None = None) -> int:
    """An integer (Python or numpy; not bool, not a float such as 24.9 or 24.0) within [min, max]."""
    wanted = f"must be an integer{_range_text(False, min, max, '')}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        hint = "; give a whole number without a decimal point, e.g. 24" if _is_number(value) else ""
        raise ScenarioError(file, key, value, wanted + hint)
    n = int(value)
    if (min is not None and n < min) or (max is not None and n > max):
        raise ScenarioError(file, key, value, wanted)
    return n


def check_boolean(value: Any, file: str, key: str) -> bool:
    """``True`` or ``False`` (Python or numpy); not ``"no"``, ``"false"``, 0 or 1."""
    if not isinstance(value, (bool, np.bool_)):
        raise ScenarioError(file, key, value, "must be true or false (a TOML boolean, not a string or a number)")
    return bool(value)


def string_too_long(file: str, key: str, text: str, what: str = "string") -> ScenarioError:
    """The refusal of a string (or key) longer than :data:`MAX_STRING_CHARS` (the value shown is its length)."""
    return ScenarioError(file, key, f"<{what} of {len(text)} characters>",
                         f"longer than the limit of {MAX_STRING_CHARS} characters (MAX_STRING_CHARS in "
                         "cbf_lab/config.py); shorten it")


def check_string(value: Any, file: str, key: str, *, nonempty: bool = True, max_chars: int | None = None) -> str:
    """A string, non-empty unless ``nonempty`` is False, of at most ``max_chars`` characters (if given)."""
    if not isinstance(value, str):
        raise ScenarioError(file, key, value, "must be a string")
    if max_chars is not None and len(value) > max_chars:
        raise string_too_long(file, key, value)
    if nonempty and not value.strip():
        raise ScenarioError(file, key, value, "must be a non-empty string")
    return value


def check_label(value: Any, file: str, key: str) -> str:
    """A non-empty string of at most :data:`MAX_STRING_CHARS` characters (a title, an obstacle's name):
    what a file may hold (:func:`check_tree`), checked alike in code."""
    return check_string(value, file, key, max_chars=MAX_STRING_CHARS)


def check_choice(value: Any, file: str, key: str, choices: Sequence[str]) -> str:
    """One of ``choices`` (the message lists them, and the closest one)."""
    if not isinstance(value, str) or value not in choices:
        import difflib  # only for the message of a refused value

        close = difflib.get_close_matches(value, choices, n=1) if isinstance(value, str) else []
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ScenarioError(file, key, value, f"must be one of {', '.join(choices)}{hint}")
    return value


def check_vector(value: Any, file: str, key: str, n: int, *, positive: bool = False, unit: str = "",
                 max_abs: float | None = None) -> np.ndarray:
    """A list, tuple or (n,) array of exactly ``n`` finite numbers (each > 0 if ``positive``; |v| <= ``max_abs``),
    as a new (n,) float array."""
    if isinstance(value, np.ndarray):
        items = value.tolist() if value.shape == (n,) and value.dtype.kind in "iuf" else None
    elif isinstance(value, (list, tuple)) and len(value) == n and all(map(_is_number, value)):
        items = value
    else:
        items = None
    # Plain floats, one at a time: n is small (2), and numpy's reductions cost more than the loop.
    floats = None if items is None else [float(v) for v in items]
    if floats is None or not all(map(math.isfinite, floats)) \
            or (positive and not all(x > 0 for x in floats)) \
            or (max_abs is not None and not all(abs(x) <= max_abs for x in floats)):
        wanted = f"must be a list of {n} finite numbers{_range_text(positive, None, None, unit)}"
        if max_abs is not None:
            wanted += f", each within +-{max_abs:g}"
        bad = [_non_finite_text(x) for x in floats or () if not math.isfinite(x)]
        raise ScenarioError(file, key, _plain(value), f"{wanted}; got {bad[0]}" if bad else wanted)
    return np.array(floats)


def check_numbers(value: Any, file: str, key: str, *, min: float | None = None, unit: str = "") -> tuple[float, ...]:
    """A list of any length of finite numbers (each >= ``min``), as a tuple of floats."""
    wanted = f"must be a list of finite numbers{_range_text(False, min, None, unit)}"
    if not isinstance(value, (list, tuple, np.ndarray)) or not all(_is_number(v) for v in value):
        raise ScenarioError(file, key, _plain(value), wanted)
    out = tuple(float(v) for v in value)
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise ScenarioError(file, key, _plain(value), f"{wanted}; entry {i} is {_non_finite_text(v)}")
        if min is not None and v < min:
            raise ScenarioError(file, key, _plain(value), f"{wanted}; entry {i} is {v:g}")
    return out


def check_rows(value: Any, file: str, key: str, width: int, what: str, *, min_rows: int = 0,
               max_rows: int | None = None) -> np.ndarray:
    """A list of lists of ``width`` finite numbers within +-MAX_COORDINATE, as a new (rows, width) float array.

    A (rows, width) numpy array of integers or floats is taken as it is (one check over the
    array, no loop over its entries), and so is a list or tuple of (width,) arrays.
    """
    wanted = f"must be a list of {what} (finite numbers within +-{MAX_COORDINATE:g} m)"
    if isinstance(value, np.ndarray):
        if value.ndim != 2 or value.shape[1] != width or value.dtype.kind not in "iuf":
            raise ScenarioError(file, key, _plain(value), wanted)
        arr = value.astype(float)
    else:
        ok = (isinstance(value, (list, tuple)) and all(isinstance(r, (list, tuple, np.ndarray)) and len(r) == width
                                                       and all(_is_number(v) for v in r) for r in value))
        if not ok:
            raise ScenarioError(file, key, _plain(value), wanted)
        arr = np.array([[float(v) for v in r] for r in value]).reshape(len(value), width)
    if not np.isfinite(arr).all():
        bad = [_non_finite_text(v) for v in arr.ravel() if not math.isfinite(v)]
        raise ScenarioError(file, key, _plain(value), f"{wanted}; got {bad[0]}")
    if (np.abs(arr) > MAX_COORDINATE).any():
        raise ScenarioError(file, key, _plain(value), wanted)
    if len(arr) < min_rows:
        raise ScenarioError(file, key, _plain(value), f"{wanted}, at least {min_rows} of them")
    if max_rows is not None and len(arr) > max_rows:
        raise ScenarioError(file, key, f"<{len(arr)} entries>",
                            f"{wanted}, at most {max_rows} of them (MAX_POLYGON_VERTICES in cbf_lab/config.py)")
    return arr


def check_polygon(value: Any, file: str, key: str) -> np.ndarray:
    """A simple counter-clockwise polygon ``[[x, y], ...]`` (3 to MAX_POLYGON_VERTICES vertices), as (V, 2).

    Raises
    ------
    ScenarioError
        Not (V, 2) finite numbers within +-MAX_COORDINATE, too few or too many vertices, or a
        polygon that :class:`~cbf_lab.geometry.shapes.Polygon` refuses (not simple, clockwise,
        degenerate), with its message.
    """
    return polygon_shape(value, file, key)[0]


def polygon_shape(value: Any, file: str, key: str) -> tuple[np.ndarray, Polygon]:
    """The vertices ``value`` checked as by :func:`check_polygon`, as a new (V, 2) float array, and
    their :class:`~cbf_lab.geometry.shapes.Polygon`."""
    arr = check_rows(value, file, key, 2, "[x, y] pairs", min_rows=3, max_rows=MAX_POLYGON_VERTICES)
    try:
        return arr, Polygon(arr)
    except ShapeError as exc:
        raise ScenarioError(file, key, arr.tolist(), str(exc)) from None


def check_boxes(value: Any, file: str, key: str) -> np.ndarray:
    """A list of ``[xmin, ymin, xmax, ymax]`` with xmax > xmin and ymax > ymin, as a (B, 4) array (B may be 0)."""
    arr = check_rows(value, file, key, 4, "[xmin, ymin, xmax, ymax]", max_rows=MAX_POLYGON_VERTICES)
    bad = ~((arr[:, 2] > arr[:, 0]) & (arr[:, 3] > arr[:, 1]))
    if bad.any():
        i = int(np.argmax(bad))
        raise ScenarioError(file, f"{key}[{i}]", arr[i].tolist(), "needs xmax > xmin and ymax > ymin")
    return arr


def _plain(value: Any) -> Any:
    """A numpy array as a list, so that messages show ``[1.0, nan]``, not ``array(...)`` (also inside a
    list or tuple of arrays)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)) and any(isinstance(v, np.ndarray) for v in value):
        return [_plain(v) for v in value]
    return value


# ---------------------------------------------------------------- the values of a scenario and its obstacles
# One check per kind of value, shared by the scenario reader (cbf_lab.scenario) and the objects'
# own validation (Scenario, MovingObstacle, StopRule and the constructors of cbf_lab.build), so
# that a file and a call are refused with the same message.
#: A point (an obstacle's centre, the goal, the robot's start), metres.
check_point: Check = partial(check_vector, n=2, max_abs=MAX_COORDINATE)
#: An obstacle's velocity, m/s.
check_velocity: Check = partial(check_vector, n=2, unit="m/s", max_abs=MAX_COORDINATE)
#: An obstacle's acceleration, m/s^2.
check_acceleration: Check = partial(check_vector, n=2, unit="m/s^2", max_abs=MAX_COORDINATE)
#: A circle's radius, metres.
check_radius: Check = partial(check_finite_float, positive=True, max=MAX_COORDINATE, unit="metres")
#: A rectangle's length and width, metres.
check_size: Check = partial(check_vector, n=2, positive=True, unit="metres, length and width",
                            max_abs=MAX_COORDINATE)
#: A stop rule's threshold, metres.
check_stop_value: Check = partial(check_finite_float, unit="metres")
#: The robot's start heading, rad.
check_heading: Check = partial(check_finite_float, unit="rad")


# ---------------------------------------------------------------- the reader
class Table:
    """A parsed TOML table that knows its file and the dotted path of its keys.

    Parameters
    ----------
    data : mapping
        The parsed table.
    file : str
        The file it came from (or ``"<dict>"``), named in every message.
    path : str
        Dotted path of this table in the file (``""`` for the top level, ``"robot"``,
        ``"obstacles[1]"``, ...).

    Raises
    ------
    ScenarioError
        If ``data`` is not a table.

    Examples
    --------
    >>> t = Table({"alpha": 1.0}, "mine.toml", "common")
    >>> t.finite_float("alpha", positive=True)
    1.0
    """

    def __init__(self, data: Any, file: str, path: str = "") -> None:
        if not isinstance(data, Mapping):
            raise ScenarioError(file, path or "<file>", data, "must be a table")
        self.data = data
        self.file = str(file)
        self.path = path

    def where(self, key: str) -> str:
        """Dotted path of ``key`` in the file, e.g. ``"obstacles[1].radius"``."""
        return f"{self.path}.{key}" if self.path else key

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def allow(self, allowed: Iterable[str], refused: Mapping[str, str] | None = None) -> None:
        """Refuse any key not in ``allowed`` (with a did-you-mean), and every key of ``refused``.

        Parameters
        ----------
        allowed : iterable of str
            The keys this table may have.
        refused : mapping or None
            Keys that are recognised but not accepted, each with the reason.
        """
        allowed = sorted(allowed)
        for key, value in self.data.items():
            if refused and key in refused:
                raise ScenarioError(self.file, self.where(key), value, refused[key])
            if key not in allowed:
                import difflib  # only for the message of an unknown key

                close = difflib.get_close_matches(str(key), allowed, n=1)
                hint = f"did you mean {close[0]!r}? " if close else ""
                raise ScenarioError(self.file, self.where(key), value,
                                    f"unknown key (misspelled?); {hint}allowed here: {', '.join(allowed)}")

    def read(self, key: str, check: Check, default: Any = MISSING, expected: str = "a value") -> Any:
        """The value of ``key`` passed through ``check(value, file, dotted_key)``, or ``default`` if absent."""
        if key not in self.data:
            if default is MISSING:
                raise ScenarioError(self.file, self.where(key), None, f"missing key (expected {expected})")
            return default
        return check(self.data[key], self.file, self.where(key))

    def table(self, key: str, what: str = "") -> Table:
        """The sub-table ``key`` (required); ``what`` describes its keys in the message."""
        if key not in self.data:
            raise ScenarioError(self.file, self.where(key), None, f"missing table{' ' + what if what else ''}")
        value = self.data[key]
        if not isinstance(value, Mapping):
            raise ScenarioError(self.file, self.where(key), value, f"must be a table{' ' + what if what else ''}")
        return Table(value, self.file, self.where(key))

    def tables(self, key: str) -> list[Table]:
        """The array of tables ``[[key]]`` (empty when absent)."""
        value = self.data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, Mapping) for v in value):
            raise ScenarioError(self.file, self.where(key), value, f"must be an array of tables [[{key}]]")
        return [Table(v, self.file, f"{self.where(key)}[{i}]") for i, v in enumerate(value)]

    def string(self, key: str, default: Any = MISSING, *, nonempty: bool = True) -> str:
        """A string."""
        return self.read(key, lambda v, f, k: check_string(v, f, k, nonempty=nonempty), default, "a string")

    def finite_float(self, key: str, default: Any = MISSING, *, positive: bool = False, min: float | None = None,
                     max: float | None = None, unit: str = "") -> float:
        """A finite number (see :func:`check_finite_float`)."""
        return self.read(key, lambda v, f, k: check_finite_float(v, f, k, positive=positive, min=min, max=max,
                                                                 unit=unit), default, "a finite number")

    def integer(self, key: str, default: Any = MISSING, *, min: int | None = None, max: int | None = None) -> int:
        """An integer (see :func:`check_integer`)."""
        return self.read(key, lambda v, f, k: check_integer(v, f, k, min=min, max=max), default, "an integer")

    def boolean(self, key: str, default: Any = MISSING) -> bool:
        """true or false."""
        return self.read(key, check_boolean, default, "true or false")

    def choice(self, key: str, choices: Sequence[str], default: Any = MISSING) -> str:
        """One of ``choices``."""
        return self.read(key, lambda v, f, k: check_choice(v, f, k, choices), default,
                         f"one of {', '.join(choices)}")

    def vector(self, key: str, n: int, default: Any = MISSING, *, positive: bool = False, unit: str = "",
               max_abs: float | None = MAX_COORDINATE) -> np.ndarray:
        """A list of ``n`` finite numbers, as an (n,) array (see :func:`check_vector`)."""
        return self.read(key, lambda v, f, k: check_vector(v, f, k, n, positive=positive, unit=unit,
                                                           max_abs=max_abs), default, f"a list of {n} numbers")

    def numbers(self, key: str, default: Any = MISSING, *, min: float | None = None, unit: str = "") -> tuple[float, ...]:
        """A list of finite numbers of any length, as a tuple."""
        return self.read(key, lambda v, f, k: check_numbers(v, f, k, min=min, unit=unit), default,
                         "a list of numbers")

    def boxes(self, key: str, default: Any = MISSING) -> np.ndarray:
        """A list of ``[xmin, ymin, xmax, ymax]`` with xmax > xmin and ymax > ymin, as a (B, 4) array
        (see :func:`check_boxes`)."""
        return self.read(key, check_boxes, default, "a list of [xmin, ymin, xmax, ymax]")

    def polygon(self, key: str, default: Any = MISSING) -> np.ndarray:
        """A simple counter-clockwise polygon ``[[x, y], ...]`` (3 to MAX_POLYGON_VERTICES vertices), as (V, 2)
        (see :func:`check_polygon`)."""
        return self.read(key, check_polygon, default, "a list of [x, y] vertices")


# ---------------------------------------------------------------- reading a file
#: Byte-order marks, longest first (UTF-32 LE starts with the UTF-16 LE mark).
_BOMS = ((b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"), (b"\xef\xbb\xbf", "UTF-8"),
         (b"\xff\xfe", "UTF-16"), (b"\xfe\xff", "UTF-16"))
_FILE_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
               (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))


def irregular_kind(mode: int) -> str | None:
    """What a file that is not a regular file is ("a folder", "a FIFO (named pipe)", ...), from its
    ``st_mode``; None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((kind for test, kind in _FILE_KINDS if test(mode)), "not a regular file")


def _too_big(file: str, key: str, size: int) -> ScenarioError:
    return ScenarioError(file, key, f"<{size} bytes>", f"the file is larger than the limit of {MAX_TOML_BYTES} bytes "
                         f"({MAX_TOML_BYTES // 2**20} MiB, MAX_TOML_BYTES in cbf_lab/config.py); is it the right file?")


def read_text_file(path: str | Path, key: str) -> str:
    """The text of a regular UTF-8 file of at most :data:`MAX_TOML_BYTES` bytes (see the module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    key : str
        The key named in a refusal ("scenario", "parameter_set", "seeds").

    Returns
    -------
    str

    Raises
    ------
    ScenarioError
        Not a regular file, too large, not UTF-8, with a byte-order mark or a NUL byte.
    OSError
        The file cannot be opened or read (missing, no permission).
    """
    file = str(path)
    kind = irregular_kind(os.stat(path).st_mode)  # before opening: opening a FIFO would block
    if kind is not None:
        raise ScenarioError(file, key, file, f"is {kind}, not a regular file; give a .toml file")
    # O_NONBLOCK: should the path have become a FIFO since the stat, open() does not wait for a writer.
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        kind = irregular_kind(st.st_mode)
        if kind is not None:
            raise ScenarioError(file, key, file, f"is {kind}, not a regular file; give a .toml file")
        if st.st_size > MAX_TOML_BYTES:
            raise _too_big(file, key, st.st_size)
        raw = fh.read(MAX_TOML_BYTES + 1)  # a file that grew since the fstat
    if len(raw) > MAX_TOML_BYTES:
        raise _too_big(file, key, len(raw))
    for bom, encoding in _BOMS:
        if raw.startswith(bom):
            how = "without BOM" if encoding == "UTF-8" else "(TOML files are UTF-8)"
            raise ScenarioError(file, "<file>", None, f"starts with a {encoding} byte-order mark; save it as UTF-8 {how}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(file, "<file>", None, f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                                                  "save it as UTF-8") from None
    nul = raw.find(b"\0")
    if nul >= 0:
        raise ScenarioError(file, "<file>", None, f"not a text file (a NUL byte at offset {nul}; UTF-16 without a "
                                                  "byte-order mark?); save it as UTF-8")
    return text


def _too_deep(file: str, where: str) -> ScenarioError:
    """The refusal of a file nested too deeply; ``where`` is the dotted key of the too deep value (named by
    its top-level key: the full path would be 64 steps long)."""
    top = where.split(".")[0].split("[")[0] or where
    return ScenarioError(file, top, None, f"arrays and tables nested more than {MAX_TOML_DEPTH} deep (MAX_TOML_DEPTH "
                                          "in cbf_lab/config.py); no file of the package nests more than 3")


def _dotted(link: tuple | None) -> str:
    """The dotted key of a chain ``(parent_chain, key)`` of :func:`check_tree` ("robot.vertices[2]")."""
    parts: list[str | int] = []
    while link is not None:
        link, key = link
        parts.append(key)
    out = ""
    for key in reversed(parts):
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out or "<file>"


def check_tree(data: dict[str, Any], file: str) -> None:
    """Refuse a parsed TOML document (dicts and lists, as :mod:`tomllib` gives) nested deeper than :data:`MAX_TOML_DEPTH` or with a string or
    key longer than :data:`MAX_STRING_CHARS`.

    Walked without recursion; an array of numbers is passed over by the set of its element types
    (at C speed), and the dotted key of a value is spelled out only for a refusal.

    Raises
    ------
    ScenarioError
        Naming the dotted key of the too deep value or of the long string.
    """
    def long_string(link: tuple | None, text: str, what: str) -> ScenarioError:
        return string_too_long(file, _dotted(link), text, what)

    checked = {str, dict, list}  # what may hold a long string or a deeper value
    stack: list[tuple[Any, tuple | None, int]] = [(data, None, 0)]
    while stack:
        node, link, depth = stack.pop()
        if type(node) is dict:
            for key in node:
                if len(key) > MAX_STRING_CHARS:
                    raise long_string(link, key, "key")
            items: Iterable[tuple[Any, Any]] = node.items()
        else:
            types = set(map(type, node))
            if types.isdisjoint(checked):
                continue  # numbers, booleans, dates: nothing to check
            if types == {list} and depth + 2 <= MAX_TOML_DEPTH \
                    and set(map(type, itertools.chain.from_iterable(node))).isdisjoint(checked):
                continue  # rows of numbers ([[x, y], ...]): nothing to check either
            items = enumerate(node)
        for key, value in items:
            kind = type(value)
            if kind is str:
                if len(value) > MAX_STRING_CHARS:
                    raise long_string((link, key), value, "string")
            elif kind is dict or kind is list:
                if depth + 1 > MAX_TOML_DEPTH:
                    raise _too_deep(file, _dotted((link, key)))
                stack.append((value, (link, key), depth + 1))


def read_toml_file(path: str | Path, key: str) -> dict[str, Any]:
    """Parse a TOML file within the limits of the module docstring.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    key : str
        The key named when the file itself is refused ("scenario", "parameter_set", "seeds").

    Returns
    -------
    dict
        The parsed document.

    Raises
    ------
    ScenarioError
        Not a regular file, too large, not UTF-8, not valid TOML, nested too deeply, or a string too long.
    OSError
        The file cannot be opened or read.
    """
    file = str(path)
    text = read_text_file(path, key)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, "<file>", None, f"not valid TOML: {exc}") from None
    except RecursionError:  # nested far beyond the limit: the parser ran out of stack first
        raise _too_deep(file, "<file>") from None
    check_tree(data, file)
    return data
