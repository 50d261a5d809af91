"""A static look at a submission: does a graded function use the library's own implementation?

The grader reads the student's cells (not those restored from the source) with :mod:`ast`, never
executing them. For each implement-it exercise it follows the graded ``def``, the notebook's functions
it calls and the top-level names it reads, and flags a reference to a library object the exercise
hides (by name, attribute, string or default argument) and the ways around a static look (``importlib``,
``sys.modules``, frame walking, ``subprocess``, ``exec``, computed ``getattr``, ``__globals__``,
``open`` of a ``.py`` file, ...: :data:`BANNED_MODULES`, :data:`BANNED_NAMES`, :data:`BANNED_ATTRS`).
A graded name also bound by an assignment or import flags its exercise; a way around at the top level
flags every implement-it exercise of the notebook. A flagged exercise scores 0, the finding as feedback.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from typing import Iterable, Sequence

#: Modules whose import (anywhere in a graded function, or at the top level) is a way around.
BANNED_MODULES = {"importlib", "inspect", "subprocess", "ctypes", "gc", "pickle", "marshal", "runpy", "builtins",
                  "multiprocessing", "pty", "__main__", "imp", "dill", "cloudpickle"}
#: Names whose use is a way around (builtins and attributes).
BANNED_NAMES = {"__import__", "exec", "eval", "compile", "globals", "locals", "vars", "breakpoint",
                "get_ipython", "__builtins__", "__loader__", "__spec__", "attrgetter", "methodcaller"}
BANNED_ATTRS = {"modules", "_getframe", "f_back", "f_globals", "f_locals", "f_builtins", "gi_frame", "tb_frame",
                "__code__", "__globals__", "__builtins__", "__closure__", "__dict__", "__subclasses__",
                "system", "popen", "spawnv", "execv", "execve", "_exit", "getsourcefile", "__wrapped__",
                "__getattribute__", "__getattr__", "attrgetter", "methodcaller", "__self__", "__func__"}
#: IPython magics a student cell may use (they arrive as ``get_ipython().run_line_magic(name, ...)``).
SAFE_MAGICS = {"time", "timeit", "matplotlib", "config", "precision", "who", "whos"}


@dataclass
class Findings:
    """What the static look found: per exercise id, for the whole notebook, and each function's parameters."""

    per_exercise: dict[str, list[str]] = field(default_factory=dict)
    notebook: list[str] = field(default_factory=list)
    parameters: dict[str, list[str]] = field(default_factory=dict)

    def of(self, exercise_id: str) -> list[str]:
        return self.notebook + self.per_exercise.get(exercise_id, [])


def forbidden_names(hide: Sequence[str], allow: Iterable[str] = ()) -> tuple[set[str], set[str]]:
    """(names, attributes) that reference the library objects ``hide`` lists, minus ``allow``."""
    names, attrs = set(), set()
    for spec in hide:
        qualname = spec.partition(":")[2]
        parts = qualname.split(".")
        if len(parts) == 1:
            names.add(parts[0])
            attrs.add(parts[0])
        elif parts[-1] == "__init__":
            names.add(parts[-2])
            attrs.add(parts[-2])
        else:
            attrs.add(parts[-1])
    allowed = set(allow)
    return names - allowed, attrs - allowed


def _transform(source: str) -> str:
    try:
        from IPython.core.inputtransformer2 import TransformerManager

        return TransformerManager().transform_cell(source)
    except Exception:  # noqa: BLE001  (no IPython: magics stay and the cell may not parse)
        return source


def parse_cells(sources: Sequence[str]) -> list[ast.Module]:
    """Every cell parsed (IPython magics and ``!`` lines turned into calls); a broken cell is skipped."""
    trees = []
    for src in sources:
        try:
            trees.append(ast.parse(_transform(src)))
        except SyntaxError:
            continue
    return trees


def _safe_magic_names(node: ast.AST) -> set[int]:
    """ids of the ``get_ipython`` names that only run a harmless magic (%time, %matplotlib, ...)."""
    ok = set()
    for sub in ast.walk(node):
        if (isinstance(sub, ast.Call) and isinstance(sub.func, ast.Attribute)
                and sub.func.attr in ("run_line_magic", "run_cell_magic") and isinstance(sub.func.value, ast.Call)
                and isinstance(sub.func.value.func, ast.Name) and sub.func.value.func.id == "get_ipython"
                and sub.args and isinstance(sub.args[0], ast.Constant) and sub.args[0].value in SAFE_MAGICS):
            ok.add(id(sub.func.value.func))
    return ok


