"""The layers the package layout promises, checked on its source.

1. One frames layer: no module but ``cbf_lab/geometry/frames.py`` takes cos/sin of an angle
   or writes out a 2 x 2 rotation matrix (``[[c, -s], [s, c]]`` and its transposes and
   derivatives); they all come from :mod:`cbf_lab.geometry.frames`.
2. No private imports: no module imports a ``_name`` from another cbf_lab module, nor reads
   ``module._name`` of one.
3. Imports run downward only: geometry/, barriers/, the core modules, liveness/, output/,
   study/, panels/ (the explorers), course/ and the CLI, bottom to top; no module imports a
   layer above its own (:data:`FORBIDDEN`).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "cbf_lab"
FRAMES = PACKAGE / "geometry" / "frames.py"
SOURCES = sorted(PACKAGE.rglob("*.py"))
TRIG = {"cos", "sin"}


def _rel(path: Path) -> str:
    return str(path.relative_to(PACKAGE.parent))


def _is_signed_name(node: ast.AST) -> bool:
    """``c``, ``-s``, ``self.c`` ...: a symbol, not a constant."""
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        node = node.operand
    return isinstance(node, (ast.Name, ast.Attribute, ast.Subscript, ast.Call))


def _is_2x2_of_symbols(node: ast.AST) -> bool:
    """A literal ``((a, b), (c, d))`` / ``[[a, b], [c, d]]`` of four symbols, at least one negated."""
    if not (isinstance(node, (ast.Tuple, ast.List)) and len(node.elts) == 2):
        return False
    rows = node.elts
    if not all(isinstance(r, (ast.Tuple, ast.List)) and len(r.elts) == 2 for r in rows):
        return False
    leaves = [e for r in rows for e in r.elts]  # type: ignore[attr-defined]
    negated = any(isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub) for e in leaves)
    return negated and all(_is_signed_name(e) for e in leaves)


def inline_rotations(source: str) -> list[tuple[int, str]]:
    """(line, what) of every cos/sin call and every 2 x 2 symbolic matrix literal in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
            if name in TRIG:
                found.append((node.lineno, f"{name}() call"))
        elif isinstance(node, ast.ImportFrom) and node.module in ("math", "numpy", "cmath"):
            found += [(node.lineno, f"import of {a.name}") for a in node.names if a.name in TRIG]
        elif _is_2x2_of_symbols(node):
            found.append((node.lineno, "2 x 2 matrix literal"))
    return found


def private_imports(source: str) -> list[tuple[int, str]]:
    """(line, name) of every ``from cbf_lab... import _name`` and ``module._name`` of an imported cbf_lab module."""
    tree = ast.parse(source)
    found, modules = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("cbf_lab") or (
                isinstance(node, ast.ImportFrom) and node.level > 0):
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    found.append((node.lineno, f"from {node.module} import {a.name}"))
                modules.add(a.asname or a.name)  # may be a submodule
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("cbf_lab"):
                    modules.add(a.asname or a.name.split(".")[0])
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name) and node.value.id in modules):
            found.append((node.lineno, f"{node.value.id}.{node.attr}"))
    return found


def test_the_sources_are_found():
    names = {_rel(p) for p in SOURCES}
    assert {"cbf_lab/geometry/frames.py", "cbf_lab/barriers/exact_cbf.py", "cbf_lab/simulation.py",
            "cbf_lab/course/exact_view.py", "cbf_lab/study/runner.py"} <= names


@pytest.mark.parametrize("path", [p for p in SOURCES if p != FRAMES], ids=_rel)
def test_no_inline_rotation_outside_frames(path):
    found = inline_rotations(path.read_text())
    assert not found, f"{_rel(path)}: " + "; ".join(f"line {n}: {w}" for n, w in found) + \
        " -- take cos/sin, R(theta) and R'(theta) from cbf_lab.geometry.frames"


