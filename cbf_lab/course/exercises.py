"""The course's exercise framework: registry, random cases, hiding the library, one-line feedback.

An *implement-it* exercise gives the student a stub; the checker cell ``exercises.check("02.2",
rectangle_sdf)`` tests the student's function on random inputs against the library, to 1e-9, with
the library's own implementation hidden (:func:`hidden`: calling it raises :class:`LibraryCallError`,
"does not count"). A *question* takes a value (a number or a letter). :func:`check` never raises,
returns None and prints one line, ``[02.2] pass: ...``, ``fail: <hint>``, ``not yet implemented: ...``
or ``not yet answered: ...``. These are the public self-checks; ``python -m cbf_lab course grade``
(:mod:`cbf_lab.course.grading`) runs the same checkers in its own process on secret cases (see
docs/teaching.md). Checkers live in :mod:`cbf_lab.course.checks` and register with :func:`exercise`.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import math
import os
import sys
import warnings
import zlib
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from cbf_lab.errors import CbfLabError

#: Default tolerance of every implement-it comparison.
ATOL = 1e-9

_WORDS = {"not_implemented": "not yet implemented", "not_answered": "not yet answered", "timed_out": "timed out"}

#: Set in the kernel of a grading run: the self-checks print one line and do nothing else (the
#: grader, outside the kernel, decides the grade; see :mod:`cbf_lab.course.grading`).
GRADING_ENV = "CBF_LAB_GRADING"


class CourseError(CbfLabError, ValueError):
    """Bad course input: an unknown exercise, a malformed solution region, a bad notebook."""


class LibraryCallError(CbfLabError, RuntimeError):
    """Raised by a library function hidden while a student's function is checked."""


class Wrong(Exception):
    """Raised by a checker when the student's answer is wrong; its message is the hint."""


@dataclass(frozen=True)
class Result:
    """The outcome of one check.

    Attributes
    ----------
    exercise : str
        Exercise id, ``"NN.k"`` (notebook NN, k-th exercise).
    status : {"pass", "fail", "not_implemented", "not_answered", "answered", "timed_out", "flagged"}
    message : str
        One line: what passed, the hint, or what is missing.
    """

    exercise: str
    status: str
    message: str

    @property
    def passed(self) -> bool:
        """True only for ``status == "pass"``."""
        return self.status == "pass"

    @property
    def status_text(self) -> str:
        """The status in words: "pass", "fail", "not yet implemented", "not yet answered", ..."""
        return _WORDS.get(self.status, self.status)

    def line(self) -> str:
        """The one line :func:`check` prints: ``[id] <status>: <message>``."""
        return f"[{self.exercise}] {self.status_text}: {self.message}"


@dataclass(frozen=True)
class Exercise:
    """One registered exercise.

    Attributes
    ----------
    id : str
        ``"NN.k"``.
    title : str
        What the student writes, e.g. "the rectangle RC-ESDF and its gradient (eq. 22, corrected)".
    kind : {"implement", "question"}
    checker : callable
        ``checker(answer)`` returns the pass message (str) or raises :class:`Wrong` (hint).
    hide : tuple of str
        Library objects unavailable while the student's function runs, as
        ``"module:qualname"`` (e.g. ``"cbf_lab.geometry.shapes:Rectangle.sdf"``).
    """

    id: str
    title: str
    kind: str
    checker: Callable[[Any], str]
    hide: tuple[str, ...] = ()

    @property
    def notebook(self) -> str:
        """The two-digit notebook number, ``"02"`` for ``"02.3"``."""
        return self.id.split(".")[0]


_REGISTRY: dict[str, Exercise] = {}


