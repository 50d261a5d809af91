"""The package's layers import downward only: nothing below study/ and course/ imports them.

The layers, bottom to top: geometry/, barriers/, the core modules (dynamics, controller,
simulation, ...), liveness/, output/, study/, course/ and the CLI. A module imports only from its
own layer or below; the test reads each module's import statements (static, no import runs).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "cbf_lab"

#: Which packages a folder's modules must not import.
FORBIDDEN = {
    "geometry": ("cbf_lab.barriers", "cbf_lab.liveness", "cbf_lab.study", "cbf_lab.course", "cbf_lab.output"),
    "barriers": ("cbf_lab.liveness", "cbf_lab.study", "cbf_lab.course", "cbf_lab.output"),
    "liveness": ("cbf_lab.study", "cbf_lab.course", "cbf_lab.output"),
    "study": ("cbf_lab.course",),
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
                                                "from ..course import panel\nfrom . import escape\n", encoding="utf-8")
    assert upward_imports("liveness", root) == ["cbf_lab/liveness/probe.py imports cbf_lab.study.runner",
                                                "cbf_lab/liveness/probe.py imports cbf_lab.course"]