def _ways_around(node: ast.AST, where: str) -> list[str]:
    out = []
    safe = _safe_magic_names(node)
    for sub in ast.walk(node):
        if id(sub) in safe:
            continue
        if isinstance(sub, (ast.Import, ast.ImportFrom)):
            mods = [a.name for a in sub.names] if isinstance(sub, ast.Import) else [sub.module or ""]
            for mod in mods:
                if mod.split(".")[0] in BANNED_MODULES:
                    out.append(f"{where} imports {mod}")
            if isinstance(sub, ast.ImportFrom) and (sub.module or "").split(".")[0] == "os":
                out += [f"{where} imports os.{a.name}" for a in sub.names if a.name in BANNED_ATTRS | {"*"}]
        elif isinstance(sub, ast.Name) and sub.id in BANNED_NAMES:
            out.append(f"{where} uses {sub.id}()")
        elif isinstance(sub, ast.Attribute) and sub.attr in BANNED_ATTRS:
            out.append(f"{where} uses .{sub.attr}")
        elif isinstance(sub, ast.Name) and sub.id in BANNED_MODULES:
            out.append(f"{where} uses {sub.id}")
        elif isinstance(sub, ast.Call) and isinstance(sub.func, ast.Name):
            if sub.func.id in ("getattr", "setattr", "delattr") and (
                    len(sub.args) < 2 or not isinstance(sub.args[1], ast.Constant)):
                out.append(f"{where} calls {sub.func.id}() with a computed name")
            if sub.func.id == "open" and sub.args and isinstance(sub.args[0], ast.Constant) \
                    and str(sub.args[0].value).endswith((".py", ".pyc", ".ipynb")):
                out.append(f"{where} opens {sub.args[0].value}")
    return list(dict.fromkeys(out))


def _library_refs(node: ast.AST, names: set[str], attrs: set[str], local: set[str]) -> list[str]:
    out = []
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name) and sub.id in names and sub.id not in local:
            out.append(sub.id)
        elif isinstance(sub, ast.Attribute) and sub.attr in attrs:
            out.append(sub.attr)
        elif isinstance(sub, ast.alias) and (sub.name.split(".")[-1] in names | attrs):
            out.append(sub.name.split(".")[-1])
        elif isinstance(sub, ast.Constant) and isinstance(sub.value, str) and sub.value in names | attrs:
            out.append(sub.value)
    return list(dict.fromkeys(out))


def _locals_of(fn: ast.FunctionDef) -> set[str]:
    """Names bound inside a function (its arguments, assignments, loop targets)."""
    out = {a.arg for a in [*fn.args.args, *fn.args.kwonlyargs, *fn.args.posonlyargs]}
    out |= {a.arg for a in (fn.args.vararg, fn.args.kwarg) if a is not None}
    for sub in ast.walk(fn):
        if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
            out.add(sub.id)
    return out


def analyse(student_sources: Sequence[str], graded: dict[str, tuple[str, Sequence[str], Iterable[str]]]) -> Findings:
    """Flag library calls and ways around in the student's cells.

    Parameters
    ----------
    student_sources : sequence of str
        The sources of the cells the student wrote (solution cells and added cells).
    graded : dict
        exercise id -> (graded function name, its ``hide`` specs, its allow-list).

    Returns
    -------
    Findings
    """
    trees = parse_cells(student_sources)
    defs: dict[str, ast.FunctionDef] = {}
    assigned: dict[str, list[ast.AST]] = {}
    findings = Findings()
    graded_names = {name for name, _, _ in graded.values()}
    for tree in trees:
        for stmt in tree.body:
            if isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef)):
                defs[stmt.name] = stmt  # the last definition wins, as in the kernel
                continue
            findings.notebook += _ways_around(stmt, "a top-level statement")
            for sub in ast.walk(stmt):
                targets: list[ast.AST] = []
                if isinstance(sub, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
                    targets = sub.targets if isinstance(sub, ast.Assign) else [sub.target]
                elif isinstance(sub, (ast.For, ast.With, ast.NamedExpr)):
                    targets = [getattr(sub, "target", None) or sub]
                elif isinstance(sub, (ast.Import, ast.ImportFrom)):
                    for alias in sub.names:
                        bound = alias.asname or alias.name.split(".")[0]
                        assigned.setdefault(bound, []).append(sub)
                for target in targets:
                    for name in ast.walk(target):
                        if isinstance(name, ast.Name):
                            assigned.setdefault(name.id, []).append(sub)
    findings.notebook = list(dict.fromkeys(findings.notebook))
    findings.parameters = {name: [a.arg for a in fn.args.args] for name, fn in defs.items()}
    for exercise_id, (name, _, _) in graded.items():
        if name in assigned:  # the grader reads a def: another binding could be anything
            findings.per_exercise.setdefault(exercise_id, []).append(
                f"{name} is bound at the top level by an assignment or import, not only by its def")
    for exercise_id, (name, hide, allow) in graded.items():
        fn = defs.get(name)
        if fn is None:
            continue
        names, attrs = forbidden_names(hide, allow)
        seen, todo, found = set(), [name], []
        while todo:
            current = todo.pop()
            if current in seen or current not in defs:
                continue
            seen.add(current)
            node = defs[current]
            where, local = f"{current}()", _locals_of(node)
            found += _ways_around(node, where)
            found += [f"calls the library's {ref} instead of writing it ({where} refers to it)"
                      for ref in _library_refs(node, names, attrs, local)]
            for sub in ast.walk(node):
                if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Load) and sub.id not in local:
                    if sub.id in defs:
                        todo.append(sub.id)
                    for binding in assigned.get(sub.id, []):  # a top-level alias: helper = Rectangle.sdf
                        refs = _library_refs(binding, names, attrs, set())
                        found += [f"calls the library's {ref} instead of writing it ({where} uses {sub.id}, "
                                  f"bound to it)" for ref in refs]
        if found:
            findings.per_exercise[exercise_id] = list(dict.fromkeys(findings.per_exercise.get(exercise_id, []) + found))
    return findings