def exercise(id: str, title: str, *, kind: str = "implement", hide: Sequence[str] = (), cases: int = 0,
             passed: str = "") -> Callable:
    """Decorator registering a checker ``f(answer) -> pass message`` as exercise ``id``.

    With ``cases``, the decorated function checks one random case, ``f(student, rng, i)`` (raises
    :class:`Wrong`), and the registered checker runs it on ``cases`` cases drawn from
    :func:`rng_for` in turn, then returns ``passed.format(n=cases)``.

    Parameters
    ----------
    id : str
        ``"NN.k"``; unique.
    title : str
        Short description of what the student writes or answers.
    kind : {"implement", "question"}
        An implement-it exercise takes a function, a question takes a value.
    hide : sequence of str
        ``"module:qualname"`` of every library object to hide while the student's code runs.
    cases : int
        Number of random cases (0: the function is the whole checker).
    passed : str
        The pass message of a checker with ``cases``; ``{n}`` is the number of cases.

    Raises
    ------
    CourseError
        On a duplicate id, a malformed id, or an unknown kind.
    """
    if kind not in ("implement", "question"):
        raise CourseError(f"exercise {id!r}: kind must be 'implement' or 'question', got {kind!r}")
    parts = id.split(".")
    if len(parts) != 2 or not (len(parts[0]) == 2 and parts[0].isdigit() and parts[1].isdigit()):
        raise CourseError(f"exercise id must look like 'NN.k', got {id!r}")

    def register(checker: Callable[..., Any]) -> Callable[..., Any]:
        if id in _REGISTRY:
            raise CourseError(f"exercise {id!r} is registered twice")
        _REGISTRY[id] = Exercise(id, title, kind, _Cases(id, checker, cases, passed) if cases else checker, tuple(hide))
        return checker

    return register


@dataclass(frozen=True)
class _Cases:
    """A checker of ``n`` random cases: ``one_case(student, rng, i)`` on each, then the pass message."""

    id: str
    one_case: Callable[..., Any]
    n: int
    passed: str

    def __call__(self, student: Any) -> str:
        rng = rng_for(self.id)
        for i in range(self.n):
            self.one_case(student, rng, i)
        return self.passed.format(n=self.n)


def registry() -> dict[str, Exercise]:
    """Every registered exercise, by id, in notebook order (imports the checker modules)."""
    import cbf_lab.course.checks  # noqa: F401  (registers on import)

    return dict(sorted(_REGISTRY.items(), key=lambda kv: tuple(int(p) for p in kv[0].split("."))))


def exercises_of(notebook: str) -> list[Exercise]:
    """The exercises of notebook ``"NN"``, in order."""
    return [ex for ex in registry().values() if ex.notebook == notebook]


# --------------------------------------------------------------------------------------
# random cases
# --------------------------------------------------------------------------------------


_SALT: list[int] = []  # the grader's secret seed (its own process only); empty in a notebook


def rng_for(exercise_id: str) -> np.random.Generator:
    """A generator seeded from the exercise id: the same cases on every run (outputs are stable).

    In the grader's process (:func:`secret_cases`) the seed also holds a secret number drawn for
    the run, so the cases that decide a grade cannot be known in advance.
    """
    if _SALT:
        return np.random.default_rng([zlib.crc32(exercise_id.encode()), _SALT[-1]])
    return np.random.default_rng(zlib.crc32(exercise_id.encode()))


@contextlib.contextmanager
def secret_cases(seed: int) -> Iterator[None]:
    """Within the block, :func:`rng_for` mixes ``seed`` in (the grader's secret cases)."""
    _SALT.append(int(seed))
    try:
        yield
    finally:
        _SALT.pop()


# --------------------------------------------------------------------------------------
# the current case (for the hint of a mistake no targeted hint catches)
# --------------------------------------------------------------------------------------


_CALLS: list[Any] = [0, (), ()]  # [number of calls so far, parameter names, arguments of the last call]


def note_call(names: Sequence[str], args: Sequence[Any]) -> None:
    """Record the student's call the checker is making (its number, parameter names and arguments)."""
    _CALLS[0] += 1
    _CALLS[1], _CALLS[2] = tuple(names), tuple(args)