@pytest.mark.parametrize("path", SOURCES, ids=_rel)
def test_no_private_imports(path):
    found = private_imports(path.read_text())
    assert not found, f"{_rel(path)}: " + "; ".join(f"line {n}: {w}" for n, w in found) + \
        " -- make the name public in its module"


@pytest.mark.parametrize("snippet", [
    "c, s = math.cos(t), math.sin(t)",
    "R = np.array([[c, -s], [s, c]])",
    "R = np.array(((c, s), (-s, c)))",
    "dR = np.array(((-s, -c), (c, -s)))",
    "q = d @ np.array(((self.c, -self.s), (self.s, self.c)))",
    "from math import cos",
    "x = np.cos(a)",
])
def test_the_rotation_check_sees_inline_copies(snippet):
    assert inline_rotations(snippet)


@pytest.mark.parametrize("snippet", [
    "g = np.array(((c, 0.0), (s, 0.0), (0.0, 1.0)))",  # a 3 x 2 input matrix, eq. (2)
    "A = np.array([[2.0, 0.7], [0.7, 1.3]])",           # constants
    "c, s = cos_sin(theta)",
])
def test_the_rotation_check_leaves_other_code_alone(snippet):
    assert not inline_rotations(snippet)


@pytest.mark.parametrize("snippet", [
    "from cbf_lab.geometry.shapes import _box_field",
    "from .shapes import _ring_edges",
    "import cbf_lab.geometry.shapes as sh\nsh._rotation(1.0)",
    "from cbf_lab.geometry import shapes\nshapes._as_points(p)",
])
def test_the_import_check_sees_private_imports(snippet):
    assert private_imports(snippet)


def test_the_import_check_allows_public_names_and_aliases():
    assert not private_imports("from cbf_lab.geometry.shapes import ring_edges as _ring_edges\n"
                               "from cbf_lab import __version__\nself._fast = True\n")

#: Which packages a folder's modules must not import.
FORBIDDEN = {
    "geometry": ("cbf_lab.barriers", "cbf_lab.liveness", "cbf_lab.study", "cbf_lab.panels", "cbf_lab.course",
                 "cbf_lab.output"),
    "barriers": ("cbf_lab.liveness", "cbf_lab.study", "cbf_lab.panels", "cbf_lab.course", "cbf_lab.output"),
    "liveness": ("cbf_lab.study", "cbf_lab.panels", "cbf_lab.course", "cbf_lab.output"),
    "fleet": ("cbf_lab.study", "cbf_lab.panels", "cbf_lab.course", "cbf_lab.output"),
    "output": ("cbf_lab.study", "cbf_lab.panels", "cbf_lab.course"),
    "study": ("cbf_lab.panels", "cbf_lab.course"),
    "panels": ("cbf_lab.course", "cbf_lab.cli"),
}


def imported_modules(path: Path, root: Path = PACKAGE) -> list[str]:
    """Every module named by an import statement of the file (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = ".".join(path.relative_to(root.parent).with_suffix("").parts[:-1])
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            names.append(base)
    return names


def upward_imports(folder: str, root: Path = PACKAGE) -> list[str]:
    """The imports of ``root/folder``'s modules that :data:`FORBIDDEN` forbids, one line each."""
    return [f"{path.relative_to(root.parent)} imports {name}"
            for path in sorted((root / folder).rglob("*.py"))
            for name in imported_modules(path, root)
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN[folder])]


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_no_import_runs_back_up_the_layers(folder):
    assert upward_imports(folder) == []


def test_the_check_sees_an_upward_import(tmp_path):
    root = tmp_path / "cbf_lab"
    (root / "liveness").mkdir(parents=True)
    (root / "liveness" / "probe.py").write_text("from cbf_lab.study.runner import sampling_study\n"
                                                "from ..panels import panel\nfrom . import escape\n", encoding="utf-8")
    assert upward_imports("liveness", root) == ["cbf_lab/liveness/probe.py imports cbf_lab.study.runner",
                                                "cbf_lab/liveness/probe.py imports cbf_lab.panels"]