def _short(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    arr = np.asarray(value) if isinstance(value, (list, tuple, np.ndarray)) else None
    if arr is not None and arr.dtype.kind in "fiu":
        if arr.size <= 6:
            flat = ", ".join(f"{float(x):.6g}" for x in arr.ravel())
            return f"[{flat}]" if arr.ndim == 1 else f"{flat} (shape {arr.shape})"
        return f"array of shape {arr.shape}"
    return type(value).__name__


def describe_case(row: int | None) -> str:
    """``case k: q = [1.2, -0.4] (row 17 of 120), l_r = 0.83`` for the last recorded call."""
    count, names, args = _CALLS
    if not count:
        return ""
    parts = []
    for i, value in enumerate(args):
        name = names[i] if i < len(names) else f"argument {i + 1}"
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.size > 6 and row is not None \
                and row < value.shape[0]:
            parts.append(f"{name}[{row}] = {_short(value[row])} (row {row} of {value.shape[0]})")
        else:
            parts.append(f"{name} = {_short(value)}")
    return f"case {count}: " + ", ".join(parts)


# --------------------------------------------------------------------------------------
# hiding the library
# --------------------------------------------------------------------------------------


_MISSING = object()


def _resolve(spec: str) -> tuple[Any, str, Any, Any]:
    """``"module:A.b"`` -> (owner, attribute name, raw attribute or _MISSING, looked-up value)."""
    module_name, _, qualname = spec.partition(":")
    if not qualname:
        raise CourseError(f"hide spec must be 'module:qualname', got {spec!r}")
    try:
        owner: Any = importlib.import_module(module_name)
        *path, attr = qualname.split(".")
        for name in path:
            owner = getattr(owner, name)
        getattr(owner, attr)
    except (ImportError, AttributeError):
        raise CourseError(f"hide spec {spec!r} names nothing in the library (renamed?)") from None
    if isinstance(owner, type):  # the raw attribute (staticmethod, ...), _MISSING when inherited
        return owner, attr, owner.__dict__.get(attr, _MISSING), getattr(owner, attr)
    return owner, attr, getattr(owner, attr), getattr(owner, attr)


def _blocker(spec: str, original: Any) -> Any:
    message = f"calling the library's {spec.replace(':', '.')} does not count: write it yourself from the equation"

    def blocked(*args: Any, **kwargs: Any) -> Any:
        raise LibraryCallError(message)

    blocked.__name__ = getattr(original, "__name__", "blocked")
    blocked.__doc__ = message
    if isinstance(original, staticmethod):
        return staticmethod(blocked)
    if isinstance(original, classmethod):
        return classmethod(blocked)
    if isinstance(original, property):
        return property(blocked)
    return blocked


@contextlib.contextmanager
def hidden(specs: Sequence[str], namespaces: Sequence[dict] = ()) -> Iterator[None]:
    """Make library objects unavailable for the duration of the block.

    Each ``"module:qualname"`` is replaced by a function that raises
    :class:`LibraryCallError`: on its owner (module or class), in every loaded ``cbf_lab``
    module that imported it by name, and in the given ``namespaces`` (the student's
    globals, where ``from cbf_lab... import f`` put a reference). Everything is restored
    on exit, also when the block raises, and so is a reference that a ``cbf_lab`` module first
    imported inside the block took (some load on first use, e.g. the exact CBF or an escape).

    Parameters
    ----------
    specs : sequence of str
        ``"module:qualname"``, e.g. ``"cbf_lab.barriers.clf:V_d"`` or
        ``"cbf_lab.geometry.shapes:Circle.sdf"``.
    namespaces : sequence of dict
        Extra dictionaries to scan for references (``func.__globals__``).
    """
    undo: list[tuple[Any, str, Any]] = []
    unblock: dict[int, tuple[Any, Any]] = {}  # id(blocked function) -> (it, the module attribute it hides)
    try:
        for spec in specs:
            owner, attr, original, target = _resolve(spec)
            blocked = _blocker(spec, original)
            undo.append((owner, attr, original))
            setattr(owner, attr, blocked)
            if isinstance(owner, type):
                continue
            unblock[id(blocked)] = (blocked, target)
            for d in [*_library_namespaces(), *namespaces]:
                for key, value in list(d.items()):
                    if value is target and d is not vars(owner):
                        undo.append((d, key, value))
                        d[key] = blocked
        yield
    finally:
        for owner, attr, original in reversed(undo):
            if isinstance(owner, dict):
                owner[attr] = original
            elif original is _MISSING:
                delattr(owner, attr)
            else:
                setattr(owner, attr, original)
        if unblock:  # modules imported inside the block took the blocked functions by name
            for d in _library_namespaces():
                for key, value in list(d.items()):
                    hit = unblock.get(id(value))
                    if hit is not None and hit[0] is value:
                        d[key] = hit[1]


def _library_namespaces() -> list[dict]:
    """The globals of every loaded ``cbf_lab`` module."""
    return [vars(m) for name, m in list(sys.modules.items())
            if m is not None and (name == "cbf_lab" or name.startswith("cbf_lab."))]


# --------------------------------------------------------------------------------------
# comparing answers
# --------------------------------------------------------------------------------------


def as_array(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """The student's output as a float array of the expected shape, or :class:`Wrong`.

    A NaN or infinite entry is wrong too (named in the hint).
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise Wrong(f"{name} should be numbers of shape {shape}, got {type(value).__name__}") from None
    if arr.shape != shape:
        if arr.size == math.prod(shape):
            raise Wrong(f"{name} has shape {arr.shape}, expected {shape} (reshape or transpose?)")
        raise Wrong(f"{name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise Wrong(f"{name} has NaN or inf entries (a division by zero?)")
    return arr


def unpack(value: Any, names: Sequence[str]) -> tuple:
    """The student's return value as a tuple of ``len(names)`` items, or :class:`Wrong`."""
    if len(names) == 1:
        return (value,)
    if not isinstance(value, (tuple, list)) or len(value) != len(names):
        raise Wrong(f"return the tuple ({', '.join(names)})")
    return tuple(value)


def outputs(value: Any, *specs: tuple) -> None:
    """Check the student's return value: one ``(name, shape, want, mistakes)`` per output, in order.

    Unpacks ``value`` (:func:`unpack`), reads every output as an array of its shape
    (:func:`as_array`), then compares each with ``want`` to :data:`ATOL` (:func:`compare`, its
    ``mistakes`` giving the targeted hints). Raises :class:`Wrong` at the first difference.
    """
    items = unpack(value, [spec[0] for spec in specs])
    arrays = [as_array(item, spec[0], spec[1]) for item, spec in zip(items, specs)]
    for got, (name, _, want, mistakes) in zip(arrays, specs):
        compare(name, got, want, mistakes)


def close(a: np.ndarray, b: np.ndarray, atol: float = ATOL) -> bool:
    """Same shape and equal to ``atol`` (absolute) everywhere (equal infinities are equal)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with np.errstate(invalid="ignore"):
        return a.shape == b.shape and bool(np.all((np.abs(a - b) <= atol) | (a == b)))


def compare(name: str, got: np.ndarray, want: np.ndarray, mistakes: Sequence[tuple[Any, str]] = (),
            atol: float = ATOL) -> None:
    """Raise :class:`Wrong` unless ``got`` equals ``want`` to ``atol``.

    Parameters
    ----------
    name : str
        What is compared, for the message.
    got, want : numpy.ndarray
        The student's value and the library's.
    mistakes : sequence of (array, hint)
        What the usual mistakes would give; the first one ``got`` matches gives its hint.
    atol : float
        Absolute tolerance.
    """
    if close(got, want, atol):
        return
    for value, hint in mistakes:
        if close(got, value, max(atol, 1e-9)):
            raise Wrong(f"{name}: {hint}")
    got_a, want_a = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    diff = np.abs(got_a - want_a) if got_a.shape == want_a.shape else None
    if diff is None:
        raise Wrong(f"{name} has shape {got_a.shape}, expected {want_a.shape}")
    diff = np.where(np.isnan(diff), np.inf, diff)
    worst = float(np.max(diff))
    where = np.unravel_index(int(np.argmax(diff)), diff.shape) if diff.ndim else ()
    index = f"[{', '.join(map(str, where))}]" if where else ""
    case = describe_case(int(where[0]) if where else None)
    component = f" (component {', '.join(map(str, where))})" if where else ""
    raise Wrong(f"{case + ': ' if case else ''}expected {name}{index} = {float(want_a[where]):.6g}, "
                f"got {float(got_a[where]):.6g}{component}; {name} differs from the library's by up to {worst:.3g}")


def _letter(answer: Any, options: str) -> str:
    letter = str(answer).strip().lower()
    if letter not in options or len(letter) != 1:
        raise Wrong(f"answer with one letter of {', '.join(repr(o) for o in options)}, got {answer!r}")
    return letter


class _Answered(Exception):
    """Raised by a public check that can only say the answer has the right form."""


def answered_choice(answer: Any, options: str) -> str:
    """The public self-check of a multiple choice: one letter of ``options``, or :class:`Wrong`.

    The key is not in the package: the grader checks it (``grading/tests.py``); the "answered"
    message has the status "answered".
    """
    raise _Answered(f"you chose {_letter(answer, options)!r}; the grader checks the choice itself (its key is not "
                    "in your copy)")


def choice(answer: Any, key: str, options: str, hints: dict[str, str]) -> str:
    """Check a multiple-choice answer (a letter); return the pass message or raise :class:`Wrong`."""
    if _letter(answer, options) != key:
        raise Wrong(hints.get(_letter(answer, options), "not that one: read the cell above again"))
    return "correct"


def number(answer: Any, want: float, rtol: float, hints: Sequence[tuple[float, str]] = ()) -> str:
    """Check a numeric answer to relative tolerance ``rtol``; pass message or :class:`Wrong`."""
    try:
        a = float(answer)
    except (TypeError, ValueError):
        raise Wrong(f"answer with a number, got {answer!r}") from None
    if not math.isfinite(a):
        raise Wrong(f"answer with a finite number, got {answer!r}")
    tol = rtol * max(abs(want), 1e-12)
    if abs(a - want) <= tol:
        return "correct"
    for value, hint in hints:
        if abs(a - value) <= rtol * max(abs(value), 1e-12):
            raise Wrong(hint)
    raise Wrong("not that number: redo the computation from the equation")


# --------------------------------------------------------------------------------------
# running a check
# --------------------------------------------------------------------------------------


def _guarded(func: Callable, specs: Sequence[str], namespaces: Sequence[dict]) -> Callable:
    """``func`` wrapped so that each call runs with the library's ``specs`` hidden.

    The checker computes the library's reference values outside the hiding and calls the
    student's function only through this wrapper.
    """

    try:
        import inspect

        names = list(inspect.signature(func).parameters)
    except (TypeError, ValueError):
        names = []

    def call(*args: Any, **kwargs: Any) -> Any:
        note_call(names, args)
        with hidden(specs, namespaces):
            return func(*args, **kwargs)

    return call


def evaluate(exercise_id: str, answer: Any) -> Result:
    """Run exercise ``exercise_id``'s checker on ``answer``; never raises (except for a bad id).

    Parameters
    ----------
    exercise_id : str
        A registered id.
    answer : object
        The student's function (implement-it) or value (question).

    Returns
    -------
    Result

    Raises
    ------
    CourseError
        If no exercise has that id (a typo in the notebook, not a student's mistake).
    """
    exercises = registry()
    if exercise_id not in exercises:
        raise CourseError(f"unknown exercise {exercise_id!r}; known: {', '.join(exercises)}")
    ex = exercises[exercise_id]
    if ex.kind == "question" and answer is None:
        return Result(ex.id, "not_answered", f"{ex.title} (set your answer and run this cell again)")
    if ex.kind == "implement" and not callable(answer):
        return Result(ex.id, "fail", f"pass your function itself, got {type(answer).__name__}")
    namespaces = [answer.__globals__] if hasattr(answer, "__globals__") else []
    return run_checker(ex, _guarded(answer, ex.hide, namespaces) if ex.kind == "implement" else answer)


def run_checker(ex: Exercise, answer: Any, checker: Callable[[Any], str] | None = None) -> Result:
    """Run ``checker`` (default: the exercise's own) on ``answer`` and turn what happens into a Result.

    The grader calls it with a proxy of the student's function (the calls go to the student's
    kernel, the comparison stays here) and, for a question, the answer's value.
    """
    _CALLS[:] = [0, (), ()]
    sink = io.StringIO()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                message = (checker or ex.checker)(answer)
        return Result(ex.id, "pass", message)
    except _Answered as exc:
        return Result(ex.id, "answered", str(exc))
    except NotImplementedError:
        return Result(ex.id, "not_implemented", f"{ex.title} (replace the raise NotImplementedError line with your code)")
    except (LibraryCallError, Wrong) as exc:
        return Result(ex.id, "fail", str(exc))
    except CourseError as exc:  # the checker itself is out of date: say so, do not blame the student
        return Result(ex.id, "fail", f"the checker could not run ({exc}); tell your instructor")
    except Exception as exc:  # the student's code raised: a failure with its reason, not a traceback
        text = str(exc).splitlines()[0] if str(exc) else ""
        return Result(ex.id, "fail", f"your code raised {type(exc).__name__}: {text[:200]}")


def check(exercise_id: str, answer: Any) -> None:
    """Check an exercise and print one line (see the module docstring); returns None.

    Parameters
    ----------
    exercise_id : str
        ``"NN.k"``.
    answer : object
        The student's function or value.
    """
    if os.environ.get(GRADING_ENV):
        print(f"[{exercise_id}] self-check skipped: the grader checks this exercise itself")
        return None
    try:
        result = evaluate(exercise_id, answer)
    except CourseError as exc:
        print(f"[{exercise_id}] fail: {exc}")
        return None
    print(result.line())
    return None
